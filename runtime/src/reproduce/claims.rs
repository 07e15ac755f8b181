//! The claims file (`reproduce/claims.toml`): one `[[claim]]` row per quantitative statement of
//! the seed, one `[[figure]]` row per figure of its results chapters. Adding a claim is adding
//! a row; the quantities a row can name are [`super::measure`]'s.

use serde::{Deserialize, Serialize};

/// The claims file, embedded in the binary so `hysteron reproduce` needs nothing beside it.
pub const CLAIMS: &str = include_str!("../../../reproduce/claims.toml");

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimsFile {
    /// The claims, in report order.
    #[serde(rename = "claim")]
    pub claims: Vec<Claim>,
    /// The figures, in report order.
    #[serde(default, rename = "figure")]
    pub figures: Vec<Figure>,
}

/// How well a claim is reproduced, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Our figure is outside both the seed's tolerance and our recorded band: something changed.
    Regressed,
    /// The seed's statement cannot be checked as stated (`why` says what we measure instead).
    NotReproducible,
    /// Our figure is outside the seed's tolerance, inside our recorded band (`why` says why).
    Differs,
    /// Our figure is inside the seed's tolerance or on the side the seed says.
    Reproduced,
}

impl Verdict {
    /// As the report writes it.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Differs => "differs",
            Verdict::NotReproducible => "not reproducible",
            Verdict::Regressed => "REGRESSED",
        }
    }
}

/// A value with a tolerance, or a direction: `about ± tol` (or `± rel·|about|`), `> min`,
/// `< max`, or both bounds.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Band {
    /// The value the statement gives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub about: Option<f64>,
    /// Absolute tolerance around `about`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tol: Option<f64>,
    /// Relative tolerance around `about`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rel: Option<f64>,
    /// Strictly above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// Strictly below.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
}

impl Band {
    /// The band is a real constraint (a row must give at least one bound).
    pub fn is_set(&self) -> bool {
        self.about.is_some() || self.min.is_some() || self.max.is_some()
    }

    /// `x` is in the band (NaN never is).
    pub fn holds(&self, x: f64) -> bool {
        if !x.is_finite() {
            return false;
        }
        if let Some(a) = self.about {
            let tol = self
                .tol
                .unwrap_or(0.0)
                .max(self.rel.unwrap_or(0.0) * a.abs());
            if (x - a).abs() > tol {
                return false;
            }
        }
        self.min.is_none_or(|m| x > m) && self.max.is_none_or(|m| x < m)
    }

    /// "≈ 0.62 ± 0.02", "> 10", "< 0.01", "(0.25, 0.6)".
    pub fn describe(&self, unit: &str) -> String {
        let u = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let mut parts = vec![];
        if let Some(a) = self.about {
            let tol = match (self.tol, self.rel) {
                (Some(t), _) => format!(" ± {}", fmt(t)),
                (None, Some(r)) => format!(" ± {} %", fmt(100.0 * r)),
                _ => String::new(),
            };
            parts.push(format!("≈ {}{tol}{u}", fmt(a)));
        }
        match (self.min, self.max) {
            (Some(lo), Some(hi)) => parts.push(format!("in ({}, {}){u}", fmt(lo), fmt(hi))),
            (Some(lo), None) => parts.push(format!("> {}{u}", fmt(lo))),
            (None, Some(hi)) => parts.push(format!("< {}{u}", fmt(hi))),
            _ => {}
        }
        parts.join(", ")
    }
}

/// A figure as the tables print it: 5 significant digits.
pub fn fmt(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let a = x.abs();
    if a == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&a) {
        let digits = (4 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{x:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.4e}")
    }
}

/// One quantitative statement of the seed and how we measure it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    /// Stable id (`hysteron reproduce --claim ID` reruns it alone).
    pub id: String,
    /// Chapter of the seed.
    pub chapter: u32,
    /// Where in the seed: section, figure, equation.
    pub source: String,
    /// The seed's statement, quoted briefly.
    pub statement: String,
    /// The quantity we measure (a [`super::measure`] name).
    pub quantity: String,
    /// What the quantity is, in words.
    pub measures: String,
    /// Unit of the quantity ("" for none).
    #[serde(default)]
    pub unit: String,
    /// Scenario `configs/<config>.toml` (model-level checks may name one for their parameters).
    #[serde(default)]
    pub config: Option<String>,
    /// `--set` overrides of the scenario.
    #[serde(default)]
    pub sets: Vec<String>,
    /// A second run the quantity compares with (same config, these overrides instead).
    #[serde(default)]
    pub versus: Option<Vec<String>>,
    /// Time window [t0, t1) in s; negative bounds count from the end (default: last quarter).
    #[serde(default)]
    pub window: Option<[f64; 2]>,
    /// Angular frequency for a lag (rad/s).
    #[serde(default)]
    pub omega: Option<f64>,
    /// Angular frequencies of a multi-frequency reference, for a lag spread (rad/s).
    #[serde(default)]
    pub omegas: Option<Vec<f64>>,
    /// Level relative to the amplitude, for a settling time.
    #[serde(default)]
    pub level: Option<f64>,
    /// A signal name, for a maximum.
    #[serde(default)]
    pub signal: Option<String>,
    /// The true parameters an estimate is compared with.
    #[serde(default)]
    pub truth: Option<Vec<f64>>,
    /// θ values for a design threshold.
    #[serde(default)]
    pub theta: Option<[f64; 2]>,
    /// What the seed's statement needs.
    pub seed: Band,
    /// Our recorded figure's band, where it is not the seed's (differs, not reproducible).
    #[serde(default)]
    pub ours: Option<Band>,
    /// The verdict recorded for this claim: a run must do at least as well.
    pub recorded: Verdict,
    /// Why it differs or cannot be reproduced (the erratum where one applies).
    #[serde(default)]
    pub why: String,
    /// The NOTES.md erratum the reading rests on.
    #[serde(default)]
    pub erratum: Option<u32>,
    /// Skipped by `--quick` (a slow model-level study).
    #[serde(default)]
    pub slow: bool,
}

