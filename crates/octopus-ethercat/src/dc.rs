//! Per-cycle distributed-clock (DC) drift compensation: keeps the control
//! loop's process-data frame at a fixed lead before SYNC0.
//!
//! The drives latch their outputs at SYNC0, which the DC reference clock
//! (the first DC drive) generates every cycle from its own crystal; the
//! control loop wakes on the host's clock. Two crystals differ by up to
//! ~100 ppm, so without correction the frame slides against SYNC0 by
//! 100 ppm × 1 ms = 100 ns per cycle (0.1 ms after a second, a whole
//! cycle after 10 s) and eventually arrives while the drives latch.
//!
//! Each cycle [`EthercatBus`](crate::EthercatBus) sends the process data
//! with ethercrab's `tx_rx_dc`, whose first datagram is an FRMW of the
//! reference clock's system time (0x0910): every other drive's clock is set
//! to it (so they follow the reference) and the MainDevice reads the time
//! `t` at which this frame passed the reference. With SYNC0 pulses at whole
//! multiples of the period `P` (ethercrab rounds the first pulse), the
//! frame's phase in the SYNC0 cycle is `t mod P` and it came
//! `P − (t mod P)` before the next SYNC0. [`DcPhaseLock`] adds back how
//! late the control thread woke this cycle (the pacer knows): what it
//! controls is the lead the frame would have had if the thread had woken
//! on its deadline, the *schedule's* lead, so wake-up jitter (one-sided,
//! up to hundreds of µs on a loaded machine) is not fed back into the
//! schedule. It compares that lead with the wanted one (`dc_sync0_lead_us`)
//! and returns how far to move the next wake-up: a PI controller whose
//! integral learns the crystals' rate difference, so the steady-state error
//! is zero even with a constant drift. What remains as noise is the send
//! path (wake-up to the frame passing the reference clock).

/// Proportional gain as 1/`KP_DIV`: a quarter of the phase error per cycle.
const KP_DIV: i64 = 4;
/// Integral gain as 1/`KI_DIV`.
///
/// With `e[k+1] = e[k] + r + u[k]` (phase error `e`, drift per cycle `r`,
/// correction `u = −(e/4 + Σe/64)`) the closed loop's poles are the roots of
/// `z² + (1/4 + 1/64 − 2) z + 3/4`: 0.91 and 0.82, real and inside the unit
/// circle (no overshoot, settled within about 50 cycles).
const KI_DIV: i64 = 64;

/// The phase controller of the DC drift compensation (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DcPhaseLock {
    period_ns: i64,
    lead_ns: i64,
    /// Sum of phase errors (ns), the integral state.
    error_sum_ns: i64,
    /// The last measurement.
    last: Option<DcCycle>,
}

/// One cycle's DC measurement and the correction derived from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DcCycle {
    /// The reference clock's system time when the frame passed it (ns).
    pub dc_system_time_ns: u64,
    /// Time from the frame's passage to the next SYNC0 (ns): what the
    /// drives got.
    pub lead_ns: i64,
    /// The schedule's lead (`lead_ns` plus the wake-up latency) minus the
    /// wanted lead, wrapped into (−P/2, P/2] (ns; positive: early).
    pub lead_error_ns: i64,
    /// Move of the next wake-up (ns; positive: later).
    pub correction_ns: i64,
    /// The integral part of the correction: the learned drift per cycle
    /// (ns; −100 for a reference clock 100 ppm fast at 1 kHz).
    pub rate_correction_ns: i64,
}

impl DcPhaseLock {
    /// A controller for SYNC0 every `period_ns`, keeping the frame
    /// `lead_ns` before SYNC0 (0 < `lead_ns` < `period_ns`).
    pub fn new(period_ns: u64, lead_ns: u64) -> Self {
        DcPhaseLock {
            period_ns: period_ns.max(1) as i64,
            lead_ns: lead_ns as i64,
            error_sum_ns: 0,
            last: None,
        }
    }

    /// Largest move of one wake-up: 5 % of the period, so a cycle is never
    /// shortened by more than that while the phase is being caught.
    pub fn max_correction_ns(&self) -> i64 {
        self.period_ns / 20
    }

    /// Largest integral (rate) correction per cycle: 1000 ppm of the period,
    /// ten times the worst crystal pair; bounds the wind-up while a large
    /// initial phase error is caught.
    fn max_rate_ns(&self) -> i64 {
        (self.period_ns / 1000).max(1)
    }

