//! NNLS against an exhaustive reference: for a small n the solution is the least-squares
//! solution on the passive set S that is feasible (x_S > 0) and satisfies the KKT condition
//! Aᵀ(b − Ax) ≤ 0 off S; enumerate every S.

use fit::nnls::{nnls, solve_subset};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};

fn reference(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let n = a.ncols();
    let mut best: Option<(f64, DVector<f64>)> = None;
    for mask in 0u32..(1 << n) {
        let idx: Vec<usize> = (0..n).filter(|k| mask & (1 << k) != 0).collect();
        let mut x = DVector::zeros(n);
        if !idx.is_empty() {
            let z = solve_subset(a, b, &idx);
            if z.iter().any(|&v| v < 0.0) {
                continue;
            }
            for (&k, &v) in idx.iter().zip(z.iter()) {
                x[k] = v;
            }
        }
        let cost = (b - a * &x).norm_squared();
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, x));
        }
    }
    best.unwrap().1
}

#[test]
fn matches_the_exhaustive_reference() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for case in 0..200 {
        let (m, n) = (rng.random_range(3..12), rng.random_range(1..7));
        let a = DMatrix::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0));
        let b = DVector::from_fn(m, |_, _| rng.random_range(-1.0..1.0));
        let got = nnls(&a, &b, None);
        let want = reference(&a, &b);
        let cost_got = (&b - &a * &got.x).norm_squared();
        let cost_want = (&b - &a * &want).norm_squared();
        assert!(got.x.iter().all(|&v| v >= 0.0), "case {case}: {}", got.x);
        assert!(
            cost_got <= cost_want * (1.0 + 1e-12) + 1e-15,
            "case {case}: cost {cost_got} > reference {cost_want}"
        );
        if m >= n {
            // Full column rank: the minimizer is unique.
            assert!(
                (&got.x - &want).amax() < 1e-9,
                "case {case}: {} vs {}",
                got.x,
                want
            );
        }
        // KKT: the dual is ≤ 0 where x = 0 and ≈ 0 where x > 0.
        let w = a.tr_mul(&(&b - &a * &got.x));
        for k in 0..n {
            if got.x[k] > 0.0 {
                assert!(
                    w[k].abs() < 1e-9,
                    "case {case}: dual {} at a positive x",
                    w[k]
                );
            } else {
                assert!(w[k] < 1e-9, "case {case}: dual {} at a zero x", w[k]);
            }
        }
    }
}

#[test]
fn exact_data_with_a_positive_solution_is_solved_to_rounding() {
    let a = DMatrix::from_row_slice(
        4,
        3,
        &[1.0, 2.0, 0.5, 0.0, 1.0, 3.0, 2.0, 0.1, 1.0, 1.0, 1.0, 1.0],
    );
    let x = DVector::from_column_slice(&[0.3, 1e-3, 2.0]);
    let got = nnls(&a, &(&a * &x), None);
    assert!((&got.x - &x).amax() < 1e-14, "{}", got.x);
}
