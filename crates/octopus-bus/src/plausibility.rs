//! The plausibility check of drive feedback after enabling: every drive's
//! feedback must be live and within scale before the robot may move on it
//! (status word a CiA 402 state, position inside the actuator's range and
//! following the target, current within the drive's range and changing
//! once the drive carries load). A drive that fails is named.
//!
//! It judges what the bus reports against what was commanded, cycle by
//! cycle, and allocates nothing, so a backend can run it on the real-time
//! path.

use crate::cia402::Cia402State;
use crate::fault::Implausible;
use crate::interface::{BusFeedback, DriveCommand};
use octopus_robot::{AXIS_COUNT, AxisId};

/// The bounds a drive's feedback must stay within.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlausibilityLimits {
    /// Shortest plausible actuator length (m): the shortest stroke end,
    /// less a margin.
    pub min_position_m: f64,
    /// Longest plausible actuator length (m).
    pub max_position_m: f64,
    /// Largest plausible |current| (A): above the drive's peak current.
    pub max_current_a: f64,
    /// Largest |target - actual| while enabled (m), for longer than
    /// `settle_cycles` in a row.
    pub max_following_error_m: f64,
    /// Cycles in a row a following error or current beyond its bound is
    /// tolerated (a step of the target, an acceleration peak) before it
    /// counts: a wrong scale or a drive that does not follow stays there.
    pub settle_cycles: u32,
    /// Travel since enabling (m) that proves the drive carried load (it
    /// accelerated the screw and worked against friction): its current must
    /// have changed by then.
    pub load_travel_m: f64,
}

