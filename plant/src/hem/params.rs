//! The `[plant.actuator]` table: one serde struct for the plant's actuator, the inverse filter's
//! model (`[controller.inverse]`) and the file of `hysteron model --params FILE`.
//!
//! ```
//! let p: plant::ActuatorParams = toml::from_str(r#"
//!     kernel = "boundary"
//!     remanence = 0.045
//!     reciprocal_slope = 4.0e8
//!     [density]
//!     kind = "lognormal_normal"
//!     coercive_mean = 1.05e5
//!     coercive_shape = 0.3018
//!     interaction_variance = 2.1924e11
//! "#).unwrap();
//! p.validate().unwrap();
//! assert_eq!(p.field_max, 1.8e6);
//! ```

use serde::{Deserialize, Serialize};

use crate::error::ParamError;

/// Which kernel evaluates each (coercive, interaction) cell.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    /// Relaxation-free relay per quadrature cell, (2.3) on the effective field E + E_I.
    #[default]
    RelaxationFree,
    /// Semi-analytic relaxation-free kernel: one boundary per coercive node, the interaction
    /// integral of (2.9) in closed form (normal CDF).
    Boundary,
    /// Thermally activated kernel (2.4)–(2.8), dipole fractions stepped by implicit Euler.
    Thermal,
}

impl KernelKind {
    pub fn name(self) -> &'static str {
        match self {
            KernelKind::RelaxationFree => "relaxation_free",
            KernelKind::Boundary => "boundary",
            KernelKind::Thermal => "thermal",
        }
    }
}

/// Densities of (2.11)–(2.17). The TOML key `kind` selects the variant.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DensityParams {
    /// (2.11): ν_c = c1·exp(−[ln(E_c/Ē_c)/(2c)]²), ν_I = c2·exp(−E_I²/(2b)) with b a variance
    /// (NOTES erratum 12).
    LognormalNormal {
        /// Ē_c, V/m.
        coercive_mean: f64,
        /// c of (2.11) (dimensionless; the log-standard deviation is √2·c).
        coercive_shape: f64,
        /// b of (2.11), V²/m² (σ_I = √b).
        interaction_variance: f64,
        /// C = c1·c2 of (2.12)/Table 2.1. Absent: the exact normalization of (2.11), unit mass.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        scale: Option<f64>,
    },
    /// (2.13): density values at the quadrature nodes. Either `weights` (the joint density
    /// ν(E_ci, E_Ij), coercive node major, length N_c·N_I) or `coercive_values` (N_c) and
    /// `interaction_values` (N_I) whose product is the joint density.
    General {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        weights: Option<Vec<f64>>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        coercive_values: Option<Vec<f64>>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        interaction_values: Option<Vec<f64>>,
    },
    /// (2.14)–(2.16) with the joint coefficient vector Θ of (6.4):
    /// ν(E_c, E_I) = Σ_ab Θ_ab φ_a(E_c) φ_b(E_I), lognormal basis in E_c, normal in E_I.
    Galerkin {
        /// Ē_c, V/m: μ_c = ln Ē_c of (2.15).
        coercive_mean: f64,
        /// c of (2.11): the central coercive basis width is σ_c = √2·c, the log-width of
        /// (2.11) (the basis (2.15) carries the lognormal's 1/E_c, (2.11) does not).
        coercive_shape: f64,
        /// b, V²/m²: the central interaction basis width is σ_I = √b.
        interaction_variance: f64,
        /// v of (2.16) for the coercive widths, in [0, 1).
        #[serde(default = "default_spread")]
        coercive_spread: f64,
        /// v of (2.16) for the interaction widths, in [0, 1).
        #[serde(default = "default_spread")]
        interaction_spread: f64,
        /// Number of coercive basis functions (N_σ + 1 of (2.16)).
        #[serde(default = "default_basis")]
        coercive_basis: usize,
        /// Number of interaction basis functions.
        #[serde(default = "default_basis")]
        interaction_basis: usize,
        /// Θ, coercive index major, length coercive_basis·interaction_basis, all ≥ 0.
        /// Absent: all equal with unit total mass.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        coefficients: Option<Vec<f64>>,
    },
}

