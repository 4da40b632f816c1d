//! Our own transport loop on ethercrab's public `PduTx`/`PduRx` API. Unlike
//! ethercrab's bundled `tx_rx_task` (which ends for good on a send error or
//! a reply after its PDU timeout, ethercrab issue 293) it counts and
//! survives lost, late and malformed frames, send errors and the link going
//! down, and keeps serving frames until told to stop.

use ethercrab::{PduRx, PduTx, ReceiveAction};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::task::{Wake, Waker};
use std::thread::JoinHandle;
use std::time::Duration;

/// Largest Ethernet frame handled.
pub const MAX_FRAME: usize = 1536;

/// A frame link: raw socket, in-process segment, …
pub trait Link: Send {
    /// Sends one Ethernet frame.
    fn send(&mut self, frame: &[u8]) -> io::Result<()>;
    /// Receives one frame if one is ready (never blocks).
    fn recv(&mut self, buf: &mut [u8]) -> io::Result<Option<usize>>;
    /// Blocks until a frame may be ready, `wake_fd` becomes readable, or
    /// `timeout` passes.
    fn wait(&mut self, wake_fd: i32, timeout: Duration);
    /// Whether the link is up (carrier present).
    fn is_up(&self) -> bool;
    /// A name for messages (interface name).
    fn name(&self) -> String;
}

/// Counters the transport keeps; read them from any thread.
#[derive(Debug, Default)]
pub struct TransportStats {
    /// Frames sent.
    pub sent: AtomicU64,
    /// Send errors (link down, buffer full).
    pub send_errors: AtomicU64,
    /// Replies matched to a waiting frame.
    pub received: AtomicU64,
    /// Frames ignored (not EtherCAT, or our own unmarked frames).
    pub ignored: AtomicU64,
    /// Replies ethercrab refused: late (after the PDU timeout), unknown
    /// index, malformed.
    pub rejected: AtomicU64,
    /// Receive errors from the link.
    pub recv_errors: AtomicU64,
    /// Whether the thread got its real-time priority (1) or not (0).
    pub realtime: AtomicU64,
}

/// Snapshot of [`TransportStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TransportCounts {
    /// Frames sent.
    pub sent: u64,
    /// Send errors.
    pub send_errors: u64,
    /// Replies matched.
    pub received: u64,
    /// Frames ignored.
    pub ignored: u64,
    /// Replies refused (late, unknown, malformed).
    pub rejected: u64,
    /// Receive errors.
    pub recv_errors: u64,
    /// The loop runs with SCHED_FIFO real-time priority.
    pub realtime: bool,
}

impl TransportStats {
    /// The current counts.
    pub fn snapshot(&self) -> TransportCounts {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        TransportCounts {
            sent: l(&self.sent),
            send_errors: l(&self.send_errors),
            received: l(&self.received),
            ignored: l(&self.ignored),
            rejected: l(&self.rejected),
            recv_errors: l(&self.recv_errors),
            realtime: l(&self.realtime) != 0,
        }
    }
}

/// Waker that makes an eventfd readable, so the loop can sleep in poll().
struct EventFdWaker {
    fd: OwnedFd,
}

impl EventFdWaker {
    fn new() -> io::Result<Self> {
        // SAFETY: plain syscall; the fd is owned from here on.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: fd is a fresh, valid descriptor we own.
        Ok(EventFdWaker {
            fd: unsafe { OwnedFd::from_raw_fd(fd) },
        })
    }

    fn drain(&self) {
        let mut v = 0u64;
        // SAFETY: reads 8 bytes into a u64 from our own eventfd.
        unsafe { libc::read(self.fd.as_raw_fd(), (&mut v as *mut u64).cast(), 8) };
    }
}

impl Wake for EventFdWaker {
    fn wake(self: Arc<Self>) {
        self.wake_by_ref();
    }

    fn wake_by_ref(self: &Arc<Self>) {
        let v = 1u64;
        // SAFETY: writes 8 bytes from a u64 to our own eventfd.
        unsafe { libc::write(self.fd.as_raw_fd(), (&v as *const u64).cast(), 8) };
    }
}

/// The running transport thread.
pub struct Transport {
    stop: Arc<AtomicBool>,
    waker: Arc<EventFdWaker>,
    thread: Option<JoinHandle<()>>,
    stats: Arc<TransportStats>,
    link_up: Arc<AtomicBool>,
}

impl std::fmt::Debug for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Transport")
            .field("stats", &self.stats.snapshot())
            .finish()
    }
}

