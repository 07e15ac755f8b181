//! Error functions for the closed-form integrals of the boundary and thermal kernels.
//!
//! W. J. Cody's rational Chebyshev approximations (Math. Comp. 23 (1969) 631–637; the
//! coefficients of netlib SPECFUN `CALERF`), accurate to about 1e-16 relative, on three
//! ranges: |x| ≤ 0.46875, ≤ 4, > 4. `erfcx` needs no exponential for x > 0.46875, which keeps
//! the thermal kernel cheap where a well has vanished.
//!
//! ```
//! use plant::hem::special::{erf, erfcx};
//! assert!((erf(1.0) - 0.842_700_792_949_714_9).abs() < 1e-15);
//! assert!((erfcx(10.0) - 0.056_140_992_743_822_59).abs() < 1e-16);
//! ```

// The coefficients are kept digit for digit as Cody published them (18 significant digits).
#![allow(clippy::excessive_precision)]

use super::lanes::Lanes;

const A: [f64; 5] = [
    3.161_123_743_870_565_6,
    1.138_641_541_510_501_6e2,
    3.774_852_376_853_020_2e2,
    3.209_377_589_138_469_5e3,
    1.857_777_061_846_031_5e-1,
];
const B: [f64; 4] = [
    2.360_129_095_234_412_1e1,
    2.440_246_379_344_441_7e2,
    1.282_616_526_077_372_3e3,
    2.844_236_833_439_170_6e3,
];
const C: [f64; 9] = [
    5.641_884_969_886_700_9e-1,
    8.883_149_794_388_376,
    6.611_919_063_714_163e1,
    2.986_351_381_974_001_3e2,
    8.819_522_212_417_691e2,
    1.712_047_612_634_070_6e3,
    2.051_078_377_826_071_5e3,
    1.230_339_354_797_997_2e3,
    2.153_115_354_744_038_5e-8,
];
const D: [f64; 8] = [
    1.574_492_611_070_983_5e1,
    1.176_939_508_913_125e2,
    5.371_811_018_620_098_6e2,
    1.621_389_574_566_690_2e3,
    3.290_799_235_733_459_6e3,
    4.362_619_090_143_247e3,
    3.439_367_674_143_721_6e3,
    1.230_339_354_803_749_4e3,
];
const P: [f64; 6] = [
    3.053_266_349_612_323_4e-1,
    3.603_448_999_498_044_4e-1,
    1.257_817_261_112_292_5e-1,
    1.608_378_514_874_227_7e-2,
    6.587_491_615_298_378e-4,
    1.631_538_713_730_209_8e-2,
];
const Q: [f64; 5] = [
    2.568_520_192_289_822_4,
    1.872_952_849_923_460_4,
    5.279_051_029_514_284e-1,
    6.051_834_131_244_132e-2,
    2.335_204_976_268_691_8e-3,
];
/// 1/√π.
const FRAC_1_SQRT_PI: f64 = 0.564_189_583_547_756_3;
const THRESH: f64 = 0.46875;

/// erf on |x| ≤ 0.46875 (odd rational in x).
#[inline]
fn erf_small(x: f64) -> f64 {
    let (num, den) = erf_small_parts(x);
    num / den
}

/// (x·N, D) of erf_small = xN/D, so callers can fold the division into their own.
#[inline(always)]
fn erf_small_parts(x: f64) -> (f64, f64) {
    let z = x * x;
    let mut num = A[4] * z;
    let mut den = z;
    for i in 0..3 {
        num = (num + A[i]) * z;
        den = (den + B[i]) * z;
    }
    (x * (num + A[3]), den + B[3])
}

/// erfcx(y) = e^{y²} erfc(y) for 0.46875 < y ≤ 4.
#[inline]
fn erfcx_mid(y: f64) -> f64 {
    let (num, den) = erfcx_mid_parts(y);
    num / den
}

/// (N, D) of erfcx_mid = N/D.
#[inline(always)]
fn erfcx_mid_parts(y: f64) -> (f64, f64) {
    let mut num = C[8] * y;
    let mut den = y;
    for i in 0..7 {
        num = (num + C[i]) * y;
        den = (den + D[i]) * y;
    }
    (num + C[7], den + D[7])
}

