//! Overlapping Allan deviation of a rate signal (IEEE Std 952-1997, the
//! tool Kalibr users read IMU noise parameters from).
//!
//! For rate samples `y_k` at period `tau0`, with `theta_k` their running
//! integral and `tau = m tau0`:
//! `sigma^2(tau) = sum_k (theta_{k+2m} - 2 theta_{k+m} + theta_k)^2 / (2 tau^2 (N - 2m))`.
//! White rate noise of density `N_w` gives `sigma(tau) = N_w / sqrt(tau)`;
//! a bias random walk `K` gives `sigma(tau) = K sqrt(tau / 3)`.

/// Overlapping Allan deviation at `tau = cluster * sample_period_s`, in the
/// samples' units; `None` when there are fewer than `2 * cluster + 1`
/// samples or `cluster` is 0.
pub fn overlapping_allan_deviation(
    samples: &[f64],
    sample_period_s: f64,
    cluster: usize,
) -> Option<f64> {
    let n = samples.len();
    if cluster == 0 || n < 2 * cluster + 1 {
        return None;
    }
    let mut theta = Vec::with_capacity(n + 1);
    theta.push(0.0);
    let mut sum = 0.0;
    for y in samples {
        sum += y * sample_period_s;
        theta.push(sum);
    }
    let m = cluster;
    let terms = theta.len() - 2 * m;
    let total: f64 = (0..terms)
        .map(|k| {
            let d = theta[k + 2 * m] - 2.0 * theta[k + m] + theta[k];
            d * d
        })
        .sum();
    let tau = m as f64 * sample_period_s;
    Some((total / (2.0 * tau * tau * terms as f64)).sqrt())
}

/// White-noise density read off the Allan deviation at `tau_s`:
/// `sigma(tau) * sqrt(tau)`, in units per sqrt(Hz). Valid where white noise
/// dominates (short `tau`).
pub fn white_noise_density(samples: &[f64], sample_period_s: f64, tau_s: f64) -> Option<f64> {
    let cluster = (tau_s / sample_period_s).round() as usize;
    let tau = cluster as f64 * sample_period_s;
    overlapping_allan_deviation(samples, sample_period_s, cluster).map(|s| s * tau.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Box-Muller from uniform draws, so the test needs no distribution crate.
    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = rng.random::<f64>().max(1e-300);
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    #[test]
    fn white_noise_density_is_recovered_at_every_short_tau() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (density, dt): (f64, f64) = (2.0e-3, 0.005);
        let sigma = density / dt.sqrt();
        let samples: Vec<f64> = (0..100_000).map(|_| sigma * gaussian(&mut rng)).collect();
        for tau in [0.005, 0.05, 0.5] {
            let estimate = white_noise_density(&samples, dt, tau).unwrap();
            assert!(
                (estimate / density - 1.0).abs() < 0.05,
                "tau {tau}: {estimate}"
            );
        }
    }

    #[test]
    fn a_constant_rate_has_zero_deviation_and_a_ramp_has_the_known_one() {
        let constant = vec![3.0; 1000];
        assert!(overlapping_allan_deviation(&constant, 0.01, 10).unwrap() < 1e-12);
        // A rate ramp y = a t gives sigma(tau) = a tau / sqrt(2).
        let a = 0.2;
        let ramp: Vec<f64> = (0..1000).map(|k| a * k as f64 * 0.01).collect();
        let sigma = overlapping_allan_deviation(&ramp, 0.01, 10).unwrap();
        assert!((sigma - a * 0.1 / 2f64.sqrt()).abs() < 1e-9, "{sigma}");
    }

    #[test]
    fn too_few_samples_give_none() {
        assert_eq!(overlapping_allan_deviation(&[1.0, 2.0], 0.01, 1), None);
        assert_eq!(overlapping_allan_deviation(&[1.0; 10], 0.01, 0), None);
    }
}
