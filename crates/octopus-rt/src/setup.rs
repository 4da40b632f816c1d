//! Real-time set-up of the calling thread. Each step that fails (typically
//! for lack of privileges) is reported, and the loop runs anyway at normal
//! priority: the caller warns once.

use std::fs::File;
use std::io::Write;

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// How the control thread should run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtConfig {
    /// SCHED_FIFO priority 1–99, or `None` to stay at normal priority.
    pub fifo_priority: Option<u8>,
    /// CPU to pin the thread to.
    pub cpu: Option<usize>,
    /// Lock all current and future memory (`mlockall`).
    pub lock_memory: bool,
    /// Stack bytes to touch up front so the loop never page-faults on it.
    pub prefault_stack_bytes: usize,
}

impl Default for RtConfig {
    fn default() -> Self {
        RtConfig {
            fifo_priority: Some(80),
            cpu: None,
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
        }
    }
}

/// What [`enter_realtime`] achieved; `warnings` lists every step that failed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO is in force.
    pub fifo: bool,
    /// The thread is pinned.
    pub pinned: bool,
    /// Memory is locked.
    pub memory_locked: bool,
    /// One line per failed step, naming it and the OS error.
    pub warnings: Vec<String>,
}

/// Applies `cfg` to the calling thread. Never fails: what could not be done
/// is in the report (e.g. without CAP_SYS_NICE the thread stays SCHED_OTHER).
pub fn enter_realtime(cfg: &RtConfig) -> RtReport {
    let mut report = RtReport::default();
    if cfg.lock_memory {
        // SAFETY: mlockall has no memory-safety preconditions.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            report.memory_locked = true;
        } else {
            report.warnings.push(format!(
                "mlockall failed ({}): memory may page-fault in the loop",
                std::io::Error::last_os_error()
            ));
        }
    }
    prefault_stack(cfg.prefault_stack_bytes);
    if let Some(cpu) = cfg.cpu {
        // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes inside it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc == 0 {
            report.pinned = true;
        } else {
            report.warnings.push(format!(
                "cannot pin to CPU {cpu} ({})",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(prio) = cfg.fifo_priority {
        match ThreadPriorityValue::try_from(prio) {
            Ok(v) if (1..=99).contains(&prio) => {
                match set_thread_priority_and_policy(
                    thread_native_id(),
                    ThreadPriority::Crossplatform(v),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                ) {
                    Ok(()) => report.fifo = true,
                    Err(e) => report.warnings.push(format!(
                        "SCHED_FIFO priority {prio} refused ({e:?}): running at normal priority; \
                         grant CAP_SYS_NICE or an rtprio limit"
                    )),
                }
            }
            _ => report.warnings.push(format!(
                "SCHED_FIFO priority {prio} is outside 1-99: running at normal priority"
            )),
        }
    }
    report
}

#[inline(never)]
fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    fn touch(depth: usize) {
        let mut buf = [0u8; CHUNK];
        // Keep the writes: the point is to fault the pages in now.
        std::hint::black_box(&mut buf);
        if depth > 1 {
            touch(depth - 1);
        }
    }
    touch(bytes.div_ceil(CHUNK).max(1));
}

/// Holds `/dev/cpu_dma_latency` at 0 µs while alive, keeping the CPUs out
/// of deep idle states (the kernel honours it only while the file is open).
pub struct DmaLatencyGuard {
    _file: File,
}

impl DmaLatencyGuard {
    /// Opens the device and writes 0; the error says why it could not.
    pub fn acquire() -> std::io::Result<Self> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")?;
        f.write_all(&0i32.to_ne_bytes())?;
        Ok(DmaLatencyGuard { _file: f })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn setup_reports_instead_of_failing() {
        // Whatever the privileges of the test runner, set-up returns and says
        // what it did; an out-of-range priority is always refused by us.
        let r = std::thread::spawn(|| {
            enter_realtime(&RtConfig {
                fifo_priority: Some(120),
                cpu: Some(0),
                lock_memory: false,
                prefault_stack_bytes: 64 * 1024,
            })
        })
        .join()
        .unwrap();
        assert!(!r.fifo);
        assert!(
            r.warnings.iter().any(|w| w.contains("outside 1-99")),
            "{r:?}"
        );
    }

    #[test]
    fn fifo_is_applied_or_the_reason_is_given() {
        let r = std::thread::spawn(|| {
            let r = enter_realtime(&RtConfig {
                fifo_priority: Some(10),
                cpu: None,
                lock_memory: false,
                prefault_stack_bytes: 0,
            });
            // SAFETY: querying the calling thread's policy.
            let policy = unsafe { libc::sched_getscheduler(0) };
            (r, policy)
        })
        .join()
        .unwrap();
        let (r, policy) = r;
        if r.fifo {
            assert_eq!(policy, libc::SCHED_FIFO);
        } else {
            assert!(r.warnings.iter().any(|w| w.contains("SCHED_FIFO")), "{r:?}");
        }
    }
}