impl PlausibilityLimits {
    /// Limits for actuators with length range `[min_m, max_m]` and a drive
    /// of `peak_current_a`: 5 cm and 50 % margins, 5 mm following error or
    /// over-current for 200 ms in a row, load proven after 2 mm of travel.
    pub fn for_actuators(min_m: f64, max_m: f64, peak_current_a: f64) -> Self {
        PlausibilityLimits {
            min_position_m: min_m - 0.05,
            max_position_m: max_m + 0.05,
            max_current_a: 1.5 * peak_current_a,
            max_following_error_m: 0.005,
            settle_cycles: 200,
            load_travel_m: 0.002,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct AxisWatch {
    enabled_cycles: u32,
    /// Cycles in a row beyond the following-error bound.
    behind_cycles: u32,
    /// Cycles in a row beyond the current bound.
    over_current_cycles: u32,
    start_m: f64,
    max_travel_m: f64,
    first_current_a: f64,
    current_changed: bool,
}

impl AxisWatch {
    fn proven(&self) -> bool {
        self.current_changed && self.max_travel_m > 0.0
    }
}

/// Watches every axis's feedback from enabling on until it is proven live
/// (it moved under load and its current changed; see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct FeedbackCheck {
    limits: PlausibilityLimits,
    axes: [AxisWatch; AXIS_COUNT],
}

impl FeedbackCheck {
    /// A check with `limits`, nothing seen yet.
    pub fn new(limits: PlausibilityLimits) -> Self {
        FeedbackCheck {
            limits,
            axes: [AxisWatch::default(); AXIS_COUNT],
        }
    }

    /// Forgets what was seen (after a re-initialisation: drives come back
    /// disabled and are judged afresh).
    pub fn reset(&mut self) {
        self.axes = [AxisWatch::default(); AXIS_COUNT];
    }

    /// Judges one cycle: `commands` sent and the `feedback` they got.
    /// Returns the first axis whose feedback is not plausible and why.
    pub fn observe(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &BusFeedback,
    ) -> Result<(), (AxisId, Implausible)> {
        let l = self.limits;
        for (i, (c, f)) in commands.iter().zip(&feedback.axes).enumerate() {
            let axis = AxisId::from_index(i).expect("index < 18");
            let w = &mut self.axes[i];
            let sw = f.status_word;
            let state = sw.state();
            // Operation enabled needs voltage (bit 4); an undefined pattern
            // decodes as "not ready" and is caught by the enable timeout.
            if state == Cia402State::OperationEnabled && sw.0 & 0x0010 == 0 {
                return Err((axis, Implausible::StatusWord { status_word: sw.0 }));
            }
            if !f.position_m.is_finite()
                || f.position_m < l.min_position_m
                || f.position_m > l.max_position_m
            {
                return Err((
                    axis,
                    Implausible::PositionOutOfRange {
                        position_um: um(f.position_m),
                    },
                ));
            }
            if !f.current_a.is_finite() {
                return Err((
                    axis,
                    Implausible::CurrentOutOfRange {
                        current_ma: i64::MAX,
                    },
                ));
            }
            if f.current_a.abs() > l.max_current_a {
                w.over_current_cycles += 1;
                if w.over_current_cycles > l.settle_cycles {
                    return Err((
                        axis,
                        Implausible::CurrentOutOfRange {
                            current_ma: (f.current_a * 1e3).round() as i64,
                        },
                    ));
                }
            } else {
                w.over_current_cycles = 0;
            }
            if state != Cia402State::OperationEnabled {
                *w = AxisWatch {
                    over_current_cycles: w.over_current_cycles,
                    ..AxisWatch::default()
                };
                continue;
            }
            if w.proven() {
                // A gate before motion, not a monitor: once a drive showed
                // live feedback it is not judged again until it leaves
                // "operation enabled" (the safety supervisor watches it).
                continue;
            }
            if w.enabled_cycles == 0 {
                w.start_m = f.position_m;
                w.first_current_a = f.current_a;
            }
            w.enabled_cycles = w.enabled_cycles.saturating_add(1);
            w.max_travel_m = w.max_travel_m.max((f.position_m - w.start_m).abs());
            w.current_changed |= f.current_a != w.first_current_a;
            let follow_m = (c.target_position_m - f.position_m).abs();
            if follow_m > l.max_following_error_m {
                w.behind_cycles += 1;
                if w.behind_cycles > l.settle_cycles {
                    return Err((
                        axis,
                        Implausible::PositionNotFollowing {
                            error_um: um(follow_m),
                        },
                    ));
                }
            } else {
                w.behind_cycles = 0;
            }
            if w.max_travel_m > l.load_travel_m && !w.current_changed {
                return Err((
                    axis,
                    Implausible::CurrentNotLive {
                        current_ma: (w.first_current_a * 1e3).round() as i64,
                    },
                ));
            }
        }
        Ok(())
    }

    /// Whether every axis is enabled and has shown live current (it moved
    /// under load and its current changed): its feedback is proven.
    pub fn all_proven(&self) -> bool {
        self.axes
            .iter()
            .all(|w| w.enabled_cycles > 0 && w.current_changed)
    }
}

fn um(m: f64) -> i64 {
    (m * 1e6).round().clamp(i64::MIN as f64, i64::MAX as f64) as i64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cia402::{ControlWord, StatusWord};
    use crate::interface::OperationMode;

    fn limits() -> PlausibilityLimits {
        PlausibilityLimits::for_actuators(0.6, 1.0, 10.0)
    }

    fn cmds(target_m: f64) -> [DriveCommand; AXIS_COUNT] {
        [DriveCommand {
            target_position_m: target_m,
            control_word: ControlWord::ENABLE_OPERATION,
            mode: OperationMode::CyclicSyncPosition,
        }; AXIS_COUNT]
    }

    /// A first-order follower with viscous current, the independent model:
    /// moving means force, force means current.
    fn follower(pos: &mut f64, target: f64, stuck_axis: Option<usize>) -> BusFeedback {
        let step = (target - *pos) * 0.05;
        *pos += step;
        let mut fb = BusFeedback::default();
        for (i, a) in fb.axes.iter_mut().enumerate() {
            a.position_m = *pos;
            a.status_word = StatusWord(0x0237);
            a.current_a = if Some(i) == stuck_axis {
                0.0
            } else {
                step * 2000.0
            };
        }
        fb
    }

    #[test]
    fn live_drives_pass_and_are_proven_once_they_moved() {
        let mut c = FeedbackCheck::new(limits());
        let mut pos = 0.8;
        for k in 0..400 {
            let target = 0.8 + 0.02 * (k as f64 / 400.0);
            c.observe(&cmds(target), &follower(&mut pos, target, None))
                .expect("plausible");
        }
        assert!(c.all_proven());
    }

    #[test]
    fn a_drive_with_a_stuck_current_is_named_once_it_moved_under_load() {
        let mut c = FeedbackCheck::new(limits());
        let mut pos = 0.8;
        let mut err = None;
        let mut travel_at_err = 0.0;
        for k in 0..400 {
            let target = 0.8 + 0.02 * (k as f64 / 400.0);
            if let Err(e) = c.observe(&cmds(target), &follower(&mut pos, target, Some(7))) {
                err = Some(e);
                travel_at_err = pos - 0.8;
                break;
            }
        }
        let (axis, why) = err.expect("stuck current caught");
        assert_eq!(axis.index(), 7);
        assert!(matches!(why, Implausible::CurrentNotLive { current_ma: 0 }));
        // Caught within the load travel (one cycle's step past it).
        assert!(
            travel_at_err > 0.002 && travel_at_err < 0.0025,
            "{travel_at_err}"
        );
        assert!(!c.all_proven());
    }

    #[test]
    fn a_current_peak_passes_a_current_off_by_its_scale_does_not() {
        let mut c = FeedbackCheck::new(limits());
        let mut fb = BusFeedback::default();
        for a in fb.axes.iter_mut() {
            a.position_m = 0.8;
            a.status_word = StatusWord(0x0237);
        }
        // An acceleration peak of 100 ms at 3x peak current: passes.
        fb.axes[2].current_a = 30.0;
        for _ in 0..100 {
            c.observe(&cmds(0.8), &fb).expect("a peak is plausible");
        }
        fb.axes[2].current_a = 1.0;
        c.observe(&cmds(0.8), &fb).unwrap();
        // Amperes read as milliamperes x 1000: sustained, refused.
        fb.axes[2].current_a = 1000.0;
        let mut err = None;
        for _ in 0..400 {
            if let Err(e) = c.observe(&cmds(0.8), &fb) {
                err = Some(e);
                break;
            }
        }
        let (axis, why) = err.expect("refused");
        assert_eq!(axis.index(), 2);
        assert_eq!(
            why,
            Implausible::CurrentOutOfRange {
                current_ma: 1_000_000
            }
        );
    }

    #[test]
    fn a_wrong_position_scale_is_refused_at_once() {
        let mut c = FeedbackCheck::new(limits());
        let mut fb = BusFeedback::default();
        for a in fb.axes.iter_mut() {
            a.position_m = 0.8;
            a.status_word = StatusWord(0x0237);
        }
        // Counts per metre off by 1000: 0.8 m reads as 800 m.
        fb.axes[3].position_m = 800.0;
        let (axis, why) = c.observe(&cmds(0.8), &fb).unwrap_err();
        assert_eq!(axis.index(), 3);
        assert!(matches!(why, Implausible::PositionOutOfRange { .. }));
    }

    #[test]
    fn a_drive_that_does_not_follow_is_named_after_settling() {
        let mut c = FeedbackCheck::new(limits());
        let mut fb = BusFeedback::default();
        for a in fb.axes.iter_mut() {
            a.position_m = 0.8;
            a.status_word = StatusWord(0x0237);
        }
        // Target 1 cm away, the drive reports "enabled" but never moves.
        let mut first_err = None;
        for k in 0..400u32 {
            if let Err(e) = c.observe(&cmds(0.81), &fb) {
                first_err = Some((k, e));
                break;
            }
        }
        let (k, (_, why)) = first_err.expect("caught");
        // The first settle_cycles cycles behind are tolerated.
        assert_eq!(k, limits().settle_cycles);
        assert!(matches!(
            why,
            Implausible::PositionNotFollowing { error_um: 10_000 }
        ));
    }
}
