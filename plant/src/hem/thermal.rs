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
#[cfg(target_arch = "x86_64")]
use super::lanes::{Avx2, Avx512};
use super::lanes::{Lanes, Scalar, MAX_LANES};
use super::params::{ActuatorParams, RateBeyondCoercive};
use super::special::{inverse_mills, inverse_mills_lanes, MILLS_FLUSH};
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
    /// Scratch of the Newton inverse (not state): g of each cell's positive and negative well
    /// at the last exactly evaluated iterate (the anchor; 0 where flushed).
    anchor_p: Vec<f64>,
    anchor_m: Vec<f64>,
    /// The lanes the sweeps of the Newton inverse run in (the same bits in any of them).
    simd: Simd,
    /// Whether the Newton inverse uses Taylor iterates about an exact anchor (`ANCHOR`, then
    /// `NEAR` lane sweeps) or the lazy scalar `sweep` at every iterate. The former pays when
    /// most wells need their g at the rest field (a wide well spread, every g costs an erfcx); when most are flushed or far
    /// beyond z_one there (a narrow spread), `sweep` skips them and is faster. Fixed by the
    /// parameters, so the choice never depends on history (an imported state inverts
    /// bit-identically).
    taylor: bool,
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

/// Largest difference, in P_sat, the Newton inverse's Taylor iterates may make to P against the
/// exact kernel: 100 times below the 1e-12·P_sat the kernel is held to, far below the Newton
/// tolerance (1e-10·P_sat by default).
const TAYLOR_BUDGET: f64 = 1e-14;

/// The widest lanes the processor runs, found at run time (see `super::lanes`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Simd {
    Scalar,
    Avx2,
    Avx512,
}

impl Simd {
    fn detect() -> Simd {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        Simd::Scalar
    }

    /// This processor's lanes and every narrower one, widest first.
    #[cfg(test)]
    fn available() -> Vec<Simd> {
        [Simd::Avx512, Simd::Avx2, Simd::Scalar]
            .into_iter()
            .filter(|s| *s <= Simd::detect())
            .collect()
    }
}

/// What a Newton lane sweep returns.
#[derive(Clone, Copy, Debug)]
struct LaneSums {
    /// P of (2.5) after the step.
    p: f64,
    /// dP/dE.
    slope: f64,
    /// d²P/dE² (`ANCHOR` only, else 0).
    curvature: f64,
    /// The largest g₊ + g₋ of a cell (`ANCHOR` only, else 0).
    g_sum_max: f64,
}

/// Where each well's g of a Newton lane sweep comes from (see `lane_sweep`).
const ANCHOR: u8 = 0;
const NEAR: u8 = 1;

/// Fractions within 2^-54 of 0 or 1 snap to it (see `step_fraction`).
const SNAP: f64 = 5.551_115_123_125_783e-17;

/// z of both wells of a lane past the last cell: flushed (g = 0, no switching).
const PAD_Z: f64 = 2.0 * MILLS_FLUSH;

/// g⁽ⁿ⁾(z)/n! for n = 0..=5 from g and z alone: g' = g(g − z) (the closed form of (2.8))
/// gives g⁽²⁾ = g'(2g − z) − g, g⁽³⁾ = g⁽²⁾(2g − z) + 2g'² − 2g',
/// g⁽⁴⁾ = g⁽³⁾(2g − z) + g⁽²⁾(6g' − 3), g⁽⁵⁾ = g⁽⁴⁾(2g − z) + g⁽³⁾(8g' − 4) + 6(g⁽²⁾)².
/// All zero where g is flushed to 0.
#[inline(always)]
fn taylor_lanes<V: Lanes>(g: V, z: V) -> [V; 6] {
    let two = V::splat(2.0);
    let s = two * g - z;
    let g1 = g * (g - z);
    let g2 = g1 * s - g;
    let g3 = g2 * s + two * g1 * g1 - two * g1;
    let g4 = g3 * s + g2 * (V::splat(6.0) * g1 - V::splat(3.0));
    let g5 = g4 * s + g3 * (V::splat(8.0) * g1 - V::splat(4.0)) + V::splat(6.0) * g2 * g2;
    [
        g,
        g1,
        g2 * V::splat(0.5),
        g3 * V::splat(1.0 / 6.0),
        g4 * V::splat(1.0 / 24.0),
        g5 * V::splat(1.0 / 120.0),
    ]
}

/// Σ c_n hⁿ.
#[inline(always)]
fn horner_lanes<V: Lanes>(c: &[V; 6], h: V) -> V {
    c[0] + h * (c[1] + h * (c[2] + h * (c[3] + h * (c[4] + h * c[5]))))
}

/// The `MAX_LANES` partial sums of a lane sweep (cell index modulo `MAX_LANES`, held in
/// `MAX_LANES / V::N` registers) added in one fixed order, whatever the width.
#[inline(always)]
fn combine_partial_sums<V: Lanes>(acc: &[V; 2]) -> f64 {
    let mut s = [0.0; MAX_LANES];
    for (r, v) in acc.iter().take(MAX_LANES / V::N).enumerate() {
        s[r * V::N..(r + 1) * V::N].copy_from_slice(&v.to_array()[..V::N]);
    }
    ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
}

