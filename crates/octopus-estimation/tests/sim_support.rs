//! Test rig shared by the `sim_*` tests and `examples/experiment_5_1.rs`: the
//! simulated Octopus III driven by scripted foot motions (controller IK, no
//! gait), with one or more force estimators fed from the same bus feedback.
//!
//! Included with `#[path]` by its users; compiled alone it is an empty test
//! binary.
#![allow(dead_code)]

use octopus_bus::cia402::{Cia402State, Enabler};
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand, OperationMode};
use octopus_estimation::{
    CalibrationStatus, ContactEstimation, ContactEvent, EstimationConfig, EstimatorInput,
    ForceEstimator, LegContact,
};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;
use octopus_sim::{GroundTruth, STANDING_FEET_BODY_M, Scenario, SimRobot};

/// Leg names by index, as in the paper (legs 1–6).
pub const LEG_NAMES: [&str; 6] = ["LF", "LM", "LR", "RF", "RM", "RR"];

/// The paper's swing speed (m/s).
pub const SWING_SPEED_M_S: f64 = 0.05;
/// Acceleration of the scripted moves (m/s²).
pub const MOVE_ACCEL_M_S2: f64 = 0.5;

/// The simulated robot, enabled and holding body-frame foot targets, with
/// the estimator under test (`sensing`) and optional extra estimators fed
/// the same feedback (for comparisons within one run).
pub struct Rig {
    /// The robot description (controller side).
    pub desc: RobotDescription,
    /// The plant.
    pub sim: SimRobot,
    /// Estimator + detector under test.
    pub sensing: ContactEstimation,
    /// More estimators on the same feedback.
    pub extra: Vec<ForceEstimator>,
    /// Foot targets in the body frame (m).
    pub feet: [Vec3; 6],
    enablers: [Enabler; AXIS_COUNT],
    feedback: BusFeedback,
    /// Cycles run since the estimators started (index of the next cycle).
    pub cycle: u64,
    /// Events of the last cycle.
    pub last_events: Vec<ContactEvent>,
    /// Every event since the estimators started.
    pub events: Vec<ContactEvent>,
}

/// Truth and estimate of one cycle, for observers.
pub struct Sample<'a> {
    /// Cycle index (same as the estimate's).
    pub cycle: u64,
    /// The plant's truth at the end of the cycle.
    pub truth: &'a GroundTruth,
    /// The main estimator's output.
    pub estimate: &'a octopus_estimation::ForceEstimate,
    /// Events of this cycle.
    pub events: &'a [ContactEvent],
    /// The extra estimators' outputs.
    pub extra: Vec<&'a octopus_estimation::ForceEstimate>,
}

impl Rig {
    /// The robot in `scenario`, drives enabled, standing 0.3 s at the standing
    /// pose; then the estimators start (filters from the first sample) with
    /// every leg marked standing.
    pub fn new(scenario: &Scenario, config: &EstimationConfig, extra: &[EstimationConfig]) -> Rig {
        let desc = RobotDescription::octopus3();
        let sim = SimRobot::new(&desc, scenario).expect("simulator builds");
        let sensing = ContactEstimation::new(&desc, config).expect("valid estimation config");
        let extra = extra
            .iter()
            .map(|c| ForceEstimator::new(&desc, c).expect("valid estimation config"))
            .collect();
        let mut rig = Rig {
            desc,
            sim,
            sensing,
            extra,
            feet: STANDING_FEET_BODY_M.map(Vec3::from),
            enablers: [Enabler::new(); AXIS_COUNT],
            feedback: BusFeedback::default(),
            cycle: 0,
            last_events: Vec::new(),
            events: Vec::new(),
        };
        for _ in 0..300 {
            rig.exchange();
        }
        assert!(
            rig.feedback
                .axes
                .iter()
                .all(|a| a.status_word.state() == Cia402State::OperationEnabled),
            "every drive enabled"
        );
        for leg in 0..6 {
            rig.sensing.detector.set_state(
                leg,
                LegContact {
                    touchdown: true,
                    obstacle: false,
                },
            );
        }
        rig
    }

