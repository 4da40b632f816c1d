//! The real-time path allocates nothing: 10 000 cycles of the whole loop body
//! (simulated drives, kinematics, estimator, gait, limits, telemetry push)
//! while the robot walks, counted by a global allocator.

use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand};
use octopus_control::ControlCommand;
use octopus_control::Controller;
use octopus_gait::GaitState;
use octopus_robot::RobotDescription;
use octopus_sim::{Scenario, SimRobot};
use octopus_telemetry::CycleRecord;

/// The controller and the simulated robot on flat ground, and one loop
/// cycle as `runloop` runs it (exchange, control, telemetry push and drain).
fn rig() -> (
    Controller,
    SimRobot,
    impl FnMut(&mut Controller, &mut SimRobot),
) {
    let robot = RobotDescription::octopus3();
    let sim = SimRobot::new(&robot, &Scenario::builtin("flat").unwrap()).unwrap();
    let ctl = octopus_control::defaults::controller(&robot, sim.cycle_period_s()).unwrap();
    let (mut tx, mut rx) = octopus_telemetry::channel(64);
    let mut fb = BusFeedback::default();
    let mut cmds = [DriveCommand::default(); AXIS_COUNT];
    let step = move |ctl: &mut Controller, sim: &mut SimRobot| {
        let bus = sim.exchange(&cmds, &mut fb);
        let mut rec = CycleRecord::default();
        ctl.cycle(&fb, bus.as_ref().map(|_| ()), &mut cmds, &mut rec);
        tx.push(rec);
        while rx.pop().is_some() {}
    };
    (ctl, sim, step)
}

#[test]
fn ten_thousand_walking_cycles_allocate_nothing() {
    let (mut ctl, mut sim, mut step) = rig();
    ctl.handle(ControlCommand::Enable).unwrap();
    for _ in 0..500 {
        step(&mut ctl, &mut sim);
    }
    ctl.handle(ControlCommand::Stand).unwrap();
    let mut n = 0;
    while ctl.gait_state() != GaitState::Standing {
        step(&mut ctl, &mut sim);
        n += 1;
        assert!(n < 20_000, "did not stand up");
    }
    ctl.handle(ControlCommand::Walk {
        steps: 50,
        stride_m: None,
        heading_rad: 0.0,
    })
    .unwrap();
    // Warm-up into the walk, then count.
    for _ in 0..1000 {
        step(&mut ctl, &mut sim);
    }
    let ((), allocations) = octopus_testkit::count_allocations(|| {
        for i in 0..10_000 {
            step(&mut ctl, &mut sim);
            // Commands are handled on the loop too: refused and accepted ones.
            if i == 3000 {
                assert!(ctl.handle(ControlCommand::Calibrate).is_err());
                assert!(ctl.handle(ControlCommand::Turn { angle_rad: 0.3 }).is_err());
                assert!(ctl.handle(ControlCommand::Enable).is_ok());
            }
            if i == 9990 {
                ctl.handle(ControlCommand::Stop).unwrap();
            }
        }
    });
    assert_eq!(
        ctl.gait_state(),
        GaitState::Walking,
        "the robot kept walking"
    );
    assert!(ctl.fault().is_none(), "{:?}", ctl.fault());
    assert_eq!(allocations, 0, "allocations on the real-time path");
}

#[test]
fn a_fault_episode_allocates_nothing() {
    // A stance drive fault mid-walk (fault machine, held axes, swing legs
    // put down), frame losses into a bus fault, reset-fault and the
    // re-enable: all inside the counted region.
    let (mut ctl, mut sim, mut step) = rig();
    ctl.handle(ControlCommand::Enable).unwrap();
    while !ctl.settled() {
        step(&mut ctl, &mut sim);
    }
    ctl.handle(ControlCommand::Stand).unwrap();
    while ctl.gait_state() != GaitState::Standing {
        step(&mut ctl, &mut sim);
    }
    ctl.handle(ControlCommand::Walk {
        steps: 4,
        stride_m: None,
        heading_rad: 0.0,
    })
    .unwrap();
    for _ in 0..2000 {
        step(&mut ctl, &mut sim);
    }
    let axis = octopus_robot::AxisId::from_index(13).unwrap();
    let fault = octopus_sim::InjectedFault::DriveFault { error_code: 0x7500 };
    let ((), allocations) = octopus_testkit::count_allocations(|| {
        sim.inject_fault(axis, fault);
        for _ in 0..3000 {
            step(&mut ctl, &mut sim);
        }
        sim.lose_frames(50);
        for _ in 0..100 {
            step(&mut ctl, &mut sim);
        }
        ctl.handle(ControlCommand::ResetFault).unwrap();
        for _ in 0..1000 {
            step(&mut ctl, &mut sim);
        }
    });
    assert_eq!(ctl.fault().map(|f| f.cause), None, "recovered");
    assert_eq!(ctl.gait_state(), GaitState::Halted);
    assert_eq!(allocations, 0, "allocations on the real-time path");
}
