//! The statistics of a sweep's cells: a proportion with its Wilson score interval and a mean
//! with its Student-t interval, both at 95 %. Pure functions of their samples, so a cell's
//! figures depend only on its runs (and not on the order rayon finished them in).
//!
//! Hand-written rather than a statistics crate: the sweep needs one quantile of one
//! distribution (Student's t at 0.975) and the Wilson formula, a few lines each; the t quantile
//! is tabulated exactly for small samples and expanded (Cornish–Fisher) beyond, accurate to
//! better than 1e-4.

use serde::Serialize;

/// z for a two-sided 95 % interval: the 0.975 quantile of the standard normal.
pub const Z975: f64 = 1.959_963_984_540_054;

/// t(0.975, df) for df = 1..=30.
const T975: [f64; 30] = [
    12.706_204_736,
    4.302_652_730,
    3.182_446_305,
    2.776_445_105,
    2.570_581_836,
    2.446_911_851,
    2.364_624_252,
    2.306_004_135,
    2.262_157_163,
    2.228_138_852,
    2.200_985_160,
    2.178_812_830,
    2.160_368_656,
    2.144_786_688,
    2.131_449_546,
    2.119_905_299,
    2.109_815_578,
    2.100_922_040,
    2.093_024_054,
    2.085_963_447,
    2.079_613_845,
    2.073_873_068,
    2.068_657_610,
    2.063_898_562,
    2.059_538_553,
    2.055_529_439,
    2.051_830_516,
    2.048_407_142,
    2.045_229_642,
    2.042_272_456,
];

/// The 0.975 quantile of Student's t with `df` degrees of freedom (`df` ≥ 1).
pub fn t975(df: u64) -> f64 {
    match df {
        0 => f64::INFINITY,
        1..=30 => T975[df as usize - 1],
        _ => {
            // Cornish–Fisher expansion of the t quantile around the normal one.
            let (z, n) = (Z975, df as f64);
            let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
            z + (z3 + z) / (4.0 * n)
                + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * n * n)
                + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * n * n * n)
        }
    }
}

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

/// The mean of some samples with its Student-t 95 % interval (`mean ± t(0.975, n−1)·s/√n`,
/// `s` the sample standard deviation).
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
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (nf - 1.0);
        let half = t975(n - 1) * (var / nf).sqrt();
        Mean {
            n,
            mean: Some(mean),
            lo: Some(mean - half),
            hi: Some(mean + half),
        }
    }

    /// Half the width of the interval, if there is one.
    pub fn half_width(&self) -> Option<f64> {
        Some((self.hi? - self.lo?) / 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_tables() {
        assert_eq!(t975(1), 12.706_204_736);
        assert_eq!(t975(19), 2.093_024_054);
        // Beyond the table: R's qt(0.975, df).
        for (df, want) in [(31, 2.039_513_446), (40, 2.021_075_39), (60, 2.000_297_822)] {
            assert!((t975(df) - want).abs() < 1e-4, "df {df}: {}", t975(df));
        }
        assert!((t975(1_000_000) - Z975).abs() < 1e-5);
        // Continuous where the table ends.
        assert!(t975(30) > t975(31) && t975(31) - t975(30) > -0.003);
    }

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
    fn t_interval_of_a_mean() {
        let m = Mean::of(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(m.mean, Some(3.0));
        // s = 1.5811, t(0.975, 4) = 2.7764: half width 1.9632.
        assert!(
            (m.half_width().expect("ci") - 1.963_243).abs() < 1e-5,
            "{m:?}"
        );
        assert_eq!(Mean::of(&[7.0]).lo, None);
        assert_eq!(Mean::of(&[]).mean, None);
    }
}
