//! The run config: one TOML file (or the embedded default) plus `--set` overrides, checked
//! completely before any process starts.
//!
//! Top-level tables: `[group]` and `[record]` (this crate), `[plant]`
//! (`plant::simulator::PlantConfig`), `[controller]` (`controllers::ControllerConfig`),
//! `[estimator]` (`estimator::EstimatorConfig`, optional), `[reference]`
//! (`plant::signal::Signal`). Every error — unknown key, wrong type, out-of-range value,
//! missing table — becomes a [`ConfigError`] naming the key, the value, the line and the fix.
//!
//! ```
//! use hysteron_config::{load, Input};
//! let loaded = load(&Input::Embedded, &["group.duration_s=2".into()]).unwrap();
//! assert_eq!(loaded.config.group.cycles(), 2 * loaded.config.group.rate_hz as u64);
//! let err = load(&Input::Embedded, &["group.rate_hz=-5".into()]).unwrap_err();
//! assert_eq!(err.key, "group.rate_hz");
//! ```

pub mod bridge;
pub mod group;
pub mod source;
pub mod swap;

use group::{GroupConfig, RecordConfig};
use plant::ParamError;
use serde::{Deserialize, Serialize};
use source::{apply_overrides, line_at, line_of, value_text, ConfigError, Origin, Override};
use std::path::{Path, PathBuf};

/// `configs/default.toml`, compiled in so `hysteron up` works from any folder.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/default.toml");

/// Root tables, in the order they are documented.
pub const ROOT_TABLES: [&str; 7] = [
    "group",
    "plant",
    "controller",
    "estimator",
    "reference",
    "record",
    "bridge",
];

/// The whole run config.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// `[group]`.
    pub group: GroupConfig,
    /// `[plant]`.
    pub plant: plant::simulator::PlantConfig,
    /// `[controller]`.
    pub controller: controllers::ControllerConfig,
    /// `[estimator]`; absent = no estimator process.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<estimator::EstimatorConfig>,
    /// `[reference]`: r(t).
    pub reference: plant::signal::Signal,
    /// `[record]`.
    #[serde(default)]
    pub record: RecordConfig,
    /// `[[swap]]`: scheduled live swaps of the controller process.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub swap: Vec<crate::swap::SwapSpec>,
    /// `[bridge]`: the group's Zenoh bridge; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<bridge::BridgeConfig>,
}

impl RunConfig {
    /// True when an estimator process runs.
    pub fn estimator_enabled(&self) -> bool {
        self.estimator.as_ref().is_some_and(|e| e.enabled)
    }

    /// The bridge's table when a bridge process runs.
    pub fn bridge(&self) -> Option<&bridge::BridgeConfig> {
        self.bridge.as_ref().filter(|b| b.enabled)
    }

    /// The actuator model the estimator runs (its own, or the inverse filter's).
    pub fn estimator_model(&self) -> Option<&plant::ActuatorParams> {
        let e = self.estimator.as_ref()?;
        let fallback = self.controller.inverse.as_ref().map(|i| &i.model);
        e.resolve_model(fallback).ok().map(|(m, _)| m)
    }
}

/// Where the config text comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// `configs/default.toml` compiled into the binary.
    Embedded,
    /// A file.
    File(PathBuf),
}

/// A loaded, fully validated config.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The config.
    pub config: RunConfig,
    /// TOML text after overrides: what the nodes are given.
    pub resolved_text: String,
    /// Where it came from.
    pub origin: Origin,
}

/// Read, override, parse and validate. Any failure is a [`ConfigError`] (exit code 2).
pub fn load(input: &Input, sets: &[String]) -> Result<Loaded, ConfigError> {
    let (text, origin) = match input {
        Input::Embedded => (DEFAULT_CONFIG.to_string(), Origin::Embedded),
        Input::File(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ConfigError {
                key: String::new(),
                value: String::new(),
                location: p.display().to_string(),
                problem: format!("cannot read the config file: {e}"),
                fix: "give the path of a TOML config, e.g. configs/default.toml".into(),
            })?;
            (text, Origin::File(p.display().to_string()))
        }
    };
    let overrides = sets
        .iter()
        .map(|s| Override::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    // Syntax first, against the user's own text, so the line is theirs.
    if let Err(e) = toml_edit::Document::parse(text.as_str()) {
        let line = e.span().map(|s| line_at(&text, s.start));
        return Err(ConfigError {
            key: String::new(),
            value: String::new(),
            location: match line {
                Some(l) => format!("{origin} line {l}"),
                None => origin.to_string(),
            },
            problem: format!("TOML syntax: {}", e.message()),
            fix: "fix the TOML syntax at that line".into(),
        });
    }
    let resolved = apply_overrides(&text, &overrides)?;
    let ctx = Ctx {
        original: &text,
        resolved: &resolved,
        origin: &origin,
        overrides: &overrides,
    };
    // Wake-up times not written are `auto` (sized by the controller, from start values that
    // fit the period); written ones are checked as written.
    let config: RunConfig = toml::from_str(&resolved).map_err(|e| ctx.serde_error(&e))?;
    validate(&config).map_err(|e| ctx.param_error(e))?;
    Ok(Loaded {
        config,
        resolved_text: resolved,
        origin,
    })
}

