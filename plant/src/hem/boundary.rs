//! Semi-analytic relaxation-free kernel: one boundary per coercive node.
//!
//! For a fixed E_c, a relay with a larger interaction field switches up earlier (at
//! E = E_c − E_I) and down later (at E = −E_c − E_I), so along any field history the relays of
//! one coercive node are up above a boundary β and down below it. A rising field E moves it to
//! min(β, E_c − E), a falling one to max(β, −E_c − E). The interaction integral of (2.9) is then
//! closed-form (the mean of ν_I is zero, its mass m):
//!
//!   ∫ ν_I(E_I) [(E + E_I)/η + P_R(2·1[E_I > β] − 1)] dE_I = m·E/η − P_R·m·erf(β/(σ√2)),
//!
//! a sum of such terms for a Galerkin interaction density. Only the coercive axis is a
//! quadrature: the state shrinks from N_c·N_I relays to N_c numbers, P(E) is continuous and
//! strictly increasing along a monotone path, and the inverse is a safeguarded Newton
//! iteration that converges to rounding.
//!
//! ```
//! use plant::{ActuatorParams, Hem, InverseMethod, KernelKind};
//! let mut p = ActuatorParams::table_2_1();
//! p.kernel = KernelKind::Boundary;
//! let mut hem = Hem::new(&p).unwrap();
//! assert_eq!(hem.state_len(), 8 + 1); // one boundary per coercive node, and the field
//! let inv = hem.inverse(-0.02, 1e-3, InverseMethod::Exact).unwrap();
//! assert!(inv.residual.abs() < 1e-15);
//! ```

use super::error::HemError;
use super::params::{ActuatorParams, InitialState};
use super::quadrature::composite_gauss_legendre;
use super::special::erf_and_gauss;
use super::state::{initial_boundary, poling_field, sum4, Sum4};
use crate::hem::density::{lognormal_row_weights, GalerkinBasis, GalerkinTables};

const TWO_OVER_SQRT_PI: f64 = std::f64::consts::FRAC_2_SQRT_PI;

#[derive(Clone, Debug)]
pub struct BoundaryKernel {
    pub ec: Vec<f64>,
    pub wc: Vec<f64>,
    /// Normal components of the interaction density: k_b = 1/(σ_b√2).
    inv_width: Vec<f64>,
    /// θ̃_ib (node major): the interaction mass of component b at node i times w_ci.
    comp: Vec<f64>,
    pub galerkin: Option<GalerkinTables>,
    remanence: f64,
    inv_eta: f64,
    slope: f64,
    beta: Vec<f64>,
    /// −P_R Σ_b θ̃_ib erf(β_i k_b).
    row: Vec<f64>,
    /// dP_i/dE while the boundary moves with the field (attached).
    d1: Vec<f64>,
    /// e^{−(β_i k_b)²} per node and component: with it the Taylor series of erf about the
    /// current boundary is a Hermite recurrence (the inverse's predictor).
    gauss: Vec<f64>,
    field: f64,
    pol: f64,
    // Scratch for the inverse: the trial state of the last evaluation.
    t_beta: Vec<f64>,
    t_row: Vec<f64>,
    t_d1: Vec<f64>,
    t_gauss: Vec<f64>,
}

impl BoundaryKernel {
    pub fn new(p: &ActuatorParams) -> BoundaryKernel {
        let q = &p.quadrature;
        let (lo, hi) = p.coercive_range();
        let (ec, wc) =
            composite_gauss_legendre(lo, hi, q.coercive_intervals, q.points_per_interval);
        let nc = ec.len();
        let (inv_width, comp, galerkin): (Vec<f64>, Vec<f64>, _) =
            if let Some((sigma, w)) = lognormal_row_weights(&p.density, &ec, &wc) {
                (vec![1.0 / (sigma * std::f64::consts::SQRT_2)], w, None)
            } else {
                let basis = GalerkinBasis::from_params(&p.density)
                    .expect("validated: boundary needs lognormal or galerkin");
                // The interaction axis is analytic: the tables only need the coercive nodes.
                let t = GalerkinTables::new(basis, &ec, &wc, &[], &[]);
                let nb = t.n_interaction();
                let mut comp = vec![0.0; nc * nb];
                t.row_components(&mut comp);
                let kw = t
                    .basis
                    .sigma_i
                    .iter()
                    .map(|s| 1.0 / (s * std::f64::consts::SQRT_2))
                    .collect();
                (kw, comp, Some(t))
            };
        let nb = inv_width.len();
        let mut k = BoundaryKernel {
            ec,
            wc,
            inv_width,
            comp,
            galerkin,
            remanence: p.remanence,
            inv_eta: 1.0 / p.reciprocal_slope,
            slope: 0.0,
            beta: vec![0.0; nc],
            row: vec![0.0; nc],
            d1: vec![0.0; nc],
            gauss: vec![0.0; nc * nb],
            field: 0.0,
            pol: 0.0,
            t_beta: vec![0.0; nc],
            t_row: vec![0.0; nc],
            t_d1: vec![0.0; nc],
            t_gauss: vec![0.0; nc * nb],
        };
        let row_w: Vec<f64> = k.comp.chunks(nb).map(|c| c.iter().sum()).collect();
        let poling = poling_field(p, &k.ec, &row_w);
        k.set_initial(p.initial_state, poling);
        k
    }

