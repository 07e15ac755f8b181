//! `bench.json`: a stable set of keys (never renamed, so older results stay comparable; more
//! may be added beside them).
//! Every latency is in microseconds.

use serde_json::{json, Map, Value};

use super::{BenchResults, LoopOutcome};
use crate::hist::{round3, Distribution};
use crate::ipc::PingPongResult;
use crate::stalls::GAP_FLOOR_NS;

fn p4(d: &Distribution) -> Value {
    let s = d.summary();
    json!({ "p50": round3(s.p50), "p99": round3(s.p99), "p999": round3(s.p999), "max": round3(s.max), "n": s.n })
}

fn p5(d: &Distribution) -> Value {
    let s = d.summary();
    json!({ "p50": round3(s.p50), "p99": round3(s.p99), "p999": round3(s.p999), "p9999": round3(s.p9999), "max": round3(s.max), "n": s.n })
}

fn ipc_pair(p: Option<&PingPongResult>) -> (Value, Value, Value) {
    match p {
        Some(p) => (p4(&p.one_way), p4(&p.round_trip), json!(p.lost)),
        None => {
            let empty = Distribution::new("none");
            (p4(&empty), p4(&empty), Value::Null)
        }
    }
}

fn cpu_map(cpu: &[crate::cpu::RoleCpu]) -> Value {
    let mut m = Map::new();
    for r in cpu {
        m.insert(r.role.clone(), json!(round3(r.percent_of_core)));
    }
    Value::Object(m)
}

