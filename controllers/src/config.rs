//! `[controller]` of a run config: the kind, one table per kind, and the inverse filter.
//!
//! Every per-kind table is optional and defaults to the seed's values for that chapter, so
//! `--set controller.kind=mrac` on any config gives the ch. 4 design. `validate` names the
//! dotted key, the value and the fix of the first problem it finds; for `kind = "l1"` it also
//! runs the design check and refuses a design with ‖G‖_L1·L ≥ 1 (Theorem 5.16).
//!
//! ```
//! use controllers::ControllerConfig;
//! let cfg: ControllerConfig = toml::from_str(r#"
//!     kind = "l1"
//!     [l1]
//!     filter = { kind = "first_order", bandwidth = 100.0 }
//! "#).unwrap();
//! let err = cfg.validate().unwrap_err(); // L1 needs the inverse filter's model
//! assert_eq!(err.key, "controller.inverse");
//! ```

use plant::ActuatorParams;
use plant::ParamError;
use serde::{Deserialize, Serialize};

use crate::filter::FilterKind;
use crate::ControllerKind;

fn err(
    key: impl Into<String>,
    value: impl std::fmt::Display,
    fix: impl Into<String>,
) -> ParamError {
    ParamError::new(key, value, fix)
}

fn finite(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(err(key, v, "give a finite number"))
    }
}

fn positive(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(key, v, "give a finite number > 0"))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(err(key, v, "give a finite number >= 0"))
    }
}

/// The `[controller]` table.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    pub kind: ControllerKind,
    /// The inverse filter u_d → Ĥ⁻¹ → v; required by mrac, l1, pi and open_loop with
    /// `input = "inverse"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inverse: Option<InverseConfig>,
    #[serde(default)]
    pub mrac: MracConfig,
    #[serde(default)]
    pub l1: L1Config,
    #[serde(default)]
    pub pi: PiConfig,
    #[serde(default)]
    pub backstepping: BacksteppingConfig,
    #[serde(default)]
    pub open_loop: OpenLoopConfig,
    /// `kind = "external"`: the program and its arguments, e.g.
    /// `["python3", "examples/python/pi_controller.py"]`. May be set with any kind, for a live
    /// swap to the external law.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub command: Vec<String>,
}

/// How the inverse filter solves P(E; x₊) = P̂ (eq. 2.19).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InverseMethodName {
    /// exact to rounding for the relaxation-free kernels
    #[default]
    Exact,
    /// the seed's advance-by-`field_step` and interpolate
    Step,
    /// safeguarded Newton for the thermal kernel
    Newton,
}

/// `[controller.inverse]`: the model the controller inverts (its own copy and state, usually a
/// coarser quadrature than the plant's true actuator) and how it inverts it.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct InverseConfig {
    #[serde(default)]
    pub method: InverseMethodName,
    /// field increment (V/m) of `method = "step"`
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field_step: Option<f64>,
    /// `[controller.inverse.model]`: the same keys as `[plant.actuator]`
    pub model: ActuatorParams,
}

impl InverseConfig {
    pub fn validate(&self, key: &str) -> Result<(), ParamError> {
        match (self.method, self.field_step) {
            (InverseMethodName::Step, None) => {
                return Err(err(
                    format!("{key}.field_step"),
                    "missing",
                    "method = \"step\" needs field_step (V/m), e.g. 1000.0",
                ))
            }
            (InverseMethodName::Step, Some(h)) => positive(&format!("{key}.field_step"), h)?,
            (_, Some(h)) => {
                return Err(err(
                    format!("{key}.field_step"),
                    h,
                    "field_step is used only with method = \"step\"; remove it",
                ))
            }
            _ => {}
        }
        self.model.validate_at(&format!("{key}.model"))?;
        self.model
            .check_method(self.plant_method())
            .map_err(|e| match e.key.as_str() {
                "inverse_method" => ParamError::new(format!("{key}.method"), e.value, e.fix),
                _ => e.prefixed(key),
            })
    }

