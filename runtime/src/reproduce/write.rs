//! `reproduce.json` (stable: no time, no path), `reproduce.md` (a table per chapter, then the
//! plots) and the PNG of each figure.

use super::claims::{fmt, Figure, Verdict};
use super::measure;
use super::run::Runner;
use super::{Record, Report, ReproduceArgs};
use crate::error::CliError;
use crate::report::plot_lines;
use anyhow::Context;
use plant::KernelKind;
use std::fmt::Write as _;
use std::path::Path;

fn failed(e: impl Into<anyhow::Error>) -> CliError {
    CliError::Failed(e.into())
}

/// `reproduce.json`.
pub fn json(out: &Path, report: &Report) -> Result<(), CliError> {
    let path = out.join("reproduce.json");
    let text = serde_json::to_string_pretty(report).map_err(failed)?;
    std::fs::write(&path, text + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
        .map_err(failed)
}

/// Counts per chapter: (reproduced, differs, not reproducible, regressed, skipped).
fn counts(rs: &[&Record]) -> [usize; 5] {
    let mut n = [0; 5];
    for r in rs {
        let i = match r.verdict {
            Some(Verdict::Reproduced) => 0,
            Some(Verdict::Differs) => 1,
            Some(Verdict::NotReproducible) => 2,
            Some(Verdict::Regressed) => 3,
            None => 4,
        };
        n[i] += 1;
    }
    n
}

fn chapters(report: &Report) -> Vec<u32> {
    let mut ch: Vec<u32> = report.claims.iter().map(|r| r.chapter).collect();
    ch.sort_unstable();
    ch.dedup();
    ch
}

/// The summary table: claims reproduced / differs / not reproducible per chapter.
pub fn summary_table(report: &Report) -> String {
    let mut s = String::from(
        "| chapter | claims | reproduced | differs | not reproducible | regressed | skipped (--quick) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    let mut total = [0; 5];
    for ch in chapters(report) {
        let rs: Vec<&Record> = report.claims.iter().filter(|r| r.chapter == ch).collect();
        let n = counts(&rs);
        for (t, x) in total.iter_mut().zip(n) {
            *t += x;
        }
        let _ = writeln!(
            s,
            "| {ch} | {} | {} | {} | {} | {} | {} |",
            rs.len(),
            n[0],
            n[1],
            n[2],
            n[3],
            n[4]
        );
    }
    let _ = writeln!(
        s,
        "| all | {} | {} | {} | {} | {} | {} |",
        report.claims.len(),
        total[0],
        total[1],
        total[2],
        total[3],
        total[4]
    );
    s
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// `reproduce.md`.
pub fn markdown(
    out: &Path,
    report: &Report,
    plots: &[(u32, String, String)],
    args: &ReproduceArgs,
    wall_s: f64,
) -> Result<(), CliError> {
    let mut s = String::from("# hysteron reproduce: the seed's claims, measured\n\n");
    let _ = writeln!(
        s,
        "Every scenario ran in process and in lockstep (the rows of `hysteron up CONFIG --set \
         group.mode=lockstep`). Claims and tolerances: `reproduce/claims.toml`. Wall time \
         {wall_s:.1} s{}.\n",
        if args.quick { " (--quick)" } else { "" }
    );
    s.push_str(&summary_table(report));
    s.push('\n');
    for ch in chapters(report) {
        let _ = writeln!(s, "## Chapter {ch}\n");
        s.push_str(
            "| claim | the seed (where) | we measure | our figure | the seed needs | verdict |\n\
             |---|---|---|---|---|---|\n",
        );
        for r in report.claims.iter().filter(|r| r.chapter == ch) {
            let verdict = match r.verdict {
                None => "skipped (--quick)".to_string(),
                Some(v) => {
                    let mut t = v.name().to_string();
                    if !r.why.is_empty() && v != Verdict::Reproduced {
                        t.push_str(&format!(" ({})", r.why));
                    } else if !r.why.is_empty() {
                        t.push_str(&format!("; note: {}", r.why));
                    }
                    if let Some(e) = r.erratum {
                        t.push_str(&format!(" [erratum {e}]"));
                    }
                    if r.regressed {
                        t.push_str(&format!(" — recorded {}", r.recorded.name()));
                    }
                    t
                }
            };
            let unit = if r.unit.is_empty() {
                String::new()
            } else {
                format!(" {}", r.unit)
            };
            let ours = match &r.ours {
                Some(o) => format!(
                    "{}{unit} (recorded {o})",
                    r.measured.map_or("-".into(), fmt)
                ),
                None => format!("{}{unit}", r.measured.map_or("-".into(), fmt)),
            };
            let _ = writeln!(
                s,
                "| `{}` | {} ({}) | {} | {} | {} | {} |",
                r.id,
                cell(&r.statement),
                cell(&r.source),
                cell(&r.measures),
                cell(&ours),
                cell(&r.tolerance),
                cell(&verdict)
            );
        }
        s.push('\n');
        let mine: Vec<_> = plots.iter().filter(|p| p.0 == ch).collect();
        if !mine.is_empty() {
            let _ = writeln!(s, "### Figures, chapter {ch}\n");
            for (_, caption, file) in mine {
                let _ = writeln!(s, "{caption}\n\n![{caption}]({file})\n");
            }
        }
    }
    s.push_str("Rerun one claim alone: `hysteron reproduce --claim ID` (each record of reproduce.json has its command).\n");
    let path = out.join("reproduce.md");
    std::fs::write(&path, s)
        .with_context(|| format!("cannot write {}", path.display()))
        .map_err(failed)
}

/// At most this many points per line (the plots are 1000 px wide).
const POINTS: usize = 2000;

fn decimate(x: &[f64], idx: &[usize]) -> Vec<f64> {
    idx.iter().map(|&i| x[i]).collect()
}

/// The samples of window `w` to draw: every one when they fit, else per bucket of samples
/// the first and each signal's smallest and largest, so a peak one sample wide (the PI's
/// at the discontinuity) is still drawn.
fn envelope(w: std::ops::Range<usize>, signals: &[(&str, Vec<f64>)]) -> Vec<usize> {
    let bucket = w.len().div_ceil(POINTS / 2).max(1);
    if bucket == 1 {
        return w.collect();
    }
    let mut idx = vec![];
    let mut start = w.start;
    while start < w.end {
        let end = (start + bucket).min(w.end);
        idx.push(start);
        for (_, s) in signals {
            let finite = (start..end).filter(|&i| s[i].is_finite());
            if let Some(lo) = finite.clone().min_by(|&i, &j| s[i].total_cmp(&s[j])) {
                idx.push(lo);
            }
            if let Some(hi) = finite.max_by(|&i, &j| s[i].total_cmp(&s[j])) {
                idx.push(hi);
            }
        }
        start = end;
    }
    idx.sort_unstable();
    idx.dedup();
    idx
}

/// Draws every panel of `figures`; (chapter, caption, file name) of each PNG.
pub fn plots(
    out: &Path,
    figures: &[&Figure],
    runner: &mut Runner,
) -> Result<Vec<(u32, String, String)>, CliError> {
    let mut done = vec![];
    for f in figures {
        if f.config == "major_loop" {
            // Table 2.1's major loop (Figure 2.3(c)): P against E, converged and the seed's grid
            let fine = measure::major_loop(&measure::table21(KernelKind::Boundary, 64), 900)?;
            let coarse =
                measure::major_loop(&measure::table21(KernelKind::RelaxationFree, 4), 900)?;
            let e: Vec<f64> = fine.iter().map(|p| p.0).collect();
            let pf: Vec<f64> = fine.iter().map(|p| p.1).collect();
            let pc: Vec<f64> = coarse.iter().map(|p| p.1).collect();
            for (i, p) in f.panel.iter().enumerate() {
                let file = format!("{}-{}.png", f.id, i + 1);
                plot_lines(
                    &out.join(&file),
                    &p.title,
                    "E (V/m)",
                    &p.ylabel,
                    &e,
                    &[
                        ("boundary kernel, 64 coercive intervals × 2 points", &pf[..]),
                        (
                            "grid kernel, the seed's 4 intervals × 2 points per axis",
                            &pc[..],
                        ),
                    ],
                )
                .map_err(failed)?;
                done.push((f.chapter, format!("{}: {}", f.source, p.title), file));
            }
            continue;
        }
        let a = runner.run(&f.config, &f.sets)?.clone();
        let b = match &f.versus {
            Some(sets) => Some(runner.run(&f.config, sets)?.clone()),
            None => None,
        };
        for (i, p) in f.panel.iter().enumerate() {
            let mut full = vec![];
            for [name, legend] in &p.signals {
                let (run, sig) = match name.strip_prefix("versus:") {
                    Some(n) => (b.as_ref(), n),
                    None => (Some(&a), name.as_str()),
                };
                // "=VALUE" draws a constant (a true parameter beside its estimate)
                let constant = sig.strip_prefix('=').and_then(|v| v.parse::<f64>().ok());
                let s = match constant {
                    Some(v) => Some(vec![v; a.t.len()]),
                    None => run.and_then(|r| r.signal(sig)),
                }
                .filter(|s| s.len() == a.t.len())
                .ok_or_else(|| {
                    CliError::invalid(format!(
                        "figure {}: no signal {name} of the run's length",
                        f.id
                    ))
                })?;
                full.push((legend.as_str(), s));
            }
            let idx = envelope(a.window(p.window.or(Some([0.0, a.end()]))), &full);
            let t = decimate(&a.t, &idx);
            let cols: Vec<(&str, Vec<f64>)> =
                full.iter().map(|(l, s)| (*l, decimate(s, &idx))).collect();
            let series: Vec<(&str, &[f64])> = cols.iter().map(|(l, s)| (*l, &s[..])).collect();
            let file = format!("{}-{}.png", f.id, i + 1);
            plot_lines(&out.join(&file), &p.title, "t (s)", &p.ylabel, &t, &series)
                .map_err(failed)?;
            done.push((f.chapter, format!("{}: {}", f.source, p.title), file));
        }
    }
    Ok(done)
}
