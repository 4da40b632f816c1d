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
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Subcommand;
use octopus_client::{Client, LeasedClient, Reply, Request};

use crate::outcome::{Exit, Failure};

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
    /// The daemon's configuration.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// Live view of the daemon's state (Ctrl-C to end).
    Watch {
        /// Cycles between updates.
        #[arg(long, default_value_t = 100)]
        every: u32,
    },
}

/// `octoctl config …`.
#[derive(Debug, Clone, Copy, Subcommand)]
pub enum ConfigAction {
    /// Print the daemon's effective configuration (robot, estimation,
    /// gait, safety, backend, daemon settings: files merged with defaults).
    Show,
}

impl Op {
    /// The command's name as typed (`watch`, `walk`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Op::Watch { .. } => "watch",
            op => op.request().name(),
        }
    }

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
            Op::Config { .. } => Request::Config,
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

/// Sends the command and prints the answer; a refusal, an unreachable
/// daemon or a motion that did not complete is an error carrying its exit
/// status ([`Failure`]).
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
    if !reply.ok {
        return Err(refusal(&req, &reply).into());
    }
    if let Op::Watch { .. } = op {
        let mut view = Live::new(json);
        view.watch(&reply, out)?;
        loop {
            let r = client.next_reply()?;
            view.watch(&r, out)?;
        }
    }
    print_reply(&reply, json, out)?;
    // `estop` succeeds when the e-stop took effect; other commands that
    // leave the robot in a fault say so with their status.
    Ok(())
}

/// The daemon's refusal of `req` as a [`Failure`].
fn refusal(req: &Request, reply: &Reply) -> Failure {
    match &reply.error {
        Some(e) => Failure::refused(req.name(), e),
        None => Failure::new(
            Exit::Refused,
            "failed",
            req.name(),
            format!("{} refused without a reason", req.name()),
        ),
    }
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
    if !reply.ok {
        c.release()?;
        return Err(refusal(req, &reply).into());
    }
    let waited = if waits_for_motion(op) {
        if json {
            print_reply(&reply, json, out)?;
        }
        wait_for_motion(&mut c, op, req.name(), &interrupted, json, out)
    } else {
        print_reply(&reply, json, out)?;
        Ok(())
    };
    if let Some(why) = c.lost() {
        return Err(Failure::new(
            Exit::Incomplete,
            "lease_lost",
            req.name(),
            format!(
                "{}: the operator lease was lost ({why}); the robot finishes its step and stops",
                req.name()
            ),
        )
        .hint("check the link to the daemon; `octoctl reset-fault` clears the link-lost latch")
        .into());
    }
    c.release()?;
    waited
}

/// The mode a command leaves the robot in when it completes.
fn final_mode(op: &Op) -> Option<&'static str> {
    Some(match op {
        Op::Stand | Op::Walk { .. } | Op::Turn { .. } => "standing",
        Op::Sit | Op::Home => "home",
        Op::Disable => "disabled",
        _ => return None,
    })
}

/// What the robot did with a motion command, from the statuses seen while
/// it ran (see [`wait_for_motion`]).
#[derive(Debug, Default)]
struct Watched {
    /// A snapshot showed the motion in progress.
    seen_motion: bool,
    /// A snapshot showed `motion: stop` (a stop request from any client).
    seen_stop: bool,
}

