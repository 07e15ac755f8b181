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
//!
//! ```
//! use plant::hem::ThermalParams;
//! use plant::{ActuatorParams, Hem, InverseMethod, KernelKind};
//! let mut p = ActuatorParams::table_2_1();
//! p.kernel = KernelKind::Thermal;
//! p.thermal = Some(ThermalParams {
//!     temperature: Some(300.0),
//!     volume: Some(1e-19),
//!     well_spread: None,
//!     relaxation_time: 1e-6,
//!     rate_beyond_coercive: Default::default(),
//! });
//! let mut hem = Hem::new(&p).unwrap();
//! let inv = hem.inverse(0.02, 1e-3, InverseMethod::Newton).unwrap();
//! assert!(inv.residual.abs() <= p.newton_tolerance * hem.saturation_scale());
//! // at constant field the dipole fractions keep relaxing (creep)
//! let next = hem.forward(inv.field, 1e-3).unwrap();
//! assert!(next != inv.polarization);
//! ```

use super::error::HemError;
use super::params::{ActuatorParams, RateBeyondCoercive};
use super::special::{inverse_mills, MILLS_FLUSH};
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
    /// Smallest z with g(z) ≥ 1: beyond it a capped rate is 1/τ without evaluating g.
    z_one: f64,
    /// z₊ = zp0 − κE and z₋ = zm0 + κE per cell.
    zp0: Vec<f64>,
    zm0: Vec<f64>,
    x: Vec<f64>,
    t_x: Vec<f64>,
    slope: f64,
    offset: f64,
    field: f64,
    pol: f64,
    /// Newton warm start, part of the exported state so an imported model inverts
    /// bit-identically: the last derivative and up to three previous solutions (P, E).
    hint: f64,
    hist_len: usize,
    hist_p: [f64; 3],
    hist_e: [f64; 3],
}

