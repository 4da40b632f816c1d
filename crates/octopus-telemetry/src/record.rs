//! The fixed-size per-cycle record (plain data, `Copy`, no heap).

/// Drive axes per record.
pub const AXES: usize = 18;
/// Legs per record.
pub const LEGS: usize = 6;
/// Events one cycle can carry; more are counted in `events_lost`.
pub const MAX_EVENTS: usize = 8;

/// One event of a cycle (contact detected, gait reaction, fault, …).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRecord {
    /// Leg number 1–6, or 0 for a robot-wide event.
    pub leg: u8,
    /// What happened, e.g. `"touchdown"`, `"obstacle"`, `"retry"`, `"drive_fault"`.
    pub kind: &'static str,
    /// A number that goes with it (force in N, axis index, …), or 0.
    pub value: f64,
}

impl Default for EventRecord {
    fn default() -> Self {
        EventRecord {
            leg: 0,
            kind: "",
            value: 0.0,
        }
    }
}

/// The simulator's ground truth for a cycle (absent on the real robot).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthRecord {
    /// True force of the environment on each foot, body frame (N).
    pub foot_force_n: [[f64; 3]; LEGS],
    /// True contact per foot: 0 none, 1 ground, 2 box top, 3 box side.
    pub contact: [u8; LEGS],
    /// Body origin in the world (m).
    pub body_position_m: [f64; 3],
    /// Body roll (about z, right side up > 0), pitch (about x, nose up > 0),
    /// yaw (about the world y) (rad): R_WB = Ry(yaw)·Rx(pitch)·Rz(roll).
    pub body_rpy_rad: [f64; 3],
    /// True foot positions in the world (m).
    pub foot_position_world_m: [[f64; 3]; LEGS],
}

/// The controller's body attitude and support estimate for a cycle (no IMU:
/// from the foot forces and the stance feet; see `octopus_estimation`'s
/// attitude module). Same angle convention as [`TruthRecord::body_rpy_rad`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeRecord {
    /// Estimated body roll, pitch, yaw (rad).
    pub rpy_rad: [f64; 3],
    /// Estimated terrain roll and pitch under the robot (rad, yaw-aligned
    /// level frame).
    pub terrain_rp_rad: [f64; 2],
    /// Body origin's height above the stance feet's plane (m).
    pub height_above_support_m: f64,
    /// Stance feet used (bit i = leg i + 1).
    pub stance_mask: u8,
    /// Bit 0: the force sum corrected this cycle; bit 1: the support plane
    /// is valid.
    pub flags: u8,
}

/// Everything logged for one control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleRecord {
    /// Cycle number since start (contiguous).
    pub cycle: u64,
    /// Control time since start (s).
    pub time_s: f64,
    /// Target actuator lengths sent (m).
    pub target_position_m: [f64; AXES],
    /// Actual actuator lengths (m).
    pub position_m: [f64; AXES],
    /// Actual actuator velocities (m/s).
    pub velocity_m_s: [f64; AXES],
    /// Motor currents (A).
    pub current_a: [f64; AXES],
    /// CiA 402 status words.
    pub status_word: [u16; AXES],
    /// Measured feet (forward kinematics), body frame (m).
    pub foot_position_m: [[f64; 3]; LEGS],
    /// Foot targets of the gait, body frame (m).
    pub foot_target_m: [[f64; 3]; LEGS],
    /// Estimated force of the environment on each foot, body frame (N).
    pub foot_force_n: [[f64; 3]; LEGS],
    /// Detector state per leg: bit 0 touchdown, bit 1 obstacle.
    pub contact: [u8; LEGS],
    /// Gait phase code per leg (see the gait crate).
    pub leg_phase: [u8; LEGS],
    /// Events of this cycle (`event_count` valid).
    pub events: [EventRecord; MAX_EVENTS],
    /// Number of valid entries in `events`.
    pub event_count: u8,
    /// Events that did not fit this cycle.
    pub events_lost: u8,
    /// Daemon mode code.
    pub mode: u8,
    /// Active fault code, 0 when none.
    pub fault: u16,
    /// How late the loop woke up (µs).
    pub wake_latency_us: f32,
    /// Compute time of the cycle (µs).
    pub compute_us: f32,
    /// Overruns since start.
    pub overruns: u32,
    /// Records dropped before this one because the ring was full.
    pub dropped: u64,
    /// Simulator ground truth, when simulated.
    pub truth: Option<TruthRecord>,
    /// Body attitude and support estimate.
    pub attitude: AttitudeRecord,
}

impl CycleRecord {
    /// Adds an event; counts it in `events_lost` when the record is full.
    pub fn push_event(&mut self, event: EventRecord) {
        if (self.event_count as usize) < MAX_EVENTS {
            self.events[self.event_count as usize] = event;
            self.event_count += 1;
        } else {
            self.events_lost = self.events_lost.saturating_add(1);
        }
    }

    /// The valid events.
    pub fn events(&self) -> &[EventRecord] {
        &self.events[..self.event_count as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_beyond_capacity_are_counted_not_lost_silently() {
        let mut r = CycleRecord::default();
        for i in 0..MAX_EVENTS + 3 {
            r.push_event(EventRecord {
                leg: 1,
                kind: "touchdown",
                value: i as f64,
            });
        }
        assert_eq!(r.events().len(), MAX_EVENTS);
        assert_eq!(r.events_lost, 3);
        assert_eq!(r.events()[MAX_EVENTS - 1].value, (MAX_EVENTS - 1) as f64);
    }
}