    pub fn set_initial(&mut self, state: InitialState, poling: f64) {
        for i in 0..self.ec.len() {
            self.beta[i] = initial_boundary(state, self.ec[i], poling);
        }
        self.field = 0.0;
        self.refresh();
    }

    pub fn nc(&self) -> usize {
        self.ec.len()
    }

    pub fn mass(&self) -> f64 {
        self.comp.iter().sum()
    }

    pub fn slope(&self) -> f64 {
        self.slope
    }

    /// Recomputes the Galerkin row components after a coefficient change.
    pub fn refresh_components(&mut self) {
        if let Some(t) = &self.galerkin {
            t.row_components(&mut self.comp);
        }
        self.refresh();
    }

    pub fn refresh(&mut self) {
        self.slope = self.comp.iter().sum::<f64>() * self.inv_eta;
        let nb = self.inv_width.len();
        for i in 0..self.ec.len() {
            let mut g = std::mem::take(&mut self.gauss);
            let (r, a) = self.row_terms(i, self.beta[i], &mut g[i * nb..(i + 1) * nb]);
            self.gauss = g;
            self.row[i] = r;
            self.d1[i] = a;
        }
        self.pol = total(self.slope, self.field, &self.row);
    }

    /// (relay polarization, its E-derivative while attached) of node i with boundary β;
    /// writes e^{−(βk_b)²} per component into `gauss`.
    #[inline]
    fn row_terms(&self, i: usize, beta: f64, gauss: &mut [f64]) -> (f64, f64) {
        let nb = self.inv_width.len();
        let mut r = 0.0;
        let mut d1 = 0.0;
        let comps = self.inv_width.iter().zip(&self.comp[i * nb..(i + 1) * nb]);
        for ((&k, &th), gb) in comps.zip(gauss.iter_mut()) {
            let (e, g) = erf_and_gauss(beta * k);
            *gb = g;
            r -= th * e;
            // d/dE of −erf(βk) with dβ/dE = −1
            d1 += th * TWO_OVER_SQRT_PI * k * g;
        }
        (self.remanence * r, self.remanence * d1)
    }

    pub fn polarization(&self) -> f64 {
        self.pol
    }

    pub fn field(&self) -> f64 {
        self.field
    }

    #[inline]
    fn moved(&self, i: usize, e: f64) -> f64 {
        let c = self.ec[i];
        self.beta[i].min(c - e).max(-c - e)
    }

    pub fn forward(&mut self, e: f64) -> f64 {
        for i in 0..self.ec.len() {
            let b = self.moved(i, e);
            if b != self.beta[i] {
                let nb = self.inv_width.len();
                let mut g = std::mem::take(&mut self.gauss);
                let (r, a) = self.row_terms(i, b, &mut g[i * nb..(i + 1) * nb]);
                self.gauss = g;
                self.beta[i] = b;
                self.row[i] = r;
                self.d1[i] = a;
            }
        }
        self.field = e;
        self.pol = total(self.slope, e, &self.row);
        self.pol
    }

    pub fn evaluate(&self, e: f64) -> f64 {
        let mut p = Sum4::default();
        for i in 0..self.ec.len() {
            let b = self.moved(i, e);
            p.add(if b != self.beta[i] {
                // the relay term of row_terms, same operations in the same order
                let nb = self.inv_width.len();
                let mut r = 0.0;
                for (k, th) in self.inv_width.iter().zip(&self.comp[i * nb..(i + 1) * nb]) {
                    r -= th * erf_and_gauss(b * k).0;
                }
                self.remanence * r
            } else {
                self.row[i]
            });
        }
        self.slope * e + p.total()
    }

