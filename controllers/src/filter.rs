//! The L1 low-pass filter C(s), first order k/(s + k) (eq. 5.9 with D(s) = 1/s, erratum 7)
//! or third order (3k²s + k³)/(s + k)³ (§5.5.2, erratum 10), in continuous state space and
//! discretized exactly.
//!
//! Realization: with q(s) = k/(s + k), the third-order filter is C = 3q² − 2q³ (substitute
//! s = k(1 − q)/q into (3k²s + k³)/(s + k)³). So the state is a cascade of three identical
//! first-order lags w₁ = qη, w₂ = q²η, w₃ = q³η and the output is 3w₂ − 2w₃: every entry of
//! the state matrix is ±k, where the companion form would carry k³ and lose digits.
//!
//! Discretization: exact zero-order hold, Φ = e^{A_f Δt}, Γ = ∫₀^Δt e^{A_f τ} dτ B_f from the
//! matrix exponential of the augmented matrix (see [`crate::lti::zoh`]) at construction; a
//! `step` is then a 3×3 multiply-add on arrays, with no allocation.
//!
//! ```
//! use controllers::filter::{LowPass, FilterKind};
//! let mut c = LowPass::new(FilterKind::ThirdOrder, 100.0, 1e-3);
//! let mut y = 0.0;
//! for _ in 0..2000 { y = c.output(); c.advance(1.0); }
//! assert!((y - 1.0).abs() < 1e-9); // C(0) = 1
//! ```

use serde::{Deserialize, Serialize};

/// Which C(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterKind {
    /// C(s) = k/(s + k)
    FirstOrder,
    /// C(s) = (3k²s + k³)/(s + k)³
    ThirdOrder,
}

impl FilterKind {
    /// Number of states of the realization.
    pub fn order(self) -> usize {
        match self {
            FilterKind::FirstOrder => 1,
            FilterKind::ThirdOrder => 3,
        }
    }
}

/// Continuous realization (A_f, B_f, C_f) of C(s) with bandwidth k.
pub fn realization(kind: FilterKind, k: f64) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>) {
    match kind {
        FilterKind::FirstOrder => (vec![vec![-k]], vec![k], vec![1.0]),
        FilterKind::ThirdOrder => (
            vec![vec![-k, 0.0, 0.0], vec![k, -k, 0.0], vec![0.0, k, -k]],
            vec![k, 0.0, 0.0],
            vec![0.0, 3.0, -2.0],
        ),
    }
}

/// C(jω) (for the design check and the closed-loop lag).
pub fn frequency_response(kind: FilterKind, k: f64, omega: f64) -> (f64, f64) {
    // q = k/(jω + k)
    let den = k * k + omega * omega;
    let q = (k * k / den, -k * omega / den);
    let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
    match kind {
        FilterKind::FirstOrder => q,
        FilterKind::ThirdOrder => {
            let q2 = mul(q, q);
            let q3 = mul(q2, q);
            (3.0 * q2.0 - 2.0 * q3.0, 3.0 * q2.1 - 2.0 * q3.1)
        }
    }
}

/// The discretized filter with its state.
#[derive(Clone, Debug)]
pub struct LowPass {
    order: usize,
    phi: [[f64; 3]; 3],
    gamma: [f64; 3],
    c: [f64; 3],
    state: [f64; 3],
}

impl LowPass {
    /// Discretizes C(s) for sample period `dt` (zero-order hold on the input η).
    pub fn new(kind: FilterKind, bandwidth: f64, dt: f64) -> Self {
        let (a, b, c) = realization(kind, bandwidth);
        let (phi_v, gamma_v) = crate::lti::zoh(&a, &b, dt);
        let order = kind.order();
        let mut phi = [[0.0; 3]; 3];
        let mut gamma = [0.0; 3];
        let mut cc = [0.0; 3];
        for i in 0..order {
            for j in 0..order {
                phi[i][j] = phi_v[i][j];
            }
            gamma[i] = gamma_v[i];
            cc[i] = c[i];
        }
        LowPass {
            order,
            phi,
            gamma,
            c: cc,
            state: [0.0; 3],
        }
    }