pub fn to_json(r: &BenchResults) -> Value {
    let compute: Vec<Value> = r
        .compute
        .iter()
        .map(|c| {
            let s = c.step.summary();
            json!({
                "name": c.name, "quadrature": c.quadrature, "kernel": c.kernel, "inverse": c.inverse,
                "p50": round3(s.p50), "p99": round3(s.p99), "p999": round3(s.p999), "max": round3(s.max), "n": s.n,
                "p9999": round3(s.p9999), "mean": round3(s.mean),
                "configured": c.configured, "core": c.core, "plant_load_on_other_core": c.plant_load,
                "machine_floor_p999": r.compute_floor_us(c).map(round3),
                "target_p999": r.compute_goal(c).map(|g| g.target_p999_us),
                "target_met": r.compute_goal(c).map(|g| g.met),
                "target_below_machine_floor": r.compute_goal(c).map(|g| g.below_machine_floor_us.is_some()),
            })
        })
        .collect();

    let machine_stalls = r.stalls.as_ref().map(|st| {
        let p = &st.probe;
        let above: Vec<Value> = p
            .table()
            .into_iter()
            .map(|(threshold_ns, count, per_s)| {
                json!({ "above_us": round3(threshold_ns as f64 / 1e3), "count": count, "per_s": round3(per_s) })
            })
            .collect();
        json!({
            "spun_s": round3(p.spun_s()),
            "reads": p.reads,
            "read_ns": round3(p.mean_read_ns()),
            "gap_floor_us": round3(GAP_FLOOR_NS as f64 / 1e3),
            "above": above,
            "gaps_us": p4(&p.gaps),
            "core": p.core, "pinned": p.rt.pinned, "sched_fifo": p.rt.sched_fifo,
            "plant_load_on_other_core": st.plant_load,
        })
    });

    let plant_steps: Vec<Value> = r
        .plant_steps
        .iter()
        .map(|p| {
            json!({
                "rate_hz": p.rate_hz, "name": p.name, "step_us": p5(&p.step),
                "budget_us": round3(p.budget_us), "core": p.core,
            })
        })
        .collect();

    let loops: Vec<Value> = r
        .loops
        .iter()
        .filter_map(|l| l.ran())
        .map(|l| {
            let machine_share: f64 = l.cpu.iter().map(|c| c.percent_of_core).sum::<f64>()
                / r.machine.cores.max(1) as f64;
            json!({
                "rate_hz": l.rate_hz, "variant": l.variant, "period_us": round3(l.period_us), "cycles": l.cycles,
                "latency_us": p5(&l.latency),
                "jitter_us": p4(&l.jitter),
                "misses": l.misses,
                "miss_rate": if l.cycles > 0 { l.misses as f64 / l.cycles as f64 } else { 0.0 },
                "jitter_source": l.jitter_source,
                "compute_in_loop_us": p5(&l.compute),
                "tail_attribution": l.tail,
                "missed_attribution": l.missed_periods,
                "wake_mode": l.wake_mode,
                "samples_lost": l.samples_lost,
                "cpu_percent": cpu_map(&l.cpu),
                "cpu_percent_of_machine": round3(machine_share),
                "run_dir": l.run_dir.display().to_string(),
            })
        })
        .collect();
    let loop_errors: Vec<Value> = r
        .loops
        .iter()
        .filter_map(|l| match l {
            LoopOutcome::Failed {
                rate_hz,
                variant,
                error,
            } => Some(json!({"rate_hz": rate_hz, "variant": variant, "error": error})),
            LoopOutcome::Ran(_) => None,
        })
        .collect();

    let timers: Vec<Value> = r
        .timers
        .iter()
        .map(|t| {
            let (threshold_us, late) = r.timer_late_beyond_window(t.rate_hz).unwrap_or((0.0, 0));
            json!({
                "rate_hz": t.rate_hz,
                "wake_latency_us": p5(&t.wake_latency),
                "late_beyond_command_window": {
                    "threshold_us": round3(threshold_us),
                    "count": late,
                    "rate": if t.cycles > 0 { late as f64 / t.cycles as f64 } else { 0.0 },
                },
                "overruns": t.overruns,
                "overrun_rate": t.overrun_rate(),
                "cpu_percent_of_core": round3(t.cpu_percent_of_core()),
                "cycles": t.cycles,
                "period_us": round3(t.period_ns as f64 / 1000.0),
                "pinned": t.rt.pinned, "sched_fifo": t.rt.sched_fifo,
            })
        })
        .collect();

    let (event_one_way, event_round_trip, event_lost) = ipc_pair(r.ipc_event.as_ref());
    let (poll_one_way, poll_round_trip, poll_lost) = ipc_pair(r.ipc_poll.as_ref());
    let at_rate: Vec<Value> = r
        .ipc_at_rate
        .iter()
        .map(|p| {
            json!({
                "rate_hz": p.rate_hz, "mode": p.mode.as_str(),
                "one_way": p4(&p.one_way), "round_trip": p4(&p.round_trip),
                "forward": p4(&p.forward), "backward": p4(&p.backward),
                "lost": p.lost, "sched_fifo": p.rt.sched_fifo,
            })
        })
        .collect();

    // cpu_percent: the nodes at the lowest rate that ran (the 1 kHz target); every rate is in
    // `loop[].cpu_percent`.
    let first_loop = r
        .loops
        .iter()
        .filter_map(|l| l.ran())
        .filter(|l| l.variant.is_none())
        .min_by(|a, b| a.rate_hz.total_cmp(&b.rate_hz));
    let cpu_percent = first_loop
        .map(|l| cpu_map(&l.cpu))
        .unwrap_or_else(|| Value::Object(Map::new()));

    let verdict: Vec<Value> = r
        .verdicts
        .iter()
        .map(|v| {
            json!({
                "rate_hz": v.rate_hz, "variant": v.variant, "pass": v.pass, "reason": v.reason,
                "budget_us": round3(v.budget_us),
                "compute_plus_ipc_p999_us": round3(v.compute_plus_ipc_p999_us),
                "allowed_misses": v.allowed_misses,
            })
        })
        .collect();

    json!({
        "compute_us": compute,
        "machine_stalls": machine_stalls,
        "plant_step": plant_steps,
        "loop": loops,
        "baseline_timer": timers,
        "baseline_ipc_us": {
            "event_one_way": event_one_way,
            "poll_one_way": poll_one_way,
            "event_round_trip": event_round_trip,
            "poll_round_trip": poll_round_trip,
            "event_lost": event_lost,
            "poll_lost": poll_lost,
            "pacing": "back to back (as upstream measures); `at_rate` is paced at each loop rate",
            "at_rate": at_rate,
        },
        "cpu_percent": cpu_percent,
        "cpu_percent_rate_hz": first_loop.map(|l| l.rate_hz),
        "cpu_percent_unit": "percent of one core (100 = one core busy), from /proc/<pid>/stat",
        "verdict": verdict,
        "pass": !r.verdicts.is_empty() && r.verdicts.iter().all(|v| v.pass),
        "machine": r.machine,
        "command": r.command,
        "config": r.config,
        "duration_s": r.duration_s,
        "loop_errors": loop_errors,
        "warnings": r.warnings,
    })
}
