//! The record of the swaps of a run: `summary.json`'s `swaps` array, the marks on the plots and
//! the swap section of `report.md`.
//!
//! ```
//! use runtime::swap::messages::Outcome;
//! use runtime::swap::record::{marks, report_section, SwapRecord};
//! let swaps = [SwapRecord {
//!     at_seq: Some(2500),
//!     from: "l1".into(),
//!     to: "l1".into(),
//!     outcome: Outcome::Confirmed,
//!     ..Default::default()
//! }];
//! assert_eq!(marks(&swaps, 1000.0), vec![2.5]);
//! assert!(report_section(&swaps).contains("| 2500 |"));
//! ```

use super::config::{HandoverMode, SwapSpec};
use super::messages::{count, value, Outcome, SwapMsg};
use anyhow::{Context, Result};
use controllers::ControllerKind;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Periods either side of the switch counted in `misses_around_switch` (100 periods around
/// the switch in all).
pub const AROUND: u64 = 50;

/// One swap, as `summary.json` gives it (keys are never renamed; more may be added).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SwapRecord {
    /// First period the new controller drove (null: it never did).
    pub at_seq: Option<u64>,
    /// Kind replaced.
    pub from: String,
    /// Kind swapped in.
    pub to: String,
    /// Same kind.
    pub same_kind: bool,
    /// Request (or scheduled trigger) → the deadline of the first period the new controller
    /// drove, µs of CLOCK_MONOTONIC (null: no switch).
    pub handover_us: Option<f64>,
    /// |v_new − v_old| at that period, V/m: the old controller computed it too.
    pub jump: Option<f64>,
    /// Periods without a valid applied command from BEGIN to the end of the handover.
    pub misses_during: u64,
    /// `confirmed` | `abandoned` | `rolled_back` | `interrupted`.
    pub outcome: Outcome,
    /// Launcher's swap number.
    pub swap_id: u32,
    /// `live` (hysteron swap) or `scheduled` ([[swap]]).
    pub trigger: String,
    /// Controller instances (the trace's controller_id).
    pub from_id: u32,
    /// New instance.
    pub to_id: u32,
    /// `import` | `shadow`.
    pub handover: String,
    /// `controller.*` overrides of the new controller.
    pub overrides: Vec<String>,
    /// `at_seq` in plant time, s.
    pub at_s: Option<f64>,
    /// The jump relative to max(|v_new|, |v_old|).
    pub jump_rel: Option<f64>,
    /// Largest |v_new − v_old| while the new one warmed up, V/m.
    pub warm_max_diff: Option<f64>,
    /// Request → the new process announced itself, µs.
    pub start_us: Option<f64>,
    /// Sequence the handover began at (BEGIN).
    pub begin_seq: Option<u64>,
    /// Sequence it ended at.
    pub end_seq: Option<u64>,
    /// Deadlines the new controller missed (covered by the old one where it could).
    pub candidate_misses: u64,
    /// Periods the old controller's command was applied after the switch.
    pub fallbacks: u64,
    /// Rows flagged missed within ±AROUND periods of `at_seq` in trace.csv.
    pub misses_around_switch: Option<u64>,
    /// Of those, the ones the baseline timer explains: the plant itself woke more than half
    /// the command window late in that period or the one before (the controller's wake-up is
    /// armed from the previous deadline), so no controller could have answered in time.
    pub timer_misses_around_switch: Option<u64>,
    /// BEGIN → the first period the new controller drove, µs (warm-up; realtime).
    pub begin_to_switch_us: Option<f64>,
    /// Why it was not confirmed.
    pub reason: String,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl SwapRecord {
    /// A swap whose process could not even be started.
    pub fn not_started(
        spec: &SwapSpec,
        from: ControllerKind,
        from_id: u32,
        index: u32,
        why: String,
    ) -> Self {
        SwapRecord {
            at_seq: None,
            from: from.name().into(),
            to: spec.controller.name().into(),
            same_kind: from == spec.controller,
            handover_us: None,
            jump: None,
            misses_during: 0,
            outcome: Outcome::Abandoned,
            swap_id: 0,
            trigger: if index > 0 { "scheduled" } else { "live" }.into(),
            from_id,
            to_id: 0,
            handover: match spec.mode(from) {
                HandoverMode::Import => "import",
                _ => "shadow",
            }
            .into(),
            overrides: spec.overrides.clone(),
            at_s: None,
            jump_rel: None,
            warm_max_diff: None,
            start_us: None,
            begin_seq: None,
            end_seq: None,
            candidate_misses: 0,
            fallbacks: 0,
            misses_around_switch: None,
            timer_misses_around_switch: None,
            begin_to_switch_us: None,
            reason: why,
        }
    }

    /// A swap that ran (to any end).
    #[allow(clippy::too_many_arguments)]
    pub fn finished(
        swap_id: u32,
        spec: &SwapSpec,
        index: u32,
        from: (ControllerKind, u32),
        to: (ControllerKind, u32),
        mode: HandoverMode,
        requested_ns: u64,
        ready_ns: Option<u64>,
        begin: Option<&SwapMsg>,
        done: Option<&SwapMsg>,
        code: Outcome,
        reason: String,
    ) -> Self {
        let mut r = SwapRecord::not_started(spec, from.0, from.1, index, reason);
        r.swap_id = swap_id;
        r.to_id = to.1;
        r.to = to.0.name().into();
        r.same_kind = from.0 == to.0;
        r.handover = if mode == HandoverMode::Import {
            "import"
        } else {
            "shadow"
        }
        .into();
        r.outcome = code;
        r.start_us = ready_ns.map(|t| t.saturating_sub(requested_ns) as f64 / 1e3);
        r.begin_seq = begin.map(|b| b.seq);
        if let Some(d) = done {
            r.begin_seq = Some(d.counts[count::BEGIN_SEQ])
                .filter(|_| d.counts[count::BEGINS] > 0)
                .or(r.begin_seq);
            r.end_seq = Some(d.counts[count::END_SEQ]);
            r.misses_during = d.counts[count::MISSES_DURING];
            r.candidate_misses = d.counts[count::CANDIDATE_MISSES];
            r.fallbacks = d.counts[count::FALLBACKS];
            r.warm_max_diff = finite(d.values[value::WARM_MAX_DIFF]);
            if d.seq != u64::MAX {
                r.at_seq = Some(d.seq);
                r.jump = finite(d.values[value::JUMP]);
                r.jump_rel = finite(d.values[value::JUMP_REL]);
                let sw = d.counts[count::SWITCH_DEADLINE_NS];
                r.handover_us = (sw > 0).then(|| sw.saturating_sub(requested_ns) as f64 / 1e3);
                r.begin_to_switch_us = begin
                    .filter(|b| sw > b.stamp_ns)
                    .map(|b| (sw - b.stamp_ns) as f64 / 1e3);
            }
        }
        r
    }
}

/// `(seq, missed, wake_late_us)` of every whole row of a trace.csv (the lateness NaN in
/// lockstep).
pub fn trace_misses(path: &Path) -> Result<Vec<(u64, bool, f64)>> {
    let rows = crate::record::whole_rows(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    Ok(rows
        .iter()
        .map(|r| (r.seq, r.missed, r.wake_late_us))
        .collect())
}

/// Misses in `[at − AROUND, at + AROUND)` and how many of them the baseline timer explains
/// (the plant woke more than `timer_us` late in that period or the previous one).
pub fn misses_around(rows: &[(u64, bool, f64)], at: u64, timer_us: f64) -> (u64, u64) {
    let (a, b) = (at.saturating_sub(AROUND), at + AROUND);
    let late: std::collections::HashSet<u64> = rows
        .iter()
        .filter(|r| r.2 > timer_us)
        .map(|r| r.0)
        .collect();
    let mut all = 0;
    let mut timer = 0;
    for &(seq, missed, _) in rows.iter().filter(|r| r.0 >= a && r.0 < b) {
        if missed {
            all += 1;
            if late.contains(&seq) || (seq > 0 && late.contains(&(seq - 1))) {
                timer += 1;
            }
        }
    }
    (all, timer)
}

/// The records with their trace-derived counts (`at_s`, the misses around each switch) for
/// `summary.json`. `timer_us`: half the command window, µs (see
/// [`SwapRecord::timer_misses_around_switch`]).
pub fn finalize(
    out: &Path,
    records: &[SwapRecord],
    rate_hz: f64,
    timer_us: f64,
) -> Result<Vec<SwapRecord>> {
    let mut records = records.to_vec();
    let rows = if records.iter().any(|r| r.at_seq.is_some()) {
        trace_misses(&out.join("trace.csv"))?
    } else {
        Vec::new()
    };
    for r in records.iter_mut() {
        r.at_s = r.at_seq.map(|s| s as f64 / rate_hz);
        if let Some(at) = r.at_seq {
            let (all, timer) = misses_around(&rows, at, timer_us);
            r.misses_around_switch = Some(all);
            r.timer_misses_around_switch = Some(timer);
        }
    }
    Ok(records)
}

/// Plant times of the switches, for the vertical marks on the plots.
pub fn marks(swaps: &[SwapRecord], rate_hz: f64) -> Vec<f64> {
    swaps
        .iter()
        .filter_map(|s| s.at_seq)
        .map(|s| s as f64 / rate_hz)
        .collect()
}

/// A cell of the swap table: `–` for none, integers as they are, other numbers as `0.0000e0`.
fn cell<T: Serialize>(x: &T) -> String {
    match serde_json::to_value(x).unwrap_or_default() {
        serde_json::Value::Null => "–".to_string(),
        serde_json::Value::String(s) => s,
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(x) if !n.is_u64() => format!("{x:.4e}"),
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}

/// The `## Swaps` section of report.md (empty without swaps).
pub fn report_section(swaps: &[SwapRecord]) -> String {
    if swaps.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## Swaps\n\n| at seq | from → to | handover | handover µs | jump (V/m) | misses during | outcome | reason |\n|---|---|---|---|---|---|---|---|\n",
    );
    for s in swaps {
        md.push_str(&format!(
            "| {} | {} → {} | {} | {} | {} | {} | {} | {} |\n",
            cell(&s.at_seq),
            cell(&s.from),
            cell(&s.to),
            cell(&s.handover),
            cell(&s.handover_us),
            cell(&s.jump),
            cell(&s.misses_during),
            cell(&s.outcome),
            cell(&s.reason).replace('|', "/"),
        ));
    }
    md.push_str("\nEach switch is marked by a vertical line in the plots (with the restarts).\n");
    md
}
