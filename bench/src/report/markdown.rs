//! `bench.md`: the tables of a run, its plots and the list of `.hgrm` files.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{BenchResults, LoopOutcome, MachineStalls};
use crate::hist::Distribution;
use crate::ipc::PingPongResult;
use crate::stalls::GAP_FLOOR_NS;

/// A rate (misses per period) for a table: "0" or one decimal of scientific notation.
fn sci(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else {
        format!("{x:.1e}")
    }
}

fn f(x: f64) -> String {
    if !x.is_finite() {
        "–".into()
    } else if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.2}")
    }
}

fn rel(path: &Path, dir: &Path) -> String {
    path.strip_prefix(dir).unwrap_or(path).display().to_string()
}

fn ipc_row(out: &mut String, pacing: &str, p: &PingPongResult) {
    let o = p.one_way.summary();
    let r = p.round_trip.summary();
    let _ = writeln!(
        out,
        "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        p.mode.as_str(),
        pacing,
        f(o.p50),
        f(o.p99),
        f(o.p999),
        f(o.max),
        f(r.p50),
        f(r.p99),
        f(r.p999),
        f(r.max),
        r.n,
        p.lost
    );
}

fn dist_cells(d: &Distribution) -> String {
    let s = d.summary();
    format!(
        "{} | {} | {} | {} | {}",
        f(s.p50),
        f(s.p99),
        f(s.p999),
        f(s.p9999),
        f(s.max)
    )
}

fn stalls_section(o: &mut String, st: &MachineStalls) {
    let p = &st.probe;
    let g = p.gaps.summary();
    let _ = writeln!(
        o,
        "\n## Machine stalls (oslat-style)\n\nA thread pinned on the controller's core{} (pinned: {}, SCHED_FIFO: {}, plant load on the other core: {}) read CLOCK_MONOTONIC in a tight loop for {:.2} s ({} reads, {:.0} ns each) and recorded every gap between two consecutive reads longer than {} µs: time the core was taken from it (interrupts, the hypervisor, other tasks), which any step running there would have been stretched by. As for the compute rows, it rested 2 ms after every 20 ms of spinning (the real-time throttle); rests are neither spun time nor gaps. rt-tests' `oslat` makes the same measurement.\n",
        p.core.map(|c| format!(" (core {c})")).unwrap_or_default(),
        p.rt.pinned,
        p.rt.sched_fifo,
        if st.plant_load { "yes" } else { "no" },
        p.spun_s(),
        p.reads,
        p.mean_read_ns(),
        GAP_FLOOR_NS as f64 / 1e3
    );
    let _ = writeln!(
        o,
        "| gap longer than (µs) | count | per second of spinning |\n|---:|---:|---:|"
    );
    for (threshold_ns, count, per_s) in p.table() {
        let _ = writeln!(
            o,
            "| {} | {} | {} |",
            threshold_ns as f64 / 1e3,
            count,
            f(per_s)
        );
    }
    let _ = writeln!(
        o,
        "\nGaps longer than {} µs: p50 {} µs, p99 {} µs, max {} µs (n {}).",
        GAP_FLOOR_NS as f64 / 1e3,
        f(g.p50),
        f(g.p99),
        f(g.max),
        g.n
    );
    let _ = writeln!(
        o,
        "\nThe compute table's machine floor for a step of duration d is d + s, with s the shortest gap such that (gaps longer than s per second) × d ≤ 1e-3: the stalls taken as a Poisson process independent of the step, so a step is stretched by more than s with probability ≈ rate(> s) × d. For the stalls seen here it is a lower bound (the step's own spread, and two stalls in one step, only add to it); the compute rows ran at other moments, whose stalls may be fewer or more, so beside a row it is an estimate of what the machine alone costs, not a bound."
    );
    if p.mean_read_ns() > GAP_FLOOR_NS as f64 / 4.0 {
        let _ = writeln!(
            o,
            "\n**The clock read itself costs {:.0} ns here**, near the {} µs floor: the short gaps count reads, not the machine.",
            p.mean_read_ns(),
            GAP_FLOOR_NS as f64 / 1e3
        );
    }
}

