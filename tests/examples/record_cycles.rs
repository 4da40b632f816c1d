//! The refactor safety net of issue 13: runs the brick, flat and
//! fault-matrix scenarios through the controller and writes every cycle's
//! record (and the commands sent, with the controller's answers) to one
//! text file per scenario, one tab-separated `field=value` line per cycle,
//! floats in Rust's shortest round-trip form (equal text = equal bits).
//!
//! ```text
//! cargo run --release -p octopus-scenarios --example record_cycles -- record DIR
//! cargo run --release -p octopus-scenarios --example record_cycles -- compare BASE NEW
//! ```
//!
//! `compare` prints, per scenario, the first differing cycle and field and
//! how many cycles differ per field, and exits non-zero when any differ.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

use control::ControlCommand;
use octopus_control as control;
use octopus_robot::AxisId;
use octopus_scenarios::Run;
use octopus_sim::InjectedFault;
use octopus_telemetry::CycleRecord;

/// Writes the cycle lines of one scenario.
struct Recorder {
    out: BufWriter<std::fs::File>,
    /// Commands handled before the next cycle, with their answers.
    pending: String,
}

impl Recorder {
    fn new(path: &Path) -> Recorder {
        Recorder {
            out: BufWriter::new(std::fs::File::create(path).expect("create record file")),
            pending: String::new(),
        }
    }

    fn command(&mut self, r: &mut Run, cmd: ControlCommand) -> bool {
        let res = r.ctl.handle(cmd);
        let _ = write!(self.pending, "{cmd:?}->{res:?};");
        res.is_ok()
    }

    fn step(&mut self, r: &mut Run) {
        r.step();
        let line = record_line(&r.last, &self.pending, &r.ctl.snapshot(None));
        self.pending.clear();
        writeln!(self.out, "{line}").expect("write record");
    }

    fn steps(&mut self, r: &mut Run, n: u64) {
        for _ in 0..n {
            self.step(r);
        }
    }

    /// Steps until `done` or `max` cycles.
    fn until(&mut self, r: &mut Run, max: u64, mut done: impl FnMut(&Run) -> bool) {
        for _ in 0..max {
            self.step(r);
            if done(r) {
                return;
            }
        }
    }
}

fn record_line(rec: &CycleRecord, commands: &str, snap: &control::Snapshot) -> String {
    let mut s = String::with_capacity(4096);
    let _ = write!(s, "cycle={}", rec.cycle);
    let _ = write!(s, "\ttime_s={:?}", rec.time_s);
    let _ = write!(s, "\tcommands={commands}");
    let _ = write!(s, "\ttarget_position_m={:?}", rec.target_position_m);
    let _ = write!(s, "\tposition_m={:?}", rec.position_m);
    let _ = write!(s, "\tvelocity_m_s={:?}", rec.velocity_m_s);
    let _ = write!(s, "\tcurrent_a={:?}", rec.current_a);
    let _ = write!(s, "\tstatus_word={:?}", rec.status_word);
    let _ = write!(s, "\tfoot_position_m={:?}", rec.foot_position_m);
    let _ = write!(s, "\tfoot_target_m={:?}", rec.foot_target_m);
    let _ = write!(s, "\tfoot_force_n={:?}", rec.foot_force_n);
    let _ = write!(s, "\tcontact={:?}", rec.contact);
    let _ = write!(s, "\tleg_phase={:?}", rec.leg_phase);
    let _ = write!(s, "\tevents={:?}", rec.events());
    let _ = write!(s, "\tevents_lost={}", rec.events_lost);
    let _ = write!(s, "\tmode={}", rec.mode);
    let _ = write!(s, "\tfault={}", rec.fault);
    let _ = write!(
        s,
        "\tsnapshot={} {:?} {:?} {:?} {:?} {}",
        snap.mode, snap.legs, snap.motion, snap.fault, snap.fault_where, snap.steps_done
    );
    s
}

