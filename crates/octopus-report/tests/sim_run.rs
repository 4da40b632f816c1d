//! A short walk of the simulated robot through the real controller, logged
//! as the daemon logs it, then reported: every figure is there and the
//! summary's numbers agree with the records the test wrote.

use octopus_bus::{AXIS_COUNT, BusFeedback, DriveCommand};
use octopus_control::ControlCommand;
use octopus_control::Controller;
use octopus_gait::GaitState;
use octopus_report::{ReportOptions, generate};
use octopus_robot::RobotDescription;
use octopus_sim::{Scenario, SimRobot};
use octopus_telemetry::{CycleRecord, LogWriter};
use octopusd::backend::Backend;

#[test]
fn a_short_simulated_walk_is_reported_faithfully() {
    let dir = std::env::temp_dir().join(format!("octopus-report-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("walk.mcap");

    let robot = RobotDescription::octopus3();
    let sim = SimRobot::new(&robot, &Scenario::builtin("flat").unwrap()).unwrap();
    let mut backend = Backend::Sim(Box::new(sim));
    let mut ctl = octopus_control::defaults::controller(&robot, backend.cycle_period_s()).unwrap();
    let mut writer = LogWriter::create(&log, &Default::default()).unwrap();
    let mut fb = BusFeedback::default();
    let mut cmds = [DriveCommand::default(); AXIS_COUNT];
    let mut records: Vec<CycleRecord> = Vec::new();
    let mut step = |ctl: &mut Controller, records: &mut Vec<CycleRecord>| {
        let bus = backend.exchange(&cmds, &mut fb);
        let mut rec = CycleRecord {
            truth: backend.truth(),
            ..Default::default()
        };
        ctl.cycle(&fb, bus.as_ref().map(|_| ()), &mut cmds, &mut rec);
        writer.write(&rec).unwrap();
        records.push(rec);
    };
    ctl.handle(ControlCommand::Enable).unwrap();
    // Enable, then the controller's settling time before it accepts motion.
    for _ in 0..(50 + octopus_control::controller::SETTLE_CYCLES) {
        step(&mut ctl, &mut records);
    }
    ctl.handle(ControlCommand::Stand).unwrap();
    while ctl.gait_state() != GaitState::Standing {
        step(&mut ctl, &mut records);
        assert!(records.len() < 30_000, "did not stand up");
    }
    ctl.handle(ControlCommand::Walk {
        steps: 2,
        stride_m: None,
        heading_rad: 0.0,
    })
    .unwrap();
    step(&mut ctl, &mut records);
    while ctl.gait_state() != GaitState::Standing {
        step(&mut ctl, &mut records);
        assert!(records.len() < 60_000, "did not finish the walk");
    }
    assert!(ctl.fault().is_none(), "{:?}", ctl.fault());
    writer.finish().unwrap();

    let opts = ReportOptions {
        width_px: 800,
        height_px: 400,
        ..ReportOptions::default()
    };
    let rep = generate(&log, &dir.join("report"), &opts).unwrap();
    assert_eq!(rep.figures.len(), 7);
    for f in &rep.figures {
        let mut r = png::Decoder::new(std::fs::File::open(&f.path).unwrap())
            .read_info()
            .unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(
            (info.width, info.height),
            (800, 400),
            "{}",
            f.path.display()
        );
    }
    let s = &rep.stats;
    assert_eq!(s.cycles, records.len());
    assert!(s.has_truth && s.truncated.is_none());
    // Distance: the true body displacement from the records the test kept.
    let z = |r: &CycleRecord| r.truth.unwrap().body_position_m[2];
    let walked = -(z(records.last().unwrap()) - z(&records[0]));
    assert!((s.distance_forward_m.unwrap() - walked).abs() < 1e-12);
    assert!(walked > 0.05, "the robot walked forward ({walked} m)");
    // Detector touchdowns per leg, counted from the records.
    let mut touchdowns = 0;
    for l in &s.legs {
        let n = records
            .iter()
            .flat_map(|r| r.events())
            .filter(|e| e.leg == l.leg && e.kind == "touchdown")
            .count();
        assert_eq!(l.touchdowns, n, "leg {}", l.leg);
        touchdowns += n;
    }
    // Two tripod steps put each of the six feet down at least once.
    assert!(touchdowns >= 6, "{touchdowns} touchdowns");
    let steps = records
        .iter()
        .flat_map(|r| r.events())
        .filter(|e| e.kind == "step_done")
        .count();
    assert_eq!(steps, 2);
    assert_eq!(s.event_counts.get("step_done"), Some(&2));
    // Every measured touchdown latency is positive and below the match window.
    for l in &s.legs {
        for &t in &l.touchdown_latency.latencies_s {
            assert!(
                (0.0..=octopus_report::MATCH_WINDOW_S).contains(&t),
                "leg {} {t}",
                l.leg
            );
        }
    }
    let md = std::fs::read_to_string(&rep.summary_path).unwrap();
    assert!(md.contains(&format!("{walked:.3} m")), "{md}");
    eprintln!("{} cycles; summary:\n{md}", records.len());
    std::fs::remove_dir_all(&dir).ok();
}
