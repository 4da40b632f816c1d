//! The operator interface: a Unix socket (and optionally TCP) speaking
//! newline-delimited JSON, one reply per request. Runs on ordinary threads;
//! it reaches the real-time loop only through the bridge.
//!
//! Every connection gets a client id; motion commands need the operator
//! lease ([`crate::operator`]). A TCP listener on a non-loopback address
//! needs the pre-shared key: each of its connections must send `auth` first.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use octopus_client::{ErrorCode, MAX_REQUEST_BYTES, ProtocolError, Reply, Request, parse_request};
use octopus_rt::CycleStats;
use octopus_safety::{AuthToken, ClientId};
use serde_json::json;

use crate::link::{ControlCommand, Refusal, Snapshot};
use crate::operator::Authority;

/// A command on its way to the loop, with where to send the answer.
pub type Pending = (ControlCommand, Sender<Result<(), Refusal>>);

/// State the server threads share (never touched by the real-time loop).
pub struct Shared {
    /// The latest snapshot the loop published.
    pub latest: Mutex<Snapshot>,
    /// Loop statistics (atomics written by the loop).
    pub stats: Arc<CycleStats>,
    /// Telemetry records dropped (atomic written by the producer).
    pub dropped: Arc<std::sync::atomic::AtomicU64>,
    /// Commands for the bridge.
    pub commands: Mutex<Sender<Pending>>,
    /// Set when the daemon shuts down.
    pub stopping: AtomicBool,
    /// Where a new calibration is saved, with the config id and robot name it belongs to.
    pub calibration_file: Option<(PathBuf, String, String)>,
    /// The operator lease and its deadman.
    pub authority: Authority,
    /// The live view of the telemetry (the web console's).
    pub live: Arc<crate::live::Live>,
}

/// One client connection as the server sees it.
pub struct Conn {
    /// The client id (what lease refusals name).
    pub id: ClientId,
    /// How it reached us (`unix socket, pid P uid U` or `tcp ADDR`).
    pub peer: String,
    /// The key it must present first, on a non-loopback TCP listener.
    pub token: Option<Arc<AuthToken>>,
}

/// Why the authentication key file was refused (the key itself is never
/// part of a message).
#[derive(Debug, thiserror::Error)]
pub enum TokenFileError {
    /// Unreadable, group/other-accessible, not a file or not text.
    #[error("--auth-token-file: {0}")]
    File(#[from] octopus_client::SecretFileError),
    /// Too short.
    #[error("--auth-token-file {path}: {source}")]
    Token {
        /// The file.
        path: PathBuf,
        /// The rule broken.
        source: octopus_safety::TokenError,
    },
}

/// Loads the pre-shared key: the file must be accessible by its owner only
/// and hold at least `AuthToken::MIN_BYTES` bytes (surrounding whitespace
/// removed).
pub fn load_token(path: &Path) -> Result<AuthToken, TokenFileError> {
    let key = octopus_client::read_secret_file(path)?;
    AuthToken::new(key.expose()).map_err(|source| TokenFileError::Token {
        path: path.to_path_buf(),
        source,
    })
}

/// Binds the Unix socket at `path` (mode 0660), refusing to steal it from a
/// running daemon and removing a stale one.
pub fn bind_unix(path: &Path) -> Result<UnixListener> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create socket directory {}", dir.display()))?;
    }
    if path.exists() {
        if UnixStream::connect(path).is_ok() {
            bail!(
                "{} is in use: another octopusd is running (stop it first)",
                path.display()
            );
        }
        std::fs::remove_file(path)
            .with_context(|| format!("cannot remove stale socket {}", path.display()))?;
    }
    let l = UnixListener::bind(path).with_context(|| format!("cannot bind {}", path.display()))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
        .with_context(|| format!("cannot set mode 0660 on {}", path.display()))?;
    Ok(l)
}

/// Binds TCP. A loopback address needs no key; any other address
/// (including the unspecified `0.0.0.0`/`::`) is refused unless a key is
/// configured (`--auth-token-file`), which its connections must then send
/// first.
pub fn bind_tcp(addr: SocketAddr, token: Option<&AuthToken>) -> Result<TcpListener> {
    if !addr.ip().is_loopback() && token.is_none() {
        bail!(
            "--tcp {addr} is not a loopback address: remote access needs a pre-shared key \
             (--auth-token-file PATH: at least {} bytes, in a file only its owner may access)",
            AuthToken::MIN_BYTES
        );
    }
    TcpListener::bind(addr).with_context(|| format!("cannot bind TCP {addr}"))
}

