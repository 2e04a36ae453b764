//! The statistics of a sweep's cells: a proportion with its Wilson score interval and a mean
//! with its bootstrap percentile interval, both at 95 %. Pure functions of their samples, so a
//! cell's figures depend only on its runs (and not on the order rayon finished them in).
//!
//! Every mean a sweep reports (rewards, robot steps) is of a quantity bounded below, often
//! skewed: a Student-t interval can reach below zero (`45.0 [-12.2, 102.3]`), a percentile
//! bootstrap interval stays inside the samples' range. The resampling is seeded (ChaCha8, a fixed
//! seed), so the same samples give the same interval, bit for bit. Hand-written rather than a
//! statistics crate: the Wilson formula and a percentile bootstrap are a few lines each.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::Serialize;

/// z for a two-sided 95 % interval: the 0.975 quantile of the standard normal.
pub const Z975: f64 = 1.959_963_984_540_054;

/// A count of successes among trials, with the Wilson score 95 % interval of the rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Proportion {
    pub count: u64,
    pub n: u64,
    /// `count / n`; `None` without trials.
    pub rate: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
}

impl Proportion {
    pub fn new(count: u64, n: u64) -> Proportion {
        if n == 0 {
            return Proportion {
                count,
                n,
                rate: None,
                lo: None,
                hi: None,
            };
        }
        let (k, nf, z) = (count as f64, n as f64, Z975);
        let p = k / nf;
        let z2 = z * z;
        let centre = (p + z2 / (2.0 * nf)) / (1.0 + z2 / nf);
        let half = z / (1.0 + z2 / nf) * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
        Proportion {
            count,
            n,
            rate: Some(p),
            lo: Some((centre - half).max(0.0)),
            hi: Some((centre + half).min(1.0)),
        }
    }
}

/// Resamples of a bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 4000;
/// Seed of the bootstrap's resampling stream (any fixed value: it makes intervals reproducible).
const BOOTSTRAP_SEED: u64 = 0x5757_4152_4d53_5445;

/// The mean of some samples with its 95 % percentile bootstrap interval: the 2.5th and 97.5th
/// percentiles of the means of [`BOOTSTRAP_RESAMPLES`] resamples (with replacement, of the same
/// size). It lies within the samples' smallest and largest values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mean {
    /// Samples the mean is over (runs for which the metric is defined).
    pub n: u64,
    /// `None` without samples.
    pub mean: Option<f64>,
    /// The interval; `None` with fewer than two samples.
    pub lo: Option<f64>,
    pub hi: Option<f64>,
}

impl Mean {
    pub fn of(samples: &[f64]) -> Mean {
        let n = samples.len() as u64;
        if n == 0 {
            return Mean {
                n,
                mean: None,
                lo: None,
                hi: None,
            };
        }
        let nf = n as f64;
        let mean = samples.iter().sum::<f64>() / nf;
        if n < 2 {
            return Mean {
                n,
                mean: Some(mean),
                lo: None,
                hi: None,
            };
        }
        let (lo, hi) = bootstrap_percentile(samples);
        Mean {
            n,
            mean: Some(mean),
            lo: Some(lo),
            hi: Some(hi),
        }
    }

    /// Half the width of the interval, if there is one.
    pub fn half_width(&self) -> Option<f64> {
        Some((self.hi? - self.lo?) / 2.0)
    }
}

/// The 2.5th and 97.5th percentiles of the bootstrap means of `samples` (at least two).
fn bootstrap_percentile(samples: &[f64]) -> (f64, f64) {
    let n = samples.len();
    let mut rng = ChaCha8Rng::seed_from_u64(BOOTSTRAP_SEED);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            let sum: f64 = (0..n)
                .map(|_| samples[(rng.next_u64() % n as u64) as usize])
                .sum();
            sum / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((BOOTSTRAP_RESAMPLES - 1) as f64 * q).round() as usize];
    (at(0.025), at(0.975))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_intervals() {
        // 18 of 20: Wilson (0.699, 0.972).
        let p = Proportion::new(18, 20);
        assert_eq!(p.rate, Some(0.9));
        assert!((p.lo.expect("lo") - 0.6990).abs() < 1e-3, "{p:?}");
        assert!((p.hi.expect("hi") - 0.9721).abs() < 1e-3, "{p:?}");
        // 20 of 20 and 0 of 20 keep inside [0, 1] and do not collapse to a point.
        let all = Proportion::new(20, 20);
        assert_eq!(all.hi, Some(1.0));
        assert!((all.lo.expect("lo") - 0.8389).abs() < 1e-3, "{all:?}");
        let none = Proportion::new(0, 20);
        assert_eq!(none.lo, Some(0.0));
        assert!((none.hi.expect("hi") - 0.1611).abs() < 1e-3, "{none:?}");
        assert_eq!(Proportion::new(0, 0).rate, None);
    }

    #[test]
    fn bootstrap_interval_of_a_mean_stays_inside_the_samples() {
        let m = Mean::of(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(m.mean, Some(3.0));
        let (lo, hi) = (m.lo.expect("lo"), m.hi.expect("hi"));
        // The bootstrap distribution of the mean of 1..5 has sd sqrt(2/5) = 0.632: its 95 %
        // percentiles lie near 3 -/+ 1.2.
        assert!(
            (1.6..2.0).contains(&lo) && (4.0..4.4).contains(&hi),
            "{m:?}"
        );
        // Skewed non-negative samples whose t interval reaches below zero (README's
        // `45.0 [-12.2, 102.3]` was such a cell).
        let skewed = [0.0, 0.0, 0.0, 1.0, 2.0, 200.0];
        let b = Mean::of(&skewed);
        assert!(
            b.lo.expect("lo") >= 0.0 && b.hi.expect("hi") <= 200.0,
            "{b:?}"
        );
        // Reproducible bit for bit.
        assert_eq!(
            Mean::of(&skewed).lo.map(f64::to_bits),
            b.lo.map(f64::to_bits)
        );
        assert_eq!(Mean::of(&[7.0]).lo, None);
        assert_eq!(Mean::of(&[]).mean, None);
        let same = Mean::of(&[4.0, 4.0, 4.0]);
        assert_eq!((same.lo, same.hi), (Some(4.0), Some(4.0)));
    }
}
