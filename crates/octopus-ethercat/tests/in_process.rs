//! The backend against 18 emulated drives in the same process: start-up to
//! OP, enable, a position ramp, SDO access, and the configured mapping.

mod common;

use common::*;
use octopus_bus::cia402::Cia402State;
use octopus_bus::{AXIS_COUNT, AxisId, BusFeedback, DriveBus};
use octopus_ecat_emu::al::AlState;
use octopus_ethercat::{CurrentSource, EthercatError, PdoEntry};

#[test]
fn eighteen_drives_reach_op_enable_and_follow_a_ramp() {
    let mut r = rig(steady_config());
    {
        let seg = r.segment.lock().unwrap();
        assert_eq!(seg.len(), AXIS_COUNT);
        for i in 0..AXIS_COUNT {
            let d = seg.device(i);
            assert_eq!(d.al_state(), AlState::Op, "device {i}");
            // DC: SYNC0 and cyclic operation active, SYNC0 period = 1 ms.
            let m = d.memory();
            assert_eq!(m[0x0981], 0x03, "device {i} sync activation");
            assert_eq!(
                u32::from_le_bytes(m[0x09A0..0x09A4].try_into().unwrap()),
                1_000_000
            );
            // Drive told to synchronise its outputs with SYNC0 (0x1C32:1 = 2).
            assert_eq!(d.drive.od.u16(0x1C32, 1), 2);
        }
    }
    r.bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    r.bus
        .exchange(&csp([START_M; AXIS_COUNT]), &mut fb)
        .unwrap();
    for a in &fb.axes {
        assert_eq!(a.status_word.state(), Cia402State::OperationEnabled);
        assert!((a.position_m - START_M).abs() < 1e-6, "{}", a.position_m);
    }
    // Ramp 0.8 → 0.85 m at 0.1 m/s (500 cycles of 1 ms), then hold.
    let rate = 0.1;
    let mut target = START_M;
    for _ in 0..500 {
        target += rate * 0.001;
        r.bus.exchange(&csp([target; AXIS_COUNT]), &mut fb).unwrap();
    }
    // A first-order follower lags a ramp by rate·τ = 0.002 m once settled
    // (25 τ here); the feedback is one cycle old: + rate·1 ms.
    let lag = rate * TAU_S + rate * 0.001;
    for (i, a) in fb.axes.iter().enumerate() {
        let got = target - a.position_m;
        assert!(
            (got - lag).abs() < 2e-4,
            "axis {i}: lag {got} m, expected {lag} m"
        );
        // Velocity: the ramp rate, in counts/s and back.
        assert!(
            (a.velocity_m_s - rate).abs() < 2e-3,
            "axis {i}: {} m/s",
            a.velocity_m_s
        );
    }
    for _ in 0..300 {
        r.bus.exchange(&csp([target; AXIS_COUNT]), &mut fb).unwrap();
    }
    for (i, a) in fb.axes.iter().enumerate() {
        assert!(
            (a.position_m - target).abs() < 1e-6,
            "axis {i} at {}",
            a.position_m
        );
    }
    // What the drives decoded is what we sent (counts → SI in the drive).
    let seg = r.segment.lock().unwrap();
    for c in seg.last_commands() {
        assert!((c.target_position_m - target).abs() < 1.0 / 22_937_600.0);
    }
    assert_eq!(r.bus.stats().bad_cycles, 0);
}