/// State entries after the dipole fractions: field, derivative hint, history length, 3 P, 3 E.
const TAIL: usize = 9;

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
            z_one: z_where_mills_reaches_one(),
            zp0,
            zm0,
            x: vec![0.0; nc * ni],
            t_x: vec![0.0; nc * ni],
            slope: 0.0,
            offset: 0.0,
            field: 0.0,
            pol: 0.0,
            hint: 0.0,
            hist_len: 0,
            hist_p: [0.0; 3],
            hist_e: [0.0; 3],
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
            let x = self.x[k];
            let gp = if x != 0.0 {
                inverse_mills(self.zp0[k] - ke)
            } else {
                f64::NAN
            };
            let gm = if x != 1.0 {
                inverse_mills(self.zm0[k] + ke)
            } else {
                f64::NAN
            };
            p += self.grid.w[k] * self.relay(x, gp, gm);
        }
        self.pol = p;
    }

    /// x₊⟨P₊⟩ + (1 − x₊)⟨P₋⟩ without the reversible part E_e/η (summed separately). A well
    /// with weight 0 is skipped, so its g need not have been evaluated (NaN); the result is
    /// the same bits as the full expression.
    #[inline(always)]
    fn relay(&self, x: f64, gp: f64, gm: f64) -> f64 {
        let up = if x != 0.0 {
            x * (self.remanence + self.spread * gp)
        } else {
            0.0
        };
        let y = 1.0 - x;
        let down = if y != 0.0 {
            y * (self.remanence + self.spread * gm)
        } else {
            0.0
        };
        up - down
    }

    /// (g or NaN if not needed yet, rate factor r, dr/dz) of a well at z.
    #[inline(always)]
    fn well(&self, z: f64) -> (f64, f64, f64) {
        if z < MILLS_FLUSH {
            (0.0, 0.0, 0.0)
        } else if self.capped && z >= self.z_one {
            (f64::NAN, 1.0, 0.0)
        } else {
            let g = inverse_mills(z);
            if self.capped && g >= 1.0 {
                (g, 1.0, 0.0)
            } else {
                (g, g, g * (g - z))
            }
        }
    }

    /// Implicit Euler step of (2.7) for one cell: (x₊', 1/(1 + Δ(p₊₋ + p₋₊))·τ-free).
    /// Fractions within 2^-54 of 0 or 1 snap to it: creep below that is invisible in f64,
    /// and settled cells then skip the vanished well's g.
    #[inline(always)]
    fn step_fraction(x: f64, rp: f64, rm: f64, delta: f64) -> (f64, f64) {
        let inv = 1.0 / (1.0 + delta * (rp + rm));
        let up = (x + delta * rm) * inv;
        let down = (1.0 - x + delta * rp) * inv;
        const SNAP: f64 = 5.551_115_123_125_783e-17; // 2^-54
        let xn = if down < SNAP {
            1.0
        } else if up < SNAP {
            0.0
        } else {
            up.min(1.0)
        };
        (xn, inv)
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
            let (gp, rp, drp) = self.well(zp);
            let (gm, rm, drm) = self.well(zm);
            let (xn, inv) = Self::step_fraction(self.x[k], rp, rm, delta);
            if STORE {
                self.t_x[k] = xn;
            }
            let yn = 1.0 - xn;
            let gp = if xn != 0.0 && gp.is_nan() {
                inverse_mills(zp)
            } else {
                gp
            };
            let gm = if yn != 0.0 && gm.is_nan() {
                inverse_mills(zm)
            } else {
                gm
            };
            let w = self.grid.w[k];
            p += w * self.relay(xn, gp, gm);
            if DERIV {
                let dx = self.kappa * delta * (drm * yn + xn * drp) * inv;
                let mut dd = 0.0;
                if dx != 0.0 {
                    let gp = if gp.is_nan() { inverse_mills(zp) } else { gp };
                    let gm = if gm.is_nan() { inverse_mills(zm) } else { gm };
                    dd += dx * (two_pr + self.spread * (gp + gm));
                }
                // d⟨P±⟩/dE = (1 − g'(z±))/η, g' = g(g − z); the 1/η part is in `slope`
                if xn != 0.0 {
                    dd -= xn * gp * (gp - zp) * self.inv_eta;
                }
                if yn != 0.0 {
                    dd -= yn * gm * (gm - zm) * self.inv_eta;
                }
                d += w * dd;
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
        self.hist_len = 0;
        p
    }

    pub fn evaluate(&self, e: f64, dt: f64) -> f64 {
        let delta = dt / self.tau;
        let ke = self.kappa * e;
        let mut p = self.slope * e + self.offset;
        for k in 0..self.x.len() {
            let zp = self.zp0[k] - ke;
            let zm = self.zm0[k] + ke;
            let (gp, rp, _) = self.well(zp);
            let (gm, rm, _) = self.well(zm);
            let (xn, _) = Self::step_fraction(self.x[k], rp, rm, delta);
            let gp = if xn != 0.0 && gp.is_nan() {
                inverse_mills(zp)
            } else {
                gp
            };
            let gm = if xn != 1.0 && gm.is_nan() {
                inverse_mills(zm)
            } else {
                gm
            };
            p += self.grid.w[k] * self.relay(xn, gp, gm);
        }
        p
    }

    /// (P, dP/dE) of the one-step map at e (state unchanged).
    pub fn evaluate_with_derivative(&mut self, e: f64, dt: f64) -> (f64, f64) {
        self.sweep::<false, true>(e, dt / self.tau)
    }

    /// First Newton iterate. Along a smooth target sequence the previous solutions give E as a
    /// function of P by extrapolation (quadratic through three, linear through two), which
    /// already contains the creep of the one-step map; otherwise the last derivative.
    fn initial_guess(&self, target: f64) -> f64 {
        let n = self.hist_len;
        if n >= 2 && self.field == self.hist_e[n - 1] {
            let (p1, e1) = (self.hist_p[n - 1], self.hist_e[n - 1]);
            let (p0, e0) = (self.hist_p[n - 2], self.hist_e[n - 2]);
            let (d1, d0) = (target - p1, p1 - p0);
            if d0 != 0.0 && d1 * d0 > 0.0 && d1.abs() <= 4.0 * d0.abs() {
                let s1 = (e1 - e0) / d0;
                if n == 3 {
                    let (pm, em) = (self.hist_p[0], self.hist_e[0]);
                    let dm = p0 - pm;
                    if dm * d0 > 0.0 && dm.abs() <= 4.0 * d0.abs() && d0.abs() <= 4.0 * dm.abs() {
                        // Newton form of the interpolating quadratic E(P)
                        let s0 = (e0 - em) / dm;
                        let c = (s1 - s0) / (p1 - pm);
                        return e1 + d1 * (s1 + c * (target - p0));
                    }
                }
                return e1 + d1 * s1;
            }
        }
        let hint = if self.hint > 0.0 {
            self.hint
        } else {
            self.slope
        };
        self.field + (target - self.pol) / hint
    }

    /// Bracketed, safeguarded Newton on the one-step map, committed. Returns (field, saturated).
    pub fn inverse_newton(&mut self, target: f64, dt: f64, e_max: f64, tol: f64) -> (f64, bool) {
        let delta = dt / self.tau;
        let (mut lo, mut hi) = (-e_max, e_max);
        let (mut lo_done, mut hi_done) = (false, false);
        let mut e = self.initial_guess(target).clamp(lo, hi);
        let mut last_d = 0.0;
        let (e, p, saturated) = loop {
            let (p, d) = self.sweep::<true, true>(e, delta);
            let f = p - target;
            if d > 0.0 && d.is_finite() {
                last_d = d;
            }
            if f.abs() <= tol {
                break (e, p, false);
            }
            if f < 0.0 {
                lo = e;
                lo_done = true;
                if e >= e_max {
                    break (e, p, true);
                }
            } else {
                hi = e;
                hi_done = true;
                if e <= -e_max {
                    break (e, p, true);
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
            // The bracket has collapsed to adjacent floats: no float is closer to the target.
            if next == e || hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(lo.abs()) {
                break (e, p, false);
            }
            e = next;
        };
        std::mem::swap(&mut self.x, &mut self.t_x);
        self.field = e;
        self.pol = p;
        if last_d > 0.0 {
            self.hint = last_d;
        }
        if saturated {
            self.hist_len = 0;
        } else {
            if self.hist_len == 3 {
                self.hist_p.copy_within(1.., 0);
                self.hist_e.copy_within(1.., 0);
                self.hist_len = 2;
            }
            self.hist_p[self.hist_len] = p;
            self.hist_e[self.hist_len] = e;
            self.hist_len += 1;
        }
        (e, saturated)
    }

    pub fn state_len(&self) -> usize {
        self.x.len() + TAIL
    }

    pub fn export_state(&self, out: &mut [f64]) {
        let n = self.x.len();
        out[..n].copy_from_slice(&self.x);
        out[n] = self.field;
        out[n + 1] = self.hint;
        out[n + 2] = self.hist_len as f64;
        out[n + 3..n + 6].copy_from_slice(&self.hist_p);
        out[n + 6..n + 9].copy_from_slice(&self.hist_e);
    }

    pub fn import_state(&mut self, s: &[f64]) -> Result<(), HemError> {
        let n = self.x.len();
        for (k, &v) in s[n..].iter().enumerate() {
            if !v.is_finite() {
                return Err(HemError::InvalidState {
                    index: n + k,
                    value: v,
                    reason: "the field and the Newton warm start must be finite",
                });
            }
        }
        let len = s[n + 2];
        if !(len == 0.0 || len == 1.0 || len == 2.0 || len == 3.0) {
            return Err(HemError::InvalidState {
                index: n + 2,
                value: len,
                reason: "the warm-start history length must be 0, 1, 2 or 3",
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
        self.hint = s[n + 1];
        self.hist_len = len as usize;
        self.hist_p.copy_from_slice(&s[n + 3..n + 6]);
        self.hist_e.copy_from_slice(&s[n + 6..n + 9]);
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

/// Smallest z (to rounding) with g(z) ≥ 1, by bisection on the computed g.
fn z_where_mills_reaches_one() -> f64 {
    let (mut lo, mut hi) = (0.0f64, 2.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid == lo || mid == hi {
            break;
        }
        if inverse_mills(mid) >= 1.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}
