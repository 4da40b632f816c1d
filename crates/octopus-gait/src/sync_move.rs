//! Moves of several feet at once on one shared profile: stand up, sit down,
//! the body move of a step (all stance feet together, rigidly) and the body
//! raise during situation C.

use nalgebra::Rotation3;
use octopus_kinematics::{LEG_COUNT, Vec3};

use crate::profile::{MotionLimits, Profile};
use crate::workspace::{HeightLimit, Workspace};

/// Rounding allowed at home, where the measured lengths sit exactly at the
/// minimum stroke (m).
const HOME_TOLERANCE_M: f64 = 1e-7;
/// Samples per move when checking it against the workspace.
const CHECK_SAMPLES: u32 = 20;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum MoveKind {
    /// Each foot on a straight line to its goal, all arriving together.
    Linear([Vec3; LEG_COUNT]),
    /// The body moves by `t` (in B at the start) and turns by `yaw_rad`
    /// about y: a world-fixed foot at p goes to Ry(s·yaw)ᵀ(p − s·t), so the
    /// stance feet stay rigid with respect to each other at every instant.
    Rigid { t: Vec3, yaw_rad: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SyncMove {
    start: [Vec3; LEG_COUNT],
    mask: [bool; LEG_COUNT],
    kind: MoveKind,
    profile: Profile,
    elapsed_s: f64,
}

impl SyncMove {
    pub(crate) fn new(
        start: [Vec3; LEG_COUNT],
        mask: [bool; LEG_COUNT],
        kind: MoveKind,
        limits: &MotionLimits,
    ) -> Self {
        // Path length of the fastest foot (an upper bound for rigid moves:
        // |dp/ds| <= |t| + |yaw|·(|p_xz| + |t|)), so no foot exceeds the speed.
        let mut len: f64 = 0.0;
        for i in (0..LEG_COUNT).filter(|&i| mask[i]) {
            let l = match kind {
                MoveKind::Linear(goal) => (goal[i] - start[i]).norm(),
                MoveKind::Rigid { t, yaw_rad } => {
                    let p = start[i];
                    t.norm() + yaw_rad.abs() * (p.x.hypot(p.z) + t.norm())
                }
            };
            len = len.max(l);
        }
        SyncMove {
            start,
            mask,
            kind,
            profile: Profile::new(len, limits),
            elapsed_s: 0.0,
        }
    }

    pub(crate) fn mask(&self) -> &[bool; LEG_COUNT] {
        &self.mask
    }

    /// Foot `i` at fraction `s` ∈ [0, 1] of the move.
    pub(crate) fn at(&self, i: usize, s: f64) -> Vec3 {
        let p = self.start[i];
        if !self.mask[i] {
            return p;
        }
        match self.kind {
            MoveKind::Linear(goal) => p + (goal[i] - p) * s,
            MoveKind::Rigid { t, yaw_rad } => {
                let r = Rotation3::from_axis_angle(&Vec3::y_axis(), s * yaw_rad);
                r.inverse_transform_vector(&(p - t * s))
            }
        }
    }

    /// Advances by `dt_s`; returns the fraction done (exactly 1 at the end).
    pub(crate) fn advance(&mut self, dt_s: f64) -> f64 {
        self.elapsed_s += dt_s;
        self.fraction()
    }

    fn fraction(&self) -> f64 {
        let len = self.profile.length_m();
        if self.is_done() || len <= 0.0 {
            1.0
        } else {
            self.profile.distance_m(self.elapsed_s) / len
        }
    }

    pub(crate) fn is_done(&self) -> bool {
        self.elapsed_s >= self.profile.duration_s()
    }

    /// Checks sampled points of every moving foot, and that the end keeps
    /// `reserve_m` above the bottom of the workspace. `near_home` moves
    /// (which start or end at home, at the minimum stroke) are checked
    /// against the plain strokes. Returns the first leg index that fails.
    pub(crate) fn check(
        &self,
        ws: &Workspace,
        height: HeightLimit,
        reserve_m: f64,
        near_home: bool,
    ) -> Result<(), usize> {
        let admits = |i: usize, p: &Vec3| {
            if near_home {
                ws.lengths_with_margin(i, p, height, -HOME_TOLERANCE_M)
                    .is_some()
            } else {
                ws.admits(i, p, height)
            }
        };
        // Ends first (with the reserve): a move that fails usually fails
        // there, and the height search tries many that do.
        for i in (0..LEG_COUNT).filter(|&i| self.mask[i]) {
            let end = self.at(i, 1.0);
            if !admits(i, &end)
                || (reserve_m > 0.0 && !admits(i, &(end - Vec3::new(0.0, reserve_m, 0.0))))
            {
                return Err(i);
            }
        }
        for i in (0..LEG_COUNT).filter(|&i| self.mask[i]) {
            for k in 0..CHECK_SAMPLES {
                let s = f64::from(k) / f64::from(CHECK_SAMPLES);
                if !admits(i, &self.at(i, s)) {
                    return Err(i);
                }
            }
        }
        Ok(())
    }
}
