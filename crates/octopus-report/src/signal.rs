//! Offline signal processing for the figures: zero-phase smoothing and
//! numerical differentiation of logged positions.
//!
//! The paper's acceleration figures (15, 19) differentiate the measured foot
//! position twice. Differencing 1 kHz samples twice amplifies encoder and
//! kinematics noise by about 1/dt² (10⁶), so each differentiation is preceded
//! by a centred moving average of `smoothing_s` (20 ms by default, the span of
//! the controller's 41-tap FIR). Centred means zero phase: peaks stay at the
//! time they happened, unlike the causal filter on the robot. A moving
//! average maps a quadratic to a quadratic with the same second derivative,
//! so a constant acceleration is reproduced exactly away from the ends.

/// Centred moving average over `half` samples on each side; near the ends
/// the window shrinks symmetrically so the average stays centred.
pub fn moving_average(x: &[f64], half: usize) -> Vec<f64> {
    if half == 0 || x.len() < 3 {
        return x.to_vec();
    }
    let mut prefix = Vec::with_capacity(x.len() + 1);
    prefix.push(0.0);
    for v in x {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + v);
    }
    let n = x.len();
    (0..n)
        .map(|i| {
            let h = half.min(i).min(n - 1 - i);
            (prefix[i + h + 1] - prefix[i - h]) / (2 * h + 1) as f64
        })
        .collect()
}

/// Time derivative by central differences on the actual time stamps
/// (one-sided at the ends). Equal or decreasing stamps give NaN there.
pub fn derivative(t: &[f64], x: &[f64]) -> Vec<f64> {
    let n = t.len().min(x.len());
    if n < 2 {
        return vec![f64::NAN; n];
    }
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let dt = t[b] - t[a];
            if dt > 0.0 {
                (x[b] - x[a]) / dt
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// The median spacing of the time stamps (s), or `None` with fewer than two.
pub fn median_step_s(t: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// Second derivative of `x(t)`: smooth, differentiate, smooth, differentiate.
pub fn acceleration(t: &[f64], x: &[f64], smoothing_s: f64) -> Vec<f64> {
    let half = match median_step_s(t) {
        Some(dt) => ((smoothing_s / dt - 1.0) / 2.0).round().max(0.0) as usize,
        None => 0,
    };
    let v = derivative(t, &moving_average(x, half));
    derivative(t, &moving_average(&v, half))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn times(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|i| i as f64 * dt).collect()
    }

    #[test]
    fn moving_average_of_a_line_is_the_line_and_of_a_step_is_a_ramp() {
        let x: Vec<f64> = (0..50).map(|i| 3.0 * i as f64 - 1.0).collect();
        let m = moving_average(&x, 5);
        for (a, b) in x.iter().zip(&m) {
            assert!((a - b).abs() < 1e-12);
        }
        let step: Vec<f64> = (0..21).map(|i| if i < 10 { 0.0 } else { 1.0 }).collect();
        let m = moving_average(&step, 2);
        // Window of 5 around index 10 holds 8, 9 (zeros) and 10, 11, 12 (ones).
        assert!((m[10] - 0.6).abs() < 1e-12);
        assert!((m[9] - 0.4).abs() < 1e-12);
        assert_eq!(m[0], 0.0);
        assert_eq!(m[20], 1.0);
    }

    #[test]
    fn constant_acceleration_is_recovered_exactly_in_the_interior() {
        let dt = 1e-3;
        let t = times(2000, dt);
        let a = -2.5;
        let x: Vec<f64> = t.iter().map(|t| 0.1 + 0.3 * t + 0.5 * a * t * t).collect();
        let acc = acceleration(&t, &x, 0.02);
        for v in &acc[50..1950] {
            assert!((v - a).abs() < 1e-6, "{v}");
        }
    }

    #[test]
    fn a_slow_sine_keeps_its_amplitude_and_noise_is_tamed() {
        // 1 Hz motion of 10 mm amplitude: a = -(2π)²·0.01·sin.
        let dt = 1e-3;
        let t = times(4000, dt);
        let w = 2.0 * std::f64::consts::PI;
        // Deterministic uniform ±2 µm "encoder" noise (a small LCG).
        let mut seed = 12345u64;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 4e-6
        };
        let x: Vec<f64> = t.iter().map(|t| 0.01 * (w * t).sin() + noise()).collect();
        let raw = acceleration(&t, &x, 0.0);
        let raw_worst = t[100..3900]
            .iter()
            .zip(&raw[100..3900])
            .map(|(t, a)| (a + w * w * 0.01 * (w * t).sin()).abs())
            .fold(0.0, f64::max);
        let acc = acceleration(&t, &x, 0.02);
        let worst = t[100..3900]
            .iter()
            .zip(&acc[100..3900])
            .map(|(t, a)| (a + w * w * 0.01 * (w * t).sin()).abs())
            .fold(0.0, f64::max);
        // Peak true acceleration 0.395 m/s²; unsmoothed double differencing
        // turns the noise into errors of order 4·2e-6/(2·1e-3)² = 2 m/s².
        assert!(raw_worst > 0.5, "raw worst {raw_worst} m/s²");
        assert!(worst < 0.02, "worst error {worst} m/s² (raw {raw_worst})");
    }

    #[test]
    fn derivative_uses_real_time_stamps_across_a_gap() {
        let t = [0.0, 0.001, 0.002, 0.010, 0.011];
        let x: Vec<f64> = t.iter().map(|t| 2.0 * t).collect();
        for v in derivative(&t, &x) {
            assert!((v - 2.0).abs() < 1e-9);
        }
        assert_eq!(median_step_s(&t), Some(0.001));
        assert!(derivative(&[0.0, 0.0], &[1.0, 2.0])[0].is_nan());
    }
}