fn default_spread() -> f64 {
    0.5
}
fn default_basis() -> usize {
    3
}

/// Composite Gauss–Legendre quadrature of (2.10) on truncated ranges.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct QuadratureParams {
    #[serde(default = "default_intervals")]
    pub coercive_intervals: usize,
    #[serde(default = "default_intervals")]
    pub interaction_intervals: usize,
    #[serde(default = "default_points")]
    pub points_per_interval: usize,
    /// Lower end of the coercive range, V/m (default 0).
    #[serde(default)]
    pub coercive_min: f64,
    /// Upper end of the coercive range, V/m. Default: Ē_c·exp(4·√2·c), four log-standard
    /// deviations above the median (tail mass 3e-5); required for a general density.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coercive_max: Option<f64>,
    /// Half-width of the symmetric interaction range, V/m. Default 4·√b (tail mass 6e-5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interaction_max: Option<f64>,
}

fn default_intervals() -> usize {
    4
}
fn default_points() -> usize {
    2
}

impl Default for QuadratureParams {
    /// The seed's coarse case: 4 intervals × 2 points on each axis.
    fn default() -> Self {
        QuadratureParams {
            coercive_intervals: default_intervals(),
            interaction_intervals: default_intervals(),
            points_per_interval: default_points(),
            coercive_min: 0.0,
            coercive_max: None,
            interaction_max: None,
        }
    }
}

/// What the thermal kernel does once a well has vanished (NOTES erratum 14).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RateBeyondCoercive {
    /// The switching likelihood never exceeds the attempt rate 1/τ.
    #[default]
    Capped,
    /// The likelihood keeps following the quadratic well's closed form (grows without bound).
    Extended,
}

/// Thermal activation, (2.4)–(2.8) and (2.18).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ThermalParams {
    /// T, K.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// V, m³ (the mesoscopic volume of (2.4)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub volume: Option<f64>,
    /// β = √(kT/(Vη)), C/m²: the in-well spread, given instead of temperature and volume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub well_spread: Option<f64>,
    /// τ of (2.18), s: 1/τ is the attempt rate of (2.8).
    pub relaxation_time: f64,
    #[serde(default)]
    pub rate_beyond_coercive: RateBeyondCoercive,
}

/// Boltzmann's constant, J/K.
pub const BOLTZMANN: f64 = 1.380649e-23;

impl ThermalParams {
    /// β = √(kT/(Vη)) in C/m² (NOTES erratum 14).
    pub fn well_spread(&self, reciprocal_slope: f64) -> f64 {
        match (self.well_spread, self.temperature, self.volume) {
            (Some(b), _, _) => b,
            (None, Some(t), Some(v)) => (BOLTZMANN * t / (v * reciprocal_slope)).sqrt(),
            _ => f64::NAN,
        }
    }
}

/// The state the model starts in (all at E = 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialState {
    /// Negative saturation, then the field returned to 0 (negative remanence).
    Negative,
    /// Poled: from the demagnetized state to `poling_field` (default 2Ē_c, §3) and back to 0.
    #[default]
    Positive,
    /// AC-demagnetized: per coercive node, up above E_I = 0 and down below (half at E_I = 0).
    Demagnetized,
}

impl InitialState {
    pub fn name(self) -> &'static str {
        match self {
            InitialState::Negative => "negative",
            InitialState::Positive => "positive",
            InitialState::Demagnetized => "demagnetized",
        }
    }
}

