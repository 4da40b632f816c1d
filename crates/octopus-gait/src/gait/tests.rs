//! Command validation and fault handling, with a trivial plant (measured =
//! target, no contacts) since no leg swings here.

use super::*;

fn home_inputs(robot: &RobotDescription) -> GaitInputs {
    GaitInputs {
        dt_s: 0.001,
        legs: std::array::from_fn(|i| {
            let leg = &robot.legs[i];
            let k = octopus_kinematics::LegKinematics::new(leg.geometry);
            let st = leg.geometry.strokes();
            let l = Vec3::new(st[0].min_m, st[1].min_m, st[2].min_m);
            LegInput {
                foot_m: leg.mounting.to_body(&k.forward(&l, None).unwrap().foot_m),
                ground_contact: false,
                obstacle_contact: false,
            }
        }),
    }
}

/// Runs the gait with measured = last target until it stands.
fn standing() -> Gait {
    let robot = RobotDescription::octopus3();
    let mut g = Gait::new(&robot, GaitConfig::default()).unwrap();
    let mut inp = home_inputs(&robot);
    let out = g.step(&inp);
    assert_eq!(out.state, GaitState::Home);
    g.command(GaitCommand::StandUp).unwrap();
    for _ in 0..100_000 {
        let out = g.step(&inp);
        for i in 0..LEG_COUNT {
            inp.legs[i].foot_m = out.legs[i].target_m;
        }
        if out.state == GaitState::Standing {
            // The standing pose is the footprint at the standing height.
            for i in 0..LEG_COUNT {
                assert!((out.legs[i].target_m - g.cfg.standing_foot_m(i)).norm() < 1e-12);
            }
            return g;
        }
    }
    panic!("never stood up");
}

#[test]
fn commands_in_the_wrong_state_are_refused() {
    let robot = RobotDescription::octopus3();
    let mut g = Gait::new(&robot, GaitConfig::default()).unwrap();
    let walk = GaitCommand::Walk {
        steps: 1,
        step_m: 0.1,
        heading_rad: 0.0,
    };
    for cmd in [walk, GaitCommand::Stop, GaitCommand::SitDown] {
        assert!(matches!(
            g.command(cmd),
            Err(GaitError::WrongState {
                state: GaitState::Home,
                ..
            })
        ));
    }
    g.step(&home_inputs(&robot));
    g.command(GaitCommand::StandUp).unwrap();
    assert!(matches!(
        g.command(GaitCommand::StandUp),
        Err(GaitError::WrongState {
            state: GaitState::StandingUp,
            ..
        })
    ));
    let mut g = standing();
    assert!(g.command(GaitCommand::StandUp).is_err());
    g.command(walk).unwrap();
    assert!(matches!(
        g.command(walk),
        Err(GaitError::WrongState {
            state: GaitState::Walking,
            ..
        })
    ));
    assert!(g.command(GaitCommand::SitDown).is_err());
}

#[test]
fn walk_parameters_are_validated_before_anything_moves() {
    let mut g = standing();
    let before = g.targets();
    let walk = |steps, step_m, heading_rad| GaitCommand::Walk {
        steps,
        step_m,
        heading_rad,
    };
    assert_eq!(g.command(walk(0, 0.1, 0.0)), Err(GaitError::ZeroSteps));
    assert!(matches!(
        g.command(walk(3, f64::NAN, 0.0)),
        Err(GaitError::NotFinite {
            param: "step_m",
            ..
        })
    ));
    assert!(matches!(
        g.command(walk(3, 0.1, f64::INFINITY)),
        Err(GaitError::NotFinite {
            param: "heading_rad",
            ..
        })
    ));
    assert!(matches!(
        g.command(walk(3, -0.1, 0.0)),
        Err(GaitError::StepNotPositive { .. })
    ));
    let Err(GaitError::OutOfWorkspace { max_step_m, .. }) = g.command(walk(3, 0.6, 0.0)) else {
        panic!("a 0.6 m step must not fit the workspace");
    };
    // The reported limit is the real one: just below it is accepted, just
    // above it refused.
    assert!(max_step_m > 0.1 && max_step_m < 0.6, "{max_step_m}");
    assert!(g.command(walk(1, max_step_m * 1.01, 0.0)).is_err());
    assert!(matches!(
        g.command(GaitCommand::Turn { angle_rad: 0.0 }),
        Err(GaitError::ZeroAngle)
    ));
    assert!(matches!(
        g.command(GaitCommand::Turn {
            angle_rad: f64::NAN
        }),
        Err(GaitError::NotFinite { .. })
    ));
    assert_eq!(g.state(), GaitState::Standing);
    assert_eq!(g.targets(), before);
    g.command(walk(1, max_step_m * 0.99, 0.0)).unwrap();
    assert_eq!(g.state(), GaitState::Walking);
}