pub fn to_markdown(r: &BenchResults, plots: &[PathBuf], hgrm: &[PathBuf], dir: &Path) -> String {
    let mut o = String::new();
    let m = &r.machine;
    let _ = writeln!(o, "# hysteron bench\n");
    let _ = writeln!(o, "Command: `{}`  ", r.command);
    let _ = writeln!(o, "Config: `{}`  ", r.config);
    let _ = writeln!(
        o,
        "Machine: {} cores ({}), kernel {} `{}` (preemption: {}), clock source {}, sched_rt_runtime_us {}, isolated cpus `{}`  ",
        m.cores,
        m.cpu_model,
        m.kernel,
        m.kernel_version,
        m.preempt_model,
        m.clock_source,
        m.sched_rt_runtime_us
            .map(|v| v.to_string())
            .unwrap_or_else(|| "?".into()),
        m.isolated_cpus
    );
    let _ = writeln!(
        o,
        "SCHED_FIFO took effect: **{}**; mlockall took effect: **{}**\n",
        m.sched_fifo, m.mlockall
    );
    let _ = writeln!(
        o,
        "All latencies in µs. Compare figures only within one run: on a VM the tails drift over the day.\n"
    );

    let _ = writeln!(o, "## Verdict\n");
    let _ = writeln!(o, "| rate (Hz) | pass | reason |\n|---:|:---:|---|");
    for v in &r.verdicts {
        let _ = writeln!(
            o,
            "| {} | {} | {} |",
            crate::report::loop_label(v.rate_hz, v.variant.as_deref()),
            if v.pass { "yes" } else { "**no**" },
            v.reason
        );
    }

    let _ = writeln!(
        o,
        "\n## Compute: one inversion-plus-control step\n\nL1 with the HEM inverse filter, `ControlLaw::step` timed alone (the plant is stepped between samples, untimed), pinned on the controller's core.\n"
    );
    let _ = writeln!(
        o,
        "| variant | quadrature | kernel | inverse | p50 | p99 | p99.9 | p99.99 | max | n | machine floor p99.9 | target p99.9 |\n|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for c in &r.compute {
        let s = c.step.summary();
        let target = r
            .compute_goal(c)
            .map(|g| g.describe("**"))
            .unwrap_or_default();
        let _ = writeln!(
            o,
            "| {}{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.name,
            if c.configured { " (configured)" } else { "" },
            c.quadrature,
            c.kernel,
            c.inverse,
            f(s.p50),
            f(s.p99),
            f(s.p999),
            f(s.p9999),
            f(s.max),
            s.n,
            r.compute_floor_us(c).map(f).unwrap_or_else(|| "–".into()),
            target
        );
    }
    if r.stalls.is_some() {
        let _ = writeln!(
            o,
            "\nMachine floor p99.9: the p99.9 a step as long as the row's p50 would have on this core from the machine's stalls alone (next section), whatever its code does. A target below it is out of reach on this machine (an estimate: the stalls were measured at another moment); it is still counted as missed."
        );
    }

    if let Some(st) = &r.stalls {
        stalls_section(&mut o, st);
    }

    if !r.plant_steps.is_empty() {
        let _ = writeln!(
            o,
            "\n## Plant: one period of the simulator (actuator and every integration substep)\n\n`PlantSimulator::step` timed alone, pinned on the plant's core. Its budget is what the period leaves after the command window: the plant integrates once the command is in, which may be as late as the window's end.\n"
        );
        let _ = writeln!(
            o,
            "| rate (Hz) | plant | p50 | p99 | p99.9 | p99.99 | max | budget | p99.9 within |\n|---:|---|---:|---:|---:|---:|---:|---:|:---:|"
        );
        for p in &r.plant_steps {
            let within = p.step.summary().p999 <= p.budget_us;
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | {} |",
                p.rate_hz,
                p.name,
                dist_cells(&p.step),
                f(p.budget_us),
                if within { "yes" } else { "**no**" }
            );
        }
    }

    let _ = writeln!(
        o,
        "\n## Loop: plant, controller and estimator processes (`hysteron up`)\n"
    );
    let _ = writeln!(
        o,
        "| rate (Hz) | cycles | latency p50 | p99 | p99.9 | p99.99 | max | jitter p50 | p99 | p99.9 | max | misses | miss rate | timer overrun rate | CPU % of machine |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for l in &r.loops {
        match l {
            LoopOutcome::Ran(l) => {
                let j = l.jitter.summary();
                let timer_rate = r
                    .timer_at(l.rate_hz)
                    .map(|t| sci(t.overrun_rate()))
                    .unwrap_or_default();
                let cpu: f64 = l.cpu.iter().map(|c| c.percent_of_core).sum::<f64>()
                    / r.machine.cores.max(1) as f64;
                let _ = writeln!(
                    o,
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    crate::report::loop_label(l.rate_hz, l.variant.as_deref()),
                    l.cycles,
                    dist_cells(&l.latency),
                    f(j.p50),
                    f(j.p99),
                    f(j.p999),
                    f(j.max),
                    l.misses,
                    sci(l.misses as f64 / l.cycles.max(1) as f64),
                    timer_rate,
                    f(cpu)
                );
            }
            LoopOutcome::Failed { error, .. } => {
                let _ = writeln!(o, "| {} | did not run: {error} |||||||||||||", l.label());
            }
        }
    }
    let ran: Vec<_> = r.loops.iter().filter_map(|l| l.ran()).collect();
    if !ran.is_empty() {
        let _ = writeln!(
            o,
            "\nLatency: sensor→command as the plant measures it, over the answered periods (a missed period has none). Jitter: {}.",
            ran[0].jitter_source
        );
        for l in &ran {
            let _ = writeln!(
                o,
                "Controller wake-up at {} Hz: {}.  ",
                crate::report::loop_label(l.rate_hz, l.variant.as_deref()),
                l.wake_mode
            );
        }
        let _ = writeln!(
            o,
            "\n| rate (Hz) | in-loop compute p50 | p99 | p99.9 | p99.99 | max |\n|---:|---:|---:|---:|---:|---:|"
        );
        for l in &ran {
            let _ = writeln!(
                o,
                "| {} | {} |",
                crate::report::loop_label(l.rate_hz, l.variant.as_deref()),
                dist_cells(&l.compute)
            );
        }
        let _ = writeln!(
            o,
            "\nWhere the time of the slow periods went (medians over those rows, µs):\n\n| rate (Hz) | periods | n | latency | plant wake-up late | compute | transport + controller wake-up | plant > ½ period late |\n|---:|---|---:|---:|---:|---:|---:|---:|"
        );
        for l in &ran {
            for t in l.tail.iter().chain(l.missed_periods.iter()) {
                let _ = writeln!(
                    o,
                    "| {} | {} | {} | {} | {} | {} | {} | {:.0} % |",
                    crate::report::loop_label(l.rate_hz, l.variant.as_deref()),
                    t.selection,
                    t.rows,
                    f(t.latency_us),
                    f(t.plant_wake_late_us),
                    f(t.compute_us),
                    f(t.transport_and_wake_us),
                    100.0 * t.plant_late_by_half_period
                );
            }
        }
    }
    if !ran.is_empty() {
        // Every role any loop ran, in name order: a loop without an estimator has an empty
        // cell in its column, not its neighbours' figures shifted into it.
        let mut roles: Vec<&str> = ran
            .iter()
            .flat_map(|l| l.cpu.iter().map(|c| c.role.as_str()))
            .collect();
        roles.sort_unstable();
        roles.dedup();
        let _ = writeln!(
            o,
            "\n### CPU per process (% of one core)\n\n| rate (Hz) | {} |\n|---:|{}",
            roles.join(" | "),
            "---:|".repeat(roles.len())
        );
        for l in &ran {
            let cells: Vec<String> = roles
                .iter()
                .map(|role| {
                    l.cpu
                        .iter()
                        .find(|c| c.role == *role)
                        .map_or("–".to_string(), |c| f(c.percent_of_core))
                })
                .collect();
            let _ = writeln!(
                o,
                "| {} | {} |",
                crate::report::loop_label(l.rate_hz, l.variant.as_deref()),
                cells.join(" | ")
            );
        }
        // What waking up alone costs here: the plant and the controller each wait on a timer
        // once per period, so twice the bare timer loop's CPU is spent before any work.
        let mut floors_shown: Vec<f64> = Vec::new();
        for t in &r.timers {
            // One line a rate (a rate may have had its timer measured more than once).
            if floors_shown.contains(&t.rate_hz) {
                continue;
            }
            floors_shown.push(t.rate_hz);
            let floor = 2.0 * t.cpu_percent_of_core();
            let _ = writeln!(
                o,
                "\nFloor at {} Hz: the bare timer loop (below) takes {} % of a core, so the two timer-paced nodes (plant, controller) spend {} % of a core ({} % of the machine) waking up before any work.",
                t.rate_hz,
                f(t.cpu_percent_of_core()),
                f(floor),
                f(floor / r.machine.cores.max(1) as f64)
            );
        }
    }

    let _ = writeln!(
        o,
        "\n## Baseline: absolute-deadline timer loop (what cyclictest measures)\n"
    );
    let _ = writeln!(
        o,
        "| rate (Hz) | cycles | wake p50 | p99 | p99.9 | p99.99 | max | overruns | overrun rate | later than the command window | rate | CPU % of one core | SCHED_FIFO |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|"
    );
    for t in &r.timers {
        let (threshold, late) = r.timer_late_beyond_window(t.rate_hz).unwrap_or((0.0, 0));
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} (> {} µs) | {} | {} | {} |",
            t.rate_hz,
            t.cycles,
            dist_cells(&t.wake_latency),
            t.overruns,
            sci(t.overrun_rate()),
            late,
            f(threshold),
            sci(late as f64 / t.cycles.max(1) as f64),
            f(t.cpu_percent_of_core()),
            t.rt.sched_fifo
        );
    }
    let _ = writeln!(
        o,
        "\nAn overrun is a wake-up at or after the next deadline (cyclictest's sense; the verdict's baseline). \
         A wake-up later than the command window ({:.0} % of the period) leaves the loop no time to answer: \
         a plant woken that late misses its period whatever the controller does.",
        100.0 * r.command_window
    );

    let _ = writeln!(
        o,
        "\n## Baseline: raw iceoryx2 ping-pong, 64-byte samples, two processes\n"
    );
    let _ = writeln!(
        o,
        "| wake-up | pacing | one-way p50 | p99 | p99.9 | max | round trip p50 | p99 | p99.9 | max | n | lost |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for p in r.ipc_event.iter().chain(r.ipc_poll.iter()) {
        ipc_row(&mut o, "back to back", p);
    }
    for p in &r.ipc_at_rate {
        ipc_row(&mut o, &format!("{} Hz", p.rate_hz.unwrap_or(0.0)), p);
    }
    let _ = writeln!(
        o,
        "\nEvent: the receiver blocks on an iceoryx2 listener. Poll: it spins on its subscriber (at normal priority: a spinning SCHED_FIFO thread is throttled by sched_rt_runtime_us). One-way legs are stamped by both processes on CLOCK_MONOTONIC."
    );

    if !plots.is_empty() {
        let _ = writeln!(o, "\n## Plots\n");
        for p in plots {
            let name = rel(p, dir);
            let _ = writeln!(o, "![{name}]({name})\n");
        }
    }
    if !hgrm.is_empty() {
        let _ = writeln!(o, "## Distributions (HdrHistogram percentile format, µs)\n");
        for h in hgrm {
            let _ = writeln!(o, "- [{0}]({0})", rel(h, dir));
        }
    }
    if !r.warnings.is_empty() {
        let _ = writeln!(o, "\n## Warnings\n");
        for w in &r.warnings {
            let _ = writeln!(o, "- {w}");
        }
    }
    o
}