impl Claim {
    /// The verdict for `measured`.
    pub fn verdict(&self, measured: f64) -> Verdict {
        if self.seed.holds(measured) {
            return Verdict::Reproduced;
        }
        match &self.ours {
            Some(b) if b.holds(measured) => match self.recorded {
                Verdict::NotReproducible => Verdict::NotReproducible,
                _ => Verdict::Differs,
            },
            _ => Verdict::Regressed,
        }
    }
}

/// One figure of the seed and the signals that correspond to it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Figure {
    /// File stem of the PNG.
    pub id: String,
    /// Chapter of the seed.
    pub chapter: u32,
    /// The seed's figure and caption, briefly.
    pub source: String,
    /// Scenario (`major_loop` for the Table 2.1 loop, which has none).
    pub config: String,
    /// Overrides of the scenario.
    #[serde(default)]
    pub sets: Vec<String>,
    /// A second run on the same config (signals `versus:NAME`).
    #[serde(default)]
    pub versus: Option<Vec<String>>,
    /// Panels, one PNG each.
    pub panel: Vec<Panel>,
}

/// One panel: signals against time.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// y-axis label.
    pub ylabel: String,
    /// [signal, legend] pairs.
    pub signals: Vec<[String; 2]>,
    /// Time window [t0, t1) in s (default: the whole run).
    #[serde(default)]
    pub window: Option<[f64; 2]>,
}

/// The embedded claims file, checked.
pub fn load() -> Result<ClaimsFile, String> {
    parse(CLAIMS)
}

/// Parses and checks a claims file: unique ids, a seed band on every claim, a band of ours on
/// every claim recorded as other than reproduced.
pub fn parse(text: &str) -> Result<ClaimsFile, String> {
    let f: ClaimsFile = toml::from_str(text).map_err(|e| format!("claims file: {e}"))?;
    let mut seen = std::collections::BTreeSet::new();
    for c in &f.claims {
        if !seen.insert(c.id.as_str()) {
            return Err(format!("claims file: claim {} appears twice", c.id));
        }
        if !c.seed.is_set() {
            return Err(format!("claims file: claim {} has no seed band", c.id));
        }
        if c.recorded == Verdict::Regressed {
            return Err(format!(
                "claims file: claim {} is recorded as regressed",
                c.id
            ));
        }
        if c.recorded != Verdict::Reproduced && c.ours.as_ref().is_none_or(|b| !b.is_set()) {
            return Err(format!(
                "claims file: claim {} is recorded as {} without a band of ours",
                c.id,
                c.recorded.name()
            ));
        }
        if c.recorded != Verdict::Reproduced && c.why.is_empty() {
            return Err(format!("claims file: claim {} says no why", c.id));
        }
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claim(recorded: Verdict, ours: Option<Band>) -> Claim {
        let text = "id = \"x\"\nchapter = 4\nsource = \"s\"\nstatement = \"s\"\nquantity = \"lag\"\n\
                    measures = \"m\"\nseed = { about = 0.62, tol = 0.02 }\nrecorded = \"reproduced\"\n";
        let mut c: Claim = toml::from_str(text).unwrap();
        c.recorded = recorded;
        c.ours = ours;
        c
    }

    #[test]
    fn a_figure_outside_both_bands_regresses() {
        let c = claim(Verdict::Reproduced, None);
        assert_eq!(c.verdict(0.63), Verdict::Reproduced);
        assert_eq!(c.verdict(0.7), Verdict::Regressed);
        assert_eq!(c.verdict(f64::NAN), Verdict::Regressed);
        let ours = Band {
            min: Some(0.6),
            max: Some(1.0),
            ..Default::default()
        };
        let c = claim(Verdict::Differs, Some(ours.clone()));
        assert_eq!(c.verdict(0.7), Verdict::Differs);
        assert_eq!(c.verdict(0.62), Verdict::Reproduced);
        assert_eq!(c.verdict(2.0), Verdict::Regressed);
        let c = claim(Verdict::NotReproducible, Some(ours));
        assert_eq!(c.verdict(0.7), Verdict::NotReproducible);
        assert!(Verdict::Regressed < Verdict::NotReproducible);
        assert!(Verdict::NotReproducible < Verdict::Differs);
        assert!(Verdict::Differs < Verdict::Reproduced);
    }

    #[test]
    fn the_claims_file_parses_and_every_row_is_complete() {
        let f = load().unwrap();
        assert!(f.claims.len() >= 20);
        for ch in 2..=7 {
            assert!(f.claims.iter().any(|c| c.chapter == ch), "chapter {ch}");
        }
        assert!(parse("[[claim]]\nid = \"a\"").is_err());
    }

    #[test]
    fn bands_read_as_the_statement_says() {
        let b: Band = toml::from_str("about = 0.62\ntol = 0.02").unwrap();
        assert_eq!(b.describe("s"), "≈ 0.62 ± 0.02 s");
        let b: Band = toml::from_str("min = 10.0").unwrap();
        assert_eq!(b.describe("s"), "> 10 s");
        assert!(b.holds(11.0) && !b.holds(10.0));
    }
}
