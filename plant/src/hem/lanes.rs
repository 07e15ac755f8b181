//! f64 lanes for the thermal kernel's sweeps: one AVX-512 register of eight where the
//! processor has AVX-512F (`Avx512`), else one AVX2 register of four (`Avx2`), both chosen at
//! run time, else four scalars (`Scalar`). All do exactly the same IEEE operations lane by lane
//! as the scalar code they stand for (no fused multiply-add; `max` with the x86 semantics
//! `a > b ? a : b`), so a sweep gives the same bits on any of them.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Lanes of `Scalar` and `Avx2`.
pub const LANES: usize = 4;
/// The widest lane type's width: the size of the arrays lanes are moved through.
pub const MAX_LANES: usize = 8;

/// The operations the sweeps use. Masks are per-lane comparison results.
pub trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    type Mask: Copy;
    /// Lanes per value (at most `MAX_LANES`).
    const N: usize;
    fn splat(v: f64) -> Self;
    /// The first `N` values of `s`.
    fn load(s: &[f64]) -> Self;
    /// Into the first `N` values of `s`.
    fn store(self, s: &mut [f64]);
    /// The lanes in the first `N` entries (the rest 0).
    fn to_array(self) -> [f64; MAX_LANES] {
        let mut a = [0.0; MAX_LANES];
        self.store(&mut a);
        a
    }
    /// From the first `N` entries.
    fn from_array(a: [f64; MAX_LANES]) -> Self {
        Self::load(&a)
    }
    fn abs(self) -> Self;
    /// self > o ? self : o, per lane.
    fn max(self, o: Self) -> Self;
    fn lt(self, o: Self) -> Self::Mask;
    fn le(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn ne(self, o: Self) -> Self::Mask;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn or(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn and_not(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn none() -> Self::Mask;
    fn any(m: Self::Mask) -> bool;
    /// m ? a : b, per lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// 2^k per lane for integral lanes k in [−1022, 1023] (exact): the bits of
    /// k + 2^52 + 1023 shifted left by 52, i.e. the biased exponent k + 1023 over a zero
    /// mantissa.
    fn pow2i(self) -> Self;
}

/// 2^52 + 1023: added to an integral k in [−1022, 1023], its low mantissa bits are k + 1023.
pub const POW2I_MAGIC: f64 = 4_503_599_627_371_519.0;

/// Four scalars.
#[derive(Clone, Copy, Debug)]
pub struct Scalar(pub [f64; LANES]);

macro_rules! scalar_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for Scalar {
            type Output = Scalar;
            #[inline(always)]
            fn $f(self, o: Scalar) -> Scalar {
                Scalar(std::array::from_fn(|l| self.0[l] $op o.0[l]))
            }
        }
    };
}
scalar_op!(Add, add, +);
scalar_op!(Sub, sub, -);
scalar_op!(Mul, mul, *);
scalar_op!(Div, div, /);

impl Neg for Scalar {
    type Output = Scalar;
    #[inline(always)]
    fn neg(self) -> Scalar {
        Scalar(self.0.map(|v| -v))
    }
}

impl Lanes for Scalar {
    type Mask = [bool; LANES];
    const N: usize = LANES;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Scalar([v; LANES])
    }
    #[inline(always)]
    fn load(s: &[f64]) -> Self {
        Scalar([s[0], s[1], s[2], s[3]])
    }
    #[inline(always)]
    fn store(self, s: &mut [f64]) {
        s[..LANES].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Scalar(self.0.map(f64::abs))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        Scalar(std::array::from_fn(|l| {
            if self.0[l] > o.0[l] {
                self.0[l]
            } else {
                o.0[l]
            }
        }))
    }
    #[inline(always)]
    fn lt(self, o: Self) -> Self::Mask {
        std::array::from_fn(|l| self.0[l] < o.0[l])
    }
    #[inline(always)]
    fn le(self, o: Self) -> Self::Mask {
        std::array::from_fn(|l| self.0[l] <= o.0[l])
    }
    #[inline(always)]
    fn ge(self, o: Self) -> Self::Mask {
        std::array::from_fn(|l| self.0[l] >= o.0[l])
    }
    #[inline(always)]
    fn ne(self, o: Self) -> Self::Mask {
        std::array::from_fn(|l| self.0[l] != o.0[l])
    }
    #[inline(always)]
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        std::array::from_fn(|l| a[l] && b[l])
    }
    #[inline(always)]
    fn or(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        std::array::from_fn(|l| a[l] || b[l])
    }
    #[inline(always)]
    fn and_not(a: Self::Mask, b: Self::Mask) -> Self::Mask {
        std::array::from_fn(|l| a[l] && !b[l])
    }
    #[inline(always)]
    fn none() -> Self::Mask {
        [false; LANES]
    }
    #[inline(always)]
    fn any(m: Self::Mask) -> bool {
        m.iter().any(|&b| b)
    }
    #[inline(always)]
    fn select(m: Self::Mask, a: Self, b: Self) -> Self {
        Scalar(std::array::from_fn(|l| if m[l] { a.0[l] } else { b.0[l] }))
    }
    #[inline(always)]
    fn pow2i(self) -> Self {
        Scalar(
            self.0
                .map(|k| f64::from_bits((k + POW2I_MAGIC).to_bits() << 52)),
        )
    }
}

