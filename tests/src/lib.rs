//! Harness for the end-to-end scenarios: the daemon's whole per-cycle path
//! (`octopus_control::Controller`: forward kinematics, force estimate,
//! contact detection, adaptive gait, inverse kinematics, limits) driving the
//! simulated robot (`octopus_sim::SimRobot`) cycle by cycle in-process, and
//! judged only by the simulator's ground truth, never by the controller's
//! belief.
//!
//! Every cycle [`Run::step`] records, from the truth: the number of feet the
//! terrain really pushes on (per side), the centre of mass's margin inside
//! the true support polygon, body roll, pitch and height, and every actuator
//! length against its stroke. The controller's events (`blocked_retry`,
//! `gait_touchdown`, ...) are kept with their cycle.
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand};
use octopus_control::ControlCommand;
use octopus_control::Controller;
use octopus_estimation::EstimationConfig;
use octopus_gait::{GaitConfig, GaitState, HaltReason};
use octopus_kinematics::{BodyPose, Vec3};
use octopus_robot::{RobotDescription, Side};
use octopus_sim::{GroundTruth, Scenario, SimRobot, Surface};
use octopus_telemetry::CycleRecord;

/// A foot counts as supporting when the terrain pushes on it with at least
/// this much vertical force (N): well above contact noise, well below a
/// leg's share of the weight.
pub const SUPPORT_FORCE_N: f64 = 50.0;

/// A foot counts as having hit a brick side when the side pushes on it
/// with at least this much force (N): a graze of the sphere against an
/// edge while it is lifted clear carries less.
pub const SIDE_HIT_FORCE_N: f64 = 150.0;

/// The workspace root (the parent of this package).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The estimator configuration the daemon loads by default
/// (`config/estimation.toml`).
pub fn default_estimation() -> EstimationConfig {
    let p = workspace_root().join("config/estimation.toml");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    EstimationConfig::from_toml_str(&text, &p).unwrap_or_else(|e| panic!("{e}"))
}

/// The gait configuration the daemon loads by default (`config/gait.toml`).
pub fn default_gait() -> GaitConfig {
    let p = workspace_root().join("config/gait.toml");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    GaitConfig::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// One controller event, with the cycle it happened in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// Controller cycle.
    pub cycle: u64,
    /// Leg 1–6, 0 for robot-wide.
    pub leg: u8,
    /// Event name (see `octopus_control::controller`).
    pub kind: &'static str,
    /// Event value.
    pub value: f64,
}

/// Ground-truth statistics over the monitored cycles.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Monitored cycles.
    pub cycles: u64,
    /// Fewest truly supporting feet in one cycle.
    pub min_support: usize,
    /// Fewest truly supporting left feet in one cycle.
    pub min_left: usize,
    /// Fewest truly supporting right feet in one cycle.
    pub min_right: usize,
    /// Smallest margin of the centre of mass inside the true support
    /// polygon (m; negative = outside).
    pub min_margin_m: f64,
    /// Largest |roll| (about the body's forward axis, rad).
    pub max_roll_rad: f64,
    /// Largest |pitch| (about the body's lateral axis, rad).
    pub max_pitch_rad: f64,
    /// Lowest body-origin height (m, world y).
    pub min_body_y_m: f64,
    /// Highest body-origin height (m, world y).
    pub max_body_y_m: f64,
    /// Worst actuator excursion outside its stroke (m; ≤ 0 = always inside),
    /// with its axis index.
    pub max_stroke_excess_m: (f64, usize),
    /// Per leg: cycles with a brick side pushing on the foot.
    pub side_hit_cycles: [u64; 6],
    /// Per leg: cycles supported mostly by a brick's edge or side (a foot
    /// that came down on the edge).
    pub edge_support_cycles: [u64; 6],
    /// Smallest estimated body-y force on a foot of the supporting tripod
    /// while the other tripod swings (N): the margin of the detector's
    /// lift-off threshold, below which the gait halts (support lost).
    pub min_stance_estimate_n: f64,
    /// Smallest true vertical force on a foot of the supporting tripod (N).
    pub min_stance_truth_n: f64,
    /// Per leg: number of distinct true touchdowns (air → support).
    pub touchdowns: [u32; 6],
    /// Per leg: cycles in the air (no support).
    pub air_cycles: [u64; 6],
}

