//! The bench's verdict at one rate: pass when
//!   compute p99.9 + loop IPC p99.9 < period / 2,
//! the plant's own period of work (when measured) fits what the command window leaves it,
//! and the loop's miss rate is at most twice the baseline timer's overrun rate, with a small
//! absolute allowance because counts under 10 are noise (a Poisson count of 3 has a standard
//! deviation of 1.7: "twice zero" cannot be the bar).
//!
//! "Loop IPC" is the sensor→command path's share that is pure transport: two one-way legs, so
//! the ping-pong *round trip* measured at the same rate, cores and wake-up mode as the loop.
//!
//! ```
//! use bench::verdict::{judge, VerdictInputs};
//! let v = judge(&VerdictInputs {
//!     rate_hz: 1000.0, variant: None, compute_p999_us: 4.0, compute_name: "l1".into(),
//!     ipc_p999_us: 80.0, ipc_name: "event round trip".into(), plant_step: None,
//!     loop_cycles: Some(3000), loop_misses: Some(1), timer_overrun_rate: 0.0,
//! });
//! assert!(v.pass, "{}", v.reason);
//! ```

use serde::Serialize;

/// Misses below this count are within noise and always allowed.
pub const NOISE_ALLOWANCE: u64 = 10;

#[derive(Clone, Debug)]
pub struct VerdictInputs {
    pub rate_hz: f64,
    /// The loop variant judged (`None`: the config as given).
    pub variant: Option<String>,
    pub compute_p999_us: f64,
    /// Which compute distribution was used (the configured controller's).
    pub compute_name: String,
    pub ipc_p999_us: f64,
    pub ipc_name: String,
    /// The plant's per-period work: (p99.9 µs, budget µs, what was timed); `None` when not
    /// measured (then it is not judged).
    pub plant_step: Option<(f64, f64, String)>,
    /// `None` when the loop did not run (then the verdict fails).
    pub loop_cycles: Option<u64>,
    pub loop_misses: Option<u64>,
    pub timer_overrun_rate: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verdict {
    pub rate_hz: f64,
    pub variant: Option<String>,
    pub pass: bool,
    pub reason: String,
    /// The budget test's two sides, for tables.
    pub budget_us: f64,
    pub compute_plus_ipc_p999_us: f64,
    /// Largest miss count that passes.
    pub allowed_misses: Option<u64>,
}

/// The p99.9 goal of a compute row, µs (reported, never part of the pass/fail verdict), by its
/// quadrature, kernel and inverse.
pub fn compute_target_us(quadrature: &str, kernel: &str, inverse: &str) -> Option<f64> {
    match (quadrature, kernel, inverse) {
        ("32x32", "relaxation_free", "exact") => Some(5.0),
        ("8x8", "relaxation_free", "exact") => Some(1.0),
        // the thermal Newton inverse in a 10 kHz loop: 20 µs of the 50 µs command window,
        // the rest left to the round trip
        ("32x32", "thermal", "newton") => Some(20.0),
        ("8x8", "thermal", "newton") => Some(3.0),
        ("32x32", "thermal", _) => Some(50.0),
        _ => None,
    }
}

/// A compute row judged against its p99.9 goal, with the machine's floor beside it: a goal
/// below what this core's stalls allow a step of that row's p50 (`crate::stalls`) cannot be met
/// here by any code, which the verdict says, and it still counts a miss as a miss.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ComputeGoal {
    pub target_p999_us: f64,
    pub met: bool,
    /// The machine's p99.9 floor for this row when the goal is below it.
    pub below_machine_floor_us: Option<f64>,
}

impl ComputeGoal {
    /// `p999_us`: the row's p99.9; `floor_us`: the machine's p99.9 floor for its p50, if measured.
    pub fn judge(target_p999_us: f64, p999_us: f64, floor_us: Option<f64>) -> ComputeGoal {
        ComputeGoal {
            target_p999_us,
            met: p999_us <= target_p999_us,
            below_machine_floor_us: floor_us.filter(|&f| target_p999_us < f),
        }
    }

    /// `≤ 5 met`, `≤ 5 missed`, `≤ 5 missed (goal below this machine's floor: 7.31 µs)`;
    /// `emphasis` wraps "missed" (Markdown's `**`).
    pub fn describe(&self, emphasis: &str) -> String {
        let mut s = if self.met {
            format!("≤ {} met", self.target_p999_us)
        } else {
            format!("≤ {} {emphasis}missed{emphasis}", self.target_p999_us)
        };
        if let Some(floor) = self.below_machine_floor_us {
            s += &format!(" (goal below this machine's floor: {floor:.2} µs)");
        }
        s
    }
}

/// The largest miss count that passes for `cycles` periods against a timer overrun rate.
pub fn allowed_misses(cycles: u64, timer_overrun_rate: f64) -> u64 {
    let twice = (2.0 * timer_overrun_rate * cycles as f64).ceil() as u64;
    twice.max(NOISE_ALLOWANCE - 1)
}

