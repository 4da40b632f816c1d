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

/// Without a daemon: exit 3, one line naming the socket it tried and a
/// hint, no backtrace even when one is asked for; with `--json` the same
/// as a JSON object on stdout.
#[test]
fn no_daemon_is_exit_3_naming_the_socket() {
    let missing = Path::new("/nonexistent/octopus/none.sock");
    let o = Command::new(env!("CARGO_BIN_EXE_octoctl"))
        .args(["--socket", missing.to_str().unwrap(), "status"])
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 2, "one error line and one hint: {err}");
    assert!(
        lines[0].starts_with("octoctl: cannot connect")
            && lines[0].contains("/nonexistent/octopus/none.sock"),
        "{err}"
    );
    assert!(lines[1].contains("hint:"), "{err}");
    assert!(
        !err.contains("Backtrace") && !err.contains("Error:"),
        "{err}"
    );
    assert!(stdout(&o).is_empty());
    let o = octoctl(&["--socket", missing.to_str().unwrap(), "--json", "stand"]);
    assert_eq!(o.status.code(), Some(3));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(v["ok"], false);
    assert_eq!(v["error"]["code"], "unreachable");
    assert_eq!(v["exit"], 3);
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("none.sock")
    );
}

/// A refusal is one line naming the command and the daemon's reason (no
/// Rust enum names, no second "Error:" line); with `--json` the daemon's
/// error code.
#[test]
fn a_refusal_is_one_line_with_the_reason_and_exit_1() {
    let d = Daemon::start("refusal");
    // Not enabled: stand is refused by the daemon (wrong_state).
    let o = d.octoctl(&["stand"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.starts_with("octoctl: stand refused: "), "{err}");
    assert!(
        !err.contains("WrongState") && !err.contains("Error:"),
        "{err}"
    );
    assert!(err.lines().count() <= 2, "{err}");
    let o = d.octoctl(&["--json", "stand"]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(v["error"]["code"], "wrong_state", "{v}");
    assert_eq!(v["cmd"], "stand");
    // A usage error with --json is a JSON object too (exit 2).
    let o = d.octoctl(&["--json", "walk"]);
    assert_eq!(o.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(v["error"]["code"], "usage", "{v}");
}

/// Starts `octoctl args…` against `d` without waiting for it.
fn spawn(d: &Daemon, args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_octoctl"))
        .arg("--socket")
        .arg(&d.socket)
        .args(args)
        .env_remove("OCTOPUS_SOCKET")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits (bounded) until the daemon's status satisfies `f`.
fn wait_until(d: &Daemon, what: &str, f: impl Fn(&serde_json::Value) -> bool) {
    let t0 = Instant::now();
    loop {
        let s = d.status();
        if f(&s) {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "never {what}: {s}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A walk that another client stops exits 4 (incomplete) saying how many
/// of the steps were done; one that another client e-stops exits 5
/// (fault). Piped, the progress is plain lines, each different from the
/// one before (no repeated lines).
#[test]
fn a_walk_stopped_or_estopped_by_another_client_is_not_done() {
    let d = Daemon::start("interrupted");
    ok(&d, &["enable"]);
    ok(&d, &["stand"]);
    let child = spawn(&d, &["walk", "40", "--stride", "0.1"]);
    wait_until(&d, "walking", |s| s["steps_done"].as_u64() >= Some(1));
    // Another client (no lease needed to stop) stops the walk.
    let r = Client::connect(&d.socket)
        .unwrap()
        .call(&Request::Stop)
        .unwrap();
    assert!(r.ok, "{r:?}");
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(4), "{}{}", stdout(&o), stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("walk stopped after") && err.contains("of 40 steps"),
        "{err}"
    );
    // The steps the daemon counted are the ones the message gives.
    let done = d.status()["steps_done"].as_u64().unwrap();
    assert!(
        err.contains(&format!("after {done} of 40")),
        "{err} vs {done}"
    );
    let out = stdout(&o);
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines.windows(2).all(|w| w[0] != w[1]),
        "repeated lines: {out}"
    );
    assert!(
        lines.iter().any(|l| l.starts_with("walk: mode walking")),
        "{out}"
    );

    let child = spawn(&d, &["walk", "40", "--stride", "0.1"]);
    wait_until(&d, "walking again", |s| s["motion"] == "walk");
    let r = Client::connect(&d.socket)
        .unwrap()
        .call(&Request::Estop)
        .unwrap();
    assert!(r.ok, "{r:?}");
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(5), "{}{}", stdout(&o), stderr(&o));
    assert!(stderr(&o).contains("mode estop"), "{}", stderr(&o));
    ok(&d, &["disable"]);
}

/// `a` and `b` are the same JSON, numbers equal to a relative 1e-14.
fn same(a: &serde_json::Value, b: &serde_json::Value) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>());
            x.iter().for_each(|(k, v)| same(v, &y[k]));
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len());
            x.iter().zip(y).for_each(|(u, v)| same(u, v));
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= 1e-14 * x.abs().max(y.abs()), "{x} vs {y}");
        }
        _ => assert_eq!(a, b),
    }
}

