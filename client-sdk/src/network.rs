//! The network of one robot (MODEL.md §3): neuron layout, synapse lists, and the integration of
//! one robot step's window with current-based synapses and trace-based STDP.
//!
//! State is structure-of-arrays (`v`, `u`, `bias`, `ext`, `syn`, traces …), one entry per
//! Izhikevich neuron, stored in chunks of [`LANES`] neurons so that one Euler step of a chunk is
//! a handful of vector instructions. Synapses are stored sparsely, grouped by presynaptic neuron
//! (CSR), and delivered only when their neuron spikes. No dense matrix and no nalgebra: the
//! weight matrix of a 4-colour robot is 28 × 28 with about 80 non-zeros, spikes are rare (a few
//! per neuron per 300 ms window), so an event-driven sparse delivery costs a handful of additions
//! per spike where a dense mat-vec would cost 784 multiplications per 0.25 ms step.
//!
//! Every synapse has the same time constant, so one synaptic current per *postsynaptic* neuron
//! suffices: it decays by `exp(−dt/τ_syn)` per step and a presynaptic spike adds `w` to it. A
//! spike at step s reaches its targets at step s + 1 (one-step transmission delay).
//!
//! The T_aN neurons are not integrated here: they are eligibility traces (see `adaptation`).
//!
//! # Bit for bit, whichever way it runs
//! Every neuron goes through exactly the floating-point operations of the one-neuron-at-a-time
//! integration (`Izhikevich::step`, then the four decays), in the same order; a chunk does them
//! for [`LANES`] neurons side by side, which changes nothing in any lane. The window is compiled
//! twice, for baseline x86-64 and for AVX2 (picked at run time, [`Kernel`]); no fused
//! multiply-add is used on either (Rust never contracts `a * b + c`). What the integration skips
//! it skips only where the skipped operation provably returns its input bit for bit:
//! - a chunk of sensor neurons (no incoming synapse, so a constant input over the window) whose
//!   `v` and `u` came out of a step unchanged is at a fixed point and is not stepped again in
//!   that window ("frozen");
//! - a chunk whose traces all sit where the decay no longer changes them (`Decay`) is not
//!   decayed until one of its neurons spikes.
//!
//! # No subnormal arithmetic
//! A trace or current that is not refreshed decays into the subnormal range and then sticks a
//! few dozen units of the last place above zero. x86 runs every multiplication with a subnormal
//! operand or result, and every addition with a subnormal result, in microcode — about a
//! hundred times slower than the vector instruction around it. The window never hands such an
//! operation to the hardware: the decay of a value that small is done in integer arithmetic
//! (`Decay::mul_exact`, the correctly rounded product), and so is a sum of two such values
//! (`add_exact`). Both are tested against the hardware's results.
//!
//! # The membrane trace
//! Stepping does not record it; `Network::trace` runs the last window again from its saved
//! start and samples it on the way (see there).

use crate::neuron::Izhikevich;
use swarmstep_proto::BrainParams;

/// Number of neurons before the first colour module: CL, CR, DL, DR.
const AVOID: usize = 4;
/// Izhikevich neurons per colour module: TLC, TRC, V0, V1, V2 (T_aN lives in `adaptation`).
const PER_MODULE: usize = 5;

pub const CL: usize = 0;
pub const CR: usize = 1;
pub const DL: usize = 2;
pub const DR: usize = 3;

/// Index of a module neuron: `role` 0 = TLC, 1 = TRC, 2..=4 = V0..V2.
#[inline]
pub const fn module_neuron(k: usize, role: usize) -> usize {
    AVOID + PER_MODULE * k + role
}
pub const TLC: usize = 0;
pub const TRC: usize = 1;
/// Role of vision neuron V_j: `V0 + j`.
pub const V0: usize = 2;

/// Indices of the four output-side neurons for `colours` modules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outputs {
    pub visln: usize,
    pub visrn: usize,
    pub mln: usize,
    pub mrn: usize,
}

impl Outputs {
    pub const fn new(colours: usize) -> Self {
        let base = AVOID + PER_MODULE * colours;
        Outputs {
            visln: base,
            visrn: base + 1,
            mln: base + 2,
            mrn: base + 3,
        }
    }
}

/// Izhikevich neurons of a robot with `colours` modules.
pub const fn neuron_count(colours: usize) -> usize {
    AVOID + PER_MODULE * colours + 4
}

/// Initial CS weights `[V0, V1, V2]` onto VISLN and onto VISRN, the same for every module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsInit {
    pub to_visln: [f64; 3],
    pub to_visrn: [f64; 3],
}

/// Neurons per chunk of the state: one AVX2 vector of `f64`.
pub const LANES: usize = 4;

/// One state variable of a chunk.
type Lanes = [f64; LANES];

const SIGN: u64 = 1 << 63;
const MANTISSA: u64 = (1 << 52) - 1;
const EXP_ALL: u64 = 0x7ff << 52;
/// Bits of 2⁻¹⁰²¹. Below it in magnitude a double lies on the grid of 2⁻¹⁰⁷⁴ (the subnormal
/// spacing), and its bit pattern without the sign is that multiple of 2⁻¹⁰⁷⁴.
const GRID_BELOW: u64 = 2 << 52;
/// 2⁻¹⁰²¹. Sums of operands that are zero or at least this large in magnitude are left to the
/// hardware. Such a sum is subnormal only if two of them cancel to within 2⁻¹⁰²² (say 2⁻¹⁰²¹
/// and −(2⁻¹⁰²¹ − 2⁻¹⁰⁷³)): the hardware still gives the right bits, just slowly, and the
/// currents and traces of a brain do not come that close. What does happen all the time — a
/// current decaying through the subnormal range, or stuck there, added to zero or to another
/// one — goes to `add_exact`.
const TINY: f64 = f64::from_bits(GRID_BELOW);