    fn exchange(&mut self) {
        let ik = self
            .desc
            .body_kinematics()
            .inverse(&self.feet)
            .expect("scripted feet stay in the workspace");
        let mut cmds = [DriveCommand::default(); AXIS_COUNT];
        for (i, cmd) in cmds.iter_mut().enumerate() {
            let step = self.enablers[i].step(self.feedback.axes[i].status_word);
            *cmd = DriveCommand {
                target_position_m: ik[i / 3].lengths_m[i % 3],
                control_word: step.control_word,
                mode: OperationMode::CyclicSyncPosition,
            };
        }
        self.sim
            .exchange(&cmds, &mut self.feedback)
            .expect("sim exchange");
    }

    /// One cycle: targets, exchange, every estimator.
    pub fn step(&mut self) {
        self.exchange();
        let input = EstimatorInput::from_bus(&self.feedback);
        let (est, events) = self.sensing.update(&input).expect("estimate");
        assert_eq!(est.cycle, self.cycle);
        self.last_events.clear();
        self.last_events.extend(events.iter().copied());
        self.events.extend(events.iter().copied());
        for e in &mut self.extra {
            e.update(&input).expect("estimate");
        }
        self.cycle += 1;
    }

    /// The last cycle, for observers.
    pub fn sample(&self) -> Sample<'_> {
        Sample {
            cycle: self.cycle - 1,
            truth: self.sim.ground_truth(),
            estimate: self.sensing.estimator.estimate(),
            events: &self.last_events,
            extra: self.extra.iter().map(|e| e.estimate()).collect(),
        }
    }

    /// Holds the targets for `cycles` cycles.
    pub fn hold(&mut self, cycles: usize, observe: &mut dyn FnMut(&Sample)) {
        for _ in 0..cycles {
            self.step();
            observe(&self.sample());
        }
    }

    /// Moves the feet of `legs` along straight lines by `delta` (body frame)
    /// with a trapezoidal profile (`speed`, [`MOVE_ACCEL_M_S2`]). A leg for
    /// which `stop(sample, leg)` returns true keeps its target from then on
    /// (a gait stopping on a contact event). Returns the legs that were
    /// stopped, with the cycle.
    pub fn move_feet(
        &mut self,
        legs: &[usize],
        delta: Vec3,
        speed: f64,
        stop: &mut dyn FnMut(&Sample, usize) -> bool,
        observe: &mut dyn FnMut(&Sample),
    ) -> Vec<(usize, u64)> {
        let start = self.feet;
        let profile = Trapezoid::new(delta.norm(), speed, MOVE_ACCEL_M_S2);
        let dir = delta.normalize();
        let mut moving: Vec<usize> = legs.to_vec();
        let mut stopped = Vec::new();
        let n = (profile.duration_s() * 1000.0).ceil() as usize;
        for k in 1..=n {
            let s = profile.position(k as f64 * 1e-3);
            for &leg in &moving {
                self.feet[leg] = start[leg] + dir * s;
            }
            self.step();
            let sample = self.sample();
            observe(&sample);
            moving.retain(|&leg| {
                if stop(&sample, leg) {
                    stopped.push((leg, sample.cycle));
                    false
                } else {
                    true
                }
            });
            if moving.is_empty() {
                break;
            }
        }
        stopped
    }

    /// Averages the calibration reference now; panics naming the status if it
    /// does not complete.
    pub fn calibrate(&mut self, cycles: u32) {
        self.sensing
            .estimator
            .start_calibration_cycles(cycles)
            .expect("cycles > 0");
        for e in &mut self.extra {
            e.start_calibration_cycles(cycles).expect("cycles > 0");
        }
        self.hold(cycles as usize, &mut |_| {});
        assert_eq!(
            self.sensing.estimator.calibration_status(),
            &CalibrationStatus::Complete,
            "calibration at rest"
        );
        for e in &self.extra {
            assert_eq!(e.calibration_status(), &CalibrationStatus::Complete);
        }
    }
}

/// A rest-to-rest move: constant acceleration, cruise, constant deceleration.
#[derive(Debug, Clone, Copy)]
pub struct Trapezoid {
    distance_m: f64,
    speed_m_s: f64,
    accel_m_s2: f64,
    t_acc_s: f64,
    t_cruise_s: f64,
}

impl Trapezoid {
    /// Over `distance_m` at up to `speed_m_s`, `accel_m_s2`.
    pub fn new(distance_m: f64, speed_m_s: f64, accel_m_s2: f64) -> Self {
        let mut t_acc = speed_m_s / accel_m_s2;
        let mut v = speed_m_s;
        if accel_m_s2 * t_acc * t_acc > distance_m {
            t_acc = (distance_m / accel_m_s2).sqrt();
            v = accel_m_s2 * t_acc;
        }
        let t_cruise = (distance_m - accel_m_s2 * t_acc * t_acc) / v;
        Trapezoid {
            distance_m,
            speed_m_s: v,
            accel_m_s2,
            t_acc_s: t_acc,
            t_cruise_s: t_cruise.max(0.0),
        }
    }