pub fn judge(v: &VerdictInputs) -> Verdict {
    let period_us = 1e6 / v.rate_hz;
    let budget_us = period_us / 2.0;
    let sum = v.compute_p999_us + v.ipc_p999_us;
    let mut failures = Vec::new();
    let mut notes = Vec::new();
    if sum < budget_us {
        notes.push(format!(
            "compute p99.9 {:.2} µs ({}) + IPC p99.9 {:.2} µs ({}) = {:.2} µs < half period {:.1} µs",
            v.compute_p999_us, v.compute_name, v.ipc_p999_us, v.ipc_name, sum, budget_us
        ));
    } else {
        failures.push(format!(
            "compute p99.9 {:.2} µs ({}) + IPC p99.9 {:.2} µs ({}) = {:.2} µs is not under half the period ({:.1} µs)",
            v.compute_p999_us, v.compute_name, v.ipc_p999_us, v.ipc_name, sum, budget_us
        ));
    }
    if let Some((p999, budget, name)) = &v.plant_step {
        let text = format!(
            "plant step p99.9 {p999:.2} µs ({name}) against {budget:.1} µs left after the command window"
        );
        if p999 <= budget {
            notes.push(text);
        } else {
            failures.push(text);
        }
    }
    let allowed = match (v.loop_cycles, v.loop_misses) {
        (Some(cycles), Some(misses)) => {
            let allowed = allowed_misses(cycles, v.timer_overrun_rate);
            let text = format!(
                "loop misses {misses} of {cycles} (rate {:.2e}) against at most {allowed} (2 × timer overrun rate {:.2e}, or fewer than {NOISE_ALLOWANCE})",
                misses as f64 / cycles.max(1) as f64,
                v.timer_overrun_rate
            );
            if misses <= allowed {
                notes.push(text);
            } else {
                failures.push(text);
            }
            Some(allowed)
        }
        _ => {
            failures.push("the loop did not run, so its misses are unknown".to_string());
            None
        }
    };
    let pass = failures.is_empty();
    let reason = if pass {
        format!("pass: {}", notes.join("; "))
    } else {
        format!("FAIL: {}", failures.join("; "))
    };
    Verdict {
        rate_hz: v.rate_hz,
        variant: v.variant.clone(),
        pass,
        reason,
        budget_us,
        compute_plus_ipc_p999_us: sum,
        allowed_misses: allowed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs() -> VerdictInputs {
        VerdictInputs {
            rate_hz: 10_000.0,
            variant: None,
            compute_p999_us: 5.0,
            compute_name: "c".into(),
            ipc_p999_us: 20.0,
            ipc_name: "i".into(),
            plant_step: None,
            loop_cycles: Some(30_000),
            loop_misses: Some(0),
            timer_overrun_rate: 1e-3,
        }
    }

    #[test]
    fn budget_is_half_the_period() {
        let v = judge(&inputs());
        assert!(v.pass, "{}", v.reason);
        assert_eq!(v.budget_us, 50.0);
        let v = judge(&VerdictInputs {
            ipc_p999_us: 45.0,
            ..inputs()
        });
        assert!(!v.pass);
        assert!(v.reason.contains("half the period"), "{}", v.reason);
    }

    #[test]
    fn misses_against_twice_the_timer_overruns() {
        // 1e-3 × 30000 × 2 = 60 allowed.
        assert_eq!(allowed_misses(30_000, 1e-3), 60);
        let ok = judge(&VerdictInputs {
            loop_misses: Some(60),
            ..inputs()
        });
        assert!(ok.pass, "{}", ok.reason);
        let bad = judge(&VerdictInputs {
            loop_misses: Some(61),
            ..inputs()
        });
        assert!(!bad.pass);
        assert!(bad.reason.contains("loop misses 61"), "{}", bad.reason);
    }

    #[test]
    fn small_counts_are_noise() {
        let v = VerdictInputs {
            timer_overrun_rate: 0.0,
            loop_misses: Some(9),
            ..inputs()
        };
        assert!(judge(&v).pass);
        let v = VerdictInputs {
            loop_misses: Some(10),
            ..v
        };
        assert!(!judge(&v).pass);
    }

    #[test]
    fn no_loop_fails_with_a_reason() {
        let v = judge(&VerdictInputs {
            loop_cycles: None,
            loop_misses: None,
            ..inputs()
        });
        assert!(!v.pass);
        assert!(v.reason.contains("did not run"));
    }

    #[test]
    fn a_plant_step_over_its_budget_fails() {
        let ok = judge(&VerdictInputs {
            plant_step: Some((20.0, 50.0, "lumped_rod".into())),
            ..inputs()
        });
        assert!(ok.pass, "{}", ok.reason);
        assert!(
            ok.reason.contains("plant step p99.9 20.00"),
            "{}",
            ok.reason
        );
        let bad = judge(&VerdictInputs {
            plant_step: Some((51.0, 50.0, "lumped_rod".into())),
            ..inputs()
        });
        assert!(!bad.pass);
        assert!(
            bad.reason.contains("plant step p99.9 51.00"),
            "{}",
            bad.reason
        );
    }

    #[test]
    fn a_compute_goal_below_the_machine_floor_is_named_and_still_missed() {
        let g = ComputeGoal::judge(20.0, 61.0, Some(27.5));
        assert!(!g.met);
        assert_eq!(g.below_machine_floor_us, Some(27.5));
        assert_eq!(
            g.describe("**"),
            "≤ 20 **missed** (goal below this machine's floor: 27.50 µs)"
        );
        // A goal above the floor: a plain miss, or a plain pass.
        let g = ComputeGoal::judge(20.0, 61.0, Some(19.0));
        assert_eq!(g.describe(""), "≤ 20 missed");
        assert_eq!(ComputeGoal::judge(5.0, 4.0, None).describe("**"), "≤ 5 met");
        assert_eq!(compute_target_us("32x32", "thermal", "newton"), Some(20.0));
        assert_eq!(compute_target_us("8x8", "thermal", "newton"), Some(3.0));
        assert_eq!(compute_target_us("32x32", "thermal", "step"), Some(50.0));
        assert_eq!(compute_target_us("8x8", "thermal", "step"), None);
    }

    #[test]
    fn both_failures_are_named() {
        let v = judge(&VerdictInputs {
            compute_p999_us: 100.0,
            loop_misses: Some(1000),
            ..inputs()
        });
        assert!(v.reason.contains("half the period") && v.reason.contains("loop misses"));
    }
}
