//! The per-cycle path allocates nothing: a counting global allocator around
//! every `Gait::step` of a stand-up, a walk onto a 0.2 m brick (back-offs,
//! body raises, height regulation), a turn and a sit-down.

mod common;

use common::{Brick, Plant, Terrain};
use octopus_gait::{Gait, GaitCommand, GaitConfig, GaitEvent, GaitState, LegEvent};
use octopus_robot::RobotDescription;

// Counting per thread: octopus_testkit's global allocator.

#[test]
fn gait_step_never_allocates() {
    // The counter works: a box while counting is seen.
    octopus_testkit::set_counting(true);
    let probe = std::hint::black_box(Box::new(7u64));
    octopus_testkit::set_counting(false);
    assert_eq!(*probe, 7);
    assert_eq!(
        {
            let n = octopus_testkit::allocations();
            octopus_testkit::reset_count();
            n
        },
        1
    );
    let robot = RobotDescription::octopus3();
    let terrain = Terrain {
        bricks: vec![Brick::new(0.15, 0.7, -0.85, -3.0, 0.2)],
        ..Terrain::default()
    };
    let mut plant = Plant::at_home(&robot, terrain, 20, common::BELLY_Y_M);
    let mut gait = Gait::new(&robot, GaitConfig::default()).unwrap();
    let mut cycles = 0u64;
    let (mut blocked, mut raised) = (0u32, 0u32);
    let mut run = |gait: &mut Gait, plant: &mut Plant, cmd: Option<GaitCommand>| {
        if let Some(cmd) = cmd {
            gait.command(cmd).unwrap();
        }
        loop {
            let inputs = plant.inputs();
            octopus_testkit::set_counting(true);
            let out = gait.step(&inputs);
            octopus_testkit::set_counting(false);
            cycles += 1;
            blocked += out
                .legs
                .iter()
                .filter(|l| matches!(l.event, Some(LegEvent::Blocked { .. })))
                .count() as u32;
            raised += u32::from(matches!(out.event, Some(GaitEvent::BodyRaised { .. })));
            plant.apply(out.legs.map(|l| l.target_m));
            if cmd.is_none()
                || matches!(
                    out.state,
                    GaitState::Standing | GaitState::Home | GaitState::Halted
                )
            {
                return out;
            }
        }
    };
    run(&mut gait, &mut plant, None);
    run(&mut gait, &mut plant, Some(GaitCommand::StandUp));
    let out = run(
        &mut gait,
        &mut plant,
        Some(GaitCommand::Walk {
            steps: 4,
            step_m: 0.1,
            heading_rad: 0.0,
        }),
    );
    assert_eq!((out.state, out.last_fault), (GaitState::Standing, None));
    let out = run(
        &mut gait,
        &mut plant,
        Some(GaitCommand::Turn { angle_rad: 0.3 }),
    );
    assert_eq!(out.state, GaitState::Standing);
    let out = run(&mut gait, &mut plant, Some(GaitCommand::SitDown));
    assert_eq!(out.state, GaitState::Home);
    assert!(cycles > 50_000, "{cycles}");
    // The adaptive paths ran too.
    assert!(
        blocked >= 2 && raised >= 1,
        "blocked {blocked}, raised {raised}"
    );
    assert_eq!(
        octopus_testkit::allocations(),
        0,
        "allocations in {cycles} cycles"
    );
}
