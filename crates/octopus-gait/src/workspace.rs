//! Where each foot may go: the leg's inverse kinematics with every actuator a
//! margin inside its stroke, the height limit below the body plane, and its
//! own side of the body (so left and right feet never cross). Also
//! the robot's centre of mass for a set of foot positions.

use octopus_kinematics::{LEG_COUNT, LegKinematics, Mounting, Stroke, Vec3};
use octopus_robot::{RobotDescription, Side};

use crate::config::GaitConfig;

/// Sample spacing when searching along a line for the workspace boundary (m).
const SEARCH_STEP_M: f64 = 0.005;
/// Bisection steps after the first outside sample (0.005 m / 2^20 ≈ 5 nm).
const BISECTIONS: u32 = 20;

/// Whether the height limit applies to a check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeightLimit {
    /// The foot must be at least `min_foot_depth_m` below the body plane.
    Enforced,
    /// Only the strokes count (standing up from and sitting down to home,
    /// which lies above the walking height limit).
    Ignored,
}

/// The six legs' workspaces as the gait uses them.
#[derive(Debug, Clone)]
pub struct Workspace {
    legs: [LegKinematics; LEG_COUNT],
    mountings: [Mounting; LEG_COUNT],
    sides: [Side; LEG_COUNT],
    strokes: [[Stroke; 3]; LEG_COUNT],
    margin_m: f64,
    max_foot_y_m: f64,
    min_lateral_m: f64,
    body_mass_kg: f64,
    body_com_m: Vec3,
    thigh_mass_kg: f64,
    thigh_com_t_m: Vec3,
}

impl Workspace {
    /// The workspace of `robot` with the stroke margin and height limit of `cfg`.
    pub fn new(robot: &RobotDescription, cfg: &GaitConfig) -> Self {
        Workspace {
            legs: robot
                .legs
                .each_ref()
                .map(|l| LegKinematics::new(l.geometry)),
            mountings: robot.legs.each_ref().map(|l| l.mounting),
            sides: robot.legs.each_ref().map(|l| l.side),
            strokes: robot.legs.each_ref().map(|l| *l.geometry.strokes()),
            margin_m: cfg.stroke_margin_m,
            max_foot_y_m: -cfg.min_foot_depth_m,
            min_lateral_m: cfg.min_foot_lateral_m,
            body_mass_kg: robot.mass.body_mass_kg,
            body_com_m: robot.mass.body_com_m,
            thigh_mass_kg: robot.mass.thigh_mass_kg,
            thigh_com_t_m: robot.mass.thigh_com_t_m,
        }
    }

    /// Side of leg index `leg`.
    pub fn side(&self, leg: usize) -> Side {
        self.sides[leg]
    }

    /// Highest foot y the height limit allows (m, negative).
    pub fn max_foot_y_m(&self) -> f64 {
        self.max_foot_y_m
    }

    /// Actuator lengths for foot `p` (B) of leg `leg`, if every one is at
    /// least the margin inside its stroke and (when enforced) the height limit holds.
    pub fn lengths(&self, leg: usize, p: &Vec3, height: HeightLimit) -> Option<Vec3> {
        self.lengths_with_margin(leg, p, height, self.margin_m)
    }

    /// As [`Workspace::lengths`] with another stroke margin (0 for moves that
    /// start or end at home, which is at the minimum stroke).
    pub fn lengths_with_margin(
        &self,
        leg: usize,
        p: &Vec3,
        height: HeightLimit,
        margin_m: f64,
    ) -> Option<Vec3> {
        if height == HeightLimit::Enforced && p.y > self.max_foot_y_m + 1e-12 {
            return None;
        }
        let outward = match self.sides[leg] {
            Side::Left => -p.x,
            Side::Right => p.x,
        };
        if outward < self.min_lateral_m {
            return None;
        }
        let sol = self.legs[leg]
            .inverse(&self.mountings[leg].to_leg(p))
            .ok()?;
        let inside = (0..3).all(|k| {
            let s = self.strokes[leg][k].shrunk(margin_m);
            s.contains(sol.lengths_m[k])
        });
        inside.then_some(sol.lengths_m)
    }

    /// Whether foot `p` (B) of leg `leg` is admissible.
    pub fn admits(&self, leg: usize, p: &Vec3, height: HeightLimit) -> bool {
        self.lengths(leg, p, height).is_some()
    }

    /// The farthest admissible point on the line `from` → `to`, searched in
    /// 5 mm samples and refined by bisection. Returns `from` when `from`
    /// itself is outside.
    pub fn farthest_along(&self, leg: usize, from: &Vec3, to: &Vec3, height: HeightLimit) -> Vec3 {
        if !self.admits(leg, from, height) {
            return *from;
        }
        let len = (to - from).norm();
        let n = (len / SEARCH_STEP_M).ceil().max(1.0) as u32;
        let at = |s: f64| from + (to - from) * s;
        let mut good = 0.0;
        for k in 1..=n {
            let s = f64::from(k) / f64::from(n);
            if self.admits(leg, &at(s), height) {
                good = s;
                continue;
            }
            let mut bad = s;
            for _ in 0..BISECTIONS {
                let mid = 0.5 * (good + bad);
                if self.admits(leg, &at(mid), height) {
                    good = mid;
                } else {
                    bad = mid;
                }
            }
            return at(good);
        }
        *to
    }

