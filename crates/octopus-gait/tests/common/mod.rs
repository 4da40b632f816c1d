#![allow(clippy::needless_range_loop)]
//! A perfect kinematic plant for the gait, written independently of the gait
//! code: feet follow their targets exactly, the level body is carried by the
//! feet pinned to the terrain, and contact flags come from the foot sphere
//! against flat ground plus boxes, optionally delayed by a number of cycles.
#![allow(dead_code)]

use std::collections::VecDeque;

use nalgebra::Rotation3;
use octopus_gait::{
    Gait, GaitCommand, GaitConfig, GaitEvent, GaitInputs, GaitOutputs, GaitState, LegEvent,
    LegInput, LegPhase, support_margin_m,
};
use octopus_kinematics::{LegKinematics, Vec3};
use octopus_robot::{RobotDescription, Side};

/// Cycle time (s): the 1 kHz loop.
pub const DT_S: f64 = 0.001;
/// Sum of the stance legs' deflections under the robot's weight (m): stiff.
const TOTAL_DEFLECTION_M: f64 = 0.003;
/// A pinned foot unpins when it rises this far above its pin (m).
const UNPIN_RISE_M: f64 = 0.003;
/// Body origin height when resting on its belly (m): the feet touch the
/// ground 0.05 m before the standing height.
pub const BELLY_Y_M: f64 = 0.85 + 0.04 - 0.05;
/// Geometric contact tolerance (m).
const TOUCH_EPS_M: f64 = 1e-9;

/// An axis-aligned box on the ground, world frame (y up).
#[derive(Debug, Clone, Copy)]
pub struct Brick {
    pub min: Vec3,
    pub max: Vec3,
}

impl Brick {
    /// A box `height_m` high spanning x in [x0, x1] and z in [z0, z1].
    pub fn new(x0: f64, x1: f64, z0: f64, z1: f64, height_m: f64) -> Self {
        Brick {
            min: Vec3::new(x0.min(x1), 0.0, z0.min(z1)),
            max: Vec3::new(x0.max(x1), height_m, z0.max(z1)),
        }
    }
}

/// Flat ground at y = 0 (optionally absent: a cliff everywhere) plus boxes.
#[derive(Debug, Clone, Default)]
pub struct Terrain {
    pub bricks: Vec<Brick>,
    /// The ground plane exists only where z > `cliff_z` (forward is −z: a
    /// cliff edge ahead of the robot).
    pub cliff_z: Option<f64>,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct Touch {
    pub ground: bool,
    pub obstacle: bool,
    pub penetration_m: f64,
}

impl Terrain {
    /// Contact of a sphere (centre `c`, radius `r`) with the terrain: a
    /// contact whose normal is mostly vertical is ground, otherwise obstacle.
    pub fn touch(&self, c: Vec3, r: f64) -> Touch {
        let mut t = Touch::default();
        let ground_here = self.cliff_z.is_none_or(|z| c.z > z);
        if ground_here && c.y - r <= TOUCH_EPS_M {
            t.ground = true;
            t.penetration_m = t.penetration_m.max(r - c.y);
        }
        for b in &self.bricks {
            let q = Vec3::new(
                c.x.clamp(b.min.x, b.max.x),
                c.y.clamp(b.min.y, b.max.y),
                c.z.clamp(b.min.z, b.max.z),
            );
            let d = c - q;
            let dist = d.norm();
            if dist > r + TOUCH_EPS_M {
                continue;
            }
            t.penetration_m = t.penetration_m.max(r - dist);
            if dist > 0.0 && d.y > d.x.hypot(d.z) {
                t.ground = true;
            } else {
                t.obstacle = true;
            }
        }
        t
    }
}

/// The perfect plant.
pub struct Plant {
    pub terrain: Terrain,
    pub foot_radius_m: f64,
    /// Body pose: world = Ry(yaw) · b + pos.
    pub body_pos_m: Vec3,
    pub body_yaw_rad: f64,
    pub belly_y_m: f64,
    pub feet_b_m: [Vec3; 6],
    pub feet_w_m: [Vec3; 6],
    pub pinned: [bool; 6],
    pin_w_m: [Vec3; 6],
    pub touch: [Touch; 6],
    delay: usize,
    history: VecDeque<[(bool, bool); 6]>,
    pub max_slip_m: f64,
    /// Largest vertical deflection of a pinned foot from its pin (m).
    pub max_deflection_m: f64,
    pub max_slip_leg: usize,
    pub max_slip_step: u64,
    pub steps: u64,
}

impl Plant {
    /// The robot at home (all actuators at minimum stroke), resting on its
    /// belly at `belly_y_m` (body origin height); the body never goes lower,
    /// and while no foot is pinned it stays where it is.
    pub fn at_home(
        robot: &RobotDescription,
        terrain: Terrain,
        delay_cycles: usize,
        belly_y_m: f64,
    ) -> Self {
        let r = robot.legs[0].foot_radius_m;
        let feet_b: [Vec3; 6] = std::array::from_fn(|i| {
            let leg = &robot.legs[i];
            let k = LegKinematics::new(leg.geometry);
            let st = leg.geometry.strokes();
            let l = Vec3::new(st[0].min_m, st[1].min_m, st[2].min_m);
            leg.mounting.to_body(&k.forward(&l, None).unwrap().foot_m)
        });
        let mut p = Plant {
            terrain,
            foot_radius_m: r,
            body_pos_m: Vec3::new(0.0, belly_y_m, 0.0),
            belly_y_m,
            body_yaw_rad: 0.0,
            feet_b_m: feet_b,
            feet_w_m: [Vec3::zeros(); 6],
            pinned: [false; 6],
            pin_w_m: [Vec3::zeros(); 6],
            touch: [Touch::default(); 6],
            delay: delay_cycles,
            history: VecDeque::new(),
            max_slip_m: 0.0,
            max_deflection_m: 0.0,
            max_slip_leg: 0,
            max_slip_step: 0,
            steps: 0,
        };
        p.apply(feet_b);
        p
    }

