//! The per-cycle path (six-leg estimate + contact detection, every filter
//! kind, with calibration capture and events firing) allocates nothing:
//! checked with a counting global allocator over thousands of cycles.

use octopus_estimation::{ContactEstimation, EstimationConfig, EstimatorInput, FilterKind};
use octopus_kinematics::{LEG_COUNT, Vec3};
use octopus_robot::RobotDescription;

// Counting per thread: octopus_testkit's global allocator.

/// Standing lengths, with leg 1 swinging and pressing down periodically so
/// touchdown and lift-off events fire.
fn inputs(d: &RobotDescription, cycles: usize) -> Vec<EstimatorInput> {
    let feet = [
        Vec3::new(-0.3, -0.85, -0.65),
        Vec3::new(-0.45, -0.85, 0.0),
        Vec3::new(-0.3, -0.85, 0.65),
        Vec3::new(0.3, -0.85, -0.65),
        Vec3::new(0.45, -0.85, 0.0),
        Vec3::new(0.3, -0.85, 0.65),
    ];
    let sols = d.body_kinematics().inverse(&feet).unwrap();
    let per_amp = d.drive.screw_force_per_amp_n();
    (0..cycles)
        .map(|k| {
            let mut input = EstimatorInput::default();
            for (leg, sol) in sols.iter().enumerate().take(LEG_COUNT) {
                for a in 0..3 {
                    let ax = 3 * leg + a;
                    let wobble = 0.002 * ((k as f64) * 0.01).sin();
                    input.position_m[ax] = sol.lengths_m[a] + wobble;
                    input.velocity_m_s[ax] = 0.02 * ((k as f64) * 0.01).cos();
                    // Leg 1 alternates between 0 and about 2 kN on its actuators.
                    let load = if leg == 0 && (k / 500) % 2 == 1 {
                        2000.0
                    } else {
                        0.0
                    };
                    input.current_a[ax] = (load + 50.0 * a as f64) / per_amp;
                }
            }
            input
        })
        .collect()
}

#[test]
fn six_leg_estimate_and_detection_never_allocate() {
    let d = RobotDescription::octopus3();
    let data = inputs(&d, 5000);
    for kind in [FilterKind::Fir, FilterKind::Butterworth, FilterKind::None] {
        let mut cfg = EstimationConfig::default();
        cfg.filter.kind = kind;
        cfg.contact.debounce_cycles = 1;
        // The synthetic legs wobble; let the capture complete anyway so its
        // completion runs inside the counted loop.
        cfg.calibration.max_speed_m_s = 1.0;
        let mut pipe = ContactEstimation::new(&d, &cfg).unwrap();
        // Warm-up cycle outside the count (nothing lazy should remain, but the
        // claim is about the steady per-cycle path).
        pipe.update(&data[0]).unwrap();
        let mut events = 0;
        let mut sum = 0.0;
        octopus_testkit::reset_count();
        octopus_testkit::set_counting(true);
        for (k, input) in data.iter().enumerate() {
            if k == 100 {
                pipe.estimator.start_calibration_cycles(50).unwrap();
            }
            let (est, ev) = pipe.update(input).unwrap();
            events += ev.len();
            sum += est.legs[0].force_body_n.norm();
        }
        octopus_testkit::set_counting(false);
        let n = octopus_testkit::allocations();
        assert_eq!(n, 0, "{kind:?}: {n} allocations in 5000 cycles");
        // The loop really did work: events fired and forces were computed.
        assert!(events >= 4, "{kind:?}: {events} events");
        assert!(sum > 0.0);
        assert_eq!(
            pipe.estimator.calibration_status(),
            &octopus_estimation::CalibrationStatus::Complete
        );
    }
}
