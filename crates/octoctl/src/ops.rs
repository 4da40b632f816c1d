//! `octoctl` commands that talk to the daemon.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Subcommand;
use octopus_client::{Client, Reply, Request};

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

/// Sends the command and prints the answer.
pub fn run(op: &Op, socket: &Path, json: bool, out: &mut impl Write) -> Result<()> {
    let mut client = Client::connect(socket)?;
    let req = op.request();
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
