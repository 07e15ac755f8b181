//! Reads a loop run's record (`trace.csv` and `summary.json` of `hysteron up`) into the
//! bench's distributions. Columns are found by their header names, so added columns never
//! break the reader.
//!
//! ```
//! let csv = "seq,t,latency_us,missed,wake_late_us,compute_us\n0,0,12.5,0,3.0,1.1\n1,0.001,900,1,2.0,1.2\n";
//! let t = bench::trace::parse_trace(csv.as_bytes(), 1000.0).unwrap();
//! assert_eq!((t.cycles, t.misses), (2, 1));
//! assert_eq!(t.latency.len(), 2);
//! ```

use std::io::BufRead;
use std::path::Path;

use anyhow::{anyhow, Context, Result};

use crate::hist::Distribution;

/// What the bench takes from one `trace.csv`.
#[derive(Clone, Debug)]
pub struct LoopTrace {
    pub cycles: u64,
    pub misses: u64,
    /// Sensor → command at the plant.
    pub latency: Distribution,
    /// Plant wake-up lateness against its absolute deadline (`wake_late_us`).
    pub jitter: Distribution,
    pub jitter_source: String,
    /// The controller's own compute inside the loop (`compute_us`), when recorded.
    pub compute: Distribution,
    /// What the slowest periods had in common (see [`TailAttribution`]).
    pub tail: Option<TailAttribution>,
    pub missed_periods: Option<TailAttribution>,
}

/// Where the time of a set of slow periods went, from their own trace rows (medians, µs): the
/// plant's wake-up lateness, the controller's compute, and the rest of the sensor→command
/// latency (transport and the controller's wake-up).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TailAttribution {
    /// Which rows: `latency >= p99.9` or `missed`.
    pub selection: String,
    pub rows: usize,
    pub latency_us: f64,
    pub plant_wake_late_us: f64,
    pub compute_us: f64,
    pub transport_and_wake_us: f64,
    /// Share of these rows whose plant woke later than half a period: the timer's fault.
    pub plant_late_by_half_period: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// (latency, plant wake lateness, compute) of one row, µs; NaN where not recorded.
type RowTiming = (f64, f64, f64, bool);

fn attribute(rows: &[RowTiming], selection: &str, period_us: f64) -> Option<TailAttribution> {
    if rows.is_empty() {
        return None;
    }
    let lat: Vec<f64> = rows.iter().map(|r| r.0).collect();
    let wake: Vec<f64> = rows.iter().map(|r| r.1).collect();
    let comp: Vec<f64> = rows.iter().map(|r| r.2).collect();
    let rest: Vec<f64> = rows
        .iter()
        .map(|r| r.0 - if r.2.is_finite() { r.2 } else { 0.0 })
        .collect();
    let late = rows.iter().filter(|r| r.1 > period_us / 2.0).count();
    Some(TailAttribution {
        selection: selection.to_string(),
        rows: rows.len(),
        latency_us: median(lat),
        plant_wake_late_us: median(wake),
        compute_us: median(comp),
        transport_and_wake_us: median(rest),
        plant_late_by_half_period: late as f64 / rows.len() as f64,
    })
}

fn column(header: &[&str], name: &str) -> Option<usize> {
    header.iter().position(|h| h.trim() == name)
}

pub fn parse_trace(reader: impl std::io::Read, rate_hz: f64) -> Result<LoopTrace> {
    let mut lines = std::io::BufReader::new(reader).lines();
    let header_line = lines
        .next()
        .ok_or_else(|| anyhow!("trace.csv is empty"))?
        .context("reading trace.csv")?;
    let header: Vec<&str> = header_line.split(',').collect();
    let latency_col = column(&header, "latency_us")
        .ok_or_else(|| anyhow!("trace.csv has no latency_us column"))?;
    let missed_col =
        column(&header, "missed").ok_or_else(|| anyhow!("trace.csv has no missed column"))?;
    let wake_col = column(&header, "wake_late_us");
    let compute_col = column(&header, "compute_us");
    let t_col = column(&header, "t");
    let tag = format!("loop {rate_hz} Hz");
    let mut out = LoopTrace {
        cycles: 0,
        misses: 0,
        latency: Distribution::new(&format!("{tag} sensor-to-command latency")),
        jitter: Distribution::new(&format!("{tag} period jitter")),
        jitter_source: String::new(),
        compute: Distribution::new(&format!("{tag} in-loop compute")),
        tail: None,
        missed_periods: None,
    };
    let mut timings: Vec<RowTiming> = Vec::new();
    let period_us = 1e6 / rate_hz;
    let mut last_t: Option<f64> = None;
    for line in lines {
        let line = line.context("reading trace.csv")?;
        if line.trim().is_empty() {
            continue;
        }
        let c: Vec<&str> = line.split(',').collect();
        let num = |i: usize| c.get(i).and_then(|s| s.trim().parse::<f64>().ok());
        out.cycles += 1;
        let missed = c
            .get(missed_col)
            .is_some_and(|s| s.trim() == "1" || s.trim() == "true");
        if missed {
            out.misses += 1;
        }
        let latency = num(latency_col);
        if let Some(l) = latency {
            out.latency.record_us(l);
        }
        let wake = wake_col.and_then(num);
        let compute = compute_col.and_then(num);
        timings.push((
            latency.unwrap_or(f64::NAN),
            wake.unwrap_or(f64::NAN),
            compute.unwrap_or(f64::NAN),
            missed,
        ));
        if let Some(w) = wake {
            out.jitter.record_us(w);
        } else if let (None, Some(t)) = (wake_col, t_col.and_then(num)) {
            // Without wake-up stamps the only timing left is the plant clock's spacing.
            if let Some(prev) = last_t {
                out.jitter.record_us(((t - prev) * 1e6 - period_us).abs());
            }
            last_t = Some(t);
        }
        if let Some(x) = compute {
            out.compute.record_us(x);
        }
    }
    if !out.latency.is_empty() {
        let threshold = out.latency.quantile_floor_us(0.999);
        let slow: Vec<RowTiming> = timings
            .iter()
            .copied()
            .filter(|r| r.0 >= threshold)
            .collect();
        out.tail = attribute(&slow, "latency >= p99.9", period_us);
    }
    let missed: Vec<RowTiming> = timings.iter().copied().filter(|r| r.3).collect();
    out.missed_periods = attribute(&missed, "missed", period_us);
    out.jitter_source = if wake_col.is_some() {
        "the plant's wake-up lateness against its absolute deadline (trace.csv wake_late_us)".into()
    } else {
        "|Δt − period| of the plant clock (trace.csv t; no wake-up stamps were recorded)".into()
    };
    Ok(out)
}