    /// The foot of leg `leg` in B with every actuator at `min + margin`:
    /// home, as close as the margin allows.
    pub fn home_foot_m(&self, leg: usize) -> Vec3 {
        let l = Vec3::from_fn(|k, _| self.strokes[leg][k].min_m + self.margin_m);
        let sol = self.legs[leg]
            .forward(&l, None)
            .expect("minimum stroke plus margin assembles (the home pose)");
        self.mountings[leg].to_body(&sol.foot_m)
    }

    /// Centre of mass of the whole robot in B for these feet (body plus the
    /// six thighs at the poses the feet imply). Feet outside the workspace
    /// count their thigh at the body-frame origin of their leg.
    pub fn com_m(&self, feet_m: &[Vec3; LEG_COUNT]) -> Vec3 {
        let mut sum = self.body_com_m * self.body_mass_kg;
        for (i, foot) in feet_m.iter().enumerate() {
            let m = &self.mountings[i];
            let c = match self.legs[i].inverse(&m.to_leg(foot)) {
                Ok(sol) => m.to_body(&thigh_com_l(
                    sol.pose.alpha_rad,
                    sol.pose.beta_rad,
                    sol.pose.l1_m,
                    &self.thigh_com_t_m,
                )),
                Err(_) => m.origin_m,
            };
            sum += c * self.thigh_mass_kg;
        }
        sum / (self.body_mass_kg + LEG_COUNT as f64 * self.thigh_mass_kg)
    }
}

/// Thigh centre of mass in the leg frame: R(α, β) · (c_T + l1 · x̂).
fn thigh_com_l(alpha_rad: f64, beta_rad: f64, l1_m: f64, com_t: &Vec3) -> Vec3 {
    LegKinematics::rotation(alpha_rad, beta_rad) * (com_t + Vec3::new(l1_m, 0.0, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ws() -> Workspace {
        Workspace::new(&RobotDescription::octopus3(), &GaitConfig::default())
    }

    #[test]
    fn standing_pose_is_admissible_and_height_limit_is_enforced() {
        let w = ws();
        let cfg = GaitConfig::default();
        for i in 0..LEG_COUNT {
            let p = cfg.standing_foot_m(i);
            assert!(w.admits(i, &p, HeightLimit::Enforced), "leg {}", i + 1);
            let high = Vec3::new(p.x, -0.72, p.z);
            assert!(!w.admits(i, &high, HeightLimit::Enforced));
        }
    }

    #[test]
    fn home_matches_the_published_home_foot() {
        // robot-iii.md: home foot at L (0.775563, 0.026033, 0); the margin
        // moves it by a few millimetres only.
        let robot = RobotDescription::octopus3();
        let w = ws();
        for (i, leg) in robot.legs.iter().enumerate() {
            let published = leg.mounting.to_body(&Vec3::new(0.775563, 0.026033, 0.0));
            assert!(
                (w.home_foot_m(i) - published).norm() < 0.02,
                "leg {}",
                i + 1
            );
            assert!(w.admits(i, &w.home_foot_m(i), HeightLimit::Ignored));
        }
    }

    #[test]
    fn farthest_along_stops_at_the_boundary() {
        let w = ws();
        let from = GaitConfig::default().standing_foot_m(4);
        let down = Vec3::new(from.x, -2.0, from.z);
        let bottom = w.farthest_along(4, &from, &down, HeightLimit::Enforced);
        assert!(w.admits(4, &bottom, HeightLimit::Enforced));
        assert!(!w.admits(
            4,
            &(bottom - Vec3::new(0.0, 1e-4, 0.0)),
            HeightLimit::Enforced
        ));
        assert!(bottom.y < -0.95 && bottom.y > -1.25, "bottom {bottom:?}");
        let up = Vec3::new(from.x, 0.0, from.z);
        let top = w.farthest_along(4, &from, &up, HeightLimit::Enforced);
        assert!((top.y - (-0.73)).abs() < 1e-6, "top {top:?}");
    }

    #[test]
    fn com_of_the_standing_robot_is_near_the_body_com_and_symmetric() {
        let w = ws();
        let cfg = GaitConfig::default();
        let feet = std::array::from_fn(|i| cfg.standing_foot_m(i));
        let c = w.com_m(&feet);
        // Body CoM at the origin; the thighs hang outward symmetrically.
        assert!(c.x.abs() < 1e-3 && c.z.abs() < 5e-3, "{c:?}");
        assert!(c.y < 0.0);
    }
}