impl std::str::FromStr for InitialState {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, ParamError> {
        match s {
            "negative" => Ok(InitialState::Negative),
            "positive" => Ok(InitialState::Positive),
            "demagnetized" => Ok(InitialState::Demagnetized),
            _ => Err(ParamError::new(
                "initial_state",
                format!("\"{s}\""),
                "use \"negative\", \"positive\" or \"demagnetized\"",
            )),
        }
    }
}

/// The output map u = g(P) of the actuator.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OutputMap {
    /// u = scale·P. The dimensionless ch. 4/5 plants need |u| up to O(100): with Table 2.1,
    /// scale = 2000 m²/C gives |u| ≈ 97 at E_max.
    Polarization {
        #[serde(default = "default_scale")]
        scale: f64,
    },
    /// (3.6): F_p = A[h1(P − P^τ) + h2(P − P^τ)²], N.
    Force {
        /// A, m².
        area: f64,
        /// h1, N/C (piezoelectric coefficient).
        h1: f64,
        /// h2, N·m²/C² (electrostrictive coefficient).
        h2: f64,
        /// P^τ, C/m². Absent: the model's own poled remanence (initial state `positive`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        p_tau: Option<f64>,
    },
    /// (3.6) linearized about P^τ: F_p ≈ A·h1·(P − P^τ).
    LinearizedForce {
        area: f64,
        h1: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        p_tau: Option<f64>,
    },
}

fn default_scale() -> f64 {
    1.0
}

impl Default for OutputMap {
    /// u = P (C/m²): the physical polarization, no scaling.
    fn default() -> Self {
        OutputMap::Polarization { scale: 1.0 }
    }
}

fn default_field_max() -> f64 {
    1.8e6
}
fn default_newton_tolerance() -> f64 {
    1e-10
}

/// The actuator: HEM parameters, kernel, quadrature, initial state, drive limit, output map.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    #[serde(default)]
    pub kernel: KernelKind,
    /// P_R, C/m² (2.1).
    pub remanence: f64,
    /// η, V·m/C (2.1).
    pub reciprocal_slope: f64,
    pub density: DensityParams,
    #[serde(default)]
    pub quadrature: QuadratureParams,
    /// Required when `kernel = "thermal"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thermal: Option<ThermalParams>,
    #[serde(default)]
    pub initial_state: InitialState,
    /// Field of the `positive` initial state, V/m. Default 2Ē_c (§3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poling_field: Option<f64>,
    /// E_max, V/m: the drive limit, the inverse never returns a larger |E| (§6.1.2).
    /// Default 1.8e6 (Table 2.1's 1800 V/mm, NOTES erratum 12).
    #[serde(default = "default_field_max")]
    pub field_max: f64,
    #[serde(default)]
    pub output: OutputMap,
    /// Newton stops when |P − P̂| ≤ newton_tolerance·P_sat (thermal kernel).
    #[serde(default = "default_newton_tolerance")]
    pub newton_tolerance: f64,
}

/// Table 2.1 (PZT4) as printed, with b read as a variance (NOTES erratum 12).
pub mod table_2_1 {
    pub const REMANENCE: f64 = 0.045;
    pub const COERCIVE_MEAN: f64 = 1.05e5;
    pub const RECIPROCAL_SLOPE: f64 = 4.0e8;
    pub const COERCIVE_SHAPE: f64 = 0.3018;
    pub const INTERACTION_VARIANCE: f64 = 2.1924e11;
    pub const SCALE: f64 = 6.8287e-12;
    pub const FIELD_MAX: f64 = 1.8e6;
}

impl ActuatorParams {
    /// Table 2.1 with its printed C, the seed's coarse quadrature (4 intervals × 2 points),
    /// relaxation-free grid kernel, poled initial state, u = P.
    pub fn table_2_1() -> Self {
        use table_2_1::*;
        ActuatorParams {
            kernel: KernelKind::RelaxationFree,
            remanence: REMANENCE,
            reciprocal_slope: RECIPROCAL_SLOPE,
            density: DensityParams::LognormalNormal {
                coercive_mean: COERCIVE_MEAN,
                coercive_shape: COERCIVE_SHAPE,
                interaction_variance: INTERACTION_VARIANCE,
                scale: Some(SCALE),
            },
            quadrature: QuadratureParams::default(),
            thermal: None,
            initial_state: InitialState::Positive,
            poling_field: None,
            field_max: FIELD_MAX,
            output: OutputMap::default(),
            newton_tolerance: default_newton_tolerance(),
        }
    }

