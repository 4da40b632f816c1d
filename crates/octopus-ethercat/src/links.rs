//! The frame links the transport runs on: a raw socket on a network
//! interface, and an in-process emulated segment with fault injection.

use crate::transport::{Link, poll_readable};
use octopus_ecat_emu::Segment;
use octopus_ecat_emu::net::RawSocket;
use std::collections::VecDeque;
use std::io;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A network interface (AF_PACKET raw socket).
#[derive(Debug)]
pub struct RawSocketLink {
    sock: RawSocket,
}

impl RawSocketLink {
    /// Opens `interface` (needs CAP_NET_RAW).
    pub fn open(interface: &str) -> io::Result<Self> {
        Ok(RawSocketLink {
            sock: RawSocket::open(interface)?,
        })
    }
}

impl Link for RawSocketLink {
    fn send(&mut self, frame: &[u8]) -> io::Result<()> {
        self.sock.send(frame)
    }

    fn recv(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        self.sock.recv(buf)
    }

    fn wait(&mut self, wake_fd: i32, timeout: Duration) {
        poll_readable(&[self.sock.raw_fd(), wake_fd], timeout);
    }

    fn is_up(&self) -> bool {
        self.sock.is_up()
    }

    fn name(&self) -> String {
        self.sock.name().to_string()
    }
}

/// Faults the in-process link injects, settable from any thread.
#[derive(Debug, Default)]
pub struct LinkFaults {
    /// Replies to drop (lost frames), counted down per frame.
    pub drop_next: AtomicU32,
    /// Replies to deliver late, counted down per frame.
    pub delay_next: AtomicU32,
    /// How late (µs).
    pub delay_us: AtomicU64,
    /// Replies to replace by malformed frames, counted down per frame.
    pub corrupt_next: AtomicU32,
    /// Link down: sends fail with "network down".
    pub down: AtomicBool,
    /// Sends to stall (the send call itself blocks), counted down per
    /// frame: a send that outlasts its frame's timeout, as a congested or
    /// flapping interface does.
    pub stall_send_next: AtomicU32,
    /// How long a stalled send blocks (µs).
    pub stall_send_us: AtomicU64,
    /// Every reply to a frame sent before this instant is lost: an outage
    /// measured in time, as a real cable or switch fault is (see
    /// [`drop_for`](Self::drop_for)).
    drop_until: Mutex<Option<Instant>>,
    /// Replies to frames sent before this instant come late, by a
    /// pseudo-random time in a range (see [`slow_for`](Self::slow_for)).
    slow: Mutex<Option<SlowReplies>>,
}

/// A window of slow replies: until `until`, each reply is delayed by a
/// time drawn uniformly from `min_us..=max_us` (xorshift, seeded).
#[derive(Debug, Clone, Copy)]
struct SlowReplies {
    until: Instant,
    min_us: u64,
    max_us: u64,
    rng: u64,
}

impl LinkFaults {
    /// Loses every reply for the next `outage` of real time, however many
    /// frames the MainDevice sends meanwhile (re-initialisation attempts
    /// included), then delivers again.
    pub fn drop_for(&self, outage: Duration) {
        *self.drop_until.lock().unwrap_or_else(|e| e.into_inner()) = Some(Instant::now() + outage);
    }

    /// Delays every reply for the next `window` of real time by a time
    /// drawn from `min_us..=max_us` (deterministic for a `seed`): a loaded
    /// or slow segment, as drives busy with their own start-up answer
    /// mailbox and EEPROM reads late. Replies are delivered in the order
    /// they become due, so a later frame may overtake an earlier one.
    pub fn slow_for(&self, window: Duration, min_us: u64, max_us: u64, seed: u64) {
        *self.slow.lock().unwrap_or_else(|e| e.into_inner()) = Some(SlowReplies {
            until: Instant::now() + window,
            min_us: min_us.min(max_us),
            max_us: max_us.max(min_us),
            rng: seed | 1,
        });
    }

    /// The extra delay of a reply to a frame sent at `now` (µs).
    fn slow_delay_us(&self, now: Instant) -> u64 {
        let mut g = self.slow.lock().unwrap_or_else(|e| e.into_inner());
        let Some(s) = g.as_mut().filter(|s| now < s.until) else {
            return 0;
        };
        s.rng ^= s.rng << 13;
        s.rng ^= s.rng >> 7;
        s.rng ^= s.rng << 17;
        s.min_us + s.rng % (s.max_us - s.min_us + 1)
    }

