//! The main job: the paper's obstacle-stepping experiment on the simulated
//! robot, driven exactly as an operator would drive it. It starts the daemon
//! binary (`octopusd run`), talks to it over its Unix socket with the client
//! library, shows progress, stops it with SIGTERM and summarises the log.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use octopus_client::{Call, Client, LeasedClient, Reply, Request};

/// Options of `octopusd demo`.
#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Scenario (the paper's setup by default).
    #[arg(long, default_value = "bricks-20cm")]
    pub scenario: String,
    /// Directory for the log and the report.
    #[arg(long, default_value = "runs")]
    pub log_dir: PathBuf,
    /// Tripod steps to walk.
    /// (18 steps of 0.1 m take all three right feet onto the bricks.)
    #[arg(long, default_value_t = 18)]
    pub steps: u32,
    /// Stride per step (m); default from the gait configuration.
    #[arg(long)]
    pub stride: Option<f64>,
    /// Run the simulation at 1 kHz wall time instead of as fast as possible.
    #[arg(long)]
    pub real_time: bool,
    /// Give up if the walk has not finished after this much robot time (s).
    #[arg(long, default_value_t = 600.0)]
    pub timeout_s: f64,
}

struct Daemon {
    child: Child,
    socket: PathBuf,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn start_daemon(args: &DemoArgs, log_name: &str) -> Result<Daemon> {
    let exe = std::env::current_exe().context("cannot find the octopusd binary")?;
    let socket = std::env::temp_dir()
        .join(format!("octopus-demo-{}", std::process::id()))
        .join("octopusd.sock");
    let mut cmd = Command::new(exe);
    cmd.args(["run", "--backend", "sim", "--scenario", &args.scenario])
        .arg("--log-dir")
        .arg(&args.log_dir)
        .args(["--log-name", log_name])
        .arg("--socket")
        .arg(&socket)
        .stdin(Stdio::null());
    if !args.real_time {
        cmd.arg("--fast");
    }
    let child = cmd.spawn().context("cannot start octopusd")?;
    let mut d = Daemon { child, socket };
    let t0 = Instant::now();
    while Client::connect(&d.socket).is_err() {
        if let Some(status) = d.child.try_wait()? {
            bail!("octopusd exited during start-up ({status})");
        }
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("octopusd did not open {} within 30 s", d.socket.display());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(d)
}

fn call(client: &mut LeasedClient, req: Request) -> Result<Reply> {
    let name = req.name();
    let r = client.call(&req)?;
    if !r.ok {
        let e = r.error.map(|e| e.message).unwrap_or_default();
        bail!("{name} refused: {e}");
    }
    Ok(r)
}

fn status(client: &mut LeasedClient) -> Result<serde_json::Value> {
    let r = Call::call(client, &Request::Status)?;
    Ok(r.data.unwrap_or_default())
}

/// Polls `status` until `done` says so, printing a progress line now and then.
fn wait_for(
    client: &mut LeasedClient,
    what: &str,
    timeout_s: f64,
    mut done: impl FnMut(&serde_json::Value) -> bool,
) -> Result<serde_json::Value> {
    let mut last_print = Instant::now() - Duration::from_secs(10);
    let start_t = status(client)?["time_s"].as_f64().unwrap_or(0.0);
    loop {
        let s = status(client)?;
        if let Some(f) = s["fault"].as_str() {
            bail!("{what}: the robot faulted: {f}");
        }
        if done(&s) {
            return Ok(s);
        }
        let t = s["time_s"].as_f64().unwrap_or(0.0);
        if t - start_t > timeout_s {
            bail!(
                "{what}: not done after {timeout_s} s of robot time (mode {})",
                s["mode"]
            );
        }
        if last_print.elapsed() > Duration::from_millis(1000) {
            last_print = Instant::now();
            print_progress(what, &s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn print_progress(what: &str, s: &serde_json::Value) {
    let legs: Vec<String> = s["legs"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|l| l.as_str().unwrap_or("?").to_string())
                .collect()
        })
        .unwrap_or_default();
    let body = s["body_position_m"]
        .as_array()
        .map(|p| {
            format!(
                "body x {:+.3} y {:.3} z {:+.3} m",
                p[0].as_f64().unwrap_or(0.0),
                p[1].as_f64().unwrap_or(0.0),
                p[2].as_f64().unwrap_or(0.0)
            )
        })
        .unwrap_or_default();
    println!(
        "  [{:7.2} s] {what}: {} | steps {} | {body} | legs {}",
        s["time_s"].as_f64().unwrap_or(0.0),
        s["mode"].as_str().unwrap_or("?"),
        s["steps_done"],
        legs.join(" ")
    );
}

fn mode_is(s: &serde_json::Value, m: &str) -> bool {
    s["mode"].as_str() == Some(m)
}

/// Runs the main job.
pub fn run(args: &DemoArgs) -> Result<()> {
    std::fs::create_dir_all(&args.log_dir)
        .with_context(|| format!("cannot create {}", args.log_dir.display()))?;
    let stamp = crate::daemon::utc_stamp();
    let log_name = format!("demo-{}-{stamp}.mcap", args.scenario);
    println!(
        "octopus demo: the paper's obstacle-stepping experiment on the simulated Octopus III ({})",
        args.scenario
    );
    let mut daemon = start_daemon(args, &log_name)?;
    // Whatever happens to the walk, the daemon is shut down properly and the
    // log it leaves is summarised and reported: a failed run is a run to study.
    let walked = drive_the_walk(args, &daemon.socket);
    if let Err(e) = &walked {
        println!("- the walk did not complete: {e:#}");
    }
    println!("- shut the daemon down (SIGTERM): drives to the safe state, log flushed");
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(daemon.child.id() as libc::pid_t, libc::SIGTERM) };
    let st = daemon.child.wait()?;
    let log = args.log_dir.join(&log_name);
    summarize(&log)?;
    let dir = octopus_report::report_dir_for(&log);
    let report = octopus_report::generate(&log, &dir, &octopus_report::ReportOptions::default())?;
    println!("report: {}", report.summary_path.display());
    if !st.success() {
        bail!("octopusd exited with {st}");
    }
    walked
}

/// The operator's part: take the motion lease (heartbeats on a helper
/// thread), enable, stand, walk, wait for the walk to end, release.
fn drive_the_walk(args: &DemoArgs, socket: &Path) -> Result<()> {
    println!("- take the operator lease (heartbeat every timeout/4)");
    let mut client = Client::connect(socket)?.acquire_lease()?;
    let walked = walk_with(args, &mut client);
    if let Some(why) = client.lost() {
        bail!("the operator lease was lost: {why}");
    }
    // On success or failure the lease is given back deliberately: the robot
    // stands, no link-lost event.
    client.release()?;
    walked
}

fn walk_with(args: &DemoArgs, client: &mut LeasedClient) -> Result<()> {
    println!("- enable the 18 drives (CiA 402)");
    call(client, Request::Enable)?;
    wait_for(client, "enable", 10.0, |s| {
        mode_is(s, "home") || mode_is(s, "standing")
    })?;
    println!("- stand up");
    call(client, Request::Stand)?;
    wait_for(client, "stand", 60.0, |s| mode_is(s, "standing"))?;
    println!(
        "- walk {} steps forward onto the bricks{}",
        args.steps,
        args.stride
            .map(|s| format!(" (stride {s} m)"))
            .unwrap_or_default()
    );
    call(
        client,
        Request::Walk {
            steps: args.steps,
            stride_m: args.stride,
            heading_deg: 0.0,
        },
    )?;
    // Let the walk start before waiting for it to end.
    wait_for(client, "walk", 5.0, |s| !mode_is(s, "standing"))?;
    let end = wait_for(client, "walk", args.timeout_s, |s| {
        mode_is(s, "standing") || mode_is(s, "halted")
    })?;
    print_progress("done", &end);
    if mode_is(&end, "halted") {
        bail!(
            "the gait halted: {}",
            end["gait_halt"].as_str().unwrap_or("no reason given")
        );
    }
    Ok(())
}

/// Prints what the run did. Streams the log (a long demo log is hundreds
/// of MB decoded): keeps the first and last cycle and counts the events.
fn summarize(log: &Path) -> Result<()> {
    use octopus_telemetry::{LogItem, LogReader};
    let mut reader = LogReader::open(log)?;
    let (mut first, mut last) = (None, None);
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for item in reader.by_ref() {
        match item {
            LogItem::Cycle(c) if first.is_none() => first = Some(c),
            LogItem::Cycle(c) => last = Some(c),
            LogItem::Event(e) => *counts.entry(e.kind).or_default() += 1,
        }
    }
    let cycles = reader.cycles_read();
    reader.finish()?;
    let last = last.as_ref().or(first.as_ref());
    let count = |k: &str| counts.get(k).copied().unwrap_or(0);
    println!("log: {} ({cycles} cycles)", log.display());
    if let (Some(f), Some(l)) = (first.as_ref(), last)
        && l.has_truth
        && f.has_truth
    {
        println!(
            "  body moved {:.3} m forward, height {:.3} -> {:.3} m",
            -(l.body_position_m[2] - f.body_position_m[2]),
            f.body_position_m[1],
            l.body_position_m[1]
        );
        let on_top: Vec<String> = (0..6)
            .filter(|&i| l.true_contact.get(i) == Some(&2))
            .map(|i| format!("leg {}", i + 1))
            .collect();
        println!(
            "  feet on a brick top at the end: {}",
            if on_top.is_empty() {
                "none".to_string()
            } else {
                on_top.join(", ")
            }
        );
    }
    println!(
        "  events: {} touchdowns, {} obstacle detections, {} back-off retries, {} steps",
        count("touchdown"),
        count("obstacle"),
        count("blocked_retry"),
        count("step_done")
    );
    Ok(())
}