/// `a + b`, bit for bit, without subnormal arithmetic where both operands lie below 2⁻¹⁰²¹ in
/// magnitude: such values are integer multiples of 2⁻¹⁰⁷⁴, and their sum, exact whenever it is
/// that small too, is formed on the integers. Larger sums go to the hardware (normal results).
#[inline]
fn add_exact(a: f64, b: f64) -> f64 {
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
fn mul_exact(x: f64, f: f64) -> f64 {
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
struct Decay {
    factor: f64,
    fixed_below: f64,
    exact_below: f64,
    /// For a factor in [0.5, 1) (every τ above dt / ln 2): its significand as an integer, with
    /// which [`Decay::mul_small`] rounds a small product in a few integer instructions.
    significand: Option<u64>,
}

impl Decay {
    fn new(factor: f64) -> Decay {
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
    fn mul_small(self, x: f64, m: u64) -> f64 {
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
    fn apply(self, x: f64) -> f64 {
        if x.abs() < self.exact_below {
            mul_exact(x, self.factor)
        } else {
            x * self.factor
        }
    }

    /// The lanes of `small` (a bit per lane), which the vector step left as they were.
    #[cold]
    #[inline(never)]
    fn fix(self, x: &mut Lanes, small: u32) {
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
    fn all_fixed(self, x: &Lanes) -> bool {
        x.iter().all(|&xl| xl.abs() < self.fixed_below)
    }
}

/// The few vector operations the window is written in, on [`LANES`] doubles at a time. Every
/// operation is the IEEE 754 operation on each lane (the comparisons are Rust's `<`, `>=`,
/// `!=`), so every implementation gives the same bits.
trait Simd: Copy {
    type F: Copy;
    type M: Copy;
    fn splat(self, x: f64) -> Self::F;
    fn load(self, x: &Lanes) -> Self::F;
    fn store(self, x: &mut Lanes, v: Self::F);
    fn add(self, a: Self::F, b: Self::F) -> Self::F;
    fn sub(self, a: Self::F, b: Self::F) -> Self::F;
    fn mul(self, a: Self::F, b: Self::F) -> Self::F;
    fn abs(self, a: Self::F) -> Self::F;
    /// `if a > b { a } else { b }` per lane.
    fn max_gt(self, a: Self::F, b: Self::F) -> Self::F;
    fn lt(self, a: Self::F, b: Self::F) -> Self::M;
    fn ge(self, a: Self::F, b: Self::F) -> Self::M;
    fn ne(self, a: Self::F, b: Self::F) -> Self::M;
    fn eq(self, a: Self::F, b: Self::F) -> Self::M;
    fn same_bits(self, a: Self::F, b: Self::F) -> Self::M;
    fn and(self, a: Self::M, b: Self::M) -> Self::M;
    fn or(self, a: Self::M, b: Self::M) -> Self::M;
    /// `if m { a } else { b }` per lane.
    fn select(self, m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// `if m { +0 } else { a }` per lane.
    fn zero_where(self, m: Self::M, a: Self::F) -> Self::F;
    /// `if m { a } else { +0 }` per lane.
    fn keep_where(self, m: Self::M, a: Self::F) -> Self::F;
    /// The bitwise or of the lanes' bit patterns.
    fn or_bits(self, a: Self::F, b: Self::F) -> Self::F;
    fn any(self, m: Self::M) -> bool;
    fn all(self, m: Self::M) -> bool;
    /// Bit `l` set for each true lane `l`.
    fn bits(self, m: Self::M) -> u32;
    /// `a as f32` per lane (round to nearest).
    fn to_f32(self, a: Self::F) -> [f32; LANES];
}

/// [`Simd`] on plain arrays, for any target.
#[derive(Debug, Clone, Copy)]
struct Portable;

impl Simd for Portable {
    type F = Lanes;
    type M = [bool; LANES];
    #[inline(always)]
    fn splat(self, x: f64) -> Lanes {
        [x; LANES]
    }
    #[inline(always)]
    fn load(self, x: &Lanes) -> Lanes {
        *x
    }
    #[inline(always)]
    fn store(self, x: &mut Lanes, v: Lanes) {
        *x = v;
    }
    #[inline(always)]
    fn add(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] + b[l])
    }
    #[inline(always)]
    fn sub(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] - b[l])
    }
    #[inline(always)]
    fn mul(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] * b[l])
    }
    #[inline(always)]
    fn abs(self, a: Lanes) -> Lanes {
        a.map(f64::abs)
    }
    #[inline(always)]
    fn max_gt(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| if a[l] > b[l] { a[l] } else { b[l] })
    }
    #[inline(always)]
    fn lt(self, a: Lanes, b: Lanes) -> [bool; LANES] {
        std::array::from_fn(|l| a[l] < b[l])
    }
    #[inline(always)]
    fn ge(self, a: Lanes, b: Lanes) -> [bool; LANES] {
        std::array::from_fn(|l| a[l] >= b[l])
    }
    #[inline(always)]
    fn ne(self, a: Lanes, b: Lanes) -> [bool; LANES] {
        std::array::from_fn(|l| a[l] != b[l])
    }
    #[inline(always)]
    fn eq(self, a: Lanes, b: Lanes) -> [bool; LANES] {
        std::array::from_fn(|l| a[l] == b[l])
    }
    #[inline(always)]
    fn same_bits(self, a: Lanes, b: Lanes) -> [bool; LANES] {
        std::array::from_fn(|l| a[l].to_bits() == b[l].to_bits())
    }
    #[inline(always)]
    fn and(self, a: [bool; LANES], b: [bool; LANES]) -> [bool; LANES] {
        std::array::from_fn(|l| a[l] & b[l])
    }
    #[inline(always)]
    fn or(self, a: [bool; LANES], b: [bool; LANES]) -> [bool; LANES] {
        std::array::from_fn(|l| a[l] | b[l])
    }
    #[inline(always)]
    fn select(self, m: [bool; LANES], a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| if m[l] { a[l] } else { b[l] })
    }
    #[inline(always)]
    fn zero_where(self, m: [bool; LANES], a: Lanes) -> Lanes {
        std::array::from_fn(|l| if m[l] { 0.0 } else { a[l] })
    }
    #[inline(always)]
    fn keep_where(self, m: [bool; LANES], a: Lanes) -> Lanes {
        std::array::from_fn(|l| if m[l] { a[l] } else { 0.0 })
    }
    #[inline(always)]
    fn or_bits(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| f64::from_bits(a[l].to_bits() | b[l].to_bits()))
    }
    #[inline(always)]
    fn any(self, m: [bool; LANES]) -> bool {
        m.iter().any(|&x| x)
    }
    #[inline(always)]
    fn all(self, m: [bool; LANES]) -> bool {
        m.iter().all(|&x| x)
    }
    #[inline(always)]
    fn bits(self, m: [bool; LANES]) -> u32 {
        (0..LANES).map(|l| u32::from(m[l]) << l).sum()
    }
    #[inline(always)]
    fn to_f32(self, a: Lanes) -> [f32; LANES] {
        a.map(|x| x as f32)
    }
}

