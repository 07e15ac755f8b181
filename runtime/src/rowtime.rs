//! Wall-clock time of trace rows, the one place the summary and `hysteron chaos` compute it.
//!
//! In realtime the plant's period k starts `k·T + wake_late_k` after its grid origin; the
//! command it applies is taken `latency_k` after that start; a period without one is decided
//! missing when its command window closes, `command_window·T` after the start. Every figure
//! here is a difference of two such times, so the grid origin (never recorded) drops out.
//! In lockstep the timing columns are empty: the µs figures are `None`, the periods stay.

use crate::samples::trace_flags;

/// The columns of one trace row that wall-clock figures need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedRow {
    /// Sequence.
    pub seq: u64,
    /// Sample → command at the plant, µs (NaN: no command).
    pub latency_us: f64,
    /// The plant's wake-up lateness, µs (NaN in lockstep).
    pub wake_late_us: f64,
    /// No valid command this period.
    pub missed: bool,
    /// In safe state after this period.
    pub safe: bool,
    /// Instance of the controller whose command was applied (0: none).
    pub controller_id: u32,
    /// `trace_flags` bits.
    pub flags: u32,
}

impl TimedRow {
    /// The row carries `flag` (a `trace_flags` bit).
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }

    /// A valid command drove this period.
    pub fn valid(&self) -> bool {
        !self.missed && !self.has(trace_flags::INVALID_COMMAND)
    }
}

/// The row clock of a run: its period and command window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowClock {
    /// T, µs.
    pub period_us: f64,
    /// `command_window·T`, µs.
    pub window_us: f64,
}

/// A span between two rows, in wall time and in periods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// µs of wall time (`None` without timing columns).
    pub us: Option<f64>,
    /// Periods (sequence difference).
    pub periods: u64,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl RowClock {
    /// The clock of `rate_hz` with `group.command_window` (a fraction of the period).
    pub fn new(rate_hz: f64, command_window: f64) -> RowClock {
        let period_us = 1e6 / rate_hz;
        RowClock {
            period_us,
            window_us: command_window * period_us,
        }
    }

    /// When the row's period started.
    pub fn start_us(&self, r: &TimedRow) -> f64 {
        r.seq as f64 * self.period_us + r.wake_late_us
    }

    /// When the row's command was taken (NaN: none).
    pub fn command_us(&self, r: &TimedRow) -> f64 {
        self.start_us(r) + r.latency_us
    }

    /// When the row's command window closed (a miss is decided then).
    pub fn decision_us(&self, r: &TimedRow) -> f64 {
        self.start_us(r) + self.window_us
    }

    /// From the command of `last_valid` to the safe-state decision of `safe`.
    pub fn to_safe_state(&self, last_valid: &TimedRow, safe: &TimedRow) -> Span {
        Span {
            us: finite(self.decision_us(safe) - self.command_us(last_valid)),
            periods: safe.seq.saturating_sub(last_valid.seq),
        }
    }

    /// From the command of `last_valid` to the command of `next_valid`.
    pub fn between_commands(&self, last_valid: &TimedRow, next_valid: &TimedRow) -> Span {
        Span {
            us: finite(self.command_us(next_valid) - self.command_us(last_valid)),
            periods: next_valid.seq.saturating_sub(last_valid.seq),
        }
    }
}

/// The last row before index `i` with a valid command.
pub fn last_valid_before(rows: &[TimedRow], i: usize) -> Option<&TimedRow> {
    rows[..i.min(rows.len())].iter().rev().find(|r| r.valid())
}

/// A controller's outage ended by `instance`: from the last valid command before the first
/// valid command of `instance` to that command. `None` when `instance` never drove.
pub fn outage_until_instance(clock: &RowClock, rows: &[TimedRow], instance: u32) -> Option<Span> {
    let first = rows
        .iter()
        .position(|r| r.valid() && r.controller_id == instance)?;
    let lv = last_valid_before(rows, first)?;
    Some(clock.between_commands(lv, &rows[first]))
}

/// Each entry into the safe state (a safe row after a row that was not): its sequence and
/// the span from the last valid command before it to the safe-state decision.
pub fn safe_state_entries(clock: &RowClock, rows: &[TimedRow]) -> Vec<(u64, Option<Span>)> {
    let mut out = Vec::new();
    for i in 0..rows.len() {
        if rows[i].safe && (i == 0 || !rows[i - 1].safe) {
            let span = last_valid_before(rows, i).map(|lv| clock.to_safe_state(lv, &rows[i]));
            out.push((rows[i].seq, span));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(seq: u64, missed: bool, safe: bool, id: u32) -> TimedRow {
        TimedRow {
            seq,
            latency_us: if missed { f64::NAN } else { 20.0 },
            wake_late_us: 5.0,
            missed,
            safe,
            controller_id: if missed { 0 } else { id },
            flags: 0,
        }
    }

    #[test]
    fn outage_and_safe_state_in_wall_time() {
        let clock = RowClock::new(1000.0, 0.9);
        let rows = [
            row(0, false, false, 1),
            row(1, false, false, 1),
            row(2, true, false, 0),
            row(3, true, true, 0),
            row(4, true, true, 0),
            row(5, false, false, 2),
        ];
        // last valid command at 1000 + 5 + 20; new instance's at 5000 + 5 + 20
        let down = outage_until_instance(&clock, &rows, 2).unwrap();
        assert_eq!(down.periods, 4);
        assert!((down.us.unwrap() - 4000.0).abs() < 1e-9);
        let entries = safe_state_entries(&clock, &rows);
        assert_eq!(entries.len(), 1);
        let (seq, span) = entries[0];
        assert_eq!(seq, 3);
        let span = span.unwrap();
        assert_eq!(span.periods, 2);
        // decision of row 3: 3005 + 900; command of row 1: 1025
        assert!((span.us.unwrap() - 2880.0).abs() < 1e-9);
        assert!(outage_until_instance(&clock, &rows, 7).is_none());
    }
}
