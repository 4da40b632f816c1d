//! The CoE object dictionary of an emulated drive: entries with their
//! access rights and whether they can be mapped into a PDO.

use std::collections::BTreeMap;

/// SDO abort codes (ETG1000.6 table 41, CiA 301).
pub mod abort {
    /// Toggle bit not alternated.
    pub const TOGGLE: u32 = 0x0503_0000;
    /// Client/server command specifier not valid or unknown.
    pub const COMMAND: u32 = 0x0504_0001;
    /// Unsupported access to an object (e.g. complete access).
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    /// Attempt to write a read-only object.
    pub const READ_ONLY: u32 = 0x0601_0002;
    /// Object does not exist.
    pub const NO_OBJECT: u32 = 0x0602_0000;
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: u32 = 0x0604_0041;
    /// Number and length of mapped objects exceed the PDO length.
    pub const PDO_TOO_LONG: u32 = 0x0604_0042;
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH: u32 = 0x0607_0010;
    /// Sub-index does not exist.
    pub const NO_SUBINDEX: u32 = 0x0609_0011;
    /// Value range of parameter exceeded.
    pub const VALUE_RANGE: u32 = 0x0609_0030;
    /// Data cannot be transferred because of the present device state.
    pub const DEVICE_STATE: u32 = 0x0800_0022;
}

/// Who may write an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only.
    Ro,
    /// Read/write in any state.
    Rw,
    /// Writable only in PRE-OP (communication and mapping objects).
    RwPreOp,
}

/// One object dictionary entry.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Current value, little-endian.
    pub data: Vec<u8>,
    /// Write access.
    pub access: Access,
    /// May be mapped into a PDO.
    pub mappable: bool,
}

/// The dictionary, keyed by (index, sub-index).
#[derive(Debug, Clone, Default)]
pub struct ObjectDictionary {
    entries: BTreeMap<(u16, u8), Entry>,
}

impl ObjectDictionary {
    /// Adds or replaces an entry.
    pub fn insert(&mut self, index: u16, sub: u8, data: &[u8], access: Access, mappable: bool) {
        self.entries.insert(
            (index, sub),
            Entry {
                data: data.to_vec(),
                access,
                mappable,
            },
        );
    }

    /// The entry at (index, sub).
    pub fn get(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.entries.get(&(index, sub))
    }

    /// Whether any sub-index of `index` exists.
    pub fn has_object(&self, index: u16) -> bool {
        self.entries
            .range((index, 0)..=(index, 255))
            .next()
            .is_some()
    }

    /// Overwrites a value in place, keeping its length; the application's
    /// own updates (status word, actual values) go through here.
    pub fn set(&mut self, index: u16, sub: u8, data: &[u8]) {
        if let Some(e) = self.entries.get_mut(&(index, sub)) {
            let n = e.data.len().min(data.len());
            e.data[..n].copy_from_slice(&data[..n]);
        }
    }

    /// Writes a raw value (no access check): for the PDO exchange.
    pub fn raw_mut(&mut self, index: u16, sub: u8) -> Option<&mut Vec<u8>> {
        self.entries.get_mut(&(index, sub)).map(|e| &mut e.data)
    }

    /// Reads a u16 value.
    pub fn u16(&self, index: u16, sub: u8) -> u16 {
        self.get(index, sub)
            .map(|e| {
                let mut b = [0u8; 2];
                let n = e.data.len().min(2);
                b[..n].copy_from_slice(&e.data[..n]);
                u16::from_le_bytes(b)
            })
            .unwrap_or(0)
    }

    /// Reads a u32 value.
    pub fn u32(&self, index: u16, sub: u8) -> u32 {
        self.get(index, sub)
            .map(|e| {
                let mut b = [0u8; 4];
                let n = e.data.len().min(4);
                b[..n].copy_from_slice(&e.data[..n]);
                u32::from_le_bytes(b)
            })
            .unwrap_or(0)
    }

    /// Reads a u8 value.
    pub fn u8(&self, index: u16, sub: u8) -> u8 {
        self.get(index, sub)
            .and_then(|e| e.data.first().copied())
            .unwrap_or(0)
    }
}
