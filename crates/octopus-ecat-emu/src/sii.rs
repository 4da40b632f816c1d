//! The SII EEPROM image of an emulated drive (ETG1000.6 §5.4, ETG2010):
//! identity, mailbox configuration, and the general, strings, FMMU, sync
//! manager and PDO categories, laid out in 16-bit words as a real ESC's
//! EEPROM is.

use crate::layout;

/// The identity a SubDevice reports (SII words 0x08–0x0F, object 0x1018).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// Vendor ID (ETG-assigned).
    pub vendor_id: u32,
    /// Product code.
    pub product_code: u32,
    /// Revision number.
    pub revision: u32,
    /// Serial number.
    pub serial: u32,
}

impl Identity {
    /// The emulated drive's identity. Vendor 0x0000_4F43 is not an
    /// ETG-registered vendor: it marks the drive as octopus's emulation.
    pub const EMULATED: Identity = Identity {
        vendor_id: 0x0000_4F43,
        product_code: 0x0000_0402,
        revision: 0x0001_0000,
        serial: 0,
    };
}

/// SII category types used here.
mod category {
    pub const STRINGS: u16 = 10;
    pub const GENERAL: u16 = 30;
    pub const FMMU: u16 = 40;
    pub const SYNC_MANAGER: u16 = 41;
    pub const TX_PDO: u16 = 50;
    pub const RX_PDO: u16 = 51;
    pub const END: u16 = 0xFFFF;
}

/// CRC-8 (polynomial 0x07, initial 0xFF) over the first 14 bytes: the SII
/// configuration-area checksum in word 7.
pub fn config_checksum(bytes: &[u8]) -> u8 {
    let mut crc: u8 = 0xFF;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x07
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn push_category(words: &mut Vec<u16>, kind: u16, mut data: Vec<u8>) {
    if data.len() % 2 == 1 {
        data.push(0);
    }
    words.push(kind);
    words.push((data.len() / 2) as u16);
    words.extend(data.chunks(2).map(|c| u16::from_le_bytes([c[0], c[1]])));
}

/// A default PDO as the SII PDO category describes it: index, sync manager
/// and entries (object, sub-index, bits).
struct SiiPdo<'a> {
    index: u16,
    sync_manager: u8,
    entries: &'a [(u16, u8, u8)],
}

fn pdo_bytes(pdo: &SiiPdo<'_>) -> Vec<u8> {
    let mut d = Vec::new();
    d.extend(pdo.index.to_le_bytes());
    d.push(pdo.entries.len() as u8);
    d.push(pdo.sync_manager);
    d.push(0); // DC sync
    d.push(0); // name string
    d.extend(0u16.to_le_bytes()); // flags
    for &(index, sub, bits) in pdo.entries {
        d.extend(index.to_le_bytes());
        d.push(sub);
        d.push(0); // name string
        d.push(0); // data type (unspecified)
        d.push(bits);
        d.extend(0u16.to_le_bytes());
    }
    d
}

