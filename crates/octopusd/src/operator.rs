//! Who may command motion: the server's side of the operator lease and its
//! deadman (`octopus_safety::Lease` on the server's monotonic clock).
//!
//! One connection at a time holds the lease; only it may send the commands
//! of `Request::needs_lease`. Its heartbeats (`heartbeat`, `lease` or any
//! leased command) must come within the timeout. When the holder goes
//! silent, or its connection closes, while it holds the lease, the server
//! sends [`ControlCommand::LinkLost`] to the controller once: the step in
//! progress is finished into a full stance and the robot stops. A
//! deliberate `release` sends a plain [`ControlCommand::Stop`] instead (no
//! link-lost event): handing the robot over never leaves it walking.
//!
//! Every lease operation and every command forwarded on the holder's behalf
//! happens under one lock, and `LinkLost` goes into the same FIFO as the
//! commands: a command authorized before the lease was lost always reaches
//! the controller before the `LinkLost`, never after it.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::time::{Duration, Instant};

use octopus_client::{ErrorCode, ProtocolError};
use octopus_safety::{ClientId, Lease, LeaseError, LeaseEvent};
use serde_json::json;

use crate::link::{ControlCommand, Refusal};
use crate::server::Pending;

/// Shortest and longest lease timeout accepted (s).
pub const LEASE_TIMEOUT_RANGE_S: (f64, f64) = (0.05, 60.0);
/// The default lease timeout (s, wall clock).
pub const DEFAULT_LEASE_TIMEOUT_S: f64 = 1.0;

/// The lease timeout is outside [`LEASE_TIMEOUT_RANGE_S`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "--lease-timeout-s {0}: the operator lease timeout must be a number of seconds within {min} to {max}",
    min = LEASE_TIMEOUT_RANGE_S.0,
    max = LEASE_TIMEOUT_RANGE_S.1
)]
pub struct BadLeaseTimeout(pub f64);

/// A refused lease operation: the typed error and, for `not_owner`, the
/// holder (`{"holder": id, "holder_peer": "..."}`, sent as the reply's data).
#[derive(Debug, Clone, PartialEq)]
pub struct LeaseRefusal {
    /// Code and message (naming the holder or the missing lease).
    pub error: ProtocolError,
    /// Who holds the lease, when another client does.
    pub data: Option<serde_json::Value>,
}

/// Where the loop's answer to a forwarded command arrives.
pub type AnswerRx = Receiver<Result<(), Refusal>>;

struct Book {
    lease: Lease,
    /// The holder and how it reached us (for refusals and the log).
    holder: Option<(ClientId, String)>,
}

/// The lease, its clock and its history (shared by the server threads).
pub struct Authority {
    book: Mutex<Book>,
    started: Instant,
    timeout_s: f64,
    links_lost: AtomicU64,
    next_client: AtomicU64,
}

/// Why the link was lost (for the log line).
#[derive(Debug, Clone, Copy)]
enum Loss {
    Silent,
    Closed,
}

impl Authority {
    /// A free lease expiring `timeout_s` (wall clock) after the last heartbeat.
    pub fn new(timeout_s: f64) -> Result<Self, BadLeaseTimeout> {
        let (lo, hi) = LEASE_TIMEOUT_RANGE_S;
        if !(timeout_s.is_finite() && (lo..=hi).contains(&timeout_s)) {
            return Err(BadLeaseTimeout(timeout_s));
        }
        Ok(Authority {
            book: Mutex::new(Book {
                lease: Lease::new(timeout_s),
                holder: None,
            }),
            started: Instant::now(),
            timeout_s,
            links_lost: AtomicU64::new(0),
            next_client: AtomicU64::new(1),
        })
    }

    /// A fresh id for a new connection.
    pub fn new_client(&self) -> ClientId {
        self.next_client.fetch_add(1, Ordering::Relaxed)
    }

    /// The lease timeout (s).
    pub fn timeout_s(&self) -> f64 {
        self.timeout_s
    }