/// The verdict on a command whose motion has ended, from its last status:
/// `Ok` when it did what was asked, else the [`Failure`] saying why not.
fn verdict(op: &Op, name: &str, s: &serde_json::Value, w: &Watched) -> Result<(), Failure> {
    let mode = s["mode"].as_str().unwrap_or("?");
    let fail =
        |exit, code, msg: String| Err(Failure::new(exit, code, name, msg).with_status(s.clone()));
    if !matches!(op, Op::Disable)
        && let Some(f) = s["fault"].as_str()
    {
        return fail(
            Exit::Fault,
            "fault",
            format!("{name} ended in mode {mode}: fault {f}"),
        )
        .map_err(|e| {
            e.hint("`octoctl status` for details; `octoctl reset-fault` once the cause is gone")
        });
    }
    if matches!(mode, "fault" | "estop") && !matches!(op, Op::Disable) {
        return fail(Exit::Fault, "fault", format!("{name} ended in mode {mode}"));
    }
    let steps = s["steps_done"].as_u64().unwrap_or(0);
    if let Some(h) = s["gait_halt"].as_str() {
        let how = if mode == "halted" {
            "halted"
        } else {
            "aborted"
        };
        let msg = match op {
            Op::Walk { steps: asked, .. } => {
                format!("{name} {how} by the gait after {steps} of {asked} steps: {h}")
            }
            _ => format!("{name} {how} by the gait: {h}"),
        };
        return fail(Exit::Incomplete, "incomplete", msg).map_err(|e| {
            if how == "halted" {
                e.hint("every foot holds; only `octoctl sit` is accepted from a halt")
            } else {
                e.hint("the robot stands on six legs")
            }
        });
    }
    if let Op::Walk { steps: asked, .. } = op
        && steps < u64::from(*asked)
    {
        return fail(
            Exit::Incomplete,
            "incomplete",
            format!(
                "{name} stopped after {steps} of {asked} steps by a stop request (this or another client)"
            ),
        );
    }
    if w.seen_stop && matches!(op, Op::Turn { .. }) {
        return fail(
            Exit::Incomplete,
            "incomplete",
            format!("{name} stopped early by a stop request (this or another client)"),
        );
    }
    if let Some(want) = final_mode(op)
        && mode != want
    {
        return fail(
            Exit::Incomplete,
            "incomplete",
            format!("{name} ended in mode {mode}, not {want}"),
        );
    }
    Ok(())
}

