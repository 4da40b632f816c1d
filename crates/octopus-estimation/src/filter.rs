//! Low-pass filters for the 18 current and velocity channels, and the
//! derivative (acceleration) that stays time-aligned with them.
//!
//! Two designs, both deterministic (computed from the config, no tables):
//!
//! - **FIR** (the published implementation's 41 taps): a Blackman-windowed
//!   sinc with design cutoff `fir_cutoff_hz`, normalised to unit DC gain.
//!   Symmetric taps, so the phase is exactly linear and every frequency is
//!   delayed by (taps − 1)/2 samples: 20 ms at 41 taps and 1 kHz. Blackman's
//!   end coefficients are zero (39 of the 41 are non-zero), which lets the
//!   acceleration come from the antisymmetric taps `g[n] = (h[n+1] − h[n−1])·fs/2`:
//!   the central-difference derivative of the filtered velocity, with the
//!   *same* 20-sample delay, so the inertia term lines up with the current.
//! - **Butterworth**, 2nd order, bilinear transform with the cutoff prewarped
//!   (K = tan(π·fc/fs)). Its delay is not constant: at low frequency (a ramp)
//!   it is 1/(√2·K) samples (11.2 ms at 20 Hz). The acceleration is the
//!   backward difference of the biquad output, centred half a sample back, so
//!   every output is the mean of the last two biquad outputs, centred there
//!   too: ramp delay 1/(√2·K) + 0.5 samples, everything aligned.
//! - **None**: raw signals; acceleration by backward difference (noisy, and
//!   half a sample late).
//!
//! Every filter starts in the steady state of its first input (as if that
//! value had always been there), so switching on does not ring through the
//! contact thresholds.

use crate::config::{FilterConfig, FilterKind};

/// Number of filtered channels (one per drive axis).
pub const CHANNELS: usize = octopus_robot::AXIS_COUNT;

/// The taps of a Blackman-windowed-sinc low-pass, unit DC gain.
///
/// `taps` must be odd and at least 3; `cutoff_hz` in (0, fs/2). The result is
/// symmetric and its first and last taps are exactly zero.
pub fn fir_lowpass_taps(taps: usize, cutoff_hz: f64, sample_rate_hz: f64) -> Vec<f64> {
    let n_last = (taps - 1) as f64;
    let centre = n_last / 2.0;
    let fc = cutoff_hz / sample_rate_hz;
    let mut h: Vec<f64> = (0..taps)
        .map(|n| {
            if n == 0 || n == taps - 1 {
                // Blackman is 0 here; written exactly so the derivative taps stay exact.
                return 0.0;
            }
            let x = n as f64 - centre;
            let sinc = if x == 0.0 {
                2.0 * fc
            } else {
                (std::f64::consts::TAU * fc * x).sin() / (std::f64::consts::PI * x)
            };
            let phase = std::f64::consts::TAU * n as f64 / n_last;
            let window = 0.42 - 0.5 * phase.cos() + 0.08 * (2.0 * phase).cos();
            sinc * window
        })
        .collect();
    let sum: f64 = h.iter().sum();
    for v in &mut h {
        *v /= sum;
    }
    // Enforce exact symmetry against rounding in the window formula.
    for n in 0..taps / 2 {
        let m = 0.5 * (h[n] + h[taps - 1 - n]);
        h[n] = m;
        h[taps - 1 - n] = m;
    }
    h
}

/// Derivative taps `g[n] = (h[n+1] − h[n−1])·fs/2` of low-pass taps `h` whose end
/// taps are zero: applied to a signal they give the time derivative of the
/// `h`-filtered signal with the same linear-phase delay.
pub fn fir_derivative_taps(h: &[f64], sample_rate_hz: f64) -> Vec<f64> {
    let n = h.len();
    let at = |i: isize| {
        if i < 0 || i as usize >= n {
            0.0
        } else {
            h[i as usize]
        }
    };
    (0..n as isize)
        .map(|i| (at(i + 1) - at(i - 1)) * sample_rate_hz / 2.0)
        .collect()
}

