//! The one thread that talks to the real-time loop: it forwards operator
//! commands into the loop's command ring, routes the loop's answers back to
//! the waiting client threads and keeps the latest snapshot for them.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, Sender};
use std::time::Duration;

use crate::link::{Ack, Envelope, Refusal, Snapshot};
use crate::server::{Pending, Shared};

/// The non-real-time ends of the loop's rings.
pub struct LoopPorts {
    /// Commands into the loop.
    pub commands: rtrb::Producer<Envelope>,
    /// Answers out of the loop.
    pub acks: rtrb::Consumer<Ack>,
    /// Snapshots out of the loop.
    pub snapshots: rtrb::Consumer<Snapshot>,
}

/// The loop's ends of the rings.
pub struct LoopSide {
    /// Commands in.
    pub commands: rtrb::Consumer<Envelope>,
    /// Answers out.
    pub acks: rtrb::Producer<Ack>,
    /// Snapshots out.
    pub snapshots: rtrb::Producer<Snapshot>,
}

/// Preallocates the three rings.
pub fn rings() -> (LoopPorts, LoopSide) {
    let (ct, cr) = rtrb::RingBuffer::new(64);
    let (at, ar) = rtrb::RingBuffer::new(64);
    let (st, sr) = rtrb::RingBuffer::new(256);
    (
        LoopPorts {
            commands: ct,
            acks: ar,
            snapshots: sr,
        },
        LoopSide {
            commands: cr,
            acks: at,
            snapshots: st,
        },
    )
}

/// Writes a new calibration next to the config it belongs to (TOML).
fn save_calibration(shared: &Shared, cycles: u32, bias_actuator_n: [[f64; 3]; 6]) {
    let Some((path, config_id, robot)) = &shared.calibration_file else {
        return;
    };
    let cal = octopus_estimation::Calibration {
        config_id: config_id.clone(),
        robot: robot.clone(),
        cycles,
        bias_actuator_n,
    };
    match std::fs::write(path, cal.to_toml_string()) {
        Ok(()) => eprintln!("octopusd: calibration saved to {}", path.display()),
        Err(e) => eprintln!(
            "octopusd: cannot save calibration to {}: {e}",
            path.display()
        ),
    }
}

/// Runs until the loop has finished and published its last snapshot.
pub fn run(mut ports: LoopPorts, requests: Receiver<Pending>, shared: Arc<Shared>) {
    let mut next_id = 1u64;
    let mut waiting: HashMap<u64, Sender<Result<(), Refusal>>> = HashMap::new();
    // The calibration the loop started with (loaded from the file) is not rewritten.
    let mut saved_bias: Option<[[f64; 3]; 6]> = None;
    let mut first_snapshot = true;
    loop {
        while let Ok((command, reply)) = requests.try_recv() {
            let id = next_id;
            next_id += 1;
            if ports.commands.push(Envelope { id, command }).is_ok() {
                waiting.insert(id, reply);
            } else {
                let _ = reply.send(Err(Refusal {
                    mode: "busy",
                    reason: "command queue full; try again",
                }));
            }
        }
        while let Ok(ack) = ports.acks.pop() {
            if let Some(tx) = waiting.remove(&ack.id) {
                let _ = tx.send(ack.result);
            }
        }
        let mut finished = false;
        while let Ok(s) = ports.snapshots.pop() {
            finished |= s.finished;
            if let crate::link::CalibrationInfo::Applied {
                cycles,
                bias_actuator_n,
            } = s.calibration
            {
                if first_snapshot {
                    saved_bias = Some(bias_actuator_n);
                } else if saved_bias != Some(bias_actuator_n) {
                    saved_bias = Some(bias_actuator_n);
                    save_calibration(&shared, cycles, bias_actuator_n);
                }
            }
            first_snapshot = false;
            *shared.latest.lock().expect("snapshot lock") = s;
        }
        if finished || ports.snapshots.is_abandoned() && ports.snapshots.is_empty() {
            for (_, tx) in waiting.drain() {
                let _ = tx.send(Err(Refusal {
                    mode: "stopped",
                    reason: "the daemon is shutting down",
                }));
            }
            shared.latest.lock().expect("snapshot lock").finished = true;
            return;
        }
        if shared.stopping.load(Ordering::Relaxed) && ports.commands.is_abandoned() {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}
