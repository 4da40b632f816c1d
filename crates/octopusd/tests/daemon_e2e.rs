//! End to end: the `octopusd` binary on the simulated robot, driven through
//! its Unix socket with the client library (holding the operator lease, with
//! its heartbeat thread), stopped by SIGTERM; then the log is checked cycle
//! by cycle.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{ok, sigterm_ok, status, wait_for_socket};
use octopus_client::{Call, Client, ErrorCode, LeasedClient, Request};

struct Daemon {
    child: Child,
    socket: PathBuf,
    log: PathBuf,
    dir: PathBuf,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn start(name: &str, scenario: &str) -> Daemon {
    start_paced(name, scenario, "--fast")
}

/// Like [`start`] with a pacing flag: `--fast`, or `--real-time` where the
/// test needs robot time to follow the wall clock (e.g. a fault at t).
fn start_paced(name: &str, scenario: &str, pacing: &str) -> Daemon {
    let dir = std::env::temp_dir().join(format!("octopusd-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    start_in(dir, "d.sock", scenario, pacing)
}

/// Starts the daemon with its log (and calibration) in `dir`, which is kept
/// as it is; the returned handle removes it when dropped.
fn start_in(dir: PathBuf, socket_name: &str, scenario: &str, pacing: &str) -> Daemon {
    let socket = dir.join(socket_name);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_octopusd"));
    cmd.arg("run");
    if pacing == "--fast" {
        cmd.arg("--fast");
    } else {
        // At normal priority on a shared 2-core machine the loop can stall
        // for more than the 100 ms overrun budget; timing is not under test
        // here (the overrun reaction is tested in tests/fault_matrix.rs).
        cmd.args(["--overrun-budget", "1000000000"]);
    }
    let child = cmd
        .args(["--rt-priority", "0", "--no-mlock", "--scenario", scenario])
        .arg("--socket")
        .arg(&socket)
        .arg("--log-dir")
        .arg(&dir)
        .args(["--log-name", "run.mcap"])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("octopusd starts");
    wait_for_socket(&socket);
    Daemon {
        child,
        socket,
        log: dir.join("run.mcap"),
        dir,
    }
}

/// A connection holding the motion lease.
fn leased(d: &Daemon) -> LeasedClient {
    Client::connect(&d.socket).unwrap().acquire_lease().unwrap()
}

fn wait_mode(c: &mut impl Call, mode: &str, max_robot_s: f64) -> serde_json::Value {
    let t0 = status(c)["time_s"].as_f64().unwrap();
    loop {
        let s = status(c);
        assert!(s["fault"].is_null(), "fault: {s}");
        if s["mode"] == mode {
            return s;
        }
        assert!(
            s["time_s"].as_f64().unwrap() - t0 < max_robot_s,
            "not {mode} after {max_robot_s} s: {s}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn sigterm_and_wait(d: &mut Daemon) -> String {
    sigterm_ok(&mut d.child)
}

fn body(s: &serde_json::Value) -> [f64; 3] {
    let p = s["body_position_m"].as_array().unwrap();
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

#[test]
fn walk_onto_bricks_through_the_socket_and_log_every_cycle() {
    let mut d = start("walk", "bricks-20cm");
    let mut c = leased(&d);
    ok(&mut c, Request::Enable);
    wait_mode(&mut c, "home", 5.0);
    ok(&mut c, Request::Stand);
    wait_mode(&mut c, "standing", 60.0);
    let start_body = body(&status(&mut c));
    ok(
        &mut c,
        Request::Walk {
            steps: 10,
            stride_m: None,
            heading_deg: 0.0,
        },
    );
    // A second client may read the state meanwhile.
    let mut watcher = Client::connect(&d.socket).unwrap();
    assert_eq!(status(&mut watcher)["motion"], "walk");
    let end = wait_mode(&mut c, "standing", 600.0);
    assert_eq!(end["steps_done"], 10);
    assert_eq!(end["lease"]["links_lost"], 0, "heartbeats kept the lease");
    c.release().unwrap();
    let end_body = body(&end);
    assert!(
        end_body[2] < start_body[2] - 0.5,
        "walked forward: {start_body:?} -> {end_body:?}"
    );
    let err = sigterm_and_wait(&mut d);
    assert!(err.contains("drives in the safe state"), "{err}");

    let log = octopus_telemetry::read_log(&d.log).unwrap();
    assert!(log.truncated.is_none());
    assert!(log.cycles.len() > 10_000);
    for (i, cy) in log.cycles.iter().enumerate() {
        assert_eq!(cy.cycle, i as u64, "cycle numbers are contiguous");
        assert_eq!(cy.dropped, 0);
    }
    let count = |k: &str| log.events.iter().filter(|e| e.kind == k).count();
    assert_eq!(count("step_done"), 10);
    assert!(
        count("touchdown") >= 30,
        "every swing lands: {}",
        count("touchdown")
    );
    assert_eq!(count("enabled"), 1);
    assert_eq!(count("disabled"), 1, "shutdown disabled the drives");
    // The right legs met the bricks: obstacles detected and retried.
    assert!(count("obstacle") >= 1 && count("blocked_retry") >= 1);
    let last = log.cycles.last().unwrap();
    assert!(
        last.status_word.iter().all(|&w| w & 0x4F == 0x40),
        "all drives switch-on disabled at the end"
    );
}

#[test]
fn hostile_requests_get_errors_and_never_move_the_robot() {
    let mut d = start("hostile", "flat");
    let mut c = leased(&d);
    // Wrong state: nothing moves while disabled.
    for (req, code) in [
        (Request::Stand, ErrorCode::WrongState),
        (
            Request::Walk {
                steps: 3,
                stride_m: None,
                heading_deg: 0.0,
            },
            ErrorCode::WrongState,
        ),
        (Request::Calibrate, ErrorCode::WrongState),
    ] {
        let r = c.call(&req).unwrap();
        assert!(!r.ok);
        assert_eq!(r.error.unwrap().code, code);
    }
    ok(&mut c, Request::Enable);
    wait_mode(&mut c, "home", 5.0);
    ok(&mut c, Request::Stand);
    wait_mode(&mut c, "standing", 60.0);
    let before = status(&mut c);
    let lines = [
        "garbage\n",
        "[]\n",
        "{\"cmd\":\"fly\"}\n",
        "{\"cmd\":\"walk\",\"steps\":3,\"speed\":2}\n",
        "{\"cmd\":\"walk\",\"steps\":-3}\n",
        "{\"cmd\":\"walk\",\"steps\":3,\"stride_m\":5}\n",
        "{\"cmd\":\"turn\",\"angle_deg\":\"left\"}\n",
        "{\"cmd\":\"status\",\"x\":1}\n",
        "{\"cmd\":\"sit\",\"now\":true}\n",
        "{\"cmd\":\"stand\"}\n",
    ];
    for line in lines {
        let r = c.send_raw(line).unwrap();
        assert!(!r.ok, "accepted: {}", &line[..line.len().min(60)]);
    }
    // An oversized line gets an error and the client is cut off.
    {
        let mut big = Client::connect(&d.socket).unwrap();
        let r = big.send_raw(&format!("{}\n", "{".repeat(100_000))).unwrap();
        assert!(
            !r.ok && r.error.as_ref().unwrap().message.contains("closing"),
            "{r:?}"
        );
        assert!(big.send_raw("{\"cmd\":\"status\"}\n").is_err(), "cut off");
    }
    // A flooding client is cut off after its burst.
    {
        let mut s = UnixStream::connect(&d.socket).unwrap();
        let flood = "{\"cmd\":\"status\"}\n".repeat(1000);
        let _ = s.write_all(flood.as_bytes());
        let mut all = String::new();
        let _ = s.read_to_string(&mut all);
        let replies = all.lines().count();
        assert!(replies < 1000, "flood served in full ({replies} replies)");
        assert!(
            all.lines().last().unwrap().contains("requests per second"),
            "{all}"
        );
    }
    // Invalid UTF-8 and a client that hangs up mid-line.
    {
        let mut s = UnixStream::connect(&d.socket).unwrap();
        s.write_all(b"\xff\xfe\n{\"cmd\":\"wa").unwrap();
    }
    let after = status(&mut c);
    assert_eq!(after["mode"], "standing");
    assert!(after["motion"].is_null());
    let (b0, b1) = (body(&before), body(&after));
    for k in 0..3 {
        assert!(
            (b0[k] - b1[k]).abs() < 1e-3,
            "the robot moved: {b0:?} -> {b1:?}"
        );
    }
    // The loop kept running: its cycle count moves on (polled, since the
    // snapshot is published every 20 cycles and tests share the machine).
    let t0 = Instant::now();
    while status(&mut c)["cycle"].as_u64() <= before["cycle"].as_u64() {
        assert!(t0.elapsed() < Duration::from_secs(10), "the loop stopped");
        std::thread::sleep(Duration::from_millis(10));
    }
    // The daemon still serves a legitimate client (the next operator, once
    // the first has handed the lease over).
    c.release().unwrap();
    let mut c2 = leased(&d);
    ok(&mut c2, Request::Sit);
    wait_mode(&mut c2, "home", 60.0);
    sigterm_and_wait(&mut d);
}

#[test]
fn missing_socket_and_second_daemon_are_clear_errors() {
    let d = start("second", "flat");
    let out = Command::new(env!("CARGO_BIN_EXE_octopusd"))
        .args(["run", "--fast", "--rt-priority", "0", "--no-mlock"])
        .arg("--socket")
        .arg(&d.socket)
        .arg("--log-dir")
        .arg(&d.dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("another octopusd is running"), "{err}");
    let e = Client::connect(Path::new("/nonexistent/x.sock"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("is octopusd running"));
}

#[test]
fn a_safety_file_is_validated_at_start_and_its_limits_are_applied() {
    let dir = std::env::temp_dir().join(format!("octopusd-e2e-safety-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("safety.toml");
    let run = |socket: &str| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_octopusd"));
        cmd.args(["run", "--fast", "--rt-priority", "0", "--no-mlock"])
            .arg("--safety")
            .arg(&file)
            .arg("--socket")
            .arg(dir.join(socket))
            .arg("--log-dir")
            .arg(&dir);
        cmd
    };
    // Below 100 encoder counts: refused before anything starts, naming the
    // file, the key and the rule.
    std::fs::write(&file, "frozen_feedback_m = 0.000001\n").unwrap();
    let out = run("bad.sock").output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("safety.toml") && err.contains("frozen_feedback_m") && err.contains("100"),
        "{err}"
    );
    assert!(!dir.join("bad.sock").exists(), "a socket was opened");
    // A valid override is what the supervisor checks: a foot-force limit
    // under the robot's weight per leg (270 kg over six legs: ~440 N; the
    // robot rests on its feet at home) trips once the drives are enabled.
    std::fs::write(&file, "max_foot_force_n = 300.0\n").unwrap();
    let child = run("d.sock")
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let socket = dir.join("d.sock");
    wait_for_socket(&socket);
    let mut d = Daemon {
        child,
        socket,
        log: dir.join("unused.mcap"),
        dir: dir.clone(),
    };
    let mut c = leased(&d);
    ok(&mut c, Request::Enable);
    let t0 = status(&mut c)["time_s"].as_f64().unwrap();
    let s = loop {
        let s = status(&mut c);
        if !s["fault"].is_null() {
            break s;
        }
        assert!(
            s["time_s"].as_f64().unwrap() - t0 < 10.0,
            "no fault with a 300 N foot-force limit: {s}"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(s["fault"].as_str().unwrap().contains("foot_force"), "{s}");
    drop(c);
    sigterm_and_wait(&mut d);
}

#[test]
fn calibration_is_captured_persisted_and_checked_against_the_config() {
    let mut d = start("calib", "flat");
    let mut c = leased(&d);
    ok(&mut c, Request::Enable);
    wait_mode(&mut c, "home", 5.0);
    ok(&mut c, Request::Calibrate);
    let t0 = status(&mut c)["time_s"].as_f64().unwrap();
    loop {
        let s = status(&mut c);
        if s["calibration"].as_str().unwrap().starts_with("applied") {
            break;
        }
        assert!(
            s["time_s"].as_f64().unwrap() - t0 < 10.0,
            "calibration did not finish: {s}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let file = d.dir.join("calibration.toml");
    let t1 = Instant::now();
    while !file.exists() {
        assert!(
            t1.elapsed() < Duration::from_secs(5),
            "calibration file not written"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    c.release().unwrap();
    sigterm_and_wait(&mut d);
    let text = std::fs::read_to_string(&file).unwrap();
    // A restart with the same configuration loads it.
    let keep = d.dir.clone();
    // Reuse the directory (start() would wipe it). The first daemon's
    // handle removes it at the end of the test.
    let d2 = start_in(keep.clone(), "d2.sock", "flat", "--fast");
    let mut c2 = Client::connect(&d2.socket).unwrap();
    // The first snapshot arrives 20 cycles after start: wait for the loop.
    let t0 = Instant::now();
    while status(&mut c2)["cycle"].as_u64() == Some(0) {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the loop did not start"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        status(&mut c2)["calibration"]
            .as_str()
            .unwrap()
            .starts_with("applied")
    );
    drop(c2);
    let mut d2 = d2;
    sigterm_and_wait(&mut d2);
    // A calibration of another configuration is refused at start, naming the file.
    let bad = text.replacen("config_id = \"", "config_id = \"x", 1);
    assert_ne!(bad, text, "the file names its config id");
    std::fs::write(&file, bad).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_octopusd"))
        .args(["run", "--fast", "--rt-priority", "0", "--no-mlock"])
        .arg("--socket")
        .arg(keep.join("d3.sock"))
        .arg("--log-dir")
        .arg(&keep)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("calibration.toml") && err.contains("recalibrate"),
        "{err}"
    );
}

#[test]
fn a_drive_fault_in_stance_mid_walk_puts_the_swing_legs_down_and_dumps_the_flight_recorder() {
    // A scenario file: flat ground, leg 5 actuator 1 faults the first time
    // the simulator's ground truth shows leg 5 carrying load while another
    // foot is in the air (mid-step), once the walk is under way.
    let dir = std::env::temp_dir().join(format!("octopusd-e2e-faultsc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sc = dir.join("fault.toml");
    std::fs::write(
        &sc,
        "name = \"flat-drive-fault\"\nseed = 1\n[[faults]]\nkind = \"drive-fault\"\n\
         at_s = 0.0\nwhen = \"stance\"\nleg = 5\nactuator = 1\nerror_code = 0xFF00\n",
    )
    .unwrap();
    let mut d = start("fault", sc.to_str().unwrap());
    let mut c = leased(&d);
    ok(&mut c, Request::Enable);
    wait_mode(&mut c, "home", 5.0);
    ok(&mut c, Request::Stand);
    wait_mode(&mut c, "standing", 60.0);
    let before = body(&status(&mut c));
    ok(
        &mut c,
        Request::Walk {
            steps: 4,
            stride_m: None,
            heading_deg: 0.0,
        },
    );
    let t0 = Instant::now();
    let s = loop {
        let s = status(&mut c);
        if !s["fault"].is_null() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no fault: {s}");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(s["mode"], "fault");
    let cause = s["fault"].as_str().unwrap();
    assert!(cause.contains("drive_fault") && cause.contains("12"), "{s}");
    // Motion is refused; the swinging legs come down, then every leg
    // holds and the body stays up (robot time goes on in --fast mode).
    assert!(!c.call(&Request::Stand).unwrap().ok);
    let t_fault = s["time_s"].as_f64().unwrap();
    let held = loop {
        let s = status(&mut c);
        if s["time_s"].as_f64().unwrap() > t_fault + 3.0 {
            break s;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let b = body(&held);
    assert!(
        (b[1] - before[1]).abs() < 0.02,
        "body dropped: {before:?} -> {b:?}"
    );
    // No leg is shown swinging: the swinging tripod is being put down or holds.
    let legs: Vec<&str> = held["legs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    assert!(
        legs.iter()
            .all(|l| ["stance", "held", "placing-down", "placed-down"].contains(l))
            && legs.iter().filter(|l| **l != "stance").count() == 3,
        "{legs:?}"
    );
    // Lowered at 0.03 m/s, each of them reaches the ground within the
    // swing height (< 0.3 m, 10 s) and is then shown placed down.
    let placed = loop {
        let s = status(&mut c);
        let legs: Vec<String> = s["legs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l.as_str().unwrap().to_string())
            .collect();
        if legs.iter().filter(|l| *l == "placed-down").count() == 3 {
            break s;
        }
        assert!(
            s["time_s"].as_f64().unwrap() < t_fault + 10.0,
            "swinging legs not down 10 s after the fault: {legs:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let b = body(&placed);
    assert!(
        (b[1] - before[1]).abs() < 0.02,
        "body dropped: {before:?} -> {b:?}"
    );
    // The injected fault clears at once, so reset-fault recovers; the walk
    // stays halted (no stale plan resumes) and the way on is sit.
    ok(&mut c, Request::ResetFault);
    // The status snapshot is published every 20 cycles: wait for one
    // taken after the reset before requiring no fault.
    let t0 = Instant::now();
    while !status(&mut c)["fault"].is_null() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "reset-fault did not clear it"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    wait_mode(&mut c, "halted", 10.0);
    ok(&mut c, Request::Sit);
    wait_mode(&mut c, "home", 60.0);
    c.release().unwrap();
    let err = sigterm_and_wait(&mut d);
    assert!(err.contains("flight recorder"), "{err}");
    let dump = std::fs::read_dir(&d.dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("flight-")
        })
        .expect("a flight-recorder file next to the log");
    let log = octopus_telemetry::read_log(&dump).unwrap();
    assert_eq!(
        log.metadata.get("fault_cause").map(String::as_str),
        Some("drive_fault")
    );
    let fault_cycle: u64 = log.metadata["fault_cycle"].parse().unwrap();
    assert!(log.cycles.first().unwrap().cycle < fault_cycle);
    assert!(log.cycles.last().unwrap().cycle >= fault_cycle);
    for w in log.cycles.windows(2) {
        assert_eq!(w[1].cycle, w[0].cycle + 1, "contiguous cycles");
    }
    std::fs::remove_dir_all(&dir).ok();
}