impl Transport {
    /// Starts the loop on `link` with ethercrab's frame queues, at
    /// SCHED_FIFO priority `rt_priority` (1–99; 0 or no permission: normal
    /// scheduling, see [`TransportCounts::realtime`]).
    pub fn spawn(
        mut tx: PduTx<'static>,
        mut rx: PduRx<'static>,
        mut link: Box<dyn Link>,
        rt_priority: u8,
    ) -> io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let waker = Arc::new(EventFdWaker::new()?);
        let stats = Arc::new(TransportStats::default());
        let link_up = Arc::new(AtomicBool::new(link.is_up()));
        let (s, w, st, up) = (stop.clone(), waker.clone(), stats.clone(), link_up.clone());
        let thread = std::thread::Builder::new()
            .name(format!("ecat-tx-rx-{}", link.name()))
            .spawn(move || {
                let task_waker = Waker::from(w.clone());
                let mut buf = [0u8; MAX_FRAME];
                let wake_fd = w.fd.as_raw_fd();
                if rt_priority > 0 && set_fifo_priority(rt_priority) {
                    st.realtime.store(1, Ordering::Relaxed);
                }
                let mut last_link_check = std::time::Instant::now();
                while !s.load(Ordering::Acquire) {
                    tx.replace_waker(&task_waker);
                    let mut send_failed = false;
                    let mut recv_failed = false;
                    while let Some(frame) = tx.next_sendable_frame() {
                        let r = frame.send_blocking(|d| {
                            link.send(d)
                                .map(|()| d.len())
                                .map_err(|_| ethercrab::error::Error::SendFrame)
                        });
                        match r {
                            Ok(_) => {
                                st.sent.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(_) => {
                                // The frame stays queued; its future times out
                                // if the link does not come back in time.
                                st.send_errors.fetch_add(1, Ordering::Relaxed);
                                send_failed = true;
                                break;
                            }
                        }
                    }
                    loop {
                        match link.recv(&mut buf) {
                            Ok(Some(n)) => match rx.receive_frame(&buf[..n]) {
                                Ok(ReceiveAction::Processed) => {
                                    st.received.fetch_add(1, Ordering::Relaxed);
                                }
                                Ok(ReceiveAction::Ignored) => {
                                    st.ignored.fetch_add(1, Ordering::Relaxed);
                                }
                                Err(_) => {
                                    st.rejected.fetch_add(1, Ordering::Relaxed);
                                }
                            },
                            Ok(None) => break,
                            Err(_) => {
                                st.recv_errors.fetch_add(1, Ordering::Relaxed);
                                recv_failed = true;
                                break;
                            }
                        }
                    }
                    // Carrier check (a syscall) at most once a millisecond.
                    if last_link_check.elapsed() >= Duration::from_millis(1) || send_failed {
                        up.store(link.is_up(), Ordering::Relaxed);
                        last_link_check = std::time::Instant::now();
                    }
                    // Idle passes every 2 ms (link state); shorter passes
                    // cost cycle time over veth (measured).
                    let timeout = Duration::from_millis(2);
                    if send_failed || recv_failed {
                        // A dead link may make poll return at once: never
                        // spin at real-time priority.
                        std::thread::sleep(Duration::from_micros(500));
                    } else {
                        link.wait(wake_fd, timeout);
                    }
                    w.drain();
                }
            })?;
        Ok(Transport {
            stop,
            waker,
            thread: Some(thread),
            stats,
            link_up,
        })
    }

    /// Counters.
    pub fn stats(&self) -> TransportCounts {
        self.stats.snapshot()
    }

    /// Whether the link reported carrier at the last loop pass.
    pub fn link_up(&self) -> bool {
        self.link_up.load(Ordering::Relaxed)
    }
}

impl Drop for Transport {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        self.waker.wake_by_ref();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Gives the calling thread SCHED_FIFO priority `priority`; false if the
/// system refuses (no CAP_SYS_NICE).
pub fn set_fifo_priority(priority: u8) -> bool {
    let p = libc::sched_param {
        sched_priority: priority.clamp(1, 99) as i32,
    };
    // SAFETY: sets the scheduling policy of the calling thread only.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) == 0 }
}

/// Waits until one of `fds` is readable or `timeout` passes (µs resolution).
pub(crate) fn poll_readable(fds: &[i32], timeout: Duration) {
    let mut p: [libc::pollfd; 2] = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; 2];
    for (slot, &fd) in p.iter_mut().zip(fds) {
        *slot = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
    }
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: p holds fds.len() (≤ 2) initialised pollfd entries; ts is valid.
    unsafe {
        libc::ppoll(
            p.as_mut_ptr(),
            fds.len().min(2) as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
}