/// `octoctl config show` prints what the daemon runs with: the gait,
/// estimator and safety values equal the daemon's defaults as the library
/// computes them (this daemon was started without files).
#[test]
fn config_show_prints_the_effective_configuration() {
    let d = Daemon::start("config");
    let v: serde_json::Value =
        serde_json::from_str(ok(&d, &["--json", "config", "show"]).trim()).unwrap();
    assert_eq!(v["ok"], true, "{v}");
    let c = &v["data"];
    let robot = octopus_robot::RobotDescription::octopus3();
    // serde_json's default parser (no `float_roundtrip`) may read the
    // shortest representation back one ULP off: compare to 1e-14.
    same(
        &c["gait"],
        &serde_json::to_value(octopusd::daemon::gait_config(None).unwrap()).unwrap(),
    );
    same(
        &c["estimation"],
        &serde_json::to_value(octopusd::daemon::estimation_config(None).unwrap()).unwrap(),
    );
    same(
        &c["safety"],
        &serde_json::to_value(octopus_safety::SafetyConfig::for_robot(&robot)).unwrap(),
    );
    assert_eq!(c["robot"]["name"], robot.name.as_str());
    assert_eq!(c["backend"]["kind"], "sim");
    assert_eq!(c["backend"]["scenario"], "flat");
    assert_eq!(c["daemon"]["lease_timeout_s"], 5.0);
    // The human form is the same JSON, pretty-printed.
    let text = ok(&d, &["config", "show"]);
    let again: serde_json::Value = serde_json::from_str(&text).unwrap();
    same(&again, c);
}

/// `octoctl --help` lists the exit statuses; `completions` prints a script
/// for each shell that names the subcommands.
#[test]
fn help_lists_exit_codes_and_completions_are_generated() {
    let o = octoctl(&["--help"]);
    assert!(o.status.success());
    let help = stdout(&o);
    for code in [
        "0  done",
        "1  refused",
        "2  usage",
        "3  unreachable",
        "4  incomplete",
        "5  fault",
    ] {
        assert!(help.contains(code), "{code}: {help}");
    }
    for shell in ["bash", "zsh", "fish"] {
        let o = octoctl(&["completions", shell]);
        assert!(o.status.success(), "{shell}: {}", stderr(&o));
        let script = stdout(&o);
        for sub in ["walk", "reset-fault", "kin", "report"] {
            assert!(script.contains(sub), "{shell} completion lacks {sub}");
        }
    }
    // bash must accept the script.
    let o = octoctl(&["completions", "bash"]);
    let check = Command::new("bash")
        .args(["-n", "-c", &stdout(&o)])
        .output()
        .unwrap();
    assert!(check.status.success(), "{}", stderr(&check));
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
    let bad = octoctl(&["--json", "kin", "fk", "--leg", "7", "0.8", "0.8", "0.8"]);
    assert_eq!(bad.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_str(stdout(&bad).trim()).unwrap();
    assert_eq!(v["error"]["code"], "unknown_leg", "{v}");
    let bad = octoctl(&["--json", "kin", "ik", "--leg", "1", "-0.3", "-3.0", "-0.65"]);
    assert_eq!(bad.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_str(stdout(&bad).trim()).unwrap();
    assert_eq!(v["error"]["code"], "no_solution", "{v}");
}

/// `octoctl --json kin …`: one object with the keys.
fn kin_json(args: &[&str]) -> serde_json::Value {
    let mut full = vec!["--json", "kin"];
    full.extend_from_slice(args);
    let o = octoctl(&full);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    let text = stdout(&o);
    assert_eq!(text.lines().count(), 1, "one object: {text}");
    serde_json::from_str(text.trim()).unwrap()
}

fn f3(v: &serde_json::Value) -> [f64; 3] {
    [0, 1, 2].map(|i| v[i].as_f64().unwrap())
}

fn m3(v: &serde_json::Value) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| f3(&v[r]))
}

