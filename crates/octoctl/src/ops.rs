//! `octoctl` commands that talk to the daemon.
//!
//! Commands that move the robot or change what it may do (see
//! `Request::needs_lease`) take the operator lease first, heartbeat while
//! they run and release it at the end. `stand`, `sit`, `home`, `walk` and
//! `turn` keep the connection until the motion is done, `enable` until the
//! drives are enabled and settled (mode home or standing), `disable` until
//! they are off; Ctrl-C sends `stop` and releases. `stop` and `estop` never
//! need the lease.

use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use octopus_client::{Client, LeasedClient, Reply, Request};

/// Where the daemon listens.
#[derive(Debug, Clone)]
pub enum Target {
    /// Its Unix socket.
    Unix(PathBuf),
    /// A TCP address.
    Tcp(SocketAddr),
}

/// Commands sent to `octopusd`.
#[derive(Debug, Subcommand)]
pub enum Op {
    /// Show the daemon's state.
    Status,
    /// Show loop statistics (latency histogram, compute time, overruns).
    Stats,
    /// Enable the drives.
    Enable,
    /// Disable the drives (robot at rest).
    Disable,
    /// Move the legs to home (minimum strokes).
    Home,
    /// Stand up from home.
    Stand,
    /// Sit down to home.
    Sit,
    /// Walk N tripod steps.
    Walk {
        /// Number of steps.
        steps: u32,
        /// Stride per step (m).
        #[arg(long)]
        stride: Option<f64>,
        /// Heading (degrees, 0 forward, 90 left, -90 right).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        heading: f64,
    },
    /// Turn in place (degrees, positive = left).
    Turn {
        /// Angle (degrees).
        #[arg(allow_negative_numbers = true)]
        angle: f64,
    },
    /// Finish the current step and stand.
    Stop,
    /// Emergency stop: quick stop of every drive.
    Estop,
    /// Clear a fault whose cause is gone.
    ResetFault,
    /// Capture the force estimator's bias (robot at rest).
    Calibrate,
    /// Live view of the daemon's state (Ctrl-C to end).
    Watch {
        /// Cycles between updates.
        #[arg(long, default_value_t = 100)]
        every: u32,
    },
}

impl Op {
    fn request(&self) -> Request {
        match *self {
            Op::Status => Request::Status,
            Op::Stats => Request::Stats,
            Op::Enable => Request::Enable,
            Op::Disable => Request::Disable,
            Op::Home => Request::Home,
            Op::Stand => Request::Stand,
            Op::Sit => Request::Sit,
            Op::Walk {
                steps,
                stride,
                heading,
            } => Request::Walk {
                steps,
                stride_m: stride,
                heading_deg: heading,
            },
            Op::Turn { angle } => Request::Turn { angle_deg: angle },
            Op::Stop => Request::Stop,
            Op::Estop => Request::Estop,
            Op::ResetFault => Request::ResetFault,
            Op::Calibrate => Request::Calibrate,
            Op::Watch { every } => Request::Subscribe {
                every_cycles: every,
            },
        }
    }
}

/// The socket to use: `--socket`, `$OCTOPUS_SOCKET`, or the default.
pub fn socket_path(arg: Option<&Path>) -> PathBuf {
    if let Some(p) = arg {
        return p.to_path_buf();
    }
    if let Ok(p) = std::env::var("OCTOPUS_SOCKET") {
        return PathBuf::from(p);
    }
    let run = PathBuf::from(octopus_client::DEFAULT_SOCKET);
    if run.exists() {
        run
    } else {
        std::env::temp_dir().join("octopus").join("octopusd.sock")
    }
}

/// Connects (and authenticates with the key of `token_file`, if given).
fn connect(target: &Target, token_file: Option<&Path>) -> Result<Client> {
    let mut c = match target {
        Target::Unix(p) => Client::connect(p)?,
        Target::Tcp(a) => Client::connect_tcp(*a)?,
    };
    if let Some(f) = token_file {
        let key = octopus_client::read_secret_file(f)?;
        c.authenticate(key.expose())
            .with_context(|| format!("authentication with the key of {}", f.display()))?;
    }
    Ok(c)
}

/// Whether the tool waits for the command to take effect.
fn waits_for_motion(op: &Op) -> bool {
    matches!(
        op,
        Op::Stand
            | Op::Sit
            | Op::Home
            | Op::Walk { .. }
            | Op::Turn { .. }
            | Op::Enable
            | Op::Disable
    )
}

/// Whether the daemon's `status` still shows `op` in progress: a motion,
/// or the drives on their way on (enable) or off (disable).
fn in_progress(op: &Op, s: &serde_json::Value) -> bool {
    let mode = s["mode"].as_str().unwrap_or("?");
    match op {
        Op::Enable => matches!(mode, "disabled" | "enabling" | "settling"),
        Op::Disable => mode != "disabled",
        _ => !s["motion"].is_null(),
    }
}

/// Sends the command and prints the answer.
pub fn run(
    op: &Op,
    target: &Target,
    token_file: Option<&Path>,
    json: bool,
    out: &mut impl Write,
) -> Result<()> {
    let req = op.request();
    if req.needs_lease() {
        return run_leased(op, &req, connect(target, token_file)?, json, out);
    }
    let mut client = connect(target, token_file)?;
    let reply = client.call(&req)?;
    print_reply(&reply, json, out)?;
    if !reply.ok {
        bail!("{} refused", req.name());
    }
    if let Op::Watch { .. } = op {
        loop {
            let r = client.next_reply()?;
            print_reply(&r, json, out)?;
            out.flush()?;
        }
    }
    Ok(())
}