/// [`Simd`] on AVX2 vectors, through `pulp`'s safe wrappers of the intrinsics (the token proves
/// the CPU has them).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{LANES, Lanes, Simd};
    use core::arch::x86_64::{__m256d, _CMP_EQ_OQ, _CMP_GE_OQ, _CMP_LT_OQ, _CMP_NEQ_UQ};
    use pulp::x86::V3;

    impl Simd for V3 {
        type F = __m256d;
        type M = __m256d;
        #[inline(always)]
        fn splat(self, x: f64) -> __m256d {
            self.avx._mm256_set1_pd(x)
        }
        #[inline(always)]
        fn load(self, x: &Lanes) -> __m256d {
            pulp::cast(*x)
        }
        #[inline(always)]
        fn store(self, x: &mut Lanes, v: __m256d) {
            *x = pulp::cast(v);
        }
        #[inline(always)]
        fn add(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_add_pd(a, b)
        }
        #[inline(always)]
        fn sub(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_sub_pd(a, b)
        }
        #[inline(always)]
        fn mul(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_mul_pd(a, b)
        }
        #[inline(always)]
        fn abs(self, a: __m256d) -> __m256d {
            self.avx._mm256_andnot_pd(self.splat(-0.0), a)
        }
        #[inline(always)]
        fn max_gt(self, a: __m256d, b: __m256d) -> __m256d {
            // MAXPD returns its first operand where it is greater, else the second (also for a
            // NaN in either): exactly `if a > b { a } else { b }`.
            self.avx._mm256_max_pd(a, b)
        }
        #[inline(always)]
        fn lt(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_cmp_pd::<_CMP_LT_OQ>(a, b)
        }
        #[inline(always)]
        fn ge(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_cmp_pd::<_CMP_GE_OQ>(a, b)
        }
        #[inline(always)]
        fn ne(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_cmp_pd::<_CMP_NEQ_UQ>(a, b)
        }
        #[inline(always)]
        fn eq(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_cmp_pd::<_CMP_EQ_OQ>(a, b)
        }
        #[inline(always)]
        fn same_bits(self, a: __m256d, b: __m256d) -> __m256d {
            pulp::cast(self.avx2._mm256_cmpeq_epi64(pulp::cast(a), pulp::cast(b)))
        }
        #[inline(always)]
        fn and(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_and_pd(a, b)
        }
        #[inline(always)]
        fn or(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_or_pd(a, b)
        }
        #[inline(always)]
        fn select(self, m: __m256d, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_blendv_pd(b, a, m)
        }
        #[inline(always)]
        fn zero_where(self, m: __m256d, a: __m256d) -> __m256d {
            self.avx._mm256_andnot_pd(m, a)
        }
        #[inline(always)]
        fn keep_where(self, m: __m256d, a: __m256d) -> __m256d {
            self.avx._mm256_and_pd(m, a)
        }
        #[inline(always)]
        fn or_bits(self, a: __m256d, b: __m256d) -> __m256d {
            self.avx._mm256_or_pd(a, b)
        }
        #[inline(always)]
        fn any(self, m: __m256d) -> bool {
            self.avx._mm256_movemask_pd(m) != 0
        }
        #[inline(always)]
        fn all(self, m: __m256d) -> bool {
            self.avx._mm256_movemask_pd(m) == (1 << LANES) - 1
        }
        #[inline(always)]
        fn bits(self, m: __m256d) -> u32 {
            self.avx._mm256_movemask_pd(m) as u32
        }
        #[inline(always)]
        fn to_f32(self, a: __m256d) -> [f32; LANES] {
            pulp::cast(self.avx._mm256_cvtpd_ps(a))
        }
    }
}

/// The constants of one window, splatted.
#[derive(Clone, Copy)]
struct Consts<F> {
    k004: F,
    k5: F,
    k140: F,
    dt: F,
    dt_a: F,
    b: F,
    floor: F,
    peak: F,
    tiny: F,
    zero: F,
    syn: DecayConsts<F>,
    inh: DecayConsts<F>,
    plus: DecayConsts<F>,
    minus: DecayConsts<F>,
}

#[derive(Clone, Copy)]
struct DecayConsts<F> {
    d: Decay,
    factor: F,
    exact_below: F,
    fixed_below: F,
}

impl<F: Copy> Consts<F> {
    fn new<S: Simd<F = F>>(s: S, nrn: &Izhikevich, net: &Network) -> Self {
        let decay = |d: Decay| DecayConsts {
            d,
            factor: s.splat(d.factor),
            exact_below: s.splat(d.exact_below),
            fixed_below: s.splat(d.fixed_below),
        };
        Consts {
            k004: s.splat(0.04),
            k5: s.splat(5.0),
            k140: s.splat(140.0),
            dt: s.splat(nrn.dt),
            // `u + dt · a · (b v − u)` multiplies `dt · a` first.
            dt_a: s.splat(nrn.dt * nrn.a),
            b: s.splat(nrn.b),
            floor: s.splat(nrn.v_floor),
            peak: s.splat(nrn.v_peak),
            tiny: s.splat(TINY),
            zero: s.splat(0.0),
            syn: decay(net.decay_syn),
            inh: decay(net.decay_inh),
            plus: decay(net.stdp.decay_plus),
            minus: decay(net.stdp.decay_minus),
        }
    }
}

/// `Izhikevich::euler` on a chunk: the same operations in the same order.
#[inline(always)]
fn euler<S: Simd>(s: S, k: &Consts<S::F>, v: S::F, u: S::F, i: S::F) -> (S::F, S::F) {
    // v + dt · (((0.04 v) v + 5 v) + 140 − u + i)
    let q = s.add(s.mul(s.mul(k.k004, v), v), s.mul(k.k5, v));
    let q = s.add(s.sub(s.add(q, k.k140), u), i);
    let nv = s.max_gt(s.add(v, s.mul(k.dt, q)), k.floor);
    // u + (dt · a) · (b v' − u)
    let nu = s.add(u, s.mul(k.dt_a, s.sub(s.mul(k.b, nv), u)));
    (nv, nu)
}

/// Decay one state variable of a chunk (see [`Decay`]): small lanes are multiplied as zeros
/// and left as they were, then finished by [`Decay::fix`] if any of them is no fixed point.
///
/// The result is put together as `(masked · factor) | (small lanes of x)` on the bits rather
/// than with a select: a select on the same mask would let the optimiser see that the product
/// of a small lane is never used and multiply the unmasked value instead, which is the
/// subnormal multiplication this avoids (it did so on the portable kernel). `+0 · factor` is
/// `+0`, whose bits are all zero, so the or takes the other side in each lane.
#[inline(always)]
fn decay<S: Simd>(s: S, d: &DecayConsts<S::F>, x: &mut Lanes) {
    let xv = s.load(x);
    let a = s.abs(xv);
    let small = s.lt(a, d.exact_below);
    let p = s.mul(s.zero_where(small, xv), d.factor);
    s.store(x, s.or_bits(p, s.keep_where(small, xv)));
    if s.any(s.and(small, s.ge(a, d.fixed_below))) {
        d.d.fix(x, s.bits(small));
    }
}

