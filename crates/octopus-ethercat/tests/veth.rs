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
    let Some(veth) = veth_pair("v") else {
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
    veth.set_main_up(false).expect("ip link set down");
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
            .any(|e| matches!(e, BusError::LinkDown { interface } if **interface == *veth.main)),
        "{errors:?}"
    );
    assert_eq!(bus.state(), BusState::LinkLost);
    veth.set_main_up(true).expect("ip link set up");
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

/// ethercrab issue 293, over a real interface: one reply arriving after the
/// PDU timeout ends ethercrab's bundled `tx_rx_task` for good, while our
/// transport refuses the stale reply and keeps the bus running. Needs the
/// `ethercrab-task` feature (`cargo test --release -p octopus-ethercat
/// --features ethercrab-task --test veth`).
#[cfg(feature = "ethercrab-task")]
#[test]
fn a_late_reply_ends_ethercrabs_task_but_not_ours() {
    let _serial = serial();
    let desc = RobotDescription::octopus3();
    let config = octopus_ethercat::EthercatConfig {
        sm_watchdog_ms: 2000,
        ..test_config()
    };
    let late_us = config.pdu_timeout_us * 3 / 2;
    let mut outcomes = Vec::new();
    // Ours first: ethercrab's bundled task leaves its thread behind when it
    // dies, and that thread disturbed the next start-up on the machine
    // (a start-up PDU timeout, about one run in two under load).
    for ethercrab_task in [false, true] {
        let Some(veth) = veth_pair(if ethercrab_task { "e" } else { "o" }) else {
            return;
        };
        let (segment, _faults) = segment(&desc);
        let server = SegmentServer::start(&veth.sub, segment).expect("serve segment");
        let opened = if ethercrab_task {
            EthercatBus::open_with_ethercrab_task(config.clone(), &desc, &veth.main)
        } else {
            EthercatBus::open(config.clone(), &desc, &veth.main)
        };
        let mut bus = match opened {
            Ok(bus) => bus,
            // ethercrab's bundled task dies on the first late reply, and on a
            // loaded machine that can already happen during start-up: the
            // defect under test, so it counts as no cycle ridden through.
            Err(e) if ethercrab_task => {
                eprintln!("ethercrab task did not even start up: {e}");
                outcomes.push(0);
                continue;
            }
            Err(e) => panic!("start-up over veth: {e:?}"),
        };
        let mut fb = BusFeedback::default();
        assert!(
            run(&mut bus, START_M, 10, &mut fb)
                .iter()
                .all(|r| r.is_ok())
        );
        server
            .faults()
            .delay_us
            .store(late_us, std::sync::atomic::Ordering::SeqCst);
        server
            .faults()
            .delay_next
            .store(1, std::sync::atomic::Ordering::SeqCst);
        // The late cycle rides through; then 200 more cycles.
        let res = run(&mut bus, START_M, 200, &mut fb);
        outcomes.push(res.iter().filter(|r| r.is_ok()).count());
    }
    // outcomes[0]: ours, outcomes[1]: ethercrab's task.
    outcomes.reverse();
    eprintln!(
        "cycles ok after the late reply: ethercrab task {}, own {}",
        outcomes[0], outcomes[1]
    );
    // ethercrab's task died with the late reply: only the budget's cycles
    // after it rode through; ours answered every cycle.
    assert!(
        outcomes[0] < 10,
        "ethercrab task: {} of 200 cycles ok",
        outcomes[0]
    );
    assert_eq!(
        outcomes[1], 200,
        "own transport: {} of 200 cycles ok",
        outcomes[1]
    );
}
