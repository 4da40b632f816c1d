//! One leg's state machine driven by hand-made flag sequences.

use super::*;
use octopus_robot::RobotDescription;

const DT: f64 = 0.001;

fn setup() -> (Workspace, GaitConfig) {
    let cfg = GaitConfig::default();
    (Workspace::new(&RobotDescription::octopus3(), &cfg), cfg)
}

fn flags(ground: bool, obstacle: bool) -> ContactFlags {
    ContactFlags { ground, obstacle }
}

/// Steps until the phase changes (or `max` cycles); returns the events seen.
fn run_until_change(
    m: &mut LegMachine,
    f: ContactFlags,
    ws: &Workspace,
    cfg: &GaitConfig,
    max: usize,
) -> Vec<LegEvent> {
    let start = m.phase();
    let mut events = Vec::new();
    for _ in 0..max {
        if let Some(e) = m.step(DT, f, ws, cfg) {
            events.push(e);
        }
        if m.phase() != start {
            break;
        }
    }
    events
}

#[test]
fn situation_a_is_up_forward_down_until_touchdown() {
    let (ws, cfg) = setup();
    let start = cfg.standing_foot_m(4);
    let goal = start + Vec3::new(0.0, 0.0, -0.2);
    let mut m = LegMachine::new(4, start);
    assert_eq!(m.start_swing(goal, &ws, &cfg), LegEvent::LiftOff);
    // The stance flag is still set (detector lag) while lifting: ignored.
    run_until_change(&mut m, flags(true, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::Forward);
    let lifted = m.target_m();
    assert!((lifted - (start + Vec3::new(0.0, cfg.step_lift_m, 0.0))).norm() < 1e-12);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::Down);
    assert!((m.target_m() - Vec3::new(goal.x, lifted.y, goal.z)).norm() < 1e-12);
    // Down for 0.03 m, then touchdown: the target freezes where it is.
    for _ in 0..700 {
        m.step(DT, flags(false, false), &ws, &cfg);
    }
    let at = m.target_m();
    let ev = m.step(DT, flags(true, false), &ws, &cfg);
    assert_eq!(ev, Some(LegEvent::Touchdown { foot_m: at }));
    assert_eq!(m.phase(), LegPhase::Stance);
    assert!(at.y < lifted.y - 0.02 && at.y > lifted.y - 0.04);
}

#[test]
fn situation_b_backs_off_up_and_retries_past_the_blocked_point() {
    let (ws, cfg) = setup();
    let start = cfg.standing_foot_m(3);
    let goal = start + Vec3::new(0.0, 0.0, -0.2);
    let mut m = LegMachine::new(3, start);
    m.start_swing(goal, &ws, &cfg);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    for _ in 0..1000 {
        m.step(DT, flags(false, false), &ws, &cfg);
    }
    let blocked = m.target_m();
    let ev = m.step(DT, flags(false, true), &ws, &cfg);
    assert_eq!(
        ev,
        Some(LegEvent::Blocked {
            retry: 1,
            foot_m: blocked
        })
    );
    assert_eq!(m.phase(), LegPhase::BackOff);
    // Back-off: 0.02 m back (+z) and up as far as the 0.73 m limit allows
    // (0.06 m from the 0.79 m lift height), so 0.02 m is missing: raise asked.
    let events = run_until_change(&mut m, flags(false, true), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::WaitRaise);
    let backed = m.target_m();
    assert!((backed.z - (blocked.z + cfg.back_off_back_m)).abs() < 1e-9);
    assert!((backed.y - (-cfg.min_foot_depth_m)).abs() < 1e-9);
    match events.last() {
        Some(LegEvent::RaiseRequested { raise_m }) => assert!((raise_m - 0.02).abs() < 1e-9),
        e => panic!("{e:?}"),
    }
    // After the raise: forward again, to the planned foothold.
    m.resume_after_raise(&ws, &cfg);
    assert_eq!(m.phase(), LegPhase::Forward);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::Down);
    assert!((m.target_m().z - goal.z).abs() < 1e-9);
}

#[test]
fn a_stale_obstacle_flag_does_not_block_the_retry_but_a_lasting_one_does() {
    let (ws, cfg) = setup();
    let start = cfg.standing_foot_m(4);
    let mut m = LegMachine::new(4, start);
    m.start_swing(start + Vec3::new(0.0, 0.0, -0.2), &ws, &cfg);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::Forward);
    // Set from the first cycle of the move: believed only after the latency.
    let n = (cfg.detection_latency_s / DT) as usize;
    for _ in 0..n - 2 {
        assert_eq!(m.step(DT, flags(false, true), &ws, &cfg), None);
    }
    let mut blocked = false;
    for _ in 0..4 {
        blocked |= matches!(
            m.step(DT, flags(false, true), &ws, &cfg),
            Some(LegEvent::Blocked { .. })
        );
    }
    assert!(blocked);
}

