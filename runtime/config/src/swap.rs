//! `[[swap]]`: scheduled controller swaps of a run config, and the same spec as sent by
//! `hysteron swap` for a live one.
//!
//! A spec names the controller kind to swap to and `overrides` of `controller.*` keys, with the
//! `--set` syntax. The new controller's config is the run's `[controller]` table with
//! `kind = controller` and those overrides (overrides do not accumulate from swap to swap).
//! The handover is `import` (same kind: the new controller continues from the running one's
//! exported state) or `shadow` (it computes commands from the live samples for
//! `shadow_periods` before it drives); `auto` picks `import` for the same kind.
//!
//! ```
//! use hysteron_config::swap::{SwapSpec, HandoverMode};
//! let s: SwapSpec = toml::from_str("at_s = 2.0\ncontroller = \"mrac\"\nshadow_periods = 300").unwrap();
//! assert_eq!(s.handover, HandoverMode::Auto);
//! assert_eq!(s.shadow_periods, 300);
//! assert_eq!(s.confirm_periods, 50);
//! ```

use crate::group::GroupConfig;
use crate::source::{apply_overrides, Override};
use controllers::{ControllerConfig, ControllerKind};
use plant::signal::Signal;
use plant::ParamError;
use serde::{Deserialize, Serialize};

/// How the new controller takes over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandoverMode {
    /// `import` for the same kind, `shadow` for another.
    #[default]
    Auto,
    /// Continue from the running controller's exported state (same kind only).
    Import,
    /// Compute commands from the live samples without driving, then switch.
    Shadow,
}

/// A test aid: make the new controller fail on purpose, to exercise the rollback paths and
/// the plant's command checks. From the `after_commands`-th command on, each command is:
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// (none: the process aborts before announcing itself).
    CrashAtStart,
    /// sent with a NaN field.
    Nan,
    /// not sent (the process stays alive and misses its deadlines).
    Stall,
    /// sent with a +∞ field.
    Inf,
    /// held back until `fraction` of a period after the sample was received, then sent.
    Late,
    /// sent with the previous sample's sequence instead of its own.
    StaleSeq,
    /// sent twice.
    Duplicate,
}

impl FaultKind {
    /// Every kind, with its config / `--fault` name.
    pub const NAMES: [(FaultKind, &'static str); 7] = [
        (FaultKind::CrashAtStart, "crash_at_start"),
        (FaultKind::Nan, "nan"),
        (FaultKind::Stall, "stall"),
        (FaultKind::Inf, "inf"),
        (FaultKind::Late, "late"),
        (FaultKind::StaleSeq, "stale_seq"),
        (FaultKind::Duplicate, "duplicate"),
    ];

    /// The config / `--fault` name.
    pub fn name(self) -> &'static str {
        FaultKind::NAMES
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("?", |(_, n)| n)
    }

    fn parse(s: &str) -> Option<FaultKind> {
        FaultKind::NAMES
            .iter()
            .find(|(_, n)| *n == s)
            .map(|(k, _)| *k)
    }
}

/// A late command's hold when the fault gives none, in periods after the sample was received:
/// past the default command window (0.5), so every late command is a miss.
pub const DEFAULT_LATE_FRACTION: f64 = 0.6;

/// `fault = { kind = "nan", after_commands = 15 }`, `fault = { kind = "late", fraction = 0.6 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What goes wrong.
    pub kind: FaultKind,
    /// Commands answered normally before it does.
    #[serde(default)]
    pub after_commands: u64,
    /// `late` only: the hold, in periods after the sample was received (default
    /// [`DEFAULT_LATE_FRACTION`]); in (0, 1) so the command still leaves before the next sample.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction: Option<f64>,
}

impl Fault {
    /// `kind` from the `after`-th command on, with the default fraction.
    pub fn new(kind: FaultKind, after_commands: u64) -> Fault {
        Fault {
            kind,
            after_commands,
            fraction: None,
        }
    }

    /// The hold of a `late` fault, periods.
    pub fn late_fraction(&self) -> f64 {
        self.fraction.unwrap_or(DEFAULT_LATE_FRACTION)
    }

