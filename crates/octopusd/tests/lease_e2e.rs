//! End to end: the operator lease, its deadman and token authentication on
//! the `octopusd` binary (simulated robot, `--fast`).
//!
//! Time: `--fast` runs robot time about 100× faster than the wall clock,
//! while lease timeouts are wall-clock (the server's monotonic clock). So the
//! tests wait for gait progress in robot time (`time_s`, `steps_done`) and for
//! lease events by polling the observable state with generous wall-clock
//! bounds; nothing asserts how fast anything happens. A walk of 1000 steps
//! stands in for "a walk still going" (one step is several seconds of robot
//! time; the whole walk would take far longer than any test).
//!
//! After a lost link: the gait stops standing, every leg in stance, no
//! motion, the lease's `links_lost` counter moved by one, and the controller
//! has latched the `link_lost` fault (its fault machine): motion is refused
//! until the next lease holder sends `reset-fault`.

use std::io::{BufRead, BufReader, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{ok, sigterm_ok, status, wait_for_socket};
use octopus_client::{Call, Client, ErrorCode, Reply, Request};
use octopus_ecat_emu::VethPair;

struct Daemon {
    child: Child,
    socket: PathBuf,
    dir: PathBuf,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn test_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("octopusd-lease-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn daemon_cmd(dir: &std::path::Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_octopusd"));
    cmd.args(["run", "--fast", "--rt-priority", "0", "--no-mlock"])
        .args(["--scenario", "flat"])
        .arg("--socket")
        .arg(dir.join("d.sock"))
        .arg("--log-dir")
        .arg(dir)
        .args(["--log-name", "run.mcap"])
        .args(extra)
        .stdin(Stdio::null());
    cmd
}

/// Starts the daemon with `extra` flags; waits for its Unix socket.
fn start(name: &str, extra: &[&str]) -> Daemon {
    let dir = test_dir(name);
    let child = daemon_cmd(&dir, extra)
        .stderr(Stdio::piped())
        .spawn()
        .expect("octopusd starts");
    let socket = dir.join("d.sock");
    wait_for_socket(&socket);
    Daemon { child, socket, dir }
}

/// SIGTERM, wait, and the daemon's stderr.
fn stop(d: &mut Daemon) -> String {
    sigterm_ok(&mut d.child)
}

fn refused(c: &mut impl Call, r: Request) -> (ErrorCode, Reply) {
    let name = r.name();
    let reply = c.call(&r).unwrap();
    assert!(!reply.ok, "{name} accepted: {reply:?}");
    (reply.error.as_ref().unwrap().code, reply)
}