/// `v`, `u` and every other per-neuron variable of [`LANES`] neurons, side by side, with what
/// the window knows about the chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chunk {
    v: Lanes,
    u: Lanes,
    bias: Lanes,
    /// Sensor (or noise) current, held constant over a window.
    ext: Lanes,
    /// Synaptic current.
    syn: Lanes,
    /// Inhibitory synaptic current (negative weights), decaying more slowly than `syn`.
    syn_inh: Lanes,
    /// `ext + syn + syn_inh` at the last Euler step (for snapshots).
    input: Lanes,
    /// Presynaptic trace (decays with τ₊; read when the neuron's targets spike: LTP).
    x_pre: Lanes,
    /// Postsynaptic trace (decays with τ₋; read when the neuron's sources spike: LTD).
    x_post: Lanes,
    /// `bias + input`, when the input is constant over the window.
    drive: Lanes,
    /// 1 for a lane that spiked since the last trace sample, else 0.
    spiked: Lanes,
    /// Some lane is the target of a synapse.
    has_input: bool,
    /// No lane has input, and the synaptic currents are at rest: `drive` is constant.
    constant: bool,
    /// Constant, and `v`, `u` came out of a step unchanged: nothing changes any more.
    frozen: bool,
    /// Some trace is still decaying.
    traces_live: bool,
    /// Frozen with settled traces: nothing to do until a neuron of it spikes (it cannot: its
    /// state is a fixed point) or the window ends.
    idle: bool,
    /// The window's external current (not +0) or bias (also 0) is below 2⁻¹⁰²¹ in some lane,
    /// so the input sums are always formed in `exact_inputs`.
    tiny_ext: bool,
    /// Lanes (a bit each) whose `input` and `drive` still hold for their currents, which are
    /// fixed points of the decays (see `exact_inputs`); cleared when a spike reaches the lane.
    held: u8,
}

/// Pair-based additive STDP on traces; factors precomputed per Euler step.
#[derive(Debug, Clone, PartialEq)]
struct Stdp {
    enabled: bool,
    a_plus: f64,
    a_minus: f64,
    w_max: f64,
    decay_plus: Decay,
    decay_minus: Decay,
}

/// Which compiled version of the window integration runs. Both give the same bits; AVX2 is
/// picked at run time where the CPU has it ([`Kernel::best`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Plain arrays, compiled for the baseline of the target (SSE2 on x86-64).
    Portable,
    /// x86-64 with AVX2 (x86-64-v3).
    Avx2,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if pulp::x86::V3::try_new().is_some() {
            return Kernel::Avx2;
        }
        Kernel::Portable
    }

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
        }
    }
}

/// How often (in Euler steps) the window looks for frozen chunks and settled traces.
const CHECK_EVERY: usize = 16;

#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    neuron: Izhikevich,
    stdp: Stdp,
    decay_syn: Decay,
    /// Per-step decay of the inhibitory synaptic current (`tau_syn_inh_ms`).
    decay_inh: Decay,
    steps_per_window: usize,
    steps_per_sample: usize,
    kernel: Kernel,
    /// Izhikevich neurons, in the internal order; `chunks` holds them [`LANES`] at a time, the
    /// last chunk padded with inert lanes (bias 0, at rest, no synapses, never read).
    n: usize,
    chunks: Vec<Chunk>,
    pub(crate) spikes_step: Vec<u32>,
    pub(crate) spikes_total: Vec<u64>,

    // Synapses, grouped by presynaptic neuron: those of neuron p are `out_start[p]..out_start[p+1]`.
    out_start: Vec<u32>,
    pub(crate) syn_pre: Vec<u32>,
    pub(crate) syn_post: Vec<u32>,
    pub(crate) syn_w: Vec<f64>,
    pub(crate) syn_plastic: Vec<bool>,
    /// Per presynaptic neuron: whether its plastic synapses learn in this window (the STDP
    /// gate, set by the brain before each window).
    pub(crate) learn: Vec<bool>,
    /// Plastic synapses grouped by postsynaptic neuron: `pin_syn[pin_start[q]..pin_start[q+1]]`.
    pin_start: Vec<u32>,
    pin_syn: Vec<u32>,

    // Recordings of the last window, preallocated.
    /// `(neuron, step)` of every spike in the last window, in time order.
    pub(crate) spike_log: Vec<(u32, u32)>,
    /// What the last window started from, to run it again for [`Network::trace`].
    start: WindowStart,
    /// Where a run again writes the membrane trace (empty while stepping: see
    /// [`Network::trace`]).
    trace: Vec<f32>,
    /// Neurons that spiked in the current Euler step, in index order.
    fired: Vec<u32>,
    /// Chunks with something to do in the current Euler step (see `Chunk::idle`).
    active: Vec<u32>,
}

/// Everything a window depends on besides the parameters, as it was when the window started.
#[derive(Debug, Clone, PartialEq)]
struct WindowStart {
    ran: bool,
    chunks: Vec<Chunk>,
    syn_w: Vec<f64>,
    learn: Vec<bool>,
    stdp_enabled: bool,
}

/// A per-neuron state variable of a [`Network`], read lane by lane.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Column<'a> {
    chunks: &'a [Chunk],
    n: usize,
    field: fn(&Chunk) -> &Lanes,
}

impl Column<'_> {
    pub(crate) fn len(&self) -> usize {
        self.n
    }

    pub(crate) fn get(&self, i: usize) -> f64 {
        (self.field)(&self.chunks[i / LANES])[i % LANES]
    }

    pub(crate) fn iter(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.n).map(|i| self.get(i))
    }
}

