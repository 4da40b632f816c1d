//! Running ethercrab's futures from the synchronous bus API without
//! allocating, without locks shared with other threads and without
//! syscalls other than the wait for the reply.
//!
//! Two parts:
//!
//! - **The timer.** ethercrab arms one timer per frame (the PDU timeout)
//!   and one per wait-loop delay. With its `std` feature that timer is
//!   `async_io::Timer`, whose registration goes through async-io's global
//!   reactor: a mutex shared with async-io's own thread and a `BTreeMap`
//!   that allocates nodes (16 to 1223 allocations per 1000 cycles were
//!   measured, see `tests/no_alloc.rs`). We build ethercrab without `std`,
//!   so its timer is `embassy_time::Timer`, and provide embassy's time
//!   driver here: [`now`](TimeDriver) reads CLOCK_MONOTONIC (vDSO, no
//!   syscall) and `schedule_wake` only records the earliest deadline in a
//!   thread-local cell of the thread polling the future.
//! - **The executor.** [`block_on`] polls a future with a waker whose data
//!   is this thread's [`Parker`] (allocated once per thread, then reused
//!   forever, so a waker clone kept by ethercrab can never dangle). It
//!   sleeps in `park_timeout` until the transport thread wakes it (a reply
//!   arrived) or the earliest recorded timer deadline passes, then polls
//!   again. `park_timeout` is a futex wait: the only syscall, and it stands
//!   for waiting on the bus.
//!
//! Every poll re-registers every pending timer of the future (ethercrab's
//! futures are plain `async fn`s and joins that poll all their parts), so
//! the deadline cell is reset before each poll and holds exactly the
//! deadlines still wanted.
//!
//! A timer polled outside [`block_on`] (another executor) is woken at once
//! on every poll: correct, but that executor spins. The crate never does
//! this; with the `ethercrab-task` feature ethercrab's timers are async-io's
//! again and this driver is unused.

use std::cell::Cell;
use std::future::Future;
use std::pin::pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::task::{Context, Poll, RawWaker, RawWakerVTable, Waker};
use std::thread::Thread;
use std::time::Duration;

/// Ticks per second of embassy-time (its default, 1 MHz: timeouts in µs).
const TICK_HZ: u64 = 1_000_000;

fn now_ticks() -> u64 {
    octopus_rt::monotonic_ns() / (1_000_000_000 / TICK_HZ)
}

thread_local! {
    /// Earliest timer deadline (ticks) registered during the current poll
    /// of [`block_on`] on this thread; `u64::MAX`: none.
    static DEADLINE: Cell<u64> = const { Cell::new(u64::MAX) };
    /// Whether this thread is inside [`block_on`].
    static IN_BLOCK_ON: Cell<bool> = const { Cell::new(false) };
    /// This thread's parker, leaked on first use.
    static PARKER: Cell<Option<&'static Parker>> = const { Cell::new(None) };
}

/// embassy-time's driver: CLOCK_MONOTONIC and the thread-local deadline.
struct TimeDriver;

impl embassy_time_driver::Driver for TimeDriver {
    fn now(&self) -> u64 {
        now_ticks()
    }

    fn schedule_wake(&self, at: u64, waker: &Waker) {
        if IN_BLOCK_ON.with(Cell::get) {
            DEADLINE.with(|d| d.set(d.get().min(at)));
        } else {
            waker.wake_by_ref();
        }
    }
}

embassy_time_driver::time_driver_impl!(static DRIVER: TimeDriver = TimeDriver);

/// What a waker of [`block_on`] points at: a flag and the thread to unpark.
struct Parker {
    notified: AtomicBool,
    thread: Thread,
}

impl Parker {
    /// This thread's parker (allocated on the first call on each thread).
    fn current() -> &'static Parker {
        PARKER.with(|p| {
            p.get().unwrap_or_else(|| {
                let leaked: &'static Parker = Box::leak(Box::new(Parker {
                    notified: AtomicBool::new(false),
                    thread: std::thread::current(),
                }));
                p.set(Some(leaked));
                leaked
            })
        })
    }
}

const VTABLE: RawWakerVTable = RawWakerVTable::new(clone, wake, wake, drop_waker);

fn clone(data: *const ()) -> RawWaker {
    RawWaker::new(data, &VTABLE)
}

fn wake(data: *const ()) {
    // SAFETY: data is a `&'static Parker` (see `block_on`); never freed.
    let p = unsafe { &*(data as *const Parker) };
    p.notified.store(true, Ordering::Release);
    p.thread.unpark();
}

fn drop_waker(_: *const ()) {}

