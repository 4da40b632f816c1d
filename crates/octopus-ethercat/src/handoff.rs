//! A wait-free, allocation-free handoff between the control thread and
//! the recovery thread: the control thread posts one job (moving the bus
//! group into it), the recovery thread takes it, works on it for as long
//! as it needs, and posts the result (moving the group back). One atomic
//! state says who owns the two slots; neither side ever waits for the
//! other, and the only system call on the control side is the unpark that
//! wakes the recovery thread when a job is posted.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::thread::Thread;
use std::time::Duration;

const IDLE: u8 = 0;
const POSTED: u8 = 1;
const WORKING: u8 = 2;
const DONE: u8 = 3;

/// The shared slots (see the module docs).
pub(crate) struct Handoff<J, R> {
    state: AtomicU8,
    stop: AtomicBool,
    job: UnsafeCell<Option<J>>,
    result: UnsafeCell<Option<R>>,
    worker: std::sync::OnceLock<Thread>,
}

// SAFETY: `job` is written by the control side only in IDLE and read by the
// worker only after it moved POSTED -> WORKING; `result` is written by the
// worker only in WORKING and read by the control side only in DONE. The
// Release stores and Acquire loads of `state` order those accesses, so no
// slot is ever touched by both threads at once. J and R move between
// threads, hence `Send`.
unsafe impl<J: Send, R: Send> Sync for Handoff<J, R> {}

impl<J, R> Handoff<J, R> {
    /// Empty slots, no worker registered yet.
    pub(crate) fn new() -> Self {
        Handoff {
            state: AtomicU8::new(IDLE),
            stop: AtomicBool::new(false),
            job: UnsafeCell::new(None),
            result: UnsafeCell::new(None),
            worker: std::sync::OnceLock::new(),
        }
    }

    /// Control side: whether no job is posted or under way and no result
    /// is waiting.
    pub(crate) fn idle(&self) -> bool {
        self.state.load(Ordering::Acquire) == IDLE
    }

    /// Control side: posts `job` if idle (else gives it back) and wakes
    /// the worker.
    pub(crate) fn post(&self, job: J) -> Result<(), J> {
        if self.state.load(Ordering::Acquire) != IDLE {
            return Err(job);
        }
        // SAFETY: IDLE: the control side owns the job slot (see above).
        unsafe { *self.job.get() = Some(job) };
        self.state.store(POSTED, Ordering::Release);
        if let Some(t) = self.worker.get() {
            t.unpark();
        }
        Ok(())
    }

    /// Control side: the result, if the worker posted one; the handoff is
    /// idle again afterwards.
    pub(crate) fn take_result(&self) -> Option<R> {
        if self.state.load(Ordering::Acquire) != DONE {
            return None;
        }
        // SAFETY: DONE: the control side owns the result slot.
        let r = unsafe { (*self.result.get()).take() };
        self.state.store(IDLE, Ordering::Release);
        r
    }

    /// Worker side: registers the calling thread as the one to wake.
    pub(crate) fn register_worker(&self) {
        let _ = self.worker.set(std::thread::current());
    }

    /// Worker side: waits (up to `timeout`) for a job and takes it. None on
    /// timeout or when stopped.
    pub(crate) fn wait_job(&self, timeout: Duration) -> Option<J> {
        if self.stopped() {
            return None;
        }
        if self
            .state
            .compare_exchange(POSTED, WORKING, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            std::thread::park_timeout(timeout);
            if self
                .state
                .compare_exchange(POSTED, WORKING, Ordering::Acquire, Ordering::Relaxed)
                .is_err()
            {
                return None;
            }
        }
        // SAFETY: WORKING: the worker owns the job slot.
        unsafe { (*self.job.get()).take() }
    }

    /// Worker side: posts the result of the job it took.
    pub(crate) fn finish(&self, result: R) {
        debug_assert_eq!(self.state.load(Ordering::Acquire), WORKING);
        // SAFETY: WORKING: the worker owns the result slot.
        unsafe { *self.result.get() = Some(result) };
        self.state.store(DONE, Ordering::Release);
    }

    /// Asks the worker to end (it sees it at its next wait).
    pub(crate) fn stop(&self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.worker.get() {
            t.unpark();
        }
    }

    /// Whether [`stop`](Self::stop) was called.
    pub(crate) fn stopped(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn jobs_and_results_cross_in_order_and_one_at_a_time() {
        let h: Arc<Handoff<Vec<u32>, u32>> = Arc::new(Handoff::new());
        let w = h.clone();
        let worker = std::thread::spawn(move || {
            w.register_worker();
            let mut done = 0;
            while !w.stopped() {
                if let Some(job) = w.wait_job(Duration::from_millis(50)) {
                    w.finish(job.iter().sum());
                    done += 1;
                }
            }
            done
        });
        let mut sums = Vec::new();
        for k in 0..200u32 {
            let job = vec![k, k, 1];
            assert!(h.post(job).is_ok());
            // A second job while one is under way is refused, not queued.
            assert!(h.post(vec![0]).is_err());
            let r = loop {
                if let Some(r) = h.take_result() {
                    break r;
                }
                std::thread::yield_now();
            };
            sums.push(r);
            assert!(h.idle());
        }
        h.stop();
        assert_eq!(worker.join().unwrap(), 200);
        assert_eq!(sums, (0..200u32).map(|k| 2 * k + 1).collect::<Vec<_>>());
    }
}