    /// The plant crate's method value.
    pub fn plant_method(&self) -> plant::hem::InverseMethod {
        match self.method {
            InverseMethodName::Exact => plant::hem::InverseMethod::Exact,
            InverseMethodName::Newton => plant::hem::InverseMethod::Newton,
            InverseMethodName::Step => plant::hem::InverseMethod::Step {
                field_step: self.field_step.unwrap_or(f64::NAN),
            },
        }
    }
}

/// `[controller.mrac]`: modified MRAC, eqs. (4.4)–(4.12), defaults of §4.4.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MracConfig {
    /// Γ: one gain for all four estimates, or [Γ_r, Γ_x, Γ_ẋ, Γ_d]
    #[serde(default = "default_mrac_gain")]
    pub adaptation_gain: Gain4,
    /// reference model ẍ_m + damping·ẋ_m + stiffness·x_m = gain·r (eq. 4.18, erratum 2)
    #[serde(default = "default_mrac_stiffness")]
    pub reference_stiffness: f64,
    #[serde(default = "default_mrac_damping")]
    pub reference_damping: f64,
    #[serde(default = "one")]
    pub reference_gain: f64,
    /// ‖Θ*‖_max of the switching σ-modification (4.12); the seed uses 15
    #[serde(default = "default_norm_bound")]
    pub norm_bound: f64,
    /// ζ₀ of (4.12), the leakage once ‖Θ̂‖ exceeds the bound
    #[serde(default = "default_leakage")]
    pub leakage: f64,
    /// Θ̂(0) = [â_r, â_x, â_ẋ, d̂]; the seed starts from zero
    #[serde(default)]
    pub initial_estimates: [f64; 4],
}

/// A scalar gain or one per component.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(untagged)]
pub enum Gain4 {
    Scalar(f64),
    PerComponent([f64; 4]),
}

impl Gain4 {
    pub fn components(&self) -> [f64; 4] {
        match self {
            Gain4::Scalar(g) => [*g; 4],
            Gain4::PerComponent(g) => *g,
        }
    }
}

fn default_mrac_gain() -> Gain4 {
    Gain4::Scalar(2.0)
}
fn default_mrac_stiffness() -> f64 {
    10.0
}
fn default_mrac_damping() -> f64 {
    1.4
}
fn one() -> f64 {
    1.0
}
fn default_norm_bound() -> f64 {
    15.0
}
fn default_leakage() -> f64 {
    0.1
}

impl Default for MracConfig {
    fn default() -> Self {
        MracConfig {
            adaptation_gain: default_mrac_gain(),
            reference_stiffness: default_mrac_stiffness(),
            reference_damping: default_mrac_damping(),
            reference_gain: 1.0,
            norm_bound: default_norm_bound(),
            leakage: default_leakage(),
            initial_estimates: [0.0; 4],
        }
    }
}

impl MracConfig {
    pub fn validate(&self, key: &str) -> Result<(), ParamError> {
        for (i, g) in self.adaptation_gain.components().iter().enumerate() {
            positive(&format!("{key}.adaptation_gain[{i}]"), *g)?;
        }
        positive(
            &format!("{key}.reference_stiffness"),
            self.reference_stiffness,
        )?;
        positive(&format!("{key}.reference_damping"), self.reference_damping)?;
        positive(&format!("{key}.reference_gain"), self.reference_gain)?;
        positive(&format!("{key}.norm_bound"), self.norm_bound)?;
        positive(&format!("{key}.leakage"), self.leakage)?;
        for (i, v) in self.initial_estimates.iter().enumerate() {
            finite(&format!("{key}.initial_estimates[{i}]"), *v)?;
        }
        Ok(())
    }
}

/// `[controller.l1.filter]`: C(s) and its bandwidth k.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    pub kind: FilterKind,
    /// k (rad/s)
    pub bandwidth: f64,
}

