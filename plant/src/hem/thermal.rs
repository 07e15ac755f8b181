//! Thermally activated kernel (2.4)–(2.8) on the quadrature grid.
//!
//! With the seed's substitution P₀ → P_I (NOTES erratum 13) each well of (2.1) is a Gaussian
//! in P truncated at ±P_I, so every integral of (2.6) and (2.8) is closed-form in the inverse
//! Mills ratio g(z) = φ(z)/Q(z) = √(2/π)/erfcx(z/√2). With β = √(kT/(Vη)), κ = 1/(ηβ),
//! P_I = P_R − E_c/η (where a well vanishes exactly at the coercive field) and the effective
//! field E_e = E + E_I:
//!
//!   ⟨P₊⟩ = P_R + E_e/η + β·g(z₊),  z₊ = −κ(E_c + E_e)   (positive well, P ≥ P_I)
//!   ⟨P₋⟩ = −P_R + E_e/η − β·g(z₋), z₋ = κ(E_e − E_c)    (negative well, P ≤ −P_I)
//!   p₊₋ = r(g(z₊))/τ,  p₋₊ = r(g(z₋))/τ
//!
//! The likelihood (2.8) is the Boltzmann density at the barrier over the well's mass; its
//! units (NOTES erratum 14) are made a rate by the factor β/τ, so p = g/τ. Once a well has
//! vanished (z > 0) the closed form keeps growing like z/τ: `rate_beyond_coercive = "capped"`
//! (the default) takes r(g) = min(g, 1), i.e. the attempt rate 1/τ is the largest possible
//! rate (every attempt succeeds once there is no barrier); `"extended"` keeps r(g) = g.
//!
//! (2.7) is stepped over the sample period by implicit Euler (unconditionally stable for the
//! stiff rates far beyond E_c): x₊' = (x₊ + Δp₋₊)/(1 + Δ(p₊₋ + p₋₊)), and (2.5) gives
//! P = x₊'⟨P₊⟩ + (1 − x₊')⟨P₋⟩. The one-step map E ↦ P is strictly increasing and its
//! derivative is analytic (g' = g(g − z)), which the Newton inverse uses.
//!
//! As β → 0 (kT/V → 0), z₊, z₋ → ∓∞ away from ±E_c: g → 0 below the coercive field (no
//! switching, ⟨P±⟩ → ±P_R + E_e/η) and the rate is 1/τ (capped) or unbounded (extended)
//! beyond it, so with dt ≫ τ the kernel tends to the relay (2.3) (§2.1.1, tested).

use super::error::HemError;
use super::params::{ActuatorParams, RateBeyondCoercive};
use super::special::inverse_mills;
use super::state::{initial_fraction, poling_field, Grid};

#[derive(Clone, Debug)]
pub struct ThermalKernel {
    pub grid: Grid,
    remanence: f64,
    inv_eta: f64,
    /// β, C/m².
    spread: f64,
    /// κ = 1/(ηβ), m/V.
    kappa: f64,
    tau: f64,
    capped: bool,
    /// z₊ = zp0 − κE and z₋ = zm0 + κE per cell.
    zp0: Vec<f64>,
    zm0: Vec<f64>,
    x: Vec<f64>,
    t_x: Vec<f64>,
    slope: f64,
    offset: f64,
    field: f64,
    pol: f64,
}

impl ThermalKernel {
    pub fn new(p: &ActuatorParams) -> ThermalKernel {
        let grid = Grid::new(p);
        let th = p
            .thermal
            .as_ref()
            .expect("validated: thermal table present");
        let spread = th.well_spread(p.reciprocal_slope);
        let kappa = 1.0 / (p.reciprocal_slope * spread);
        let (nc, ni) = (grid.nc(), grid.ni());
        let mut zp0 = vec![0.0; nc * ni];
        let mut zm0 = vec![0.0; nc * ni];
        for i in 0..nc {
            for j in 0..ni {
                zp0[i * ni + j] = -kappa * (grid.ec[i] + grid.ei[j]);
                zm0[i * ni + j] = kappa * (grid.ei[j] - grid.ec[i]);
            }
        }
        let mut k = ThermalKernel {
            grid,
            remanence: p.remanence,
            inv_eta: 1.0 / p.reciprocal_slope,
            spread,
            kappa,
            tau: th.relaxation_time,
            capped: th.rate_beyond_coercive == RateBeyondCoercive::Capped,
            zp0,
            zm0,
            x: vec![0.0; nc * ni],
            t_x: vec![0.0; nc * ni],
            slope: 0.0,
            offset: 0.0,
            field: 0.0,
            pol: 0.0,
        };
        let row_w: Vec<f64> = (0..nc)
            .map(|i| k.grid.w[i * ni..(i + 1) * ni].iter().sum())
            .collect();
        let poling = poling_field(p, &k.grid.ec, &row_w);
        for i in 0..nc {
            for j in 0..ni {
                k.x[i * ni + j] =
                    initial_fraction(p.initial_state, k.grid.ec[i], k.grid.ei[j], poling);
            }
        }
        k.refresh();
        k
    }