    /// `kind:after` (`late:after:fraction` when a fraction is given) for the candidate's
    /// environment and `hysteron swap --fault`.
    pub fn encode(&self) -> String {
        match self.fraction {
            Some(f) => format!("{}:{}:{f}", self.kind.name(), self.after_commands),
            None => format!("{}:{}", self.kind.name(), self.after_commands),
        }
    }

    /// Inverse of [`Fault::encode`].
    pub fn decode(s: &str) -> Option<Fault> {
        let mut parts = s.split(':');
        let kind = FaultKind::parse(parts.next()?)?;
        let after_commands = parts.next()?.parse().ok()?;
        let fraction = match parts.next() {
            Some(f) => Some(f.parse().ok()?),
            None => None,
        };
        if parts.next().is_some() {
            return None;
        }
        Some(Fault {
            kind,
            after_commands,
            fraction,
        })
    }

    /// Range checks; `key` names the fault (`swap[0].fault`).
    pub fn check(&self, key: &str) -> Result<(), ParamError> {
        if self.kind == FaultKind::CrashAtStart && self.after_commands != 0 {
            return Err(ParamError::new(
                format!("{key}.after_commands"),
                self.after_commands,
                "crash_at_start happens before any command; remove after_commands",
            ));
        }
        if let Some(f) = self.fraction {
            if self.kind != FaultKind::Late {
                return Err(ParamError::new(
                    format!("{key}.fraction"),
                    f,
                    "only a \"late\" fault has a fraction; remove it",
                ));
            }
            if !(f.is_finite() && f > 0.0 && f < 1.0) {
                return Err(ParamError::new(
                    format!("{key}.fraction"),
                    f,
                    "give a hold in (0, 1) periods: the command must still leave before the next sample",
                ));
            }
        }
        Ok(())
    }
}

fn d_shadow() -> u32 {
    // 1 s at 1 kHz: the seed's L1 needs about that to settle its predictor from live samples
    // (MRAC → L1 on the ch. 4 plant, measured in lockstep at several switch times).
    1000
}
fn d_verify() -> u32 {
    10
}
fn d_confirm() -> u32 {
    50
}
fn d_max_misses() -> u32 {
    3
}
fn d_timeout() -> f64 {
    30.0
}

/// One swap: an entry of `[[swap]]`, or what `hysteron swap` sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapSpec {
    /// Plant time of a scheduled swap, s (required in `[[swap]]`, unused live).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_s: Option<f64>,
    /// Kind of the new controller.
    pub controller: ControllerKind,
    /// `controller.*` overrides, `key.path=value` as with `--set`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<String>,
    /// `auto` | `import` | `shadow`.
    #[serde(default)]
    pub handover: HandoverMode,
    /// Shadow warm-up length, periods.
    #[serde(default = "d_shadow")]
    pub shadow_periods: u32,
    /// Import: periods the new controller's commands are compared with the running one's
    /// before it drives.
    #[serde(default = "d_verify")]
    pub verify_periods: u32,
    /// Periods the new controller drives (the old one still computing, ready to take over)
    /// before the old process is stopped.
    #[serde(default = "d_confirm")]
    pub confirm_periods: u32,
    /// Deadlines in a row the new controller may miss before it is abandoned.
    #[serde(default = "d_max_misses")]
    pub max_misses: u32,
    /// Wall-clock limit of the whole handover (start to confirmation), s.
    #[serde(default = "d_timeout")]
    pub timeout_s: f64,
    /// Test aid, see [`Fault`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<Fault>,
}

impl SwapSpec {
    /// A live swap to `controller` with the defaults.
    pub fn live(controller: ControllerKind) -> Self {
        SwapSpec {
            at_s: None,
            controller,
            overrides: Vec::new(),
            handover: HandoverMode::Auto,
            shadow_periods: d_shadow(),
            verify_periods: d_verify(),
            confirm_periods: d_confirm(),
            max_misses: d_max_misses(),
            timeout_s: d_timeout(),
            fault: None,
        }
    }

    /// Import or shadow, given the running controller's kind.
    pub fn mode(&self, from: ControllerKind) -> HandoverMode {
        match self.handover {
            HandoverMode::Auto if from == self.controller => HandoverMode::Import,
            HandoverMode::Auto => HandoverMode::Shadow,
            m => m,
        }
    }