/// Takes the lease, sends `req`, waits for a motion to end (Ctrl-C: `stop`),
/// releases.
fn run_leased(
    op: &Op,
    req: &Request,
    client: Client,
    json: bool,
    out: &mut impl Write,
) -> Result<()> {
    let interrupted = Arc::new(AtomicBool::new(false));
    if waits_for_motion(op) {
        signal_hook::flag::register(signal_hook::consts::SIGINT, interrupted.clone())?;
    }
    let mut c = client.acquire_lease()?;
    let reply = c.call(req)?;
    print_reply(&reply, json, out)?;
    if !reply.ok {
        c.release()?;
        bail!("{} refused", req.name());
    }
    let waited = if waits_for_motion(op) {
        wait_for_motion(&mut c, op, req.name(), &interrupted, json, out)
    } else {
        Ok(())
    };
    if let Some(why) = c.lost() {
        bail!("the operator lease was lost ({why}); the robot finishes its step and stops");
    }
    c.release()?;
    waited
}

/// Polls `status` until `op` has taken effect (see [`in_progress`]); on
/// Ctrl-C sends `stop` and returns an error. Heartbeats run on the lease's
/// own thread meanwhile.
fn wait_for_motion(
    c: &mut LeasedClient,
    op: &Op,
    name: &str,
    interrupted: &AtomicBool,
    json: bool,
    out: &mut impl Write,
) -> Result<()> {
    let status = |c: &mut LeasedClient| -> Result<serde_json::Value> {
        let r = c.call(&Request::Status)?;
        Ok(r.data.unwrap_or_default())
    };
    let first = status(c)?;
    let c0 = first["cycle"].as_u64().unwrap_or(0);
    let mut seen_motion = false;
    let mut last_print = Instant::now();
    loop {
        if interrupted.load(Ordering::Relaxed) {
            let r = c.call(&Request::Stop)?;
            print_reply(&r, json, out)?;
            bail!("{name} interrupted: stop sent (the robot finishes its step and stands)");
        }
        if let Some(why) = c.lost() {
            bail!("{name}: the operator lease was lost: {why}");
        }
        let s = status(c)?;
        let moving = in_progress(op, &s);
        seen_motion |= moving;
        let mode = s["mode"].as_str().unwrap_or("?");
        // The command is in effect once a snapshot shows it in progress, or
        // well after it was accepted (500 cycles, 0.5 s of robot time).
        let settled = seen_motion || s["cycle"].as_u64().unwrap_or(0) > c0 + 500;
        // Disabling is also how a fault or an e-stop is left: the fault
        // stays latched (until reset-fault) while the drives switch off.
        let failed = !matches!(op, Op::Disable)
            && (!s["fault"].is_null() || matches!(mode, "fault" | "estop" | "halted"));
        if failed {
            print_reply(&Reply::ok("status", Some(s.clone())), json, out)?;
            bail!("{name} ended in mode {mode}");
        }
        if settled && !moving {
            print_reply(&Reply::ok("status", Some(s)), json, out)?;
            return Ok(());
        }
        if !json && last_print.elapsed() > Duration::from_secs(2) {
            last_print = Instant::now();
            writeln!(
                out,
                "  {name}: mode {mode}, steps {} (Ctrl-C to stop)",
                s["steps_done"]
            )?;
            out.flush()?;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn print_reply(r: &Reply, json: bool, out: &mut impl Write) -> Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string(r)?)?;
        return Ok(());
    }
    if let Some(e) = &r.error {
        writeln!(out, "error ({:?}): {}", e.code, e.message)?;
        return Ok(());
    }
    match &r.data {
        None => writeln!(out, "{}: ok", r.cmd)?,
        Some(d) if r.cmd == "status" || r.cmd == "state" => {
            writeln!(
                out,
                "mode {}  cycle {}  t {:.3} s  steps {}  motion {}  fault {}",
                d["mode"].as_str().unwrap_or("?"),
                d["cycle"],
                d["time_s"].as_f64().unwrap_or(0.0),
                d["steps_done"],
                d["motion"].as_str().unwrap_or("-"),
                d["fault"].as_str().unwrap_or("none"),
            )?;
            if let Some(h) = d["gait_halt"].as_str() {
                writeln!(out, "  gait stopped: {h}")?;
            }
            if let Some(legs) = d["legs"].as_array() {
                let f = d["force_y_n"].as_array();
                for (i, l) in legs.iter().enumerate() {
                    let fy = f
                        .and_then(|a| a.get(i))
                        .and_then(|v| v.as_f64())
                        .unwrap_or(0.0);
                    writeln!(
                        out,
                        "  leg {}  {:<11} Fy {:7.0} N",
                        i + 1,
                        l.as_str().unwrap_or("?"),
                        fy
                    )?;
                }
            }
            if let Some(p) = d["body_position_m"].as_array() {
                writeln!(
                    out,
                    "  body (sim truth) x {:.3} y {:.3} z {:.3} m",
                    p[0].as_f64().unwrap_or(0.0),
                    p[1].as_f64().unwrap_or(0.0),
                    p[2].as_f64().unwrap_or(0.0)
                )?;
            }
        }
        Some(d) => writeln!(out, "{}: {}", r.cmd, serde_json::to_string_pretty(d)?)?,
    }
    Ok(())
}
