//! Exact arithmetic of the window's small values: sums and decays of currents and traces below
//! 2⁻¹⁰²¹ done on the integers (correctly rounded, bit for bit the hardware's result), so that
//! the vector kernel never hands subnormal arithmetic to the hardware (see `network`).

use super::Lanes;

pub(super) const SIGN: u64 = 1 << 63;
pub(super) const MANTISSA: u64 = (1 << 52) - 1;
pub(super) const EXP_ALL: u64 = 0x7ff << 52;
/// Bits of 2⁻¹⁰²¹. Below it in magnitude a double lies on the grid of 2⁻¹⁰⁷⁴ (the subnormal
/// spacing), and its bit pattern without the sign is that multiple of 2⁻¹⁰⁷⁴.
pub(super) const GRID_BELOW: u64 = 2 << 52;
/// 2⁻¹⁰²¹. Sums of operands that are zero or at least this large in magnitude are left to the
/// hardware. Such a sum is subnormal only if two of them cancel to within 2⁻¹⁰²² (say 2⁻¹⁰²¹
/// and −(2⁻¹⁰²¹ − 2⁻¹⁰⁷³)): the hardware still gives the right bits, just slowly, and the
/// currents and traces of a brain do not come that close. What does happen all the time — a
/// current decaying through the subnormal range, or stuck there, added to zero or to another
/// one — goes to `add_exact`.
pub(super) const TINY: f64 = f64::from_bits(GRID_BELOW);

/// `a + b`, bit for bit, without subnormal arithmetic where both operands lie below 2⁻¹⁰²¹ in
/// magnitude: such values are integer multiples of 2⁻¹⁰⁷⁴, and their sum, exact whenever it is
/// that small too, is formed on the integers. Larger sums go to the hardware (normal results).
#[inline]
pub(super) fn add_exact(a: f64, b: f64) -> f64 {
    let (ab, bb) = (a.to_bits(), b.to_bits());
    let (am, bm) = (ab & !SIGN, bb & !SIGN);
    if am < GRID_BELOW && bm < GRID_BELOW {
        let signed = |bits: u64, m: u64| {
            if bits & SIGN != 0 {
                -(m as i64)
            } else {
                m as i64
            }
        };
        let sum = signed(ab, am) + signed(bb, bm);
        if sum == 0 {
            // Round to nearest: an exact zero sum is +0, unless both operands are −0.
            return if ab == SIGN && bb == SIGN { -0.0 } else { 0.0 };
        }
        let m = sum.unsigned_abs();
        if m <= GRID_BELOW {
            return f64::from_bits(m | if sum < 0 { SIGN } else { 0 });
        }
    }
    a + b
}

/// `x · f`, bit for bit, without subnormal arithmetic where the result lies at or below 2⁻¹⁰²¹
/// in magnitude: the exact product of the two 53-bit significands (below 2¹⁰⁶) is shifted to
/// the grid of 2⁻¹⁰⁷⁴ and rounded there (to nearest, ties to even), which is where IEEE 754
/// rounds a subnormal result. Larger results go to the hardware.
#[inline]
pub(super) fn mul_exact(x: f64, f: f64) -> f64 {
    let (xb, fb) = (x.to_bits(), f.to_bits());
    let (xm, fm) = (xb & !SIGN, fb & !SIGN);
    if xm >= EXP_ALL || fm >= EXP_ALL {
        return x * f;
    }
    let split = |m: u64| {
        let e = (m >> 52) as i32;
        if e == 0 {
            (m, -1074)
        } else {
            ((m & MANTISSA) | (1 << 52), e - 1075)
        }
    };
    let ((mx, ex), (mf, ef)) = (split(xm), split(fm));
    let prod = u128::from(mx) * u128::from(mf);
    let shift = -(ex + ef + 1074);
    if shift <= 0 && prod != 0 {
        return x * f; // at least one grid step times a whole number: not small
    }
    let r = if prod == 0 || shift >= 107 {
        0 // prod < 2¹⁰⁶ ≤ half a grid step
    } else {
        let q = prod >> shift;
        let rem = prod & ((1u128 << shift) - 1);
        let half = 1u128 << (shift - 1);
        if rem > half || (rem == half && q & 1 == 1) {
            q + 1
        } else {
            q
        }
    };
    if r > u128::from(GRID_BELOW) {
        return x * f;
    }
    f64::from_bits(((xb ^ fb) & SIGN) | r as u64)
}

