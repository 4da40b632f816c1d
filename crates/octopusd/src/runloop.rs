//! The real-time thread: pace, exchange, control, log; repeat.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use octopus_bus::{AXIS_COUNT, BusFeedback, DriveCommand};
use octopus_rt::{CycleStats, Pacer, Pacing, RtConfig, RtReport, enter_realtime, monotonic_ns};
use octopus_telemetry::{CycleRecord, TelemetryProducer};

use crate::backend::Backend;
use crate::bridge::LoopSide;
use crate::link::Ack;
use octopus_control::Controller;

/// Snapshots are published every this many cycles.
pub const SNAPSHOT_EVERY: u64 = 20;

/// Everything the loop owns.
pub struct LoopParts {
    /// The control logic.
    pub controller: Controller,
    /// The drives.
    pub backend: Backend,
    /// Rings to and from the bridge.
    pub side: LoopSide,
    /// Telemetry out.
    pub telemetry: TelemetryProducer,
    /// Statistics out.
    pub stats: Arc<CycleStats>,
    /// Set by the signal handler: shut down safely.
    pub stop: Arc<AtomicBool>,
    /// Pacing (real time on the robot; as fast as possible in simulation tests).
    pub pacing: Pacing,
    /// Thread set-up.
    pub rt: RtConfig,
    /// Stop after this many cycles of shutdown without reaching the safe state.
    pub shutdown_budget_cycles: u64,
}

/// What the loop reports when it ends.
#[derive(Debug, Clone)]
pub struct LoopEnd {
    /// Real-time set-up result (warnings were printed before the loop).
    pub rt: RtReport,
    /// Cycles run.
    pub cycles: u64,
    /// Whether the safe state was reached before exiting.
    pub safe: bool,
}

/// Starts the loop thread. `on_ready` receives the set-up report before the
/// first cycle (the caller prints its warnings once).
pub fn spawn(
    mut p: LoopParts,
    on_ready: std::sync::mpsc::Sender<RtReport>,
) -> std::io::Result<JoinHandle<LoopEnd>> {
    std::thread::Builder::new()
        .name("octopus-rt".into())
        .spawn(move || {
            let report = enter_realtime(&p.rt);
            let _ = on_ready.send(report.clone());
            let period_ns = (p.backend.cycle_period_s() * 1e9).round() as u64;
            let mut pacer = Pacer::new(period_ns, p.pacing);
            let mut feedback = BusFeedback::default();
            let mut commands = [DriveCommand::default(); AXIS_COUNT];
            let mut shutdown_cycles = 0u64;
            let mut cycles = 0u64;
            let safe = loop {
                let wake = pacer.wait();
                let t0 = monotonic_ns();
                let bus = p.backend.exchange(&commands, &mut feedback);
                p.controller.note_timing(wake.missed);
                // EtherCAT DC: keep the next frame at its lead before SYNC0.
                pacer.shift_next_ns(p.backend.cycle_correction_ns(wake.latency_ns));
                while let Ok(env) = p.side.commands.pop() {
                    let result = p.controller.handle(env.command);
                    let _ = p.side.acks.push(Ack { id: env.id, result });
                }
                let mut rec = CycleRecord {
                    truth: p.backend.truth(),
                    ..Default::default()
                };
                p.controller
                    .cycle(&feedback, bus.as_ref().map(|_| ()), &mut commands, &mut rec);
                let compute_ns = monotonic_ns() - t0;
                rec.wake_latency_us = wake.latency_ns as f32 / 1e3;
                rec.compute_us = compute_ns as f32 / 1e3;
                p.stats.record(wake.latency_ns, compute_ns, wake.missed);
                rec.overruns = p.stats.snapshot_overruns();
                let body = rec.truth.map(|t| t.body_position_m);
                if p.pacing == Pacing::AsFastAsPossible {
                    // A simulation faster than real time has no deadline to
                    // keep: wait for the writer instead of dropping records.
                    let mut r = rec;
                    while let Err(back) = p.telemetry.try_push(r) {
                        if p.telemetry.is_abandoned() {
                            p.telemetry.push(back); // counted as dropped
                            break;
                        }
                        r = back;
                        std::thread::sleep(std::time::Duration::from_micros(200));
                    }
                } else {
                    p.telemetry.push(rec);
                }
                cycles += 1;
                if cycles % SNAPSHOT_EVERY == 0 {
                    let _ = p.side.snapshots.push(p.controller.snapshot(body));
                }
                if p.stop.load(Ordering::Relaxed) {
                    if shutdown_cycles == 0 {
                        p.controller.request_shutdown();
                    }
                    shutdown_cycles += 1;
                    if p.controller.shutdown_done() {
                        break true;
                    }
                    if shutdown_cycles > p.shutdown_budget_cycles {
                        break false;
                    }
                }
            };
            let mut last = p.controller.snapshot(None);
            last.finished = true;
            // The bridge drains snapshots every millisecond: retry briefly.
            for _ in 0..1000 {
                if p.side.snapshots.push(last).is_ok() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            LoopEnd {
                rt: report,
                cycles,
                safe,
            }
        })
}