#[test]
fn sideways_steps_have_their_own_limit() {
    let g = standing();
    let m = |h: f64, s: f64| Motion {
        t: Vec3::new(-h.sin(), 0.0, -h.cos()) * s,
        yaw_rad: 0.0,
    };
    assert!(g.check_motion(&m(0.0, 0.1)).is_ok());
    assert!(
        g.check_motion(&m(std::f64::consts::FRAC_PI_2, 0.05))
            .is_ok()
    );
    assert!(
        g.check_motion(&m(std::f64::consts::FRAC_PI_2, 0.5))
            .is_err()
    );
}

#[test]
fn a_foot_that_does_not_follow_halts_the_gait() {
    let mut g = standing();
    let mut inp = GaitInputs {
        dt_s: 0.001,
        legs: std::array::from_fn(|i| LegInput {
            foot_m: g.legs[i].target_m(),
            ground_contact: true,
            obstacle_contact: false,
        }),
    };
    inp.legs[2].foot_m.y += 0.08;
    let out = g.step(&inp);
    assert_eq!(out.state, GaitState::Halted);
    assert!(matches!(
        out.event,
        Some(GaitEvent::Halted(HaltReason::TrackingError { leg: 3, .. }))
    ));
    // Halted holds every target and refuses motion, but may sit down.
    let held = g.targets();
    inp.legs[2].foot_m.y -= 0.08;
    assert_eq!(g.step(&inp).legs.map(|l| l.target_m), held);
    assert!(g.command(GaitCommand::Stop).is_err());
    g.command(GaitCommand::SitDown).unwrap();
    // Sitting down ends at home with every leg reset, ready to stand again.
    inp.legs[2].foot_m = g.legs[2].target_m();
    let mut out = g.step(&inp);
    for _ in 0..100_000 {
        if out.state == GaitState::Home {
            break;
        }
        for i in 0..LEG_COUNT {
            inp.legs[i].foot_m = out.legs[i].target_m;
        }
        out = g.step(&inp);
    }
    assert_eq!(out.state, GaitState::Home);
    assert!(out.legs.iter().all(|l| l.phase == LegPhase::Stance));
    g.command(GaitCommand::StandUp).unwrap();
}

#[test]
fn bad_cycle_time_and_non_finite_feet_halt() {
    let mut g = standing();
    let inp = GaitInputs {
        dt_s: f64::NAN,
        legs: std::array::from_fn(|i| LegInput {
            foot_m: g.legs[i].target_m(),
            ground_contact: true,
            obstacle_contact: false,
        }),
    };
    assert!(matches!(
        g.step(&inp).last_fault,
        Some(HaltReason::BadTimeStep { .. })
    ));
    let mut g = standing();
    let mut inp = GaitInputs { dt_s: 0.001, ..inp };
    inp.legs[5].foot_m.x = f64::NAN;
    assert_eq!(
        g.step(&inp).last_fault,
        Some(HaltReason::NonFiniteInput { leg: 6 })
    );
}

#[test]
fn invalid_config_is_refused() {
    let cfg = GaitConfig {
        step_lift_m: -0.1,
        ..GaitConfig::default()
    };
    let e = Gait::new(&RobotDescription::octopus3(), cfg).unwrap_err();
    assert!(e.to_string().contains("step_lift_m"), "{e}");
}

#[test]
fn standing_support_is_all_six_legs_with_a_wide_margin() {
    let g = standing();
    let s = g.support();
    assert_eq!((s.legs, s.left, s.right), (6, 3, 3));
    // Hexagon (±0.3, ∓0.65), (±0.45, 0): nearest edges to the centre are the
    // front and rear ones at |z| = 0.65 and the slanted sides at
    // |(0.45·0.65)| / hypot(0.15, 0.65) = 0.439 m; the CoM is near the origin.
    let slanted = 0.45 * 0.65 / 0.15f64.hypot(0.65);
    assert!((s.margin_m - slanted).abs() < 0.01, "{}", s.margin_m);
}

fn all_in_contact(g: &Gait) -> GaitInputs {
    GaitInputs {
        dt_s: 0.001,
        legs: std::array::from_fn(|i| LegInput {
            foot_m: g.legs[i].target_m(),
            ground_contact: true,
            obstacle_contact: false,
        }),
    }
}