impl Network {
    /// The network of MODEL.md §3 for `colours` modules, each neuron at its resting point.
    /// `params` must have passed `BrainParams::validate`.
    pub fn new(p: &BrainParams, colours: usize, cs: CsInit) -> Self {
        let n = neuron_count(colours);
        let o = Outputs::new(colours);
        let mut bias = vec![p.sensor_bias; n];
        for k in 0..colours {
            for j in 0..3 {
                bias[module_neuron(k, V0 + j)] = p.bias_init;
            }
        }
        bias[o.visln] = p.interneuron_bias;
        bias[o.visrn] = p.interneuron_bias;
        bias[o.mln] = p.motor_tonic;
        bias[o.mrn] = p.motor_tonic;

        // (pre, post, weight, plastic) in a fixed order: that order is the snapshot's.
        let mut edges: Vec<(usize, usize, f64, bool)> = Vec::new();
        // Obstacle avoidance: a left contact/obstacle turns the robot right (left wheel
        // forward, right wheel back), and any of them silences target approach. The right
        // side's cross inhibition is weaker (`avoid_asymmetry`) so a head-on contact pivots
        // the robot right rather than trapping it.
        for (pre, own, other, w_exc, w_inh) in [
            (CL, o.mln, o.mrn, p.w_contact_exc, p.w_contact_inh),
            (
                CR,
                o.mrn,
                o.mln,
                p.w_contact_exc,
                p.w_contact_inh * (1.0 - p.avoid_asymmetry),
            ),
            (DL, o.mln, o.mrn, p.w_distance_exc, p.w_distance_inh),
            (
                DR,
                o.mrn,
                o.mln,
                p.w_distance_exc,
                p.w_distance_inh * (1.0 - p.avoid_asymmetry),
            ),
        ] {
            edges.push((pre, own, w_exc, false));
            edges.push((pre, other, w_inh, false));
            edges.push((pre, o.visln, p.w_avoid_vis, false));
            edges.push((pre, o.visrn, p.w_avoid_vis, false));
        }
        for k in 0..colours {
            // Innate US paths: the target under the left front turns the robot left (speeds up
            // the right wheel), and vice versa.
            edges.push((module_neuron(k, TLC), o.visrn, p.w_target_vis, false));
            edges.push((module_neuron(k, TRC), o.visln, p.w_target_vis, false));
            // Plastic CS paths: every vision neuron onto both interneurons; STDP learns which
            // matter (V0 → VISRN, V2 → VISLN, V1 → both).
            for j in 0..3 {
                let pre = module_neuron(k, V0 + j);
                edges.push((pre, o.visln, cs.to_visln[j], true));
                edges.push((pre, o.visrn, cs.to_visrn[j], true));
            }
        }
        edges.push((o.visln, o.mln, p.w_vis_motor, false));
        edges.push((o.visrn, o.mrn, p.w_vis_motor, false));
        // Stable sort by pre keeps the listed order within a neuron's outgoing synapses.
        edges.sort_by_key(|e| e.0);

        let mut out_start = vec![0u32; n + 1];
        for e in &edges {
            out_start[e.0 + 1] += 1;
        }
        for i in 0..n {
            out_start[i + 1] += out_start[i];
        }
        let mut pin_start = vec![0u32; n + 1];
        for e in edges.iter().filter(|e| e.3) {
            pin_start[e.1 + 1] += 1;
        }
        for i in 0..n {
            pin_start[i + 1] += pin_start[i];
        }
        let mut pin_syn = vec![0u32; pin_start[n] as usize];
        let mut fill = pin_start.clone();
        for (s, e) in edges.iter().enumerate().filter(|(_, e)| e.3) {
            pin_syn[fill[e.1] as usize] = s as u32;
            fill[e.1] += 1;
        }

        let neuron = Izhikevich::from_params(p);
        // Padding lanes: bias 0, no input, at their resting point.
        let mut chunks: Vec<Chunk> = bias
            .chunks(LANES)
            .map(|b| {
                let mut c = Chunk {
                    v: [0.0; LANES],
                    u: [0.0; LANES],
                    bias: [0.0; LANES],
                    ext: [0.0; LANES],
                    syn: [0.0; LANES],
                    syn_inh: [0.0; LANES],
                    input: [0.0; LANES],
                    x_pre: [0.0; LANES],
                    x_post: [0.0; LANES],
                    drive: [0.0; LANES],
                    spiked: [0.0; LANES],
                    has_input: false,
                    constant: false,
                    frozen: false,
                    traces_live: false,
                    idle: false,
                    tiny_ext: false,
                    held: 0,
                };
                c.bias[..b.len()].copy_from_slice(b);
                for l in 0..LANES {
                    (c.v[l], c.u[l]) = neuron.resting_state(c.bias[l]);
                }
                c
            })
            .collect();
        for e in &edges {
            chunks[e.1 / LANES].has_input = true;
        }
        let steps_per_window = p.steps_per_window();
        let steps_per_sample = p.steps_per_trace_sample();
        Network {
            neuron,
            stdp: Stdp {
                enabled: p.stdp_enabled,
                a_plus: p.stdp_a_plus,
                a_minus: p.stdp_a_minus,
                w_max: p.cs_w_max,
                decay_plus: Decay::new(libm::exp(-p.dt_ms / p.stdp_tau_plus_ms)),
                decay_minus: Decay::new(libm::exp(-p.dt_ms / p.stdp_tau_minus_ms)),
            },
            decay_syn: Decay::new(libm::exp(-p.dt_ms / p.tau_syn_ms)),
            decay_inh: Decay::new(libm::exp(-p.dt_ms / p.tau_syn_inh_ms)),
            steps_per_window,
            steps_per_sample,
            kernel: Kernel::best(),
            n,
            spikes_step: vec![0; n],
            spikes_total: vec![0; n],
            out_start,
            syn_pre: edges.iter().map(|e| e.0 as u32).collect(),
            syn_post: edges.iter().map(|e| e.1 as u32).collect(),
            syn_w: edges.iter().map(|e| e.2).collect(),
            syn_plastic: edges.iter().map(|e| e.3).collect(),
            learn: vec![true; n],
            pin_start,
            pin_syn,
            // Generous: a neuron spikes at most every few steps; beyond this the log grows
            // once and keeps its capacity.
            spike_log: Vec::with_capacity(n * 64),
            start: WindowStart {
                ran: false,
                chunks: chunks.clone(),
                syn_w: edges.iter().map(|e| e.2).collect(),
                learn: vec![true; n],
                stdp_enabled: p.stdp_enabled,
            },
            trace: Vec::new(),
            fired: Vec::with_capacity(n),
            active: Vec::with_capacity(chunks.len()),
            chunks,
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn steps_per_window(&self) -> usize {
        self.steps_per_window
    }

    pub fn steps_per_sample(&self) -> usize {
        self.steps_per_sample
    }

    pub fn dt(&self) -> f64 {
        self.neuron.dt
    }

    pub fn set_stdp(&mut self, enabled: bool) {
        self.stdp.enabled = enabled;
    }

    /// The kernel [`Network::run_window`] uses.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Use `kernel` from now on if this CPU runs it, else the portable one; returns the kernel
    /// in use. Every kernel gives the same bits.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Kernel {
        self.kernel = match kernel {
            Kernel::Avx2 if Kernel::best() == Kernel::Avx2 => Kernel::Avx2,
            _ => Kernel::Portable,
        };
        self.kernel
    }

    fn column(&self, field: fn(&Chunk) -> &Lanes) -> Column<'_> {
        Column {
            chunks: &self.chunks,
            n: self.n,
            field,
        }
    }

