//! Size and write cost of `trace.mcap` per 10 000 trace rows (a realtime run's rows: every
//! field set, a parameter update every 100 rows), measured the way the recorder writes it
//! (a thread fed over the bounded channel, closed with its summary):
//! `cargo run --release -p hysteron-telemetry --example mcap_cost`.

use hysteron_base::samples::{ParameterUpdate, TraceRow};
use hysteron_telemetry::channels::TraceCodec;
use hysteron_telemetry::{McapFile, Record, RunShape};
use std::time::Instant;

const ROWS: u64 = 10_000;

fn row(seq: u64) -> TraceRow {
    let mut r = TraceRow::new();
    let t = seq as f64 * 1e-3;
    r.seq = seq;
    r.t = t;
    r.r = (t * std::f64::consts::TAU).sin() * 2e-5;
    r.ym = r.r * 0.99;
    r.y = r.ym + 1e-8 * (t * 50.0).cos();
    r.ydot = (t * std::f64::consts::TAU).cos() * 1.2e-4;
    r.u_d = 3.1e-3 * r.r;
    r.v = 1.7e5 * r.r;
    r.u = r.u_d * 1.001;
    r.sigma = 1e-9 * t;
    r.latency_ns = 17_000 + (seq * 7919) % 5000;
    r.compute_ns = 2_100 + (seq * 104_729) % 900;
    r.wake_late_ns = 11_000 + (seq * 15_485_863) % 7000;
    r.parameter_version = seq / 100;
    r.controller_id = 1;
    r
}

fn main() {
    let dir = std::env::temp_dir().join(format!("hysteron-mcap-cost-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("trace.mcap");
    let mut buf = Vec::new();
    let codec = TraceCodec::new(false);
    let start = Instant::now();
    for seq in 0..ROWS {
        codec.encode(&row(seq), &mut buf);
    }
    let encode = start.elapsed();
    let mut runs = Vec::new();
    for _ in 0..5 {
        let start = Instant::now();
        let mut mcap = McapFile::create(&path, RunShape { lockstep: false }, 1000.0).unwrap();
        for seq in 0..ROWS {
            mcap.send(Record::Row(row(seq))).unwrap();
            if seq % 100 == 0 {
                let mut p = ParameterUpdate::new();
                p.version = seq / 100;
                p.effective_seq = seq;
                p.flags = 0;
                p.len = 16;
                for (i, c) in p.coefficients[..16].iter_mut().enumerate() {
                    *c = 0.1 + i as f64 * 1e-3 + seq as f64 * 1e-7;
                }
                mcap.send(Record::Update(Box::new(p))).unwrap();
            }
        }
        mcap.finish().unwrap();
        runs.push(start.elapsed());
    }
    runs.sort();
    let size = std::fs::metadata(&path).unwrap().len();
    println!(
        "{ROWS} rows (+{} parameter updates): trace.mcap {size} B ({:.0} B/row, uncompressed chunks), write {:.1} ms median of 5 (min {:.1}, max {:.1}; {:.2} µs/row), of which JSON encoding {:.1} ms",
        ROWS / 100,
        size as f64 / ROWS as f64,
        runs[2].as_secs_f64() * 1e3,
        runs[0].as_secs_f64() * 1e3,
        runs[4].as_secs_f64() * 1e3,
        runs[2].as_secs_f64() * 1e6 / ROWS as f64,
        encode.as_secs_f64() * 1e3,
    );
    let _ = std::fs::remove_dir_all(&dir);
}
