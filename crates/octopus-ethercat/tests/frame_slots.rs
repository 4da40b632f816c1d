//! ethercrab's frame slots after a frame timed out during its own send:
//! the slot must come back (the vendored fix, vendor/README.md). Unpatched
//! ethercrab 0.7.1 leaves the slot orphaned in "sent" and one cyclic frame
//! in 128 (256 PDUs) times out for ever after; start-up, one PDU a frame,
//! then fails every 3840 frames: the stuck recovery of issue 17.

mod common;

use common::*;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus};
use std::sync::atomic::Ordering;

#[test]
fn a_send_outlasting_its_timeout_costs_its_own_cycles_only() {
    let mut r = rig(test_config());
    r.bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    let _ = run(&mut r.bus, START_M, 20, &mut fb);
    // One send blocks 2.4 frame timeouts: the cyclic frame's deadline
    // passes while the transport is still inside the send call.
    let timeout_us = r.bus.config().pdu_timeout_us;
    r.link
        .stall_send_us
        .store(timeout_us * 12 / 5, Ordering::SeqCst);
    r.link.stall_send_next.store(1, Ordering::SeqCst);
    let mut bad_at = Vec::new();
    let mut last = r.bus.stats().bad_cycles;
    // 3000 cycles: 6000 PDUs, the PDU index wraps 23 times.
    for k in 0..3000 {
        let _ = r.bus.exchange(&csp([START_M; AXIS_COUNT]), &mut fb);
        let b = r.bus.stats().bad_cycles;
        if b != last {
            bad_at.push(k);
            last = b;
        }
    }
    eprintln!(
        "bad cycles at {bad_at:?}; {:?} {:?}",
        r.bus.stats(),
        r.bus.transport_stats()
    );
    // The stalled send costs the cycles it covers (2 or 3); unpatched, 23
    // more followed, one every 128 cycles. A stall of the shared machine
    // beyond the 50 ms frame timeout may add one (2 or 3 in 200 000
    // cycles were measured): allowed, periodic loss is not.
    let later = bad_at.iter().filter(|&&k| k >= 10).count();
    assert!(later <= 1, "bad cycles long after the stall: {bad_at:?}");
    assert!(r.bus.stats().ridden_through >= 1, "the stall did not bite");
}