    pub(crate) fn v(&self) -> Column<'_> {
        self.column(|c| &c.v)
    }
    pub(crate) fn u(&self) -> Column<'_> {
        self.column(|c| &c.u)
    }
    pub(crate) fn bias(&self) -> Column<'_> {
        self.column(|c| &c.bias)
    }
    pub(crate) fn ext(&self) -> Column<'_> {
        self.column(|c| &c.ext)
    }
    pub(crate) fn syn(&self) -> Column<'_> {
        self.column(|c| &c.syn)
    }
    pub(crate) fn syn_inh(&self) -> Column<'_> {
        self.column(|c| &c.syn_inh)
    }
    pub(crate) fn input(&self) -> Column<'_> {
        self.column(|c| &c.input)
    }
    pub(crate) fn x_pre(&self) -> Column<'_> {
        self.column(|c| &c.x_pre)
    }
    pub(crate) fn x_post(&self) -> Column<'_> {
        self.column(|c| &c.x_post)
    }

    /// Every per-neuron state variable, in the order the state hash feeds them: `v`, `u`, bias,
    /// external current, excitatory and inhibitory synaptic current, input, and the pre- and
    /// postsynaptic traces.
    pub(crate) fn state_columns(&self) -> [Column<'_>; 9] {
        [
            self.v(),
            self.u(),
            self.bias(),
            self.ext(),
            self.syn(),
            self.syn_inh(),
            self.input(),
            self.x_pre(),
            self.x_post(),
        ]
    }

    /// Set the external current of neuron `i` (held over the next window).
    pub(crate) fn set_ext(&mut self, i: usize, x: f64) {
        assert!(i < self.n, "neuron {i} of {}", self.n);
        self.chunks[i / LANES].ext[i % LANES] = x;
    }

    /// Set the bias current of neuron `i`.
    pub(crate) fn set_bias(&mut self, i: usize, x: f64) {
        assert!(i < self.n, "neuron {i} of {}", self.n);
        self.chunks[i / LANES].bias[i % LANES] = x;
    }

    /// Weight of the synapse `pre → post`, if there is one.
    pub fn weight(&self, pre: usize, post: usize) -> Option<f64> {
        let (a, b) = (
            self.out_start[pre] as usize,
            self.out_start[pre + 1] as usize,
        );
        (a..b)
            .find(|&s| self.syn_post[s] as usize == post)
            .map(|s| self.syn_w[s])
    }

    /// Integrate one window with the currents in `ext` held constant.
    pub fn run_window(&mut self) {
        let start = &mut self.start;
        start.ran = true;
        start.chunks.copy_from_slice(&self.chunks);
        start.syn_w.copy_from_slice(&self.syn_w);
        start.learn.copy_from_slice(&self.learn);
        start.stdp_enabled = self.stdp.enabled;
        self.run::<false>();
    }

    /// The membrane potential of every neuron over the last window, one row of `n` per trace
    /// sample (`v_peak` for a sample interval in which the neuron spiked, so spikes show in a
    /// 1 ms trace); zeros before the first window.
    ///
    /// Stepping does not record it (that would write 34 kB per robot step for a 4-colour brain
    /// that nobody reads): the window is run again from its saved start, which gives the same
    /// bits, and sampled on the way.
    pub(crate) fn trace(&self) -> Vec<f32> {
        let samples = self.steps_per_window / self.steps_per_sample;
        if !self.start.ran {
            return vec![0.0; self.n * samples];
        }
        let mut again = self.clone();
        again.chunks.copy_from_slice(&self.start.chunks);
        again.syn_w.copy_from_slice(&self.start.syn_w);
        again.learn.copy_from_slice(&self.start.learn);
        again.stdp.enabled = self.start.stdp_enabled;
        again.trace = vec![0.0; self.n * samples];
        again.run::<true>();
        again.trace
    }

    /// The window on the chosen kernel; `RECORD`: sample the membrane trace into `trace`.
    fn run<const RECORD: bool>(&mut self) {
        match self.kernel {
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => match pulp::x86::V3::try_new() {
                Some(simd) => simd.vectorize(Avx2Window::<RECORD>(self, simd)),
                None => self.window_portable::<RECORD>(),
            },
            _ => self.window_portable::<RECORD>(),
        }
    }

    #[inline(never)]
    fn window_portable<const RECORD: bool>(&mut self) {
        self.window::<_, RECORD>(Portable);
    }

    /// The whole window; inlined into each kernel, so each is compiled for its target.
    #[inline(always)]
    fn window<S: Simd, const RECORD: bool>(&mut self, s: S) {
        self.spikes_step.iter_mut().for_each(|c| *c = 0);
        self.spike_log.clear();
        let k = Consts::new(s, &self.neuron, self);
        let (ds, di, dp, dm) = (
            self.decay_syn,
            self.decay_inh,
            self.stdp.decay_plus,
            self.stdp.decay_minus,
        );
        // With τ₊ = τ₋ both traces start equal and receive the same spikes, so they stay
        // equal: decay one and copy it at the end.
        let merged = dp == dm
            && self
                .chunks
                .iter()
                .all(|c| (0..LANES).all(|l| c.x_pre[l].to_bits() == c.x_post[l].to_bits()));
        for c in &mut self.chunks {
            c.spiked = [0.0; LANES];
            c.constant = !c.has_input && ds.all_fixed(&c.syn) && di.all_fixed(&c.syn_inh);
            c.frozen = false;
            // A bias below `TINY` (zero included) could meet a subnormal input; so could an
            // external current of −0, which the window's `ext + syn` does not special-case.
            c.tiny_ext = (0..LANES).any(|l| {
                let (e, b) = (c.ext[l], c.bias[l]);
                (e != 0.0 && e.abs() < TINY) || e.to_bits() == SIGN || b.abs() < TINY
            });
            if c.constant {
                for l in 0..LANES {
                    c.input[l] = add_exact(add_exact(c.ext[l], c.syn[l]), c.syn_inh[l]);
                    c.drive[l] = add_exact(c.bias[l], c.input[l]);
                }
            }
            c.traces_live = !(dp.all_fixed(&c.x_pre) && (merged || dm.all_fixed(&c.x_post)));
            c.idle = false;
            c.held = 0;
        }
        self.active.clear();
        self.active.extend(0..self.chunks.len() as u32);
        let sps = self.steps_per_sample;
        let (mut to_check, mut to_sample, mut row) = (CHECK_EVERY, sps, 0);
        for step in 0..self.steps_per_window {
            to_check -= 1;
            if to_check == 0 {
                to_check = CHECK_EVERY;
                self.step_chunks::<S, true>(s, &k, merged);
                let chunks = &self.chunks;
                self.active.retain(|&c| !chunks[c as usize].idle);
            } else {
                self.step_chunks::<S, false>(s, &k, merged);
            }
            if !self.fired.is_empty() {
                self.deliver(step as u32, merged);
                self.fired.clear();
            }
            if RECORD {
                to_sample -= 1;
                if to_sample == 0 {
                    to_sample = sps;
                    self.sample(s, &k, row);
                    row += 1;
                }
            }
        }
        if merged {
            for c in &mut self.chunks {
                c.x_post = c.x_pre;
            }
        }
    }

    /// One Euler step of every chunk. Spiking neurons are reset and listed in `fired` in index
    /// order. `CHECK`: also look for chunks that froze and traces that settled.
    #[inline(always)]
    fn step_chunks<S: Simd, const CHECK: bool>(&mut self, s: S, k: &Consts<S::F>, merged: bool) {
        let nrn = &self.neuron;
        for &ci in &self.active {
            let ci = ci as usize;
            let c = &mut self.chunks[ci];
            let spiked = if c.constant {
                if c.frozen {
                    false
                } else {
                    let (v, u) = (s.load(&c.v), s.load(&c.u));
                    let (nv, nu) = euler(s, k, v, u, s.load(&c.drive));
                    s.store(&mut c.v, nv);
                    s.store(&mut c.u, nu);
                    let spiked = s.any(s.ge(nv, k.peak));
                    if CHECK && !spiked && s.all(s.and(s.same_bits(nv, v), s.same_bits(nu, u))) {
                        c.frozen = true;
                    }
                    spiked
                }
            } else {
                let (ext, syn, inh) = (s.load(&c.ext), s.load(&c.syn), s.load(&c.syn_inh));
                // `ext + syn`: where `ext` is +0 (an interneuron's), that is `syn` itself (+0 for
                // a zero `syn`), formed on the bits: the hardware would spend microcode on a
                // `syn` that has decayed into the subnormal range. Elsewhere `ext` is at least
                // `TINY` (`tiny_ext` sends the rest to `exact_inputs`) and the sum is normal.
                // The two sides are put together with an or, not a select (see `decay`).
                let ext0 = s.same_bits(ext, k.zero);
                let syn_alone = s.zero_where(s.eq(syn, k.zero), syn);
                let hw = s.add(ext, s.zero_where(ext0, syn));
                let s1 = s.or_bits(s.keep_where(ext0, syn_alone), hw);
                // `s1 + syn_inh` can only come out subnormal where both are below `TINY` and
                // not both zero.
                let small = |x| s.lt(s.abs(x), k.tiny);
                let risky = s.and(
                    s.and(small(s1), small(inh)),
                    s.or(s.ne(s1, k.zero), s.ne(inh, k.zero)),
                );
                let (inp, drive) = if c.tiny_ext || s.any(risky) {
                    exact_inputs(c, k.syn.d, k.inh.d);
                    (s.load(&c.input), s.load(&c.drive))
                } else {
                    c.held = 0;
                    let inp = s.add(s1, inh);
                    (inp, s.add(s.load(&c.bias), inp))
                };
                s.store(&mut c.input, inp);
                let (nv, nu) = euler(s, k, s.load(&c.v), s.load(&c.u), drive);
                s.store(&mut c.v, nv);
                s.store(&mut c.u, nu);
                decay(s, &k.syn, &mut c.syn);
                decay(s, &k.inh, &mut c.syn_inh);
                s.any(s.ge(nv, k.peak))
            };
            if c.traces_live {
                decay(s, &k.plus, &mut c.x_pre);
                if !merged {
                    decay(s, &k.minus, &mut c.x_post);
                }
                if CHECK
                    && k.plus.d.all_fixed(&c.x_pre)
                    && (merged || k.minus.d.all_fixed(&c.x_post))
                {
                    c.traces_live = false;
                }
            }
            if CHECK {
                c.idle = c.frozen && !c.traces_live;
            }
            if spiked {
                reset_spiking(nrn, c, ci, self.n, &mut self.fired);
            }
        }
    }

    /// Row `row` of the membrane trace: `v`, or `v_peak` where the neuron spiked since the last
    /// sample.
    #[inline(always)]
    fn sample<S: Simd>(&mut self, s: S, k: &Consts<S::F>, row: usize) {
        let n = self.n;
        let out = &mut self.trace[row * n..(row + 1) * n];
        for (o, c) in out.chunks_mut(LANES).zip(&mut self.chunks) {
            let marked = s.ne(s.load(&c.spiked), k.zero);
            let v = s.to_f32(s.select(marked, k.peak, s.load(&c.v)));
            match <&mut [f32; LANES]>::try_from(&mut *o) {
                Ok(o) => *o = v,
                Err(_) => o.copy_from_slice(&v[..o.len()]),
            }
            c.spiked = [0.0; LANES];
        }
    }

    /// Handle the spikes of step `s`: synaptic delivery, STDP, then the traces. Weights are
    /// read for delivery before STDP changes them; pairs of spikes in the same step are not
    /// counted (traces are incremented after both updates). Sums and products go through
    /// `add_exact`/`mul_exact`, which give the hardware's bits without its subnormal cost.
    fn deliver(&mut self, s: u32, merged: bool) {
        let st = &self.stdp;
        let chunks = &mut self.chunks;
        let at = |i: usize| (i / LANES, i % LANES);
        let x_post = |chunks: &[Chunk], q: usize| {
            let (c, l) = at(q);
            if merged {
                chunks[c].x_pre[l]
            } else {
                chunks[c].x_post[l]
            }
        };
        for &p in &self.fired {
            let p = p as usize;
            self.spikes_step[p] += 1;
            self.spikes_total[p] += 1;
            self.spike_log.push((p as u32, s));
            for e in self.out_start[p] as usize..self.out_start[p + 1] as usize {
                let (c, l) = at(self.syn_post[e] as usize);
                let w = self.syn_w[e];
                chunks[c].held &= !(1 << l);
                if w >= 0.0 {
                    chunks[c].syn[l] = add_exact(chunks[c].syn[l], w);
                } else {
                    chunks[c].syn_inh[l] = add_exact(chunks[c].syn_inh[l], w);
                }
                if st.enabled && self.syn_plastic[e] && self.learn[p] {
                    // Pre after post: depression by the postsynaptic trace.
                    let xq = x_post(chunks, self.syn_post[e] as usize);
                    let dw = mul_exact(xq, st.a_minus);
                    self.syn_w[e] = f64::max(add_exact(self.syn_w[e], -dw), 0.0);
                }
            }
            if st.enabled {
                for &e in &self.pin_syn[self.pin_start[p] as usize..self.pin_start[p + 1] as usize]
                {
                    let e = e as usize;
                    let pre = self.syn_pre[e] as usize;
                    if !self.learn[pre] {
                        continue;
                    }
                    // Post after pre: potentiation by the presynaptic trace.
                    let (c, l) = at(pre);
                    let dw = mul_exact(chunks[c].x_pre[l], st.a_plus);
                    self.syn_w[e] = f64::min(add_exact(self.syn_w[e], dw), st.w_max);
                }
            }
        }
        for &p in &self.fired {
            let (c, l) = at(p as usize);
            let c = &mut chunks[c];
            c.x_pre[l] += 1.0;
            if !merged {
                c.x_post[l] += 1.0;
            }
            c.traces_live = true;
            c.idle = false;
        }
    }
}