/// Load from an optional path (`None` = embedded default).
pub fn load_path(path: Option<&Path>, sets: &[String]) -> Result<Loaded, ConfigError> {
    match path {
        Some(p) => load(&Input::File(p.to_path_buf()), sets),
        None => load(&Input::Embedded, sets),
    }
}

/// Every check that needs no process: each library's `validate`, the cross-table rules, and
/// building the plant and the controller once (what fails there would fail at start).
pub fn validate(cfg: &RunConfig) -> Result<(), ParamError> {
    cfg.group.validate()?;
    cfg.record.validate()?;
    if let Some(b) = &cfg.bridge {
        b.validate()?;
    }
    cfg.plant.validate().map_err(|e| normalize(e, "plant"))?;
    cfg.reference
        .validate("reference")
        .map_err(|e| normalize(e, "reference"))?;
    cfg.controller
        .validate()
        .map_err(|e| normalize(e, "controller"))?;
    if let Some(est) = &cfg.estimator {
        est.validate().map_err(|e| normalize(e, "estimator"))?;
        if est.enabled {
            if !cfg.plant.u_measurable {
                return Err(ParamError::new(
                    "estimator.enabled",
                    true,
                    "the estimator fits the actuator from its measured output u: set \
                     plant.u_measurable = true, or estimator.enabled = false",
                ));
            }
            let fallback = cfg.controller.inverse.as_ref().map(|i| &i.model);
            let (model, key) = est
                .resolve_model(fallback)
                .map_err(|e| normalize(e, "estimator"))?;
            est.validate_with_model(model, key).map_err(|e| {
                if key.is_empty() {
                    // The shared model sits in [controller.inverse.model].
                    let k = e.key.clone();
                    if k.starts_with("density")
                        || k.starts_with("kernel")
                        || k.starts_with("output")
                    {
                        ParamError::new(format!("controller.inverse.model.{k}"), e.value, e.fix)
                    } else {
                        normalize(e, "estimator")
                    }
                } else {
                    normalize(e, "estimator")
                }
            })?;
        }
    }
    let period = cfg.group.period_s();
    plant::simulator::PlantSimulator::new(&cfg.plant, period).map_err(|e| normalize(e, "plant"))?;
    controllers::check(&cfg.controller, period, &cfg.reference)
        .map_err(|e| normalize(e, "controller"))?;
    validate_swaps(cfg)?;
    Ok(())
}

impl swap::SwapSpec {
    /// [`swap::SwapSpec::check`] against the run config the swap happens in: the new
    /// controller derives from its `[controller]` table, replacing a controller of kind `from`.
    pub fn validate(
        &self,
        key: &str,
        cfg: &RunConfig,
        from: controllers::ControllerKind,
    ) -> Result<(), ParamError> {
        self.check(key, &cfg.group, &cfg.controller, &cfg.reference, from)
    }
}

/// Checks of `[[swap]]` for [`validate`]: each spec, in increasing `at_s`, each one's
/// controller buildable.
fn validate_swaps(cfg: &RunConfig) -> Result<(), ParamError> {
    let mut from = cfg.controller.kind;
    let mut last: Option<f64> = None;
    for (i, s) in cfg.swap.iter().enumerate() {
        let key = format!("swap[{i}]");
        let Some(t) = s.at_s else {
            return Err(ParamError::new(
                format!("{key}.at_s"),
                "missing",
                "a scheduled swap needs at_s, the plant time (s) it happens at, e.g. at_s = 2.0",
            ));
        };
        if let Some(prev) = last {
            if t <= prev {
                return Err(ParamError::new(
                    format!("{key}.at_s"),
                    t,
                    format!("swaps run one at a time in order: give an at_s after {prev} s"),
                ));
            }
        }
        s.validate(&key, cfg, from)?;
        last = Some(t);
        from = s.controller;
    }
    Ok(())
}

/// Library errors carry keys relative to their table or already absolute; make them absolute.
fn normalize(mut e: ParamError, table: &str) -> ParamError {
    let first = e.key.split(['.', '[']).next().unwrap_or("");
    if !ROOT_TABLES.contains(&first) {
        e = e.prefixed(table);
    }
    e
}

struct Ctx<'a> {
    original: &'a str,
    resolved: &'a str,
    origin: &'a Origin,
    overrides: &'a [Override],
}

