//! Densities (2.11)–(2.17) turned into quadrature weights.
//!
//! The grid kernels need one weight per cell, w_ij = ν(E_ci, E_Ij)·w_ci·w_Ij of (2.10). The
//! boundary kernel integrates the interaction axis in closed form, so per coercive node it
//! needs the normal components of ν_I: widths σ_b and weights θ̃_ib (one component for the
//! lognormal × normal density, one per interaction basis function for Galerkin).
//!
//! ```
//! use plant::hem::density::lognormal_normal_normalization;
//! // (2.11) with Table 2.1, b a variance: c1·c2 ≈ 6.92e-12 (NOTES erratum 12)
//! let c = lognormal_normal_normalization(1.05e5, 0.3018, 2.1924e11);
//! assert!((c - 6.92e-12).abs() < 0.01e-12);
//! ```

use std::f64::consts::{PI, SQRT_2};

use super::params::DensityParams;

/// c1·c2 that gives (2.11) unit mass: c1 = 1/(2cĒ_c√π·e^{c²}), c2 = 1/√(2πb).
///
/// ∫₀^∞ exp(−[ln(E/Ē)/(2c)]²) dE = Ē∫exp(−u²/(4c²) + u) du = 2cĒ√π·e^{c²}.
pub fn lognormal_normal_normalization(
    coercive_mean: f64,
    coercive_shape: f64,
    interaction_variance: f64,
) -> f64 {
    let c1 = 1.0
        / (2.0
            * coercive_shape
            * coercive_mean
            * PI.sqrt()
            * (coercive_shape * coercive_shape).exp());
    let c2 = 1.0 / (2.0 * PI * interaction_variance).sqrt();
    c1 * c2
}

/// The lognormal/normal basis of (2.15)–(2.16) and its coefficients Θ (6.4).
#[derive(Clone, Debug)]
pub struct GalerkinBasis {
    pub mu_c: f64,
    /// σ_c^a, a = 0..n_c (2.16).
    pub sigma_c: Vec<f64>,
    /// σ_I^b, b = 0..n_I.
    pub sigma_i: Vec<f64>,
    /// Θ_ab, coercive index major.
    pub coefficients: Vec<f64>,
}

/// Widths of (2.16): σ^i = σ − vσ + (2σv/N_σ)·i for i = 0..N_σ. The printed "N_i" is read as
/// N_σ, so the widths span [σ(1 − v), σ(1 + v)] symmetrically; one function uses σ itself.
pub fn basis_widths(sigma: f64, spread: f64, count: usize) -> Vec<f64> {
    if count == 1 {
        return vec![sigma];
    }
    let n = (count - 1) as f64;
    (0..count)
        .map(|i| sigma - spread * sigma + (2.0 * sigma * spread / n) * i as f64)
        .collect()
}

impl GalerkinBasis {
    pub fn from_params(d: &DensityParams) -> Option<GalerkinBasis> {
        let DensityParams::Galerkin {
            coercive_mean,
            coercive_shape,
            interaction_variance,
            coercive_spread,
            interaction_spread,
            coercive_basis,
            interaction_basis,
            coefficients,
        } = d
        else {
            return None;
        };
        let n = coercive_basis * interaction_basis;
        Some(GalerkinBasis {
            mu_c: coercive_mean.ln(),
            sigma_c: basis_widths(SQRT_2 * coercive_shape, *coercive_spread, *coercive_basis),
            sigma_i: basis_widths(
                interaction_variance.sqrt(),
                *interaction_spread,
                *interaction_basis,
            ),
            coefficients: coefficients
                .clone()
                .unwrap_or_else(|| vec![1.0 / n as f64; n]),
        })
    }

    pub fn len(&self) -> usize {
        self.coefficients.len()
    }

    pub fn is_empty(&self) -> bool {
        self.coefficients.is_empty()
    }

    /// φ_a(E_c) of (2.15): unit-mass lognormal.
    pub fn coercive(&self, a: usize, ec: f64) -> f64 {
        let s = self.sigma_c[a];
        let l = ec.ln() - self.mu_c;
        (-l * l / (2.0 * s * s)).exp() / ((2.0 * PI).sqrt() * ec * s)
    }