/// A per-Euler-step exponential decay `x ← x · factor` (`factor = exp(−dt/τ)` in [0, 1]).
///
/// For `|x| ≥ exact_below` the product is normal and the hardware computes it; below, it is
/// subnormal and [`mul_exact`] computes it. Below `fixed_below` the product rounds back to `x`
/// itself — a value that is not refreshed sticks there — so a chunk whose values all lie below
/// it need not be decayed at all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Decay {
    pub(super) factor: f64,
    pub(super) fixed_below: f64,
    pub(super) exact_below: f64,
    /// For a factor in [0.5, 1) (every τ above dt / ln 2): its significand as an integer, with
    /// which [`Decay::mul_small`] rounds a small product in a few integer instructions.
    pub(super) significand: Option<u64>,
}

impl Decay {
    pub(super) fn new(factor: f64) -> Decay {
        assert!(
            (0.0..=1.0).contains(&factor),
            "decay factor {factor} outside [0, 1]"
        );
        // The smallest power of two whose product with `factor` is normal.
        let exact_below = if factor == 0.0 {
            f64::MIN_POSITIVE
        } else {
            let mut p = f64::MIN_POSITIVE;
            while mul_exact(p, factor) < f64::MIN_POSITIVE {
                p *= 2.0;
            }
            p
        };
        // Subnormals are `k · 2⁻¹⁰⁷⁴` for bit patterns k = 1 …; the fixed ones come first.
        let mut k = 1u64;
        while k < 1 << 20 && mul_exact(f64::from_bits(k), factor).to_bits() == k {
            k += 1;
        }
        Decay {
            factor,
            fixed_below: f64::from_bits(k).min(exact_below),
            exact_below,
            significand: (0.5..1.0)
                .contains(&factor)
                .then(|| (factor.to_bits() & MANTISSA) | (1 << 52)),
        }
    }

    /// `mul_exact(x, factor)` for `|x| < exact_below` (here 2⁻¹⁰²¹) and a factor
    /// `m · 2⁻⁵³` in [0.5, 1): `x` is `|bits| · 2⁻¹⁰⁷⁴` (subnormal or not), so the product is
    /// `|bits| · m · 2⁻⁵³` units of 2⁻¹⁰⁷⁴, rounded to nearest, ties to even.
    #[inline]
    pub(super) fn mul_small(self, x: f64, m: u64) -> f64 {
        let bits = x.to_bits();
        let prod = u128::from(bits & !SIGN) * u128::from(m);
        let q = (prod >> 53) as u64;
        let rem = prod as u64 & ((1 << 53) - 1);
        let half = 1 << 52;
        let r = q + u64::from(rem > half || (rem == half && q & 1 == 1));
        f64::from_bits((bits & SIGN) | r)
    }

    /// `x · factor` for one value, as the window computes it.
    #[cfg(test)]
    pub(super) fn apply(self, x: f64) -> f64 {
        if x.abs() < self.exact_below {
            mul_exact(x, self.factor)
        } else {
            x * self.factor
        }
    }

    /// The lanes of `small` (a bit per lane), which the vector step left as they were.
    #[cold]
    #[inline(never)]
    pub(super) fn fix(self, x: &mut Lanes, small: u32) {
        for (l, xl) in x.iter_mut().enumerate() {
            if small & (1 << l) != 0 {
                *xl = match self.significand {
                    Some(m) => self.mul_small(*xl, m),
                    None => mul_exact(*xl, self.factor),
                };
            }
        }
    }

    /// Whether every lane is a fixed point of the decay (NaN is not).
    pub(super) fn all_fixed(self, x: &Lanes) -> bool {
        x.iter().all(|&xl| xl.abs() < self.fixed_below)
    }
}

#[cfg(test)]
mod exact_tests {
    use super::super::kernel::{DecayConsts, decay};
    use super::super::simd::Portable;
    use super::{Decay, add_exact, mul_exact};