    /// (P, dP/dE) at e without changing the state.
    pub fn evaluate_with_derivative(&mut self, e: f64) -> (f64, f64) {
        self.trial(e)
    }

    /// Trial evaluation into the scratch state: (P, dP/dE) at e.
    fn trial(&mut self, e: f64) -> (f64, f64) {
        let nb = self.inv_width.len();
        let mut d = self.slope;
        let mut tg = std::mem::take(&mut self.t_gauss);
        for i in 0..self.ec.len() {
            let b = self.moved(i, e);
            self.t_beta[i] = b;
            let gs = &mut tg[i * nb..(i + 1) * nb];
            if b != self.beta[i] {
                let (r, a) = self.row_terms(i, b, gs);
                self.t_row[i] = r;
                self.t_d1[i] = a;
                d += a;
            } else {
                self.t_row[i] = self.row[i];
                self.t_d1[i] = self.d1[i];
                gs.copy_from_slice(&self.gauss[i * nb..(i + 1) * nb]);
            }
        }
        self.t_gauss = tg;
        (total(self.slope, e, &self.t_row), d)
    }

    fn commit_trial(&mut self, e: f64, p: f64) {
        std::mem::swap(&mut self.beta, &mut self.t_beta);
        std::mem::swap(&mut self.row, &mut self.t_row);
        std::mem::swap(&mut self.d1, &mut self.t_d1);
        std::mem::swap(&mut self.gauss, &mut self.t_gauss);
        self.field = e;
        self.pol = p;
    }

    /// Predicts the field step δ that solves f0 + P(e0 + δ) − P(e0) = 0 from the Taylor series
    /// of every attached node's erf about its current boundary: with u = βk,
    /// erf(k(β − δ)) = erf(u) − (2/√π)e^{−u²} Σ_n H_{n−1}(u)(kδ)^n/n!, so the series of P in δ
    /// has coefficients a_n = Σ P_R θ (2/√π) e^{−u²} H_{n−1}(u) k^n/n! (Hermite recurrence).
    /// The order grows with |kδ| so that the truncation stays below rounding for
    /// control-rate steps; the exact evaluation that follows checks it.
    fn predict(&self, up: bool, f0: f64, d1: f64) -> f64 {
        const MAX_ORDER: usize = 12;
        let delta0 = -f0 / d1;
        let kmax = self.inv_width.iter().fold(0.0f64, |m, &k| m.max(k));
        let t = (kmax * delta0).abs();
        if t == 0.0 {
            return delta0;
        }
        let mut order = 1;
        let mut term = t;
        while order < MAX_ORDER && term * 30.0 > 1e-17 {
            order += 1;
            term *= t / order as f64;
        }
        if order == 1 {
            return delta0;
        }
        let mut a = [0.0f64; MAX_ORDER + 1];
        a[1] = self.slope;
        let nb = self.inv_width.len();
        let e0 = self.field;
        for i in 0..self.ec.len() {
            let c = self.ec[i];
            let attached = if up {
                self.beta[i] == c - e0
            } else {
                self.beta[i] == -c - e0
            };
            if !attached {
                continue;
            }
            let beta = self.beta[i];
            for b in 0..nb {
                let k = self.inv_width[b];
                let u = beta * k;
                let mut coef = self.remanence
                    * self.comp[i * nb + b]
                    * TWO_OVER_SQRT_PI
                    * self.gauss[i * nb + b];
                let (mut h_prev, mut h) = (0.0, 1.0); // H_{n−2}, H_{n−1}
                for (n, an) in a.iter_mut().enumerate().take(order + 1).skip(1) {
                    coef *= k / n as f64;
                    *an += coef * h;
                    let h_next = 2.0 * u * h - 2.0 * (n as f64 - 1.0) * h_prev;
                    h_prev = h;
                    h = h_next;
                }
            }
        }
        // Newton on the polynomial, from the first-order step.
        let mut delta = delta0;
        for _ in 0..12 {
            let (mut f, mut df) = (0.0, 0.0);
            for n in (1..=order).rev() {
                df = df * delta + n as f64 * a[n];
                f = f * delta + a[n];
            }
            f = f0 + f * delta;
            if df.is_nan() || df <= 0.0 {
                return delta0;
            }
            let step = f / df;
            delta -= step;
            if step.abs() <= 1e-16 * delta.abs() {
                break;
            }
        }
        if delta.is_finite() && (delta > 0.0) == up {
            delta
        } else {
            delta0
        }
    }