#[test]
fn sdo_reads_and_writes_reach_the_right_drive() {
    let r = rig(steady_config());
    let axis = AxisId {
        leg: 2,
        actuator: 3,
    };
    // Identity object: vendor and the serial the segment gave position 5.
    assert_eq!(r.bus.sdo_read_u32(axis, 0x1018, 1).unwrap(), 0x4F43);
    assert_eq!(r.bus.sdo_read_u32(axis, 0x1018, 4).unwrap(), 6);
    assert_eq!(r.bus.sdo_read_u32(axis, 0x6075, 0).unwrap(), 2600);
    // The device name: 11 bytes, a normal (non-expedited) upload.
    assert_eq!(
        &r.bus.sdo_read_bytes::<11>(axis, 0x1008, 0).unwrap(),
        b"OCT-CSP-402"
    );
    // A writable object: the drive's dictionary holds the value afterwards.
    r.bus.sdo_write_u32(axis, 0x607A, 0, 12_345_678).unwrap();
    assert_eq!(
        r.segment.lock().unwrap().device(5).drive.od.u32(0x607A, 0),
        12_345_678
    );
    assert_eq!(r.bus.sdo_read_u32(axis, 0x607A, 0).unwrap(), 12_345_678);
    // Mapping parameters are frozen outside PRE-OP: the abort is reported
    // with the drive and object.
    let e = r.bus.sdo_write_u32(axis, 0x1C32, 2, 500_000).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, EthercatError::Sdo { .. }), "{msg}");
    assert!(
        msg.contains("leg 2 actuator 3") && msg.contains("0x1c32:2"),
        "{msg}"
    );
    let e = r.bus.sdo_read_u32(axis, 0x2000, 0).unwrap_err();
    assert!(e.to_string().contains("0x2000:0"), "{e}");
}

#[test]
fn the_drives_use_the_configured_mapping() {
    // A non-default mapping: no velocity, torque instead of current, mode by SDO only.
    let mut config = steady_config();
    config.rx_pdo = vec![
        PdoEntry {
            index: 0x607A,
            sub: 0,
            bits: 32,
        },
        PdoEntry {
            index: 0x6040,
            sub: 0,
            bits: 16,
        },
    ];
    config.tx_pdo = vec![
        PdoEntry {
            index: 0x6064,
            sub: 0,
            bits: 32,
        },
        PdoEntry {
            index: 0x6041,
            sub: 0,
            bits: 16,
        },
        PdoEntry {
            index: 0x6077,
            sub: 0,
            bits: 16,
        },
        PdoEntry {
            index: 0x603F,
            sub: 0,
            bits: 16,
        },
    ];
    config.current_source = CurrentSource::TorqueActual;
    let mut r = rig(config.clone());
    {
        let seg = r.segment.lock().unwrap();
        for i in 0..AXIS_COUNT {
            let d = &seg.device(i).drive;
            let rx: Vec<_> = config
                .rx_pdo
                .iter()
                .map(|e| (e.index, e.sub, e.bits))
                .collect();
            let tx: Vec<_> = config
                .tx_pdo
                .iter()
                .map(|e| (e.index, e.sub, e.bits))
                .collect();
            assert_eq!(d.rx_mapping(), rx.as_slice(), "device {i}");
            assert_eq!(d.tx_mapping(), tx.as_slice(), "device {i}");
            // Mode went by SDO since it is not mapped.
            assert_eq!(d.od.u8(0x6060, 0), 8);
        }
    }
    r.bus.enable().unwrap();
    let mut fb = BusFeedback::default();
    // A step: the follower accelerates, so current flows (F = m·a + c·v).
    // Each exchange returns the inputs the drives encoded after the
    // previous cycle, so compare with the torque object read back then.
    let torque = |r: &Rig| -> Vec<f64> {
        let seg = r.segment.lock().unwrap();
        (0..AXIS_COUNT)
            .map(|i| seg.device(i).drive.od.u16(0x6077, 0) as i16 as f64)
            .collect()
    };
    let mut prev = torque(&r);
    let mut max_abs_a: f64 = 0.0;
    for _ in 0..50 {
        r.bus
            .exchange(&csp([START_M + 0.01; AXIS_COUNT]), &mut fb)
            .unwrap();
        for (i, p) in prev.iter().enumerate() {
            // The backend scales torque ‰ with the configured A/unit.
            assert!((fb.axes[i].current_a - p * config.current_scale_a_per_unit).abs() < 1e-9);
            assert_eq!(fb.axes[i].velocity_m_s, 0.0, "velocity is not mapped");
            max_abs_a = max_abs_a.max(fb.axes[i].current_a.abs());
        }
        prev = torque(&r);
    }
    // The step's first cycle: v = 0.01·(1 ms / 20 ms)/1 ms = 0.5 m/s (the
    // follower is ideal), a = 500 m/s², F = 560·500 + 30·0.5 = 280 015 N,
    // far beyond the i16 per-mille range: saturated at 32 767 ‰.
    assert!(
        (max_abs_a - 32_767.0 * config.current_scale_a_per_unit).abs() < 1e-9,
        "{max_abs_a}"
    );
}