    fn rot(&self) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vec3::y_axis(), self.body_yaw_rad)
    }

    pub fn to_world(&self, b: &Vec3) -> Vec3 {
        self.rot() * b + self.body_pos_m
    }

    /// Moves the feet to `targets` (B); the pinned feet carry the body.
    pub fn apply(&mut self, targets: [Vec3; 6]) {
        self.steps += 1;
        let previous_b = self.feet_b_m;
        self.feet_b_m = targets;
        let pins: Vec<usize> = (0..6).filter(|&i| self.pinned[i]).collect();
        if !pins.is_empty() {
            let n = pins.len() as f64;
            let mean_b = pins.iter().map(|&i| targets[i]).sum::<Vec3>() / n;
            let mean_w = pins.iter().map(|&i| self.pin_w_m[i]).sum::<Vec3>() / n;
            if pins.len() >= 2 {
                // 2-D Procrustes in the (z, x) plane, where Ry is a plain rotation.
                let (mut dot, mut cross) = (0.0, 0.0);
                for &i in &pins {
                    let b = targets[i] - mean_b;
                    let w = self.pin_w_m[i] - mean_w;
                    dot += b.z * w.z + b.x * w.x;
                    cross += b.z * w.x - b.x * w.z;
                }
                self.body_yaw_rad = cross.atan2(dot);
            }
            self.body_pos_m = mean_w - self.rot() * mean_b;
            // Every stance leg is a stiff unilateral spring: foot i alone
            // would hold the body at h_i; the body settles where the
            // deflections of the loaded feet add up to TOTAL_DEFLECTION_M
            // (feet above that level carry nothing).
            let mut h: Vec<f64> = pins
                .iter()
                .map(|&i| self.pin_w_m[i].y - targets[i].y)
                .collect();
            h.sort_by(|a, b| b.total_cmp(a));
            let mut y = h[0] - TOTAL_DEFLECTION_M;
            let mut sum = 0.0;
            for k in 0..h.len() {
                sum += h[k];
                y = (sum - TOTAL_DEFLECTION_M) / (k + 1) as f64;
                if k + 1 == h.len() || y >= h[k + 1] {
                    break;
                }
            }
            self.body_pos_m.y = y.max(self.belly_y_m);
        }
        for i in 0..6 {
            self.feet_w_m[i] = self.to_world(&targets[i]);
            if self.pinned[i] {
                let d = self.feet_w_m[i] - self.pin_w_m[i];
                self.max_deflection_m = self.max_deflection_m.max(d.y.abs());
                if d.y > UNPIN_RISE_M {
                    self.pinned[i] = false;
                } else if d.x.hypot(d.z) > self.max_slip_m {
                    self.max_slip_m = d.x.hypot(d.z);
                    self.max_slip_leg = i;
                    self.max_slip_step = self.steps;
                }
            }
        }
        for i in 0..6 {
            self.touch[i] = self.terrain.touch(self.feet_w_m[i], self.foot_radius_m);
            // A foot that touches a top face while moving mostly sideways
            // slides over it (reported as ground contact, not carrying the
            // body); one that presses down is pinned.
            let step = targets[i] - previous_b[i];
            let pressing = step.y < -1e-12 && step.x.hypot(step.z) <= -step.y;
            if !self.pinned[i] && self.touch[i].ground && pressing {
                self.pinned[i] = true;
                self.pin_w_m[i] = self.feet_w_m[i];
            }
        }
        let flags = std::array::from_fn(|i| {
            (
                self.pinned[i] || self.touch[i].ground,
                self.touch[i].obstacle,
            )
        });
        self.history.push_back(flags);
        while self.history.len() > self.delay + 1 {
            self.history.pop_front();
        }
    }

    /// The gait's inputs: measured feet (exact) and the delayed flags.
    pub fn inputs(&self) -> GaitInputs {
        let flags = self.history.front().copied().unwrap_or([(false, false); 6]);
        GaitInputs {
            dt_s: DT_S,
            legs: std::array::from_fn(|i| LegInput {
                foot_m: self.feet_b_m[i],
                ground_contact: flags[i].0,
                obstacle_contact: flags[i].1,
            }),
        }
    }
}

