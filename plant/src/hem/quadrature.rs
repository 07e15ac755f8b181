//! Composite Gauss–Legendre quadrature for (2.10).
//!
//! ```
//! use plant::hem::quadrature::composite_gauss_legendre;
//! let (x, w) = composite_gauss_legendre(0.0, 2.0, 4, 2);
//! assert_eq!(x.len(), 8);
//! // two-point Gauss is exact for cubics: ∫0^2 x³ dx = 4
//! let s: f64 = x.iter().zip(&w).map(|(x, w)| w * x * x * x).sum();
//! assert!((s - 4.0).abs() < 1e-13);
//! ```

/// Nodes and weights of the `n`-point Gauss–Legendre rule on [−1, 1], nodes ascending.
///
/// Newton's method on the three-term recurrence of the Legendre polynomials, started from the
/// Chebyshev-like estimate cos(π(i − 1/4)/(n + 1/2)); converges to rounding for n ≤ 100.
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    assert!(n >= 1, "a Gauss rule needs at least one point");
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    let nf = n as f64;
    for i in 0..n.div_ceil(2) {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre(n, z);
            dp = d;
            let dz = p / d;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        let (_, d) = legendre(n, z);
        if d != 0.0 {
            dp = d;
        }
        let wi = 2.0 / ((1.0 - z * z) * dp * dp);
        // Descending z from the loop: mirror into an ascending array.
        x[i] = -z;
        x[n - 1 - i] = z;
        w[i] = wi;
        w[n - 1 - i] = wi;
    }
    if n % 2 == 1 {
        x[n / 2] = 0.0;
    }
    (x, w)
}

/// P_n(z) and P_n'(z).
fn legendre(n: usize, z: f64) -> (f64, f64) {
    let mut p0 = 1.0;
    let mut p1 = z;
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * z * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    let d = n as f64 * (z * p1 - p0) / (z * z - 1.0);
    (p1, d)
}

/// Composite rule: `intervals` equal intervals on [a, b], `points` Gauss points in each.
/// Nodes ascending. For a symmetric range (a = −b) the nodes are exactly antisymmetric.
pub fn composite_gauss_legendre(
    a: f64,
    b: f64,
    intervals: usize,
    points: usize,
) -> (Vec<f64>, Vec<f64>) {
    let (gx, gw) = gauss_legendre(points);
    let h = (b - a) / intervals as f64;
    let mut x = Vec::with_capacity(intervals * points);
    let mut w = Vec::with_capacity(intervals * points);
    for k in 0..intervals {
        let lo = a + h * k as f64;
        let mid = lo + 0.5 * h;
        for (gxi, gwi) in gx.iter().zip(&gw) {
            x.push(mid + 0.5 * h * gxi);
            w.push(0.5 * h * gwi);
        }
    }
    (x, w)
}

/// The symmetric interaction rule on [−m, m]: nodes mirrored exactly so that ν_I's symmetry
/// (§2.1.2, property 3) survives rounding and the major loop stays odd-symmetric.
pub fn symmetric_composite(m: f64, intervals: usize, points: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut x, mut w) = composite_gauss_legendre(-m, m, intervals, points);
    let n = x.len();
    for i in 0..n / 2 {
        let j = n - 1 - i;
        x[j] = -x[i];
        w[j] = w[i];
    }
    if n % 2 == 1 {
        x[n / 2] = 0.0;
    }
    (x, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_integrate_polynomials_exactly() {
        for n in 1..=16 {
            let (x, w) = gauss_legendre(n);
            for deg in 0..(2 * n) {
                let s: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(deg as i32)).sum();
                let exact = if deg % 2 == 1 {
                    0.0
                } else {
                    2.0 / (deg as f64 + 1.0)
                };
                assert!((s - exact).abs() < 1e-13, "n={n} deg={deg} {s} vs {exact}");
            }
            assert!(x.windows(2).all(|p| p[0] < p[1]));
        }
    }

    #[test]
    fn symmetric_rule_is_mirrored() {
        let (x, w) = symmetric_composite(3.0, 5, 3);
        let n = x.len();
        for i in 0..n {
            assert_eq!(x[i], -x[n - 1 - i]);
            assert_eq!(w[i], w[n - 1 - i]);
        }
        assert!((w.iter().sum::<f64>() - 6.0).abs() < 1e-13);
    }
}