/// `[controller.l1.parameter_set]`: the compact convex Θ the projection keeps θ̂ in.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ParameterSet {
    Box { lower: [f64; 2], upper: [f64; 2] },
    Ball { center: [f64; 2], radius: f64 },
}

/// `[controller.l1]`: L1 adaptive control, eqs. (5.5)–(5.9), defaults of §5.5.1.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct L1Config {
    /// A_m, a stable 2×2 state matrix (rows)
    #[serde(default = "default_am")]
    pub reference_matrix: [[f64; 2]; 2],
    /// b = [0, input_gain] of (5.3)
    #[serde(default = "one")]
    pub input_gain: f64,
    /// Γ_c of (5.6)
    #[serde(default = "default_gamma_c")]
    pub adaptation_gain: f64,
    #[serde(default = "default_filter")]
    pub filter: FilterConfig,
    #[serde(default = "default_set")]
    pub parameter_set: ParameterSet,
    /// bound Δ on |σ̂| (the projection set of σ̂, |σ| ≤ Δ₀ in 5.4)
    #[serde(default = "default_sigma_bound")]
    pub sigma_bound: f64,
    /// ε_θ of Def. 5.15
    #[serde(default = "default_projection_tolerance")]
    pub projection_tolerance: f64,
    /// k_g; default −1/(cᵀA_m⁻¹b) (eq. 5.8)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_gain: Option<f64>,
    /// t₀ of the time-delay compensation r(t + t₀) (§5.5.1); 0 = off
    #[serde(default)]
    pub delay_compensation_s: f64,
}

fn default_am() -> [[f64; 2]; 2] {
    [[0.0, 1.0], [-5.0, -3.0]]
}
fn default_gamma_c() -> f64 {
    1.0e4
}
fn default_filter() -> FilterConfig {
    FilterConfig {
        kind: FilterKind::FirstOrder,
        bandwidth: 100.0,
    }
}
fn default_set() -> ParameterSet {
    ParameterSet::Box {
        lower: [0.0, 0.0],
        upper: [20.0, 20.0],
    }
}
fn default_sigma_bound() -> f64 {
    50.0
}
fn default_projection_tolerance() -> f64 {
    0.1
}

impl Default for L1Config {
    fn default() -> Self {
        L1Config {
            reference_matrix: default_am(),
            input_gain: 1.0,
            adaptation_gain: default_gamma_c(),
            filter: default_filter(),
            parameter_set: default_set(),
            sigma_bound: default_sigma_bound(),
            projection_tolerance: default_projection_tolerance(),
            reference_gain: None,
            delay_compensation_s: 0.0,
        }
    }
}

impl L1Config {
    /// b of (5.3).
    pub fn b(&self) -> [f64; 2] {
        [0.0, self.input_gain]
    }

    /// The projection for θ̂ on the configured set.
    pub fn theta_projection(&self) -> crate::projection::Projection<2> {
        match &self.parameter_set {
            ParameterSet::Box { lower, upper } => {
                crate::projection::Projection::new_box(*lower, *upper, self.projection_tolerance)
            }
            ParameterSet::Ball { center, radius } => {
                crate::projection::Projection::new_ball(*center, *radius, self.projection_tolerance)
            }
        }
    }

