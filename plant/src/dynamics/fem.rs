//! The finite-element rod (3.12): M ẅ + C_D ẇ + K w = F_p(E) b + f_d, with N linear elements
//! (3.9)–(3.11) on [0, L], fixed at x = 0, and the tip mass, spring and damper of (3.7) at
//! x = L, assembled as in Appendix A. The output is the tip displacement w_N = w(t, L).
//!
//! Readings of the text (where it disagrees with itself):
//! - Appendix A adds m_L, c_L, k_L where "i = N or j = N"; the variational form (3.8) puts
//!   them on φ_N(L)·φ_N(L) only, so they go on the (N, N) entry alone.
//! - (3.5)/(3.8) print +F_p inside N_tot, which would make the force act with a minus sign;
//!   (3.3) (σ = Y^P ε + c_D ε̇ − h1(P−P^τ) − …), Appendix A and the lumped (3.13) all have
//!   +F_p on the right-hand side, so b enters with a plus: [b]_i = ∫φ_i' dx = δ_iN.
//! - Appendix A integrates the load against φ_i ([f_d]_i = ∫ F_d φ_i dx, a distributed load),
//!   while (3.8) integrates it against φ_i' like F_p (a tip force). Both are offered; the
//!   distributed load q = F_d / L has the resultant F_d (the clamp takes the share h/(2L) of
//!   node 0), so the two agree in total force.
//!
//! Time stepping: Kelvin–Voigt damping (C_D ∝ K) makes the upper modes overdamped, with real
//! eigenvalues up to ≈ −c_D ω_N²/Y^P, far beyond 1/Δt. Implicit Euler (L-stable) kills them in
//! a step; the trapezoid maps them close to −1, so a step in the input leaves a slowly
//! decaying, sign-alternating residue (visible in ẇ) unless Δt is small — keep more substeps
//! for the FE rod than for the lumped one.
//!
//! ```
//! use plant::dynamics::{fem::{FemRod, LoadDistribution}, rod::RodParams};
//! let rod = RodParams::default();
//! let fe = FemRod::new(&rod, 8, LoadDistribution::Distributed).unwrap();
//! // Linear elements are nodally exact in statics: the tip stiffness is the lumped k.
//! let k = rod.lumped().k;
//! assert!((fe.static_tip_stiffness() - k).abs() < 1e-9 * k);
//! ```

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::rod::RodParams;
use super::LinearSystem;
use crate::error::ParamError;

/// How the scalar load F_d(t) is spread over the rod.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadDistribution {
    /// Appendix A: [f_d]_i = ∫ (F_d/L) φ_i dx, a uniform line load with resultant F_d.
    #[default]
    Distributed,
    /// (3.8)/(3.13): F_d at the tip, f_d = F_d b.
    Tip,
}

/// Largest element count accepted (the dense 2N×2N propagator costs O(N²) per step).
pub const MAX_ELEMENTS: usize = 512;

/// `[plant.fem]`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FemConfig {
    /// N, the number of linear elements.
    pub elements: usize,
    pub load: LoadDistribution,
}

impl Default for FemConfig {
    fn default() -> Self {
        Self {
            elements: 16,
            load: LoadDistribution::Distributed,
        }
    }
}

impl FemConfig {
    /// Keys in errors are relative to this table.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.elements == 0 || self.elements > MAX_ELEMENTS {
            return Err(ParamError {
                key: "elements".into(),
                value: self.elements.to_string(),
                fix: format!(
                    "give between 1 and {MAX_ELEMENTS} elements (16 is plenty below 10 kHz)"
                ),
            });
        }
        Ok(())
    }
}

/// The assembled matrices of (3.12).
#[derive(Clone, Debug)]
pub struct FemRod {
    pub elements: usize,
    pub mass: DMatrix<f64>,
    pub damping: DMatrix<f64>,
    pub stiffness: DMatrix<f64>,
    /// b of (3.12): the integrated φ_i' multiplying F_p.
    pub input: DVector<f64>,
    /// f_d of (3.12) per unit F_d.
    pub load: DVector<f64>,
}