#[test]
fn supporting_feet_that_lose_contact_halt_the_gait_when_the_rest_cannot_hold_it() {
    let mut g = standing();
    let mut inp = all_in_contact(&g);
    // A flicker shorter than the detection latency is tolerated.
    inp.legs[4].ground_contact = false;
    for _ in 0..50 {
        assert_eq!(g.step(&inp).state, GaitState::Standing);
    }
    inp.legs[4].ground_contact = true;
    g.step(&inp);
    // One foot unloaded for good while five others hold the centre of mass:
    // on six feet the load split is indeterminate, a light foot is no fault.
    inp.legs[4].ground_contact = false;
    for _ in 0..300 {
        assert_eq!(g.step(&inp).state, GaitState::Standing);
    }
    // Legs 4 and 6 as well: only the left side reports contact.
    inp.legs[3].ground_contact = false;
    inp.legs[5].ground_contact = false;
    let mut out = g.step(&inp);
    for _ in 0..200 {
        out = g.step(&inp);
    }
    assert_eq!(out.state, GaitState::Halted);
    assert_eq!(out.last_fault, Some(HaltReason::SupportLost { leg: 4 }));
}

#[test]
fn a_tripod_does_not_lift_off_a_supporting_tripod_foot_without_contact() {
    let mut g = standing();
    let mut inp = all_in_contact(&g);
    // Leg 2 belongs to tripod 2-4-6, which carries the robot while 1-3-5
    // (the first to swing) is in the air.
    inp.legs[1].ground_contact = false;
    g.command(GaitCommand::Walk {
        steps: 2,
        step_m: 0.1,
        heading_rad: 0.0,
    })
    .unwrap();
    let mut out = g.step(&inp);
    for _ in 0..300 {
        out = g.step(&inp);
        assert!(
            out.legs.iter().all(|l| l.phase == LegPhase::Stance),
            "no leg lifts"
        );
    }
    assert_eq!(out.state, GaitState::Halted);
    assert_eq!(out.last_fault, Some(HaltReason::SupportLost { leg: 2 }));
}

#[test]
fn an_external_fault_halts_a_motion_and_holds_every_foot() {
    // Standing still there is nothing to stop: the gait stays standing.
    let mut g = standing();
    assert!(!g.halt_external());
    assert_eq!(g.state(), GaitState::Standing);
    // Mid-swing: the gait halts, the swinging legs are held where they are
    // and the targets no longer move.
    let mut inp = all_in_contact(&g);
    g.command(GaitCommand::Walk {
        steps: 2,
        step_m: 0.1,
        heading_rad: 0.0,
    })
    .unwrap();
    let mut out = g.step(&inp);
    for _ in 0..400 {
        for i in 0..LEG_COUNT {
            inp.legs[i].foot_m = out.legs[i].target_m;
            inp.legs[i].ground_contact = !out.legs[i].phase.is_swinging();
        }
        out = g.step(&inp);
    }
    assert!(
        out.legs.iter().any(|l| l.phase.is_swinging()),
        "a leg swings"
    );
    assert!(g.halt_external());
    let held = g.step(&inp);
    assert_eq!(held.state, GaitState::Halted);
    assert_eq!(held.last_fault, Some(HaltReason::External));
    for _ in 0..100 {
        let again = g.step(&inp);
        for i in 0..LEG_COUNT {
            assert_eq!(again.legs[i].target_m, held.legs[i].target_m);
            assert!(!again.legs[i].phase.is_swinging() || again.legs[i].phase == LegPhase::Held);
        }
    }
    // Halted: walking is refused, sitting down is the way on.
    assert!(matches!(
        g.command(GaitCommand::Walk {
            steps: 1,
            step_m: 0.1,
            heading_rad: 0.0
        }),
        Err(GaitError::WrongState { .. })
    ));
}

#[test]
fn reseeding_moves_the_targets_to_the_measured_feet_only_at_rest() {
    let mut g = standing();
    let moved: [Vec3; LEG_COUNT] =
        std::array::from_fn(|i| g.legs[i].target_m() + Vec3::new(0.002, -0.003, 0.001));
    g.reseed(&moved).unwrap();
    let inp = all_in_contact(&g);
    let out = g.step(&inp);
    for (l, m) in out.legs.iter().zip(moved) {
        assert_eq!(l.target_m, m);
    }
    // Non-finite feet are refused and change nothing.
    let mut bad = moved;
    bad[3].y = f64::NAN;
    assert!(matches!(g.reseed(&bad), Err(GaitError::NotFinite { .. })));
    assert_eq!(g.legs[3].target_m(), moved[3]);
    // While walking the plan owns the targets: refused.
    g.command(GaitCommand::Walk {
        steps: 1,
        step_m: 0.1,
        heading_rad: 0.0,
    })
    .unwrap();
    assert!(matches!(
        g.reseed(&moved),
        Err(GaitError::WrongState {
            state: GaitState::Walking,
            ..
        })
    ));
}
