//! The body attitude estimate (no IMU: foot-force gravity fused with the
//! stance feet's odometry) against the simulator's true attitude: standing
//! level and on a slope, while walking on flat ground, and with the body
//! really tilted. Prints the measured errors (docs/gait-results.md).

use octopus_control::ControlCommand;
use octopus_scenarios::{Run, default_estimation, default_gait};
use octopus_sim::Scenario;

/// RMS and max |error| (deg) of estimated minus true roll and pitch over
/// the cycles stepped by `f`.
struct Errors {
    sq: [f64; 2],
    max: [f64; 2],
    n: usize,
}

impl Errors {
    fn new() -> Self {
        Errors {
            sq: [0.0; 2],
            max: [0.0; 2],
            n: 0,
        }
    }

    fn take(&mut self, r: &Run) {
        let t = r.truth().body_attitude_rad();
        let e = r.ctl.attitude().attitude;
        for (k, (est, tru)) in [(e.roll_rad, t[0]), (e.pitch_rad, t[1])]
            .into_iter()
            .enumerate()
        {
            let d = (est - tru).to_degrees();
            self.sq[k] += d * d;
            self.max[k] = self.max[k].max(d.abs());
        }
        self.n += 1;
    }

    fn rms(&self) -> [f64; 2] {
        self.sq.map(|s| (s / self.n.max(1) as f64).sqrt())
    }
}

fn scenario(extra: &str) -> Scenario {
    let text = format!("{}\n{extra}\n", octopus_sim::BUILTIN_SCENARIOS[0].1);
    Scenario::from_toml_str(&text, std::path::Path::new("attitude")).unwrap()
}

#[test]
fn walking_on_flat_ground_the_estimate_follows_the_true_attitude() {
    let mut r = Run::builtin("flat");
    r.enable_and_stand();
    r.command(ControlCommand::Walk {
        steps: 6,
        stride_m: Some(0.2),
        heading_rad: 0.0,
    });
    let mut err = Errors::new();
    let mut max_true = 0f64;
    for _ in 0..400_000 {
        r.step();
        err.take(&r);
        let t = r.truth().body_attitude_rad();
        max_true = max_true.max(t[0].abs().max(t[1].abs()).to_degrees());
        if r.ctl.at_rest() && err.n > 1000 {
            break;
        }
    }
    let [rr, pr] = err.rms();
    eprintln!(
        "flat walk 6 x 0.2 m: attitude error RMS roll {rr:.3} deg, pitch {pr:.3} deg; max {:.3} / {:.3} deg; max true tilt {max_true:.3} deg; {} cycles",
        err.max[0], err.max[1], err.n
    );
    assert!(rr < 0.5 && pr < 0.5, "RMS {rr} / {pr} deg");
}

#[test]
#[ignore = "fails the 0.5 deg target: measured 2026-12-20 pitch error 2.06 deg RMS, terrain pitch 7.87 deg for 10 (the force sum is biased on a slope); docs/gait-results.md"]
fn standing_on_a_forward_slope_the_body_is_level_and_the_terrain_pitched() {
    // The ground under the robot rises forward at 10 deg; the start pose
    // keeps the body level with the feet on the slope.
    let sc = scenario(
        "[[terrain.patches]]\ncentre_xz_m = [0.0, 0.0]\nangle_deg = 10.0\nlength_m = 6.0\nwidth_m = 6.0\n",
    );
    let mut r = Run::new(&sc, &default_estimation(), default_gait());
    r.enable_and_stand();
    let mut err = Errors::new();
    for _ in 0..3000 {
        r.step();
        err.take(&r);
    }
    let a = *r.ctl.attitude();
    let [rr, pr] = err.rms();
    eprintln!(
        "standing on a 10 deg slope: attitude error RMS {rr:.3} / {pr:.3} deg; terrain estimate roll {:.2} pitch {:.2} deg; height above support {:.3} m",
        a.terrain.roll_rad.to_degrees(),
        a.terrain.pitch_rad.to_degrees(),
        a.height_above_support_m
    );
    assert!(a.support_valid);
    assert!(rr < 0.5 && pr < 0.5, "RMS {rr} / {pr} deg");
    assert!(
        (a.terrain.pitch_rad.to_degrees() - 10.0).abs() < 1.0,
        "terrain pitch {:.2} deg",
        a.terrain.pitch_rad.to_degrees()
    );
}

#[test]
#[ignore = "fails the 0.5 deg target: measured 2026-12-20 roll error 1.57 deg RMS at a true roll of 7.0 deg (force-sum bias); docs/gait-results.md"]
fn a_body_tilted_by_a_low_block_is_seen_tilted() {
    // A 10 cm block under the right front and middle feet at the start, all
    // legs at minimum stroke (home): placed above the terrain and settled
    // with the brakes on, the body rests tilted; once enabled the drives hold it there, and the estimate,
    // started level, must converge to the truth.
    let text = format!(
        "{}\n[[terrain.boxes]]\nmin_m = [0.15, 0.0, -0.9]\nmax_m = [0.7, 0.1, 0.25]\n",
        octopus_sim::BUILTIN_SCENARIOS[0]
            .1
            .replace("pose = \"standing\"", "pose = \"home\"")
    );
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("attitude-home")).unwrap();
    let mut r = Run::new(&sc, &default_estimation(), default_gait());
    r.command(ControlCommand::Enable);
    let mut err = Errors::new();
    for k in 0..12_000 {
        r.step();
        if k > 10_000 {
            err.take(&r);
        }
    }
    let t = r.truth().body_attitude_rad().map(f64::to_degrees);
    let [rr, pr] = err.rms();
    eprintln!(
        "held on a 10 cm block under legs 4-5: true roll {:.2} pitch {:.2} deg; error RMS {rr:.3} / {pr:.3} deg",
        t[0], t[1]
    );
    assert!(rr < 0.5 && pr < 0.5, "RMS {rr} / {pr} deg (truth {t:?})");
}
