//! The few vector operations the window kernel is written in ([`Simd`]), on [`LANES`] doubles at
//! a time: on plain arrays for any target ([`Portable`]) and on AVX2 through `pulp`. Every
//! operation is the IEEE 754 operation on each lane, so every implementation gives the same bits.

use super::{LANES, Lanes};

/// The few vector operations the window is written in, on [`LANES`] doubles at a time. Every
/// operation is the IEEE 754 operation on each lane (the comparisons are Rust's `<`, `>=`,
/// `!=`), so every implementation gives the same bits.
pub(super) trait Simd: Copy {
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
pub(super) struct Portable;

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
