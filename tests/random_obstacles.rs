//! Seeded random obstacle layouts along the path, heights 0-0.2 m, under
//! either side: every walk completes, statically stable and safe by the
//! simulator's truth.

use octopus_control::ControlCommand;
use octopus_kinematics::Vec3;
use octopus_scenarios::{Run, default_estimation, default_gait};
use octopus_sim::{Scenario, TerrainBox};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Seeds run (at least 20, as issue 5 asks).
const SEEDS: u64 = 20;
/// Steps walked per layout.
const STEPS: u32 = 10;

/// One to three boxes under the left or right feet, 0-0.2 m high, starting
/// 0.3-1.6 m ahead of the front feet, 0.3-1.2 m long.
fn layout(seed: u64) -> Vec<TerrainBox> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let n = rng.random_range(1..=3);
    (0..n)
        .map(|_| {
            let right = rng.random_bool(0.5);
            let (x0, x1) = if right { (0.15, 0.75) } else { (-0.75, -0.15) };
            let h = rng.random_range(0.0..0.2);
            let near = -0.95 - rng.random_range(0.0..1.3);
            let len = rng.random_range(0.3..1.2);
            TerrainBox {
                min_m: Vec3::new(x0, 0.0, near - len),
                max_m: Vec3::new(x1, h, near),
            }
        })
        .collect()
}

fn run_seed(seed: u64) -> Result<String, String> {
    let mut sc = Scenario::builtin("flat").unwrap();
    sc.seed = seed;
    sc.terrain.boxes = layout(seed);
    let boxes = format!(
        "{:?}",
        sc.terrain
            .boxes
            .iter()
            .map(|b| (b.min_m.x > 0.0, b.max_m.z, b.min_m.z, b.max_m.y))
            .collect::<Vec<_>>()
    );
    let mut r = Run::new(&sc, &default_estimation(), default_gait());
    r.enable_and_stand();
    let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let (a, b) = r.monitored(
            ControlCommand::Walk {
                steps: STEPS,
                stride_m: None,
                heading_rad: 0.0,
            },
            1_000_000,
        );
        let ctx = r.summary();
        assert_eq!(r.halt_reason(), None, "{ctx}");
        let advance = -(b.position_m.z - a.position_m.z);
        let want = f64::from(STEPS) * default_gait().default_step_m;
        assert!(
            (advance - want).abs() < 0.05 * want,
            "advanced {advance:.3} m: {ctx}"
        );
        r.assert_statically_stable();
        r.assert_safe(a.position_m.y, 4.0, 0.03);
        format!(
            "seed {seed}: ok, retries {}, raises {}, margin {:.3} m, roll {:.2}° pitch {:.2}°, {:.1} s",
            r.events_of("blocked_retry").count(),
            r.events_of("body_raised").count(),
            r.stats.min_margin_m,
            r.stats.max_roll_rad.to_degrees(),
            r.stats.max_pitch_rad.to_degrees(),
            r.stats.cycles as f64 * 1e-3
        )
    }));
    res.map_err(|e| {
        let msg = e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        format!("seed {seed} {boxes}: {msg}")
    })
    .map(|s| format!("{s} {boxes}"))
}

fn run_range(seeds: impl Iterator<Item = u64>) {
    let mut failures = Vec::new();
    for seed in seeds {
        match run_seed(seed) {
            Ok(s) => eprintln!("{s}"),
            Err(e) => {
                eprintln!("FAILED {e}");
                failures.push(e);
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} layouts failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

// Two halves so the test harness runs them on both cores.
#[test]
fn random_layouts_first_half() {
    if let Ok(v) = std::env::var("ONLY_SEED") {
        return run_range(v.split(',').map(|s| s.parse().unwrap()));
    }
    run_range(0..SEEDS / 2);
}

#[test]
fn random_layouts_second_half() {
    run_range(SEEDS / 2..SEEDS);
}
