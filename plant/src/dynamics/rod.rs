//! The piezoelectric stack as a rod (§3.1): physical parameters (Table 3.1), the
//! electrostrictive force (3.6) and the lumped rod model (3.13)–(3.16) with its linearized
//! input (§3.1.2).
//!
//! ```
//! use plant::dynamics::rod::RodParams;
//! let rod = RodParams::default();               // Table 3.1
//! let lumped = rod.lumped();
//! // (3.14): k = Y^P A / L + k_L
//! assert!((lumped.k - (60e9 * 5.07e-4 / 0.1 + 3.04e6)).abs() < 1e-3);
//! ```

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::{non_negative, positive, LinearSystem};
use crate::error::ParamError;

/// `[plant.rod]`: Table 3.1 ([45]); every field defaults to the table's value.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RodParams {
    /// Y^P, elastic modulus at constant polarization (N/m²).
    pub youngs_modulus: f64,
    /// ρ (kg/m³).
    pub density: f64,
    /// A, cross-section (m²).
    pub area: f64,
    /// L, stack length (m).
    pub length: f64,
    /// c_D, Kelvin–Voigt damping coefficient (N·s/m², printed "Ns/m").
    pub kelvin_voigt_damping: f64,
    /// k_L, stiffness of the restoring spring at the tip (N/m).
    pub load_stiffness: f64,
    /// c_L, damping of the restoring damper at the tip (N·s/m).
    pub load_damping: f64,
    /// m_L, point mass at the tip (kg; the table's 40 g).
    pub load_mass: f64,
    /// h1, piezoelectric coefficient (N/C).
    pub piezoelectric_coefficient: f64,
    /// h2, electrostrictive coefficient (N·m²/C²).
    pub electrostrictive_coefficient: f64,
    /// P^τ, the remanent polarization after poling at 2Ē_c (C/m², §3: 0.206).
    pub poled_polarization: f64,
}

impl Default for RodParams {
    fn default() -> Self {
        Self {
            youngs_modulus: 60e9,
            density: 7.5e3,
            area: 5.07e-4,
            length: 0.1,
            kelvin_voigt_damping: 3.7e6,
            load_stiffness: 3.04e6,
            load_damping: 3.04e2,
            load_mass: 0.040,
            piezoelectric_coefficient: 1.0e6,
            electrostrictive_coefficient: 1.0e3,
            poled_polarization: 0.206,
        }
    }
}

impl RodParams {
    /// Keys in errors are relative to this table (`length`, ...).
    pub fn validate(&self) -> Result<(), ParamError> {
        let k = |f: &str| f.to_string();
        positive(
            &k("youngs_modulus"),
            self.youngs_modulus,
            "Y^P in N/m², Table 3.1: 60e9",
        )?;
        positive(&k("density"), self.density, "ρ in kg/m³, Table 3.1: 7.5e3")?;
        positive(&k("area"), self.area, "A in m², Table 3.1: 5.07e-4")?;
        positive(&k("length"), self.length, "L in m, Table 3.1: 0.1")?;
        non_negative(
            &k("kelvin_voigt_damping"),
            self.kelvin_voigt_damping,
            "c_D, Table 3.1: 3.7e6",
        )?;
        non_negative(
            &k("load_stiffness"),
            self.load_stiffness,
            "k_L in N/m, Table 3.1: 3.04e6",
        )?;
        non_negative(
            &k("load_damping"),
            self.load_damping,
            "c_L in N·s/m, Table 3.1: 304",
        )?;
        non_negative(
            &k("load_mass"),
            self.load_mass,
            "m_L in kg, Table 3.1: 0.04",
        )?;
        for (name, v) in [
            ("piezoelectric_coefficient", self.piezoelectric_coefficient),
            (
                "electrostrictive_coefficient",
                self.electrostrictive_coefficient,
            ),
            ("poled_polarization", self.poled_polarization),
        ] {
            if !v.is_finite() {
                return Err(ParamError {
                    key: k(name),
                    value: v.to_string(),
                    fix: "give a finite number (Table 3.1 / §3)".into(),
                });
            }
        }
        Ok(())
    }

    /// F_p of (3.6): A [h1 (P − P^τ) + h2 (P − P^τ)²] (N).
    pub fn electrostrictive_force(&self, polarization: f64) -> f64 {
        let dp = polarization - self.poled_polarization;
        self.area
            * (self.piezoelectric_coefficient * dp + self.electrostrictive_coefficient * dp * dp)
    }

    /// dF_p/dP at a bias polarization P̄: A [h1 + 2 h2 (P̄ − P^τ)] (N·m²/C), the "b" of the
    /// linearized input B(v) = P(v)[0, b/m] (§3.1.2).
    pub fn force_slope(&self, bias_polarization: f64) -> f64 {
        self.area
            * (self.piezoelectric_coefficient
                + 2.0
                    * self.electrostrictive_coefficient
                    * (bias_polarization - self.poled_polarization))
    }

    /// The tangent of (3.6) at P̄: F_p(P̄) + slope·(P − P̄). The seed writes it P(v)·b; the two
    /// differ by a constant force that only shifts the equilibrium. At P̄ = P^τ it is
    /// A·h1·(P − P^τ), the actuator's `linearized_force` output map.
    pub fn linearized_force(&self, polarization: f64, bias_polarization: f64) -> f64 {
        self.electrostrictive_force(bias_polarization)
            + self.force_slope(bias_polarization) * (polarization - bias_polarization)
    }

    /// (3.14): m = ρAL + m_L (erratum 5: the seed's full rod mass, not the ρAL/3 of a
    /// quarter-wave mode shape), c = c_D A/L + c_L, k = Y^P A/L + k_L.
    pub fn lumped(&self) -> LumpedRod {
        let (a, l) = (self.area, self.length);
        LumpedRod {
            m: self.density * a * l + self.load_mass,
            c: self.kelvin_voigt_damping * a / l + self.load_damping,
            k: self.youngs_modulus * a / l + self.load_stiffness,
        }
    }
}

/// m ẅ_L + c ẇ_L + k w_L = F_p(E) + F_d (3.13).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LumpedRod {
    pub m: f64,
    pub c: f64,
    pub k: f64,
}

impl LumpedRod {
    /// √(k/m) (rad/s).
    pub fn natural_frequency(&self) -> f64 {
        (self.k / self.m).sqrt()
    }

    /// c / (2√(km)).
    pub fn damping_ratio(&self) -> f64 {
        self.c / (2.0 * (self.k * self.m).sqrt())
    }

    /// (3.16): A = [[0,1],[−k/m, −c/m]], B(v) = m⁻¹F_p [0,1], F_d = m⁻¹f_d [0,1].
    pub fn system(&self) -> LinearSystem {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -self.k / self.m, -self.c / self.m]);
        let b = DVector::from_column_slice(&[0.0, 1.0 / self.m]);
        LinearSystem {
            a,
            load: b.clone(),
            input: b,
            position: 0,
            velocity: 1,
            mass: Some(DMatrix::from_element(1, 1, self.m)),
            stiffness: Some(DMatrix::from_element(1, 1, self.k)),
        }
    }
}