/// What a run observed, from the plant's ground truth.
#[derive(Debug)]
pub struct Metrics {
    pub cycles: u64,
    pub min_true_support: usize,
    pub min_true_margin_m: f64,
    pub min_reported_margin_m: f64,
    pub one_sided_cycles: u64,
    pub max_penetration_m: f64,
    pub max_penetration_at: (u64, usize, GaitState, LegPhase),
    pub max_target_violation: Option<String>,
    pub leg_events: Vec<(u64, usize, LegEvent)>,
    pub gait_events: Vec<(u64, GaitEvent)>,
    pub lowest_body_y_m: f64,
}

/// The gait on the plant, with every per-cycle check.
pub struct Sim {
    pub robot: RobotDescription,
    pub gait: Gait,
    pub plant: Plant,
    pub metrics: Metrics,
    pub last: Option<GaitOutputs>,
    kin: [LegKinematics; 6],
    margin_m: f64,
    height_limit_y_m: f64,
}

impl Sim {
    pub fn new(terrain: Terrain, delay_cycles: usize) -> Self {
        Self::with_config(terrain, delay_cycles, GaitConfig::default())
    }

    pub fn with_config(terrain: Terrain, delay_cycles: usize, cfg: GaitConfig) -> Self {
        let robot = RobotDescription::octopus3();
        let plant = Plant::at_home(&robot, terrain, delay_cycles, BELLY_Y_M);
        let margin_m = cfg.stroke_margin_m;
        let height_limit_y_m = -cfg.min_foot_depth_m;
        let gait = Gait::new(&robot, cfg).unwrap();
        let kin = robot
            .legs
            .each_ref()
            .map(|l| LegKinematics::new(l.geometry));
        let metrics = Metrics {
            min_true_support: 6,
            min_true_margin_m: f64::INFINITY,
            min_reported_margin_m: f64::INFINITY,
            lowest_body_y_m: f64::INFINITY,
            cycles: 0,
            one_sided_cycles: 0,
            max_penetration_m: 0.0,
            max_penetration_at: (0, 0, GaitState::Home, LegPhase::Stance),
            max_target_violation: None,
            leg_events: Vec::new(),
            gait_events: Vec::new(),
        };
        Sim {
            robot,
            gait,
            plant,
            metrics,
            last: None,
            kin,
            margin_m,
            height_limit_y_m,
        }
    }

    /// Independent check of one target: IK with every actuator the margin
    /// inside its stroke, and (when walking) the height limit.
    fn target_ok(&self, i: usize, p: &Vec3, walking: bool) -> Result<(), String> {
        let leg = &self.robot.legs[i];
        let sol = self.kin[i]
            .inverse(&leg.mounting.to_leg(p))
            .map_err(|e| format!("leg {}: {e}", i + 1))?;
        let margin = if walking { self.margin_m } else { 0.0 };
        for (k, st) in leg.geometry.strokes().iter().enumerate() {
            let l = sol.lengths_m[k];
            if l < st.min_m + margin - 1e-7 || l > st.max_m - margin + 1e-7 {
                return Err(format!("leg {} actuator {}: {l} m", i + 1, k + 1));
            }
        }
        let outward = if leg.side == Side::Left { -p.x } else { p.x };
        if outward < 0.15 - 1e-9 {
            return Err(format!(
                "leg {}: foot at x {} crosses toward the other side",
                i + 1,
                p.x
            ));
        }
        if walking && p.y > self.height_limit_y_m + 1e-9 {
            return Err(format!("leg {}: foot at y {} above the limit", i + 1, p.y));
        }
        Ok(())
    }