    /// Feeds the DC system time `dc_system_time_ns` read by this cycle's
    /// FRMW and how late the thread woke this cycle (`wake_latency_ns`);
    /// returns the measurement and the move of the next wake-up.
    pub fn update(&mut self, dc_system_time_ns: u64, wake_latency_ns: u64) -> DcCycle {
        let p = self.period_ns;
        let phase = (dc_system_time_ns % p as u64) as i64;
        let lead = p - phase;
        let latency = (wake_latency_ns % p as u64) as i64;
        // Wrap the error into (−P/2, P/2]: a frame just after SYNC0 is
        // almost a whole cycle late, not early.
        let mut err = lead + latency - self.lead_ns;
        err = (err + p / 2).rem_euclid(p) - p / 2;
        if err == -p / 2 {
            err = p / 2;
        }
        // The frame came early (err > 0): wake later (positive move).
        let limit = self.max_rate_ns() * KI_DIV;
        self.error_sum_ns = (self.error_sum_ns + err).clamp(-limit, limit);
        let rate = self.error_sum_ns / KI_DIV;
        let max = self.max_correction_ns();
        let correction = (err / KP_DIV + rate).clamp(-max, max);
        let c = DcCycle {
            dc_system_time_ns,
            lead_ns: lead,
            lead_error_ns: err,
            correction_ns: correction,
            rate_correction_ns: rate,
        };
        self.last = Some(c);
        c
    }

    /// The last measurement, if any.
    pub fn last(&self) -> Option<DcCycle> {
        self.last
    }

    /// Forgets the state (after a re-initialisation: new SYNC0 start).
    pub fn reset(&mut self) {
        self.error_sum_ns = 0;
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A host loop waking every `P` plus the corrections, against a
    /// reference clock `ppb` fast: returns the lead errors.
    fn simulate(ppb: i64, start_phase_ns: u64, cycles: usize, compensate: bool) -> Vec<i64> {
        let p = 1_000_000i64;
        let mut lock = DcPhaseLock::new(p as u64, 250_000);
        let mut host = 0i64;
        let mut errs = Vec::new();
        for _ in 0..cycles {
            let dc = start_phase_ns as i64 + host + host * ppb / 1_000_000_000;
            let c = lock.update(dc as u64, 0);
            errs.push(c.lead_error_ns);
            host += p + if compensate { c.correction_ns } else { 0 };
        }
        errs
    }

    #[test]
    fn a_constant_drift_is_learned_and_the_error_goes_to_zero() {
        let errs = simulate(100_000, 123_456, 3000, true);
        // Integer truncation leaves a dead band: errors below KP_DIV ns get
        // no proportional correction, so a few ns remain.
        assert!(
            errs[1000..].iter().all(|e| e.abs() <= KP_DIV + 1),
            "{:?}",
            &errs[1000..1010]
        );
    }

    #[test]
    fn without_correction_the_phase_slides_100_ns_per_cycle_at_100_ppm() {
        let errs = simulate(100_000, 500_000, 1001, false);
        // The frame passes 100 ns later in the SYNC0 cycle each cycle: its
        // lead shrinks by 100 ppm × 1 ms per cycle.
        assert_eq!(errs[0] - errs[1000], 100_000);
    }

    #[test]
    fn a_frame_just_after_sync0_counts_as_late() {
        let mut lock = DcPhaseLock::new(1_000_000, 250_000);
        // Phase 10 µs: lead 990 µs, i.e. 260 µs late for the previous pulse.
        let c = lock.update(7_000_010_000, 0);
        assert_eq!(c.lead_ns, 990_000);
        assert_eq!(c.lead_error_ns, -260_000);
        assert_eq!(c.correction_ns, -lock.max_correction_ns());
    }

    #[test]
    fn a_late_wake_up_does_not_move_the_schedule() {
        let mut lock = DcPhaseLock::new(1_000_000, 250_000);
        // On schedule: the frame 250 µs before SYNC0, no correction.
        assert_eq!(lock.update(9_000_750_000, 0).correction_ns, 0);
        // The thread woke 300 µs late: the frame came 50 µs after SYNC0
        // (950 µs before the next), but the deadline was right.
        let c = lock.update(9_001_050_000, 300_000);
        assert_eq!(c.lead_ns, 950_000);
        assert_eq!((c.lead_error_ns, c.correction_ns), (0, 0));
    }
}
