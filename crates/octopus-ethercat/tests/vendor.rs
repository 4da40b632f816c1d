//! Drives we did not write: the emulator's quirks stand in for third-party
//! drives (read-only sync parameters, no 0x6078, a current object never
//! filled, slow replies while booting) and start-up copes with each by the
//! documented fallback or refuses, naming the drive.

mod common;

use common::*;
use octopus_bus::{AXIS_COUNT, AxisId, BusError, BusFeedback, DriveBus, FaultKind, Implausible};
use octopus_ecat_emu::{CurrentActual, DriveConfig, FollowerPlant, Segment};
use octopus_ethercat::{
    CurrentSource, DriveModel, EthercatBus, EthercatConfig, EthercatError, LinkFaults, PdoEntry,
    SyncPolicy,
};
use octopus_robot::RobotDescription;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// 18 emulated drives; `edit` changes drive `k`'s configuration.
fn segment_with(edit: impl Fn(usize, &mut DriveConfig)) -> Arc<Mutex<Segment>> {
    let desc = RobotDescription::octopus3();
    let base = DriveConfig::from_description(&desc.drive);
    let configs = (0..AXIS_COUNT)
        .map(|k| {
            let mut c = base.clone();
            c.identity.serial = k as u32 + 1;
            edit(k, &mut c);
            c
        })
        .collect();
    Arc::new(Mutex::new(Segment::new(
        configs,
        Box::new(FollowerPlant::new(&desc, START_M, TAU_S)),
    )))
}

fn start(
    config: EthercatConfig,
    segment: Arc<Mutex<Segment>>,
) -> (Result<EthercatBus, EthercatError>, Arc<LinkFaults>) {
    let desc = RobotDescription::octopus3();
    let link = Arc::new(LinkFaults::default());
    (
        EthercatBus::in_process(config, &desc, segment, link.clone()),
        link,
    )
}

fn read_only_sync(k: usize, c: &mut DriveConfig) {
    if k == 3 || k == 11 {
        c.quirks.sync_params_read_only = true;
    }
}

#[test]
fn read_only_sync_parameters_keep_sync0_with_the_drives_own_cycle() {
    let _g = serial();
    let (bus, _) = start(test_config(), segment_with(read_only_sync));
    // Before: the abort 0x06010002 on 0x1C32 stopped start-up.
    let mut bus = bus.expect("start-up with read-only 0x1C32");
    let w = bus.startup_warnings();
    assert_eq!(w.len(), 2, "{w:?}");
    assert!(w[0].contains("leg 2 actuator 1"), "{w:?}");
    assert!(w[0].contains("0x06010002"), "{w:?}");
    assert!(w[0].contains("SYNC0 kept"), "{w:?}");
    assert!(w[1].contains("leg 4 actuator 3"), "{w:?}");
    // SYNC0 and drift compensation run: the drives' own cycle (1 ms) is ours.
    assert!(bus.dc_compensating());
    bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    let res = run(&mut bus, START_M + 0.002, 200, &mut fb);
    assert!(res.iter().all(|r| r.is_ok()), "{res:?}");
    assert!((fb.axes[3].position_m - (START_M + 0.002)).abs() < 1e-5);
}

#[test]
fn a_model_that_insists_on_writing_the_sync_mode_names_drive_step_and_abort() {
    let _g = serial();
    let mut config = test_config();
    let d = config.drives[0];
    config.drive_model = vec![DriveModel {
        name: "strict".into(),
        vendor_id: d.vendor_id,
        product_code: d.product_code,
        rx_pdo: None,
        tx_pdo: None,
        counts_per_m: None,
        current_source: None,
        current_scale_a_per_unit: None,
        sync: SyncPolicy::Write,
        fixed_pdo_mapping: false,
    }];
    let (bus, _) = start(config, segment_with(read_only_sync));
    let e = bus.unwrap_err();
    let cause = e.cause();
    assert_eq!(cause.axis, AxisId::from_index(3), "{e}");
    assert_eq!(cause.step, Some(octopus_bus::StartupStep::SyncMode), "{e}");
    assert!(
        matches!(
            cause.kind,
            FaultKind::SdoAbort {
                index: 0x1C32,
                code: 0x0601_0002,
                ..
            }
        ),
        "{cause:?}"
    );
    assert!(
        cause.to_string().contains("write of a read-only object"),
        "{cause}"
    );
}

#[test]
fn free_run_by_model_needs_no_sync_object_at_all() {
    let _g = serial();
    let mut config = test_config();
    let d = config.drives[0];
    config.drive_model = vec![DriveModel {
        name: "free".into(),
        vendor_id: d.vendor_id,
        product_code: d.product_code,
        rx_pdo: None,
        tx_pdo: None,
        counts_per_m: None,
        current_source: None,
        current_scale_a_per_unit: None,
        sync: SyncPolicy::FreeRun,
        fixed_pdo_mapping: false,
    }];
    let (bus, _) = start(config, segment_with(read_only_sync));
    let mut bus = bus.expect("free run");
    assert!(!bus.dc_compensating());
    bus.enable().expect("enable");
}

/// Drive 5 has no 0x6078 and another product code.
fn no_current_actual(k: usize, c: &mut DriveConfig) {
    if k == 5 {
        c.quirks.current_actual = CurrentActual::Absent;
        c.identity.product_code = 0x0000_0403;
    }
}

