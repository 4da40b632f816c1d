//! The supervisor under arbitrary input sequences: whatever the bytes say
//! (desired targets, measured positions, currents, forces, NaN, infinities,
//! releases of a hold), every target sent stays in the stroke window and
//! within the speed and acceleration limits of the previous targets.
#![no_main]
use libfuzzer_sys::fuzz_target;
use octopus_bus::BusFeedback;
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;
use octopus_safety::{AXES, LEGS, SafetyConfig, Supervisor, SupervisorInput};

const DT: f64 = 0.001;

static ROBOT: std::sync::OnceLock<RobotDescription> = std::sync::OnceLock::new();

fn value(prev: f64, mode: u8, raw: i16, lo: f64, hi: f64) -> f64 {
    match mode % 5 {
        0 => prev + raw as f64 / 32768.0 * 0.006,
        1 => lo - 0.1 + (raw as u16 as f64 / 65535.0) * (hi - lo + 0.2),
        2 => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][(raw as u16 % 3) as usize],
        3 => {
            if raw >= 0 {
                hi + 0.001
            } else {
                lo - 0.001
            }
        }
        _ => prev,
    }
}

fuzz_target!(|data: &[u8]| {
    let robot = ROBOT.get_or_init(RobotDescription::octopus3);
    let jump_open = data.first().is_some_and(|b| b & 1 == 1);
    let cfg = SafetyConfig {
        max_jump_m: if jump_open { 10.0 } else { 0.005 },
        ..SafetyConfig::for_robot(robot)
    };
    let start = [0.88; AXES];
    let mut sup = Supervisor::new(robot, cfg, DT, &start).unwrap();
    let lims: [_; AXES] = std::array::from_fn(|a| *sup.axis_limits(a));
    let mut desired = start;
    let mut fb = BusFeedback::default();
    for f in fb.axes.iter_mut() {
        f.position_m = 0.88;
        f.status_word = StatusWord(StatusWord::encode(Cia402State::OperationEnabled));
    }
    let mut force = [Vec3::zeros(); LEGS];
    let (mut prev_p, mut prev_v) = (start, [0.0; AXES]);
    // One cycle = 1 flag byte + 18 × (mode, i16) + 6 force bytes.
    const CYCLE: usize = 1 + AXES * 3 + LEGS;
    for chunk in data.get(1..).unwrap_or(&[]).chunks_exact(CYCLE) {
        let flags = chunk[0];
        if flags & 0x80 != 0 {
            sup.release();
        }
        for a in 0..AXES {
            let c = &chunk[1 + a * 3..4 + a * 3];
            let raw = i16::from_le_bytes([c[1], c[2]]);
            let l = &lims[a];
            if c[0] >= 0xF0 {
                fb.axes[a].position_m = value(fb.axes[a].position_m, c[0], raw, l.lo_m, l.hi_m);
                fb.axes[a].current_a = raw as f64 / 1000.0;
            } else {
                desired[a] = value(desired[a], c[0], raw, l.lo_m, l.hi_m);
            }
        }
        for l in 0..LEGS {
            let b = chunk[1 + AXES * 3 + l];
            force[l].y = if b == 0xFF { f64::NAN } else { b as f64 * 30.0 };
        }
        let ik_failed = std::array::from_fn(|l| flags & 0x40 != 0 && flags & (1 << l) != 0);
        let out = sup.check(&SupervisorInput {
            desired_m: &desired,
            feedback: &fb,
            foot_force_n: &force,
            ik_failed,
        });
        for a in 0..AXES {
            let p = out.targets_m[a];
            let l = &lims[a];
            assert!(p.is_finite() && p >= l.lo_m && p <= l.hi_m, "axis {a}: {p}");
            let v = (p - prev_p[a]) / DT;
            assert!(
                v.abs() <= l.max_speed_m_s * (1.0 + 1e-9),
                "axis {a}: rate {v}"
            );
            let acc = (v - prev_v[a]) / DT;
            assert!(
                acc.abs() <= l.max_accel_m_s2 * (1.0 + 1e-6),
                "axis {a}: accel {acc}"
            );
            prev_p[a] = p;
            prev_v[a] = v;
        }
    }
});