fn backticked(msg: &str, after: &str) -> Option<String> {
    let i = msg.find(after)? + after.len();
    let rest = &msg[i..];
    let a = rest.find('`')? + 1;
    let b = rest[a..].find('`')? + a;
    Some(rest[a..b].to_string())
}

/// The alternatives serde lists: "expected one of `a`, `b`", "expected `a` or `b`".
fn expected_list(msg: &str) -> Option<String> {
    let i = msg.find("expected ")? + "expected ".len();
    let rest = msg[i..].strip_prefix("one of ").unwrap_or(&msg[i..]);
    rest.contains('`')
        .then(|| rest.replace('`', "").trim().to_string())
}

impl Ctx<'_> {
    fn location(&self, key: &str) -> String {
        if let Some(o) = self.overrides.iter().rev().find(|o| {
            key == o.key
                || key.starts_with(&format!("{}.", o.key))
                || o.key.starts_with(&format!("{key}."))
        }) {
            return format!("--set {}={}", o.key, o.raw);
        }
        match line_of(self.original, key) {
            Some(l) => format!("{} line {l}", self.origin),
            None => self.origin.to_string(),
        }
    }

    fn serde_error(&self, e: &toml::de::Error) -> ConfigError {
        let msg = e.message().trim().to_string();
        let span = e.span();
        let whole = span
            .as_ref()
            .is_none_or(|s| s.start == 0 && s.end >= self.resolved.len().saturating_sub(1));
        let at = if whole {
            None
        } else {
            span.and_then(|s| source::path_at(self.resolved, s.start))
        };
        let join = |base: Option<&str>, k: &str| match base {
            Some(b) if !b.is_empty() => format!("{b}.{k}"),
            _ => k.to_string(),
        };
        let (key, problem, fix) = if let Some(missing) = backticked(&msg, "missing field") {
            let key = join(at.as_deref(), &missing);
            let table = key.rsplit_once('.').map(|(t, _)| t.to_string());
            let fix = match table {
                Some(t) => format!("add `{missing} = …` to [{t}] (see configs/default.toml)"),
                None => format!(
                    "add the [{missing}] table (see configs/default.toml for a complete config)"
                ),
            };
            (key, format!("required key `{missing}` is missing"), fix)
        } else if let Some(unknown) = backticked(&msg, "unknown field") {
            let key = match &at {
                Some(p) if p.ends_with(&unknown) => p.clone(),
                other => join(other.as_deref(), &unknown),
            };
            let fix = match expected_list(&msg) {
                Some(list) => format!("remove it, or use one of: {list}"),
                None => "remove it: this table takes no such key".into(),
            };
            (key, format!("unknown key `{unknown}`"), fix)
        } else if let Some(variant) = backticked(&msg, "unknown variant") {
            let fix = match expected_list(&msg) {
                Some(list) => format!("use one of: {list}"),
                None => "use one of the documented names".into(),
            };
            (
                at.clone().unwrap_or_default(),
                format!("unknown name `{variant}`"),
                fix,
            )
        } else if msg.starts_with("invalid type") {
            let expected = msg
                .split("expected ")
                .nth(1)
                .unwrap_or("the documented type")
                .to_string();
            (
                at.clone().unwrap_or_default(),
                msg.clone(),
                format!("give {expected}"),
            )
        } else {
            (
                at.clone().unwrap_or_default(),
                msg.clone(),
                "see configs/default.toml for a valid example".into(),
            )
        };
        ConfigError {
            value: value_text(self.resolved, &key).unwrap_or_default(),
            location: self.location(&key),
            key,
            problem,
            fix,
        }
    }

    fn param_error(&self, e: ParamError) -> ConfigError {
        let written = value_text(self.resolved, &e.key);
        ConfigError {
            value: written.unwrap_or_else(|| e.value.clone()),
            location: self.location(&e.key),
            problem: format!("out of range or inconsistent (value {})", e.value),
            fix: e.fix,
            key: e.key,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load_with(sets: &[&str]) -> Result<Loaded, ConfigError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        load(&Input::Embedded, &sets)
    }

    #[test]
    fn default_config_is_valid() {
        let l = load_with(&[]).unwrap();
        assert_eq!(l.config.group.rate_hz, 1000.0);
        assert_eq!(l.config.group.duration_s, 10.0);
        assert_eq!(l.config.group.mode, group::Mode::Realtime);
        assert_eq!(l.config.controller.kind, controllers::ControllerKind::L1);
    }

    #[test]
    fn errors_name_key_line_and_fix() {
        let e = load_with(&["group.rate_hz=-5"]).unwrap_err();
        assert_eq!(e.key, "group.rate_hz");
        assert_eq!(e.value, "-5");
        assert!(e.location.contains("--set"), "{e}");
        let e = load_with(&["group.rat_hz=5"]).unwrap_err();
        assert_eq!(e.key, "group.rat_hz", "{e}");
        assert!(e.fix.contains("rate_hz"), "{e}");
        let e = load_with(&["group.mode=fast"]).unwrap_err();
        assert_eq!(e.key, "group.mode", "{e}");
        assert!(e.fix.contains("lockstep"), "{e}");
        let e = load_with(&["controller.kind=pid"]).unwrap_err();
        assert_eq!(e.key, "controller.kind", "{e}");
        let e = load_with(&["group.duration_s=\"long\""]).unwrap_err();
        assert_eq!(e.key, "group.duration_s", "{e}");
    }

    #[test]
    fn line_numbers_point_into_the_file() {
        let text = DEFAULT_CONFIG.replace("rate_hz = 1000", "rate_hz = 0");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, &text).unwrap();
        let e = load(&Input::File(p.clone()), &[]).unwrap_err();
        assert_eq!(e.key, "group.rate_hz");
        let line = text.lines().position(|l| l.starts_with("rate_hz")).unwrap() + 1;
        assert!(e.location.ends_with(&format!("line {line}")), "{e}");
    }
}