/// Polls `status` until `op` has taken effect (see [`in_progress`]) and
/// judges the result ([`verdict`]); on Ctrl-C sends `stop` and fails.
/// Heartbeats run on the lease's own thread meanwhile. Progress is shown
/// in place on a terminal, as lines (or NDJSON) when piped.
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
    let asked = match op {
        Op::Walk { steps, .. } => Some(*steps),
        _ => None,
    };
    let mut view = Live::new(json);
    let mut watched = Watched::default();
    loop {
        if interrupted.load(Ordering::Relaxed) {
            let r = c.call(&Request::Stop)?;
            view.finish();
            if json {
                print_reply(&r, json, out)?;
            }
            return Err(Failure::new(
                Exit::Incomplete,
                "interrupted",
                name,
                format!("{name} interrupted: stop sent (the robot finishes its step and stands)"),
            )
            .into());
        }
        if c.lost().is_some() {
            view.finish();
            // run_leased reports the lost lease.
            return Ok(());
        }
        let s = status(c)?;
        let moving = in_progress(op, &s);
        watched.seen_motion |= moving;
        watched.seen_stop |= s["motion"].as_str() == Some("stop");
        let mode = s["mode"].as_str().unwrap_or("?");
        // The command is in effect once a snapshot shows it in progress, or
        // well after it was accepted (500 cycles, 0.5 s of robot time).
        let settled = watched.seen_motion || s["cycle"].as_u64().unwrap_or(0) > c0 + 500;
        // Disabling is also how a fault or an e-stop is left: the fault
        // stays latched (until reset-fault) while the drives switch off.
        let failed = !matches!(op, Op::Disable)
            && (!s["fault"].is_null() || matches!(mode, "fault" | "estop" | "halted"));
        if failed || (settled && !moving) {
            view.finish();
            print_reply(&Reply::ok("status", Some(s.clone())), json, out)?;
            return verdict(op, name, &s, &watched).map_err(Into::into);
        }
        view.progress(name, asked, &s, out)?;
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The live display of a motion or of `watch`: redrawn in place on a
/// terminal (indicatif, on stderr), a line per change when piped, the
/// status as NDJSON with `--json`.
struct Live {
    json: bool,
    bar: Option<indicatif::ProgressBar>,
    last: String,
    /// Where the body was at the first progress update.
    origin: Option<(f64, f64)>,
}

impl Live {
    fn new(json: bool) -> Self {
        use std::io::IsTerminal;
        let tty = std::io::stdout().is_terminal() && std::io::stderr().is_terminal();
        let bar = (tty && !json).then(|| {
            let b = indicatif::ProgressBar::new_spinner();
            b.set_style(
                indicatif::ProgressStyle::with_template("{spinner} {msg}")
                    .expect("a valid template"),
            );
            b.enable_steady_tick(Duration::from_millis(200));
            b
        });
        Live {
            json,
            bar,
            last: String::new(),
            origin: None,
        }
    }

    /// `  distance … m`: how far the body has moved horizontally since the
    /// first update (simulation ground truth only; empty on the robot).
    fn distance(&mut self, s: &serde_json::Value) -> String {
        let Some(p) = body_xz(s) else {
            return String::new();
        };
        let o = *self.origin.get_or_insert(p);
        format!("  distance {:.2} m", (p.0 - o.0).hypot(p.1 - o.1))
    }

    /// Shows a motion's progress (`asked`: the steps of a walk).
    fn progress(
        &mut self,
        name: &str,
        asked: Option<u32>,
        s: &serde_json::Value,
        out: &mut impl Write,
    ) -> Result<()> {
        let steps = match asked {
            Some(n) => format!("steps {}/{n}", s["steps_done"]),
            None => format!("steps {}", s["steps_done"]),
        };
        let line = format!(
            "{name}: mode {}  {steps}{}{}",
            s["mode"].as_str().unwrap_or("?"),
            self.distance(s),
            fault_text(s),
        );
        self.show(line, Some(legs_line(s)), s, "status", out)
    }

    /// Shows one message of a `watch` subscription.
    fn watch(&mut self, r: &Reply, out: &mut impl Write) -> Result<()> {
        let Some(s) = &r.data else {
            return Ok(());
        };
        let line = format!(
            "cycle {}  t {:.1} s  mode {}  motion {}  steps {}{}{}",
            s["cycle"],
            s["time_s"].as_f64().unwrap_or(0.0),
            s["mode"].as_str().unwrap_or("?"),
            s["motion"].as_str().unwrap_or("-"),
            s["steps_done"],
            body_text(s),
            fault_text(s),
        );
        if self.json {
            writeln!(out, "{}", serde_json::to_string(r)?)?;
            out.flush()?;
            return Ok(());
        }
        self.show_always(line, Some(legs_line(s)), out)
    }

    fn show(
        &mut self,
        line: String,
        legs: Option<String>,
        s: &serde_json::Value,
        cmd: &str,
        out: &mut impl Write,
    ) -> Result<()> {
        if line == self.last {
            return Ok(());
        }
        self.last = line.clone();
        if self.json {
            writeln!(
                out,
                "{}",
                serde_json::to_string(&Reply::ok(cmd, Some(s.clone())))?
            )?;
            out.flush()?;
            return Ok(());
        }
        self.show_always(line, legs, out)
    }

    fn show_always(
        &mut self,
        line: String,
        legs: Option<String>,
        out: &mut impl Write,
    ) -> Result<()> {
        match &self.bar {
            Some(b) => b.set_message(match legs {
                Some(l) => format!("{line}\n  {l}"),
                None => line,
            }),
            None => {
                writeln!(out, "{line}")?;
                out.flush()?;
            }
        }
        Ok(())
    }

    fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.finish();
    }
}

/// `  legs 1 stance 2 swing …`: the gait phase per leg.
fn legs_line(s: &serde_json::Value) -> String {
    let legs = s["legs"].as_array().cloned().unwrap_or_default();
    let parts: Vec<String> = legs
        .iter()
        .enumerate()
        .map(|(i, l)| format!("{} {}", i + 1, l.as_str().unwrap_or("?")))
        .collect();
    format!("legs {}", parts.join("  "))
}

/// `  body x … z … m` (simulation ground truth), when the daemon has it.
fn body_text(s: &serde_json::Value) -> String {
    match s["body_position_m"].as_array() {
        Some(p) if p.len() == 3 => format!(
            "  body x {:.3} y {:.3} z {:.3} m",
            p[0].as_f64().unwrap_or(0.0),
            p[1].as_f64().unwrap_or(0.0),
            p[2].as_f64().unwrap_or(0.0)
        ),
        _ => String::new(),
    }
}