/// The Unix peer's process and user (SO_PEERCRED), to name a lease holder.
fn unix_peer(s: &UnixStream) -> String {
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: `cred` and `len` are valid for writes of the sizes passed; the
    // descriptor belongs to `s`, which outlives the call.
    let r = unsafe {
        libc::getsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&mut cred as *mut libc::ucred).cast(),
            &mut len,
        )
    };
    if r == 0 {
        format!("unix socket, pid {} uid {}", cred.pid, cred.uid)
    } else {
        "unix socket".to_string()
    }
}

/// Accepts Unix clients until shutdown, one thread per client.
pub fn serve_unix(listener: UnixListener, shared: Arc<Shared>) {
    listener.set_nonblocking(true).ok();
    while !shared.stopping.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false).ok();
                let shared = shared.clone();
                let conn = Conn {
                    id: shared.authority.new_client(),
                    peer: unix_peer(&stream),
                    token: None,
                };
                std::thread::spawn(move || {
                    if let Ok(w) = stream.try_clone() {
                        handle(stream, w, &shared, &conn);
                    }
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Accepts TCP clients until shutdown, one thread per client. With a
/// `token`, every connection must authenticate before anything else.
pub fn serve_tcp(listener: TcpListener, shared: Arc<Shared>, token: Option<Arc<AuthToken>>) {
    listener.set_nonblocking(true).ok();
    while !shared.stopping.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                stream.set_nonblocking(false).ok();
                stream.set_nodelay(true).ok();
                let shared = shared.clone();
                let conn = Conn {
                    id: shared.authority.new_client(),
                    peer: format!("tcp {peer}"),
                    token: token.clone(),
                };
                std::thread::spawn(move || {
                    if let Ok(w) = TcpStream::try_clone(&stream) {
                        handle(stream, w, &shared, &conn);
                    }
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Reads one line of at most `MAX_REQUEST_BYTES`; an over-long line is
/// consumed to its end and reported as `Err(len)`.
fn read_bounded_line(
    r: &mut impl BufRead,
    buf: &mut Vec<u8>,
) -> std::io::Result<Option<Result<(), usize>>> {
    buf.clear();
    let mut total = 0usize;
    loop {
        let chunk = r.fill_buf()?;
        if chunk.is_empty() {
            return Ok(if total == 0 { None } else { Some(Ok(())) });
        }
        let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (chunk.len(), false),
        };
        total += take;
        if total <= MAX_REQUEST_BYTES + 1 {
            buf.extend_from_slice(&chunk[..take]);
        }
        r.consume(take);
        if done {
            return Ok(Some(if total > MAX_REQUEST_BYTES + 1 {
                Err(total)
            } else {
                Ok(())
            }));
        }
    }
}

/// Requests a client may send in a burst before the rate limit applies.
pub const RATE_BURST: u32 = 100;
/// Sustained requests per second allowed per connection.
pub const RATE_PER_S: f64 = 200.0;
/// Requests an unauthenticated connection may send (each refused) before it
/// is closed. A wrong key closes it at once.
pub const MAX_UNAUTHENTICATED: u32 = 3;

/// Tells the lease when a connection ends, however its handler returns.
struct Hangup<'a> {
    shared: &'a Shared,
    id: ClientId,
}

impl Drop for Hangup<'_> {
    fn drop(&mut self) {
        self.shared
            .authority
            .disconnected(self.id, &self.shared.commands);
    }
}

fn handle(reader: impl Read, mut writer: impl Write, shared: &Shared, conn: &Conn) {
    let _hangup = Hangup {
        shared,
        id: conn.id,
    };
    let mut authenticated = conn.token.is_none();
    let mut unauthenticated = 0u32;
    let mut reader = BufReader::new(reader);
    let mut buf = Vec::with_capacity(512);
    let started = std::time::Instant::now();
    let mut limiter = octopus_safety::RateLimiter::new(RATE_BURST, RATE_PER_S);
    loop {
        let line = match read_bounded_line(&mut reader, &mut buf) {
            Ok(None) | Err(_) => return,
            Ok(Some(Err(len))) => {
                // An oversized request is refused and the client cut off: it
                // is either broken or hostile, and must not hold a thread.
                let e = ProtocolError::new(
                    ErrorCode::Malformed,
                    format!(
                        "request line of {len} bytes exceeds the {MAX_REQUEST_BYTES}-byte limit; closing the connection"
                    ),
                );
                let _ = writer.write_all(Reply::err("", e).to_line().as_bytes());
                return;
            }
            Ok(Some(Ok(()))) => buf.clone(),
        };
        if !limiter.try_take(started.elapsed().as_secs_f64()) {
            let e = ProtocolError::new(
                ErrorCode::Failed,
                format!(
                    "more than {RATE_PER_S} requests per second (burst {RATE_BURST}); closing the connection"
                ),
            );
            let _ = writer.write_all(Reply::err("", e).to_line().as_bytes());
            return;
        }
        let text = match std::str::from_utf8(&line) {
            Ok(t) => t.trim_end_matches(['\n', '\r']),
            Err(_) => {
                let e = ProtocolError::new(ErrorCode::Malformed, "request is not UTF-8");
                if writer
                    .write_all(Reply::err("", e).to_line().as_bytes())
                    .is_err()
                {
                    return;
                }
                continue;
            }
        };
        if text.trim().is_empty() {
            continue;
        }
        let parsed = parse_request(text);
        if !authenticated {
            match &parsed {
                Ok(Request::Auth { token }) => {
                    let key = conn.token.as_ref().expect("a key on this listener");
                    if key.verify(token.expose()) {
                        authenticated = true;
                        let r = Reply::ok("auth", Some(json!({"client": conn.id})));
                        if writer.write_all(r.to_line().as_bytes()).is_err() {
                            return;
                        }
                        continue;
                    }
                    // A wrong key: refuse and close, after a pause that makes
                    // guessing slow (this connection's own thread only).
                    eprintln!(
                        "octopusd: {}: wrong authentication token; connection closed",
                        conn.peer
                    );
                    std::thread::sleep(Duration::from_millis(200));
                    let e = ProtocolError::new(
                        ErrorCode::Unauthorized,
                        "wrong authentication token; closing the connection",
                    );
                    let _ = writer.write_all(Reply::err("auth", e).to_line().as_bytes());
                    return;
                }
                other => {
                    unauthenticated += 1;
                    let name = other.as_ref().map(|r| r.name()).unwrap_or("");
                    let last = unauthenticated >= MAX_UNAUTHENTICATED;
                    let e = ProtocolError::new(
                        ErrorCode::Unauthorized,
                        format!(
                            "this listener requires authentication first: \
                             {{\"cmd\":\"auth\",\"token\":\"...\"}} (request {unauthenticated} \
                             of {MAX_UNAUTHENTICATED} allowed before it){}",
                            if last { "; closing the connection" } else { "" }
                        ),
                    );
                    if writer
                        .write_all(Reply::err(name, e).to_line().as_bytes())
                        .is_err()
                        || last
                    {
                        return;
                    }
                    continue;
                }
            }
        }
        let reply = match parsed {
            Err(e) => Reply::err("", e),
            Ok(Request::Subscribe { .. }) if shared.authority.holds(conn.id) => Reply::err(
                "subscribe",
                ProtocolError::new(
                    ErrorCode::WrongState,
                    "subscribe refused: this connection holds the motion lease, and a streaming \
                     connection cannot heartbeat; subscribe on another connection",
                ),
            ),
            Ok(Request::Subscribe { every_cycles }) => {
                let _ = writer.write_all(Reply::ok("subscribe", None).to_line().as_bytes());
                stream_state(&mut writer, shared, every_cycles);
                return;
            }
            Ok(req) => answer(&req, shared, conn),
        };
        if writer.write_all(reply.to_line().as_bytes()).is_err() {
            return;
        }
    }
}

/// Sends the live state every `every` cycles until the client goes away.
fn stream_state(w: &mut impl Write, shared: &Shared, every: u32) {
    let mut last = 0u64;
    loop {
        let snap = *shared.latest.lock().expect("snapshot lock");
        if snap.cycle >= last + every as u64 || last == 0 {
            last = snap.cycle.max(1);
            let line = Reply::ok("state", Some(snapshot_json(&snap, shared))).to_line();
            if w.write_all(line.as_bytes()).is_err() {
                return;
            }
        }
        if snap.finished || shared.stopping.load(Ordering::Relaxed) {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The JSON form of a snapshot (what `status` and `subscribe` return).
pub fn snapshot_json(s: &Snapshot, shared: &Shared) -> serde_json::Value {
    let status = octopus_client::Status {
        mode: s.mode.to_string(),
        cycle: s.cycle,
        time_s: s.time_s,
        legs: s.legs.iter().map(|l| l.to_string()).collect(),
        fault: s.fault.map(|f| match s.fault_where {
            Some(w) => format!("{f} (axis/leg index {w})"),
            None => f.to_string(),
        }),
        motion: s.motion.map(str::to_string),
        steps_done: s.steps_done,
        telemetry_dropped: shared.dropped.load(Ordering::Relaxed),
        body_position_m: s.body_position_m,
    };
    let mut v = serde_json::to_value(status).expect("status serializes");
    v["force_y_n"] = json!(s.force_y_n);
    v["lease"] = shared.authority.status_json();
    v["gait_halt"] = json!(s.gait_halt.map(|h| h.to_string()));
    v["calibration"] = json!(match s.calibration {
        crate::link::CalibrationInfo::None => "none".to_string(),
        crate::link::CalibrationInfo::Capturing { captured, target } => {
            format!("capturing {captured}/{target} cycles")
        }
        crate::link::CalibrationInfo::Applied { cycles, .. } =>
            format!("applied ({cycles} cycles)"),
        crate::link::CalibrationInfo::Failed =>
            "failed: the robot moved during capture".to_string(),
    });
    v
}

fn to_command(req: &Request) -> Option<ControlCommand> {
    Some(match *req {
        Request::Enable => ControlCommand::Enable,
        Request::Disable => ControlCommand::Disable,
        Request::Home => ControlCommand::Home,
        Request::Stand => ControlCommand::Stand,
        Request::Sit => ControlCommand::Sit,
        Request::Walk {
            steps,
            stride_m,
            heading_deg,
        } => ControlCommand::Walk {
            steps,
            stride_m,
            heading_rad: heading_deg.to_radians(),
        },
        Request::Turn { angle_deg } => ControlCommand::Turn {
            angle_rad: angle_deg.to_radians(),
        },
        Request::Stop => ControlCommand::Stop,
        Request::Estop => ControlCommand::Estop,
        Request::ResetFault => ControlCommand::ResetFault,
        Request::Calibrate => ControlCommand::Calibrate,
        Request::Status
        | Request::Stats
        | Request::Subscribe { .. }
        | Request::Lease
        | Request::Heartbeat
        | Request::Release
        | Request::Auth { .. } => return None,
    })
}

/// A refusal with optional data (the lease holder).
fn refused(name: &str, e: crate::operator::LeaseRefusal) -> Reply {
    let mut r = Reply::err(name, e.error);
    r.data = e.data;
    r
}

/// Answers one parsed request on behalf of `conn`: the one dispatch every
/// operator listener uses (socket, TCP and the web console), applying the
/// lease, then the loop's own refusals.
pub fn answer(req: &Request, shared: &Shared, conn: &Conn) -> Reply {
    let name = req.name();
    let auth = &shared.authority;
    match req {
        Request::Lease => {
            return match auth.acquire(conn.id, &conn.peer, &shared.commands) {
                Ok(data) => Reply::ok(name, Some(data)),
                Err(e) => refused(name, e),
            };
        }
        Request::Heartbeat => {
            return match auth.heartbeat(conn.id, &shared.commands) {
                Ok(()) => Reply::ok(name, None),
                Err(e) => refused(name, e),
            };
        }
        Request::Release => {
            return match auth.release(conn.id, &shared.commands) {
                Ok(()) => Reply::ok(name, None),
                Err(e) => refused(name, e),
            };
        }
        // Already authenticated, or a listener without a key.
        Request::Auth { .. } => {
            return Reply::ok(
                name,
                Some(json!({"client": conn.id, "required": conn.token.is_some()})),
            );
        }
        Request::Status => {
            let snap = *shared.latest.lock().expect("snapshot lock");
            return Reply::ok(name, Some(snapshot_json(&snap, shared)));
        }
        Request::Stats => {
            let s = shared.stats.snapshot();
            return Reply::ok(
                name,
                Some(json!({
                    "cycles": s.cycles,
                    "overruns": s.overruns,
                    "wake_latency_us": {
                        "mean": s.latency_mean_ns as f64 / 1e3,
                        "max": s.latency_max_ns as f64 / 1e3,
                        "p50_below": s.latency_quantile_us(0.5),
                        "p99_below": s.latency_quantile_us(0.99),
                        "histogram_upper_bounds_us": octopus_rt::LATENCY_BUCKETS_US.map(|b| if b == u64::MAX { -1i64 } else { b as i64 }),
                        "histogram_counts": s.buckets,
                    },
                    "compute_us": {"mean": s.compute_mean_ns as f64 / 1e3, "max": s.compute_max_ns as f64 / 1e3},
                    "telemetry_dropped": shared.dropped.load(Ordering::Relaxed),
                })),
            );
        }
        _ => {}
    }
    let Some(cmd) = to_command(req) else {
        return Reply::err(
            name,
            ProtocolError::new(ErrorCode::Failed, "not a loop command"),
        );
    };
    let rx = if req.needs_lease() {
        match auth.authorize_and_send(conn.id, name, cmd, &shared.commands) {
            Ok(rx) => rx,
            Err(e) => return refused(name, e),
        }
    } else {
        // stop and estop: from any connection, never waiting for authority.
        let (tx, rx) = mpsc::channel();
        let sent = shared
            .commands
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .send((cmd, tx))
            .is_ok();
        sent.then_some(rx)
    };
    let Some(rx) = rx else {
        return Reply::err(
            name,
            ProtocolError::new(ErrorCode::Failed, "the control loop has stopped"),
        );
    };
    match rx.recv_timeout(Duration::from_secs(2)) {
        Ok(Ok(())) => {
            note_motion(req, shared);
            Reply::ok(name, None)
        }
        Ok(Err(r)) => Reply::err(
            name,
            ProtocolError::new(
                ErrorCode::WrongState,
                format!("{name} refused in mode {}: {}", r.mode, r.reason),
            ),
        ),
        Err(_) => Reply::err(
            name,
            ProtocolError::new(
                ErrorCode::Failed,
                "the control loop did not answer within 2 s",
            ),
        ),
    }
}

/// Notes an accepted walk or turn for the live view (steps asked, where
/// it started).
fn note_motion(req: &Request, shared: &Shared) {
    let start_m = shared
        .latest
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .body_position_m;
    let ask = match *req {
        Request::Walk {
            steps,
            stride_m,
            heading_deg,
        } => crate::live::MotionAsk {
            what: "walk",
            steps: Some(steps),
            stride_m,
            angle_deg: heading_deg,
            start_m,
        },
        Request::Turn { angle_deg } => crate::live::MotionAsk {
            what: "turn",
            steps: None,
            stride_m: None,
            angle_deg,
            start_m,
        },
        _ => return,
    };
    shared.live.asked(ask);
}

/// Default path of the Unix socket, or a per-user one when `/run/octopus`
/// cannot be used (development without root).
pub fn default_socket() -> PathBuf {
    let run = Path::new("/run/octopus");
    if std::fs::create_dir_all(run).is_ok() {
        run.join("octopusd.sock")
    } else {
        std::env::temp_dir().join("octopus").join("octopusd.sock")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_reader_splits_lines_and_flags_huge_ones() {
        let huge = "x".repeat(MAX_REQUEST_BYTES * 3);
        let input = format!("{{\"cmd\":\"status\"}}\n{huge}\n{{\"cmd\":\"stop\"}}\n");
        let mut r = BufReader::with_capacity(64, input.as_bytes());
        let mut buf = Vec::new();
        assert_eq!(read_bounded_line(&mut r, &mut buf).unwrap(), Some(Ok(())));
        assert_eq!(buf, b"{\"cmd\":\"status\"}\n");
        assert_eq!(
            read_bounded_line(&mut r, &mut buf).unwrap(),
            Some(Err(MAX_REQUEST_BYTES * 3 + 1))
        );
        assert!(
            buf.len() <= MAX_REQUEST_BYTES + 1,
            "the huge line is not kept"
        );
        assert_eq!(read_bounded_line(&mut r, &mut buf).unwrap(), Some(Ok(())));
        assert_eq!(buf, b"{\"cmd\":\"stop\"}\n");
        assert_eq!(read_bounded_line(&mut r, &mut buf).unwrap(), None);
    }

    #[test]
    fn remote_tcp_is_refused_without_authentication() {
        for a in ["10.1.2.3:7878", "0.0.0.0:7878", "[::]:7878"] {
            let e = bind_tcp(a.parse().unwrap(), None).unwrap_err();
            assert!(
                e.to_string().contains("not a loopback address")
                    && e.to_string().contains("--auth-token-file"),
                "{e}"
            );
        }
    }

    #[test]
    fn token_files_are_checked_and_never_quoted() {
        let dir = std::env::temp_dir().join(format!("octopusd-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("key");
        std::fs::write(&f, "short-key\n").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        let e = load_token(&f).unwrap_err().to_string();
        assert!(
            e.contains(f.to_str().unwrap())
                && e.contains("at least 16")
                && !e.contains("short-key"),
            "{e}"
        );
        std::fs::write(&f, "a-long-enough-pre-shared-key\n").unwrap();
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o640)).unwrap();
        let e = load_token(&f).unwrap_err().to_string();
        assert!(
            e.contains("owner only") && e.contains("--auth-token-file"),
            "{e}"
        );
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o400)).unwrap();
        assert!(
            load_token(&f)
                .unwrap()
                .verify("a-long-enough-pre-shared-key")
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