#[cfg(test)]
mod swap_tests {
    use super::swap::*;
    use super::*;
    use controllers::ControllerKind;

    fn cfg() -> RunConfig {
        load(&Input::Embedded, &[]).unwrap().config
    }

    #[test]
    fn candidate_table_takes_kind_and_overrides() {
        let c = cfg();
        let mut s = SwapSpec::live(ControllerKind::L1);
        s.overrides = vec!["controller.l1.adaptation_gain=2.0e4".into()];
        let n = candidate_controller(&c.controller, &s, "swap").unwrap();
        assert_eq!(n.kind, ControllerKind::L1);
        assert_eq!(
            serde_json::to_value(&n.l1).unwrap()["adaptation_gain"],
            2.0e4
        );
        // Without overrides the table round-trips to the running one (the bumpless check
        // compares them).
        let same = candidate_controller(&c.controller, &SwapSpec::live(ControllerKind::L1), "swap")
            .unwrap();
        assert_eq!(
            serde_json::to_value(&same).unwrap(),
            serde_json::to_value(&c.controller).unwrap()
        );
        let m = candidate_controller(&c.controller, &SwapSpec::live(ControllerKind::Mrac), "swap")
            .unwrap();
        assert_eq!(m.kind, ControllerKind::Mrac);
    }

    #[test]
    fn overrides_outside_the_controller_are_refused() {
        let c = cfg();
        let mut s = SwapSpec::live(ControllerKind::L1);
        s.overrides = vec![
            "controller.l1.input_gain=2".into(),
            "plant.substeps=3".into(),
        ];
        let e = candidate_controller(&c.controller, &s, "swap[0]").unwrap_err();
        assert_eq!(e.key, "swap[0].overrides[1]");
        s.overrides = vec!["controller.kind=mrac".into()];
        assert_eq!(
            candidate_controller(&c.controller, &s, "swap")
                .unwrap_err()
                .key,
            "swap.overrides[0]"
        );
        s.overrides = vec!["controller.l1.no_such_key=1".into()];
        let e = candidate_controller(&c.controller, &s, "swap").unwrap_err();
        assert_eq!(e.key, "swap.overrides");
        assert!(e.fix.contains("no_such_key"), "{}", e.fix);
    }

    #[test]
    fn scheduled_swaps_are_checked_in_order() {
        let mut c = cfg();
        let mut a = SwapSpec::live(ControllerKind::Mrac);
        a.at_s = Some(3.0);
        let mut b = SwapSpec::live(ControllerKind::L1);
        b.at_s = Some(2.0);
        c.swap = vec![a.clone(), b.clone()];
        assert_eq!(validate_swaps(&c).unwrap_err().key, "swap[1].at_s");
        b.at_s = Some(5.0);
        b.handover = HandoverMode::Import; // mrac → l1 cannot import
        c.swap = vec![a.clone(), b.clone()];
        assert_eq!(validate_swaps(&c).unwrap_err().key, "swap[1].handover");
        b.handover = HandoverMode::Auto;
        c.swap = vec![a.clone(), b];
        validate_swaps(&c).unwrap();
        a.at_s = Some(99.0);
        c.swap = vec![a];
        assert_eq!(validate_swaps(&c).unwrap_err().key, "swap[0].at_s");
    }

    #[test]
    fn timeout_must_cover_the_handover() {
        let c = cfg();
        let mut s = SwapSpec::live(ControllerKind::Mrac);
        s.shadow_periods = 40_000; // 40 s at 1 kHz
        let e = s.validate("swap", &c, ControllerKind::L1).unwrap_err();
        assert_eq!(e.key, "swap.timeout_s");
        s.timeout_s = 60.0;
        s.validate("swap", &c, ControllerKind::L1).unwrap();
    }
}