/// The window compiled for AVX2: `pulp` runs `call` under `#[target_feature]` once the CPU is
/// known to have it, and everything the window does is inlined into it.
#[cfg(target_arch = "x86_64")]
struct Avx2Window<'a, const RECORD: bool>(&'a mut Network, pulp::x86::V3);

#[cfg(target_arch = "x86_64")]
impl<const RECORD: bool> pulp::NullaryFnOnce for Avx2Window<'_, RECORD> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        self.0.window::<_, RECORD>(self.1);
    }
}

/// Reset the neurons of chunk `ci` that reached `v_peak`, mark them for the trace and list them
/// in `fired`.
#[cold]
#[inline(never)]
fn reset_spiking(nrn: &Izhikevich, c: &mut Chunk, ci: usize, n: usize, fired: &mut Vec<u32>) {
    for l in 0..LANES {
        let i = ci * LANES + l;
        if i < n && c.v[l] >= nrn.v_peak {
            c.v[l] = nrn.c;
            c.u[l] += nrn.d;
            c.spiked[l] = 1.0;
            fired.push(i as u32);
        }
    }
}

/// Whether `(ext + syn) + inh` could be subnormal on the way: a sum of two terms below `TINY`,
/// not both zero. (If `ext` or `syn` is at least `TINY`, so is `ext + syn` but for a
/// cancellation the currents of a brain do not come near, and a sum with a term at least that
/// large is normal.)
#[inline(always)]
fn risky(ext: f64, syn: f64, inh: f64) -> bool {
    let small = |x: f64| x.abs() < TINY;
    small(ext) && small(syn) && (ext != 0.0 || syn != 0.0 || (inh != 0.0 && small(inh)))
}

