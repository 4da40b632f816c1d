//! The drive backends the daemon can run on.

use octopus_bus::{AXIS_COUNT, BusError, BusFeedback, DriveBus, DriveCommand};
use octopus_sim::SimRobot;
use octopus_telemetry::TruthRecord;

/// A backend: the simulated robot (default) or a real bus.
pub enum Backend {
    /// The built-in simulated Octopus III.
    Sim(Box<SimRobot>),
    /// Any other bus (EtherCAT), without ground truth.
    Bus(Box<dyn DriveBus + Send>),
}

impl Backend {
    /// One exchange. A cycle the bus rode through on its last feedback
    /// (`DriveBus::feedback_fresh` false) is [`BusError::RiddenThrough`]
    /// here: the controller must know the reading is stale, and it applies
    /// its own bus-fault budget to such cycles like to any bad cycle.
    pub fn exchange(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &mut BusFeedback,
    ) -> Result<(), BusError> {
        match self {
            Backend::Sim(s) => s.exchange(commands, feedback),
            Backend::Bus(b) => {
                b.exchange(commands, feedback)?;
                if b.feedback_fresh() {
                    Ok(())
                } else {
                    Err(BusError::RiddenThrough)
                }
            }
        }
    }

    /// Control period (s).
    pub fn cycle_period_s(&self) -> f64 {
        match self {
            Backend::Sim(s) => s.cycle_period_s(),
            Backend::Bus(b) => b.cycle_period_s(),
        }
    }

    /// Move of the next wake-up the bus asks for (ns; see
    /// `DriveBus::cycle_correction_ns`): 0 for the simulation.
    pub fn cycle_correction_ns(&mut self, wake_latency_ns: u64) -> i64 {
        match self {
            Backend::Sim(_) => 0,
            Backend::Bus(b) => b.cycle_correction_ns(wake_latency_ns),
        }
    }

    /// Ground truth of the last cycle, when simulated (no allocation).
    pub fn truth(&self) -> Option<TruthRecord> {
        let Backend::Sim(s) = self else {
            return None;
        };
        let t = s.ground_truth();
        let mut r = TruthRecord::default();
        for (i, f) in t.feet.iter().enumerate() {
            r.foot_force_n[i] = f.total_force_body_n.into();
            r.contact[i] = if f.on_box_side {
                3
            } else if f.on_box_top {
                2
            } else if f.on_ground {
                1
            } else {
                0
            };
            r.foot_position_world_m[i] = f.position_world_m.into();
        }
        r.body_position_m = t.body_pose.position_m.into();
        // Roll about the body's z, pitch about its x, yaw about the world y
        // (the record's convention; nalgebra's euler_angles are about x, y, z).
        r.body_rpy_rad = t.body_attitude_rad();
        Some(r)
    }
}