    /// φ_b(E_I) of (2.15): unit-mass normal, mean 0.
    pub fn interaction(&self, b: usize, ei: f64) -> f64 {
        let s = self.sigma_i[b];
        (-ei * ei / (2.0 * s * s)).exp() / ((2.0 * PI).sqrt() * s)
    }
}

/// Per-node tables of a Galerkin density on a given grid: Φ_a,i = φ_a(E_ci)·w_ci and
/// Ψ_b,j = φ_b(E_Ij)·w_Ij, so that w_ij = Σ_ab Θ_ab Φ_a,i Ψ_b,j is linear in Θ.
#[derive(Clone, Debug)]
pub struct GalerkinTables {
    pub basis: GalerkinBasis,
    pub phi: Vec<f64>,
    pub psi: Vec<f64>,
    pub nc: usize,
    pub ni: usize,
}

impl GalerkinTables {
    pub fn new(basis: GalerkinBasis, ec: &[f64], wc: &[f64], ei: &[f64], wi: &[f64]) -> Self {
        let na = basis.sigma_c.len();
        let nb = basis.sigma_i.len();
        let mut phi = vec![0.0; na * ec.len()];
        for a in 0..na {
            for (i, (&e, &w)) in ec.iter().zip(wc).enumerate() {
                phi[a * ec.len() + i] = basis.coercive(a, e) * w;
            }
        }
        let mut psi = vec![0.0; nb * ei.len()];
        for b in 0..nb {
            for (j, (&e, &w)) in ei.iter().zip(wi).enumerate() {
                psi[b * ei.len() + j] = basis.interaction(b, e) * w;
            }
        }
        GalerkinTables {
            basis,
            phi,
            psi,
            nc: ec.len(),
            ni: ei.len(),
        }
    }

    pub fn n_coercive(&self) -> usize {
        self.basis.sigma_c.len()
    }

    pub fn n_interaction(&self) -> usize {
        self.basis.sigma_i.len()
    }

    /// w_ij for the current coefficients (allocation-free).
    pub fn cell_weights(&self, out: &mut [f64]) {
        let (nc, ni) = (self.nc, self.ni);
        let nb = self.n_interaction();
        out.iter_mut().for_each(|w| *w = 0.0);
        for a in 0..self.n_coercive() {
            for b in 0..nb {
                let th = self.basis.coefficients[a * nb + b];
                if th == 0.0 {
                    continue;
                }
                for i in 0..nc {
                    let f = th * self.phi[a * nc + i];
                    let row = &mut out[i * ni..(i + 1) * ni];
                    for (w, &p) in row.iter_mut().zip(&self.psi[b * ni..(b + 1) * ni]) {
                        *w += f * p;
                    }
                }
            }
        }
    }

    /// θ̃_ib = Σ_a Θ_ab Φ_a,i: the weight of the b-th normal component at coercive node i,
    /// for the boundary kernel (the interaction basis integrates to one over the real line).
    pub fn row_components(&self, out: &mut [f64]) {
        let nb = self.n_interaction();
        for i in 0..self.nc {
            for b in 0..nb {
                let mut s = 0.0;
                for a in 0..self.n_coercive() {
                    s += self.basis.coefficients[a * nb + b] * self.phi[a * self.nc + i];
                }
                out[i * nb + b] = s;
            }
        }
    }
}

/// Cell weights w_ij = ν(E_ci, E_Ij)·w_ci·w_Ij for the non-Galerkin densities.
pub fn cell_weights(d: &DensityParams, ec: &[f64], wc: &[f64], ei: &[f64], wi: &[f64]) -> Vec<f64> {
    let ni = ei.len();
    let mut w = vec![0.0; ec.len() * ni];
    match d {
        DensityParams::LognormalNormal {
            coercive_mean,
            coercive_shape,
            interaction_variance,
            scale,
        } => {
            let c = scale.unwrap_or_else(|| {
                lognormal_normal_normalization(
                    *coercive_mean,
                    *coercive_shape,
                    *interaction_variance,
                )
            });
            for (i, (&e, &we)) in ec.iter().zip(wc).enumerate() {
                let l = (e / coercive_mean).ln() / (2.0 * coercive_shape);
                let nu_c = (-l * l).exp(); // (2.11)
                for (j, (&f, &wf)) in ei.iter().zip(wi).enumerate() {
                    let nu_i = (-f * f / (2.0 * interaction_variance)).exp(); // (2.11), b a variance
                    w[i * ni + j] = c * nu_c * nu_i * we * wf;
                }
            }
        }
        DensityParams::General {
            weights,
            coercive_values,
            interaction_values,
        } => {
            for i in 0..ec.len() {
                for j in 0..ni {
                    let nu = match (weights, coercive_values, interaction_values) {
                        (Some(w), _, _) => w[i * ni + j],
                        (None, Some(c), Some(v)) => c[i] * v[j], // (2.13)
                        _ => 0.0,
                    };
                    w[i * ni + j] = nu * wc[i] * wi[j];
                }
            }
        }
        DensityParams::Galerkin { .. } => {
            let basis = GalerkinBasis::from_params(d).expect("galerkin");
            GalerkinTables::new(basis, ec, wc, ei, wi).cell_weights(&mut w);
        }
    }
    w
}