#[test]
fn lift_from_an_obstacle_is_planned_from_the_foot_and_the_height_limit() {
    let (ws, cfg) = setup();
    // Standing on something 0.09 m high: only 0.03 m left below the limit.
    let start = cfg.standing_foot_m(4) + Vec3::new(0.0, 0.09, 0.0);
    let mut m = LegMachine::new(4, start);
    let goal = start + Vec3::new(0.0, 0.0, -0.1);
    m.start_swing(goal, &ws, &cfg);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    let top = m.target_m();
    // Up to the height limit, or just below it where the workspace's top
    // (actuators near their minimum strokes) is too narrow to move forward:
    // from the lift height the whole forward move must be admissible.
    assert!(top.y <= -cfg.min_foot_depth_m + 1e-9);
    assert!(top.y > -cfg.min_foot_depth_m - 0.02, "{top:?}");
    let end = Vec3::new(goal.x, top.y, goal.z);
    assert_eq!(ws.farthest_along(4, &top, &end, HeightLimit::Enforced), end);
    // 1 mm higher, the forward move would not fit (or the limit forbids it).
    let higher = top + Vec3::new(0.0, 0.001, 0.0);
    let end_h = Vec3::new(goal.x, higher.y, goal.z);
    assert!(
        !ws.admits(4, &higher, HeightLimit::Enforced)
            || ws.farthest_along(4, &higher, &end_h, HeightLimit::Enforced) != end_h
    );
}

#[test]
fn no_ground_is_reported_after_the_latency_at_the_bottom() {
    let (ws, cfg) = setup();
    let start = cfg.standing_foot_m(1);
    let mut m = LegMachine::new(1, start);
    m.start_swing(start + Vec3::new(0.0, 0.0, -0.1), &ws, &cfg);
    let mut last = None;
    for _ in 0..100_000 {
        if let Some(e) = m.step(DT, flags(false, false), &ws, &cfg) {
            last = Some(e);
        }
        if m.phase() == LegPhase::Held {
            break;
        }
    }
    let Some(LegEvent::Halted(HaltReason::NoGround { leg: 2, foot_y_m })) = last else {
        panic!("{last:?}");
    };
    // Stopped at the bottom of the workspace, which is admissible.
    assert!(foot_y_m < -1.0);
    assert!(ws.admits(1, &m.target_m(), HeightLimit::Enforced));
    assert!(matches!(
        m.halt(),
        Some(HaltReason::NoGround { leg: 2, .. })
    ));
}

#[test]
fn back_off_stays_low_enough_to_retry_forward_near_the_workspace_top() {
    // The case met on the simulated robot at a 0.10 m brick: the right front
    // foot lifts from 0.1 m behind its footprint (the stance position after
    // a body move), where the top of its workspace is narrow. Backing off
    // to the very height limit there leaves no room to move forward again.
    let (ws, cfg) = setup();
    let start = cfg.standing_foot_m(3) + Vec3::new(0.0, 0.0, 0.1);
    let goal = cfg.standing_foot_m(3) + Vec3::new(0.0, 0.0, -0.1);
    let mut m = LegMachine::new(3, start);
    m.start_swing(goal, &ws, &cfg);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::Forward);
    for _ in 0..300 {
        m.step(DT, flags(false, false), &ws, &cfg);
    }
    let blocked = m.target_m();
    assert!(matches!(
        m.step(DT, flags(false, true), &ws, &cfg),
        Some(LegEvent::Blocked { retry: 1, .. })
    ));
    // Back (straight, at the blocked height) first, then up.
    for _ in 0..20 {
        m.step(DT, flags(false, true), &ws, &cfg);
        assert!(
            (m.target_m().y - blocked.y).abs() < 1e-9,
            "moves back before up"
        );
    }
    let events = run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::WaitRaise, "{events:?}");
    let backed = m.target_m();
    let want = match events.last() {
        Some(LegEvent::RaiseRequested { raise_m }) => *raise_m,
        e => panic!("{e:?}"),
    };
    // What the back-off did not climb, the body raise must give.
    assert!((backed.y - blocked.y + want - cfg.back_off_up_m).abs() < 1e-9);
    m.resume_after_raise(&ws, &cfg);
    run_until_change(&mut m, flags(false, false), &ws, &cfg, 10_000);
    assert_eq!(m.phase(), LegPhase::Down);
    assert!(
        (m.target_m().z - goal.z).abs() < 1e-9,
        "the retry reached the foothold: {:?}",
        m.target_m()
    );
}
