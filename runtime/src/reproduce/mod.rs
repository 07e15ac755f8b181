//! `hysteron reproduce`: every quantitative claim of the seed, checked in one command, with
//! the plot of each figure of its results chapters.
//!
//! The claims and figures are rows of `reproduce/claims.toml` ([`claims`]); each names a
//! scenario of `configs/` and the quantity measured on it ([`measure`]). Scenarios run in
//! process and in lockstep ([`run`]), so the figures are those of
//! `hysteron up CONFIG --set group.mode=lockstep` and two runs give the same `reproduce.json`.
//!
//! Exit codes: 0 when every claim is at least what it is recorded as, 1 when one regresses
//! (named on stderr), 2 for an invalid input (an unknown chapter or claim, a bad `--set`).

pub mod claims;
pub mod measure;
pub mod run;
pub mod write;

use crate::error::CliError;
use claims::{Claim, Verdict};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// `hysteron reproduce` arguments.
#[derive(Args, Debug, Clone)]
pub struct ReproduceArgs {
    /// Only the claims and figures of this chapter of the seed (2–7).
    #[arg(long)]
    pub chapter: Option<u32>,
    /// Only this claim (by id; repeatable); no figures are drawn then.
    #[arg(long = "claim", value_name = "ID")]
    pub claims: Vec<String>,
    /// Output folder for reproduce.md, reproduce.json and the plots (default: runs/reproduce/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip the slow model-level studies (kernel convergence) and draw no plots: the CI check.
    #[arg(long)]
    pub quick: bool,
    /// Override a key of every scenario (KEY=VALUE) or of one (CONFIG:KEY=VALUE), e.g.
    /// --set mrac_sine:controller.mrac.adaptation_gain=50.
    #[arg(long = "set", value_name = "[CONFIG:]KEY=VALUE")]
    pub sets: Vec<String>,
    /// Folder of the scenarios (default: ./configs, else the workspace's configs/).
    #[arg(long)]
    pub configs: Option<PathBuf>,
}

/// One claim's result: a record of `reproduce.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Record {
    /// Claim id.
    pub id: String,
    /// Chapter of the seed.
    pub chapter: u32,
    /// Section, figure, equation.
    pub source: String,
    /// The seed's statement.
    pub statement: String,
    /// What we measure.
    pub quantity: String,
    /// The quantity in words.
    pub measures: String,
    /// Our figure (None: skipped by --quick).
    pub measured: Option<f64>,
    /// Unit.
    pub unit: String,
    /// What the seed's statement needs.
    pub tolerance: String,
    /// Our recorded band, where it is not the seed's.
    pub ours: Option<String>,
    /// This run's verdict (None: skipped).
    pub verdict: Option<Verdict>,
    /// The verdict recorded in the claims file.
    pub recorded: Verdict,
    /// This run did worse than recorded.
    pub regressed: bool,
    /// Why it differs or cannot be reproduced.
    pub why: String,
    /// NOTES.md erratum.
    pub erratum: Option<u32>,
    /// Command that reruns this claim alone.
    pub command: String,
}

/// The whole result: `reproduce.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// One record per claim, in the claims file's order.
    pub claims: Vec<Record>,
}

fn rerun_command(c: &Claim, sets: &[String]) -> String {
    let mut s = format!("hysteron reproduce --claim {}", c.id);
    for x in sets {
        s.push_str(&format!(" --set {x}"));
    }
    s
}

/// Runs the command; the exit code (0 or 1) or an invalid input / failure.
pub fn run(args: &ReproduceArgs) -> Result<u8, CliError> {
    let start = Instant::now();
    let file = claims::load().map_err(CliError::invalid)?;
    if let Some(ch) = args.chapter {
        if !(2..=7).contains(&ch) {
            crate::invalid!("--chapter {ch}: the seed's results chapters are 2 to 7");
        }
    }
    for id in &args.claims {
        if !file.claims.iter().any(|c| &c.id == id) {
            crate::invalid!("--claim {id}: no such claim in reproduce/claims.toml");
        }
    }
    let chosen = |chapter: u32, id: &str| {
        args.chapter.is_none_or(|ch| ch == chapter)
            && (args.claims.is_empty() || args.claims.iter().any(|x| x == id))
    };
    let configs = args.configs.clone().unwrap_or_else(run::default_configs);
    let mut runner = run::Runner::new(configs, args.sets.clone());

    let mut records = vec![];
    for c in file.claims.iter().filter(|c| chosen(c.chapter, &c.id)) {
        let skipped = args.quick && c.slow;
        let measured = if skipped {
            None
        } else {
            Some(measure::measure(&mut runner, c)?)
        };
        let verdict = measured.map(|m| c.verdict(m));
        records.push(Record {
            id: c.id.clone(),
            chapter: c.chapter,
            source: c.source.clone(),
            statement: c.statement.clone(),
            quantity: c.quantity.clone(),
            measures: c.measures.clone(),
            measured,
            unit: c.unit.clone(),
            tolerance: c.seed.describe(&c.unit),
            ours: c.ours.as_ref().map(|b| b.describe(&c.unit)),
            verdict,
            recorded: c.recorded,
            regressed: verdict.is_some_and(|v| v < c.recorded || v == Verdict::Regressed),
            why: c.why.clone(),
            erratum: c.erratum,
            command: rerun_command(c, &args.sets),
        });
    }
    let report = Report { claims: records };

    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs/reproduce"));
    std::fs::create_dir_all(&out)
        .map_err(|e| CliError::Failed(anyhow::anyhow!("cannot create {}: {e}", out.display())))?;
    let figures: Vec<_> = if args.quick || !args.claims.is_empty() {
        vec![]
    } else {
        file.figures
            .iter()
            .filter(|f| args.chapter.is_none_or(|ch| ch == f.chapter))
            .collect()
    };
    let plots = write::plots(&out, &figures, &mut runner)?;
    let wall = start.elapsed().as_secs_f64();
    write::json(&out, &report)?;
    write::markdown(&out, &report, &plots, args, wall)?;
    print!("{}", write::summary_table(&report));
    println!(
        "reproduce: {} claims in {wall:.1} s; wrote {} and {}",
        report.claims.len(),
        out.join("reproduce.md").display(),
        out.join("reproduce.json").display()
    );
    let regressed: Vec<_> = report.claims.iter().filter(|r| r.regressed).collect();
    if regressed.is_empty() {
        return Ok(0);
    }
    for r in &regressed {
        eprintln!(
            "hysteron reproduce: claim {} regressed: measured {} ({}), needs {}{}, recorded {}",
            r.id,
            r.measured.map_or("-".into(), claims::fmt),
            r.measures,
            r.tolerance,
            r.ours
                .as_ref()
                .map_or(String::new(), |o| format!(" (or ours: {o})")),
            r.recorded.name()
        );
    }
    Ok(1)
}