/// Boundary kernel components for the lognormal × normal density: one normal component of
/// width √b, weight θ̃_i = C·exp(−[ln(E_ci/Ē)/(2c)]²)·w_ci·√(2πb) (the exact interaction mass).
pub fn lognormal_row_weights(d: &DensityParams, ec: &[f64], wc: &[f64]) -> Option<(f64, Vec<f64>)> {
    let DensityParams::LognormalNormal {
        coercive_mean,
        coercive_shape,
        interaction_variance,
        scale,
    } = d
    else {
        return None;
    };
    let c = scale.unwrap_or_else(|| {
        lognormal_normal_normalization(*coercive_mean, *coercive_shape, *interaction_variance)
    });
    let mass_i = (2.0 * PI * interaction_variance).sqrt();
    let w = ec
        .iter()
        .zip(wc)
        .map(|(&e, &we)| {
            let l = (e / coercive_mean).ln() / (2.0 * coercive_shape);
            c * (-l * l).exp() * we * mass_i
        })
        .collect();
    Some((interaction_variance.sqrt(), w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hem::quadrature::composite_gauss_legendre;

    #[test]
    fn lognormal_normalization_integrates_to_one() {
        let (ec, wc) = composite_gauss_legendre(0.0, 3e6, 400, 4);
        let c1c2 = lognormal_normal_normalization(1.05e5, 0.3018, 2.1924e11);
        let c2 = 1.0 / (2.0 * PI * 2.1924e11_f64).sqrt();
        let c1 = c1c2 / c2;
        let m: f64 = ec
            .iter()
            .zip(&wc)
            .map(|(e, w)| {
                let l = (e / 1.05e5_f64).ln() / (2.0 * 0.3018);
                c1 * (-l * l).exp() * w
            })
            .sum();
        assert!((m - 1.0).abs() < 1e-10, "{m}");
    }

    #[test]
    fn widths_span_the_spread() {
        let s = basis_widths(2.0, 0.5, 5);
        assert_eq!(s, vec![1.0, 1.5, 2.0, 2.5, 3.0]);
        assert_eq!(basis_widths(2.0, 0.5, 1), vec![2.0]);
    }

    #[test]
    fn galerkin_basis_has_unit_mass() {
        let d = DensityParams::Galerkin {
            coercive_mean: 1e5,
            coercive_shape: 0.3,
            interaction_variance: 1e10,
            coercive_spread: 0.5,
            interaction_spread: 0.5,
            coercive_basis: 2,
            interaction_basis: 2,
            coefficients: None,
        };
        let b = GalerkinBasis::from_params(&d).unwrap();
        let (ec, wc) = composite_gauss_legendre(0.0, 3e7, 20000, 4);
        let (ei, wi) = composite_gauss_legendre(-1e6, 1e6, 400, 4);
        for a in 0..2 {
            let m: f64 = ec.iter().zip(&wc).map(|(e, w)| b.coercive(a, *e) * w).sum();
            assert!((m - 1.0).abs() < 1e-8, "coercive {a}: {m}");
            let m: f64 = ei
                .iter()
                .zip(&wi)
                .map(|(e, w)| b.interaction(a, *e) * w)
                .sum();
            assert!((m - 1.0).abs() < 1e-8, "interaction {a}: {m}");
        }
    }
}