    pub fn validate(&self, key: &str) -> Result<(), ParamError> {
        let am = self.reference_matrix;
        for (i, row) in am.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                finite(&format!("{key}.reference_matrix[{i}][{j}]"), *v)?;
            }
        }
        let rows: Vec<Vec<f64>> = am.iter().map(|r| r.to_vec()).collect();
        let abscissa = crate::lti::spectral_abscissa(&rows);
        if abscissa >= 0.0 {
            return Err(err(
                format!("{key}.reference_matrix"),
                format!("{am:?} (largest eigenvalue real part {abscissa:.4})"),
                "A_m must be Hurwitz (the reference model must be stable), e.g. [[0.0, 1.0], [-5.0, -3.0]]",
            ));
        }
        if !(self.input_gain.is_finite() && self.input_gain != 0.0) {
            return Err(err(
                format!("{key}.input_gain"),
                self.input_gain,
                "give a finite non-zero b₂ (b = [0, b₂])",
            ));
        }
        // (A_m, b) controllable: det [b, A_m b] ≠ 0
        let b = self.b();
        let amb = [
            am[0][0] * b[0] + am[0][1] * b[1],
            am[1][0] * b[0] + am[1][1] * b[1],
        ];
        if (b[0] * amb[1] - b[1] * amb[0]).abs() < 1e-12 {
            return Err(err(
                format!("{key}.reference_matrix"),
                format!("{am:?}"),
                "(A_m, b) must be controllable: A_m[0][1] must be non-zero",
            ));
        }
        positive(&format!("{key}.adaptation_gain"), self.adaptation_gain)?;
        positive(&format!("{key}.filter.bandwidth"), self.filter.bandwidth)?;
        positive(&format!("{key}.sigma_bound"), self.sigma_bound)?;
        positive(
            &format!("{key}.projection_tolerance"),
            self.projection_tolerance,
        )?;
        match &self.parameter_set {
            ParameterSet::Box { lower, upper } => {
                for i in 0..2 {
                    finite(&format!("{key}.parameter_set.lower[{i}]"), lower[i])?;
                    finite(&format!("{key}.parameter_set.upper[{i}]"), upper[i])?;
                    if upper[i] <= lower[i] {
                        return Err(err(
                            format!("{key}.parameter_set.upper[{i}]"),
                            upper[i],
                            format!("upper must exceed lower ({})", lower[i]),
                        ));
                    }
                }
            }
            ParameterSet::Ball { center, radius } => {
                for (i, c) in center.iter().enumerate() {
                    finite(&format!("{key}.parameter_set.center[{i}]"), *c)?;
                }
                positive(&format!("{key}.parameter_set.radius"), *radius)?;
            }
        }
        if let Some(kg) = self.reference_gain {
            if !(kg.is_finite() && kg != 0.0) {
                return Err(err(
                    format!("{key}.reference_gain"),
                    kg,
                    "give a finite non-zero k_g, or remove it for −1/(cᵀA_m⁻¹b)",
                ));
            }
        }
        non_negative(
            &format!("{key}.delay_compensation_s"),
            self.delay_compensation_s,
        )?;
        Ok(())
    }

    /// k_g in use.
    pub fn kg(&self) -> f64 {
        self.reference_gain
            .unwrap_or_else(|| crate::design::reference_gain(&self.reference_matrix, &self.b()))
    }
}

/// `[controller.pi]`: u_d = k_P e + k_I ∫e, e = r − y (ch. 6.3).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PiConfig {
    #[serde(default = "default_kp")]
    pub proportional_gain: f64,
    #[serde(default = "default_ki")]
    pub integral_gain: f64,
    /// stop integrating in the direction the inverse filter is saturated in
    #[serde(default = "yes")]
    pub anti_windup: bool,
}

fn default_kp() -> f64 {
    0.4
}
fn default_ki() -> f64 {
    1.0e4
}
fn yes() -> bool {
    true
}

impl Default for PiConfig {
    fn default() -> Self {
        PiConfig {
            proportional_gain: default_kp(),
            integral_gain: default_ki(),
            anti_windup: true,
        }
    }
}

impl PiConfig {
    pub fn validate(&self, key: &str) -> Result<(), ParamError> {
        non_negative(&format!("{key}.proportional_gain"), self.proportional_gain)?;
        non_negative(&format!("{key}.integral_gain"), self.integral_gain)?;
        if self.proportional_gain == 0.0 && self.integral_gain == 0.0 {
            return Err(err(
                format!("{key}.proportional_gain"),
                0.0,
                "at least one of proportional_gain and integral_gain must be > 0",
            ));
        }
        Ok(())
    }
}