impl Default for Stats {
    fn default() -> Self {
        Stats {
            cycles: 0,
            min_support: usize::MAX,
            min_left: usize::MAX,
            min_right: usize::MAX,
            min_margin_m: f64::INFINITY,
            max_roll_rad: 0.0,
            max_pitch_rad: 0.0,
            min_body_y_m: f64::INFINITY,
            max_body_y_m: f64::NEG_INFINITY,
            max_stroke_excess_m: (f64::NEG_INFINITY, 0),
            side_hit_cycles: [0; 6],
            edge_support_cycles: [0; 6],
            min_stance_estimate_n: f64::INFINITY,
            min_stance_truth_n: f64::INFINITY,
            touchdowns: [0; 6],
            air_cycles: [0; 6],
        }
    }
}

/// Signed distance of `p` inside the convex hull of `pts` (m): positive
/// inside, negative outside; `-inf` with fewer than three points.
pub fn hull_margin_m(pts: &[[f64; 2]], p: [f64; 2]) -> f64 {
    if pts.len() < 3 {
        return f64::NEG_INFINITY;
    }
    // Monotone chain hull (counter-clockwise).
    let mut v: Vec<[f64; 2]> = pts.to_vec();
    v.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(v.iter())
        } else {
            Box::new(v.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    if hull.len() < 3 {
        return f64::NEG_INFINITY;
    }
    let mut m = f64::INFINITY;
    for k in 0..hull.len() {
        let a = hull[k];
        let b = hull[(k + 1) % hull.len()];
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        m = m.min(cross(a, b, p) / len);
    }
    m
}

/// Controller plus simulated robot, stepped together.
pub struct Run {
    /// The robot description.
    pub robot: RobotDescription,
    /// The referee.
    pub sim: SimRobot,
    /// The daemon's per-cycle brain.
    pub ctl: Controller,
    fb: BusFeedback,
    cmds: [DriveCommand; AXIS_COUNT],
    strokes: [(f64, f64); AXIS_COUNT],
    /// Every controller event so far.
    pub events: Vec<Event>,
    /// Whether [`Run::step`] updates [`Run::stats`].
    pub monitor: bool,
    /// Ground-truth statistics while monitoring.
    pub stats: Stats,
    supported: [bool; 6],
    /// The controller's record of the last cycle.
    pub last: Box<CycleRecord>,
}

impl Run {
    /// A run on `scenario` with the given configurations.
    pub fn new(scenario: &Scenario, est: &EstimationConfig, gait: GaitConfig) -> Run {
        let robot = RobotDescription::octopus3();
        let sim = SimRobot::new(&robot, scenario).expect("scenario builds");
        let ctl = Controller::new(&robot, est, gait, sim.cycle_period_s()).expect("controller");
        let mut strokes = [(0.0, 0.0); AXIS_COUNT];
        for (i, leg) in robot.legs.iter().enumerate() {
            for (a, s) in leg.geometry.strokes().iter().enumerate() {
                strokes[i * 3 + a] = (s.min_m, s.max_m);
            }
        }
        Run {
            robot,
            sim,
            ctl,
            fb: BusFeedback::default(),
            cmds: [DriveCommand::default(); AXIS_COUNT],
            strokes,
            events: Vec::new(),
            monitor: false,
            stats: Stats::default(),
            supported: [true; 6],
            last: Box::default(),
        }
    }

    /// A run on a built-in scenario with the daemon's default configurations.
    pub fn builtin(name: &str) -> Run {
        Run::new(
            &Scenario::builtin(name).expect("built-in scenario"),
            &default_estimation(),
            default_gait(),
        )
    }

    /// The simulator's truth after the last cycle.
    pub fn truth(&self) -> &GroundTruth {
        self.sim.ground_truth()
    }

    /// One 1 ms cycle: exchange with the drives, run the controller, check.
    pub fn step(&mut self) {
        let bus = self.sim.exchange(&self.cmds, &mut self.fb);
        let rec = &mut *self.last;
        *rec = CycleRecord::default();
        self.ctl
            .cycle(&self.fb, bus.as_ref().map(|_| ()), &mut self.cmds, rec);
        for e in rec.events() {
            self.events.push(Event {
                cycle: rec.cycle,
                leg: e.leg,
                kind: e.kind,
                value: e.value,
            });
        }
        if self.monitor {
            self.observe();
        }
    }

    fn observe(&mut self) {
        let t = self.sim.ground_truth();
        let s = &mut self.stats;
        s.cycles += 1;
        let mut pts = Vec::with_capacity(6);
        let (mut left, mut right) = (0, 0);
        for (i, f) in t.feet.iter().enumerate() {
            let sup = f.contact_force_world_n.y > SUPPORT_FORCE_N;
            if sup {
                pts.push([f.position_world_m.x, f.position_world_m.z]);
                match self.robot.legs[i].side {
                    Side::Left => left += 1,
                    Side::Right => right += 1,
                }
                if !self.supported[i] {
                    s.touchdowns[i] += 1;
                }
            } else {
                s.air_cycles[i] += 1;
            }
            self.supported[i] = sup;
            // A brick side stopping the foot: the face pushes it back
            // (horizontally) harder than it carries it. A foot resting on
            // a brick's edge from above is carried mostly upward instead.
            let fc = f.contact_force_world_n;
            let horizontal = fc.x.hypot(fc.z);
            if f.on_box_side && horizontal > SIDE_HIT_FORCE_N && horizontal > fc.y {
                s.side_hit_cycles[i] += 1;
            }
            if matches!(f.surface, Some(Surface::BoxSide(_))) && sup {
                s.edge_support_cycles[i] += 1;
            }
        }
        if matches!(
            self.ctl.gait_state(),
            GaitState::Walking | GaitState::Turning
        ) && self.last.leg_phase.iter().filter(|&&p| p == 0).count() == 3
        {
            // Three stance feet carry the robot alone while the other
            // tripod swings: each must keep its touchdown flag.
            for i in 0..6 {
                // Phase code 0 = stance (octopus_control::controller::phase_code).
                if self.last.leg_phase[i] == 0 {
                    s.min_stance_estimate_n =
                        s.min_stance_estimate_n.min(self.last.foot_force_n[i][1]);
                    s.min_stance_truth_n =
                        s.min_stance_truth_n.min(t.feet[i].contact_force_world_n.y);
                }
            }
        }
        s.min_support = s.min_support.min(left + right);
        s.min_left = s.min_left.min(left);
        s.min_right = s.min_right.min(right);
        let com = t.body_pose.to_world(&self.robot.mass.body_com_m);
        s.min_margin_m = s.min_margin_m.min(hull_margin_m(&pts, [com.x, com.z]));
        let (roll, pitch) = roll_pitch(&t.body_pose.rotation);
        s.max_roll_rad = s.max_roll_rad.max(roll.abs());
        s.max_pitch_rad = s.max_pitch_rad.max(pitch.abs());
        let y = t.body_pose.position_m.y;
        s.min_body_y_m = s.min_body_y_m.min(y);
        s.max_body_y_m = s.max_body_y_m.max(y);
        for (ax, &l) in t.actuator_length_m.iter().enumerate() {
            let (lo, hi) = self.strokes[ax];
            let ex = (lo - l).max(l - hi);
            if ex > s.max_stroke_excess_m.0 {
                s.max_stroke_excess_m = (ex, ax);
            }
        }
    }

    /// Sends an operator command; panics when the controller refuses it.
    pub fn command(&mut self, cmd: ControlCommand) {
        if let Err(e) = self.ctl.handle(cmd) {
            panic!("{cmd:?} refused: {e:?}");
        }
    }

    /// Enables the drives, waits for the settling, stands up.
    pub fn enable_and_stand(&mut self) {
        self.command(ControlCommand::Enable);
        for _ in 0..(octopus_control::controller::SETTLE_CYCLES + 200) {
            self.step();
        }
        self.command(ControlCommand::Stand);
        self.run_until_rest(60_000, "stand up");
        assert_eq!(self.ctl.gait_state(), GaitState::Standing, "stood up");
    }

    /// Steps until the gait is at rest again (standing, halted or home)
    /// after a motion; panics after `max_cycles` or on a controller fault.
    /// Returns the cycles taken.
    pub fn run_until_rest(&mut self, max_cycles: u64, what: &str) -> u64 {
        let mut started = false;
        for n in 0..max_cycles {
            self.step();
            if let Some(f) = self.ctl.fault() {
                panic!("{what}: controller fault {f:?} after {n} cycles");
            }
            if !self.ctl.at_rest() {
                started = true;
            } else if started || n > 50 {
                return n + 1;
            }
        }
        panic!(
            "{what}: not done after {max_cycles} cycles (state {:?}, {:?})",
            self.ctl.gait_state(),
            self.ctl.snapshot(None).legs
        );
    }

    /// Walks (or turns) with monitoring on: sends `cmd`, steps until the
    /// gait rests again. Returns the body pose before and after.
    pub fn monitored(&mut self, cmd: ControlCommand, max_cycles: u64) -> (BodyPose, BodyPose) {
        let before = self.truth().body_pose;
        self.monitor = true;
        self.command(cmd);
        self.run_until_rest(max_cycles, "motion");
        self.monitor = false;
        (before, self.truth().body_pose)
    }

    /// The safety properties every scenario must keep, from the truth: every
    /// actuator inside its stroke, roll and pitch within `max_tilt_deg`, the
    /// body never below its start height by more than `max_drop_m`, and
    /// every leg that really hit a brick side sent a back-off-and-retry.
    pub fn assert_safe(&self, start_height_m: f64, max_tilt_deg: f64, max_drop_m: f64) {
        let s = &self.stats;
        let ctx = self.summary();
        assert!(s.cycles > 0, "nothing monitored");
        assert!(
            s.max_stroke_excess_m.0 <= 0.0,
            "actuator {} left its stroke by {:.4} m: {ctx}",
            s.max_stroke_excess_m.1,
            s.max_stroke_excess_m.0
        );
        assert!(
            s.max_roll_rad.to_degrees() < max_tilt_deg,
            "roll {:.2}°: {ctx}",
            s.max_roll_rad.to_degrees()
        );
        assert!(
            s.max_pitch_rad.to_degrees() < max_tilt_deg,
            "pitch {:.2}°: {ctx}",
            s.max_pitch_rad.to_degrees()
        );
        assert!(
            s.min_body_y_m > start_height_m - max_drop_m,
            "body dropped to {:.3} m from {start_height_m:.3} m: {ctx}",
            s.min_body_y_m
        );
        for leg in 1..=6u8 {
            if s.side_hit_cycles[leg as usize - 1] > 0 {
                assert!(
                    self.events
                        .iter()
                        .any(|e| e.leg == leg && e.kind == "blocked_retry"),
                    "leg {leg} hit a brick side ({} cycles) without a back-off-and-retry: {ctx}",
                    s.side_hit_cycles[leg as usize - 1]
                );
            }
        }
    }

    /// Static stability from the truth: at every monitored cycle at least
    /// three feet supported the body, not all on one side, and the centre
    /// of mass was inside their polygon with a positive margin.
    pub fn assert_statically_stable(&self) {
        let s = &self.stats;
        let ctx = self.summary();
        assert!(
            s.min_support >= 3,
            "fewer than three supporting feet: {ctx}"
        );
        assert!(
            s.min_left >= 1 && s.min_right >= 1,
            "support on one side only: {ctx}"
        );
        assert!(
            s.min_margin_m > 0.0,
            "centre of mass outside the support: {ctx}"
        );
    }

    /// Why the gait last halted or aborted, if it did.
    pub fn halt_reason(&self) -> Option<HaltReason> {
        self.ctl.snapshot(None).gait_halt
    }

    /// Events of one kind.
    pub fn events_of<'a>(&'a self, kind: &'a str) -> impl Iterator<Item = &'a Event> + 'a {
        self.events.iter().filter(move |e| e.kind == kind)
    }

    /// The body origin in the world (m).
    pub fn body_m(&self) -> Vec3 {
        self.truth().body_pose.position_m
    }

    /// A one-line summary for failure messages and reports.
    pub fn summary(&self) -> String {
        let t = self.truth();
        let s = &self.stats;
        format!(
            "t {:.2} s, state {:?}, halt {:?}, body {:.3?}, support min {} (L {} R {}), margin min {:.3} m, roll {:.2}° pitch {:.2}°, body y {:.3}..{:.3} m, stroke excess {:.4} m (axis {}), side hits {:?}, edge support {:?}, touchdowns {:?}, retries {}, stance force min est {:.0} N truth {:.0} N, feet {:?}",
            t.time_s,
            self.ctl.gait_state(),
            self.halt_reason(),
            t.body_pose.position_m.as_slice(),
            s.min_support,
            s.min_left,
            s.min_right,
            s.min_margin_m,
            s.max_roll_rad.to_degrees(),
            s.max_pitch_rad.to_degrees(),
            s.min_body_y_m,
            s.max_body_y_m,
            s.max_stroke_excess_m.0,
            s.max_stroke_excess_m.1,
            s.side_hit_cycles,
            s.edge_support_cycles,
            s.touchdowns,
            self.events_of("blocked_retry").count(),
            s.min_stance_estimate_n,
            s.min_stance_truth_n,
            t.feet.map(|f| f.surface),
        )
    }
}

