//! Where each object sits in a drive's process image, from the configured
//! PDO mapping, and the conversion between that image and SI commands and
//! feedback.

use crate::config::{DriveProfile, EthercatConfig, PdoEntry};
use octopus_bus::cia402::StatusWord;
use octopus_bus::{DriveCommand, DriveFeedback};

/// Byte offsets of the objects the backend uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageLayout {
    /// Output image length (bytes).
    pub out_bytes: usize,
    /// Input image length (bytes).
    pub in_bytes: usize,
    control_word: usize,
    target: usize,
    mode: Option<usize>,
    status_word: usize,
    position: usize,
    velocity: Option<usize>,
    current: Option<(usize, u8)>,
    error_code: Option<usize>,
    counts_per_m: f64,
    current_scale: f64,
}

fn offsets(list: &[PdoEntry]) -> impl Iterator<Item = (PdoEntry, usize)> + '_ {
    list.iter().scan(0usize, |at, e| {
        let o = *at;
        *at += e.bits as usize / 8;
        Some((*e, o))
    })
}

fn find(list: &[PdoEntry], index: u16) -> Option<(usize, u8)> {
    offsets(list)
        .find(|(e, _)| e.index == index && e.sub == 0)
        .map(|(e, o)| (o, e.bits))
}

impl ImageLayout {
    /// The layout of `config`'s mapping, with `counts_per_m` scaling.
    /// Validation has guaranteed the required objects are mapped.
    pub fn new(config: &EthercatConfig, counts_per_m: f64) -> Self {
        Self::build(
            &config.rx_pdo,
            &config.tx_pdo,
            config.current_source,
            config.current_scale_a_per_unit,
            counts_per_m,
        )
    }

    /// The layout of one drive's `profile` (its drive model's mapping and
    /// scales); `default_counts_per_m` where the profile has none.
    pub fn for_profile(profile: &DriveProfile, default_counts_per_m: f64) -> Self {
        Self::build(
            &profile.rx_pdo,
            &profile.tx_pdo,
            profile.current_source,
            profile.current_scale_a_per_unit,
            profile.counts_per_m.unwrap_or(default_counts_per_m),
        )
    }

    fn build(
        rx: &[PdoEntry],
        tx: &[PdoEntry],
        current_source: crate::config::CurrentSource,
        current_scale_a_per_unit: f64,
        counts_per_m: f64,
    ) -> Self {
        let req = |l: &[PdoEntry], i| find(l, i).map(|x| x.0).unwrap_or(0);
        ImageLayout {
            out_bytes: rx.iter().map(|e| e.bits as usize / 8).sum(),
            in_bytes: tx.iter().map(|e| e.bits as usize / 8).sum(),
            control_word: req(rx, 0x6040),
            target: req(rx, 0x607A),
            mode: find(rx, 0x6060).map(|x| x.0),
            status_word: req(tx, 0x6041),
            position: req(tx, 0x6064),
            velocity: find(tx, 0x606C).map(|x| x.0),
            current: find(tx, current_source.index()),
            error_code: find(tx, 0x603F).map(|x| x.0),
            counts_per_m,
            current_scale: current_scale_a_per_unit,
        }
    }

    /// Whether the current object is mapped (otherwise current reads 0).
    pub fn maps_current(&self) -> bool {
        self.current.is_some()
    }

    /// Whether mode of operation travels in the RxPDO (otherwise by SDO).
    pub fn maps_mode(&self) -> bool {
        self.mode.is_some()
    }

    /// Writes `c` into an output image; `offset_m` is the length at zero counts.
    pub fn encode(&self, c: &DriveCommand, offset_m: f64, out: &mut [u8]) {
        let counts = ((c.target_position_m - offset_m) * self.counts_per_m)
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        out[self.control_word..self.control_word + 2]
            .copy_from_slice(&c.control_word.0.to_le_bytes());
        out[self.target..self.target + 4].copy_from_slice(&counts.to_le_bytes());
        if let Some(m) = self.mode {
            out[m] = c.mode as i8 as u8;
        }
    }

    /// Reads an input image into SI feedback.
    pub fn decode(&self, inp: &[u8], offset_m: f64) -> DriveFeedback {
        let u16_at = |o: usize| u16::from_le_bytes([inp[o], inp[o + 1]]);
        let i32_at = |o: usize| i32::from_le_bytes([inp[o], inp[o + 1], inp[o + 2], inp[o + 3]]);
        DriveFeedback {
            position_m: i32_at(self.position) as f64 / self.counts_per_m + offset_m,
            velocity_m_s: self
                .velocity
                .map_or(0.0, |o| i32_at(o) as f64 / self.counts_per_m),
            current_a: self.current.map_or(0.0, |(o, bits)| {
                let raw = match bits {
                    16 => u16_at(o) as i16 as f64,
                    32 => i32_at(o) as f64,
                    _ => inp[o] as i8 as f64,
                };
                raw * self.current_scale
            }),
            status_word: StatusWord(u16_at(self.status_word)),
            error_code: self.error_code.map_or(0, u16_at),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use octopus_bus::OperationMode;
    use octopus_bus::cia402::ControlWord;

    #[test]
    fn default_layout_offsets_follow_the_mapping_order() {
        let c = EthercatConfig::default();
        let l = ImageLayout::new(&c, 22_937_600.0);
        assert_eq!((l.out_bytes, l.in_bytes), (7, 14));
        let mut out = [0u8; 7];
        l.encode(
            &DriveCommand {
                target_position_m: 0.8,
                control_word: ControlWord(0x000F),
                mode: OperationMode::CyclicSyncPosition,
            },
            0.0,
            &mut out,
        );
        // 0.8 m × 22 937 600 = 18 350 080 = 0x0118_0000.
        assert_eq!(out, [0x0F, 0x00, 0x00, 0x00, 0x18, 0x01, 0x08]);
        // Inputs: sw 0x1237, pos 17 203 200 (0.75 m), vel -229 376 (-0.01 m/s),
        // current -500 ‰ (-1.3 A), error 0.
        let mut inp = Vec::new();
        inp.extend(0x1237u16.to_le_bytes());
        inp.extend(17_203_200i32.to_le_bytes());
        inp.extend((-229_376i32).to_le_bytes());
        inp.extend((-500i16).to_le_bytes());
        inp.extend(0u16.to_le_bytes());
        let f = l.decode(&inp, 0.0);
        assert_eq!(f.status_word, StatusWord(0x1237));
        assert!((f.position_m - 0.75).abs() < 1e-12);
        assert!((f.velocity_m_s + 0.01).abs() < 1e-12);
        assert!((f.current_a + 1.3).abs() < 1e-12);
    }
}