/// Polls `status` until `done` (each poll first runs `between`, e.g. a
/// heartbeat), at most `max_robot_s` of robot time and 60 s of wall time.
/// Every 20 ms: two requests per poll stay well inside the daemon's rate
/// limit (200/s).
fn wait(
    c: &mut impl Call,
    what: &str,
    max_robot_s: f64,
    mut between: impl FnMut(&mut dyn FnMut(&Request) -> Reply),
    done: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t0 = status(c)["time_s"].as_f64().unwrap();
    let w0 = Instant::now();
    loop {
        between(&mut |r: &Request| c.call(r).unwrap());
        let s = status(c);
        if done(&s) {
            return s;
        }
        assert!(
            s["time_s"].as_f64().unwrap() - t0 < max_robot_s && w0.elapsed().as_secs() < 60,
            "{what}: not reached: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn nothing(_: &mut dyn FnMut(&Request) -> Reply) {}

fn heartbeat(call: &mut dyn FnMut(&Request) -> Reply) {
    let r = call(&Request::Heartbeat);
    assert!(r.ok, "heartbeat refused: {r:?}");
}

fn walk_long() -> Request {
    Request::Walk {
        steps: 1000,
        stride_m: None,
        heading_deg: 0.0,
    }
}

/// Enables and stands the robot on `c` (which holds the lease), sending a
/// heartbeat with every poll.
fn stand_up(c: &mut impl Call) {
    ok(c, Request::Enable);
    wait(c, "home", 10.0, heartbeat, |s| s["mode"] == "home");
    ok(c, Request::Stand);
    wait(c, "standing", 60.0, heartbeat, |s| s["mode"] == "standing");
}

/// Walks on `c` (heartbeating) until at least one step is done.
fn walk_a_step(c: &mut impl Call) -> serde_json::Value {
    ok(c, walk_long());
    wait(c, "one step", 60.0, heartbeat, |s| {
        s["steps_done"].as_u64().unwrap() >= 1 && s["mode"] == "walking"
    })
}

/// Waits (on an observer) for the robot to finish its step into full stance
/// with no motion left, and checks the walk did not simply run to its end.
///
/// After a lost link (`link_lost`) the controller has latched the
/// `link_lost` fault while standing; after a plain stop or a release the
/// robot must be `standing` with no fault.
fn wait_stopped(obs: &mut impl Call, what: &str, link_lost: bool) -> serde_json::Value {
    let s = wait(obs, what, 60.0, nothing, |s| {
        s["mode"] != "walking"
            && s["motion"].is_null()
            && s["legs"].as_array().unwrap().iter().all(|l| l == "stance")
    });
    assert!(
        s["steps_done"].as_u64().unwrap() < 1000,
        "{what}: the walk ran to its end: {s}"
    );
    assert_eq!(s["mode"], "standing", "{what}: {s}");
    if link_lost {
        assert!(
            s["fault"].as_str().is_some_and(|f| f.contains("link_lost")),
            "{what}: the link loss is not latched: {s}"
        );
    } else {
        assert!(s["fault"].is_null(), "{what}: {s}");
    }
    s
}

#[test]
fn a_second_client_is_read_only_but_may_always_stop() {
    let mut d = start("second", &[]);
    let mut a = Client::connect(&d.socket).unwrap().acquire_lease().unwrap();
    let mut b = Client::connect(&d.socket).unwrap();
    // B: motion and the lease itself are refused, naming A.
    for r in [
        Request::Lease,
        Request::Enable,
        Request::Heartbeat,
        Request::Release,
        Request::ResetFault,
        Request::Calibrate,
    ] {
        let (code, reply) = refused(&mut b, r);
        assert_eq!(code, ErrorCode::NotOwner);
        assert_eq!(reply.data.as_ref().unwrap()["holder"], a.client_id());
        let msg = &reply.error.unwrap().message;
        assert!(
            msg.contains(&format!("client {} (unix socket", a.client_id())),
            "{msg}"
        );
    }
    stand_up(&mut a);
    // Read-only requests work for B, and show who holds the lease.
    let s = status(&mut b);
    assert_eq!(s["lease"]["holder"], a.client_id());
    assert!(b.call(&Request::Stats).unwrap().ok);
    assert_eq!(refused(&mut b, walk_long()).0, ErrorCode::NotOwner);
    // A walks; B's stop is accepted: the step is finished, the robot stands.
    walk_a_step(&mut a);
    ok(&mut b, Request::Stop);
    let s = wait_stopped(&mut b, "stop from a non-holder", false);
    assert_eq!(s["lease"]["links_lost"], 0);
    assert_eq!(s["lease"]["holder"], a.client_id(), "A keeps the lease");
    // B's estop too.
    ok(&mut b, Request::Estop);
    wait(&mut b, "estop", 10.0, nothing, |s| s["mode"] == "estop");
    assert_eq!(refused(&mut b, Request::ResetFault).0, ErrorCode::NotOwner);
    ok(&mut a, Request::ResetFault);
    // A streaming connection cannot heartbeat: the holder may not subscribe.
    let (code, _) = refused(&mut a, Request::Subscribe { every_cycles: 100 });
    assert_eq!(code, ErrorCode::WrongState);
    // Once A releases, B may take the lease.
    let _a = a.release().unwrap();
    ok(&mut b, Request::Lease);
    assert_eq!(status(&mut b)["lease"]["links_lost"], 0);
    stop(&mut d);
}

#[test]
fn heartbeats_keep_the_lease_over_many_timeouts() {
    // Lease timeouts here are 0.5 s, not less: with the other tests'
    // daemons running flat out on a 2-core machine, a 0.2 s lease once
    // expired between two heartbeats (sent every timeout/4) in a full run.
    let mut d = start("heartbeat", &["--lease-timeout-s", "0.5"]);
    let mut a = Client::connect(&d.socket).unwrap().acquire_lease().unwrap();
    assert_eq!(a.timeout_s(), 0.5);
    // Ten timeouts without a request of our own: the helper thread beats.
    std::thread::sleep(Duration::from_secs(5));
    assert_eq!(a.lost(), None);
    let s = status(&mut a);
    assert_eq!(s["lease"]["holder"], a.client_id());
    assert_eq!(s["lease"]["links_lost"], 0);
    ok(&mut a, Request::Enable);
    a.release().unwrap();
    stop(&mut d);
}

#[test]
fn lease_expiry_mid_walk_finishes_the_step_and_stops() {
    let mut d = start("expiry", &["--lease-timeout-s", "0.5"]);
    // A plain client with manual heartbeats, so the test decides when they stop.
    let mut c = Client::connect(&d.socket).unwrap();
    let r = ok(&mut c, Request::Lease);
    assert_eq!(r.data.unwrap()["timeout_s"], 0.5);
    stand_up(&mut c);
    let walking = walk_a_step(&mut c);
    assert_eq!(walking["lease"]["links_lost"], 0);
    // Silence (status requests are no heartbeat): the lease expires, the
    // server sends LinkLost once, the gait finishes its step and stands.
    let s = wait(&mut c, "lease expiry", 1e9, nothing, |s| {
        s["lease"]["links_lost"] == 1
    });
    assert!(s["lease"]["holder"].is_null(), "{s}");
    wait_stopped(&mut c, "after the lease expired", true);
    // The connection is still open but holds nothing now.
    assert_eq!(refused(&mut c, walk_long()).0, ErrorCode::NoLease);
    assert_eq!(refused(&mut c, Request::Heartbeat).0, ErrorCode::NoLease);
    // Exactly one event.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(status(&mut c)["lease"]["links_lost"], 1);
    // Recovery: a new lease, then motion is still refused by the latch
    // until reset-fault, which the holder may send.
    let mut c = Client::connect(&d.socket).unwrap().acquire_lease().unwrap();
    assert_eq!(refused(&mut c, walk_long()).0, ErrorCode::WrongState);
    ok(&mut c, Request::ResetFault);
    wait(&mut c, "reset", 10.0, nothing, |s| s["fault"].is_null());
    ok(
        &mut c,
        Request::Walk {
            steps: 1,
            stride_m: None,
            heading_deg: 0.0,
        },
    );
    c.release().unwrap();
    let err = stop(&mut d);
    assert!(
        err.contains("operator link lost") && err.contains("sent no heartbeat within 0.5 s"),
        "{err}"
    );
}

#[test]
fn disconnect_mid_walk_finishes_the_step_and_stops() {
    let mut d = start("disconnect", &[]);
    let mut obs = Client::connect(&d.socket).unwrap();
    let mut a = Client::connect(&d.socket).unwrap().acquire_lease().unwrap();
    stand_up(&mut a);
    walk_a_step(&mut a);
    // The operator's tool dies: heartbeats stop and the connection closes.
    drop(a);
    let s = wait(&mut obs, "link lost", 1e9, nothing, |s| {
        s["lease"]["links_lost"] == 1
    });
    assert!(s["lease"]["holder"].is_null(), "{s}");
    wait_stopped(&mut obs, "after the holder disconnected", true);
    let err = stop(&mut d);
    assert!(err.contains("closed its connection"), "{err}");
}

#[test]
fn a_deliberate_release_is_no_link_loss() {
    let mut d = start("release", &["--lease-timeout-s", "0.5"]);
    let mut obs = Client::connect(&d.socket).unwrap();
    let mut a = Client::connect(&d.socket).unwrap().acquire_lease().unwrap();
    stand_up(&mut a);
    walk_a_step(&mut a);
    // Released mid-walk: the server stops the walk (plain stop) without a
    // link-lost event, and the connection may stay open and silent.
    let mut plain = a.release().unwrap();
    wait_stopped(&mut obs, "after release", false);
    std::thread::sleep(Duration::from_secs(1));
    let s = status(&mut plain);
    assert_eq!(s["lease"]["links_lost"], 0, "{s}");
    assert!(s["lease"]["holder"].is_null());
    // Closing a connection that released is no event either.
    drop(plain);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(status(&mut obs)["lease"]["links_lost"], 0);
    let err = stop(&mut d);
    assert!(!err.contains("operator link lost"), "{err}");
}

// ---- TCP and the pre-shared key ----

/// A non-loopback IPv4 address to bind: the machine's own, or else one on a
/// veth pair this test creates (root) and removes when dropped (dummy
/// interfaces need a kernel module CI machines may lack).
struct TestAddr {
    ip: IpAddr,
    _pair: Option<VethPair>,
}

fn test_addr(tag: &str, host: u8) -> Option<TestAddr> {
    if let Some(ip) = global_ip() {
        return Some(TestAddr { ip, _pair: None });
    }
    let pair = VethPair::create(&format!("ol{tag}")).ok()?;
    let added = Command::new("ip")
        .args([
            "addr",
            "add",
            &format!("198.51.100.{host}/32"),
            "dev",
            &pair.main,
        ])
        .status()
        .is_ok_and(|s| s.success());
    added.then(|| TestAddr {
        ip: IpAddr::from([198, 51, 100, host]),
        _pair: Some(pair),
    })
}

/// A non-loopback IPv4 address of this machine, if it has one.
fn global_ip() -> Option<IpAddr> {
    let out = Command::new("ip")
        .args(["-o", "-4", "addr", "show", "scope", "global"])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    text.split_whitespace()
        .skip_while(|w| *w != "inet")
        .nth(1)
        .and_then(|cidr| cidr.split('/').next())
        .and_then(|a| a.parse().ok())
        .filter(|a: &IpAddr| !a.is_loopback())
}

/// A free TCP port on `ip` (bound and released; a small race accepted).
fn free_addr(ip: IpAddr) -> SocketAddr {
    TcpListener::bind((ip, 0)).unwrap().local_addr().unwrap()
}

fn key_file(dir: &std::path::Path, key: &str, mode: u32) -> PathBuf {
    let f = dir.join("key");
    std::fs::write(&f, format!("{key}\n")).unwrap();
    std::fs::set_permissions(&f, std::fs::Permissions::from_mode(mode)).unwrap();
    f
}

fn refused_at_start(name: &str, extra: &[&str]) -> String {
    let dir = test_dir(name);
    let out = daemon_cmd(&dir, extra).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.status.success(), "octopusd started with {extra:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const KEY: &str = "a-pre-shared-key-of-more-than-16-bytes";

#[test]
fn non_loopback_tcp_needs_an_owner_only_key_file() {
    let Some(t) = test_addr("k", 7) else {
        eprintln!(
            "SKIP: no non-loopback IPv4 address to bind, and no veth pair to put one on (needs root)"
        );
        return;
    };
    let addr = free_addr(t.ip).to_string();
    let err = refused_at_start("nokey", &["--tcp", &addr]);
    assert!(
        err.contains("not a loopback address") && err.contains("--auth-token-file"),
        "{err}"
    );
    let dir = test_dir("keyfiles");
    let loose = key_file(&dir, KEY, 0o644);
    let err = refused_at_start(
        "loose",
        &["--tcp", &addr, "--auth-token-file", loose.to_str().unwrap()],
    );
    assert!(
        err.contains(loose.to_str().unwrap()) && err.contains("owner only") && !err.contains(KEY),
        "{err}"
    );
    let short = key_file(&dir, "too-short", 0o600);
    let err = refused_at_start(
        "short",
        &["--tcp", &addr, "--auth-token-file", short.to_str().unwrap()],
    );
    assert!(
        err.contains(short.to_str().unwrap())
            && err.contains("at least 16")
            && !err.contains("too-short"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// One raw request line and its reply; `None` when the daemon closed.
fn raw(s: &mut BufReader<TcpStream>, line: &str) -> Option<Reply> {
    if s.get_mut().write_all(line.as_bytes()).is_err() {
        return None;
    }
    let mut buf = String::new();
    match s.read_line(&mut buf) {
        Ok(0) | Err(_) => None,
        Ok(_) => Some(serde_json::from_str(buf.trim_end()).unwrap()),
    }
}

fn tcp(addr: SocketAddr) -> BufReader<TcpStream> {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    BufReader::new(s)
}

#[test]
fn non_loopback_tcp_refuses_the_unauthenticated_and_serves_the_key_holder() {
    let Some(t) = test_addr("a", 8) else {
        eprintln!(
            "SKIP: no non-loopback IPv4 address to bind, and no veth pair to put one on (needs root)"
        );
        return;
    };
    let addr = free_addr(t.ip);
    let dir = test_dir("keyed");
    let key = key_file(&dir, KEY, 0o600);
    let mut d = start(
        "tcp",
        &[
            "--tcp",
            &addr.to_string(),
            "--auth-token-file",
            key.to_str().unwrap(),
        ],
    );
    // The Unix socket stays key-free.
    let mut local = Client::connect(&d.socket).unwrap();
    assert!(local.call(&Request::Status).unwrap().ok);
    // Unauthenticated: every request refused (also stop and status), cut
    // after three.
    {
        let mut s = tcp(addr);
        for (i, line) in [
            "{\"cmd\":\"status\"}\n",
            "{\"cmd\":\"stop\"}\n",
            "garbage\n",
        ]
        .iter()
        .enumerate()
        {
            let r = raw(&mut s, line).expect("a refusal before the cut");
            assert!(!r.ok);
            let e = r.error.unwrap();
            assert_eq!(e.code, ErrorCode::Unauthorized, "{}", e.message);
            assert_eq!(e.message.contains("closing"), i == 2, "{}", e.message);
        }
        assert!(raw(&mut s, "{\"cmd\":\"status\"}\n").is_none(), "cut off");
    }
    // A wrong key: refused and cut at once.
    {
        let mut s = tcp(addr);
        let r = raw(
            &mut s,
            "{\"cmd\":\"auth\",\"token\":\"a-pre-shared-key-of-more-than-16-bytez\"}\n",
        )
        .unwrap();
        assert!(!r.ok);
        assert_eq!(r.error.unwrap().code, ErrorCode::Unauthorized);
        assert!(raw(&mut s, "{\"cmd\":\"status\"}\n").is_none(), "cut off");
    }
    // The right key: a full operator (lease, motion), through the client.
    let mut c = Client::connect_tcp(addr).unwrap();
    c.authenticate(KEY).unwrap();
    assert!(status(&mut c)["cycle"].is_u64());
    let mut c = c.acquire_lease().unwrap();
    let holder = status(&mut local)["lease"].clone();
    assert_eq!(holder["holder"], c.client_id());
    assert!(
        holder["holder_peer"].as_str().unwrap().starts_with("tcp "),
        "{holder}"
    );
    ok(&mut c, Request::Enable);
    wait(&mut c, "home", 10.0, nothing, |s| s["mode"] == "home");
    c.release().unwrap();
    let err = stop(&mut d);
    assert!(err.contains("wrong authentication token"), "{err}");
    assert!(!err.contains(KEY), "the key is never logged: {err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn loopback_tcp_needs_no_key() {
    let addr = free_addr("127.0.0.1".parse().unwrap());
    let mut d = start("loopback", &["--tcp", &addr.to_string()]);
    let mut c = Client::connect_tcp(addr).unwrap();
    assert!(status(&mut c)["cycle"].is_u64());
    let mut c = c.acquire_lease().unwrap();
    ok(&mut c, Request::Enable);
    c.release().unwrap();
    stop(&mut d);
}