/// Coefficients of a 2nd-order Butterworth low-pass by the bilinear transform
/// with prewarping: `(b0, b1, b2, a1, a2)` for
/// `y[k] = b0·x[k] + b1·x[k−1] + b2·x[k−2] − a1·y[k−1] − a2·y[k−2]`.
pub fn butterworth2_coefficients(cutoff_hz: f64, sample_rate_hz: f64) -> [f64; 5] {
    let k = (std::f64::consts::PI * cutoff_hz / sample_rate_hz).tan();
    let k2 = k * k;
    let sqrt2 = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + sqrt2 * k + k2);
    let b0 = k2 * norm;
    [
        b0,
        2.0 * b0,
        b0,
        2.0 * (k2 - 1.0) * norm,
        (1.0 - sqrt2 * k + k2) * norm,
    ]
}

/// Low-frequency (ramp) delay of the Butterworth design in samples, from the
/// analog prototype: τ = √2/Ωc with the prewarped Ωc = 2·fs·tan(π·fc/fs).
pub fn butterworth2_ramp_delay_samples(cutoff_hz: f64, sample_rate_hz: f64) -> f64 {
    let k = (std::f64::consts::PI * cutoff_hz / sample_rate_hz).tan();
    1.0 / (std::f64::consts::SQRT_2 * k)
}

/// FIR state: one shared write position, each channel's history stored twice
/// in a row so the latest `taps` samples are always one contiguous slice.
#[derive(Debug, Clone)]
struct FirBank {
    /// Low-pass taps reversed (oldest sample first).
    lowpass_rev: Vec<f64>,
    /// Derivative taps reversed.
    derivative_rev: Vec<f64>,
    taps: usize,
    /// Index of the newest sample in the first copy.
    newest: usize,
    /// `CHANNELS × 2·taps` samples.
    history: Vec<f64>,
}

impl FirBank {
    fn new(taps: usize, cutoff_hz: f64, sample_rate_hz: f64) -> Self {
        let h = fir_lowpass_taps(taps, cutoff_hz, sample_rate_hz);
        let g = fir_derivative_taps(&h, sample_rate_hz);
        FirBank {
            lowpass_rev: h.into_iter().rev().collect(),
            derivative_rev: g.into_iter().rev().collect(),
            taps,
            newest: taps - 1,
            history: vec![0.0; CHANNELS * 2 * taps],
        }
    }

    fn fill(&mut self, x: &[f64; CHANNELS]) {
        let span = 2 * self.taps;
        for (ch, &v) in x.iter().enumerate() {
            self.history[ch * span..(ch + 1) * span].fill(v);
        }
        self.newest = self.taps - 1;
    }

    fn push(&mut self, x: &[f64; CHANNELS]) {
        let n = self.taps;
        self.newest = (self.newest + 1) % n;
        let span = 2 * n;
        for (ch, &v) in x.iter().enumerate() {
            let base = ch * span;
            self.history[base + self.newest] = v;
            self.history[base + self.newest + n] = v;
        }
    }

    /// The latest `taps` samples of channel `ch`, oldest first.
    fn window(&self, ch: usize) -> &[f64] {
        let start = ch * 2 * self.taps + self.newest + 1;
        &self.history[start..start + self.taps]
    }

    /// The window of channel `ch` dotted with reversed taps. (Folding the
    /// symmetric taps halves the multiplications but measured no faster: the
    /// straight dot product vectorises.)
    fn apply(&self, ch: usize, coeffs_rev: &[f64]) -> f64 {
        self.window(ch)
            .iter()
            .zip(coeffs_rev)
            .map(|(x, c)| x * c)
            .sum()
    }
}

/// Butterworth state, transposed direct form II, per channel.
#[derive(Debug, Clone)]
struct BiquadBank {
    c: [f64; 5],
    s1: [f64; CHANNELS],
    s2: [f64; CHANNELS],
}

impl BiquadBank {
    fn new(cutoff_hz: f64, sample_rate_hz: f64) -> Self {
        BiquadBank {
            c: butterworth2_coefficients(cutoff_hz, sample_rate_hz),
            s1: [0.0; CHANNELS],
            s2: [0.0; CHANNELS],
        }
    }

