//! After start-up the cyclic exchange allocates nothing on the control
//! thread: a counting global allocator, armed only on the thread that calls
//! `exchange`, counts every allocation (and prints the backtrace of the
//! first few) over 5000 cycles, in-process and over veth, with DC drift
//! compensation on (the default: FRMW of the reference clock's system time
//! every cycle). The in-process emulator and the transport run on other
//! threads and are not counted.
//!
//! Before ethercrab was built without `std`, its timers were
//! `async_io::Timer`s registered in async-io's reactor (a BTreeMap behind a
//! mutex shared with async-io's thread): 0 to 1223 allocations per 1000
//! cycles depending on load. With the `ethercrab-task` feature those timers
//! come back, so this test is compiled out there.
#![cfg(not(feature = "ethercrab-task"))]

mod common;

use common::*;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus};
use octopus_ecat_emu::net::SegmentServer;
use octopus_ethercat::EthercatBus;
use octopus_robot::RobotDescription;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
/// Count allocations on the transport thread too.
static TRANSPORT_ARMED: AtomicBool = AtomicBool::new(false);
static TRANSPORT_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// Whether the calling thread is a transport thread (by its name, read
/// without allocating).
fn on_transport_thread() -> bool {
    let mut name = [0u8; 16];
    // SAFETY: writes at most 16 bytes (NUL included) into our buffer.
    let rc = unsafe {
        libc::pthread_getname_np(libc::pthread_self(), name.as_mut_ptr().cast(), name.len())
    };
    rc == 0 && name.starts_with(b"ecat-tx-rx")
}

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

