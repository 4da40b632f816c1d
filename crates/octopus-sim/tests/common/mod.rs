//! A trivial controller for the tests: walks every drive to operation
//! enabled with the CiA 402 enabler and holds position targets.
#![allow(dead_code)]

use nalgebra::Vector3;
use octopus_bus::cia402::{Enabler, StatusWord};
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand, OperationMode};
use octopus_robot::RobotDescription;
use octopus_sim::{STANDING_FEET_BODY_M, Scenario, SimRobot};

/// The standing-pose actuator lengths from the controller's own IK (choosing
/// targets with it is fine; the plant's physics does not use it).
pub fn standing_targets(desc: &RobotDescription) -> [f64; AXIS_COUNT] {
    let feet = STANDING_FEET_BODY_M.map(Vector3::from);
    let ik = desc.body_kinematics().inverse(&feet).expect("standing pose reachable");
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
}

impl Holder {
    pub fn new(targets: [f64; AXIS_COUNT]) -> Self {
        Holder {
            enablers: [Enabler::new(); AXIS_COUNT],
            targets,
            feedback: BusFeedback::default(),
        }
    }

    /// One cycle: control words from the enablers, the held targets.
    pub fn step(&mut self, bus: &mut impl DriveBus) {
        let mut cmds = [DriveCommand::default(); AXIS_COUNT];
        for i in 0..AXIS_COUNT {
            let status: StatusWord = self.feedback.axes[i].status_word;
            let s = self.enablers[i].step(status);
            cmds[i] = DriveCommand {
                target_position_m: self.targets[i],
                control_word: s.control_word,
                mode: OperationMode::CyclicSyncPosition,
            };
        }
        bus.exchange(&cmds, &mut self.feedback).expect("sim exchange");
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