/// erfcx(y) for y > 4 (asymptotic rational in 1/y²).
#[inline]
fn erfcx_large(y: f64) -> f64 {
    if y >= 6.71e7 {
        return FRAC_1_SQRT_PI / y;
    }
    let z = 1.0 / (y * y);
    let mut num = P[5] * z;
    let mut den = z;
    for i in 0..4 {
        num = (num + P[i]) * z;
        den = (den + Q[i]) * z;
    }
    let r = z * (num + P[4]) / (den + Q[4]);
    (FRAC_1_SQRT_PI - r) / y
}

/// e^{−y²}. A single exponential: the rounding of y² (≤ 16·ε relative for y ≤ 4, where the
/// result is used) costs at most 2e-15 relative, well inside the kernels' tolerances, and
/// halves the cost of Cody's split e^{−a²}·e^{−(y−a)(y+a)}.
#[inline]
fn exp_neg_sq(y: f64) -> f64 {
    (-y * y).exp()
}

/// e^{+y²}, split as Cody does: here the relative error of y² would be amplified by y² ≤ 709.
#[inline]
fn exp_sq(y: f64) -> f64 {
    let a = (y * 16.0).trunc() / 16.0;
    let del = (y - a) * (y + a);
    (a * a).exp() * del.exp()
}

/// The scaled complementary error function e^{x²}·erfc(x).
pub fn erfcx(x: f64) -> f64 {
    let y = x.abs();
    if y <= THRESH {
        return (x * x).exp() * (1.0 - erf_small(x));
    }
    let r = if y <= 4.0 {
        erfcx_mid(y)
    } else {
        erfcx_large(y)
    };
    if x >= 0.0 {
        r
    } else if x < -26.628 {
        f64::INFINITY
    } else {
        let e = exp_sq(y);
        (e + e) - r
    }
}

/// The complementary error function.
pub fn erfc(x: f64) -> f64 {
    let y = x.abs();
    if y <= THRESH {
        return 1.0 - erf_small(x);
    }
    let r = if y >= 26.543 {
        0.0
    } else if y <= 4.0 {
        exp_neg_sq(y) * erfcx_mid(y)
    } else {
        exp_neg_sq(y) * erfcx_large(y)
    };
    if x < 0.0 {
        2.0 - r
    } else {
        r
    }
}

/// The error function.
pub fn erf(x: f64) -> f64 {
    erf_and_gauss(x).0
}

/// (erf(x), e^{−x²}): the boundary kernel needs both, and for |x| > 0.46875 Cody's erfc
/// already computes the exponential.
#[inline]
pub fn erf_and_gauss(x: f64) -> (f64, f64) {
    let y = x.abs();
    if y <= THRESH {
        return (erf_small(x), (-x * x).exp());
    }
    if y >= 6.0 {
        // erfc(6) = 2.2e-17 < ulp(1)/2: erf is ±1 to rounding.
        let g = if y >= 27.3 { 0.0 } else { exp_neg_sq(y) };
        return (if x < 0.0 { -1.0 } else { 1.0 }, g);
    }
    let g = exp_neg_sq(y);
    let c = if y <= 4.0 {
        g * erfcx_mid(y)
    } else {
        g * erfcx_large(y)
    };
    let e = (0.5 - c) + 0.5;
    (if x < 0.0 { -e } else { e }, g)
}

/// √(2/π).
const SQRT_2_OVER_PI: f64 = 0.797_884_560_802_865_4;
/// 1/√(2π).
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// Below this z the inverse Mills ratio is flushed to zero: g(−12.5) ≈ 4e-35, so a likelihood
/// g/τ stepped over dt contributes less than 4e-35·dt/τ to a dipole fraction, below rounding
/// for any dt/τ < 1e12, and β·g is far below the rounding of P.
pub const MILLS_FLUSH: f64 = -12.5;

