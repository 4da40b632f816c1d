//! The daemon over real EtherCAT frames: `octopusd virtual-bus` serves the
//! simulated robot as 18 emulated drives on one end of a veth pair, and
//! `octopusd run --backend ethercat` drives it from the other end. Needs root
//! (veth, raw sockets); without it the test says why and passes nothing.

use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{ok, status};
use octopus_client::{Call, Client, Request};
use octopus_ecat_emu::VethPair;

/// A veth pair for one test, deleted when dropped; None, with the reason
/// printed, where it cannot be made (not root).
fn veth_pair(tag: &str) -> Option<VethPair> {
    match VethPair::create(&format!("oe{tag}")) {
        Ok(v) => Some(v),
        Err(e) => {
            eprintln!("SKIP: cannot create a veth pair: {e}");
            None
        }
    }
}

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sigterm(p: &mut Proc) -> (bool, String) {
    common::sigterm(&mut p.0)
}

struct Rig {
    veth: VethPair,
    bus: Proc,
    daemon: Proc,
    socket: PathBuf,
    dir: PathBuf,
    /// One rig at a time (dropped last): each `--fast` daemon takes a whole
    /// core, and five at once on the 2-core CI machine starved the last
    /// one's EtherCAT start-up past its attempts.
    _serial: std::sync::MutexGuard<'static, ()>,
}

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn rig(tag: &str, scenario: &str) -> Option<Rig> {
    let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let veth = veth_pair(tag)?;
    let dir = std::env::temp_dir().join(format!("octopusd-ecat-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Frame and watchdog budgets for a shared, loaded test machine (the
    // robot's defaults are 0.9 ms and 100 ms).
    let cfg = dir.join("ethercat.toml");
    std::fs::write(
        &cfg,
        "[ethercat]\npdu_timeout_us = 50000\nstartup_pdu_timeout_us = 100000\nmailbox_timeout_ms = 1000\n\
         sm_watchdog_ms = 500\ndc_static_sync_iterations = 100\nstartup_attempts = 8\n",
    )
    .unwrap();
    let bus = Proc(
        Command::new(env!("CARGO_BIN_EXE_octopusd"))
            .args([
                "virtual-bus",
                "--interface",
                &veth.sub,
                "--scenario",
                scenario,
            ])
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(300));
    let socket = dir.join("d.sock");
    let daemon = Proc(
        Command::new(env!("CARGO_BIN_EXE_octopusd"))
            .args([
                "run",
                "--fast",
                "--backend",
                "ethercat",
                "--interface",
                &veth.main,
            ])
            .arg("--ethercat-config")
            .arg(&cfg)
            .arg("--socket")
            .arg(&socket)
            .arg("--log-dir")
            .arg(&dir)
            .args(["--log-name", "run.mcap"])
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut daemon = daemon;
    let t0 = Instant::now();
    while UnixStream::connect(&socket).is_err() {
        if let Ok(Some(st)) = daemon.0.try_wait() {
            let mut err = String::new();
            if let Some(mut e) = daemon.0.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut e, &mut err);
            }
            panic!("octopusd exited ({st}) before bringing the segment up: {err}");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "octopusd did not bring the EtherCAT segment up"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Some(Rig {
        veth,
        bus,
        daemon,
        socket,
        dir,
        _serial: serial,
    })
}

fn wait_until(
    c: &mut impl Call,
    what: &str,
    max_s: f64,
    done: impl Fn(&serde_json::Value) -> bool,
) {
    let t0 = Instant::now();
    loop {
        let s = status(c);
        if done(&s) {
            return;
        }
        assert!(t0.elapsed().as_secs_f64() < max_s, "{what}: {s}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Enables the drives over the bus and stands the robot up (`c` holds the lease).
fn stand_up(c: &mut impl Call) {
    let r = c.call(&Request::Enable).unwrap();
    assert!(r.ok, "enable refused: {r:?}; status {}", status(c));
    wait_until(c, "enabled", 30.0, |s| s["mode"] == "home");
    ok(c, Request::Stand);
    wait_until(c, "standing", 60.0, |s| s["mode"] == "standing");
}

#[test]
fn brick_walk_over_ethercat_on_a_veth_pair() {
    let Some(mut r) = rig("w", "bricks-20cm") else {
        return;
    };
    // Motion needs the operator lease (heartbeats on the client's thread).
    let mut c = Client::connect(&r.socket).unwrap().acquire_lease().unwrap();
    stand_up(&mut c);
    ok(
        &mut c,
        Request::Walk {
            steps: 6,
            stride_m: None,
            heading_deg: 0.0,
        },
    );
    wait_until(&mut c, "walking", 10.0, |s| s["mode"] == "walking");
    wait_until(&mut c, "walk done", 240.0, |s| {
        assert!(s["fault"].is_null() && s["mode"] != "halted", "{s}");
        s["mode"] == "standing"
    });
    assert_eq!(status(&mut c)["steps_done"], 6);
    let (ok_exit, err) = sigterm(&mut r.daemon);
    assert!(ok_exit && err.contains("drives in the safe state"), "{err}");
    let (_, bus_err) = sigterm(&mut r.bus);
    assert!(bus_err.contains("0 rejected"), "{bus_err}");
    let log = octopus_telemetry::read_log(&r.dir.join("run.mcap")).unwrap();
    let count = |k: &str| log.events.iter().filter(|e| e.kind == k).count();
    assert_eq!(count("step_done"), 6);
    assert!(count("touchdown") >= 18, "{}", count("touchdown"));
}

#[test]
fn link_down_for_a_second_faults_safely_and_recovers_by_reset() {
    let Some(mut r) = rig("l", "flat") else {
        return;
    };
    // Motion needs the operator lease (heartbeats on the client's thread).
    let mut c = Client::connect(&r.socket).unwrap().acquire_lease().unwrap();
    ok(&mut c, Request::Enable);
    wait_until(&mut c, "enabled", 30.0, |s| s["mode"] == "home");
    r.veth.set_main_up(false).expect("ip link set down");
    std::thread::sleep(Duration::from_secs(1));
    wait_until(&mut c, "bus fault", 10.0, |s| s["fault"] == "bus_fault");
    // Motion is refused while faulted; the daemon keeps serving.
    assert!(!c.call(&Request::Stand).unwrap().ok);
    r.veth.set_main_up(true).expect("ip link set up");
    reset_until(&mut c, "home");
    let (ok_exit, err) = sigterm(&mut r.daemon);
    assert!(ok_exit, "{err}");
}

/// After a bus fault: the backend re-initialises once frames flow and the
/// operator clears the fault. `reset-fault` is refused, naming the cause,
/// until the bus exchanges cleanly again; then the robot is in `mode`.
fn reset_until(c: &mut impl Call, mode: &str) {
    let t0 = Instant::now();
    loop {
        let reply = c.call(&Request::ResetFault).unwrap();
        if !reply.ok {
            let msg = reply
                .error
                .as_ref()
                .map(|e| e.message.as_str())
                .unwrap_or("");
            assert!(msg.contains("the drive bus is still failing"), "{reply:?}");
        }
        std::thread::sleep(Duration::from_millis(500));
        let s = status(c);
        if s["mode"] == mode && s["fault"].is_null() {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "did not recover: {s}"
        );
    }
}

/// A scenario file on flat ground whose simulator loses `cycles` frames
/// the first time leg 5 is loaded mid-step; behind the virtual bus the
/// lost frames are EtherCAT replies that never come back.
fn frame_loss_scenario(tag: &str, cycles: u32) -> PathBuf {
    let sc = std::env::temp_dir().join(format!("octopusd-ecat-{tag}-{}.toml", std::process::id()));
    std::fs::write(
        &sc,
        format!(
            "name = \"flat-frame-loss\"\nseed = 1\n[[faults]]\nkind = \"frame-loss\"\n\
             at_s = 0.0\nwhen = \"stance\"\nleg = 5\ncycles = {cycles}\n"
        ),
    )
    .unwrap();
    sc
}

/// Walks 4 steps on `scenario` until the walk ends or faults; the status.
fn walk_four(c: &mut impl Call) -> serde_json::Value {
    stand_up(c);
    ok(
        c,
        Request::Walk {
            steps: 4,
            stride_m: None,
            heading_deg: 0.0,
        },
    );
    wait_until(c, "walking", 10.0, |s| s["mode"] == "walking");
    wait_until(c, "walk ended", 240.0, |s| {
        s["mode"] == "standing" || s["mode"] == "halted" || !s["fault"].is_null()
    });
    status(c)
}

/// Walks 4 steps over EtherCAT while `cycles` frames are lost mid-step
/// (see [`frame_loss_scenario`]), hands the walk's end status to `then`,
/// and checks that the daemon stopped cleanly and the virtual bus withheld
/// exactly those replies (lost, not answered late). The daemon's stderr.
fn lost_frames_mid_walk(
    tag: &str,
    cycles: u32,
    then: impl FnOnce(&mut octopus_client::LeasedClient, &serde_json::Value),
) -> Option<String> {
    let sc = frame_loss_scenario(tag, cycles);
    let Some(mut r) = rig(tag, sc.to_str().unwrap()) else {
        let _ = std::fs::remove_file(&sc);
        return None;
    };
    let mut c = Client::connect(&r.socket).unwrap().acquire_lease().unwrap();
    let s = walk_four(&mut c);
    then(&mut c, &s);
    c.release().unwrap();
    let (ok_exit, err) = sigterm(&mut r.daemon);
    assert!(ok_exit, "{err}");
    let (_, bus_err) = sigterm(&mut r.bus);
    assert!(bus_err.contains(&format!(" {cycles} lost")), "{bus_err}");
    let _ = std::fs::remove_file(&sc);
    Some(err)
}

#[test]
fn five_frames_lost_over_ethercat_mid_walk_are_ridden_through() {
    lost_frames_mid_walk("l5", 5, |_, s| {
        assert!(s["fault"].is_null(), "{s}");
        assert_eq!(s["steps_done"], 4, "{s}");
    });
}

#[test]
fn twenty_five_frames_lost_over_ethercat_mid_walk_stop_safely_and_recover() {
    let err = lost_frames_mid_walk("l25", 25, |c, s| {
        // More than the controller's bad-cycle budget (10): a bus fault,
        // every drive quick stopped, the walk halted; the daemon keeps
        // serving.
        assert_eq!(s["fault"], "bus_fault", "{s}");
        assert!(!c.call(&Request::Stand).unwrap().ok);
        // The bus probes each cycle (20 cycles, all lost here), then
        // re-initialises; reset-fault recovers once it exchanges cleanly,
        // the walk stays halted, sit brings the robot home.
        reset_until(c, "halted");
        ok(c, Request::Sit);
        wait_until(c, "home", 120.0, |s| {
            assert!(s["fault"].is_null(), "{s}");
            s["mode"] == "home"
        });
    });
    if let Some(err) = err {
        assert!(err.contains("flight recorder"), "{err}");
    }
}

#[test]
fn a_drive_fault_mid_walk_over_ethercat_holds_and_recovers_by_reset() {
    // Leg 5 actuator 1 faults the first time the simulator behind the
    // emulated drives sees leg 5 loaded mid-step; the fault reaches the
    // daemon as the drive's CiA 402 status word over EtherCAT.
    let sc = std::env::temp_dir().join(format!("octopusd-ecat-df-{}.toml", std::process::id()));
    std::fs::write(
        &sc,
        "name = \"flat-drive-fault\"\nseed = 1\n[[faults]]\nkind = \"drive-fault\"\n\
         at_s = 0.0\nwhen = \"stance\"\nleg = 5\nactuator = 1\nerror_code = 0x7500\n",
    )
    .unwrap();
    let Some(mut r) = rig("f", sc.to_str().unwrap()) else {
        let _ = std::fs::remove_file(&sc);
        return;
    };
    let mut c = Client::connect(&r.socket).unwrap().acquire_lease().unwrap();
    stand_up(&mut c);
    ok(
        &mut c,
        Request::Walk {
            steps: 4,
            stride_m: None,
            heading_deg: 0.0,
        },
    );
    wait_until(&mut c, "drive fault", 120.0, |s| {
        s["fault"]
            .as_str()
            .is_some_and(|f| f.contains("drive_fault"))
    });
    let s = status(&mut c);
    assert_eq!(s["mode"], "fault", "{s}");
    assert!(s["fault"].as_str().unwrap().contains("12"), "{s}");
    // Motion is refused; the daemon keeps serving.
    assert!(!c.call(&Request::Stand).unwrap().ok);
    // The cause clears with the fault reset the enable sequence pulses over
    // the bus: reset-fault recovers, the walk stays halted, sit brings it home.
    ok(&mut c, Request::ResetFault);
    wait_until(&mut c, "re-enabled, halted", 30.0, |s| {
        s["fault"].is_null() && s["mode"] == "halted"
    });
    ok(&mut c, Request::Sit);
    wait_until(&mut c, "home", 120.0, |s| {
        assert!(s["fault"].is_null(), "{s}");
        s["mode"] == "home"
    });
    c.release().unwrap();
    let (ok_exit, err) = sigterm(&mut r.daemon);
    assert!(ok_exit && err.contains("flight recorder"), "{err}");
    let _ = std::fs::remove_file(&sc);
}