    /// Warm-up periods of the resolved mode.
    pub fn warm_periods(&self, from: ControllerKind) -> u32 {
        match self.mode(from) {
            HandoverMode::Import => self.verify_periods,
            _ => self.shadow_periods,
        }
    }

    /// The overrides plus `controller.kind`, as `--set` strings for the whole run config.
    pub fn sets(&self) -> Vec<String> {
        let mut v = vec![format!("controller.kind={}", self.controller.name())];
        v.extend(self.overrides.iter().cloned());
        v
    }

    /// Range and consistency checks; `key` is `swap[i]` (or `swap` for a live request),
    /// `running` the run's `[controller]` table the new one is derived from (its kind is
    /// `from`, the kind in charge when the swap happens). `RunConfig::validate_swap` is the
    /// same check given the whole config.
    pub fn check(
        &self,
        key: &str,
        g: &GroupConfig,
        running: &ControllerConfig,
        reference: &Signal,
        from: ControllerKind,
    ) -> Result<(), ParamError> {
        if let Some(t) = self.at_s {
            if !(t.is_finite() && t >= 0.0 && t < g.duration_s) {
                return Err(ParamError::new(
                    format!("{key}.at_s"),
                    t,
                    format!(
                        "give a plant time in [0, {}) s (group.duration_s)",
                        g.duration_s
                    ),
                ));
            }
        }
        for (name, v, lo) in [
            ("verify_periods", self.verify_periods, 1),
            ("confirm_periods", self.confirm_periods, 1),
            ("max_misses", self.max_misses, 1),
        ] {
            if v < lo || v > 1_000_000 {
                return Err(ParamError::new(
                    format!("{key}.{name}"),
                    v,
                    format!("give {lo}..=1000000 periods"),
                ));
            }
        }
        if self.shadow_periods > 1_000_000 {
            return Err(ParamError::new(
                format!("{key}.shadow_periods"),
                self.shadow_periods,
                "give 0..=1000000 periods",
            ));
        }
        let min_timeout = self.budget_periods(from) as f64 / g.rate_hz;
        if !(self.timeout_s.is_finite() && self.timeout_s > min_timeout && self.timeout_s <= 3600.0)
        {
            return Err(ParamError::new(
                format!("{key}.timeout_s"),
                self.timeout_s,
                format!(
                    "give more than the warm-up and confirmation take ({min_timeout} s at {} Hz) and at most 3600 s",
                    g.rate_hz
                ),
            ));
        }
        if self.handover == HandoverMode::Import && self.controller != from {
            return Err(ParamError::new(
                format!("{key}.handover"),
                "\"import\"",
                format!(
                    "a {} controller cannot import the state of a {} controller; use \"shadow\" or \"auto\"",
                    self.controller.name(),
                    from.name()
                ),
            ));
        }
        if let Some(f) = self.fault {
            f.check(&format!("{key}.fault"))?;
        }
        let c = candidate_controller(running, self, key)?;
        controllers::check(&c, g.period_s(), reference).map_err(|e| {
            ParamError::new(
                format!("{key}.overrides"),
                format!("{:?}", self.overrides),
                format!(
                    "the new controller cannot be built: `{}` = {}: {}",
                    e.key, e.value, e.fix
                ),
            )
        })?;
        Ok(())
    }

