//! The operator interface: a Unix socket (and optionally TCP on loopback)
//! speaking newline-delimited JSON, one reply per request. Runs on ordinary
//! threads; it reaches the real-time loop only through the bridge.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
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
use serde_json::json;

use crate::link::{ControlCommand, Refusal, Snapshot};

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

/// Binds TCP; only loopback addresses are allowed (remote access needs the
/// authentication of the safety issue, which this build does not offer).
pub fn bind_tcp(addr: SocketAddr) -> Result<TcpListener> {
    if !addr.ip().is_loopback() {
        bail!(
            "--tcp {addr}: only loopback addresses are allowed; binding another address needs \
             token authentication, which this build does not provide"
        );
    }
    TcpListener::bind(addr).with_context(|| format!("cannot bind TCP {addr}"))
}

/// Accepts Unix clients until shutdown, one thread per client.
pub fn serve_unix(listener: UnixListener, shared: Arc<Shared>) {
    listener.set_nonblocking(true).ok();
    while !shared.stopping.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false).ok();
                let shared = shared.clone();
                std::thread::spawn(move || {
                    if let Ok(w) = stream.try_clone() {
                        handle(stream, w, &shared);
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

/// Accepts TCP clients until shutdown, one thread per client.
pub fn serve_tcp(listener: TcpListener, shared: Arc<Shared>) {
    listener.set_nonblocking(true).ok();
    while !shared.stopping.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false).ok();
                let shared = shared.clone();
                std::thread::spawn(move || {
                    if let Ok(w) = TcpStream::try_clone(&stream) {
                        handle(stream, w, &shared);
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

fn handle(reader: impl Read, mut writer: impl Write, shared: &Shared) {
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
        let reply = match parse_request(text) {
            Err(e) => Reply::err("", e),
            Ok(Request::Subscribe { every_cycles }) => {
                let _ = writer.write_all(Reply::ok("subscribe", None).to_line().as_bytes());
                stream_state(&mut writer, shared, every_cycles);
                return;
            }
            Ok(req) => answer(&req, shared),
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
        Request::Status | Request::Stats | Request::Subscribe { .. } => return None,
    })
}

fn answer(req: &Request, shared: &Shared) -> Reply {
    let name = req.name();
    match req {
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
    let (tx, rx) = mpsc::channel();
    let sent = shared
        .commands
        .lock()
        .expect("command lock")
        .send((cmd, tx))
        .is_ok();
    if !sent {
        return Reply::err(
            name,
            ProtocolError::new(ErrorCode::Failed, "the control loop has stopped"),
        );
    }
    match rx.recv_timeout(Duration::from_secs(2)) {
        Ok(Ok(())) => Reply::ok(name, None),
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
        let e = bind_tcp("10.1.2.3:7878".parse().unwrap()).unwrap_err();
        assert!(e.to_string().contains("only loopback"), "{e}");
    }
}