    /// Exact inverse along the monotone path from the current field, committed. Returns
    /// (field, saturated). `tol` is the absolute residual at which Newton stops (rounding).
    pub fn inverse_exact(&mut self, target: f64, e_max: f64, tol: f64) -> (f64, bool) {
        let e0 = self.field;
        let f0 = self.pol - target;
        if f0 == 0.0 {
            return (e0, false);
        }
        let up = f0 < 0.0;
        // Slope at e0 in the direction of travel: only attached nodes move at once.
        let mut d1 = self.slope;
        for i in 0..self.ec.len() {
            let c = self.ec[i];
            let attached = if up {
                self.beta[i] == c - e0
            } else {
                self.beta[i] == -c - e0
            };
            if attached {
                d1 += self.d1[i];
            }
        }
        let delta = self.predict(up, f0, d1);
        let (mut lo, mut hi) = if up { (e0, e_max) } else { (-e_max, e0) };
        // f is known at the current field, unknown at the far end (E_max) until evaluated.
        let (mut lo_done, mut hi_done) = (up, !up);
        if lo > hi {
            // Current field already beyond the limit in the direction of travel.
            let e = if up { e_max } else { -e_max };
            let (p, _) = self.trial(e);
            self.commit_trial(e, p);
            return (e, true);
        }
        let mut e = (e0 + delta).clamp(lo, hi);
        for _ in 0..200 {
            let (p, d) = self.trial(e);
            let f = p - target;
            if f.abs() <= tol {
                self.commit_trial(e, p);
                return (e, false);
            }
            if f < 0.0 {
                lo = e;
                lo_done = true;
                if e >= e_max {
                    self.commit_trial(e, p);
                    return (e, true);
                }
            } else {
                hi = e;
                hi_done = true;
                if e <= -e_max {
                    self.commit_trial(e, p);
                    return (e, true);
                }
            }
            let mut next = e - f / d;
            if !(next > lo && next < hi) {
                next = if next >= hi && !hi_done {
                    hi
                } else if next <= lo && !lo_done {
                    lo
                } else {
                    0.5 * (lo + hi)
                };
            }
            if next == e || hi - lo <= 2.0 * f64::EPSILON * hi.abs().max(lo.abs()) {
                // Bracket collapsed to adjacent floats: P has no float closer to the target.
                self.commit_trial(e, p);
                return (e, false);
            }
            e = next;
        }
        let (p, _) = self.trial(e);
        self.commit_trial(e, p);
        (e, false)
    }

    pub fn state_len(&self) -> usize {
        self.ec.len() + 1
    }

    pub fn export_state(&self, out: &mut [f64]) {
        let n = self.ec.len();
        out[..n].copy_from_slice(&self.beta);
        out[n] = self.field;
    }

    pub fn import_state(&mut self, s: &[f64]) -> Result<(), HemError> {
        let n = self.ec.len();
        let e = s[n];
        if !e.is_finite() {
            return Err(HemError::InvalidState {
                index: n,
                value: e,
                reason: "the field must be finite",
            });
        }
        for (i, &b) in s[..n].iter().enumerate() {
            let c = self.ec[i];
            if !(b.is_finite() && b <= c - e && b >= -c - e) {
                return Err(HemError::InvalidState {
                    index: i,
                    value: b,
                    reason: "a boundary must lie in [−E_c − E, E_c − E] for the state's field E",
                });
            }
        }
        self.beta.copy_from_slice(&s[..n]);
        self.field = e;
        self.refresh();
        Ok(())
    }

    /// dP/dΘ_ab: Σ_i Φ_a,i [E/η − P_R erf(β_i k_b)] (the interaction basis has unit mass).
    pub fn galerkin_regressor(&self, out: &mut [f64]) {
        let Some(t) = &self.galerkin else { return };
        let nb = t.n_interaction();
        let nc = self.ec.len();
        for a in 0..t.n_coercive() {
            for b in 0..nb {
                let k = self.inv_width[b];
                let mut s = 0.0;
                for i in 0..nc {
                    let kern = self.field * self.inv_eta
                        - self.remanence * erf_and_gauss(self.beta[i] * k).0;
                    s += t.phi[a * nc + i] * kern;
                }
                out[a * nb + b] = s;
            }
        }
    }
}

#[inline]
fn total(slope: f64, e: f64, row: &[f64]) -> f64 {
    slope * e + sum4(row)
}