    /// Warm-up plus confirmation, periods.
    pub fn budget_periods(&self, from: ControllerKind) -> u64 {
        self.warm_periods(from) as u64 + self.confirm_periods as u64
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerTable {
    controller: ControllerConfig,
}

/// The new controller's `[controller]` table: `base` with `kind` and the overrides of `spec`.
/// Errors name `<key>.overrides[j]` (or `<key>.controller`).
pub fn candidate_controller(
    base: &ControllerConfig,
    spec: &SwapSpec,
    key: &str,
) -> Result<ControllerConfig, ParamError> {
    let mut overrides = vec![Override {
        key: "controller.kind".into(),
        raw: spec.controller.name().into(),
    }];
    for (j, o) in spec.overrides.iter().enumerate() {
        let okey = format!("{key}.overrides[{j}]");
        let parsed =
            Override::parse(o).map_err(|e| ParamError::new(&okey, format!("{o:?}"), e.fix))?;
        check_override_key(&parsed.key)
            .map_err(|fix| ParamError::new(&okey, format!("{o:?}"), fix))?;
        overrides.push(parsed);
    }
    let text = toml::to_string(&ControllerTable {
        controller: base.clone(),
    })
    .map_err(|e| {
        ParamError::new(
            key,
            "[controller]",
            format!("cannot restate the controller table: {e}"),
        )
    })?;
    let resolved = apply_overrides(&text, &overrides).map_err(|e| {
        ParamError::new(
            format!("{key}.overrides"),
            e.value,
            format!("{}: {}", e.problem, e.fix),
        )
    })?;
    let table: ControllerTable = toml::from_str(&resolved).map_err(|e| {
        ParamError::new(
            format!("{key}.overrides"),
            format!("{:?}", spec.overrides),
            format!(
                "the overridden [controller] table is invalid: {}",
                e.message().trim()
            ),
        )
    })?;
    table.controller.validate().map_err(|e| {
        ParamError::new(
            format!("{key}.overrides"),
            format!("{:?}", spec.overrides),
            format!(
                "the new controller is invalid: `{}` = {}: {}",
                e.key, e.value, e.fix
            ),
        )
    })?;
    Ok(table.controller)
}

/// A swap may change only the controller: `controller.<…>`, not its kind (that is `controller`).
pub fn check_override_key(k: &str) -> Result<(), String> {
    if k == "controller.kind" {
        return Err(
            "the kind is the swap's `controller` (--controller); remove this override".into(),
        );
    }
    if !k.starts_with("controller.") {
        return Err(format!(
            "a swap replaces only the controller: `{k}` is outside [controller]; give controller.* keys"
        ));
    }
    Ok(())
}

/// First sequence of a scheduled swap at `at_s`.
pub fn at_seq(at_s: f64, rate_hz: f64) -> u64 {
    (at_s * rate_hz).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_round_trip() {
        for f in [
            Fault::new(FaultKind::Nan, 15),
            Fault::new(FaultKind::CrashAtStart, 0),
            Fault::new(FaultKind::Stall, 3),
            Fault::new(FaultKind::Inf, 4),
            Fault::new(FaultKind::StaleSeq, 5),
            Fault::new(FaultKind::Duplicate, 6),
            Fault::new(FaultKind::Late, 7),
            Fault {
                fraction: Some(0.75),
                ..Fault::new(FaultKind::Late, 8)
            },
        ] {
            assert_eq!(Fault::decode(&f.encode()), Some(f));
        }
        assert_eq!(
            Fault::decode("nan:15"),
            Some(Fault::new(FaultKind::Nan, 15))
        );
        assert_eq!(Fault::decode("boom:1"), None);
        assert_eq!(Fault::decode("late:1:0.5:2"), None);
        assert_eq!(Fault::decode("late:1:x"), None);
    }

    #[test]
    fn a_late_fault_takes_a_fraction_in_0_1_and_only_it_does() {
        let late: SwapSpec = toml::from_str(
            "controller = \"l1\"\nfault = { kind = \"late\", after_commands = 3, fraction = 0.7 }",
        )
        .unwrap();
        let f = late.fault.unwrap();
        assert_eq!((f.kind, f.late_fraction()), (FaultKind::Late, 0.7));
        assert!(f.check("swap[0].fault").is_ok());
        assert_eq!(
            Fault::new(FaultKind::Late, 0).late_fraction(),
            DEFAULT_LATE_FRACTION
        );
        for bad in [0.0, 1.0, f64::NAN, -0.1] {
            let f = Fault {
                fraction: Some(bad),
                ..Fault::new(FaultKind::Late, 0)
            };
            assert_eq!(f.check("f").unwrap_err().key, "f.fraction", "{bad}");
        }
        let f = Fault {
            fraction: Some(0.5),
            ..Fault::new(FaultKind::Nan, 0)
        };
        assert_eq!(f.check("f").unwrap_err().key, "f.fraction");
        let e = Fault::new(FaultKind::CrashAtStart, 2)
            .check("f")
            .unwrap_err();
        assert_eq!(e.key, "f.after_commands");
    }
}