    /// Values around every boundary the exact operations care about.
    fn samples() -> Vec<f64> {
        let mut xs: Vec<f64> = (0..5000u64).map(f64::from_bits).collect();
        // Up to and across 2⁻¹⁰²², 2⁻¹⁰²¹, 2⁻¹⁰²⁰, 2⁻⁹⁶⁸.
        for base in [1u64 << 52, 2 << 52, 3 << 52, 4 << 52, 56 << 52] {
            xs.extend((0..2000u64).map(|k| f64::from_bits(base - 1000 + k)));
        }
        // A pseudo-random spread over the subnormal and small normal range.
        let mut r = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20_000 {
            r ^= r << 13;
            r ^= r >> 7;
            r ^= r << 17;
            xs.push(f64::from_bits(r % (6 << 52)));
        }
        xs.extend([
            1.0,
            1e-300,
            f64::MIN_POSITIVE,
            3.5,
            f64::NAN,
            f64::INFINITY,
            1e300,
        ]);
        let neg: Vec<f64> = xs.iter().map(|x| -x).collect();
        xs.extend(neg);
        xs
    }

    fn same(got: f64, want: f64) -> bool {
        got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan())
    }

    #[test]
    fn the_exact_decay_gives_the_bits_of_the_multiplication() {
        let xs = samples();
        let k = |d: Decay| DecayConsts {
            d,
            factor: [d.factor; 4],
            exact_below: [d.exact_below; 4],
            fixed_below: [d.fixed_below; 4],
        };
        for tau in [0.01, 0.1, 1.0, 5.0, 10.0, 20.0, 40.0, 200.0, 1e6, 1e300] {
            let d = Decay::new(libm::exp(-0.25 / tau));
            let dk = k(d);
            for &x in &xs {
                let want = x * d.factor;
                assert!(same(d.apply(x), want), "tau {tau}, x {x:e}");
                assert!(same(mul_exact(x, d.factor), want), "tau {tau}, x {x:e}");
                if let (Some(m), true) = (d.significand, x.abs() < d.exact_below) {
                    assert!(same(d.mul_small(x, m), want), "tau {tau}, x {x:e}");
                }
                // The chunk path, also next to a lane that needs the exact product.
                let pending = f64::from_bits(1 << 40);
                let mut lanes = [x, 1.0, -x, pending];
                decay(Portable, &dk, &mut lanes);
                assert!(same(lanes[0], want), "tau {tau}, x {x:e}");
                assert!(same(lanes[2], -x * d.factor));
                assert_eq!(lanes[1].to_bits(), d.factor.to_bits());
                assert_eq!(lanes[3].to_bits(), (pending * d.factor).to_bits());
                if x.abs() < d.fixed_below {
                    assert_eq!(
                        want.to_bits(),
                        x.to_bits(),
                        "tau {tau}: {x:e} is no fixed point"
                    );
                }
            }
            // A value decayed for long enough sticks above zero, as plain multiplication does.
            let (mut a, mut b) = ([1.0f64; 4], 1.0f64);
            for _ in 0..200_000 {
                decay(Portable, &dk, &mut a);
                b *= d.factor;
                assert_eq!(a[0].to_bits(), b.to_bits());
            }
        }
        // A factor that rounds to 1, one that underflows to 0, a subnormal one.
        for factor in [1.0, 0.0, f64::from_bits(3), 1e-200] {
            let d = Decay::new(factor);
            for &x in &xs {
                assert!(same(d.apply(x), x * factor), "{factor:e} {x:e}");
            }
        }
    }

    #[test]
    fn the_exact_product_gives_the_bits_of_the_multiplication() {
        let xs = samples();
        let factors = [
            0.55, 0.5, -0.55, 1.0, 2.0, 40.0, 1e-300, -3e-310, 0.0, -0.0, 7.5,
        ];
        for &f in &factors {
            for &x in &xs {
                assert!(same(mul_exact(x, f), x * f), "{x:e} · {f:e}");
            }
        }
    }

    #[test]
    fn the_exact_sum_gives_the_bits_of_the_addition() {
        let xs = samples();
        let mut r = 0x2545_f491_4f6c_dd1du64;
        let mut pick = || {
            r ^= r << 13;
            r ^= r >> 7;
            r ^= r << 17;
            xs[(r % xs.len() as u64) as usize]
        };
        for _ in 0..400_000 {
            let (a, b) = (pick(), pick());
            assert!(same(add_exact(a, b), a + b), "{a:e} + {b:e}");
        }
        for (a, b) in [(0.0, -0.0), (-0.0, -0.0), (-0.0, 0.0), (5e-324, -5e-324)] {
            assert_eq!(add_exact(a, b).to_bits(), (a + b).to_bits());
        }
    }
}