/// `[controller.backstepping]`: adaptive backstepping (7.9)–(7.11) with the HEM, no inverse.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BacksteppingConfig {
    /// c₁, c₂ of (7.9)–(7.10)
    #[serde(default = "default_c1")]
    pub position_gain: f64,
    #[serde(default = "default_c2")]
    pub velocity_gain: f64,
    /// γ₁ (â), γ₂ (φ̂), γ₃ (Galerkin density coefficients; 0 = density known, as in §7.3)
    #[serde(default = "default_gamma_a")]
    pub gamma_a: f64,
    #[serde(default = "default_gamma_phi")]
    pub gamma_phi: f64,
    #[serde(default)]
    pub gamma_density: f64,
    /// b of (7.1), known (§7.1)
    #[serde(default = "one")]
    pub input_gain: f64,
    /// â(0) = [−a₂, −a₁] estimates (erratum 11 order: a = [−a₂, −a₁] for x = [x, ẋ])
    #[serde(default)]
    pub initial_a: [f64; 2],
    /// φ̂(0); default the model's 1/(b·λ), λ the reversible output slope (see `linear_slope`)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_phi: Option<f64>,
    /// projection bounds [φ_min, φ_max] on φ̂ (Def. 5.15, as §7.2 allows); φ must keep its sign
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_bounds: Option<[f64; 2]>,
    /// λ: the linear part λ·v of the actuator output that φ adapts; the rest, u(v) − λv, is the
    /// compensated P_B term (7.4). Default: the model's reciprocal-slope term (see docs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_slope: Option<f64>,
    /// erratum 11: `"solve"` the loop of u_N at the current input, or take it at the
    /// `"previous_input"` (see `controllers::backstepping`)
    #[serde(default)]
    pub algebraic_loop: AlgebraicLoop,
    /// the controller's HEM model; default `[controller.inverse.model]`
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ActuatorParams>,
}

/// How backstepping resolves the algebraic loop of u_N (erratum 11).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlgebraicLoop {
    /// solve (7.9)–(7.10) for the current input
    #[default]
    Solve,
    /// evaluate P̂_B at the previous sample's input
    PreviousInput,
}

fn default_c1() -> f64 {
    10.0
}
fn default_c2() -> f64 {
    10.0
}
fn default_gamma_a() -> f64 {
    1.0
}
fn default_gamma_phi() -> f64 {
    // φ = 1/(bλ) is O(1e5) V/m per unit for the Table 2.1 actuator with u = 2000·P, so γ₂ is large
    1.0e4
}

impl Default for BacksteppingConfig {
    fn default() -> Self {
        BacksteppingConfig {
            position_gain: default_c1(),
            velocity_gain: default_c2(),
            gamma_a: default_gamma_a(),
            gamma_phi: default_gamma_phi(),
            gamma_density: 0.0,
            input_gain: 1.0,
            initial_a: [0.0; 2],
            initial_phi: None,
            phi_bounds: None,
            linear_slope: None,
            algebraic_loop: AlgebraicLoop::Solve,
            model: None,
        }
    }
}

impl BacksteppingConfig {
    pub fn validate(&self, key: &str) -> Result<(), ParamError> {
        positive(&format!("{key}.position_gain"), self.position_gain)?;
        positive(&format!("{key}.velocity_gain"), self.velocity_gain)?;
        non_negative(&format!("{key}.gamma_a"), self.gamma_a)?;
        non_negative(&format!("{key}.gamma_phi"), self.gamma_phi)?;
        non_negative(&format!("{key}.gamma_density"), self.gamma_density)?;
        positive(&format!("{key}.input_gain"), self.input_gain)?;
        for (i, a) in self.initial_a.iter().enumerate() {
            finite(&format!("{key}.initial_a[{i}]"), *a)?;
        }
        if let Some(p) = self.initial_phi {
            positive(&format!("{key}.initial_phi"), p)?;
        }
        if let Some([lo, hi]) = self.phi_bounds {
            positive(&format!("{key}.phi_bounds[0]"), lo)?;
            if !(hi.is_finite() && hi > lo) {
                return Err(err(
                    format!("{key}.phi_bounds[1]"),
                    hi,
                    format!("give a finite upper bound above phi_bounds[0] = {lo}"),
                ));
            }
            if let Some(p) = self.initial_phi {
                if p < lo || p > hi {
                    return Err(err(
                        format!("{key}.initial_phi"),
                        p,
                        format!("initial_phi must lie in phi_bounds [{lo}, {hi}]"),
                    ));
                }
            }
        }
        if let Some(l) = self.linear_slope {
            positive(&format!("{key}.linear_slope"), l)?;
        }
        if let Some(m) = &self.model {
            m.validate_at(&format!("{key}.model"))?;
        }
        Ok(())
    }
}