    /// Steady state for a constant input (unit DC gain: output = input).
    fn fill(&mut self, x: &[f64; CHANNELS]) {
        let [b0, _, b2, _, a2] = self.c;
        for (ch, &v) in x.iter().enumerate() {
            self.s2[ch] = (b2 - a2) * v;
            self.s1[ch] = (1.0 - b0) * v;
        }
    }

    fn step(&mut self, ch: usize, x: f64) -> f64 {
        let [b0, b1, b2, a1, a2] = self.c;
        let y = b0 * x + self.s1[ch];
        self.s1[ch] = b1 * x - a1 * y + self.s2[ch];
        self.s2[ch] = b2 * x - a2 * y;
        y
    }
}

#[derive(Debug, Clone)]
enum Kind {
    Fir(FirBank),
    Butterworth(Box<BiquadBank>),
    None,
}

/// A low-pass over the 18 channels of one signal (currents, or velocities),
/// optionally with its time derivative.
#[derive(Debug, Clone)]
pub struct ChannelFilter {
    kind: Kind,
    sample_rate_hz: f64,
    started: bool,
    /// Previous biquad output or raw input (for the backward difference).
    previous: [f64; CHANNELS],
}

impl ChannelFilter {
    /// A filter as configured. The config must have been validated.
    pub fn new(config: &FilterConfig, sample_rate_hz: f64) -> Self {
        let kind = match config.kind {
            FilterKind::Fir => Kind::Fir(FirBank::new(
                config.fir_taps,
                config.fir_cutoff_hz,
                sample_rate_hz,
            )),
            FilterKind::Butterworth => Kind::Butterworth(Box::new(BiquadBank::new(
                config.butterworth_cutoff_hz,
                sample_rate_hz,
            ))),
            FilterKind::None => Kind::None,
        };
        ChannelFilter {
            kind,
            sample_rate_hz,
            started: false,
            previous: [0.0; CHANNELS],
        }
    }

    /// Delay of the filtered output for slowly varying (ramp) input, in
    /// samples: exact for the FIR at every frequency, the DC group delay for
    /// the Butterworth.
    pub fn ramp_delay_samples(&self) -> f64 {
        match &self.kind {
            Kind::Fir(f) => (f.taps - 1) as f64 / 2.0,
            Kind::Butterworth(b) => {
                let [_, _, _, a1, a2] = b.c;
                // Σn·b_n/Σb_n − Σn·a_n/Σa_n at z = 1, with b ∝ (1, 2, 1),
                // plus the half sample of the two-sample mean.
                1.5 - (a1 + 2.0 * a2) / (1.0 + a1 + a2)
            }
            Kind::None => 0.0,
        }
    }

    /// Filters one sample of every channel into `out`; when `derivative` is
    /// given, also writes the time derivative of the filtered signal (units/s).
    pub fn process(
        &mut self,
        x: &[f64; CHANNELS],
        out: &mut [f64; CHANNELS],
        mut derivative: Option<&mut [f64; CHANNELS]>,
    ) {
        let first = !self.started;
        self.started = true;
        match &mut self.kind {
            Kind::Fir(f) => {
                if first {
                    f.fill(x);
                } else {
                    f.push(x);
                }
                for (ch, o) in out.iter_mut().enumerate() {
                    *o = f.apply(ch, &f.lowpass_rev);
                }
                if let Some(d) = derivative {
                    for (ch, o) in d.iter_mut().enumerate() {
                        *o = f.apply(ch, &f.derivative_rev);
                    }
                }
            }
            Kind::Butterworth(b) => {
                if first {
                    b.fill(x);
                }
                // The derivative is the backward difference of the biquad's
                // output y, centred half a sample back; the output is the mean
                // of the last two y, centred there too, so the acceleration
                // stays aligned with everything else this filter delivers.
                for ch in 0..CHANNELS {
                    let y = b.step(ch, x[ch]);
                    let prev = if first { y } else { self.previous[ch] };
                    out[ch] = 0.5 * (y + prev);
                    if let Some(d) = derivative.as_deref_mut() {
                        d[ch] = (y - prev) * self.sample_rate_hz;
                    }
                    self.previous[ch] = y;
                }
            }
            Kind::None => {
                if let Some(d) = derivative {
                    for ch in 0..CHANNELS {
                        d[ch] = if first {
                            0.0
                        } else {
                            (x[ch] - self.previous[ch]) * self.sample_rate_hz
                        };
                    }
                }
                *out = *x;
                self.previous = *x;
            }
        }
    }