fn walk(steps: u32) -> ControlCommand {
    ControlCommand::Walk {
        steps,
        stride_m: None,
        heading_rad: 0.0,
    }
}

/// Enable, settle, stand.
fn stand(rec: &mut Recorder, r: &mut Run) {
    assert!(rec.command(r, ControlCommand::Enable));
    rec.until(r, 5000, |r| r.ctl.settled());
    assert!(rec.command(r, ControlCommand::Stand));
    rec.until(r, 30_000, |r| {
        r.ctl.at_rest() && r.ctl.gait_state() != octopus_gait::GaitState::Home
    });
}

fn flat(dir: &Path) {
    let mut r = Run::builtin("flat");
    let mut rec = Recorder::new(&dir.join("flat.txt"));
    stand(&mut rec, &mut r);
    assert!(rec.command(&mut r, walk(4)));
    rec.steps(&mut r, 50);
    rec.until(&mut r, 60_000, |r| r.ctl.at_rest());
    assert!(rec.command(&mut r, ControlCommand::Turn { angle_rad: 0.2 }));
    rec.steps(&mut r, 50);
    rec.until(&mut r, 60_000, |r| r.ctl.at_rest());
    assert!(rec.command(&mut r, ControlCommand::Sit));
    rec.steps(&mut r, 50);
    rec.until(&mut r, 60_000, |r| r.ctl.at_rest());
    assert!(rec.command(&mut r, ControlCommand::Disable));
    rec.steps(&mut r, 500);
}

fn brick(dir: &Path) {
    let mut r = Run::builtin("bricks-20cm");
    let mut rec = Recorder::new(&dir.join("brick.txt"));
    stand(&mut rec, &mut r);
    assert!(rec.command(&mut r, walk(18)));
    rec.steps(&mut r, 50);
    rec.until(&mut r, 1_000_000, |r| r.ctl.at_rest());
    rec.steps(&mut r, 200);
}

#[derive(Debug, Clone, Copy)]
enum Inject {
    Drive(InjectedFault),
    FrameLoss(u32),
    Stall(u64),
    LinkLost,
    EStop,
}

/// One fault-matrix case: walk, inject into leg 5 while it swings (or
/// stands), react, reset-fault, sit.
fn fault_case(dir: &Path, name: &str, inject: Inject, swing: bool) {
    const LEG: usize = 4;
    let mut r = Run::builtin("flat");
    let mut rec = Recorder::new(&dir.join(format!("fault-{name}.txt")));
    stand(&mut rec, &mut r);
    assert!(rec.command(&mut r, walk(4)));
    let mut in_phase = 0;
    rec.until(&mut r, 60_000, |r| {
        let p = &r.last.leg_phase;
        let hit = if swing {
            p[LEG] == 2
        } else {
            p[LEG] == 0 && p[1] == 2
        };
        in_phase = if hit { in_phase + 1 } else { 0 };
        in_phase >= 150
    });
    match inject {
        Inject::Drive(f) => r.sim.inject_fault(AxisId::from_index(LEG * 3).unwrap(), f),
        Inject::FrameLoss(n) => r.sim.lose_frames(n),
        Inject::Stall(n) => r.ctl.note_timing(n),
        Inject::LinkLost => {
            rec.command(&mut r, ControlCommand::LinkLost);
        }
        Inject::EStop => {
            rec.command(&mut r, ControlCommand::Estop);
        }
    }
    rec.steps(&mut r, 4000);
    rec.command(&mut r, ControlCommand::ResetFault);
    rec.steps(&mut r, 1500);
    rec.command(&mut r, ControlCommand::Sit);
    rec.steps(&mut r, 50);
    rec.until(&mut r, 30_000, |r| r.ctl.at_rest());
    rec.command(&mut r, ControlCommand::Disable);
    rec.steps(&mut r, 300);
}