/// Runs `future` on this thread until it completes or `within` passes;
/// None (and the future dropped) when the time ran out. The cyclic
/// exchange's own timeout: shorter than the start-up frame timeout
/// ethercrab holds, and never retried. Allocates nothing.
pub(crate) fn block_on_within<F: Future>(future: F, within: Duration) -> Option<F::Output> {
    let until = now_ticks() + within.as_micros() as u64;
    let mut future = pin!(future);
    block_on(std::future::poll_fn(move |cx| {
        if let Poll::Ready(v) = future.as_mut().poll(cx) {
            return Poll::Ready(Some(v));
        }
        if now_ticks() >= until {
            return Poll::Ready(None);
        }
        // Wake for our own deadline too.
        if IN_BLOCK_ON.with(Cell::get) {
            DEADLINE.with(|d| d.set(d.get().min(until)));
        }
        Poll::Pending
    }))
}

/// Runs `future` to completion on this thread (see the module docs).
///
/// After the first call on a thread it allocates nothing.
pub(crate) fn block_on<F: Future>(future: F) -> F::Output {
    let parker = Parker::current();
    // SAFETY: the vtable's functions treat data as a `&'static Parker`,
    // which lives for the rest of the program; clone and drop do nothing.
    let waker = unsafe { Waker::from_raw(RawWaker::new(parker as *const _ as *const (), &VTABLE)) };
    let mut cx = Context::from_waker(&waker);
    let mut future = pin!(future);
    let outer = IN_BLOCK_ON.with(|b| b.replace(true));
    let saved = DEADLINE.with(Cell::get);
    let out = loop {
        parker.notified.store(false, Ordering::Release);
        DEADLINE.with(|d| d.set(u64::MAX));
        if let Poll::Ready(v) = future.as_mut().poll(&mut cx) {
            break v;
        }
        let deadline = DEADLINE.with(Cell::get);
        while !parker.notified.swap(false, Ordering::Acquire) {
            let now = now_ticks();
            if now >= deadline {
                break;
            }
            // Ticks are µs; wait at most 100 ms per park so a lost wake-up
            // can only cost that much.
            let wait_us = (deadline - now).min(100_000);
            std::thread::park_timeout(Duration::from_micros(wait_us));
        }
    };
    DEADLINE.with(|d| d.set(saved));
    IN_BLOCK_ON.with(|b| b.set(outer));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cargo unifies features: one crate depending on ethercrab with its
    /// default features would switch its timers back to async-io's for the
    /// whole build, and their allocations depend on load (none on a quiet
    /// machine), so the allocation test alone might not notice. ethercrab's
    /// `DefaultLock` tells which build we got: `RwLock<(), spin::Yield>`
    /// with `std`, `RwLock<(), spin::Spin>` without (the default parameter,
    /// which `type_name` leaves out).
    #[cfg(not(feature = "ethercrab-task"))]
    #[test]
    fn ethercrab_is_built_without_std() {
        let lock = std::any::type_name::<ethercrab::DefaultLock>();
        assert!(
            !lock.contains("Yield"),
            "ethercrab built with its std feature (DefaultLock = {lock}): its timers are async-io's again"
        );
    }

    #[test]
    fn a_deadline_ends_a_future_that_never_completes() {
        let t0 = std::time::Instant::now();
        let r = block_on_within(std::future::pending::<()>(), Duration::from_millis(3));
        assert_eq!(r, None);
        assert!(t0.elapsed() >= Duration::from_millis(3));
        let r = block_on_within(
            embassy_time::Timer::after(embassy_time::Duration::from_millis(1)),
            Duration::from_secs(5),
        );
        assert_eq!(r, Some(()));
    }

    #[test]
    fn a_timer_alone_completes_after_its_deadline() {
        let t0 = std::time::Instant::now();
        block_on(embassy_time::Timer::after(
            embassy_time::Duration::from_millis(3),
        ));
        assert!(t0.elapsed() >= Duration::from_millis(3));
    }

    #[test]
    fn a_wake_from_another_thread_resumes_the_future() {
        let flag = std::sync::Arc::new(AtomicBool::new(false));
        let f2 = flag.clone();
        let mut spawned = false;
        let done = block_on(std::future::poll_fn(|cx| {
            if flag.load(Ordering::Acquire) {
                return Poll::Ready(true);
            }
            if !spawned {
                spawned = true;
                let w = cx.waker().clone();
                let f3 = f2.clone();
                std::thread::spawn(move || {
                    std::thread::sleep(Duration::from_millis(2));
                    f3.store(true, Ordering::Release);
                    w.wake();
                });
            }
            Poll::Pending
        }));
        assert!(done);
    }
}