    /// Forgets the history; the next sample starts the filter afresh.
    pub fn reset(&mut self) {
        self.started = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f64 = 1000.0;

    fn config(kind: FilterKind) -> FilterConfig {
        FilterConfig {
            kind,
            ..FilterConfig::default()
        }
    }

    /// Runs channel 0 over `input`, returning (output, derivative).
    fn run(filter: &mut ChannelFilter, input: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut out = [0.0; CHANNELS];
        let mut d = [0.0; CHANNELS];
        let mut ys = Vec::new();
        let mut ds = Vec::new();
        for &x in input {
            let mut xs = [0.0; CHANNELS];
            xs[0] = x;
            xs[CHANNELS - 1] = -x;
            filter.process(&xs, &mut out, Some(&mut d));
            // Channels are independent: the mirrored channel mirrors the output.
            assert_eq!(out[CHANNELS - 1], -out[0]);
            ys.push(out[0]);
            ds.push(d[0]);
        }
        (ys, ds)
    }

    /// |H(f)| of FIR taps.
    fn fir_gain(h: &[f64], f_hz: f64) -> f64 {
        let w = std::f64::consts::TAU * f_hz / FS;
        let (re, im) = h.iter().enumerate().fold((0.0, 0.0), |(re, im), (n, c)| {
            (re + c * (w * n as f64).cos(), im - c * (w * n as f64).sin())
        });
        re.hypot(im)
    }

    /// |H(f)| of the biquad.
    fn biquad_gain(c: &[f64; 5], f_hz: f64) -> f64 {
        let w = std::f64::consts::TAU * f_hz / FS;
        let z = |k: f64| nalgebra::Complex::new((w * k).cos(), -(w * k).sin());
        let num = z(0.0) * c[0] + z(1.0) * c[1] + z(2.0) * c[2];
        let den = z(0.0) + z(1.0) * c[3] + z(2.0) * c[4];
        (num / den).norm()
    }

    /// Lowest frequency (0.01 Hz resolution) where the gain drops below `level`.
    fn crossing(gain: impl Fn(f64) -> f64, level: f64) -> f64 {
        let mut f = 0.0;
        while gain(f) >= level {
            f += 0.01;
        }
        f
    }

    #[test]
    fn fir_taps_are_symmetric_unit_gain_with_zero_ends() {
        let h = fir_lowpass_taps(41, 20.0, FS);
        assert_eq!(h.len(), 41);
        assert_eq!(h[0], 0.0);
        assert_eq!(h[40], 0.0);
        for n in 0..41 {
            assert_eq!(h[n], h[40 - n]);
        }
        assert!((h.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        // Largest tap in the middle, all taps non-negative for a cutoff this
        // low relative to the window (the sinc's first zero lies outside it).
        assert!(h.iter().all(|&c| c >= 0.0 && c <= h[20]));
        let g = fir_derivative_taps(&h, FS);
        // Exactly antisymmetric, zero in the middle.
        for n in 0..41 {
            assert_eq!(g[n], -g[40 - n], "antisymmetric at {n}");
        }
        assert_eq!(g[20], 0.0);
    }

    #[test]
    fn fir_frequency_response_matches_design() {
        let cfg = FilterConfig::default();
        let h = fir_lowpass_taps(cfg.fir_taps, cfg.fir_cutoff_hz, FS);
        assert!((fir_gain(&h, 0.0) - 1.0).abs() < 1e-12);
        // Measured and pinned so a change to the design is noticed: at 41 taps
        // the Blackman window (main lobe ±73 Hz) dominates the 20 Hz sinc, so
        // the -3 dB point lies at 22.6 Hz and the -6 dB point at 31.7 Hz
        // (design cutoffs 15-30 Hz all give -3 dB between 21.7 and 25.6 Hz).
        let f3 = crossing(|f| fir_gain(&h, f), 0.5f64.sqrt());
        let f6 = crossing(|f| fir_gain(&h, f), 0.5);
        assert!((f3 - 22.57).abs() < 0.05, "-3 dB at {f3} Hz");
        assert!((f6 - 31.65).abs() < 0.05, "-6 dB at {f6} Hz");
        // Stop band: below -70 dB from 100 Hz on (the Butterworth: -41 dB at 200 Hz).
        let worst = (100..500)
            .map(|f| fir_gain(&h, f as f64))
            .fold(0.0, f64::max);
        assert!(
            worst < 10f64.powf(-70.0 / 20.0),
            "stop band {} dB",
            20.0 * worst.log10()
        );
    }

    #[test]
    fn fir_delays_a_ramp_by_exactly_twenty_samples() {
        let mut f = ChannelFilter::new(&config(FilterKind::Fir), FS);
        assert_eq!(f.ramp_delay_samples(), 20.0);
        // A ramp that starts after a flat stretch, slope 0.5 per sample.
        let input: Vec<f64> = (0..200).map(|k| 0.5 * (k.max(50) - 50) as f64).collect();
        let (y, d) = run(&mut f, &input);
        for k in 120..200 {
            // Linear phase: the output is the input 20 samples earlier.
            assert!((y[k] - input[k - 20]).abs() < 1e-9, "k {k}: {}", y[k]);
            // And its derivative is the slope in units per second.
            assert!((d[k] - 0.5 * FS).abs() < 1e-7, "k {k}: {}", d[k]);
        }
        // Before the ramp reaches the window nothing moves.
        assert!(y[..51].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn fir_equals_direct_convolution_on_arbitrary_data() {
        // The ring-buffer evaluation against the textbook sum, with the
        // history before the first sample equal to the first sample.
        let cfg = config(FilterKind::Fir);
        let h = fir_lowpass_taps(cfg.fir_taps, cfg.fir_cutoff_hz, FS);
        let g = fir_derivative_taps(&h, FS);
        let input: Vec<f64> = (0..300u64)
            .map(|k| ((k * 2654435761) % 1000) as f64 / 100.0 - 5.0)
            .collect();
        let mut f = ChannelFilter::new(&cfg, FS);
        let (y, d) = run(&mut f, &input);
        let at = |i: i64| input[i.max(0) as usize];
        for k in 0..300i64 {
            let yk: f64 = (0..41).map(|n| h[n] * at(k - n as i64)).sum();
            let dk: f64 = (0..41).map(|n| g[n] * at(k - n as i64)).sum();
            assert!((y[k as usize] - yk).abs() < 1e-12, "k {k}");
            assert!((d[k as usize] - dk).abs() < 1e-9, "k {k}");
        }
    }

    #[test]
    fn fir_step_response_is_symmetric_about_the_delay() {
        let mut f = ChannelFilter::new(&config(FilterKind::Fir), FS);
        let input: Vec<f64> = (0..100).map(|k| if k >= 10 { 1.0 } else { 0.0 }).collect();
        let (y, _) = run(&mut f, &input);
        // Step at k = 10: y[10 + m] + y[10 + 39 - m] = 1 (symmetric taps, zero ends),
        // so the step's midpoint is 19.5 samples after it.
        for m in 0..40 {
            assert!((y[10 + m] + y[49 - m] - 1.0).abs() < 1e-12, "m {m}");
        }
        assert!(y[29] < 0.5 && y[30] > 0.5);
        assert!((y[50] - 1.0).abs() < 1e-12 && (y[99] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn fir_acceleration_is_aligned_with_the_filtered_velocity() {
        // A smooth velocity (a cosine bump): the derivative output must equal
        // the numerical derivative of the filtered velocity at the same index.
        let mut f = ChannelFilter::new(&config(FilterKind::Fir), FS);
        let input: Vec<f64> = (0..400)
            .map(|k| 0.05 * (1.0 - (k as f64 * 0.02).cos()))
            .collect();
        let (y, d) = run(&mut f, &input);
        for k in 60..399 {
            let central = (y[k + 1] - y[k - 1]) * FS / 2.0;
            assert!((d[k] - central).abs() < 1e-9, "k {k}");
        }
    }

    #[test]
    fn butterworth_ramp_delay_equals_the_analog_prototype() {
        let cfg = config(FilterKind::Butterworth);
        let mut f = ChannelFilter::new(&cfg, FS);
        let analog = butterworth2_ramp_delay_samples(cfg.butterworth_cutoff_hz, FS);
        // √2/(2·tan(π·20/1000)) by hand: 11.240 samples, plus half a sample
        // for the two-sample mean that aligns the derivative.
        assert!((analog - 11.2400).abs() < 1e-3, "{analog}");
        let expected = analog + 0.5;
        assert!((f.ramp_delay_samples() - expected).abs() < 1e-9);
        let input: Vec<f64> = (0..1500).map(|k| 0.5 * k as f64).collect();
        let (y, d) = run(&mut f, &input);
        for k in 1000..1500 {
            let lag = (input[k] - y[k]) / 0.5;
            assert!((lag - expected).abs() < 1e-6, "k {k}: lag {lag}");
            assert!((d[k] - 0.5 * FS).abs() < 1e-6);
        }
    }

    #[test]
    fn butterworth_is_minus_three_db_at_its_cutoff_and_reaches_a_step_sooner() {
        let cfg = config(FilterKind::Butterworth);
        let c = butterworth2_coefficients(cfg.butterworth_cutoff_hz, FS);
        assert!((biquad_gain(&c, 0.0) - 1.0).abs() < 1e-12);
        assert!((biquad_gain(&c, cfg.butterworth_cutoff_hz) - 0.5f64.sqrt()).abs() < 1e-9);
        // 2nd order: −40 dB/decade, so 200 Hz is about −40 dB.
        let g200 = 20.0 * biquad_gain(&c, 200.0).log10();
        assert!((g200 + 41.0).abs() < 2.0, "{g200} dB");
        // Step: 50 % crossing. Measured value pinned (12 samples after the
        // step, against the FIR's 20).
        let mut f = ChannelFilter::new(&cfg, FS);
        let input: Vec<f64> = (0..200).map(|k| if k >= 10 { 1.0 } else { 0.0 }).collect();
        let (y, _) = run(&mut f, &input);
        let half = y.iter().position(|&v| v >= 0.5).unwrap() - 10;
        assert_eq!(half, 12, "50 % of a step after {half} samples");
        // Overshoot of a 2nd-order Butterworth: 4.3 % (ζ = 1/√2).
        let peak = y.iter().cloned().fold(0.0, f64::max);
        assert!((peak - 1.043).abs() < 0.003, "peak {peak}");
    }

    #[test]
    fn butterworth_derivative_is_aligned_with_its_output() {
        // Same smooth bump as for the FIR: the derivative must equal the
        // central difference of the (half-sample-centred) output.
        let mut f = ChannelFilter::new(&config(FilterKind::Butterworth), FS);
        let input: Vec<f64> = (0..400)
            .map(|k| 0.05 * (1.0 - (k as f64 * 0.02).cos()))
            .collect();
        let (y, d) = run(&mut f, &input);
        let scale = d.iter().cloned().fold(0.0, f64::max);
        for k in 60..399 {
            let central = (y[k + 1] - y[k - 1]) * FS / 2.0;
            assert!((d[k] - central).abs() < 1e-3 * scale, "k {k}");
        }
    }

    #[test]
    fn steady_state_start_does_not_ring() {
        for kind in [FilterKind::Fir, FilterKind::Butterworth, FilterKind::None] {
            let mut f = ChannelFilter::new(&config(kind), FS);
            let (y, d) = run(&mut f, &[3.0; 60]);
            assert!(y.iter().all(|&v| (v - 3.0).abs() < 1e-12), "{kind:?}");
            assert!(d.iter().all(|&v| v.abs() < 1e-9), "{kind:?}");
        }
    }

    #[test]
    fn no_filter_passes_through_with_backward_difference() {
        let mut f = ChannelFilter::new(&config(FilterKind::None), FS);
        let (y, d) = run(&mut f, &[0.0, 1.0, 3.0]);
        assert_eq!(y, vec![0.0, 1.0, 3.0]);
        assert_eq!(d, vec![0.0, 1000.0, 2000.0]);
    }
}
