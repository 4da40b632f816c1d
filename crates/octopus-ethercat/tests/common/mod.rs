//! Shared set-up: 18 emulated drives with follower plants, in-process.
#![allow(dead_code)]

use octopus_bus::cia402::ControlWord;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand, OperationMode};
use octopus_ecat_emu::{FaultSwitch, FollowerPlant, Segment, VethPair};
use octopus_ethercat::{EthercatBus, EthercatConfig, LinkFaults};
use octopus_robot::RobotDescription;
use std::sync::{Arc, Mutex};

/// Start length of every follower (m).
pub const START_M: f64 = 0.8;
/// Follower time constant (s).
pub const TAU_S: f64 = 0.02;

pub struct Rig {
    pub bus: EthercatBus,
    _serial: std::sync::MutexGuard<'static, ()>,
    pub segment: Arc<Mutex<Segment>>,
    pub link: Arc<LinkFaults>,
    pub drive_faults: FaultSwitch,
}

/// Test timing: the machine is shared (load up to 9 on 2 cores; stalls of
/// tens of ms were seen), so frames get 50 ms (not 0.9 ms) and mailboxes
/// 1 s; tests run one at a time (`rig` holds a global lock) and start-up
/// runs fewer DC static-sync frames.
pub fn test_config() -> EthercatConfig {
    EthercatConfig {
        pdu_timeout_us: 50_000,
        // Start-up frames wait longer than cyclic ones (the validation
        // rule), so a cyclic frame is never resent within its deadline.
        startup_pdu_timeout_us: 100_000,
        mailbox_timeout_ms: 1_000,
        // Well above the 50 ms frame timeout so one slow cycle does not trip
        // it; the 1 s link-down test still does.
        sm_watchdog_ms: 500,
        dc_static_sync_iterations: 100,
        // One start-up over veth failed in about seven full-suite runs, with
        // a PDU timeout after all three attempts (6600 frames, one reply late
        // and one missing). A single late or lost reply anywhere in start-up
        // is retried fine (checked at frames 10 to 7000 over veth), so this
        // was the shared machine stalling more than once; five attempts ride
        // that out. The start-up error now names the first failure too.
        // CI then failed with all five attempts spent in 2.3 s after 3 late
        // replies: attempts followed each other at once, so a stall covered
        // several of them. Attempts now pause (>= 200 ms) for late replies
        // to drain, and the tests allow eight.
        startup_attempts: 8,
        ..EthercatConfig::default()
    }
}

/// [`test_config`] for tests that assert every cycle is good: frames get
/// 5 s. The shared VM stalls now and then for 50 to 100 ms as a whole
/// (measured: 2 to 3 frames in 200 000 timed out at 50 ms in-process, at
/// real-time and at normal priority alike, with every reply received), so
/// a run of thousands of cycles at 50 ms is not all good by construction.
/// Fault tests keep the 50 ms: there each lost frame costs one timeout.
pub fn steady_config() -> EthercatConfig {
    EthercatConfig {
        pdu_timeout_us: 5_000_000,
        startup_pdu_timeout_us: 5_000_000,
        // Above the frame timeout, as in test_config.
        sm_watchdog_ms: 6_000,
        ..test_config()
    }
}

pub fn segment(desc: &RobotDescription) -> (Arc<Mutex<Segment>>, FaultSwitch) {
    let plant = FollowerPlant::new(desc, START_M, TAU_S);
    let faults = plant.faults();
    (
        Arc::new(Mutex::new(Segment::for_robot(desc, Box::new(plant)))),
        faults,
    )
}

static SERIAL: Mutex<()> = Mutex::new(());

/// Takes the global test lock (ignoring poisoning by a failed test).
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn rig(config: EthercatConfig) -> Rig {
    let guard = serial();
    // The calling thread plays the control loop: real-time like on the
    // robot, so the loaded test machine does not stall it (ignored if not
    // permitted).
    octopus_ethercat::transport::set_fifo_priority(20);
    let desc = RobotDescription::octopus3();
    let (segment, drive_faults) = segment(&desc);
    let link = Arc::new(LinkFaults::default());
    let bus =
        EthercatBus::in_process(config, &desc, segment.clone(), link.clone()).expect("start-up");
    Rig {
        bus,
        _serial: guard,
        segment,
        link,
        drive_faults,
    }
}

pub fn csp(targets_m: [f64; AXIS_COUNT]) -> [DriveCommand; AXIS_COUNT] {
    std::array::from_fn(|i| DriveCommand {
        target_position_m: targets_m[i],
        control_word: ControlWord::ENABLE_OPERATION,
        mode: OperationMode::CyclicSyncPosition,
    })
}

/// Runs `n` cycles at `target_m` on every axis, paced at 1 kHz.
pub fn run(
    bus: &mut EthercatBus,
    target_m: f64,
    n: usize,
    fb: &mut BusFeedback,
) -> Vec<Result<(), octopus_bus::BusError>> {
    (0..n)
        .map(|_| {
            let r = bus.exchange(&csp([target_m; AXIS_COUNT]), fb);
            std::thread::sleep(std::time::Duration::from_micros(900));
            r
        })
        .collect()
}

/// A veth pair for one test (`oc<tag><pid>m/s`), deleted when dropped;
/// None, with the reason printed, where it cannot be made (not root).
pub fn veth_pair(tag: &str) -> Option<VethPair> {
    match VethPair::create(&format!("oc{tag}")) {
        Ok(v) => Some(v),
        Err(e) => {
            eprintln!("SKIPPED: cannot create a veth pair: {e}");
            None
        }
    }
}