    /// Total time (s).
    pub fn duration_s(&self) -> f64 {
        2.0 * self.t_acc_s + self.t_cruise_s
    }

    /// Distance covered at `t` (m).
    pub fn position(&self, t: f64) -> f64 {
        let (ta, tc, a, v) = (
            self.t_acc_s,
            self.t_cruise_s,
            self.accel_m_s2,
            self.speed_m_s,
        );
        if t <= 0.0 {
            0.0
        } else if t < ta {
            0.5 * a * t * t
        } else if t < ta + tc {
            0.5 * a * ta * ta + v * (t - ta)
        } else if t < 2.0 * ta + tc {
            let r = 2.0 * ta + tc - t;
            self.distance_m - 0.5 * a * r * r
        } else {
            self.distance_m
        }
    }
}

/// One load step of experiment 5.1.
#[derive(Debug, Clone, Copy)]
pub struct LoadStep {
    /// Load applied by the simulator (N), along world −y.
    pub applied_n: f64,
    /// Mean estimated force along the load (N) after calibration.
    pub estimated_n: f64,
    /// Mean true force the environment applies to the foot along the load (N).
    pub truth_n: f64,
}

/// Load steps of the paper's Fig. 10 range.
pub const LOADS_N: [f64; 7] = [0.0, 100.0, 200.0, 300.0, 400.0, 500.0, 600.0];

/// Height the loaded foot is lifted by (m).
pub const LOAD_LIFT_M: f64 = 0.10;
/// Settling after each load change before averaging (cycles).
pub const LOAD_SETTLE_CYCLES: usize = 400;
/// Cycles averaged per load step.
pub const LOAD_AVERAGE_CYCLES: usize = 200;

/// Experiment 5.1 for one leg: the robot stands on the other five, leg `leg`
/// lifted by [`LOAD_LIFT_M`] and at rest; the reference is captured there at
/// 0 N; then each load of `loads_n` hangs from the foot (world −y) and the
/// estimate along the load is averaged.
///
/// A load hung from a foot on the ground would go straight into the ground:
/// the force on the foot (contact + load) stays what the body's statics
/// gives the leg, so the leg sees no change. Lifted, the foot carries the load.
pub fn experiment_5_1(leg: usize, loads_n: &[f64], config: &EstimationConfig) -> Vec<LoadStep> {
    let scenario = Scenario::builtin("flat").expect("built-in scenario");
    let mut rig = Rig::new(&scenario, config, &[]);
    rig.move_feet(
        &[leg],
        Vec3::new(0.0, LOAD_LIFT_M, 0.0),
        SWING_SPEED_M_S,
        &mut |_, _| false,
        &mut |_| {},
    );
    rig.hold(500, &mut |_| {});
    assert!(
        !rig.sim.ground_truth().feet[leg].in_contact,
        "leg {} lifted",
        leg + 1
    );
    rig.calibrate(config.calibration.cycles);
    let mut steps = Vec::new();
    for &load in loads_n {
        rig.sim
            .set_foot_external_force(leg, Vec3::new(0.0, -load, 0.0))
            .expect("leg index");
        rig.hold(LOAD_SETTLE_CYCLES, &mut |_| {});
        let (mut est, mut truth) = (0.0, 0.0);
        rig.hold(LOAD_AVERAGE_CYCLES, &mut |s| {
            // The load direction (world −y) in the body frame.
            let down_body = s
                .truth
                .body_pose
                .rotation
                .inverse_transform_vector(&Vec3::new(0.0, -1.0, 0.0));
            est += s.estimate.legs[leg].force_along(&down_body);
            truth += s.truth.feet[leg].total_force_body_n.dot(&down_body);
            assert!(
                !s.truth.feet[leg].in_contact,
                "loaded foot stays in the air"
            );
        });
        let n = LOAD_AVERAGE_CYCLES as f64;
        steps.push(LoadStep {
            applied_n: load,
            estimated_n: est / n,
            truth_n: truth / n,
        });
    }
    steps
}