/// The defect of issue 13: e-stop while the drives are off, then reset-fault.
fn estop_while_disabled(dir: &Path) {
    let mut r = Run::builtin("flat");
    let mut rec = Recorder::new(&dir.join("estop-disabled.txt"));
    rec.steps(&mut r, 100);
    rec.command(&mut r, ControlCommand::Estop);
    rec.steps(&mut r, 100);
    rec.command(&mut r, ControlCommand::ResetFault);
    rec.steps(&mut r, 3000);
}

fn record(dir: &Path) {
    std::fs::create_dir_all(dir).expect("create dir");
    flat(dir);
    brick(dir);
    let spike = InjectedFault::CurrentSpike {
        amplitude_a: 6.0,
        duration_s: 0.3,
    };
    let stuck = InjectedFault::StuckEncoder { duration_s: 10.0 };
    let drive = InjectedFault::DriveFault { error_code: 0x7500 };
    for (name, inject) in [
        ("drive", Inject::Drive(drive)),
        ("spike", Inject::Drive(spike)),
        ("stuck", Inject::Drive(stuck)),
        ("frames5", Inject::FrameLoss(5)),
        ("frames100", Inject::FrameLoss(100)),
        ("stall", Inject::Stall(150)),
        ("link", Inject::LinkLost),
        ("estop", Inject::EStop),
    ] {
        fault_case(dir, &format!("{name}-swing"), inject, true);
        fault_case(dir, &format!("{name}-stance"), inject, false);
    }
    estop_while_disabled(dir);
}

fn fields(line: &str) -> Vec<(&str, &str)> {
    line.split('\t')
        .map(|f| f.split_once('=').unwrap_or((f, "")))
        .collect()
}

/// Compares two record files; returns whether they are identical.
fn compare_file(a: &Path, b: &Path) -> bool {
    let fa = BufReader::new(std::fs::File::open(a).expect("open base")).lines();
    let mut fb = BufReader::new(std::fs::File::open(b).expect("open new")).lines();
    let mut per_field: BTreeMap<String, u64> = BTreeMap::new();
    let mut first: Option<String> = None;
    let mut n = 0u64;
    let mut differing = 0u64;
    for la in fa {
        let la = la.expect("read");
        let Some(lb) = fb.next() else {
            println!("  {}: new ends at cycle {n}", a.display());
            return false;
        };
        let lb = lb.expect("read");
        if la != lb {
            differing += 1;
            for ((ka, va), (_, vb)) in fields(&la).iter().zip(fields(&lb).iter()) {
                if va != vb {
                    *per_field.entry(ka.to_string()).or_default() += 1;
                    if first.is_none() {
                        first = Some(format!(
                            "cycle {n} field {ka}:\n    base {va}\n    new  {vb}"
                        ));
                    }
                }
            }
        }
        n += 1;
    }
    let extra = fb.count();
    let name = a.file_name().unwrap().to_string_lossy();
    if differing == 0 && extra == 0 {
        println!("{name}: {n} cycles identical");
        return true;
    }
    println!("{name}: {differing} of {n} cycles differ, {extra} extra cycles in new");
    if let Some(f) = first {
        println!("  first: {f}");
    }
    for (k, c) in per_field {
        println!("  {k}: {c} cycles");
    }
    false
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("record") if args.len() == 2 => record(Path::new(&args[1])),
        Some("compare") if args.len() == 3 => {
            let (a, b) = (Path::new(&args[1]), Path::new(&args[2]));
            let mut names: Vec<_> = std::fs::read_dir(a)
                .expect("read base dir")
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "txt"))
                .collect();
            names.sort();
            let mut all = true;
            for p in names {
                all &= compare_file(&p, &b.join(p.file_name().unwrap()));
            }
            std::io::stdout().flush().ok();
            std::process::exit(if all { 0 } else { 1 });
        }
        _ => {
            eprintln!("usage: record_cycles record DIR | compare BASE NEW");
            std::process::exit(2);
        }
    }
}
