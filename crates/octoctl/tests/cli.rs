//! The `octoctl` binary against a daemon on the simulated robot (run
//! in-process, `--fast`): what an operator types, what it prints, its exit
//! status, and what the robot did (the daemon's status, from the
//! simulator's ground truth where it matters).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use octopus_client::{Client, Request};
use octopus_rt::RtConfig;
use octopusd::daemon::{BackendChoice, DaemonEnd, DaemonOptions};

/// A daemon running in a thread of the test; stopped (safely) on drop.
/// One at a time: a `--fast` loop never sleeps, and several of them on the
/// shared 2-core machine would starve the octoctl processes' heartbeats.
struct Daemon {
    _serial: std::sync::MutexGuard<'static, ()>,
    socket: PathBuf,
    dir: PathBuf,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<anyhow::Result<DaemonEnd>>>,
}

impl Daemon {
    fn start(name: &str) -> Daemon {
        static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let dir = std::env::temp_dir().join(format!("octoctl-cli-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let socket = dir.join("d.sock");
        let opts = DaemonOptions {
            config: None,
            estimation: None,
            gait: None,
            safety: None,
            backend: BackendChoice::Sim {
                scenario: "flat".into(),
            },
            log_dir: dir.clone(),
            log_name: Some("run.mcap".into()),
            socket: socket.clone(),
            tcp: None,
            auth_token_file: None,
            console: None,
            // Not under test here (tests/lease_e2e.rs in octopusd): long
            // enough that a loaded machine cannot expire it between beats.
            lease_timeout_s: 5.0,
            rt: RtConfig {
                fifo_priority: None,
                lock_memory: false,
                ..RtConfig::default()
            },
            fast: true,
            shutdown_timeout_s: 120.0,
            calibration: None,
            overrun_budget: octopusd::controller::OVERRUN_BUDGET,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let handle = {
            let stop = stop.clone();
            std::thread::spawn(move || octopusd::daemon::run(&opts, stop))
        };
        let t0 = Instant::now();
        while Client::connect(&socket).is_err() {
            assert!(
                !handle.is_finished(),
                "the daemon ended during start-up: {:?}",
                handle.join().unwrap().err()
            );
            assert!(t0.elapsed() < Duration::from_secs(30), "no socket");
            std::thread::sleep(Duration::from_millis(20));
        }
        Daemon {
            _serial: serial,
            socket,
            dir,
            stop,
            handle: Some(handle),
        }
    }

    /// `octoctl --socket <ours> args…`.
    fn octoctl(&self, args: &[&str]) -> Output {
        let mut full = vec!["--socket", self.socket.to_str().unwrap()];
        full.extend_from_slice(args);
        octoctl(&full)
    }

    /// The daemon's status through the client library (independent of the
    /// binary under test).
    fn status(&self) -> serde_json::Value {
        let r = Client::connect(&self.socket)
            .unwrap()
            .call(&Request::Status)
            .unwrap();
        assert!(r.ok, "{r:?}");
        r.data.unwrap()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let end = h.join();
            if !std::thread::panicking() {
                let end = end.expect("daemon thread").expect("daemon run");
                assert!(end.safe, "the daemon did not reach the safe state");
            }
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn octoctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_octoctl"))
        .args(args)
        .env_remove("OCTOPUS_SOCKET")
        .output()
        .expect("octoctl runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `args`, which must succeed; its stdout.
fn ok(d: &Daemon, args: &[&str]) -> String {
    let o = d.octoctl(args);
    assert!(
        o.status.success(),
        "octoctl {args:?} failed: {}{}",
        stdout(&o),
        stderr(&o)
    );
    stdout(&o)
}

/// Runs `args`, which must fail (exit 1, not a crash); stdout + stderr.
fn refused(d: &Daemon, args: &[&str]) -> String {
    let o = d.octoctl(args);
    assert_eq!(
        o.status.code(),
        Some(1),
        "octoctl {args:?}: {}{}",
        stdout(&o),
        stderr(&o)
    );
    format!("{}{}", stdout(&o), stderr(&o))
}

fn body_m(s: &serde_json::Value) -> [f64; 3] {
    let p = s["body_position_m"].as_array().unwrap();
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

/// The operator's session: enable, stand, walk, sit, each command waiting
/// for its motion, then the robot where the commands put it.
#[test]
fn enable_stand_walk_sit_from_the_command_line() {
    let d = Daemon::start("session");
    let first = ok(&d, &["status"]);
    assert!(first.starts_with("mode disabled"), "{first}");
    // enable waits for the drives: the robot is at home when it returns,
    // so the next command is accepted at once.
    let enabled = ok(&d, &["enable"]);
    assert!(enabled.contains("mode home"), "{enabled}");
    let stood = ok(&d, &["stand"]);
    assert!(stood.contains("mode standing"), "{stood}");
    let before = body_m(&d.status());
    let walked = ok(&d, &["walk", "2", "--stride", "0.1"]);
    assert!(walked.contains("steps 2"), "{walked}");
    // Ground truth: two tripod steps of 0.1 m carry the body 0.2 m forward
    // (the body frame's forward is −z). The walk ends with the body over
    // the feet, so allow the last half step.
    let after = d.status();
    let moved = before[2] - body_m(&after)[2];
    assert!((0.1..=0.25).contains(&moved), "body moved {moved} m");
    assert_eq!(after["steps_done"], 2);
    assert_eq!(after["mode"], "standing");
    // --json prints the reply as the protocol's JSON.
    let json: serde_json::Value =
        serde_json::from_str(ok(&d, &["--json", "status"]).trim()).unwrap();
    assert_eq!(json["ok"], true);
    assert_eq!(json["data"]["steps_done"], 2);
    let sat = ok(&d, &["sit"]);
    assert!(sat.contains("mode home"), "{sat}");
    ok(&d, &["disable"]);
    assert_eq!(d.status()["mode"], "disabled");
    // The lease was released after every command: the client library can
    // take it at once.
    Client::connect(&d.socket)
        .unwrap()
        .acquire_lease()
        .expect("lease free after octoctl");
}

/// Another operator holds the lease: motion commands are refused naming
/// the holder and do not move the robot; status and stop still work.
#[test]
fn a_second_operator_is_refused_while_the_lease_is_held() {
    let d = Daemon::start("lease");
    let mut holder = Client::connect(&d.socket).unwrap().acquire_lease().unwrap();
    let r = holder.call(&Request::Enable).unwrap();
    assert!(r.ok, "{r:?}");
    let out = refused(&d, &["stand"]);
    assert!(out.contains("lease"), "{out}");
    let s = d.status();
    assert!(s["motion"].is_null(), "the refused stand moved: {s}");
    assert!(ok(&d, &["status"]).starts_with("mode"));
    // Stop and e-stop need no lease (anyone may stop the robot).
    ok(&d, &["stop"]);
    ok(&d, &["estop"]);
    assert_eq!(d.status()["mode"], "estop");
    // Once the holder has gone, the e-stopped robot is switched off from
    // the command line: disable waits until the drives are off, with the
    // e-stop still latched until reset-fault.
    if let Err(e) = holder.release() {
        panic!("release: {e}");
    }
    let off = ok(&d, &["disable"]);
    assert!(off.contains("mode disabled"), "{off}");
    assert!(off.contains("fault estop"), "{off}");
}

/// Bad input exits non-zero with a message and moves nothing.
#[test]
fn bad_commands_are_refused_with_a_reason_and_move_nothing() {
    let d = Daemon::start("bad");
    ok(&d, &["enable"]);
    ok(&d, &["stand"]);
    let before = d.status();
    // Not a number of steps: clap refuses before anything is sent (exit 2).
    let o = d.octoctl(&["walk", "-3"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // A stride the daemon refuses: typed error, naming the field.
    let out = refused(&d, &["walk", "2", "--stride", "5"]);
    assert!(out.contains("stride"), "{out}");
    let out = refused(&d, &["walk", "2", "--stride", "NaN"]);
    assert!(out.contains("stride"), "{out}");
    let after = d.status();
    assert_eq!(after["steps_done"], before["steps_done"]);
    assert!(after["motion"].is_null(), "{after}");
    let moved: f64 = (0..3)
        .map(|i| (body_m(&after)[i] - body_m(&before)[i]).abs())
        .fold(0.0, f64::max);
    assert!(moved < 1e-3, "body moved {moved} m");
    ok(&d, &["sit"]);
}

/// Without a daemon: the error names the socket it tried.
#[test]
fn no_daemon_is_an_error_naming_the_socket() {
    let missing = Path::new("/nonexistent/octopus/none.sock");
    let o = octoctl(&["--socket", missing.to_str().unwrap(), "status"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("/nonexistent/octopus/none.sock"),
        "{}",
        stderr(&o)
    );
}

/// The numbers in parentheses after `label` on its line: `(x, y, z)`.
fn triple_after(text: &str, label: &str) -> [f64; 3] {
    let line = text
        .lines()
        .find(|l| l.starts_with(label))
        .unwrap_or_else(|| panic!("no {label} line in {text}"));
    let inner = &line[line.rfind('(').unwrap() + 1..line.rfind(')').unwrap()];
    let v: Vec<f64> = inner
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

/// `octoctl kin` needs no daemon: FK of three lengths, then IK of the foot
/// it printed (body frame), gives the lengths back: a round trip through
/// the two commands and their text output.
#[test]
fn kin_fk_then_ik_round_trips_the_lengths() {
    let lengths = [0.80, 0.85, 0.90];
    for leg in ["1", "RR"] {
        let ls = lengths.map(|l| l.to_string());
        let fk = octoctl(&["kin", "fk", "--leg", leg, &ls[0], &ls[1], &ls[2]]);
        assert!(fk.status.success(), "{}", stderr(&fk));
        let foot = triple_after(&stdout(&fk), "foot (B)").map(|x| x.to_string());
        let ik = octoctl(&["kin", "ik", "--leg", leg, &foot[0], &foot[1], &foot[2]]);
        assert!(ik.status.success(), "{}", stderr(&ik));
        let out = stdout(&ik);
        let line = out.lines().find(|l| l.starts_with("lengths")).unwrap();
        let got: Vec<f64> = line
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect();
        assert_eq!(got.len(), 3, "{line}");
        for (g, w) in got.iter().zip(lengths) {
            // The foot is printed to 1 µm; the leg's lever is close to 1.
            assert!((g - w).abs() < 5e-6, "leg {leg}: {got:?} vs {lengths:?}");
        }
    }
    // An unknown leg is an error naming what is allowed.
    let bad = octoctl(&["kin", "fk", "--leg", "7", "0.8", "0.8", "0.8"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(stderr(&bad).contains('7'), "{}", stderr(&bad));
}