/// `ext + syn + syn_inh` and `bias + input` of a chunk that holds values so small that the
/// hardware's sums could be subnormal: `add_exact` in the lanes that have them, the hardware in
/// the others. A lane whose currents are both fixed points of their decays keeps its sums
/// until a spike reaches it (`Chunk::held`): they cannot change, and a quiet interneuron's
/// currents sit there for as long as nothing reaches it.
#[cold]
#[inline(never)]
fn exact_inputs(c: &mut Chunk, syn: Decay, inh: Decay) {
    for l in 0..LANES {
        if c.held & (1 << l) != 0 {
            continue;
        }
        let (e, sy, ih, b) = (c.ext[l], c.syn[l], c.syn_inh[l], c.bias[l]);
        if c.tiny_ext || risky(e, sy, ih) {
            c.input[l] = add_exact(add_exact(e, sy), ih);
            c.drive[l] = add_exact(b, c.input[l]);
        } else {
            c.input[l] = e + sy + ih;
            c.drive[l] = b + c.input[l];
        }
        if sy.abs() < syn.fixed_below && ih.abs() < inh.fixed_below {
            c.held |= 1 << l;
        }
    }
}

#[cfg(test)]
#[path = "network_reference.rs"]
mod reference;

#[cfg(test)]
mod exact_tests {
    use super::{Decay, Portable, add_exact, decay, mul_exact};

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
        let k = |d: Decay| super::DecayConsts {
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

#[cfg(test)]
mod kernel_tests {
    use super::*;
    use swarmstep_proto::brain::CsWeights;

    /// Every state variable of a network, as bits.
    fn bits(n: &Network) -> Vec<u64> {
        let mut out = Vec::new();
        for col in n.state_columns() {
            out.extend(col.iter().map(f64::to_bits));
        }
        out.extend(n.syn_w.iter().map(|x| x.to_bits()));
        out.extend(n.spikes_step.iter().map(|&c| u64::from(c)));
        out.extend(n.spikes_total.iter().copied());
        out.extend(
            n.spike_log
                .iter()
                .map(|&(i, s)| u64::from(i) << 32 | u64::from(s)),
        );
        out.extend(n.trace().iter().map(|x| u64::from(x.to_bits())));
        out
    }

    /// Window `w` of a script with bursts of input and long quiet stretches (currents and
    /// traces decay into the subnormal range and stick there).
    pub(super) fn drive(net: &mut Network, w: u64) {
        let quiet = (40..140).contains(&w) || w % 50 > 44;
        let n = net.len();
        for i in 0..n {
            let k = (w * 7 + i as u64 * 13) % 17;
            net.set_ext(i, if quiet || k > 9 { 0.0 } else { k as f64 * 1.3 });
        }
        // The motor neurons' noise: never quiet.
        net.set_ext(n - 2, ((w % 11) as f64 - 5.0) * 0.3);
        net.set_ext(n - 1, ((w % 7) as f64 - 3.0) * 0.4);
        for (i, l) in net.learn.iter_mut().enumerate() {
            *l = (w + i as u64).is_multiple_of(3);
        }
    }

    pub(super) fn cases() -> Vec<(BrainParams, usize)> {
        let d = BrainParams::default;
        // STDP on in the first two: the experiment's default freezes it, these cases test
        // that the kernels agree on the learning path too.
        vec![
            (
                BrainParams {
                    stdp_enabled: true,
                    ..d()
                },
                4,
            ),
            (
                BrainParams {
                    stdp_enabled: true,
                    stdp_tau_plus_ms: 15.0,
                    stdp_tau_minus_ms: 25.0,
                    cs_weights: CsWeights::Naive,
                    ..d()
                },
                3,
            ),
            (
                BrainParams {
                    dt_ms: 0.5,
                    window_ms: 100.0,
                    trace_dt_ms: 2.0,
                    w_contact_inh: -900.0,
                    ..d()
                },
                6,
            ),
        ]
    }

    pub(super) const CS: CsInit = CsInit {
        to_visln: [12.0, 8.0, 2.0],
        to_visrn: [2.0, 8.0, 12.0],
    };

    #[test]
    fn portable_and_avx2_kernels_give_the_same_bits() {
        for (p, colours) in cases() {
            let mut portable = Network::new(&p, colours, CS);
            let mut best = portable.clone();
            assert_eq!(portable.set_kernel(Kernel::Portable), Kernel::Portable);
            let kernel = best.set_kernel(Kernel::Avx2);
            println!("comparing the portable kernel with {}", kernel.name());
            let mut subnormal = false;
            for w in 0..300 {
                drive(&mut portable, w);
                drive(&mut best, w);
                portable.run_window();
                best.run_window();
                assert!(
                    bits(&portable) == bits(&best),
                    "window {w}: the kernels differ"
                );
                let cols = [portable.syn(), portable.syn_inh(), portable.x_pre()];
                subnormal |= cols.iter().any(|c| c.iter().any(f64::is_subnormal));
            }
            // The script did reach the regimes it is meant to cover.
            assert!(portable.spikes_total.iter().sum::<u64>() > 1000);
            assert!(subnormal, "no current or trace reached the subnormal range");
        }
    }
}
