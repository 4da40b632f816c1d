//! The backend over a real veth pair: our AF_PACKET transport on one end,
//! the emulated segment served on the other. Needs root to create the
//! pair; skips with a printed reason otherwise.

mod common;

use common::*;
use octopus_bus::cia402::Cia402State;
use octopus_bus::{AXIS_COUNT, AxisId, BusError, BusFeedback, DriveBus};
use octopus_ecat_emu::al::AlState;
use octopus_ecat_emu::net::SegmentServer;
use octopus_ethercat::{BusState, EthercatBus};
use octopus_robot::RobotDescription;
use std::time::{Duration, Instant};

#[test]
fn over_veth_drives_reach_op_enable_follow_and_survive_the_link_going_down() {
    let _serial = serial();
    let Some(veth) = Veth::create("v") else {
        return;
    };
    let desc = RobotDescription::octopus3();
    let (segment, _faults) = segment(&desc);
    let _server = SegmentServer::start(&veth.sub, segment.clone()).expect("serve segment");
    let mut bus = EthercatBus::open(test_config(), &desc, &veth.main).expect("start-up over veth");
    for i in 0..AXIS_COUNT {
        assert_eq!(segment.lock().unwrap().device(i).al_state(), AlState::Op);
    }
    assert_eq!(
        bus.sdo_read_u32(
            AxisId {
                leg: 6,
                actuator: 3
            },
            0x1018,
            4
        )
        .unwrap(),
        18
    );
    bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    let target = START_M + 0.004;
    let res = run(&mut bus, target, 300, &mut fb);
    assert!(
        res.iter().all(|r| r.is_ok()),
        "{:?} {:?} {:?}",
        res.iter().find(|r| r.is_err()),
        bus.stats(),
        bus.transport_stats()
    );
    for (i, a) in fb.axes.iter().enumerate() {
        assert!(
            (a.position_m - target).abs() < 1e-5,
            "axis {i} at {}",
            a.position_m
        );
        assert_eq!(a.status_word.state(), Cia402State::OperationEnabled);
    }

    // Interface down for 1 s: sends fail, the bus reports the link down.
    veth.set_main_up(false);
    let t0 = Instant::now();
    let mut errors = Vec::new();
    while t0.elapsed() < Duration::from_secs(1) {
        if let Err(e) = bus.exchange(&csp([target; AXIS_COUNT]), &mut fb) {
            errors.push(e);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        errors
            .iter()
            .any(|e| matches!(e, BusError::LinkDown { interface } if *interface == veth.main)),
        "{errors:?}"
    );
    assert_eq!(bus.state(), BusState::LinkLost);
    veth.set_main_up(true);
    let t1 = Instant::now();
    while bus.exchange(&csp([target; AXIS_COUNT]), &mut fb).is_err() {
        assert!(
            t1.elapsed() < Duration::from_secs(20),
            "no recovery after the link returned"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(bus.state(), BusState::Running);
    bus.enable().expect("re-enable after the link returned");
    let res = run(&mut bus, START_M, 300, &mut fb);
    assert!(res.iter().all(|r| r.is_ok()));
    assert!(
        fb.axes
            .iter()
            .all(|a| (a.position_m - START_M).abs() < 1e-5)
    );
    let t = bus.transport_stats();
    assert!(t.send_errors > 0, "the down interface refused sends: {t:?}");
}
