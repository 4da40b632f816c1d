//! Raw Ethernet (AF_PACKET) sockets for EtherCAT frames, and a server that
//! answers frames arriving on an interface with an emulated segment (the
//! "SubDevice end" of a veth pair).

use crate::segment::{ETHERCAT_ETHERTYPE, Segment};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A non-blocking AF_PACKET socket bound to one interface, EtherCAT only.
#[derive(Debug)]
pub struct RawSocket {
    fd: OwnedFd,
    ifindex: i32,
    name: String,
}

fn ifreq(name: &str) -> io::Result<libc::ifreq> {
    if name.is_empty() || name.len() >= libc::IFNAMSIZ {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("bad interface name {name:?}"),
        ));
    }
    // SAFETY: ifreq is plain old data; all-zero is a valid value.
    let mut r: libc::ifreq = unsafe { std::mem::zeroed() };
    for (d, s) in r.ifr_name.iter_mut().zip(name.bytes()) {
        *d = s as libc::c_char;
    }
    Ok(r)
}

impl RawSocket {
    /// Opens a socket on interface `name` (needs CAP_NET_RAW).
    pub fn open(name: &str) -> io::Result<Self> {
        let proto = (ETHERCAT_ETHERTYPE).to_be() as i32;
        // SAFETY: plain syscall; ownership of the fd is taken right after.
        let fd = unsafe {
            libc::socket(
                libc::AF_PACKET,
                libc::SOCK_RAW | libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC,
                proto,
            )
        };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: fd is a fresh descriptor we own.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        let mut r = ifreq(name)?;
        // SAFETY: SIOCGIFINDEX fills ifr_ifindex of a valid ifreq.
        if unsafe { libc::ioctl(fd.as_raw_fd(), libc::SIOCGIFINDEX as _, &mut r) } < 0 {
            return Err(io::Error::new(
                io::ErrorKind::NotFound,
                format!("interface {name}: {}", io::Error::last_os_error()),
            ));
        }
        // SAFETY: union field written by SIOCGIFINDEX.
        let ifindex = unsafe { r.ifr_ifru.ifru_ifindex };
        // SAFETY: sockaddr_ll is plain old data.
        let mut sll: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        sll.sll_family = libc::AF_PACKET as u16;
        sll.sll_protocol = ETHERCAT_ETHERTYPE.to_be();
        sll.sll_ifindex = ifindex;
        // SAFETY: binds our socket to a valid sockaddr_ll of the right size.
        let rc = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&sll as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as u32,
            )
        };
        if rc < 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(RawSocket {
            fd,
            ifindex,
            name: name.to_string(),
        })
    }

    /// The interface name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The raw descriptor (for poll).
    pub fn raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }

    /// The interface index.
    pub fn ifindex(&self) -> i32 {
        self.ifindex
    }

    /// Sends one frame.
    pub fn send(&self, frame: &[u8]) -> io::Result<()> {
        // SAFETY: sends frame.len() bytes from a valid slice.
        let n = unsafe { libc::send(self.fd.as_raw_fd(), frame.as_ptr().cast(), frame.len(), 0) };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        if n as usize != frame.len() {
            return Err(io::Error::new(
                io::ErrorKind::WriteZero,
                "partial frame sent",
            ));
        }
        Ok(())
    }

    /// Receives one frame sent by another host (our own outgoing frames,
    /// which packet sockets also see, are skipped). None when none is ready.
    pub fn recv(&self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        loop {
            // SAFETY: sockaddr_ll is plain old data.
            let mut from: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
            let mut len = std::mem::size_of::<libc::sockaddr_ll>() as u32;
            // SAFETY: receives into a valid buffer and address of given sizes.
            let n = unsafe {
                libc::recvfrom(
                    self.fd.as_raw_fd(),
                    buf.as_mut_ptr().cast(),
                    buf.len(),
                    libc::MSG_DONTWAIT,
                    (&mut from as *mut libc::sockaddr_ll).cast(),
                    &mut len,
                )
            };
            if n < 0 {
                let e = io::Error::last_os_error();
                return match e.kind() {
                    io::ErrorKind::WouldBlock => Ok(None),
                    io::ErrorKind::Interrupted => continue,
                    _ => Err(e),
                };
            }
            if from.sll_pkttype == libc::PACKET_OUTGOING {
                continue;
            }
            return Ok(Some(n as usize));
        }
    }

    /// Whether the interface is up with carrier (IFF_UP and IFF_RUNNING).
    pub fn is_up(&self) -> bool {
        let Ok(mut r) = ifreq(&self.name) else {
            return false;
        };
        // SAFETY: SIOCGIFFLAGS fills ifr_flags of a valid ifreq.
        if unsafe { libc::ioctl(self.fd.as_raw_fd(), libc::SIOCGIFFLAGS as _, &mut r) } < 0 {
            return false;
        }
        // SAFETY: union field written by SIOCGIFFLAGS.
        let flags = unsafe { r.ifr_ifru.ifru_flags } as i32;
        flags & libc::IFF_UP != 0 && flags & libc::IFF_RUNNING != 0
    }
}