/// min(v, 1) per lane as x86's `minpd(v, 1)`: v < 1 ? v : 1 (v is never NaN here).
#[inline(always)]
fn min_one<V: Lanes>(v: V) -> V {
    let one = V::splat(1.0);
    V::select(v.lt(one), v, one)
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
            z_one: z_where_mills_reaches_one(),
            zp0,
            zm0,
            x: vec![0.0; nc * ni],
            t_x: vec![0.0; nc * ni],
            anchor_p: vec![0.0; nc * ni],
            anchor_m: vec![0.0; nc * ni],
            simd: Simd::detect(),
            taylor: false,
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
        // wells with |z| ≤ −MILLS_FLUSH at E = 0: neither flushed nor far beyond z_one
        let live = k
            .zp0
            .iter()
            .chain(&k.zm0)
            .filter(|z| z.abs() <= -MILLS_FLUSH)
            .count();
        k.taylor = 2 * live >= k.zp0.len() + k.zm0.len();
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

    /// The Newton inverse's sweep at e: one implicit-Euler step of (2.7) for every cell, x₊'
    /// into `t_x`; returns P of (2.5), dP/dE and, when `SRC` is `ANCHOR`, d²P/dE² and the
    /// largest g₊ + g₋ of a cell. Each well's g comes from `SRC`:
    /// - `ANCHOR`: the closed form of (2.6)/(2.8) for every well that is not flushed, kept in
    ///   `anchor_p`/`anchor_m` for the `NEAR` iterates about e_a = e;
    /// - `NEAR`: the anchor's quintic Taylor polynomial in h = z − z_a (no erfcx, no
    ///   exponential), e near e_a (see `inverse_newton` for the radius).
    ///
    /// The cells go by groups of `V::N`, branch-free within a group (a range of the closed
    /// form is evaluated for the whole group when one of its cells is in it). Each lane does
    /// the operations of one cell in scalars, in the same order, and P and dP/dE are summed in
    /// `MAX_LANES` partial sums combined in a fixed order: the result does not depend on the
    /// vector width. An `ANCHOR` sweep agrees
    /// with the scalar `sweep` to rounding (its e^t is `exp_nonpos_lanes`, within an ulp or two
    /// of the library's: tested to 1e-14·P_sat), so the inverse's iterates differ from the
    /// scalar kernel's only within the Newton tolerance, and the forward kernel is untouched.
    #[inline(always)]
    fn lane_sweep<V: Lanes, const SRC: u8>(&mut self, e: f64, e_a: f64, delta: f64) -> LaneSums {
        let n = self.x.len();
        let ke = V::splat(self.kappa * e);
        let ke_a = V::splat(self.kappa * e_a);
        // z₊ = z₊(e_a) − h, z₋ = z₋(e_a) + h
        let h = ke - ke_a;
        let kd = V::splat(self.kappa * delta);
        let delta_v = V::splat(delta);
        let (pr, beta, inv_eta) = (
            V::splat(self.remanence),
            V::splat(self.spread),
            V::splat(self.inv_eta),
        );
        let two_pr = V::splat(2.0 * self.remanence);
        let (zero, one, two) = (V::splat(0.0), V::splat(1.0), V::splat(2.0));
        let flush = V::splat(MILLS_FLUSH);
        let z_one = V::splat(self.z_one);
        let capped = self.capped;
        let snap = V::splat(SNAP);
        let mut p = self.slope * e + self.offset;
        let mut d = self.slope;
        let mut g_max = zero;
        let (mut acc_p, mut acc_d, mut acc_c) = ([zero; 2], [zero; 2], [zero; 2]);
        let kappa = V::splat(self.kappa);
        let mut base = 0;
        while base < n {
            let m = (n - base).min(V::N);
            let cells = base..base + m;
            // a group past the last cell is padded with weightless cells, both wells flushed
            let load = |s: &[f64], pad: f64| {
                if m == V::N {
                    V::load(&s[base..base + V::N])
                } else {
                    let mut a = [pad; MAX_LANES];
                    a[..m].copy_from_slice(&s[base..base + m]);
                    V::load(&a)
                }
            };
            let zp = load(&self.zp0, PAD_Z) - ke;
            let zm = load(&self.zm0, PAD_Z) + ke;
            let (zp, zm) = if m == V::N {
                (zp, zm)
            } else {
                let mut a = [PAD_Z; MAX_LANES];
                let mut b = [PAD_Z; MAX_LANES];
                a[..m].copy_from_slice(&zp.to_array()[..m]);
                b[..m].copy_from_slice(&zm.to_array()[..m]);
                (V::load(&a), V::load(&b))
            };
            let x = load(&self.x, 0.0);
            let w = load(&self.grid.w, 0.0);
            let live_p = zp.ge(flush);
            let live_m = zm.ge(flush);
            // a capped well beyond z_one has the rate 1/τ whatever its g
            let (far_p, far_m) = if capped {
                (zp.ge(z_one), zm.ge(z_one))
            } else {
                (V::none(), V::none())
            };
            let (mut gp, mut gm) = (zero, zero);
            // wells capped by their z alone, whatever their g
            let (forced_p, forced_m);
            match SRC {
                ANCHOR => {
                    if V::any(live_p) {
                        gp = inverse_mills_lanes(zp);
                    }
                    if V::any(live_m) {
                        gm = inverse_mills_lanes(zm);
                    }
                    // A capped well beyond z_one whose fraction is 0 is marked NaN in the
                    // anchor: the `NEAR` iterates take its g from the closed form, as the
                    // scalar `sweep` does, rather than from a Taylor polynomial.
                    forced_p = V::and(far_p, x.le(zero));
                    forced_m = V::and(far_m, x.ge(one));
                    let nan = V::splat(f64::NAN);
                    let (ap, am) = (V::select(forced_p, nan, gp), V::select(forced_m, nan, gm));
                    if m == V::N {
                        ap.store(&mut self.anchor_p[cells.clone()]);
                        am.store(&mut self.anchor_m[cells.clone()]);
                    } else {
                        self.anchor_p[cells.clone()].copy_from_slice(&ap.to_array()[..m]);
                        self.anchor_m[cells.clone()].copy_from_slice(&am.to_array()[..m]);
                    }
                    // a marked g bounds as g(z) < (z + √(z² + 8))/2 < z + 1.5 (z ≥ z_one > 0)
                    let bp = V::select(forced_p, zp + V::splat(1.5), gp);
                    let bm = V::select(forced_m, zm + V::splat(1.5), gm);
                    g_max = g_max.max(bp + bm);
                }
                _ => {
                    let ga_p = load(&self.anchor_p, 0.0);
                    let ga_m = load(&self.anchor_m, 0.0);
                    let za_p = load(&self.zp0, PAD_Z) - ke_a;
                    let za_m = load(&self.zm0, PAD_Z) + ke_a;
                    // a flushed anchor stays 0 (g < 1e-34 within the radius): its
                    // polynomial is 0; a marked one (NaN) gives 0 here, replaced below
                    gp = horner_lanes(&taylor_lanes(ga_p, za_p), -h).max(zero);
                    gm = horner_lanes(&taylor_lanes(ga_m, za_m), h).max(zero);
                    let (mark_p, mark_m) = (ga_p.ne(ga_p), ga_m.ne(ga_m));
                    if V::any(mark_p) {
                        gp = V::select(mark_p, inverse_mills_lanes(zp), gp);
                    }
                    if V::any(mark_m) {
                        gm = V::select(mark_m, inverse_mills_lanes(zm), gm);
                    }
                    forced_p = V::and(mark_p, far_p);
                    forced_m = V::and(mark_m, far_m);
                }
            }
            // rate factors r and dr/dz of `well`
            let (cap_p, cap_m) = if capped {
                (V::or(forced_p, gp.ge(one)), V::or(forced_m, gm.ge(one)))
            } else {
                (V::none(), V::none())
            };
            let rp = V::select(cap_p, one, gp);
            let rm = V::select(cap_m, one, gm);
            let drp = V::select(cap_p, zero, gp * (gp - zp));
            let drm = V::select(cap_m, zero, gm * (gm - zm));
            // `step_fraction`
            let inv = one / (one + delta_v * (rp + rm));
            let up = (x + delta_v * rm) * inv;
            let down = (one - x + delta_v * rp) * inv;
            let xn = V::select(
                down.lt(snap),
                one,
                V::select(up.lt(snap), zero, min_one(up)),
            );
            let yn = one - xn;
            let dx = kd * (drm * yn + xn * drp) * inv;
            if m == V::N {
                xn.store(&mut self.t_x[cells]);
            } else {
                self.t_x[cells].copy_from_slice(&xn.to_array()[..m]);
            }
            // Every g here is finite (0 where flushed), so a term whose fraction or dx is 0 is
            // 0 (and adds nothing) without the scalar sweep's tests.
            let up = xn * (pr + beta * gp);
            let down = yn * (pr + beta * gm);
            let jump = dx * (two_pr + beta * (gp + gm));
            // d⟨P±⟩/dE = (1 − g'(z±))/η, g' = g(g − z); the 1/η part is in `slope`
            let slope_p = xn * gp * (gp - zp) * inv_eta;
            let slope_m = yn * gm * (gm - zm) * inv_eta;
            // Summed into `MAX_LANES` partial sums by cell index modulo `MAX_LANES` (a type of
            // fewer lanes alternates between registers): the same additions at any width, and
            // no chain of one scalar addition per cell. Padded lanes add w = 0 times a finite
            // value, +0, which leaves a partial sum unchanged.
            let slot = (base / V::N) % (MAX_LANES / V::N);
            acc_p[slot] = acc_p[slot] + w * (up - down);
            acc_d[slot] = acc_d[slot] + w * (jump - slope_p - slope_m);
            if SRC == ANCHOR {
                // d²/dE² of the cell's relay, for the inverse's Halley step. With
                // g'' = g'(2g − z) − g, the rates' r'' (0 where capped), dz±/dE = ∓κ and
                // D = 1 + Δ(r₊ + r₋): x₊'' = (κ²Δ(r₋''y − x r₊'') − 2x₊'κΔ(r₋' − r₊'))/D, and
                // (x A₊ − y A₋)'' = x₊''(A₊ + A₋) + 2x₊'(A₊' + A₋') + x A₊'' − y A₋'' with
                // A± = P_R + βg(z±) of (2.6), A₊' = −g'(z₊)/η, A₋' = g'(z₋)/η, A±'' = κg''(z±)/η.
                // (The snap of `step_fraction` is not differentiated: the step only proposes
                // an iterate, which is then evaluated like any other.)
                let (g1p, g1m) = (gp * (gp - zp), gm * (gm - zm));
                let g2p = g1p * (two * gp - zp) - gp;
                let g2m = g1m * (two * gm - zm) - gm;
                let ddrp = V::select(cap_p, zero, g2p);
                let ddrm = V::select(cap_m, zero, g2m);
                let dxx =
                    (kappa * kd * (ddrm * yn - xn * ddrp) - two * dx * kd * (drm - drp)) * inv;
                let curv = dxx * (two_pr + beta * (gp + gm))
                    + two * dx * (g1m - g1p) * inv_eta
                    + kappa * inv_eta * (xn * g2p - yn * g2m);
                acc_c[slot] = acc_c[slot] + w * curv;
            }
            base += V::N;
        }
        p += combine_partial_sums::<V>(&acc_p);
        d += combine_partial_sums::<V>(&acc_d);
        let g_max = g_max.to_array();
        LaneSums {
            p,
            slope: d,
            curvature: combine_partial_sums::<V>(&acc_c),
            g_sum_max: g_max[..V::N].iter().fold(0.0, |a, &b| f64::max(a, b)),
        }
    }

    /// `lane_sweep` in AVX2 registers.
    ///
    /// # Safety
    /// The processor must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn lane_sweep_avx2<const SRC: u8>(&mut self, e: f64, e_a: f64, delta: f64) -> LaneSums {
        self.lane_sweep::<Avx2, SRC>(e, e_a, delta)
    }

    /// `lane_sweep` in AVX-512 registers.
    ///
    /// # Safety
    /// The processor must support AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn lane_sweep_avx512<const SRC: u8>(
        &mut self,
        e: f64,
        e_a: f64,
        delta: f64,
    ) -> LaneSums {
        self.lane_sweep::<Avx512, SRC>(e, e_a, delta)
    }

    /// `lane_sweep` in the widest registers the processor has (AVX-512, AVX2), else in
    /// scalars: the same bits either way.
    fn newton_sweep<const SRC: u8>(&mut self, e: f64, e_a: f64, delta: f64) -> LaneSums {
        match self.simd {
            // SAFETY: `simd` is `Avx512` only where the processor reports AVX-512F.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { self.lane_sweep_avx512::<SRC>(e, e_a, delta) },
            // SAFETY: `simd` is `Avx2` only where the processor reports AVX2.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { self.lane_sweep_avx2::<SRC>(e, e_a, delta) },
            _ => self.lane_sweep::<Scalar, SRC>(e, e_a, delta),
        }
    }

    /// Bracketed, safeguarded Newton on the one-step map, committed. Returns (field, saturated).
    ///
    /// The first iterate is evaluated exactly (the anchor); later iterates within a radius of
    /// it reuse the anchor's quintic Taylor expansion of each g in z. Its remainder is
    /// |g⁽⁶⁾|·h⁶/720 with sup|g⁽⁶⁾| < 0.88, and an error δ in one g moves a cell's relay by at
    /// most δ·(β + 2Δ(2P_R + β(g₊ + g₋))) (β through ⟨P±⟩ of (2.6), the rest through x₊' of
    /// (2.7), whose partial derivatives in the rates are at most Δ = dt/τ). So the radius
    /// h⁶ ≤ 720·budget/(mass·that factor) keeps every iterate's P, and the committed state's,
    /// within `TAYLOR_BUDGET`·P_sat of the exact kernel. An iterate outside it is a new anchor.
    /// Without `taylor` (a narrow well spread) every iterate is an exact lazy `sweep`.
    ///
    /// The step from an anchor is Halley's, on the anchor sweep's exact d²P/dE²: the first
    /// iterate's error is the largest of the call (the targets jump by much more than the
    /// Taylor radius from one period to the next), and cubic convergence from it usually leaves
    /// one Taylor iterate to confirm the root instead of two. The step only proposes iterates;
    /// each is evaluated and bracketed as a Newton iterate is, so convergence is not at stake.
    pub fn inverse_newton(&mut self, target: f64, dt: f64, e_max: f64, tol: f64) -> (f64, bool) {
        let delta = dt / self.tau;
        let mass = self.slope / self.inv_eta;
        // P_sat = mass·(P_R + E_max/η), as Hem::saturation_scale
        let budget = TAYLOR_BUDGET * mass * (self.remanence + e_max * self.inv_eta);
        let (mut lo, mut hi) = (-e_max, e_max);
        let (mut lo_done, mut hi_done) = (false, false);
        let mut e = self.initial_guess(target).clamp(lo, hi);
        let mut last_d = 0.0;
        let mut anchor = f64::NAN;
        let mut radius = 0.0;
        let (e, p, saturated) = loop {
            let h = self.kappa * (e - anchor);
            // d²P/dE² where the sweep gives it (0: a Newton step)
            let (p, d, c) = if !self.taylor {
                // most wells flushed or far beyond z_one: the scalar sweep skips their g cell
                // by cell, which groups of lanes cannot
                let (p, d) = self.sweep::<true, true>(e, delta);
                (p, d, 0.0)
            } else if h.abs() <= radius {
                let s = self.newton_sweep::<NEAR>(e, anchor, delta);
                (s.p, s.slope, 0.0)
            } else {
                let s = self.newton_sweep::<ANCHOR>(e, e, delta);
                anchor = e;
                let gain = mass
                    * (self.spread
                        + 2.0 * delta * (2.0 * self.remanence + self.spread * s.g_sum_max));
                radius = (720.0 * budget / gain).powf(1.0 / 6.0);
                (s.p, s.slope, s.curvature)
            };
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
            // Halley's step where the curvature is known (the anchor, usually the first
            // iterate, whose error is largest: cubic rather than quadratic convergence saves
            // an iterate), unless its correction to Newton's is large (far from the root)
            let newton = -f / d;
            let halley = 0.5 * c * newton / d;
            let step = if halley.abs() <= 0.5 {
                newton / (1.0 + halley)
            } else {
                newton
            };
            let mut next = e + step;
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
        self.commit_inverse(e, p, saturated, last_d);
        (e, saturated)
    }

    /// Applies an inverse's solution: the stepped fractions in `t_x`, the field, P and the warm
    /// start of the next call.
    fn commit_inverse(&mut self, e: f64, p: f64, saturated: bool, last_d: f64) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hem::params::{KernelKind, ThermalParams};

    /// The kernel and its Newton inverse as they were before the Taylor iterates and the
    /// rearranged inverse Mills ratio, kept verbatim as the reference the fast path must match.
    mod reference {
        use super::super::*;
        use crate::hem::special::inverse_mills_erfcx as inverse_mills;

        fn well(k: &ThermalKernel, z: f64) -> (f64, f64, f64) {
            if z < MILLS_FLUSH {
                (0.0, 0.0, 0.0)
            } else if k.capped && z >= k.z_one {
                (f64::NAN, 1.0, 0.0)
            } else {
                let g = inverse_mills(z);
                if k.capped && g >= 1.0 {
                    (g, 1.0, 0.0)
                } else {
                    (g, g, g * (g - z))
                }
            }
        }

        /// One implicit-Euler step of every cell from `x` at field e into `out`: (P, dP/dE).
        pub fn sweep(
            k: &ThermalKernel,
            x: &[f64],
            e: f64,
            delta: f64,
            out: &mut [f64],
        ) -> (f64, f64) {
            let ke = k.kappa * e;
            let mut p = k.slope * e + k.offset;
            let mut d = k.slope;
            let two_pr = 2.0 * k.remanence;
            for i in 0..x.len() {
                let zp = k.zp0[i] - ke;
                let zm = k.zm0[i] + ke;
                let (gp, rp, drp) = well(k, zp);
                let (gm, rm, drm) = well(k, zm);
                let (xn, inv) = ThermalKernel::step_fraction(x[i], rp, rm, delta);
                out[i] = xn;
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
                let w = k.grid.w[i];
                p += w * k.relay(xn, gp, gm);
                let dx = k.kappa * delta * (drm * yn + xn * drp) * inv;
                let mut dd = 0.0;
                if dx != 0.0 {
                    let gp = if gp.is_nan() { inverse_mills(zp) } else { gp };
                    let gm = if gm.is_nan() { inverse_mills(zm) } else { gm };
                    dd += dx * (two_pr + k.spread * (gp + gm));
                }
                if xn != 0.0 {
                    dd -= xn * gp * (gp - zp) * k.inv_eta;
                }
                if yn != 0.0 {
                    dd -= yn * gm * (gm - zm) * k.inv_eta;
                }
                d += w * dd;
            }
            (p, d)
        }

        /// The Newton inverse with an exact sweep at every iterate.
        pub fn inverse_newton(
            k: &mut ThermalKernel,
            target: f64,
            dt: f64,
            e_max: f64,
            tol: f64,
        ) -> (f64, bool, usize) {
            let delta = dt / k.tau;
            let (mut lo, mut hi) = (-e_max, e_max);
            let (mut lo_done, mut hi_done) = (false, false);
            let mut e = k.initial_guess(target).clamp(lo, hi);
            let mut last_d = 0.0;
            let mut out = vec![0.0; k.x.len()];
            let mut sweeps = 0;
            let (e, p, saturated) = loop {
                sweeps += 1;
                let (p, d) = sweep(k, &k.x, e, delta, &mut out);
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
                if next == e || hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(lo.abs()) {
                    break (e, p, false);
                }
                e = next;
            };
            k.t_x.copy_from_slice(&out);
            k.commit_inverse(e, p, saturated, last_d);
            (e, saturated, sweeps)
        }
    }

    fn params(n: usize, spread: f64, tau: f64, rate: RateBeyondCoercive) -> ActuatorParams {
        let mut p = ActuatorParams::table_2_1();
        p.kernel = KernelKind::Thermal;
        // an odd n: one point per interval (n² cells leave a part-filled group of lanes)
        let ppi = 2 - n % 2;
        p.quadrature.points_per_interval = ppi;
        p.quadrature.coercive_intervals = n / ppi;
        p.quadrature.interaction_intervals = n / ppi;
        p.thermal = Some(ThermalParams {
            temperature: None,
            volume: None,
            well_spread: Some(spread),
            relaxation_time: tau,
            rate_beyond_coercive: rate,
        });
        p
    }

    /// Target sequences like the benches': a slow sine, a fast one, a reversal at every step
    /// on a slow carrier, decaying minor loops, and a sine beyond the reach (deep saturation)
    /// that then jumps back to 0.
    fn trajectories(reach: f64) -> Vec<(&'static str, Vec<f64>)> {
        let tau = 2.0 * std::f64::consts::PI;
        let sine = |amp: f64, per: usize, n: usize| -> Vec<f64> {
            (0..n)
                .map(|k| amp * (tau * k as f64 / per as f64).sin())
                .collect()
        };
        let reversals = (0..1000)
            .map(|k| {
                let zig = if k % 2 == 0 { 1.0 } else { -1.0 };
                reach * (0.6 * (tau * k as f64 / 500.0).sin() + 0.02 * zig)
            })
            .collect();
        let minor = (0..1200)
            .map(|k| {
                let a = 0.9 * reach * (-(k as f64) / 400.0).exp();
                let ph = (k % 40) as f64 / 40.0;
                a * (1.0 - 4.0 * (ph - 0.5).abs())
            })
            .collect();
        let mut deep = sine(1.5 * reach, 50, 300);
        deep.extend(std::iter::repeat_n(0.0, 20));
        vec![
            ("slow sine", sine(0.8 * reach, 1000, 2000)),
            ("fast sine", sine(0.9 * reach, 16, 320)),
            ("reversals", reversals),
            ("minor loops", minor),
            ("deep saturation", deep),
        ]
    }

    /// The Newton inverse with Taylor iterates, the rearranged g and the lanes' exponential
    /// gives the polarization of the reference kernel (exact sweeps, g = √(2/π)/erfcx) to
    /// 1e-12·P_sat, and meets the same residual tolerance (its iterates, and so the field it
    /// stops at, may differ from the reference's within that tolerance), on control-rate trajectories in both regimes the benches time:
    /// a narrow well spread (most cells flushed or capped, `hysteron bench`'s criterion bench)
    /// and a wide one (every cell switching, the `hysteron bench` compute default).
    #[test]
    fn fast_newton_matches_the_reference_kernel() {
        let capped = RateBeyondCoercive::Capped;
        let extended = RateBeyondCoercive::Extended;
        let wide = 0.05 * 0.045;
        let cases = [
            (8, 2e-5, 1e-6, 1e-3, capped),
            (32, 2e-5, 1e-6, 1e-3, capped),
            (8, wide, 1e-5, 1e-3, capped),
            (32, wide, 1e-5, 1e-3, capped),
            (8, wide, 1e-5, 1e-4, capped),
            (32, wide, 1e-5, 1e-4, capped),
            (8, 2e-5, 1e-3, 1e-3, extended),
            (8, wide, 1e-5, 1e-4, extended),
            // partly flushed and capped wells along the run
            (32, 5e-4, 1e-6, 1e-3, capped),
            (8, 5e-4, 1e-4, 1e-3, extended),
            // 81 cells: the last group of lanes is part padding
            (9, wide, 1e-5, 1e-3, capped),
            (9, 5e-4, 1e-6, 1e-3, capped),
        ];
        let mut worst_all: f64 = 0.0;
        // each case with the sweep its parameters choose and with the other one
        for ((n, spread, tau, dt, rate), flip) in
            cases.into_iter().flat_map(|c| [(c, false), (c, true)])
        {
            let p = params(n, spread, tau, rate);
            let mut fresh = ThermalKernel::new(&p);
            fresh.taylor ^= flip;
            let e_max = p.field_max;
            let mass: f64 = fresh.grid.w.iter().sum();
            let p_sat = mass * (p.remanence + e_max / p.reciprocal_slope);
            let tol = p.newton_tolerance * p_sat;
            let delta = dt / tau;
            let reach = fresh.evaluate(e_max, dt).min(-fresh.evaluate(-e_max, dt));
            for (name, targets) in trajectories(reach) {
                let mut k = fresh.clone();
                let mut r = fresh.clone();
                let mut x_ref = fresh.x.clone();
                let mut out = vec![0.0; fresh.x.len()];
                let (mut step_dp, mut traj_dp): (f64, f64) = (0.0, 0.0);
                let (mut res_new, mut res_ref): (f64, f64) = (0.0, 0.0);
                let mut ref_sweeps = 0;
                for &t in &targets {
                    let x0 = k.x.clone();
                    let (e, sat) = k.inverse_newton(t, dt, e_max, tol);
                    // bracketed: never fails, never leaves [−E_max, E_max]
                    assert!(e.abs() <= e_max && k.pol.is_finite(), "{name}: field {e}");
                    // the reference kernel from the same state at the field chosen
                    let (pr, _) = reference::sweep(&k, &x0, e, delta, &mut out);
                    step_dp = step_dp.max((k.pol - pr).abs());
                    let dx = out.iter().zip(&k.x).map(|(a, b)| (a - b).abs());
                    assert!(dx.fold(0.0, f64::max) <= 1e-12, "{name}: states differ");
                    // the reference kernel driven along the same fields from the start
                    let (pt, _) = reference::sweep(&k, &x_ref, e, delta, &mut out);
                    x_ref.copy_from_slice(&out);
                    traj_dp = traj_dp.max((k.pol - pt).abs());
                    let (_, rsat, s) = reference::inverse_newton(&mut r, t, dt, e_max, tol);
                    ref_sweeps += s;
                    if !sat {
                        res_new = res_new.max((k.pol - t).abs());
                    }
                    if !rsat {
                        res_ref = res_ref.max((r.pol - t).abs());
                    }
                    assert_eq!(sat, rsat, "{name}: saturation differs at target {t}");
                }
                println!(
                    "{n}x{n} β {spread:e} τ {tau:e} dt {dt:e} {rate:?} {name} (Taylor iterates: {}): \
                     max |ΔP|/P_sat \
                     one step {:.2e}, along the run {:.2e}; worst residual/P_sat {:.2e} \
                     (reference {:.2e}, {:.2} exact sweeps per call)",
                    fresh.taylor,
                    step_dp / p_sat,
                    traj_dp / p_sat,
                    res_new / p_sat,
                    res_ref / p_sat,
                    ref_sweeps as f64 / targets.len() as f64,
                );
                assert!(step_dp <= 1e-12 * p_sat, "{name}: {step_dp:e}");
                assert!(traj_dp <= 1e-12 * p_sat, "{name}: {traj_dp:e}");
                assert!(res_new <= tol, "{name}: residual {res_new:e} > {tol:e}");
                worst_all = worst_all.max(step_dp.max(traj_dp) / p_sat);
            }
        }
        println!("max |ΔP|/P_sat over all cases: {worst_all:.3e}");
    }

    /// An exact lane sweep (`ANCHOR`) gives the scalar `sweep`'s P to 1e-14·P_sat, its dP/dE
    /// to 1e-9 relative and every stepped fraction to 1e-14, along runs that switch,
    /// saturate and creep (the two differ only by the lanes' exponential, an ulp or two).
    #[test]
    fn exact_lane_sweeps_match_the_scalar_sweep() {
        let wide = 0.05 * 0.045;
        for (n, spread, tau, rate) in [
            (8, 2e-5, 1e-6, RateBeyondCoercive::Capped),
            (9, wide, 1e-5, RateBeyondCoercive::Capped),
            (16, wide, 1e-2, RateBeyondCoercive::Capped),
            (7, 5e-4, 1e-4, RateBeyondCoercive::Extended),
        ] {
            let p = params(n, spread, tau, rate);
            let mut k = ThermalKernel::new(&p);
            let mass: f64 = k.grid.w.iter().sum();
            let p_sat = mass * (p.remanence + p.field_max / p.reciprocal_slope);
            let (mut worst_p, mut worst_d, mut worst_x): (f64, f64, f64) = (0.0, 0.0, 0.0);
            for simd in Simd::available() {
                k.simd = simd;
                for i in 0..400 {
                    let e = 1.5 * p.field_max * (i as f64 * 0.037).sin() * (i as f64 * 0.011).cos();
                    let delta = 1e-3 / tau;
                    let (ps, ds) = k.sweep::<true, true>(e, delta);
                    let xs = k.t_x.clone();
                    let LaneSums {
                        p: pl, slope: dl, ..
                    } = k.newton_sweep::<ANCHOR>(e, e, delta);
                    worst_p = worst_p.max((pl - ps).abs() / p_sat);
                    worst_d = worst_d.max((dl - ds).abs() / ds.abs());
                    let dx = xs.iter().zip(&k.t_x).map(|(a, b)| (a - b).abs());
                    worst_x = worst_x.max(dx.fold(0.0, f64::max));
                    // move on along the run (the scalar sweep's fractions)
                    k.forward(e, 1e-3);
                }
            }
            println!(
                "{n}x{n} β {spread:e}: |ΔP|/P_sat {worst_p:.2e}, dP/dE {worst_d:.2e} relative, \
                 fractions {worst_x:.2e}"
            );
            assert!(worst_p <= 1e-14, "{n} {spread}: P {worst_p:e}");
            assert!(worst_d <= 1e-9, "{n} {spread}: dP/dE {worst_d:e}");
            assert!(worst_x <= 1e-14, "{n} {spread}: fractions {worst_x:e}");
        }
    }

    /// The anchor sweep's d²P/dE², which only proposes Halley's iterate, is the derivative of
    /// its dP/dE: against a central difference of the exact sweep's dP/dE, away from the kinks
    /// (a capped rate reaching 1/τ, a fraction snapping to 0 or 1) where it has none.
    #[test]
    fn anchor_curvature_is_the_derivative_of_the_slope() {
        let wide = 0.05 * 0.045;
        for (n, tau, rate) in [
            (8, 1e-5, RateBeyondCoercive::Capped),
            (16, 1e-2, RateBeyondCoercive::Capped),
            (7, 1e-4, RateBeyondCoercive::Extended),
        ] {
            let p = params(n, wide, tau, rate);
            let mut k = ThermalKernel::new(&p);
            let delta = 1e-3 / tau;
            let (mut checked, mut worst): (usize, f64) = (0, 0.0);
            for i in 0..200 {
                let e = p.field_max * (i as f64 * 0.037).sin();
                let c = k.newton_sweep::<ANCHOR>(e, e, delta).curvature;
                let step = 1e-4 * p.field_max;
                let (_, d_hi) = k.sweep::<false, true>(e + step, delta);
                let (_, d_lo) = k.sweep::<false, true>(e - step, delta);
                let (_, d_hi2) = k.sweep::<false, true>(e + 0.5 * step, delta);
                let (_, d_lo2) = k.sweep::<false, true>(e - 0.5 * step, delta);
                let fd = (d_hi - d_lo) / (2.0 * step);
                let fd2 = (d_hi2 - d_lo2) / step;
                // the difference quotient is smooth here when halving the step barely moves it
                let scale = fd.abs().max(k.slope / p.field_max);
                if (fd - fd2).abs() <= 1e-4 * scale {
                    checked += 1;
                    worst = worst.max((c - fd2).abs() / scale);
                }
                k.forward(e, 1e-3);
            }
            println!("{n}x{n} τ {tau:e}: {checked} fields checked, worst {worst:.2e}");
            assert!(checked >= 100, "{n}: only {checked} smooth fields");
            assert!(worst <= 1e-3, "{n} τ {tau:e}: curvature off by {worst:e}");
        }
    }

    /// The lane sweeps give the same bits in AVX-512 and AVX2 registers as in scalars: the
    /// committed fields and states of a run agree exactly, so a model inverts the same on any
    /// x86-64.
    #[test]
    fn vector_and_scalar_sweeps_agree_bit_for_bit() {
        let capped = RateBeyondCoercive::Capped;
        let wide = 0.05 * 0.045;
        for (n, spread, tau, rate) in [
            (8, 2e-5, 1e-6, capped),
            (32, 2e-5, 1e-6, capped),
            (8, wide, 1e-5, capped),
            (9, wide, 1e-5, capped),
            (7, 5e-4, 1e-4, RateBeyondCoercive::Extended),
        ] {
            let p = params(n, spread, tau, rate);
            let fresh = ThermalKernel::new(&p);
            let vectors: Vec<Simd> = Simd::available()
                .into_iter()
                .filter(|s| *s != Simd::Scalar)
                .collect();
            if vectors.is_empty() {
                println!("no AVX2 or AVX-512 here: nothing to compare");
                return;
            }
            let tol = p.newton_tolerance * 0.05;
            let reach = fresh.evaluate(p.field_max, 1e-3);
            for (name, targets) in vectors
                .into_iter()
                .flat_map(|simd| trajectories(reach).into_iter().map(move |t| (simd, t)))
                .map(|(simd, (name, t))| ((simd, name), t))
            {
                let mut v = fresh.clone();
                v.simd = name.0;
                let mut s = fresh.clone();
                s.simd = Simd::Scalar;
                for &t in targets.iter().take(300) {
                    let a = v.inverse_newton(t, 1e-3, p.field_max, tol);
                    let b = s.inverse_newton(t, 1e-3, p.field_max, tol);
                    assert_eq!(a.0.to_bits(), b.0.to_bits(), "{n} {spread} {name:?}: field");
                    assert_eq!(v.pol.to_bits(), s.pol.to_bits(), "{n} {spread} {name:?}: P");
                    assert!(v
                        .x
                        .iter()
                        .zip(&s.x)
                        .all(|(a, b)| a.to_bits() == b.to_bits()));
                }
            }
        }
    }
}