    pub fn well_spread(&self) -> f64 {
        self.spread
    }

    pub fn refresh(&mut self) {
        let ni = self.grid.ni();
        self.slope = self.grid.w.iter().sum::<f64>() * self.inv_eta;
        self.offset = self
            .grid
            .w
            .chunks(ni)
            .map(|r| r.iter().zip(&self.grid.ei).map(|(w, e)| w * e).sum::<f64>())
            .sum::<f64>()
            * self.inv_eta;
        let e = self.field;
        let ke = self.kappa * e;
        let mut p = self.slope * e + self.offset;
        for k in 0..self.x.len() {
            let gp = inverse_mills(self.zp0[k] - ke);
            let gm = inverse_mills(self.zm0[k] + ke);
            p += self.grid.w[k] * self.relay(self.x[k], gp, gm);
        }
        self.pol = p;
    }

    /// x₊⟨P₊⟩ + (1 − x₊)⟨P₋⟩ without the reversible part E_e/η (summed separately).
    #[inline(always)]
    fn relay(&self, x: f64, gp: f64, gm: f64) -> f64 {
        x * (self.remanence + self.spread * gp) - (1.0 - x) * (self.remanence + self.spread * gm)
    }

    #[inline(always)]
    fn rate(&self, g: f64) -> f64 {
        if self.capped {
            g.min(1.0)
        } else {
            g
        }
    }

    /// One implicit-Euler step of every cell at field e; writes x₊' into `t_x` when `STORE`,
    /// returns (P, dP/dE) (the derivative only when `DERIV`).
    #[inline(always)]
    fn sweep<const STORE: bool, const DERIV: bool>(&mut self, e: f64, delta: f64) -> (f64, f64) {
        let ke = self.kappa * e;
        let mut p = self.slope * e + self.offset;
        let mut d = self.slope;
        let two_pr = 2.0 * self.remanence;
        for k in 0..self.x.len() {
            let zp = self.zp0[k] - ke;
            let zm = self.zm0[k] + ke;
            let gp = inverse_mills(zp);
            let gm = inverse_mills(zm);
            let x = self.x[k];
            let w = self.grid.w[k];
            let (rp, rm) = (self.rate(gp), self.rate(gm));
            let inv = 1.0 / (1.0 + delta * (rp + rm));
            let xn = ((x + delta * rm) * inv).min(1.0);
            if STORE {
                self.t_x[k] = xn;
            }
            p += w * self.relay(xn, gp, gm);
            if DERIV && (gp != 0.0 || gm != 0.0) {
                let dgp = gp * (gp - zp);
                let dgm = gm * (gm - zm);
                let drp = if self.capped && gp >= 1.0 { 0.0 } else { dgp };
                let drm = if self.capped && gm >= 1.0 { 0.0 } else { dgm };
                let dx = self.kappa * delta * (drm * (1.0 - xn) + xn * drp) * inv;
                d += w
                    * (dx * (two_pr + self.spread * (gp + gm))
                        - (xn * dgp + (1.0 - xn) * dgm) * self.inv_eta);
            }
        }
        (p, d)
    }

    pub fn polarization(&self) -> f64 {
        self.pol
    }

    pub fn field(&self) -> f64 {
        self.field
    }

    pub fn slope(&self) -> f64 {
        self.slope
    }