    /// Whether a frame sent at `now` falls in an outage set by
    /// [`drop_for`](Self::drop_for).
    fn in_outage(&self, now: Instant) -> bool {
        self.drop_until
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_some_and(|until| now < until)
    }
}

/// A host clock set by hand, for an [`EmulatedLink`] whose segment must
/// see explicitly driven time (deterministic DC tests): the segment sees
/// frames at the time last set, however long they really took.
#[derive(Debug, Default)]
pub struct ManualClock {
    ns: AtomicU64,
}

impl ManualClock {
    /// A clock at `ns`.
    pub fn new(ns: u64) -> Self {
        ManualClock {
            ns: AtomicU64::new(ns),
        }
    }

    /// Sets the time (ns).
    pub fn set_ns(&self, ns: u64) {
        self.ns.store(ns, Ordering::SeqCst);
    }

    /// The time (ns).
    pub fn ns(&self) -> u64 {
        self.ns.load(Ordering::SeqCst)
    }
}

/// The emulated segment in the same process: each frame goes through the
/// segment and its reply is queued for the receive side.
#[derive(Debug)]
pub struct EmulatedLink {
    segment: Arc<Mutex<Segment>>,
    faults: Arc<LinkFaults>,
    replies: VecDeque<(Instant, Vec<u8>)>,
    start: Instant,
    /// Host time given to the segment; None: real time since `start`.
    clock: Option<Arc<ManualClock>>,
}

impl EmulatedLink {
    /// A link to `segment` with fault switches `faults`.
    pub fn new(segment: Arc<Mutex<Segment>>, faults: Arc<LinkFaults>) -> Self {
        EmulatedLink {
            segment,
            faults,
            replies: VecDeque::new(),
            start: Instant::now(),
            clock: None,
        }
    }

    /// A link whose segment sees the time of `clock` instead of real time.
    pub fn with_manual_clock(
        segment: Arc<Mutex<Segment>>,
        faults: Arc<LinkFaults>,
        clock: Arc<ManualClock>,
    ) -> Self {
        EmulatedLink {
            clock: Some(clock),
            ..EmulatedLink::new(segment, faults)
        }
    }
}

fn take(a: &AtomicU32) -> bool {
    a.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| v.checked_sub(1))
        .is_ok()
}

impl Link for EmulatedLink {
    fn send(&mut self, frame: &[u8]) -> io::Result<()> {
        if take(&self.faults.stall_send_next) {
            std::thread::sleep(Duration::from_micros(
                self.faults.stall_send_us.load(Ordering::SeqCst),
            ));
        }
        if self.faults.down.load(Ordering::SeqCst) {
            return Err(io::Error::new(
                io::ErrorKind::NetworkDown,
                "emulated link down",
            ));
        }
        let mut f = frame.to_vec();
        let now = Instant::now();
        let ok = {
            let mut seg = self
                .segment
                .lock()
                .map_err(|_| io::Error::other("segment poisoned"))?;
            let t_ns = match &self.clock {
                Some(c) => c.ns(),
                None => (now - self.start).as_nanos() as u64,
            };
            seg.process_frame(&mut f, t_ns)
        };
        if !ok || self.faults.in_outage(now) || take(&self.faults.drop_next) {
            return Ok(());
        }
        if take(&self.faults.corrupt_next) {
            // EtherCAT type, but a header claiming more data than present.
            f.truncate(20);
            f[14] = 0xFF;
            f[15] = 0x17;
        }
        let at = if take(&self.faults.delay_next) {
            now + Duration::from_micros(self.faults.delay_us.load(Ordering::SeqCst))
        } else {
            now
        } + Duration::from_micros(self.faults.slow_delay_us(now));
        self.replies.push_back((at, f));
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        let now = Instant::now();
        let Some(i) = self.replies.iter().position(|(at, _)| *at <= now) else {
            return Ok(None);
        };
        let (_, f) = self.replies.remove(i).expect("index from position");
        let n = f.len().min(buf.len());
        buf[..n].copy_from_slice(&f[..n]);
        Ok(Some(n))
    }

    fn wait(&mut self, wake_fd: i32, timeout: Duration) {
        let now = Instant::now();
        let t = self
            .replies
            .iter()
            .map(|(at, _)| at.saturating_duration_since(now))
            .min()
            .map_or(timeout, |d| d.min(timeout));
        if !t.is_zero() {
            poll_readable(&[wake_fd], t);
        }
    }

    fn is_up(&self) -> bool {
        !self.faults.down.load(Ordering::SeqCst)
    }

    fn name(&self) -> String {
        "emulated".to_string()
    }
}