/// `kin --json` at full precision, checked against the kinematics crate:
/// IK's lengths fed back through the crate's FK give the foot to 1e-9 m
/// (not the 1 µm the text output allows), `fk --json` of those lengths
/// prints the same foot, and the velocity Jacobian matches central finite
/// differences of the crate's IK; the force Jacobian is what virtual work
/// gives from it.
#[test]
fn kin_json_is_full_precision_and_matches_the_kinematics() {
    use octopus_kinematics::Vec3;
    let robot = octopus_robot::RobotDescription::octopus3();
    let body = robot.body_kinematics();
    for (leg, foot) in [(1usize, [-0.3, -0.85, -0.65]), (5, [0.42, -0.9, 0.1])] {
        let fs = foot.map(|x| x.to_string());
        let ik = kin_json(&["ik", "--leg", &leg.to_string(), &fs[0], &fs[1], &fs[2]]);
        for key in [
            "leg",
            "frame",
            "lengths_m",
            "foot_leg_m",
            "foot_body_m",
            "u1_angles_deg",
            "velocity_jacobian",
            "force_jacobian",
        ] {
            assert!(!ik[key].is_null(), "no {key}: {ik}");
        }
        assert_eq!(ik["leg"], leg as u64);
        assert_eq!(ik["frame"], "body");
        assert_eq!(f3(&ik["foot_body_m"]), foot, "the foot asked for, exactly");
        let l = f3(&ik["lengths_m"]);
        let i = leg - 1;
        let fk = body
            .leg(i)
            .forward(&Vec3::new(l[0], l[1], l[2]), None)
            .unwrap();
        let back = body.mounting(i).to_body(&fk.foot_m);
        for k in 0..3 {
            assert!(
                (back[k] - foot[k]).abs() < 1e-9,
                "leg {leg}: {back:?} vs {foot:?}"
            );
        }
        // The printed lengths are the crate's own, bit for bit.
        let p_leg = body
            .mounting(i)
            .to_leg(&Vec3::new(foot[0], foot[1], foot[2]));
        let sol = body.leg(i).inverse(&p_leg).unwrap();
        assert_eq!(l, [sol.lengths_m.x, sol.lengths_m.y, sol.lengths_m.z]);
        // fk --json of the printed lengths: the same keys, the same foot.
        let ls = l.map(|x| x.to_string());
        let fkj = kin_json(&["fk", "--leg", &leg.to_string(), &ls[0], &ls[1], &ls[2]]);
        for (got, want) in f3(&fkj["foot_body_m"]).iter().zip(foot) {
            assert!((got - want).abs() < 1e-9, "{fkj}");
        }
        assert_eq!(f3(&fkj["lengths_m"]), l);
        // Velocity Jacobian dl/dp (leg frame) against central differences.
        let jv = m3(&ik["velocity_jacobian"]);
        let h = 1e-6;
        for c in 0..3 {
            let mut a = p_leg;
            let mut b = p_leg;
            a[c] += h;
            b[c] -= h;
            let la = body.leg(i).inverse(&a).unwrap().lengths_m;
            let lb = body.leg(i).inverse(&b).unwrap().lengths_m;
            for r in 0..3 {
                let fd = (la[r] - lb[r]) / (2.0 * h);
                assert!(
                    (jv[r][c] - fd).abs() < 1e-6,
                    "J[{r}][{c}] {} vs {fd}",
                    jv[r][c]
                );
            }
        }
        // Force Jacobian in docs/kinematics.md's convention (F on the
        // foot, f_act > 0 pushing): virtual work F · v = −f_act · l̇ for
        // every v gives F = −(dl/dp)ᵀ f_act.
        let jf = m3(&ik["force_jacobian"]);
        for r in 0..3 {
            for c in 0..3 {
                assert!(
                    (jf[r][c] + jv[c][r]).abs() < 1e-12,
                    "Jf[{r}][{c}] {} vs −Jv[{c}][{r}] {}",
                    jf[r][c],
                    jv[c][r]
                );
            }
        }
    }
}