/// Faults a [`SegmentServer`] injects into its replies.
#[derive(Debug, Default)]
pub struct ServerFaults {
    /// Replies to drop, counted down per frame.
    pub drop_next: AtomicU32,
    /// Replies to send late, counted down per frame.
    pub delay_next: AtomicU32,
    /// How late (µs).
    pub delay_us: AtomicU64,
}

/// Answers EtherCAT frames on an interface with a segment, in a thread,
/// until dropped.
pub struct SegmentServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    faults: Arc<ServerFaults>,
}

impl std::fmt::Debug for SegmentServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SegmentServer").finish()
    }
}

impl SegmentServer {
    /// Serves `segment` on interface `name`. Time for the segment (DC,
    /// watchdogs) counts from this call. The thread asks for SCHED_FIFO
    /// priority 70 (like a real segment, it must answer at once); without
    /// permission it runs at normal priority.
    pub fn start(name: &str, segment: Arc<Mutex<Segment>>) -> io::Result<Self> {
        let sock = RawSocket::open(name)?;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let faults = Arc::new(ServerFaults::default());
        let f = faults.clone();
        let take = |a: &AtomicU32| {
            a.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| v.checked_sub(1))
                .is_ok()
        };
        let thread = std::thread::Builder::new()
            .name(format!("ecat-emu-{name}"))
            .spawn(move || {
                let start = Instant::now();
                let mut buf = [0u8; 1536];
                while !s.load(Ordering::Acquire) {
                    match sock.recv(&mut buf) {
                        Ok(Some(n)) => {
                            let now_ns = start.elapsed().as_nanos() as u64;
                            let ok = segment
                                .lock()
                                .map(|mut seg| seg.process_frame(&mut buf[..n], now_ns))
                                .unwrap_or(false);
                            if ok && !take(&f.drop_next) {
                                if take(&f.delay_next) {
                                    // A late reply; the server answers
                                    // nothing else meanwhile.
                                    let us = f.delay_us.load(Ordering::SeqCst);
                                    std::thread::sleep(Duration::from_micros(us));
                                }
                                let _ = sock.send(&buf[..n]);
                            }
                        }
                        Ok(None) => {
                            if let Ok(mut seg) = segment.lock() {
                                seg.tick(start.elapsed().as_nanos() as u64);
                            }
                            wait_readable(sock.raw_fd(), Duration::from_millis(5));
                        }
                        Err(_) => {
                            // Link down: poll may return at once; do not
                            // spin at real-time priority.
                            if let Ok(mut seg) = segment.lock() {
                                seg.tick(start.elapsed().as_nanos() as u64);
                            }
                            std::thread::sleep(Duration::from_millis(1));
                        }
                    }
                }
            })?;
        Ok(SegmentServer {
            stop,
            thread: Some(thread),
            faults,
        })
    }

    /// The fault switches.
    pub fn faults(&self) -> Arc<ServerFaults> {
        self.faults.clone()
    }
}

impl Drop for SegmentServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn wait_readable(fd: RawFd, timeout: Duration) {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid pollfd, valid timespec.
    unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
}