    /// Filter output at the current sample, C_f z_k (C(s) is strictly proper, so the output
    /// depends on inputs up to the previous sample only).
    #[inline]
    pub fn output(&self) -> f64 {
        let mut y = 0.0;
        for i in 0..self.order {
            y += self.c[i] * self.state[i];
        }
        y
    }

    /// z_{k+1} = Φ z_k + Γ η_k.
    #[inline]
    pub fn advance(&mut self, input: f64) {
        let mut next = [0.0; 3];
        for (i, n) in next.iter_mut().enumerate().take(self.order) {
            let mut s = self.gamma[i] * input;
            for j in 0..self.order {
                s += self.phi[i][j] * self.state[j];
            }
            *n = s;
        }
        self.state = next;
    }

    /// Number of state values (1 or 3).
    pub fn order(&self) -> usize {
        self.order
    }

    /// The state z.
    pub fn state(&self) -> &[f64] {
        &self.state[..self.order]
    }

    /// Overwrites the state (length = order).
    pub fn set_state(&mut self, z: &[f64]) {
        self.state[..self.order].copy_from_slice(&z[..self.order]);
    }

    /// Tracking mode: puts the filter at the steady state whose output is `u` — the state it
    /// settles in with its input held at `u`. C(0) = 1 for both realizations, so that state is
    /// z = u for the first-order lag and w₁ = w₂ = w₃ = u for the cascade (output
    /// 3u − 2u = u); for the third order it is the one consistent state with the output at
    /// `u` and every internal derivative zero, so the next outputs move off `u` only as the
    /// filter's own step response to the input.
    pub fn set_output(&mut self, u: f64) {
        for z in self.state.iter_mut().take(self.order) {
            *z = u;
        }
    }

    /// Zero state.
    pub fn reset(&mut self) {
        self.state = [0.0; 3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_is_the_exact_exponential() {
        let k = 100.0;
        let dt = 1e-3;
        let mut f = LowPass::new(FilterKind::FirstOrder, k, dt);
        for n in 1..=50 {
            f.advance(1.0);
            let exact = 1.0 - (-k * dt * n as f64).exp();
            assert!((f.output() - exact).abs() < 1e-13);
        }
    }

    #[test]
    fn third_order_step_response_matches_closed_form() {
        // step response of C = 3q² − 2q³: 1 − e^{−kt}(1 + kt + (kt)²/2) times 3 minus
        // 2 × (1 − e^{−kt}(1 + kt + (kt)²/2 + ... )); use the q^n step responses.
        let k = 50.0;
        let dt = 1e-3;
        let mut f = LowPass::new(FilterKind::ThirdOrder, k, dt);
        for n in 1..=200 {
            f.advance(1.0);
            let x = k * dt * n as f64;
            let e = (-x).exp();
            let q2 = 1.0 - e * (1.0 + x);
            let q3 = 1.0 - e * (1.0 + x + x * x / 2.0);
            let exact = 3.0 * q2 - 2.0 * q3;
            assert!((f.output() - exact).abs() < 1e-12, "n={n}");
        }
    }

    #[test]
    fn set_output_is_a_steady_state_at_that_output() {
        for kind in [FilterKind::FirstOrder, FilterKind::ThirdOrder] {
            let mut f = LowPass::new(kind, 80.0, 1e-3);
            f.advance(3.0);
            f.set_output(-2.5);
            assert!((f.output() + 2.5).abs() < 1e-14, "{kind:?}");
            // held input = the output: nothing moves
            f.advance(-2.5);
            assert!((f.output() + 2.5).abs() < 1e-13, "{kind:?}");
        }
    }

    #[test]
    fn third_order_frequency_response_is_the_printed_transfer_function() {
        // (3k²s + k³)/(s + k)³ at s = jω
        let (k, w) = (7.0, 3.0);
        let (re, im) = frequency_response(FilterKind::ThirdOrder, k, w);
        let num = (k * k * k, 3.0 * k * k * w);
        // (s + k)³ = (k + jω)³
        let a = (k, w);
        let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let d = mul(mul(a, a), a);
        let dd = d.0 * d.0 + d.1 * d.1;
        let want = (
            (num.0 * d.0 + num.1 * d.1) / dd,
            (num.1 * d.0 - num.0 * d.1) / dd,
        );
        assert!((re - want.0).abs() < 1e-14 && (im - want.1).abs() < 1e-14);
    }
}