    /// Centre of mass in the world, computed here from the description.
    fn com_world(&self) -> Vec3 {
        let m = &self.robot.mass;
        let mut sum = self.plant.to_world(&m.body_com_m) * m.body_mass_kg;
        for i in 0..6 {
            let leg = &self.robot.legs[i];
            let sol = self.kin[i]
                .inverse(&leg.mounting.to_leg(&self.plant.feet_b_m[i]))
                .unwrap();
            let r = LegKinematics::rotation(sol.pose.alpha_rad, sol.pose.beta_rad);
            let c_l = r * (m.thigh_com_t_m + Vec3::new(sol.pose.l1_m, 0.0, 0.0));
            sum += self.plant.to_world(&leg.mounting.to_body(&c_l)) * m.thigh_mass_kg;
        }
        sum / m.total_mass_kg()
    }

    /// One cycle: gait step, plant move, checks.
    pub fn cycle(&mut self) -> GaitOutputs {
        let out = self.gait.step(&self.plant.inputs());
        let walking = !matches!(
            out.state,
            GaitState::Home | GaitState::StandingUp | GaitState::SittingDown
        );
        for i in 0..6 {
            if let Err(e) = self.target_ok(i, &out.legs[i].target_m, walking) {
                self.metrics
                    .max_target_violation
                    .get_or_insert(format!("cycle {}: {e}", self.metrics.cycles));
            }
        }
        self.plant.apply(out.legs.each_ref().map(|l| l.target_m));
        let c = self.metrics.cycles;
        for (i, l) in out.legs.iter().enumerate() {
            if let Some(e) = l.event {
                self.metrics.leg_events.push((c, i, e));
            }
        }
        if let Some(e) = out.event {
            self.metrics.gait_events.push((c, e));
        }
        if walking {
            let pinned: Vec<usize> = (0..6).filter(|&i| self.plant.pinned[i]).collect();
            self.metrics.min_true_support = self.metrics.min_true_support.min(pinned.len());
            let left = pinned
                .iter()
                .filter(|&&i| self.robot.legs[i].side == Side::Left)
                .count();
            if left == 0 || left == pinned.len() {
                self.metrics.one_sided_cycles += 1;
            }
            let mut pts = [[0.0; 2]; 6];
            for (k, &i) in pinned.iter().enumerate() {
                let w = self.plant.feet_w_m[i];
                pts[k] = [w.x, w.z];
            }
            let com = self.com_world();
            let m = support_margin_m(&pts, pinned.len(), [com.x, com.z]);
            self.metrics.min_true_margin_m = self.metrics.min_true_margin_m.min(m);
            self.metrics.min_reported_margin_m =
                self.metrics.min_reported_margin_m.min(out.support.margin_m);
            self.metrics.lowest_body_y_m =
                self.metrics.lowest_body_y_m.min(self.plant.body_pos_m.y);
        }
        for (i, t) in self.plant.touch.iter().enumerate() {
            // Stance feet deflect (see max_deflection_m); this is about
            // moving feet pushing into the terrain.
            if !self.plant.pinned[i] && t.penetration_m > self.metrics.max_penetration_m {
                self.metrics.max_penetration_m = t.penetration_m;
                self.metrics.max_penetration_at =
                    (self.metrics.cycles, i, out.state, out.legs[i].phase);
            }
        }
        self.metrics.cycles += 1;
        self.last = Some(out);
        out
    }

    /// Gives a command and runs until the gait leaves the moving states
    /// (or `max_s` of simulated time passes); returns the final output.
    pub fn run(&mut self, cmd: GaitCommand, max_s: f64) -> GaitOutputs {
        self.gait.command(cmd).unwrap();
        let mut out = self.cycle();
        let n = (max_s / DT_S) as u64;
        for _ in 0..n {
            if matches!(
                out.state,
                GaitState::Standing | GaitState::Home | GaitState::Halted
            ) {
                break;
            }
            out = self.cycle();
        }
        out
    }

    /// Stands up from home on the plant.
    pub fn stand_up(&mut self) {
        self.cycle();
        let out = self.run(GaitCommand::StandUp, 30.0);
        assert_eq!(out.state, GaitState::Standing);
    }

    pub fn blocked_count(&self, leg: usize) -> usize {
        self.metrics
            .leg_events
            .iter()
            .filter(|(_, i, e)| *i == leg && matches!(e, LegEvent::Blocked { .. }))
            .count()
    }

    pub fn all_feet_on_something(&self) -> bool {
        (0..6).all(|i| self.plant.pinned[i])
    }

    pub fn phases(&self) -> [LegPhase; 6] {
        self.last.unwrap().legs.map(|l| l.phase)
    }
}