    /// Same as [`ActuatorParams::validate`], with every key prefixed by the table's position
    /// in the config (e.g. `plant.actuator`).
    pub fn validate_at(&self, prefix: &str) -> Result<(), ParamError> {
        self.validate().map_err(|e| e.prefixed(prefix))
    }

    /// Checks every parameter; keys are relative to the actuator table.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive(
            "remanence",
            self.remanence,
            "P_R must be a finite value > 0 C/m² (Table 2.1: 0.045)",
        )?;
        positive(
            "reciprocal_slope",
            self.reciprocal_slope,
            "η must be a finite value > 0 V·m/C (Table 2.1: 4.0e8)",
        )?;
        positive(
            "field_max",
            self.field_max,
            "E_max must be a finite value > 0 V/m (Table 2.1's drive: 1.8e6)",
        )?;
        positive(
            "newton_tolerance",
            self.newton_tolerance,
            "a relative tolerance > 0, e.g. 1e-10",
        )?;
        self.validate_density()?;
        self.validate_quadrature()?;
        if let Some(e) = self.poling_field {
            positive(
                "poling_field",
                e,
                "a finite poling field > 0 V/m, or omit it for 2Ē_c",
            )?;
        }
        match self.kernel {
            KernelKind::Boundary => {
                if matches!(self.density, DensityParams::General { .. }) {
                    return Err(ParamError::new(
                        "density.kind",
                        "\"general\"",
                        "the boundary kernel integrates the interaction density in closed form; use \
                         kind = \"lognormal_normal\" or \"galerkin\", or kernel = \"relaxation_free\"",
                    ));
                }
            }
            KernelKind::Thermal => self.validate_thermal()?,
            KernelKind::RelaxationFree => {}
        }
        if self.kernel != KernelKind::Thermal && self.thermal.is_some() {
            return Err(ParamError::new(
                "thermal",
                "(table)",
                "a [thermal] table only applies to kernel = \"thermal\"; remove it or change the kernel",
            ));
        }
        self.validate_output()
    }

    fn validate_density(&self) -> Result<(), ParamError> {
        match &self.density {
            DensityParams::LognormalNormal {
                coercive_mean,
                coercive_shape,
                interaction_variance,
                scale,
            } => {
                positive(
                    "density.coercive_mean",
                    *coercive_mean,
                    "Ē_c must be > 0 V/m (Table 2.1: 1.05e5)",
                )?;
                positive(
                    "density.coercive_shape",
                    *coercive_shape,
                    "c must be > 0 (Table 2.1: 0.3018)",
                )?;
                positive(
                    "density.interaction_variance",
                    *interaction_variance,
                    "b is a variance and must be > 0 V²/m² (Table 2.1: 2.1924e11)",
                )?;
                if let Some(s) = scale {
                    positive(
                        "density.scale",
                        *s,
                        "C = c1·c2 must be > 0 (Table 2.1: 6.8287e-12), or omit it for unit mass",
                    )?;
                }
            }
            DensityParams::General {
                weights,
                coercive_values,
                interaction_values,
            } => {
                let q = &self.quadrature;
                let nc = q.coercive_intervals * q.points_per_interval;
                let ni = q.interaction_intervals * q.points_per_interval;
                match (weights, coercive_values, interaction_values) {
                    (Some(w), None, None) => check_values(
                        "density.weights",
                        w,
                        nc * ni,
                        "N_c·N_I (coercive node major)",
                    )?,
                    (None, Some(c), Some(i)) => {
                        check_values(
                            "density.coercive_values",
                            c,
                            nc,
                            "N_c = coercive_intervals·points_per_interval",
                        )?;
                        check_values(
                            "density.interaction_values",
                            i,
                            ni,
                            "N_I = interaction_intervals·points_per_interval",
                        )?;
                    }
                    _ => return Err(ParamError::new(
                        "density",
                        "(general)",
                        "give either `weights` (the joint density at the N_c·N_I nodes) or both \
                             `coercive_values` and `interaction_values`",
                    )),
                }
                if self.quadrature.coercive_max.is_none() {
                    return Err(ParamError::new(
                        "quadrature.coercive_max",
                        "(missing)",
                        "a general density has no natural range: give the coercive range's upper end in V/m",
                    ));
                }
                if self.quadrature.interaction_max.is_none() {
                    return Err(ParamError::new(
                        "quadrature.interaction_max",
                        "(missing)",
                        "a general density has no natural range: give the interaction range's half-width in V/m",
                    ));
                }
            }
            DensityParams::Galerkin {
                coercive_mean,
                coercive_shape,
                interaction_variance,
                coercive_spread,
                interaction_spread,
                coercive_basis,
                interaction_basis,
                coefficients,
            } => {
                positive(
                    "density.coercive_mean",
                    *coercive_mean,
                    "Ē_c must be > 0 V/m",
                )?;
                positive(
                    "density.coercive_shape",
                    *coercive_shape,
                    "c must be > 0 (σ_c = √2·c)",
                )?;
                positive(
                    "density.interaction_variance",
                    *interaction_variance,
                    "b must be > 0 V²/m² (σ_I = √b)",
                )?;
                for (key, v) in [
                    ("density.coercive_spread", *coercive_spread),
                    ("density.interaction_spread", *interaction_spread),
                ] {
                    if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                        return Err(ParamError::new(
                            key,
                            v,
                            "v of (2.16) must be in [0, 1) so every basis width is > 0",
                        ));
                    }
                }
                for (key, n) in [
                    ("density.coercive_basis", *coercive_basis),
                    ("density.interaction_basis", *interaction_basis),
                ] {
                    if n == 0 || n > 64 {
                        return Err(ParamError::new(
                            key,
                            n,
                            "the number of basis functions must be 1 to 64",
                        ));
                    }
                }
                if let Some(c) = coefficients {
                    let n = coercive_basis * interaction_basis;
                    if c.len() != n {
                        return Err(ParamError::new(
                            "density.coefficients",
                            format!("({} values)", c.len()),
                            format!("Θ needs coercive_basis·interaction_basis = {n} values, coercive index major"),
                        ));
                    }
                    for (k, &v) in c.iter().enumerate() {
                        if !(v.is_finite() && v >= 0.0) {
                            return Err(ParamError::new(
                                format!("density.coefficients[{k}]"),
                                v,
                                "Galerkin coefficients must be finite and ≥ 0 (§2.2.2)",
                            ));
                        }
                    }
                    if c.iter().all(|&v| v == 0.0) {
                        return Err(ParamError::new(
                            "density.coefficients",
                            "(all zero)",
                            "at least one coefficient must be > 0",
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    fn validate_quadrature(&self) -> Result<(), ParamError> {
        let q = &self.quadrature;
        for (key, n) in [
            ("quadrature.coercive_intervals", q.coercive_intervals),
            ("quadrature.interaction_intervals", q.interaction_intervals),
        ] {
            if n == 0 || n > 4096 {
                return Err(ParamError::new(
                    key,
                    n,
                    "the number of intervals must be 1 to 4096 (an empty grid has no dipoles)",
                ));
            }
        }
        if q.points_per_interval == 0 || q.points_per_interval > 16 {
            return Err(ParamError::new(
                "quadrature.points_per_interval",
                q.points_per_interval,
                "Gauss–Legendre points per interval must be 1 to 16 (the seed uses 2)",
            ));
        }
        if !(q.coercive_min.is_finite() && q.coercive_min >= 0.0) {
            return Err(ParamError::new(
                "quadrature.coercive_min",
                q.coercive_min,
                "coercive fields are ≥ 0 V/m",
            ));
        }
        if let Some(m) = q.coercive_max {
            if !(m.is_finite() && m > q.coercive_min) {
                return Err(ParamError::new(
                    "quadrature.coercive_max",
                    m,
                    format!(
                        "must be finite and above quadrature.coercive_min = {}",
                        q.coercive_min
                    ),
                ));
            }
        }
        if let Some(m) = q.interaction_max {
            positive(
                "quadrature.interaction_max",
                m,
                "the half-width of the interaction range must be > 0 V/m",
            )?;
        }
        Ok(())
    }

    fn validate_thermal(&self) -> Result<(), ParamError> {
        let Some(t) = &self.thermal else {
            return Err(ParamError::new(
                "thermal",
                "(missing)",
                "kernel = \"thermal\" needs a [thermal] table with relaxation_time and either \
                 temperature and volume, or well_spread",
            ));
        };
        positive(
            "thermal.relaxation_time",
            t.relaxation_time,
            "τ must be > 0 s",
        )?;
        match (t.well_spread, t.temperature, t.volume) {
            (Some(b), None, None) => positive("thermal.well_spread", b, "β must be > 0 C/m²")?,
            (None, Some(temp), Some(v)) => {
                positive("thermal.temperature", temp, "T must be > 0 K")?;
                positive("thermal.volume", v, "V must be > 0 m³")?;
            }
            (Some(_), _, _) => {
                return Err(ParamError::new(
                    "thermal.well_spread",
                    "(given with temperature/volume)",
                    "give either well_spread or temperature and volume, not both",
                ))
            }
            _ => {
                return Err(ParamError::new(
                    "thermal",
                    "(incomplete)",
                    "give both temperature (K) and volume (m³), or well_spread (C/m²)",
                ))
            }
        }
        // The inflection point P_I = P_R − E_c/η must stay positive on the whole coercive range,
        // or the double well of (2.1) does not exist.
        let ec_top = self.coercive_range().1;
        if ec_top >= self.reciprocal_slope * self.remanence {
            return Err(ParamError::new(
                "quadrature.coercive_max",
                ec_top,
                format!(
                    "the thermal kernel needs E_c < η·P_R = {:e} V/m on the whole coercive range (P_I > 0)",
                    self.reciprocal_slope * self.remanence
                ),
            ));
        }
        Ok(())
    }

    fn validate_output(&self) -> Result<(), ParamError> {
        match &self.output {
            OutputMap::Polarization { scale } => {
                if !(scale.is_finite() && *scale != 0.0) {
                    return Err(ParamError::new(
                        "output.scale",
                        scale,
                        "u = scale·P needs a finite, nonzero scale",
                    ));
                }
            }
            OutputMap::Force {
                area,
                h1,
                h2,
                p_tau,
            } => {
                positive("output.area", *area, "A must be > 0 m²")?;
                positive("output.h1", *h1, "h1 must be > 0 so the force grows with P")?;
                if !h2.is_finite() {
                    return Err(ParamError::new("output.h2", h2, "h2 must be finite"));
                }
                if let Some(p) = p_tau {
                    finite("output.p_tau", *p, "P^τ must be finite C/m² (§3: 0.206)")?;
                }
            }
            OutputMap::LinearizedForce { area, h1, p_tau } => {
                positive("output.area", *area, "A must be > 0 m²")?;
                positive("output.h1", *h1, "h1 must be > 0 so the force grows with P")?;
                if let Some(p) = p_tau {
                    finite("output.p_tau", *p, "P^τ must be finite C/m²")?;
                }
            }
        }
        Ok(())
    }

    /// (coercive_min, coercive_max) with the documented defaults.
    pub fn coercive_range(&self) -> (f64, f64) {
        let q = &self.quadrature;
        let top = q.coercive_max.unwrap_or_else(|| match &self.density {
            DensityParams::LognormalNormal {
                coercive_mean,
                coercive_shape,
                ..
            } => coercive_mean * (4.0 * std::f64::consts::SQRT_2 * coercive_shape).exp(),
            DensityParams::Galerkin {
                coercive_mean,
                coercive_shape,
                coercive_spread,
                ..
            } => {
                coercive_mean
                    * (4.0 * std::f64::consts::SQRT_2 * coercive_shape * (1.0 + coercive_spread))
                        .exp()
            }
            DensityParams::General { .. } => f64::NAN,
        });
        (q.coercive_min, top)
    }

    /// Half-width of the interaction range with the documented defaults.
    pub fn interaction_half_width(&self) -> f64 {
        self.quadrature
            .interaction_max
            .unwrap_or_else(|| match &self.density {
                DensityParams::LognormalNormal {
                    interaction_variance,
                    ..
                } => 4.0 * interaction_variance.sqrt(),
                DensityParams::Galerkin {
                    interaction_variance,
                    interaction_spread,
                    ..
                } => 4.0 * interaction_variance.sqrt() * (1.0 + interaction_spread),
                DensityParams::General { .. } => f64::NAN,
            })
    }

    /// Number of Galerkin coefficients (0 unless the density is Galerkin).
    pub fn galerkin_len(&self) -> usize {
        match &self.density {
            DensityParams::Galerkin {
                coercive_basis,
                interaction_basis,
                ..
            } => coercive_basis * interaction_basis,
            _ => 0,
        }
    }

    /// Checks that `method` can invert this kernel (for configs that pair a model and a method).
    pub fn check_method(&self, method: crate::hem::InverseMethod) -> Result<(), ParamError> {
        use crate::hem::InverseMethod;
        match (self.kernel, method) {
            (KernelKind::Thermal, InverseMethod::Exact) => Err(ParamError::new(
                "inverse_method",
                "\"exact\"",
                "the thermal kernel has no exact inverse; use \"newton\" (or \"step\")",
            )),
            (KernelKind::RelaxationFree | KernelKind::Boundary, InverseMethod::Newton) => {
                Err(ParamError::new(
                    "inverse_method",
                    "\"newton\"",
                    "the relaxation-free kernels are inverted exactly; use \"exact\" (or \"step\")",
                ))
            }
            (_, InverseMethod::Step { field_step })
                if !(field_step.is_finite() && field_step > 0.0) =>
            {
                Err(ParamError::new(
                    "field_step",
                    field_step,
                    "the step method needs a field step > 0 V/m",
                ))
            }
            _ => Ok(()),
        }
    }
}

fn positive(key: &str, v: f64, fix: &str) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(key, v, fix))
    }
}

fn finite(key: &str, v: f64, fix: &str) -> Result<(), ParamError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ParamError::new(key, v, fix))
    }
}

fn check_values(key: &str, v: &[f64], n: usize, what: &str) -> Result<(), ParamError> {
    if v.len() != n {
        return Err(ParamError::new(
            key,
            format!("({} values)", v.len()),
            format!(
                "the quadrature grid has {n} nodes on this axis ({what}); give exactly {n} values"
            ),
        ));
    }
    for (k, &x) in v.iter().enumerate() {
        if !(x.is_finite() && x >= 0.0) {
            return Err(ParamError::new(
                format!("{key}[{k}]"),
                x,
                "density values must be finite and ≥ 0",
            ));
        }
    }
    if v.iter().all(|&x| x == 0.0) {
        return Err(ParamError::new(
            key,
            "(all zero)",
            "the density must have positive mass",
        ));
    }
    Ok(())
}