/// What open loop drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OpenLoopInput {
    /// v = r: the reference is the field (V/m)
    #[default]
    Field,
    /// u_d = r, v = Ĥ⁻¹(r): the seed's feed-forward compensation (Figure 2.5 without K)
    Inverse,
}

/// `[controller.open_loop]`.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct OpenLoopConfig {
    #[serde(default)]
    pub input: OpenLoopInput,
}

impl ControllerConfig {
    /// Checks the active kind's table (and the inverse filter when it needs one).
    pub fn validate(&self) -> Result<(), ParamError> {
        let needs_inverse = match self.kind {
            ControllerKind::Mrac | ControllerKind::L1 | ControllerKind::Pi => true,
            ControllerKind::OpenLoop => self.open_loop.input == OpenLoopInput::Inverse,
            ControllerKind::Backstepping => self.backstepping.model.is_none(),
            // The external program has its own model, if any.
            ControllerKind::External => false,
        };
        match &self.inverse {
            Some(inv) => inv.validate("controller.inverse")?,
            None if needs_inverse => {
                let what = if self.kind == ControllerKind::Backstepping {
                    "backstepping needs an actuator model: add [controller.backstepping.model] or [controller.inverse.model]"
                } else {
                    "this controller drives the actuator through the inverse filter: add [controller.inverse] with a [controller.inverse.model] table (the keys of [plant.actuator])"
                };
                return Err(err("controller.inverse", "missing", what));
            }
            None => {}
        }
        match self.kind {
            ControllerKind::Mrac => self.mrac.validate("controller.mrac"),
            ControllerKind::L1 => {
                self.l1.validate("controller.l1")?;
                let report = crate::design_check(self).expect("kind is l1");
                if !report.pass {
                    return Err(err(
                        "controller.l1.filter.bandwidth",
                        self.l1.filter.bandwidth,
                        format!(
                            "the L1 design condition fails: {report}. Raise the bandwidth k, \
                             shrink controller.l1.parameter_set (L), or change the reference model"
                        ),
                    ));
                }
                Ok(())
            }
            ControllerKind::Pi => self.pi.validate("controller.pi"),
            ControllerKind::Backstepping => self.backstepping.validate("controller.backstepping"),
            ControllerKind::OpenLoop => Ok(()),
            ControllerKind::External => match self.command.first() {
                None => Err(err(
                    "controller.command",
                    "missing",
                    "kind = \"external\" runs a program: give it with its arguments, e.g. \
                     command = [\"python3\", \"examples/python/pi_controller.py\"]",
                )),
                Some(program) if program.trim().is_empty() => Err(err(
                    "controller.command[0]",
                    format!("{program:?}"),
                    "the program to run: a name on PATH or a path, e.g. \"python3\"",
                )),
                Some(_) => Ok(()),
            },
        }
    }

    /// The actuator model backstepping evaluates.
    pub fn backstepping_model(&self) -> Option<&ActuatorParams> {
        self.backstepping
            .model
            .as_ref()
            .or(self.inverse.as_ref().map(|i| &i.model))
    }
}
