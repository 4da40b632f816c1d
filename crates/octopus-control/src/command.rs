//! What the controller consumes and reports besides the drives: the
//! operator's commands (already parsed and range-checked), its refusals, and
//! the snapshot of its state for status replies. Everything is `Copy`: it
//! crosses threads through preallocated wait-free rings without allocating.

/// A command for the loop, already parsed and range-checked by the server.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlCommand {
    /// Enable all drives, holding the current position.
    Enable,
    /// Disable all drives (only when resting at home or on the ground).
    Disable,
    /// Move the legs to home (minimum strokes).
    Home,
    /// Stand up from home.
    Stand,
    /// Sit down to home.
    Sit,
    /// Walk tripod steps.
    Walk {
        /// Number of steps.
        steps: u32,
        /// Stride (m), `None` for the gait's default.
        stride_m: Option<f64>,
        /// Heading in the horizontal plane (rad, 0 = forward, +π/2 = left:
        /// the gait walks along (−sin h, 0, −cos h) in the body frame).
        heading_rad: f64,
    },
    /// Turn in place (rad, positive = left).
    Turn {
        /// Angle (rad).
        angle_rad: f64,
    },
    /// Finish the current step, stand on all six legs.
    Stop,
    /// Quick stop every drive now.
    Estop,
    /// Clear a fault whose cause is gone.
    ResetFault,
    /// Capture the estimator's bias reference.
    Calibrate,
    /// The operator link was lost (deadman): finish the step and stop.
    LinkLost,
}

/// Why the loop refused a command (static text only: the loop does not allocate).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    /// The mode the daemon was in.
    pub mode: &'static str,
    /// What is wrong.
    pub reason: &'static str,
}

/// The force estimator's calibration, as the loop reports it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CalibrationInfo {
    /// No calibration applied.
    #[default]
    None,
    /// Averaging the reference.
    Capturing {
        /// Cycles done.
        captured: u32,
        /// Cycles to average.
        target: u32,
    },
    /// A calibration is applied: its bias per leg and actuator (N).
    Applied {
        /// Cycles averaged.
        cycles: u32,
        /// Bias per leg (0–5) and actuator (N).
        bias_actuator_n: [[f64; 3]; 6],
    },
    /// The last capture failed (the robot moved).
    Failed,
}

/// The loop's state for status replies and live views, published every few cycles.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Snapshot {
    /// Cycle number.
    pub cycle: u64,
    /// Control time (s).
    pub time_s: f64,
    /// Mode name.
    pub mode: &'static str,
    /// Gait phase name per leg.
    pub legs: [&'static str; 6],
    /// Motion in progress.
    pub motion: Option<&'static str>,
    /// Fault cause.
    pub fault: Option<&'static str>,
    /// Axis (0–17) or leg the fault names, if any.
    pub fault_where: Option<u8>,
    /// Steps completed in the current walk.
    pub steps_done: u32,
    /// Why the gait last aborted or halted, kept until the next command.
    pub gait_halt: Option<octopus_gait::HaltReason>,
    /// Estimated vertical force per foot (N).
    pub force_y_n: [f64; 6],
    /// Calibration state.
    pub calibration: CalibrationInfo,
    /// True body position (simulation only).
    pub body_position_m: Option<[f64; 3]>,
    /// The loop has finished (shut down).
    pub finished: bool,
}