/// The inverse Mills ratio g(z) = φ(z)/Q(z) (standard normal density over its upper tail):
/// the closed form of the truncated-Gaussian integrals of (2.6) and (2.8) (NOTES erratum 13).
/// g is increasing, g(z) → z for large z, g' = g(g − z) ∈ (0, 1).
///
/// The same closed form as √(2/π)/erfcx(z/√2) with Cody's rationals, rearranged so that each
/// range costs one division and at most one exponential (the thermal kernel evaluates two per
/// cell per Newton iterate): with x = z/√2, y = |x| and Cody's rational N/D of the range,
/// - y ≤ 0.46875: erfcx = e^{x²}(1 − xN/D), so g = √(2/π)·e^{−x²}·D/(D − xN);
/// - x > 0.46875: erfcx = N/D, so g = √(2/π)·D/N (y > 4: the asymptotic rational);
/// - x < −0.46875: erfcx = 2e^{y²} − R, so g = √(2/π)·e^{−y²}/(2 − e^{−y²}R). Here e^{−y²}
///   replaces Cody's split e^{+y²}: g is φ(z) times a factor in [1, 2], and the rounding of y²
///   (y ≤ 5.9 on this branch) costs at most 4e-15 of g, where g ≤ φ(0.66) and β·g is far
///   below 1e-12·P_sat.
///
/// Agrees with √(2/π)/erfcx(z/√2) to a few ulp (tested to 1e-14 relative).
#[inline]
pub fn inverse_mills(z: f64) -> f64 {
    if z < MILLS_FLUSH {
        return 0.0;
    }
    let x = z * std::f64::consts::FRAC_1_SQRT_2;
    if z < -8.3 {
        // Q(z) = 1 − Q(|z|) rounds to 1 here (Q(8.3) = 5e-17).
        return FRAC_1_SQRT_2PI * exp_neg_sq(x);
    }
    let y = x.abs();
    if y <= THRESH {
        let (num, den) = erf_small_parts(x);
        return SQRT_2_OVER_PI * exp_neg_sq(x) * den / (den - num);
    }
    if x > 0.0 {
        if y <= 4.0 {
            let (num, den) = erfcx_mid_parts(y);
            SQRT_2_OVER_PI * den / num
        } else {
            SQRT_2_OVER_PI / erfcx_large(y)
        }
    } else {
        let e = exp_neg_sq(y);
        if y <= 4.0 {
            let (num, den) = erfcx_mid_parts(y);
            SQRT_2_OVER_PI * e * den / (2.0 * den - e * num)
        } else {
            SQRT_2_OVER_PI * e / (2.0 - e * erfcx_large(y))
        }
    }
}