pub fn read_trace(path: &Path, rate_hz: f64) -> Result<LoopTrace> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    parse_trace(f, rate_hz).with_context(|| format!("reading {}", path.display()))
}

/// The parts of `summary.json` the bench reports beside its own figures.
#[derive(Clone, Debug, Default)]
pub struct LoopSummary {
    pub cycles: Option<u64>,
    pub misses: Option<u64>,
    pub samples_lost: Option<u64>,
    pub nodes: Vec<(String, u32)>,
    pub raw: serde_json::Value,
}

pub fn read_summary(path: &Path) -> Result<LoopSummary> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let u = |p: &str| v.pointer(p).and_then(|x| x.as_u64());
    let nodes = v
        .get("nodes")
        .and_then(|n| n.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|n| {
                    Some((
                        n.get("name")?.as_str()?.to_string(),
                        n.get("pid")?.as_u64()? as u32,
                    ))
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(LoopSummary {
        cycles: u("/cycles"),
        misses: u("/deadline/misses"),
        samples_lost: u("/samples/lost"),
        nodes,
        raw: v,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_found_by_name_and_empty_cells_skipped() {
        let csv = "seq,t,r,ym,y,ydot,u_d,v,u,sigma,controller_id,latency_us,missed,safe_state,compute_us,wake_late_us\n\
                   0,0.000,0,0,0,0,0,0,0,0,1,10.0,0,0,1.0,2.0\n\
                   1,0.001,0,0,0,0,0,0,0,0,1,,1,0,,\n\
                   2,0.002,0,0,0,0,0,0,0,0,1,30.0,0,0,3.0,4.0\n";
        let t = parse_trace(csv.as_bytes(), 1000.0).unwrap();
        assert_eq!(t.cycles, 3);
        assert_eq!(t.misses, 1);
        assert_eq!(t.latency.len(), 2);
        assert_eq!(t.jitter.len(), 2);
        assert_eq!(t.compute.len(), 2);
        assert!((t.latency.max_us() - 30.0).abs() < 0.05);
        assert!(t.jitter_source.contains("wake_late_us"));
        let tail = t.tail.unwrap();
        assert_eq!(tail.rows, 1);
        assert!((tail.latency_us - 30.0).abs() < 1e-9);
        assert!((tail.transport_and_wake_us - 27.0).abs() < 1e-9);
        let missed = t.missed_periods.unwrap();
        assert_eq!(missed.rows, 1);
        assert!(missed.latency_us.is_nan(), "the missed row has no latency");
    }

    #[test]
    fn without_wake_stamps_jitter_comes_from_the_clock() {
        let csv = "t,latency_us,missed\n0.0,1,0\n0.0011,1,0\n0.0020,1,0\n";
        let t = parse_trace(csv.as_bytes(), 1000.0).unwrap();
        assert_eq!(t.jitter.len(), 2);
        assert!(
            (t.jitter.max_us() - 100.0).abs() < 0.5,
            "{}",
            t.jitter.max_us()
        );
        assert!(t.jitter_source.contains("Δt"));
    }

    #[test]
    fn a_trace_without_latency_is_an_error() {
        assert!(parse_trace("seq,t\n0,0\n".as_bytes(), 1000.0).is_err());
        assert!(parse_trace("".as_bytes(), 1000.0).is_err());
    }

    #[test]
    fn summary_fields() {
        let dir = std::env::temp_dir().join(format!("bench-summary-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("summary.json");
        std::fs::write(
            &p,
            r#"{"cycles": 3000, "deadline": {"misses": 2, "miss_rate": 0.0007},
               "samples": {"published": 3000, "recorded": 3000, "lost": 0},
               "nodes": [{"name": "plant", "pid": 11, "restarts": 0}]}"#,
        )
        .unwrap();
        let s = read_summary(&p).unwrap();
        assert_eq!(s.cycles, Some(3000));
        assert_eq!(s.misses, Some(2));
        assert_eq!(s.samples_lost, Some(0));
        assert_eq!(s.nodes, vec![("plant".to_string(), 11)]);
        std::fs::remove_dir_all(&dir).ok();
    }
}