impl FemRod {
    /// Assembles M, C_D, K, b, f_d for N elements of length h = L/N (Appendix A).
    pub fn new(
        rod: &RodParams,
        elements: usize,
        load: LoadDistribution,
    ) -> Result<Self, ParamError> {
        FemConfig { elements, load }
            .validate()
            .map_err(|e| e.prefixed("fem"))?;
        rod.validate().map_err(|e| e.prefixed("rod"))?;
        let n = elements;
        let h = rod.length / n as f64;
        let a = rod.area;
        // Element integrals of the hat functions (3.9)–(3.10) on one element:
        // ∫ρAφφ = ρAh/6 [[2,1],[1,2]], ∫c_D A φ'φ' = c_D A/h [[1,−1],[−1,1]], same for Y^P.
        let me = rod.density * a * h / 6.0;
        let ce = rod.kelvin_voigt_damping * a / h;
        let ke = rod.youngs_modulus * a / h;
        let mut mass = DMatrix::zeros(n, n);
        let mut damping = DMatrix::zeros(n, n);
        let mut stiffness = DMatrix::zeros(n, n);
        // Element e spans nodes e−1 and e (1-based); node 0 is clamped, w(t,0) = 0, so its
        // row and column are dropped. Global index of node j is j−1.
        for e in 1..=n {
            let nodes = [e as isize - 2, e as isize - 1];
            let local_m = [[2.0 * me, me], [me, 2.0 * me]];
            let local_k = [[1.0, -1.0], [-1.0, 1.0]];
            for (p, &gi) in nodes.iter().enumerate() {
                for (q, &gj) in nodes.iter().enumerate() {
                    if gi < 0 || gj < 0 {
                        continue;
                    }
                    let (i, j) = (gi as usize, gj as usize);
                    mass[(i, j)] += local_m[p][q];
                    damping[(i, j)] += ce * local_k[p][q];
                    stiffness[(i, j)] += ke * local_k[p][q];
                }
            }
        }
        // Tip oscillator of (3.7) on φ_N(L)² = 1 only (see the module note).
        mass[(n - 1, n - 1)] += rod.load_mass;
        damping[(n - 1, n - 1)] += rod.load_damping;
        stiffness[(n - 1, n - 1)] += rod.load_stiffness;
        // [b]_i = ∫φ_i' dx = φ_i(L) − φ_i(0) = δ_iN.
        let mut input = DVector::zeros(n);
        input[n - 1] = 1.0;
        let load_vec = match load {
            LoadDistribution::Tip => input.clone(),
            // ∫ (1/L) φ_i dx = h/L for interior hats, h/(2L) for the half hat φ_N.
            LoadDistribution::Distributed => {
                let mut f = DVector::from_element(n, h / rod.length);
                f[n - 1] = 0.5 * h / rod.length;
                f
            }
        };
        Ok(Self {
            elements: n,
            mass,
            damping,
            stiffness,
            input,
            load: load_vec,
        })
    }

    /// First order form x = [w, ẇ]: A = [[0, I], [−M⁻¹K, −M⁻¹C_D]], input [0; M⁻¹b],
    /// load [0; M⁻¹f_d]. M is symmetric positive definite, so its Cholesky factor is used.
    pub fn system(&self) -> LinearSystem {
        let n = self.elements;
        let chol = self
            .mass
            .clone()
            .cholesky()
            .expect("consistent mass matrix of positive ρ, A, h is positive definite");
        let minv_k = chol.solve(&self.stiffness);
        let minv_c = chol.solve(&self.damping);
        let minv_b = chol.solve(&self.input);
        let minv_f = chol.solve(&self.load);
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        a.view_mut((0, n), (n, n)).fill_with_identity();
        a.view_mut((n, 0), (n, n)).copy_from(&(-minv_k));
        a.view_mut((n, n), (n, n)).copy_from(&(-minv_c));
        let mut input = DVector::zeros(2 * n);
        input.rows_mut(n, n).copy_from(&minv_b);
        let mut load = DVector::zeros(2 * n);
        load.rows_mut(n, n).copy_from(&minv_f);
        LinearSystem {
            a,
            input,
            load,
            position: n - 1,
            velocity: 2 * n - 1,
            mass: Some(self.mass.clone()),
            stiffness: Some(self.stiffness.clone()),
        }
    }

    /// Force per tip displacement under a static tip force: 1 / (K⁻¹ b)_N (N/m).
    pub fn static_tip_stiffness(&self) -> f64 {
        let x = self
            .stiffness
            .clone()
            .lu()
            .solve(&self.input)
            .expect("K of a clamped rod is nonsingular");
        1.0 / x[self.elements - 1]
    }

    /// Undamped natural frequencies √λ (rad/s) of K φ = λ M φ, ascending.
    pub fn natural_frequencies(&self) -> Vec<f64> {
        let l = self
            .mass
            .clone()
            .cholesky()
            .expect("consistent mass matrix is positive definite")
            .l();
        let linv = l.try_inverse().expect("Cholesky factor is invertible");
        let s = &linv * &self.stiffness * linv.transpose();
        let s = (&s + s.transpose()) * 0.5;
        let mut w: Vec<f64> = s
            .symmetric_eigenvalues()
            .iter()
            .map(|&v| v.max(0.0).sqrt())
            .collect();
        w.sort_by(|a, b| a.total_cmp(b));
        w
    }

    /// Lowest undamped natural frequency (rad/s).
    pub fn first_resonance(&self) -> f64 {
        self.natural_frequencies()[0]
    }
}

/// First undamped natural frequency (rad/s) of the continuous rod (3.4)/(3.7) without
/// damping: W = sin βx, β = ω√(ρ/Y^P), and the tip balance Y^P A β cos βL = (m_L ω² − k_L) sin βL.
/// The FE frequencies converge to it from above as N grows.
pub fn continuum_first_resonance(rod: &RodParams) -> f64 {
    let wave_speed = (rod.youngs_modulus / rod.density).sqrt();
    let l = rod.length;
    let ya = rod.youngs_modulus * rod.area;
    // z = βL, ω = z c / L.
    let f = |z: f64| {
        let w = z * wave_speed / l;
        ya * (z / l) * z.cos() - (rod.load_mass * w * w - rod.load_stiffness) * z.sin()
    };
    // f > 0 near z = 0+; the first sign change lies below π (at π/2 without tip mass/spring,
    // below it with a tip mass, above it only by the tip spring's small share).
    let mut lo = 1e-9;
    let mut hi = lo;
    let dz = 1e-4;
    while hi < std::f64::consts::PI {
        let next = hi + dz;
        if f(next) <= 0.0 {
            lo = hi;
            hi = next;
            break;
        }
        hi = next;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi) * wave_speed / l
}