/// Builds the EEPROM image (words) for a drive with `identity`, `alias`,
/// device `name`, and the default PDO mapping given as (object, sub, bits).
pub fn build_image(
    identity: Identity,
    alias: u16,
    name: &str,
    default_rx: &[(u16, u8, u8)],
    default_tx: &[(u16, u8, u8)],
) -> Vec<u16> {
    let mut w = vec![0u16; 0x40];
    // Configuration area: PDI control, PDI config, sync impulse, PDI config 2.
    w[0] = 0x0C08; // SPI-less "digital I/O off" PDI: irrelevant for the emulation
    w[4] = alias;
    let bytes: Vec<u8> = w[0..7].iter().flat_map(|x| x.to_le_bytes()).collect();
    w[7] = config_checksum(&bytes) as u16;
    let id = [
        identity.vendor_id,
        identity.product_code,
        identity.revision,
        identity.serial,
    ];
    for (i, v) in id.iter().enumerate() {
        w[0x08 + 2 * i] = *v as u16;
        w[0x09 + 2 * i] = (*v >> 16) as u16;
    }
    // Standard mailbox: receive (master → device) then send.
    w[0x18] = layout::MBX_OUT_ADDR;
    w[0x19] = layout::MBX_SIZE;
    w[0x1A] = layout::MBX_IN_ADDR;
    w[0x1B] = layout::MBX_SIZE;
    w[0x1C] = 0x0004; // CoE only
    w[0x3E] = 15; // 16 kbit EEPROM
    w[0x3F] = 1; // SII version

    // Strings: 1 = group, 2 = order code / device name, 3 = long name.
    let strings = ["Drives", name, "octopus emulated CiA 402 CSP drive"];
    let mut s = vec![strings.len() as u8];
    for st in strings {
        s.push(st.len() as u8);
        s.extend(st.as_bytes());
    }
    push_category(&mut w, category::STRINGS, s);

    let mut general = vec![0u8; 32];
    general[0] = 1; // group string
    general[2] = 2; // order string (ethercrab's device name)
    general[3] = 3; // name string
    general[5] = 0x01 | 0x04 | 0x08; // CoE: SDO, PDO assign, PDO configuration
    general[9] = 1; // one CiA 402 (DS402) channel
    general[14] = 0x11; // ports 0 and 1: MII
    push_category(&mut w, category::GENERAL, general);

    // FMMU usage: outputs, inputs, sync manager status.
    push_category(&mut w, category::FMMU, vec![0x01, 0x02, 0x03, 0xFF]);

    let mut sms = Vec::new();
    for (start, len, control, kind) in [
        (
            layout::MBX_OUT_ADDR,
            layout::MBX_SIZE,
            layout::SM_CONTROL_MBX_OUT,
            1u8,
        ),
        (
            layout::MBX_IN_ADDR,
            layout::MBX_SIZE,
            layout::SM_CONTROL_MBX_IN,
            2,
        ),
        (layout::OUTPUTS_ADDR, 0, layout::SM_CONTROL_OUTPUTS, 3),
        (layout::INPUTS_ADDR, 0, layout::SM_CONTROL_INPUTS, 4),
    ] {
        sms.extend(start.to_le_bytes());
        sms.extend(len.to_le_bytes());
        sms.push(control);
        sms.push(0);
        sms.push(0x01); // enable
        sms.push(kind);
    }
    push_category(&mut w, category::SYNC_MANAGER, sms);

    push_category(
        &mut w,
        category::TX_PDO,
        pdo_bytes(&SiiPdo {
            index: 0x1A00,
            sync_manager: 3,
            entries: default_tx,
        }),
    );
    push_category(
        &mut w,
        category::RX_PDO,
        pdo_bytes(&SiiPdo {
            index: 0x1600,
            sync_manager: 2,
            entries: default_rx,
        }),
    );
    w.push(category::END);
    w.push(0);
    w.resize(1024, 0xFFFF); // 16 kbit
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_follows_the_crc8_definition() {
        // Empty input leaves the initial value; one zero byte runs 8
        // shift/xor rounds of polynomial 0x07 from 0xFF (computed below
        // independently of the function's loop structure).
        assert_eq!(config_checksum(&[]), 0xFF);
        // One zero byte: 0xFF shifted through 8 rounds of poly 0x07.
        let mut crc: u8 = 0xFF;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x07
            } else {
                crc << 1
            };
        }
        assert_eq!(config_checksum(&[0]), crc);
    }

    #[test]
    fn identity_and_categories_sit_where_etg2010_puts_them() {
        let w = build_image(
            Identity::EMULATED,
            7,
            "OCT-CSP",
            &[(0x6040, 0, 16)],
            &[(0x6041, 0, 16)],
        );
        assert_eq!(w[4], 7);
        assert_eq!(w[0x08] as u32 | (w[0x09] as u32) << 16, 0x4F43);
        assert_eq!(w[0x0A] as u32 | (w[0x0B] as u32) << 16, 0x0402);
        assert_eq!(w[0x1C], 4);
        // Walk the categories from word 0x40 to the end marker.
        let mut at = 0x40;
        let mut kinds = Vec::new();
        while w[at] != category::END {
            kinds.push(w[at]);
            at += 2 + w[at + 1] as usize;
        }
        assert_eq!(kinds, [10, 30, 40, 41, 50, 51]);
        // The strings category starts with the count and the first string.
        let strings: Vec<u8> = w[0x42..0x4A].iter().flat_map(|x| x.to_le_bytes()).collect();
        assert_eq!(strings[0], 3);
        assert_eq!(&strings[1..8], b"\x06Drives");
    }
}
