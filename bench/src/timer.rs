//! The baseline timer loop: what cyclictest measures. A thread pinned to one core, at
//! SCHED_FIFO if permitted, sleeps to absolute CLOCK_MONOTONIC deadlines one period apart and
//! records how late each wake-up is. It bounds what any periodic process can do on this machine
//! at this rate, so the loop's misses are judged against its overruns in the same run.
//!
//! ```
//! use bench::timer::{run_timer_loop, TimerConfig};
//! let r = run_timer_loop(&TimerConfig { rate_hz: 2000.0, duration_s: 0.02, core: None, fifo: false });
//! assert_eq!(r.cycles, 40);
//! ```

use crate::hist::Distribution;
use crate::rt::{self, ThreadSetup};
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::rt::{sched_other, thread_cpu_ns};

#[derive(Clone, Debug)]
pub struct TimerConfig {
    pub rate_hz: f64,
    pub duration_s: f64,
    /// Core to pin the timer thread on (the plant's, which owns the loop's clock).
    pub core: Option<usize>,
    pub fifo: bool,
}

/// Result of one timer run.
#[derive(Clone, Debug)]
pub struct TimerResult {
    pub rate_hz: f64,
    pub period_ns: u64,
    pub cycles: u64,
    /// Wake-up latency: actual wake-up minus the absolute deadline.
    pub wake_latency: Distribution,
    /// Wake-ups that came at or after the *next* deadline: the timer itself lost a whole period
    /// (cyclictest's notion of an overrun; for a control loop, a period with no chance to act).
    pub overruns: u64,
    /// CPU time the timer thread used over the run (user + system): the cost of waking up at
    /// this rate alone, with no work, which every timer-paced process of the loop pays too.
    pub cpu_ns: u64,
    pub rt: ThreadSetup,
}

impl TimerResult {
    pub fn overrun_rate(&self) -> f64 {
        if self.cycles == 0 {
            0.0
        } else {
            self.overruns as f64 / self.cycles as f64
        }
    }

    /// The thread's CPU use over its run, % of one core (100 = one core busy).
    pub fn cpu_percent_of_core(&self) -> f64 {
        let wall_ns = self.cycles as f64 * self.period_ns as f64;
        if wall_ns > 0.0 {
            100.0 * self.cpu_ns as f64 / wall_ns
        } else {
            0.0
        }
    }
}

/// Runs the timer loop on a fresh thread (so the caller keeps its own policy and affinity).
pub fn run_timer_loop(cfg: &TimerConfig) -> TimerResult {
    let cfg = cfg.clone();
    std::thread::Builder::new()
        .name("bench-timer".into())
        .spawn(move || timer_loop_on_this_thread(&cfg))
        .expect("spawning the timer thread")
        .join()
        .expect("the timer thread does not panic")
}

fn timer_loop_on_this_thread(cfg: &TimerConfig) -> TimerResult {
    let rt = rt::setup_thread(cfg.core, cfg.fifo);
    let period_ns = (1e9 / cfg.rate_hz).round() as u64;
    let cycles = ((cfg.duration_s * cfg.rate_hz).round() as u64).max(1);
    let mut wake_latency = Distribution::new(&format!("timer {} Hz wake latency", cfg.rate_hz));
    let mut overruns = 0u64;
    // Start one period from now so the first deadline is not already in the past.
    let start = now_ns() + period_ns;
    let cpu_start = thread_cpu_ns();
    // Like cyclictest, every period gets one iteration: after a stall the following deadlines
    // are already past and return at once, each counted with its own lateness.
    for k in 0..cycles {
        let deadline = start + k * period_ns;
        sleep_until(deadline);
        let late = now_ns().saturating_sub(deadline);
        wake_latency.record_ns(late);
        if late >= period_ns {
            overruns += 1;
        }
    }
    let cpu_ns = thread_cpu_ns().saturating_sub(cpu_start);
    if rt.sched_fifo {
        sched_other();
    }
    TimerResult {
        rate_hz: cfg.rate_hz,
        period_ns,
        cycles,
        wake_latency,
        overruns,
        cpu_ns,
        rt,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_every_period_and_latencies_are_non_negative() {
        let r = run_timer_loop(&TimerConfig {
            rate_hz: 1000.0,
            duration_s: 0.05,
            core: Some(0),
            fifo: false,
        });
        assert_eq!(r.cycles, 50);
        assert_eq!(r.wake_latency.len(), 50);
        assert_eq!(r.period_ns, 1_000_000);
        assert!(r.overruns <= r.cycles);
        // 50 wake-ups cost some CPU, and a thread that sleeps most of 50 ms uses far less than
        // its wall time.
        assert!(
            r.cpu_ns > 0 && r.cpu_percent_of_core() < 100.0,
            "{}",
            r.cpu_ns
        );
        assert!(r.rt.pinned);
        assert!(!r.rt.sched_fifo);
    }
}
