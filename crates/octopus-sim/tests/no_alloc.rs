//! `exchange` runs on the controller's real-time thread: it must not
//! allocate. A counting global allocator proves it over a walk on bricks with
//! an external force, injected faults (timed and phase-triggered) and
//! frame-loss bursts active.

mod common;

use common::*;
use nalgebra::Vector3;

// Counting per thread: octopus_testkit's global allocator.

#[test]
fn exchange_does_not_allocate() {
    let text = format!(
        "{}\n[[faults]]\nkind = \"current-spike\"\nat_s = 0.5\nleg = 1\nactuator = 1\namplitude_a = 1.0\nduration_s = 0.1\n\
         [[faults]]\nkind = \"stuck-encoder\"\nat_s = 0.7\nleg = 2\nactuator = 2\nduration_s = 0.05\n\
         [[faults]]\nkind = \"drive-fault\"\nat_s = 0.1\nwhen = \"swing\"\nleg = 3\nactuator = 1\n\
         [[faults]]\nkind = \"current-spike\"\nat_s = 0.2\nwhen = \"stance\"\nleg = 4\nactuator = 3\namplitude_a = 1.0\nduration_s = 0.01\n\
         [[faults]]\nkind = \"frame-loss\"\nat_s = 0.3\nwhen = \"swing\"\nleg = 5\ncycles = 20\n\
         [[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 5\n\
         [[external_forces]]\nleg = 3\nfrom_s = 0.2\nforce_n = [0.0, -50.0, 0.0]\n",
        octopus_sim::BUILTIN_SCENARIOS[2].1
    );
    let desc = octopus_robot::RobotDescription::octopus3();
    let sc = octopus_sim::Scenario::from_toml_str(&text, std::path::Path::new("alloc")).unwrap();
    let mut sim = octopus_sim::SimRobot::new(&desc, &sc).unwrap();
    let gait = ScriptedGait {
        step_m: 0.14,
        lift_m: 0.115,
        half_period_s: 0.8,
    };
    let targets: Vec<_> = (0..1500)
        .map(|c| gait.targets(&desc, c as f64 * 1e-3))
        .collect();
    sim.set_foot_external_force(4, Vector3::new(0.0, -20.0, 0.0))
        .unwrap();
    let mut h = Holder::new(targets[0]);
    // The counter works: a box while counting is seen.
    octopus_testkit::set_counting(true);
    let probe = std::hint::black_box(Box::new(7u64));
    octopus_testkit::set_counting(false);
    assert_eq!(
        (*probe, {
            let n = octopus_testkit::allocations();
            octopus_testkit::reset_count();
            n
        }),
        (7, 1)
    );
    octopus_testkit::set_counting(true);
    let mut lost = 0;
    for t in &targets {
        h.targets = *t;
        // Lost frames return an error; it must not allocate either.
        lost += usize::from(h.try_step(&mut sim).is_err());
    }
    octopus_testkit::set_counting(false);
    assert_eq!(octopus_testkit::allocations(), 0);
    assert_eq!(lost, 25, "both frame-loss bursts ran");
    assert!(
        sim.ground_truth().fault_firings.iter().all(Option::is_some),
        "every fault fired: {:?}",
        sim.ground_truth().fault_firings
    );
    assert!(sim.time_s() > 1.4);
}
