//! Test support shared by the workspace.
//!
//! Linking this crate installs [`CountingAllocator`] as the global
//! allocator. It counts only on a thread that asked for it, inside
//! [`count_allocations`], so the test harness's own threads (printing,
//! bookkeeping) are never blamed on the code under test.
#![deny(missing_docs)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator, counting allocations of armed threads.
pub struct CountingAllocator;

fn note() {
    // `try_with`: the allocator also runs while thread-locals are torn down.
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator; the
// counting touches only const-initialised thread-locals (no allocation).
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Starts (`true`) or stops counting this thread's allocations, for tests
/// whose counted region is interleaved with uncounted set-up.
pub fn set_counting(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Allocations counted on this thread since the last [`reset_count`].
pub fn allocations() -> u64 {
    COUNT.with(|c| c.get())
}

/// Sets this thread's count back to zero.
pub fn reset_count() {
    COUNT.with(|c| c.set(0));
}

/// Runs `f` on this thread and returns its result with the number of heap
/// allocations and reallocations it made on this thread.
pub fn count_allocations<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, COUNT.with(|c| c.get()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_what_the_closure_allocates_and_nothing_else() {
        let (_, none) = count_allocations(|| 1 + 1);
        assert_eq!(none, 0);
        let (b, one) = count_allocations(|| std::hint::black_box(Box::new(7u64)));
        assert_eq!((*b, one), (7, 1));
        let (v, grows) = count_allocations(|| {
            let mut v: Vec<u8> = Vec::with_capacity(1);
            v.extend_from_slice(&[1, 2, 3, 4]);
            v
        });
        assert_eq!(v.len(), 4);
        assert_eq!(grows, 2, "one allocation and one reallocation");
        // Another thread's allocations are not counted: 1000 boxes there,
        // only the spawn's own handful of allocations here.
        let (_, other) = count_allocations(|| {
            std::thread::spawn(|| {
                for i in 0..1000u64 {
                    std::hint::black_box(Box::new(i));
                }
            })
            .join()
            .unwrap()
        });
        assert!(other < 50, "the other thread's boxes were counted: {other}");
    }
}