    fn now(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    fn book(&self) -> std::sync::MutexGuard<'_, Book> {
        // A panic elsewhere must not disable the deadman: the book stays usable.
        self.book.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Takes (or renews) the lease for `client`, reached via `peer`.
    pub fn acquire(
        &self,
        client: ClientId,
        peer: &str,
        commands: &Mutex<Sender<Pending>>,
    ) -> Result<serde_json::Value, LeaseRefusal> {
        let now = self.now();
        let mut b = self.book();
        let r = b.lease.acquire(client, now);
        // A previous holder that expired unnoticed is reported before the new
        // holder's first command can reach the loop.
        self.flush(&mut b, now, commands);
        match r {
            Ok(()) => {
                b.holder = Some((client, peer.to_string()));
                Ok(json!({
                    "client": client,
                    "timeout_s": self.timeout_s,
                    "heartbeat_s": self.timeout_s / 4.0,
                }))
            }
            Err(e) => Err(refusal("lease", e, &b)),
        }
    }

    /// The holder's heartbeat.
    pub fn heartbeat(
        &self,
        client: ClientId,
        commands: &Mutex<Sender<Pending>>,
    ) -> Result<(), LeaseRefusal> {
        let now = self.now();
        let mut b = self.book();
        let r = b.lease.heartbeat(client, now);
        self.flush(&mut b, now, commands);
        r.map_err(|e| refusal("heartbeat", e, &b))
    }

    /// The holder gives the lease back: no link-lost event; a `Stop` goes to
    /// the loop so that a walk or turn in progress ends with its step.
    pub fn release(
        &self,
        client: ClientId,
        commands: &Mutex<Sender<Pending>>,
    ) -> Result<(), LeaseRefusal> {
        let now = self.now();
        let mut b = self.book();
        let r = b.lease.release(client, now);
        self.flush(&mut b, now, commands);
        match r {
            Ok(()) => {
                b.holder = None;
                send(commands, ControlCommand::Stop);
                Ok(())
            }
            Err(e) => Err(refusal("release", e, &b)),
        }
    }

    /// Checks that `client` holds the lease (renewing it) and, under the same
    /// lock, hands `cmd` to the loop. Returns where its answer will arrive.
    pub fn authorize_and_send(
        &self,
        client: ClientId,
        name: &str,
        cmd: ControlCommand,
        commands: &Mutex<Sender<Pending>>,
    ) -> Result<Option<AnswerRx>, LeaseRefusal> {
        let now = self.now();
        let mut b = self.book();
        let r = b.lease.authorize(client, now);
        self.flush(&mut b, now, commands);
        r.map_err(|e| refusal(name, e, &b))?;
        Ok(send(commands, cmd))
    }

    /// The connection `client` closed: if it held the lease, the link is lost.
    pub fn disconnected(&self, client: ClientId, commands: &Mutex<Sender<Pending>>) {
        let now = self.now();
        let mut b = self.book();
        if let Some(ev) = b.lease.disconnected(client) {
            self.lost(&mut b, ev, Loss::Closed, commands);
        }
        self.flush(&mut b, now, commands);
    }

    /// Whether `client` holds a live lease now.
    pub fn holds(&self, client: ClientId) -> bool {
        self.book().lease.owner(self.now()) == Some(client)
    }

    /// The deadman's tick: reports an expired holder (call every few ms).
    pub fn poll(&self, commands: &Mutex<Sender<Pending>>) {
        let now = self.now();
        let mut b = self.book();
        self.flush(&mut b, now, commands);
    }

    /// The lease as `status` shows it.
    pub fn status_json(&self) -> serde_json::Value {
        let now = self.now();
        let b = self.book();
        let holder = b.lease.owner(now);
        let peer = b
            .holder
            .as_ref()
            .filter(|(c, _)| Some(*c) == holder)
            .map(|(_, p)| p.clone());
        json!({
            "holder": holder,
            "holder_peer": peer,
            "timeout_s": self.timeout_s,
            "links_lost": self.links_lost.load(Ordering::Relaxed),
        })
    }

    /// How many times the operator link was lost since start.
    pub fn links_lost(&self) -> u64 {
        self.links_lost.load(Ordering::Relaxed)
    }

    fn flush(&self, b: &mut Book, now: f64, commands: &Mutex<Sender<Pending>>) {
        if let Some(ev) = b.lease.poll(now) {
            self.lost(b, ev, Loss::Silent, commands);
        }
    }

    fn lost(&self, b: &mut Book, ev: LeaseEvent, why: Loss, commands: &Mutex<Sender<Pending>>) {
        let LeaseEvent::LinkLost { owner } = ev;
        let peer = match b.holder.take() {
            Some((c, p)) if c == owner => p,
            other => {
                b.holder = other;
                "?".to_string()
            }
        };
        self.links_lost.fetch_add(1, Ordering::Relaxed);
        let why = match why {
            Loss::Silent => format!("sent no heartbeat within {} s", self.timeout_s),
            Loss::Closed => "closed its connection while holding the lease".to_string(),
        };
        eprintln!(
            "octopusd: operator link lost: client {owner} ({peer}) {why}; \
             the robot finishes its step and stops"
        );
        send(commands, ControlCommand::LinkLost);
    }
}

/// Puts `cmd` into the bridge's FIFO; the receiver gets the loop's answer
/// (`None`: the bridge has gone, the daemon is stopping).
fn send(
    commands: &Mutex<Sender<Pending>>,
    cmd: ControlCommand,
) -> Option<Receiver<Result<(), Refusal>>> {
    let (tx, rx) = mpsc::channel();
    let sent = commands
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .send((cmd, tx))
        .is_ok();
    sent.then_some(rx)
}

/// The typed refusal of a lease operation, naming the holder.
fn refusal(cmd: &str, e: LeaseError, b: &Book) -> LeaseRefusal {
    match e {
        LeaseError::HeldByOther { owner } => {
            let peer = b
                .holder
                .as_ref()
                .filter(|(c, _)| *c == owner)
                .map(|(_, p)| p.as_str())
                .unwrap_or("?");
            LeaseRefusal {
                error: ProtocolError::new(
                    ErrorCode::NotOwner,
                    format!(
                        "{cmd} refused: client {owner} ({peer}) holds the motion lease; this \
                         connection is read-only (status, stats, subscribe, stop and estop are \
                         always accepted)"
                    ),
                ),
                data: Some(json!({ "holder": owner, "holder_peer": peer })),
            }
        }
        LeaseError::NotHolder => LeaseRefusal {
            error: ProtocolError::new(
                ErrorCode::NoLease,
                format!(
                    "{cmd} refused: this connection does not hold the motion lease (send \
                     {{\"cmd\":\"lease\"}} first, then a heartbeat at least every lease timeout)"
                ),
            ),
            data: None,
        },
    }
}

/// Runs the deadman until `stopping`: polls the lease every tenth of its
/// timeout (at most every 5 ms, at least every 50 ms).
pub fn watch(
    authority: &Authority,
    commands: &Mutex<Sender<Pending>>,
    stopping: &std::sync::atomic::AtomicBool,
) {
    let tick = Duration::from_secs_f64((authority.timeout_s / 10.0).clamp(0.005, 0.05));
    while !stopping.load(Ordering::Relaxed) {
        authority.poll(commands);
        std::thread::sleep(tick);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn commands() -> (Mutex<Sender<Pending>>, mpsc::Receiver<Pending>) {
        let (tx, rx) = mpsc::channel();
        (Mutex::new(tx), rx)
    }

    fn sent(rx: &mpsc::Receiver<Pending>) -> Vec<ControlCommand> {
        rx.try_iter().map(|(c, _)| c).collect()
    }

    #[test]
    fn refusals_name_the_holder_and_the_rule() {
        let (tx, rx) = commands();
        let a = Authority::new(1.0).unwrap();
        a.acquire(1, "unix socket, pid 7", &tx).unwrap();
        let LeaseRefusal { error: e, data } = a.acquire(2, "tcp 10.0.0.1:5", &tx).unwrap_err();
        assert_eq!(e.code, ErrorCode::NotOwner);
        assert!(
            e.message.contains("client 1 (unix socket, pid 7)"),
            "{}",
            e.message
        );
        assert_eq!(data.unwrap()["holder"], 1);
        let LeaseRefusal { error: e, .. } = a
            .authorize_and_send(2, "walk", ControlCommand::Stand, &tx)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::NotOwner);
        assert!(e.message.starts_with("walk refused"), "{}", e.message);
        let LeaseRefusal { error: e, .. } = a.heartbeat(3, &tx).unwrap_err();
        assert_eq!(e.code, ErrorCode::NotOwner);
        a.authorize_and_send(1, "stand", ControlCommand::Stand, &tx)
            .unwrap();
        assert_eq!(sent(&rx), [ControlCommand::Stand]);
        a.release(1, &tx).unwrap();
        let LeaseRefusal { error: e, .. } = a.heartbeat(1, &tx).unwrap_err();
        assert_eq!(e.code, ErrorCode::NoLease);
        assert_eq!(
            sent(&rx),
            [ControlCommand::Stop],
            "a release is a stop, no link loss"
        );
        assert_eq!(a.links_lost(), 0);
    }

    #[test]
    fn a_closed_holder_is_one_link_loss_others_none() {
        let (tx, rx) = commands();
        let a = Authority::new(1.0).unwrap();
        a.acquire(1, "x", &tx).unwrap();
        a.disconnected(2, &tx);
        assert!(sent(&rx).is_empty());
        a.disconnected(1, &tx);
        a.disconnected(1, &tx);
        assert_eq!(sent(&rx), [ControlCommand::LinkLost]);
        assert_eq!(a.links_lost(), 1);
        assert!(a.status_json()["holder"].is_null());
    }

    #[test]
    fn silence_is_one_link_loss_and_the_command_order_is_kept() {
        let (tx, rx) = commands();
        let a = Authority::new(0.05).unwrap();
        a.acquire(1, "x", &tx).unwrap();
        a.authorize_and_send(1, "walk", ControlCommand::Stand, &tx)
            .unwrap();
        std::thread::sleep(Duration::from_millis(120));
        // Another client taking the expired lease reports the loss first.
        a.acquire(2, "y", &tx).unwrap();
        a.poll(&tx);
        assert_eq!(sent(&rx), [ControlCommand::Stand, ControlCommand::LinkLost]);
        assert_eq!(a.links_lost(), 1);
        assert!(a.holds(2));
    }

    #[test]
    fn the_timeout_is_range_checked() {
        for t in [0.0, -1.0, f64::NAN, 1e9, 0.01] {
            let e = Authority::new(t).err().unwrap();
            assert!(e.to_string().contains("lease timeout"), "{e}");
        }
        assert!(Authority::new(1.0).is_ok());
    }
}