/// Backtraces printed per test run (capturing one is slow).
const SHOW: u64 = 5;

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            let n = ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            if n < SHOW {
                // Capturing allocates: disarm meanwhile.
                ARMED.with(|a| a.set(false));
                let bt = std::backtrace::Backtrace::force_capture();
                eprintln!("allocation of {} bytes on the loop:\n{bt}", layout.size());
                ARMED.with(|a| a.set(true));
            }
        }
        if TRANSPORT_ARMED.load(Ordering::Relaxed) && on_transport_thread() {
            TRANSPORT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

const CYCLES: u32 = 5000;

/// Runs `CYCLES` exchanges with the allocator armed; returns (ok cycles,
/// allocations).
fn count(bus: &mut EthercatBus) -> (u32, u64) {
    let mut fb = BusFeedback::default();
    let cmds = csp([START_M; AXIS_COUNT]);
    // Warm-up: first-use allocations (thread-locals, the parker) happen
    // here, as they would in start-up.
    for _ in 0..100 {
        bus.exchange(&cmds, &mut fb).unwrap();
    }
    ALLOCATIONS.store(0, Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    let mut ok = 0;
    for _ in 0..CYCLES {
        ok += bus.exchange(&cmds, &mut fb).is_ok() as u32;
        let _ = bus.cycle_correction_ns(0);
    }
    ARMED.with(|a| a.set(false));
    (ok, ALLOCATIONS.load(Ordering::Relaxed))
}

#[test]
fn the_counter_sees_an_allocation() {
    let _serial = serial();
    ALLOCATIONS.store(0, Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    let v = std::hint::black_box(vec![1u8; 3]);
    ARMED.with(|a| a.set(false));
    drop(v);
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 1);
}

#[test]
fn in_process_exchange_allocates_nothing_on_the_control_thread() {
    let mut r = rig(steady_config());
    assert!(r.bus.dc_compensating(), "DC drift compensation is on");
    r.bus.enable().unwrap();
    let (ok, allocations) = count(&mut r.bus);
    assert_eq!(ok, CYCLES, "{:?}", r.bus.stats());
    assert_eq!(allocations, 0, "allocations in {CYCLES} cycles");
}

#[test]
fn veth_exchange_allocates_nothing_on_the_control_and_transport_threads() {
    let _serial = serial();
    let Some(veth) = veth_pair("a") else {
        return;
    };
    octopus_ethercat::transport::set_fifo_priority(20);
    let desc = RobotDescription::octopus3();
    let (segment, _faults) = segment(&desc);
    let _server = SegmentServer::start(&veth.sub, segment).expect("serve segment");
    let mut bus =
        EthercatBus::open(steady_config(), &desc, &veth.main).expect("start-up over veth");
    assert!(bus.dc_compensating(), "DC drift compensation is on");
    bus.enable().unwrap();
    TRANSPORT_ALLOCATIONS.store(0, Ordering::Relaxed);
    TRANSPORT_ARMED.store(true, Ordering::Relaxed);
    let (ok, allocations) = count(&mut bus);
    TRANSPORT_ARMED.store(false, Ordering::Relaxed);
    assert_eq!(ok, CYCLES, "{:?} {:?}", bus.stats(), bus.transport_stats());
    assert_eq!(allocations, 0, "allocations in {CYCLES} cycles");
    assert_eq!(
        TRANSPORT_ALLOCATIONS.load(Ordering::Relaxed),
        0,
        "allocations on the transport thread in 100 warm-up and {CYCLES} cycles"
    );
}

/// Runs `n` exchanges with the allocator armed; (errors, allocations).
fn count_errors(bus: &mut EthercatBus, fb: &mut BusFeedback, n: u32) -> (u32, u64) {
    let cmds = csp([START_M; AXIS_COUNT]);
    ALLOCATIONS.store(0, Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    let mut errors = 0;
    for _ in 0..n {
        errors += bus.exchange(&cmds, fb).is_err() as u32;
        let _ = bus.cycle_correction_ns(0);
    }
    ARMED.with(|a| a.set(false));
    (errors, ALLOCATIONS.load(Ordering::Relaxed))
}

#[test]
fn a_burst_of_lost_frames_and_a_link_down_allocate_nothing_on_the_control_thread() {
    // The fault paths run at 1 kHz too: ride-through, the error of the
    // cycle past the budget, the probes, and the errors while the link is
    // down are built without allocating (static texts, a shared interface
    // name). Re-initialisation is start-up again and may allocate; it is
    // kept out of these windows.
    let mut r = rig(test_config());
    r.bus.enable().unwrap();
    let mut fb = BusFeedback::default();
    let cmds = csp([START_M; AXIS_COUNT]);
    for _ in 0..100 {
        r.bus.exchange(&cmds, &mut fb).unwrap();
    }
    // Ten lost frames: 3 ridden through, the failing cycle, 6 lost probes,
    // then the bus resumes.
    r.link.drop_next.store(10, Ordering::SeqCst);
    let (errors, allocations) = count_errors(&mut r.bus, &mut fb, 20);
    // 7 by hand; now and then one more timeout follows a burst (see
    // faults.rs, lost_burst).
    assert!(
        (7..=8).contains(&errors),
        "{errors} errors: {:?}",
        r.bus.stats()
    );
    assert_eq!(allocations, 0, "allocations over a 10-frame burst");
    assert_eq!(r.bus.stats().reinits, 0);
    // The link down for 30 cycles: every one an error naming the link.
    r.link.down.store(true, Ordering::SeqCst);
    let (errors, allocations) = count_errors(&mut r.bus, &mut fb, 30);
    r.link.down.store(false, Ordering::SeqCst);
    assert!(errors >= 27, "{errors} errors");
    assert_eq!(allocations, 0, "allocations while the link is down");
}

#[test]
fn a_segment_restart_and_its_recovery_allocate_nothing_on_the_control_thread() {
    // The whole outage: the drives fall out of OP, the recovery thread
    // re-initialises the segment (start-up allocates there, not counted),
    // the control thread meanwhile answers every cycle with the cause and
    // takes the new group back, then exchanges in OP again.
    let mut r = rig(test_config());
    r.bus.enable().unwrap();
    let mut fb = BusFeedback::default();
    let cmds = csp([START_M; AXIS_COUNT]);
    for _ in 0..100 {
        r.bus.exchange(&cmds, &mut fb).unwrap();
    }
    r.segment.lock().unwrap().power_cycle(|_| true);
    let reinits = r.bus.stats().reinits;
    let start = std::time::Instant::now();
    let mut allocations = 0;
    let mut errors = 0;
    // In windows of 50 cycles, 1 ms apart, until the bus is back and has
    // run 50 good cycles (at most 30 s).
    loop {
        let (e, a) = count_errors(&mut r.bus, &mut fb, 50);
        allocations += a;
        errors += e;
        if r.bus.stats().reinits > reinits && e == 0 {
            break;
        }
        assert!(
            start.elapsed().as_secs() < 30,
            "not recovered: {:?}",
            r.bus.stats()
        );
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert!(errors > 0, "the restart was not noticed");
    assert_eq!(
        allocations, 0,
        "allocations over a restart ({errors} outage cycles)"
    );
}