    pub fn forward(&mut self, e: f64, dt: f64) -> f64 {
        let (p, _) = self.sweep::<true, false>(e, dt / self.tau);
        std::mem::swap(&mut self.x, &mut self.t_x);
        self.field = e;
        self.pol = p;
        p
    }

    pub fn evaluate(&self, e: f64, dt: f64) -> f64 {
        let delta = dt / self.tau;
        let ke = self.kappa * e;
        let mut p = self.slope * e + self.offset;
        for k in 0..self.x.len() {
            let gp = inverse_mills(self.zp0[k] - ke);
            let gm = inverse_mills(self.zm0[k] + ke);
            let (rp, rm) = (self.rate(gp), self.rate(gm));
            let inv = 1.0 / (1.0 + delta * (rp + rm));
            let xn = ((self.x[k] + delta * rm) * inv).min(1.0);
            p += self.grid.w[k] * self.relay(xn, gp, gm);
        }
        p
    }

    /// (P, dP/dE) of the one-step map at e (state unchanged).
    pub fn evaluate_with_derivative(&mut self, e: f64, dt: f64) -> (f64, f64) {
        self.sweep::<false, true>(e, dt / self.tau)
    }

    /// Bracketed, safeguarded Newton on the one-step map, committed. `slope_hint` is the last
    /// derivative (first guess) and is updated. Returns (field, saturated).
    pub fn inverse_newton(
        &mut self,
        target: f64,
        dt: f64,
        e_max: f64,
        tol: f64,
        slope_hint: &mut f64,
    ) -> (f64, bool) {
        let delta = dt / self.tau;
        let (mut lo, mut hi) = (-e_max, e_max);
        let (mut lo_done, mut hi_done) = (false, false);
        let hint = if *slope_hint > 0.0 {
            *slope_hint
        } else {
            self.slope
        };
        let mut e = (self.field + (target - self.pol) / hint).clamp(lo, hi);
        for _ in 0..200 {
            let (p, d) = self.sweep::<true, true>(e, delta);
            let f = p - target;
            let done = |s: &mut Self, sat: bool| {
                std::mem::swap(&mut s.x, &mut s.t_x);
                s.field = e;
                s.pol = p;
                (e, sat)
            };
            if d > 0.0 && d.is_finite() {
                *slope_hint = d;
            }
            if f.abs() <= tol {
                return done(self, false);
            }
            if f < 0.0 {
                lo = e;
                lo_done = true;
                if e >= e_max {
                    return done(self, true);
                }
            } else {
                hi = e;
                hi_done = true;
                if e <= -e_max {
                    return done(self, true);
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
            if next == e || hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(lo.abs()) {
                return done(self, false);
            }
            e = next;
        }
        let (p, _) = self.sweep::<true, false>(e, delta);
        std::mem::swap(&mut self.x, &mut self.t_x);
        self.field = e;
        self.pol = p;
        (e, false)
    }

    pub fn state_len(&self) -> usize {
        self.x.len() + 1
    }

    pub fn export_state(&self, out: &mut [f64]) {
        let n = self.x.len();
        out[..n].copy_from_slice(&self.x);
        out[n] = self.field;
    }

    pub fn import_state(&mut self, s: &[f64]) -> Result<(), HemError> {
        let n = self.x.len();
        if !s[n].is_finite() {
            return Err(HemError::InvalidState {
                index: n,
                value: s[n],
                reason: "the field must be finite",
            });
        }
        for (k, &x) in s[..n].iter().enumerate() {
            if !(0.0..=1.0).contains(&x) {
                return Err(HemError::InvalidState {
                    index: k,
                    value: x,
                    reason: "a dipole fraction must be in [0, 1]",
                });
            }
        }
        self.x.copy_from_slice(&s[..n]);
        self.field = s[n];
        self.refresh();
        Ok(())
    }

    /// Kernel polarization of cell k at the current state (Galerkin regressor).
    pub fn cell_kernel(&self, i: usize, j: usize) -> f64 {
        let ni = self.grid.ni();
        let k = i * ni + j;
        let ke = self.kappa * self.field;
        let gp = inverse_mills(self.zp0[k] - ke);
        let gm = inverse_mills(self.zm0[k] + ke);
        (self.field + self.grid.ei[j]) * self.inv_eta + self.relay(self.x[k], gp, gm)
    }
}
