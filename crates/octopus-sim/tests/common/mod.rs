//! A trivial controller for the tests: walks every drive to operation
//! enabled with the CiA 402 enabler and holds position targets.
#![allow(dead_code)]

use nalgebra::Vector3;
use octopus_bus::cia402::{Cia402State, ControlWord, Enabler, StatusWord};
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand, OperationMode};
use octopus_robot::RobotDescription;
use octopus_sim::{STANDING_FEET_BODY_M, Scenario, SimRobot};

/// The standing-pose actuator lengths from the controller's own IK (choosing
/// targets with it is fine; the plant's physics does not use it).
pub fn standing_targets(desc: &RobotDescription) -> [f64; AXIS_COUNT] {
    let feet = STANDING_FEET_BODY_M.map(Vector3::from);
    let ik = desc
        .body_kinematics()
        .inverse(&feet)
        .expect("standing pose reachable");
    let mut t = [0.0; AXIS_COUNT];
    for (i, s) in ik.iter().enumerate() {
        for k in 0..3 {
            t[3 * i + k] = s.lengths_m[k];
        }
    }
    t
}

/// Enables and holds.
pub struct Holder {
    pub enablers: [Enabler; AXIS_COUNT],
    pub targets: [f64; AXIS_COUNT],
    pub feedback: BusFeedback,
    /// Reset faulted drives (the enabler's default); off to watch a fault stay.
    pub auto_reset: bool,
}

impl Holder {
    pub fn new(targets: [f64; AXIS_COUNT]) -> Self {
        Holder {
            enablers: [Enabler::new(); AXIS_COUNT],
            targets,
            feedback: BusFeedback::default(),
            auto_reset: true,
        }
    }

    /// One cycle: control words from the enablers, the held targets.
    pub fn step(&mut self, bus: &mut impl DriveBus) {
        self.try_step(bus).expect("sim exchange")
    }

    /// One cycle as [`Holder::step`], returning the bus result (lost frames).
    pub fn try_step(&mut self, bus: &mut impl DriveBus) -> Result<(), octopus_bus::BusError> {
        let mut cmds = [DriveCommand::default(); AXIS_COUNT];
        for (i, cmd) in cmds.iter_mut().enumerate() {
            let status: StatusWord = self.feedback.axes[i].status_word;
            let s = self.enablers[i].step(status);
            let faulted = matches!(
                status.state(),
                Cia402State::Fault | Cia402State::FaultReactionActive
            );
            let control_word = if faulted && !self.auto_reset {
                ControlWord::ENABLE_OPERATION
            } else {
                s.control_word
            };
            *cmd = DriveCommand {
                target_position_m: self.targets[i],
                control_word,
                mode: OperationMode::CyclicSyncPosition,
            };
        }
        bus.exchange(&cmds, &mut self.feedback)
    }

    pub fn run(&mut self, bus: &mut impl DriveBus, cycles: usize) {
        for _ in 0..cycles {
            self.step(bus);
        }
    }
}

pub fn robot(name: &str) -> (RobotDescription, SimRobot) {
    let desc = RobotDescription::octopus3();
    let sc = Scenario::builtin(name).expect("built-in scenario");
    let sim = SimRobot::new(&desc, &sc).expect("sim");
    (desc, sim)
}

/// A blind, scripted tripod gait in the body frame (no sensing): stance feet
/// move backward, swing feet forward on a lifted arc. Amplitudes ramp up over
/// the first cycle so the robot starts from the standing pose.
pub struct ScriptedGait {
    /// Step length (m).
    pub step_m: f64,
    /// Swing lift (m).
    pub lift_m: f64,
    /// Duration of one half-cycle (one tripod's swing) (s).
    pub half_period_s: f64,
}

impl ScriptedGait {
    /// Feet in B at time `t_s` (legs 1, 3, 5 swing first).
    pub fn feet_body(&self, t_s: f64) -> [Vector3<f64>; 6] {
        let ramp = (t_s / (2.0 * self.half_period_s)).min(1.0);
        let phase = t_s / self.half_period_s;
        let half = phase.floor() as i64;
        let tau = phase - half as f64; // progress in this half-cycle
        let mut feet = STANDING_FEET_BODY_M.map(Vector3::from);
        for (i, f) in feet.iter_mut().enumerate() {
            let tripod = if [0, 2, 4].contains(&i) { 0 } else { 1 };
            let swinging = (half % 2) as usize == tripod;
            // u runs -1 -> +1 in swing (foot moves forward, to -z), +1 -> -1 in stance.
            let s = (std::f64::consts::PI * tau).cos();
            let u = if swinging { -s } else { s };
            f.z -= 0.5 * self.step_m * ramp * u;
            if swinging {
                f.y += self.lift_m * ramp * (std::f64::consts::PI * tau).sin();
            }
        }
        feet
    }

    /// Actuator targets at time `t_s` (controller IK, used only to choose targets).
    pub fn targets(&self, desc: &RobotDescription, t_s: f64) -> [f64; AXIS_COUNT] {
        let ik = desc
            .body_kinematics()
            .inverse(&self.feet_body(t_s))
            .expect("gait stays in the workspace");
        let mut t = [0.0; AXIS_COUNT];
        for (i, s) in ik.iter().enumerate() {
            for k in 0..3 {
                t[3 * i + k] = s.lengths_m[k];
            }
        }
        t
    }
}
