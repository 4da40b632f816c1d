//! Absolute-time pacing of the control loop on CLOCK_MONOTONIC.

/// Nanoseconds on CLOCK_MONOTONIC.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// How the loop is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Sleep to absolute deadlines one period apart (the robot).
    RealTime,
    /// Do not sleep: run cycles back to back (simulation faster than real time).
    AsFastAsPossible,
}

/// What one wake-up looked like.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// How long after its deadline the thread woke (ns).
    pub latency_ns: u64,
    /// Whole periods missed since the previous wake-up (0 normally).
    pub missed: u64,
}

/// Sleeps to deadlines `period` apart with `clock_nanosleep(TIMER_ABSTIME)`,
/// so errors do not accumulate; after an overrun it skips the missed
/// deadlines instead of bursting to catch up.
pub struct Pacer {
    pacing: Pacing,
    period_ns: u64,
    next_ns: u64,
}

impl Pacer {
    /// A pacer whose first deadline is one period from now.
    pub fn new(period_ns: u64, pacing: Pacing) -> Self {
        Pacer {
            pacing,
            period_ns,
            next_ns: monotonic_ns() + period_ns,
        }
    }

    /// Sleeps until the next deadline and reports the wake-up.
    pub fn wait(&mut self) -> Wake {
        if self.pacing == Pacing::AsFastAsPossible {
            return Wake {
                latency_ns: 0,
                missed: 0,
            };
        }
        let deadline = self.next_ns;
        let ts = libc::timespec {
            tv_sec: (deadline / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: plain syscall on a timespec we own; EINTR is retried.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                break;
            }
        }
        let now = monotonic_ns();
        let latency_ns = now.saturating_sub(deadline);
        let missed = latency_ns / self.period_ns;
        self.next_ns = deadline + (missed + 1) * self.period_ns;
        Wake { latency_ns, missed }
    }

    /// Moves the next deadline (and with it every later one) by
    /// `delta_ns` (positive: later): how the loop follows a bus clock
    /// (`DriveBus::cycle_correction_ns`, EtherCAT DC). Large moves are the
    /// caller's to bound; this only keeps the deadline from going negative.
    pub fn shift_next_ns(&mut self, delta_ns: i64) {
        self.next_ns = self.next_ns.saturating_add_signed(delta_ns);
    }

    /// The next deadline (ns on CLOCK_MONOTONIC).
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// The control period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_moves_the_next_deadline_and_keeps_the_period() {
        let mut p = Pacer::new(1_000_000, Pacing::AsFastAsPossible);
        let d0 = p.next_deadline_ns();
        p.shift_next_ns(-100);
        assert_eq!(p.next_deadline_ns(), d0 - 100);
        p.shift_next_ns(250);
        assert_eq!(p.next_deadline_ns(), d0 + 150);
        assert_eq!(p.period_ns(), 1_000_000);
    }

    #[test]
    fn deadlines_do_not_drift() {
        // 50 periods of 2 ms take 100 ms plus at most the last wake-up's
        // latency: absolute deadlines do not accumulate per-cycle error.
        let mut p = Pacer::new(2_000_000, Pacing::RealTime);
        let start = monotonic_ns();
        let mut last = Wake {
            latency_ns: 0,
            missed: 0,
        };
        let mut missed = 0;
        for _ in 0..50 {
            last = p.wait();
            missed += last.missed;
        }
        let elapsed = monotonic_ns() - start;
        let ideal = (50 + missed) * 2_000_000;
        assert!(
            elapsed + 2_000_000 >= ideal,
            "woke early: {elapsed} < {ideal}"
        );
        assert!(
            elapsed <= ideal + 2_000_000 + last.latency_ns,
            "drifted: {elapsed} vs {ideal}"
        );
    }

    #[test]
    fn overrun_skips_missed_deadlines() {
        let mut p = Pacer::new(1_000_000, Pacing::RealTime);
        p.wait();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let w = p.wait();
        assert!(w.missed >= 4, "{w:?}");
        // The next deadline is in the future again: no burst of instant wake-ups.
        let w2 = p.wait();
        assert!(w2.missed <= 1, "{w2:?}");
    }
}
