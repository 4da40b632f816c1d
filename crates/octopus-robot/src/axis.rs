//! Naming of the 18 drive axes: leg 1–6 × actuator 1–3.

/// Number of drive axes (6 legs × 3 actuators).
pub const AXIS_COUNT: usize = 18;

/// One drive axis. Axis index = (leg − 1) · 3 + (actuator − 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct AxisId {
    /// Leg number 1–6.
    pub leg: u8,
    /// Actuator number 1–3.
    pub actuator: u8,
}

impl AxisId {
    /// The axis with index `index` (0–17).
    pub fn from_index(index: usize) -> Option<AxisId> {
        (index < AXIS_COUNT).then(|| AxisId {
            leg: (index / 3) as u8 + 1,
            actuator: (index % 3) as u8 + 1,
        })
    }

    /// Index 0–17 in the per-cycle arrays.
    pub fn index(self) -> usize {
        (self.leg as usize - 1) * 3 + self.actuator as usize - 1
    }

    /// All 18 axes in index order.
    pub fn all() -> impl Iterator<Item = AxisId> {
        (0..AXIS_COUNT).filter_map(AxisId::from_index)
    }
}

impl std::fmt::Display for AxisId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "leg {} actuator {}", self.leg, self.actuator)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trip_covers_all_axes() {
        let all: Vec<_> = AxisId::all().collect();
        assert_eq!(all.len(), AXIS_COUNT);
        for (i, a) in all.iter().enumerate() {
            assert_eq!(a.index(), i);
        }
        assert_eq!(
            AxisId::from_index(4),
            Some(AxisId {
                leg: 2,
                actuator: 2
            })
        );
        assert_eq!(AxisId::from_index(18), None);
    }
}
