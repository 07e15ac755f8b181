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

/// A test aid: make the new controller fail on purpose, to exercise the rollback paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Exit with an error before announcing itself.
    CrashAtStart,
    /// Send a NaN field from the `after_commands`-th command on.
    Nan,
    /// Stop answering from the `after_commands`-th command on (it misses its deadlines).
    Stall,
}

/// `fault = { kind = "nan", after_commands = 15 }`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What goes wrong.
    pub kind: FaultKind,
    /// Commands answered normally before it does.
    #[serde(default)]
    pub after_commands: u64,
}

impl Fault {
    /// `kind:after` for the candidate's environment.
    pub fn encode(&self) -> String {
        let k = match self.kind {
            FaultKind::CrashAtStart => "crash_at_start",
            FaultKind::Nan => "nan",
            FaultKind::Stall => "stall",
        };
        format!("{k}:{}", self.after_commands)
    }

    /// Inverse of [`Fault::encode`].
    pub fn decode(s: &str) -> Option<Fault> {
        let (k, n) = s.split_once(':')?;
        let kind = match k {
            "crash_at_start" => FaultKind::CrashAtStart,
            "nan" => FaultKind::Nan,
            "stall" => FaultKind::Stall,
            _ => return None,
        };
        Some(Fault {
            kind,
            after_commands: n.parse().ok()?,
        })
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
            if f.kind == FaultKind::CrashAtStart && f.after_commands != 0 {
                return Err(ParamError::new(
                    format!("{key}.fault.after_commands"),
                    f.after_commands,
                    "crash_at_start happens before any command; remove after_commands",
                ));
            }
        }
        let c = candidate_controller(running, self, key)?;
        controllers::build(&c, g.period_s(), reference).map_err(|e| {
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
            Fault {
                kind: FaultKind::Nan,
                after_commands: 15,
            },
            Fault {
                kind: FaultKind::CrashAtStart,
                after_commands: 0,
            },
            Fault {
                kind: FaultKind::Stall,
                after_commands: 3,
            },
        ] {
            assert_eq!(Fault::decode(&f.encode()), Some(f));
        }
        assert_eq!(Fault::decode("boom:1"), None);
    }
}