#[test]
fn a_drive_without_0x6078_is_refused_by_name_and_runs_with_its_model() {
    let _g = serial();
    let mut config = test_config();
    config.drives[5].product_code = 0x0000_0403;
    let (bus, _) = start(config.clone(), segment_with(no_current_actual));
    let e = bus.unwrap_err();
    let cause = e.cause();
    assert_eq!(cause.axis, AxisId::from_index(5), "{e}");
    assert!(
        matches!(
            cause.kind,
            FaultKind::SdoAbort {
                code: 0x0602_0000,
                ..
            }
        ),
        "{e}"
    );
    // Its model maps 0x6077 (torque actual, per mille of rated torque:
    // the same per-mille scale as the current here) instead.
    let mut tx = config.tx_pdo.clone();
    for e in tx.iter_mut() {
        if e.index == 0x6078 {
            *e = PdoEntry {
                index: 0x6077,
                sub: 0,
                bits: 16,
            };
        }
    }
    config.drive_model = vec![DriveModel {
        name: "no current object".into(),
        vendor_id: config.drives[5].vendor_id,
        product_code: 0x0000_0403,
        rx_pdo: None,
        tx_pdo: Some(tx),
        counts_per_m: None,
        current_source: Some(CurrentSource::TorqueActual),
        current_scale_a_per_unit: None,
        sync: SyncPolicy::Auto,
        fixed_pdo_mapping: false,
    }];
    let (bus, _) = start(config, segment_with(no_current_actual));
    let mut bus = bus.expect("start-up with the model");
    assert_eq!(bus.profiles()[5].model, "no current object");
    bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    // Moving: the plant's viscous force shows as current on axis 5 too.
    let mut seen = 0.0f64;
    for k in 0..300 {
        let target = START_M + 0.01 * k as f64 / 300.0;
        bus.exchange(&csp([target; AXIS_COUNT]), &mut fb)
            .expect("exchange");
        seen = seen.max(fb.axes[5].current_a.abs());
        std::thread::sleep(Duration::from_micros(900));
    }
    assert!(seen > 0.0, "no current from 0x6077");
}

#[test]
fn a_drive_whose_current_never_changes_is_refused_before_motion_by_name() {
    let _g = serial();
    let seg = segment_with(|k, c| {
        if k == 7 {
            c.quirks.current_actual = CurrentActual::StuckZero;
        }
    });
    let (bus, _) = start(test_config(), seg);
    let mut bus = bus.expect("start-up");
    bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    // The first centimetre of a stand-up, ramped over 1 s.
    let mut refused = None;
    for k in 0..1000 {
        let target = START_M + 0.01 * k as f64 / 1000.0;
        match bus.exchange(&csp([target; AXIS_COUNT]), &mut fb) {
            Ok(()) => {}
            Err(e) => {
                refused = Some((k, e, fb.axes[7].position_m - START_M));
                break;
            }
        }
        std::thread::sleep(Duration::from_micros(900));
    }
    let (k, e, travel_m) = refused.expect("a stuck current was accepted");
    let BusError::Fault(f) = e else {
        panic!("{e:?}")
    };
    assert_eq!(f.axis, AxisId::from_index(7), "{f}");
    assert!(
        matches!(
            f.kind,
            FaultKind::Implausible(Implausible::CurrentNotLive { .. })
        ),
        "{f}"
    );
    // Refused within the load-proving travel (2 mm) of a 10 mm move.
    assert!(
        travel_m < 0.003,
        "refused only after {travel_m} m (cycle {k})"
    );
    // ... and it stays refused while the drives are powered.
    assert!(bus.exchange(&csp([START_M; AXIS_COUNT]), &mut fb).is_err());
    eprintln!("refused after {travel_m:.4} m, cycle {k}: {f}");
}

#[test]
fn slow_replies_while_the_drives_boot_do_not_cost_a_start_up_attempt() {
    let _g = serial();
    let desc = RobotDescription::octopus3();
    let (segment, _) = segment(&desc);
    let link = Arc::new(LinkFaults::default());
    // Every reply 1 to 8 ms late for the first 1.5 s (scan, EEPROM,
    // mailbox set-up), with the robot's real start-up frame timeout.
    link.slow_for(Duration::from_millis(1500), 1_000, 8_000, 17);
    let config = EthercatConfig {
        startup_attempts: 1,
        pdu_timeout_us: 20_000,
        startup_pdu_timeout_us: 20_000,
        ..test_config()
    };
    let mut bus = EthercatBus::in_process(config, &desc, segment, link)
        .expect("start-up under 1-8 ms replies in one attempt");
    bus.enable().expect("enable");
}

#[test]
fn a_reply_later_than_the_start_up_timeout_is_retried_not_fatal() {
    let _g = serial();
    let desc = RobotDescription::octopus3();
    let (segment, _) = segment(&desc);
    let link = Arc::new(LinkFaults::default());
    // The first three replies come after the start-up frame timeout:
    // ethercrab sends those frames again (startup_frame_retries).
    link.delay_us
        .store(150_000, std::sync::atomic::Ordering::SeqCst);
    link.delay_next
        .store(3, std::sync::atomic::Ordering::SeqCst);
    let config = EthercatConfig {
        startup_attempts: 1,
        ..test_config()
    };
    let mut bus = EthercatBus::in_process(config, &desc, segment, link)
        .expect("start-up in one attempt despite three late replies");
    bus.enable().expect("enable");
}