/// Lower end of `exp_nonpos`'s argument: e^t stays a normal number above it.
const EXP_MIN_ARG: f64 = -708.0;
/// ln 2 split as fdlibm does: `LN2_HI` has 32 significant bits, so k·LN2_HI is exact for
/// |k| < 2^21 and t − k·LN2_HI is exact near t.
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
/// 1.5·2^52: (u + SHIFT) − SHIFT rounds u to the nearest integer (|u| < 2^51).
const ROUND_SHIFT: f64 = 6_755_399_441_055_744.0;
/// 1/n! for n = 0..=13: the Taylor polynomial of e^r on |r| ≤ ln2/2, whose remainder
/// (ln2/2)^14/14! < 5e-18 is far below the rounding of its Horner evaluation.
const EXP_TAYLOR: [f64; 14] = [
    1.0,
    1.0,
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// e^t for t ≤ 0 (t below −708 is taken as −708), in every lane by the same IEEE operations:
/// t = k·ln2 + r with k = round(t/ln2), |r| ≤ ln2/2, e^t = 2^k·e^r with e^r by its degree-13
/// Taylor polynomial. No library call and no fused multiply-add, so scalars and any vector
/// width give the same bits; within an ulp or two of the library's e^t (tested to 4 ulp).
/// The Newton inverse's lane sweeps evaluate it for every live well at every exact iterate,
/// where a library call per lane cost about a third of the sweep.
#[inline(always)]
pub fn exp_nonpos_lanes<V: Lanes>(t: V) -> V {
    let t = t.max(V::splat(EXP_MIN_ARG));
    let shift = V::splat(ROUND_SHIFT);
    let k = (t * V::splat(std::f64::consts::LOG2_E) + shift) - shift;
    let r = (t - k * V::splat(LN2_HI)) - k * V::splat(LN2_LO);
    let mut p = V::splat(EXP_TAYLOR[13]);
    for c in EXP_TAYLOR[..13].iter().rev() {
        p = p * r + V::splat(*c);
    }
    p * k.pow2i()
}

/// `exp_nonpos_lanes` for one value (the same operations, so the same bits).
#[cfg(test)]
fn exp_nonpos(t: f64) -> f64 {
    let t = if t > EXP_MIN_ARG { t } else { EXP_MIN_ARG };
    let k = (t * std::f64::consts::LOG2_E + ROUND_SHIFT) - ROUND_SHIFT;
    let r = (t - k * LN2_HI) - k * LN2_LO;
    let mut p = EXP_TAYLOR[13];
    for c in EXP_TAYLOR[..13].iter().rev() {
        p = p * r + *c;
    }
    p * f64::from_bits((k + super::lanes::POW2I_MAGIC).to_bits() << 52)
}

/// `erf_small_parts` in every lane (the same operations).
#[inline(always)]
fn erf_small_parts_lanes<V: Lanes>(x: V) -> (V, V) {
    let z = x * x;
    let mut num = V::splat(A[4]) * z;
    let mut den = z;
    for i in 0..3 {
        num = (num + V::splat(A[i])) * z;
        den = (den + V::splat(B[i])) * z;
    }
    (x * (num + V::splat(A[3])), den + V::splat(B[3]))
}

/// `erfcx_mid_parts` in every lane.
#[inline(always)]
fn erfcx_mid_parts_lanes<V: Lanes>(y: V) -> (V, V) {
    let mut num = V::splat(C[8]) * y;
    let mut den = y;
    for i in 0..7 {
        num = (num + V::splat(C[i])) * y;
        den = (den + V::splat(D[i])) * y;
    }
    (num + V::splat(C[7]), den + V::splat(D[7]))
}

/// `erfcx_large` in every lane: both of its forms, then the one that applies.
#[inline(always)]
fn erfcx_large_lanes<V: Lanes>(y: V) -> V {
    let z = V::splat(1.0) / (y * y);
    let mut num = V::splat(P[5]) * z;
    let mut den = z;
    for i in 0..4 {
        num = (num + V::splat(P[i])) * z;
        den = (den + V::splat(Q[i])) * z;
    }
    let r = z * (num + V::splat(P[4])) / (den + V::splat(Q[4]));
    let near = (V::splat(FRAC_1_SQRT_PI) - r) / y;
    let far = V::splat(FRAC_1_SQRT_PI) / y;
    V::select(y.ge(V::splat(6.71e7)), far, near)
}

/// `inverse_mills` in every lane: the same closed forms in the same operation order, each
/// range's rational evaluated for the group only when one of its lanes is in it (neighbouring
/// cells have neighbouring z, so most groups use one or two ranges). The exponential is
/// `exp_nonpos_lanes` instead of the library's, so g agrees with `inverse_mills` to a few ulp
/// (tested to 1e-15 relative), and gives the same bits in any lane width.
#[inline(always)]
pub fn inverse_mills_lanes<V: Lanes>(z: V) -> V {
    let x = z * V::splat(std::f64::consts::FRAC_1_SQRT_2);
    let y = x.abs();
    let in_small = y.le(V::splat(THRESH));
    let in_mid = y.le(V::splat(4.0));
    let neg = x.le(V::splat(0.0));
    let one = V::splat(1.0);
    // e^{−x²} enters only the small range and x < 0 (a group of vanished wells needs none)
    let e = if V::any(V::or(in_small, neg)) {
        exp_nonpos_lanes(-x * x)
    } else {
        one
    };
    let (sn, sd) = if V::any(in_small) {
        erf_small_parts_lanes(x)
    } else {
        (one, one)
    };
    let (mn, md) = if V::any(V::and_not(in_mid, in_small)) {
        erfcx_mid_parts_lanes(y)
    } else {
        (one, one)
    };
    let r = if V::any(V::and_not(y.ge(V::splat(0.0)), in_mid)) {
        erfcx_large_lanes(y)
    } else {
        one
    };
    let two = V::splat(2.0);
    // √(2/π)·e^{−x²} where the range's form has the Gaussian factor, else √(2/π)
    let c = V::select(
        V::or(in_small, neg),
        V::splat(SQRT_2_OVER_PI) * e,
        V::splat(SQRT_2_OVER_PI),
    );
    let top = V::select(in_small, c * sd, V::select(in_mid, c * md, c));
    let bot_mid = V::select(neg, two * md - e * mn, mn);
    let bot_large = V::select(neg, two - e * r, r);
    let bot = V::select(in_small, sd - sn, V::select(in_mid, bot_mid, bot_large));
    let g = top / bot;
    let deep = V::splat(FRAC_1_SQRT_2PI) * e;
    let g = V::select(z.lt(V::splat(-8.3)), deep, g);
    V::select(z.lt(V::splat(MILLS_FLUSH)), V::splat(0.0), g)
}

/// Today's form √(2/π)/erfcx(z/√2), kept as the reference the rearranged form is tested
/// against.
#[cfg(test)]
pub(crate) fn inverse_mills_erfcx(z: f64) -> f64 {
    if z < MILLS_FLUSH {
        0.0
    } else if z < -8.3 {
        FRAC_1_SQRT_2PI * exp_neg_sq(z * std::f64::consts::FRAC_1_SQRT_2)
    } else {
        SQRT_2_OVER_PI / erfcx(z * std::f64::consts::FRAC_1_SQRT_2)
    }
}

#[cfg(test)]
mod tests {
    use super::super::lanes::{Lanes, Scalar, LANES};
    use super::*;

    // Reference values from the series/continued fraction evaluated in high precision.
    #[test]
    fn matches_reference_values() {
        let cases = [
            (0.1, 0.112_462_916_018_284_9),
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (3.5, 0.999_999_256_901_627_7),
        ];
        for (x, e) in cases {
            assert!((erf(x) - e).abs() < 2e-16, "erf({x})");
            assert!((erf(-x) + e).abs() < 2e-16);
        }
        assert!((erfc(3.0) - 2.209_049_699_858_544e-5).abs() < 1e-20);
        assert!((erfc(5.0) - 1.537_459_794_428_035e-12).abs() < 1e-26);
        assert!((erfcx(1.0) - 0.427_583_576_155_807).abs() < 1e-15);
        assert!((erfcx(-1.0) - 5.008_980_080_762_283).abs() < 1e-14);
        assert!((erfcx(100.0) - 0.005_641_613_782_989_433).abs() < 1e-17);
    }

    #[test]
    fn mills_ratio_is_monotone_with_the_right_limits() {
        let mut prev = 0.0;
        let mut z = -12.4;
        while z < 50.0 {
            let g = inverse_mills(z);
            assert!(g >= prev, "g not monotone at {z}");
            assert!(g >= z.max(0.0));
            prev = g;
            z += 0.01;
        }
        assert!((inverse_mills(0.0) - SQRT_2_OVER_PI).abs() < 1e-15);
        assert!((inverse_mills(40.0) - 40.0) < 1.0 / 40.0);
        // continuity across the branch points
        for zb in [-8.3, MILLS_FLUSH + 1e-12] {
            let a = inverse_mills(zb - 1e-9);
            let b = inverse_mills(zb + 1e-9);
            // g' = g(g − z): over 2e-9 the relative change is about 2e-9·|z|.
            assert!((a - b).abs() <= 3e-8 * b + 1e-34, "{zb}: {a} {b}");
        }
    }

    #[test]
    fn erf_gauss_pair_is_consistent() {
        for k in -700..700 {
            let x = k as f64 * 0.01;
            let (e, g) = erf_and_gauss(x);
            assert!((g - (-x * x).exp()).abs() <= 1e-15 * g.max(1e-300) * (1.0 + x * x));
            assert!((e - erf(x)).abs() == 0.0);
            assert!((1.0 - e - erfc(x)).abs() < 4e-16);
        }
    }

    #[test]
    fn rearranged_mills_ratio_matches_the_erfcx_form() {
        let mut worst: f64 = 0.0;
        let mut z = MILLS_FLUSH - 0.5;
        while z < 60.0 {
            let (a, b) = (inverse_mills(z), inverse_mills_erfcx(z));
            let rel = if b == 0.0 { a.abs() } else { (a - b).abs() / b };
            worst = worst.max(rel);
            z += 1.0 / 1024.0 + 1e-7;
        }
        for zb in [
            -8.3,
            -0.662_912_607_362_388_5,
            0.662_912_607_362_388_5,
            5.656_854_249_492_381,
        ] {
            for dz in [-1e-12, 0.0, 1e-12] {
                let (a, b) = (inverse_mills(zb + dz), inverse_mills_erfcx(zb + dz));
                worst = worst.max((a - b).abs() / b);
            }
        }
        println!("max relative difference {worst:.3e}");
        assert!(worst <= 1e-14, "{worst:e}");
    }

    /// The kernel's exponential is within 4 ulp of the library's on its whole domain, and
    /// clamps below it.
    #[test]
    fn nonpositive_exp_is_within_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut t = 0.0;
        while t > -708.0 {
            let (a, b) = (exp_nonpos(t), t.exp());
            worst = worst.max((a - b).abs() / b);
            let g = exp_nonpos_lanes(Scalar([t, t * 0.5, t * 0.1, -t * t * 1e-3])).0;
            assert_eq!(g[0].to_bits(), a.to_bits());
            t -= 1.0 / 512.0 + 1e-9;
        }
        for t in [
            -0.0,
            -1e-300,
            -f64::EPSILON,
            -0.346_573_590_279_972_6,
            -78.125,
        ] {
            let (a, b) = (exp_nonpos(t), t.exp());
            worst = worst.max((a - b).abs() / b);
        }
        println!("max relative difference {worst:.3e}");
        assert!(worst <= 4.0 * f64::EPSILON, "{worst:e}");
        assert_eq!(exp_nonpos(-1e6), exp_nonpos(-708.0));
        assert!(exp_nonpos(-708.0) > f64::MIN_POSITIVE);
    }

    /// The lanes' g is within 1e-15 relative of the scalar `inverse_mills` (their exponentials
    /// differ by an ulp or two), and the same bits in AVX2 and AVX-512 registers as in scalar
    /// lanes.
    #[test]
    fn lane_mills_ratio_matches_the_scalar_one() {
        use super::super::lanes::MAX_LANES;
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn in_avx2(z: [f64; MAX_LANES]) -> [f64; MAX_LANES] {
            inverse_mills_lanes(super::super::lanes::Avx2::from_array(z)).to_array()
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        unsafe fn in_avx512(z: [f64; MAX_LANES]) -> [f64; MAX_LANES] {
            inverse_mills_lanes(super::super::lanes::Avx512::from_array(z)).to_array()
        }
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        #[cfg(target_arch = "x86_64")]
        let avx512 = std::arch::is_x86_feature_detected!("avx512f");
        let mut worst: f64 = 0.0;
        let mut check = |z: [f64; LANES]| {
            let g = inverse_mills_lanes(Scalar(z)).0;
            for l in 0..LANES {
                let s = inverse_mills(z[l]);
                let rel = if g[l] == s {
                    0.0
                } else if s == 0.0 {
                    g[l].abs()
                } else {
                    (g[l] - s).abs() / s
                };
                assert!(rel <= 1e-15, "{z:?}: {rel:e}");
                worst = worst.max(rel);
            }
            #[cfg(target_arch = "x86_64")]
            {
                let mut wide = [0.0; MAX_LANES];
                wide[..LANES].copy_from_slice(&z);
                // the upper four lanes: the same values reversed and negated
                for l in 0..LANES {
                    wide[LANES + l] = -z[LANES - 1 - l];
                }
                if avx2 {
                    // SAFETY: AVX2 is present (checked above).
                    let v = unsafe { in_avx2(wide) };
                    assert!(
                        v[..LANES]
                            .iter()
                            .zip(&g)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{z:?}"
                    );
                }
                if avx512 {
                    // SAFETY: AVX-512F is present (checked above).
                    let v = unsafe { in_avx512(wide) };
                    let mut upper = [0.0; LANES];
                    upper.copy_from_slice(&wide[LANES..]);
                    let gu = inverse_mills_lanes(Scalar(upper)).0;
                    let scalar_lanes = g.iter().chain(&gu);
                    assert!(
                        v.iter()
                            .zip(scalar_lanes)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{wide:?}"
                    );
                }
            }
        };
        // lanes in one range, and lanes spread over all of them
        let mut z = MILLS_FLUSH - 0.5;
        while z < 60.0 {
            check([z, z + 1e-3, z + 2e-3, z + 3e-3]);
            check([z, -z, 0.3 * z, z * z - 3.0]);
            z += 1.0 / 1024.0 + 1e-7;
        }
        check([1e8, -1e8, 7e7, f64::MAX]);
        for zb in [
            MILLS_FLUSH,
            -8.3,
            -0.662_912_607_362_388_5,
            0.662_912_607_362_388_5,
            5.656_854_249_492_381,
        ] {
            check([zb - 1e-12, zb, zb + 1e-12, 0.0]);
        }
        println!("max relative difference to the scalar g {worst:.3e}");
    }
}