/// The body's horizontal position (x, z; simulation ground truth), when
/// the daemon has it.
fn body_xz(s: &serde_json::Value) -> Option<(f64, f64)> {
    let p = s["body_position_m"].as_array()?;
    Some((p.first()?.as_f64()?, p.get(2)?.as_f64()?))
}

fn fault_text(s: &serde_json::Value) -> String {
    let mut t = String::new();
    if let Some(f) = s["fault"].as_str() {
        t.push_str(&format!("  fault {f}"));
    }
    if let Some(h) = s["gait_halt"].as_str() {
        t.push_str(&format!("  gait stopped: {h}"));
    }
    t
}

fn print_reply(r: &Reply, json: bool, out: &mut impl Write) -> Result<()> {
    if json {
        writeln!(out, "{}", serde_json::to_string(r)?)?;
        return Ok(());
    }
    if let Some(e) = &r.error {
        writeln!(
            out,
            "{} refused: {} [{}]",
            r.cmd,
            e.message,
            crate::outcome::snake(e.code)
        )?;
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
        Some(d) if r.cmd == "config" => writeln!(out, "{}", serde_json::to_string_pretty(d)?)?,
        Some(d) => writeln!(out, "{}: {}", r.cmd, serde_json::to_string_pretty(d)?)?,
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn walk(steps: u32) -> Op {
        Op::Walk {
            steps,
            stride: None,
            heading: 0.0,
        }
    }

    fn status(
        mode: &str,
        steps: u32,
        fault: Option<&str>,
        halt: Option<&str>,
    ) -> serde_json::Value {
        json!({"mode": mode, "steps_done": steps, "fault": fault, "gait_halt": halt, "motion": null})
    }

    fn exit(op: &Op, s: &serde_json::Value, w: &Watched) -> Option<(Exit, String)> {
        verdict(op, op.name(), s, w)
            .err()
            .map(|f| (f.exit, f.message))
    }

    /// Each way a motion can end maps to its exit status and a message
    /// that says what happened (the daemon's statuses as the daemon
    /// writes them; the stop and e-stop cases run end to end in
    /// tests/cli.rs).
    #[test]
    fn verdicts_of_finished_motions() {
        let w = Watched::default();
        assert!(exit(&walk(4), &status("standing", 4, None, None), &w).is_none());
        let (e, m) = exit(
            &walk(4),
            &status("standing", 2, None, Some("obstacle too high (leg 3)")),
            &w,
        )
        .unwrap();
        assert_eq!(e, Exit::Incomplete);
        assert!(
            m.contains("aborted by the gait after 2 of 4 steps: obstacle too high"),
            "{m}"
        );
        let (e, m) = exit(
            &walk(4),
            &status("halted", 1, None, Some("non-finite input (leg 2)")),
            &w,
        )
        .unwrap();
        assert_eq!(e, Exit::Incomplete);
        assert!(m.contains("halted by the gait"), "{m}");
        let (e, m) = exit(&walk(4), &status("standing", 3, None, None), &w).unwrap();
        assert_eq!(e, Exit::Incomplete);
        assert!(m.contains("stopped after 3 of 4 steps"), "{m}");
        let (e, m) = exit(&walk(4), &status("fault", 1, Some("drive_fault"), None), &w).unwrap();
        assert_eq!(e, Exit::Fault);
        assert!(m.contains("fault drive_fault"), "{m}");
        let turn = Op::Turn { angle: 30.0 };
        assert!(exit(&turn, &status("standing", 2, None, None), &w).is_none());
        let stopped = Watched {
            seen_motion: true,
            seen_stop: true,
        };
        assert_eq!(
            exit(&turn, &status("standing", 1, None, None), &stopped)
                .unwrap()
                .0,
            Exit::Incomplete
        );
        // Stand must end standing, sit at home.
        assert!(exit(&Op::Stand, &status("standing", 0, None, None), &w).is_none());
        assert_eq!(
            exit(&Op::Sit, &status("standing", 0, None, None), &w)
                .unwrap()
                .0,
            Exit::Incomplete
        );
        // Disabling leaves an e-stop latched: that is done, not a fault.
        assert!(
            exit(
                &Op::Disable,
                &status("disabled", 0, Some("estop"), None),
                &w
            )
            .is_none()
        );
    }
}
