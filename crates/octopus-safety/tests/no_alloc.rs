//! The per-cycle paths allocate nothing: a counting global allocator over
//! many supervised cycles (normal, shaped, held), fault events, lease and
//! rate-limit calls and flight-recorder pushes.

use octopus_bus::BusFeedback;
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;
use octopus_safety::{
    AXES, FaultEvent, FaultMachine, FlightRecorder, LEGS, Lease, LegPhaseClass, RateLimiter,
    SafetyConfig, Supervisor, SupervisorInput,
};
use octopus_telemetry::CycleRecord;

// Counting per thread: octopus_testkit's global allocator.

#[test]
fn per_cycle_paths_do_not_allocate() {
    let robot = RobotDescription::octopus3();
    let cfg = SafetyConfig::for_robot(&robot);
    let start = [0.85; AXES];
    let mut sup = Supervisor::new(&robot, cfg, 0.001, &start).unwrap();
    let mut fm = FaultMachine::new();
    let mut lease = Lease::new(0.5);
    let mut rate = RateLimiter::new(20, 50.0);
    let mut fr = FlightRecorder::new(256);
    let mut fb = BusFeedback::default();
    for f in fb.axes.iter_mut() {
        f.position_m = 0.85;
        f.status_word = StatusWord(StatusWord::encode(Cia402State::OperationEnabled));
    }
    let force = [Vec3::new(0.0, 450.0, 0.0); LEGS];
    let mut desired = start;
    let mut rec = CycleRecord::default();
    let phases = [LegPhaseClass::Stance; LEGS];

    octopus_testkit::set_counting(true);
    let mut events = 0usize;
    for k in 0..20_000u64 {
        // A sine on every axis, a jump every 5000 cycles, NaN now and then.
        for (a, d) in desired.iter_mut().enumerate() {
            *d = 0.85 + 0.02 * ((k as f64) * 0.002 + a as f64).sin();
        }
        if k % 5000 == 4999 {
            desired[3] += 0.05;
        }
        if k % 3333 == 0 {
            desired[9] = f64::NAN;
        }
        let out = sup.check(&SupervisorInput {
            desired_m: &desired,
            feedback: &fb,
            foot_force_n: &force,
            ik_failed: [false; LEGS],
        });
        for v in out.violations() {
            rec.push_event(v.event());
            fm.on_event(FaultEvent::Violation(*v), &phases, k);
            events += 1;
        }
        rec.cycle = k;
        rec.target_position_m = out.targets_m;
        let latched = out.latched.is_some();
        for (a, f) in fb.axes.iter_mut().enumerate() {
            f.position_m = rec.target_position_m[a];
        }
        if latched && k % 100 == 0 {
            sup.release();
            let _ = fm.reset(&octopus_safety::Conditions::CLEAR);
        }
        fr.push(&rec);
        rec.event_count = 0;
        let t = k as f64 * 0.001;
        let _ = lease.acquire(1, t);
        let _ = lease.authorize(2, t);
        let _ = lease.poll(t);
        let _ = rate.try_take(t);
    }
    octopus_testkit::set_counting(false);
    assert!(events > 4, "the run exercised violations: {events}");
    assert_eq!(octopus_testkit::allocations(), 0);
}
