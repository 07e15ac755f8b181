//! Prints the compute table of one scenario without the rest of the bench:
//! `cargo run --release -p bench --example compute_table -- configs/l1_cos.toml 20000 [FILTER]`
//! (FILTER: only the variants whose name contains it — handy under `perf record`)
//! (pinned on core 1, SCHED_FIFO when permitted; no plant load on the other core — use
//! `hysteron bench` for the full conditions: the plant load on the other core).

use bench::compute::{time_variant, variants, ComputeRun};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| "configs/l1_cos.toml".into());
    let samples: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20_000);
    let filter = args.next().unwrap_or_default();
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(&path)?)?;
    let controller: controllers::ControllerConfig = table["controller"].clone().try_into()?;
    let plant: plant::simulator::PlantConfig = table["plant"].clone().try_into()?;
    let reference: plant::signal::Signal = table["reference"].clone().try_into()?;
    let run = ComputeRun {
        warmup: 1000,
        samples,
        max_seconds: 10.0,
        min_samples: 1000,
        core: Some(1),
        fifo: true,
        ..ComputeRun::quick(1000.0)
    };
    println!(
        "| variant | p50 µs | p99 µs | p99.9 µs | max µs | n |\n|---|---:|---:|---:|---:|---:|"
    );
    for v in variants(&controller, plant.actuator.as_ref())?
        .into_iter()
        .filter(|v| v.name.contains(&filter))
    {
        let s = time_variant(&v, &plant, &reference, &run)?.summary();
        println!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.1} | {} |",
            v.name, s.p50, s.p99, s.p999, s.max, s.n
        );
    }
    Ok(())
}