/// Roll (about the body z axis, the walking axis) and pitch (about the body
/// x axis) of a body rotation W←B, from where the body's y axis points.
pub fn roll_pitch(r: &nalgebra::Rotation3<f64>) -> (f64, f64) {
    let up = r * Vec3::y();
    // Tilt of body y toward world x is roll; toward world z is pitch.
    (up.x.atan2(up.y), up.z.atan2(up.y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_margin_of_a_unit_square() {
        let sq = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]];
        assert!((hull_margin_m(&sq, [0.5, 0.5]) - 0.5).abs() < 1e-12);
        assert!((hull_margin_m(&sq, [0.2, 0.5]) - 0.2).abs() < 1e-12);
        assert!((hull_margin_m(&sq, [-0.1, 0.5]) + 0.1).abs() < 1e-12);
        assert_eq!(hull_margin_m(&sq[..2], [0.5, 0.5]), f64::NEG_INFINITY);
    }

    #[test]
    fn roll_and_pitch_of_known_rotations() {
        let r = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), 0.1);
        let (roll, pitch) = roll_pitch(&r);
        assert!((roll.abs() - 0.1).abs() < 1e-12 && pitch.abs() < 1e-12);
        let r = nalgebra::Rotation3::from_axis_angle(&Vec3::x_axis(), 0.05);
        let (roll, pitch) = roll_pitch(&r);
        assert!(roll.abs() < 1e-12 && (pitch.abs() - 0.05).abs() < 1e-12);
    }
}