#[cfg(target_arch = "x86_64")]
pub use avx2::Avx2;
#[cfg(target_arch = "x86_64")]
pub use avx512::Avx512;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Lanes, LANES, POW2I_MAGIC};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// One AVX2 register. Its operations are only ever inlined into functions compiled with
    /// `#[target_feature(enable = "avx2")]`, which run only where the processor reports AVX2.
    #[derive(Clone, Copy, Debug)]
    pub struct Avx2(__m256d);

    macro_rules! avx_op {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for Avx2 {
                type Output = Avx2;
                #[inline(always)]
                fn $f(self, o: Avx2) -> Avx2 {
                    // SAFETY: see the type's docs (AVX2 present where this runs).
                    Avx2(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    avx_op!(Add, add, _mm256_add_pd);
    avx_op!(Sub, sub, _mm256_sub_pd);
    avx_op!(Mul, mul, _mm256_mul_pd);
    avx_op!(Div, div, _mm256_div_pd);

    impl Neg for Avx2 {
        type Output = Avx2;
        #[inline(always)]
        fn neg(self) -> Avx2 {
            // SAFETY: see the type's docs.
            Avx2(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    impl Lanes for Avx2 {
        type Mask = __m256d;
        const N: usize = LANES;
        #[inline(always)]
        fn splat(v: f64) -> Self {
            // SAFETY: see the type's docs.
            Avx2(unsafe { _mm256_set1_pd(v) })
        }
        #[inline(always)]
        fn load(s: &[f64]) -> Self {
            assert!(s.len() >= LANES);
            // SAFETY: four f64 readable at s (checked above); AVX2 as the type's docs.
            Avx2(unsafe { _mm256_loadu_pd(s.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, s: &mut [f64]) {
            assert!(s.len() >= LANES);
            // SAFETY: four f64 writable at s (checked above); AVX2 as the type's docs.
            unsafe { _mm256_storeu_pd(s.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn abs(self) -> Self {
            // SAFETY: see the type's docs.
            Avx2(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // vmaxpd(a, b) = a > b ? a : b
            // SAFETY: see the type's docs.
            Avx2(unsafe { _mm256_max_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn lt(self, o: Self) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn le(self, o: Self) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_cmp_pd::<_CMP_LE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn ge(self, o: Self) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_cmp_pd::<_CMP_GE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn ne(self, o: Self) -> Self::Mask {
            // unordered or unequal, as Rust's `!=`
            // SAFETY: see the type's docs.
            unsafe { _mm256_cmp_pd::<_CMP_NEQ_UQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_and_pd(a, b) }
        }
        #[inline(always)]
        fn or(a: Self::Mask, b: Self::Mask) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_or_pd(a, b) }
        }
        #[inline(always)]
        fn and_not(a: Self::Mask, b: Self::Mask) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_andnot_pd(b, a) }
        }
        #[inline(always)]
        fn none() -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm256_setzero_pd() }
        }
        #[inline(always)]
        fn any(m: Self::Mask) -> bool {
            // SAFETY: see the type's docs.
            unsafe { _mm256_movemask_pd(m) != 0 }
        }
        #[inline(always)]
        fn select(m: Self::Mask, a: Self, b: Self) -> Self {
            // SAFETY: see the type's docs.
            Avx2(unsafe { _mm256_blendv_pd(b.0, a.0, m) })
        }
        #[inline(always)]
        fn pow2i(self) -> Self {
            // SAFETY: see the type's docs.
            Avx2(unsafe {
                let v = _mm256_add_pd(self.0, _mm256_set1_pd(POW2I_MAGIC));
                _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_castpd_si256(v)))
            })
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Lanes, POW2I_MAGIC};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// One AVX-512 register of eight lanes. Its operations are only ever inlined into
    /// functions compiled with `#[target_feature(enable = "avx512f")]`, which run only where
    /// the processor reports AVX-512F. Only AVX-512F instructions are used (sign flips by
    /// integer xor/and-not, not AVX-512DQ's floating-point ones).
    #[derive(Clone, Copy, Debug)]
    pub struct Avx512(__m512d);

    const LANES: usize = 8;

    macro_rules! avx512_op {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for Avx512 {
                type Output = Avx512;
                #[inline(always)]
                fn $f(self, o: Avx512) -> Avx512 {
                    // SAFETY: see the type's docs (AVX-512F present where this runs).
                    Avx512(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    avx512_op!(Add, add, _mm512_add_pd);
    avx512_op!(Sub, sub, _mm512_sub_pd);
    avx512_op!(Mul, mul, _mm512_mul_pd);
    avx512_op!(Div, div, _mm512_div_pd);

    impl Neg for Avx512 {
        type Output = Avx512;
        #[inline(always)]
        fn neg(self) -> Avx512 {
            // flips the sign bit only, as Rust's unary minus
            // SAFETY: see the type's docs.
            Avx512(unsafe {
                _mm512_castsi512_pd(_mm512_xor_si512(
                    _mm512_castpd_si512(self.0),
                    _mm512_set1_epi64(i64::MIN),
                ))
            })
        }
    }

    impl Lanes for Avx512 {
        type Mask = __mmask8;
        const N: usize = LANES;
        #[inline(always)]
        fn splat(v: f64) -> Self {
            // SAFETY: see the type's docs.
            Avx512(unsafe { _mm512_set1_pd(v) })
        }
        #[inline(always)]
        fn load(s: &[f64]) -> Self {
            assert!(s.len() >= LANES);
            // SAFETY: eight f64 readable at s (checked above); AVX-512F as the type's docs.
            Avx512(unsafe { _mm512_loadu_pd(s.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, s: &mut [f64]) {
            assert!(s.len() >= LANES);
            // SAFETY: eight f64 writable at s (checked above); AVX-512F as the type's docs.
            unsafe { _mm512_storeu_pd(s.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn abs(self) -> Self {
            // clears the sign bit only, as f64::abs
            // SAFETY: see the type's docs.
            Avx512(unsafe { _mm512_abs_pd(self.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // vmaxpd(a, b) = a > b ? a : b, as the AVX2 form
            // SAFETY: see the type's docs.
            Avx512(unsafe { _mm512_max_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn lt(self, o: Self) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn le(self, o: Self) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm512_cmp_pd_mask::<_CMP_LE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn ge(self, o: Self) -> Self::Mask {
            // SAFETY: see the type's docs.
            unsafe { _mm512_cmp_pd_mask::<_CMP_GE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn ne(self, o: Self) -> Self::Mask {
            // unordered or unequal, as Rust's `!=`
            // SAFETY: see the type's docs.
            unsafe { _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask {
            a & b
        }
        #[inline(always)]
        fn or(a: Self::Mask, b: Self::Mask) -> Self::Mask {
            a | b
        }
        #[inline(always)]
        fn and_not(a: Self::Mask, b: Self::Mask) -> Self::Mask {
            a & !b
        }
        #[inline(always)]
        fn none() -> Self::Mask {
            0
        }
        #[inline(always)]
        fn any(m: Self::Mask) -> bool {
            m != 0
        }
        #[inline(always)]
        fn select(m: Self::Mask, a: Self, b: Self) -> Self {
            // lanes whose bit is set from the second operand
            // SAFETY: see the type's docs.
            Avx512(unsafe { _mm512_mask_blend_pd(m, b.0, a.0) })
        }
        #[inline(always)]
        fn pow2i(self) -> Self {
            // SAFETY: see the type's docs.
            Avx512(unsafe {
                let v = _mm512_add_pd(self.0, _mm512_set1_pd(POW2I_MAGIC));
                _mm512_castsi512_pd(_mm512_slli_epi64::<52>(_mm512_castpd_si512(v)))
            })
        }
    }
}
