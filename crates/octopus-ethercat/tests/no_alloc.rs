//! The per-cycle path allocates nothing of its own on the control thread: a
//! counting global allocator, armed only on the thread that calls
//! `exchange`, attributes every allocation over 1000 cycles by backtrace.
//! The only ones allowed are async-io's timer map (ethercrab arms one
//! `async_io::Timer` per frame; the reactor's BTreeMap allocates a node now
//! and then, about 16 in 1000 cycles here). The in-process emulator and the
//! transport run on other threads.

mod common;

use common::*;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static FOREIGN: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            // Capturing allocates: disarm meanwhile.
            ARMED.with(|a| a.set(false));
            let bt = std::backtrace::Backtrace::force_capture().to_string();
            if !bt.contains("async_io::reactor::Reactor::process_timers") {
                FOREIGN.fetch_add(1, Ordering::Relaxed);
                eprintln!("allocation of {} bytes:\n{bt}", layout.size());
            }
            ARMED.with(|a| a.set(true));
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

#[test]
fn exchange_allocates_nothing_but_async_io_timers_on_the_control_thread() {
    let mut r = rig(test_config());
    r.bus.enable().unwrap();
    let mut fb = BusFeedback::default();
    let cmds = csp([START_M; AXIS_COUNT]);
    for _ in 0..100 {
        r.bus.exchange(&cmds, &mut fb).unwrap();
    }
    ARMED.with(|a| a.set(true));
    let mut ok = 0;
    for _ in 0..1000 {
        ok += r.bus.exchange(&cmds, &mut fb).is_ok() as u32;
    }
    ARMED.with(|a| a.set(false));
    assert_eq!(ok, 1000);
    assert_eq!(
        FOREIGN.load(Ordering::Relaxed),
        0,
        "allocations outside async-io's timers"
    );
    // async-io's timer map does allocate on the loop (ethercrab arms one
    // timer per frame): about 16 per 1000 cycles on a quiet machine, 663 and
    // 1223 seen with both cores saturated, as late timers pile up. That is a
    // known deviation from "no allocation on the loop" (open in issue 7:
    // replace async-io's timers); its count depends on load, so it is
    // reported here, not bounded. Everything else must allocate nothing.
    eprintln!(
        "async-io timer allocations in 1000 cycles: {}",
        ALLOCATIONS.load(Ordering::Relaxed)
    );
}
