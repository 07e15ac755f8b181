//! PNG plots with plotters: a latency histogram with a log count axis (as OSADL plots its
//! cyclictest latency histograms; the latency axis is logarithmic too, because on a VM the
//! range spans four decades) and a percentile plot against 1/(1 − p), as HdrHistogram's
//! plotter draws it. Text is rendered with DejaVu Sans embedded in the binary (`dejavu`), so no
//! system font or fontconfig is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use super::BenchResults;
use crate::hist::Distribution;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // Registration only fails for bytes that are not a font; dejavu ships a valid TTF.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Sixteen distinguishable colours (Tableau 10 and the darker halves of Paired).
const COLORS: [RGBColor; 16] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 0),
    RGBColor(106, 61, 154),
    RGBColor(177, 89, 40),
    RGBColor(51, 160, 44),
    RGBColor(31, 70, 120),
    RGBColor(251, 154, 153),
];

const WIDTH: u32 = 1240;
const HEIGHT: u32 = 640;
/// Width of the legend column right of the chart.
const LEGEND_WIDTH: u32 = 330;

/// The legend in its own column, so it never hides a curve.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    names: &[&str],
) -> Result<()> {
    for (i, name) in names.iter().enumerate() {
        let y = 60 + 24 * i as i32;
        let color = COLORS[i % COLORS.len()];
        area.draw(&PathElement::new(
            vec![(8, y), (36, y)],
            color.stroke_width(3),
        ))
        .map_err(e)?;
        area.draw(&Text::new(
            name.to_string(),
            (44, y - 8),
            ("sans-serif", 15).into_font().color(&BLACK),
        ))
        .map_err(e)?;
    }
    Ok(())
}

/// Bins per decade of the latency axis.
const BINS_PER_DECADE: f64 = 40.0;

/// Log-spaced bins of a distribution: (bin centre µs, count) for non-empty bins.
pub fn log_bins(d: &Distribution, lo_us: f64) -> Vec<(f64, u64)> {
    let mut bins: std::collections::BTreeMap<i64, u64> = std::collections::BTreeMap::new();
    for v in d.histogram().iter_recorded() {
        let us = (v.value_iterated_to() as f64 / 1000.0).max(lo_us);
        let idx = ((us / lo_us).log10() * BINS_PER_DECADE).floor() as i64;
        *bins.entry(idx).or_default() += v.count_at_value();
    }
    bins.into_iter()
        .map(|(i, c)| (lo_us * 10f64.powf((i as f64 + 0.5) / BINS_PER_DECADE), c))
        .collect()
}

/// (1/(1 − q), latency µs) points of the percentile curve; the last point is the maximum, put
/// at 1/(1 − q) = n (the quantile of the n-th of n samples).
pub fn percentile_points(d: &Distribution) -> Vec<(f64, f64)> {
    let h = d.histogram();
    if h.is_empty() {
        return Vec::new();
    }
    let mut pts: Vec<(f64, f64)> = h
        .iter_quantiles(crate::hgrm::TICKS_PER_HALF_DISTANCE)
        // Beyond 1/(1 - q) = n a tick only repeats the maximum: n samples resolve no finer.
        .filter(|v| {
            v.quantile_iterated_to() < 1.0
                && 1.0 / (1.0 - v.quantile_iterated_to()) < h.len() as f64
        })
        .map(|v| {
            (
                1.0 / (1.0 - v.quantile_iterated_to()),
                v.value_iterated_to() as f64 / 1000.0,
            )
        })
        .collect();
    pts.push(((h.len() as f64).max(1.0), h.max() as f64 / 1000.0));
    pts
}

fn decade_floor(x: f64) -> f64 {
    10f64.powf(x.log10().floor())
}
fn decade_ceil(x: f64) -> f64 {
    10f64.powf(x.log10().ceil())
}

fn e(err: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("plotting: {err}")
}

pub fn histogram_png(path: &Path, title: &str, series: &[(&str, &Distribution)]) -> Result<bool> {
    let series: Vec<_> = series.iter().filter(|(_, d)| !d.is_empty()).collect();
    if series.is_empty() {
        return Ok(false);
    }
    register_font();
    let lo = series
        .iter()
        .map(|(_, d)| d.histogram().min_nz() as f64 / 1000.0)
        .fold(f64::INFINITY, f64::min)
        .max(0.01);
    let hi = series
        .iter()
        .map(|(_, d)| d.max_us())
        .fold(0.0, f64::max)
        .max(lo * 10.0);
    let x_lo = decade_floor(lo);
    let x_hi = decade_ceil(hi * 1.05);
    let binned: Vec<Vec<(f64, u64)>> = series.iter().map(|(_, d)| log_bins(d, x_lo)).collect();
    let max_count = binned
        .iter()
        .flat_map(|b| b.iter().map(|(_, c)| *c))
        .max()
        .unwrap_or(1) as f64;
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let (plot_area, legend_area) = root.split_horizontally(WIDTH - LEGEND_WIDTH);
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .margin_right(30)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (x_lo..x_hi).log_scale(),
            (0.8f64..decade_ceil(max_count * 2.0)).log_scale(),
        )
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("latency (µs)")
        .y_desc("count per bin (log)")
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    for (i, (_, bins)) in series.iter().zip(binned.iter()).enumerate() {
        let color = COLORS[i % COLORS.len()];
        // A step outline, like OSADL's plots: flat over each bin, vertical between bins.
        // Between bins that are not neighbours the outline drops to the axis floor.
        let ratio = 10f64.powf(0.5 / BINS_PER_DECADE);
        let floor = 0.8;
        let mut pts = Vec::with_capacity(bins.len() * 4);
        let mut last_right: Option<f64> = None;
        for (x, c) in bins {
            let (left, right) = (x / ratio, x * ratio);
            if let Some(prev) = last_right {
                if left / prev > 1.0001 {
                    pts.push((prev, floor));
                    pts.push((left, floor));
                }
            } else {
                pts.push((left, floor));
            }
            pts.push((left, *c as f64));
            pts.push((right, *c as f64));
            last_right = Some(right);
        }
        if let Some(prev) = last_right {
            pts.push((prev, floor));
        }
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(e)?;
    }
    let names: Vec<&str> = series.iter().map(|(n, _)| *n).collect();
    draw_legend(&legend_area, &names)?;
    root.present().map_err(e)?;
    Ok(true)
}

fn percentile_label(x: f64) -> String {
    // x = 1/(1-p): 1 → 0 %, 10 → 90 %, 100 → 99 %, 1000 → 99.9 % ...
    if x <= 1.0 {
        return "0%".into();
    }
    let p = 100.0 * (1.0 - 1.0 / x);
    let decimals = (x.log10().round() as i32 - 2).max(0) as usize;
    format!("{p:.decimals$}%")
}

pub fn percentile_png(path: &Path, title: &str, series: &[(&str, &Distribution)]) -> Result<bool> {
    let series: Vec<_> = series.iter().filter(|(_, d)| !d.is_empty()).collect();
    if series.is_empty() {
        return Ok(false);
    }
    register_font();
    let curves: Vec<Vec<(f64, f64)>> = series.iter().map(|(_, d)| percentile_points(d)).collect();
    let x_hi = decade_ceil(
        curves
            .iter()
            .flat_map(|c| c.iter().map(|p| p.0))
            .fold(10.0, f64::max),
    );
    let y_lo = decade_floor(
        curves
            .iter()
            .flat_map(|c| c.iter().map(|p| p.1))
            .fold(f64::INFINITY, f64::min)
            .max(0.01),
    );
    let y_hi = decade_ceil(
        curves
            .iter()
            .flat_map(|c| c.iter().map(|p| p.1))
            .fold(0.0, f64::max)
            * 1.05,
    )
    .max(y_lo * 10.0);
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let (plot_area, legend_area) = root.split_horizontally(WIDTH - LEGEND_WIDTH);
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .margin_right(30)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((1f64..x_hi).log_scale(), (y_lo..y_hi).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency (µs)")
        .x_label_formatter(&|v| percentile_label(*v))
        .y_label_formatter(&|v| format!("{v}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    for (i, (_, pts)) in series.iter().zip(curves).enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(e)?;
    }
    let names: Vec<&str> = series.iter().map(|(n, _)| *n).collect();
    draw_legend(&legend_area, &names)?;
    root.present().map_err(e)?;
    Ok(true)
}

/// The plots of a run: per rate (loop, timer, IPC at that rate) and for the compute step.
pub fn write_plots(r: &BenchResults, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut rates: Vec<f64> = r.timers.iter().map(|t| t.rate_hz).collect();
    for l in &r.loops {
        if !rates.contains(&l.rate_hz()) {
            rates.push(l.rate_hz());
        }
    }
    for rate in rates {
        let mut series: Vec<(String, &Distribution)> = Vec::new();
        for l in r
            .loops
            .iter()
            .filter_map(|l| l.ran())
            .filter(|l| l.rate_hz == rate)
        {
            match &l.variant {
                None => {
                    series.push(("loop sensor→command".into(), &l.latency));
                    series.push(("loop period jitter".into(), &l.jitter));
                }
                Some(v) => series.push((format!("loop sensor→command, {v}"), &l.latency)),
            }
        }
        if let Some(t) = r.timer_at(rate) {
            series.push(("timer wake-up".into(), &t.wake_latency));
        }
        for p in r.ipc_at_rate.iter().filter(|p| p.rate_hz == Some(rate)) {
            series.push((format!("ipc {} round trip", p.mode.as_str()), &p.round_trip));
        }
        let named: Vec<(&str, &Distribution)> =
            series.iter().map(|(n, d)| (n.as_str(), *d)).collect();
        let tag = format!("{rate}hz");
        let h = dir.join(format!("histogram-{tag}.png"));
        if histogram_png(&h, &format!("Latency histogram at {rate} Hz"), &named)? {
            out.push(h);
        }
        let p = dir.join(format!("percentiles-{tag}.png"));
        if percentile_png(&p, &format!("Latency by percentile at {rate} Hz"), &named)? {
            out.push(p);
        }
    }
    let compute: Vec<(&str, &Distribution)> = r
        .compute
        .iter()
        .map(|c| (c.name.as_str(), &c.step))
        .collect();
    let h = dir.join("histogram-compute.png");
    if histogram_png(&h, "Inversion + control step", &compute)? {
        out.push(h);
    }
    let p = dir.join("percentiles-compute.png");
    if percentile_png(&p, "Inversion + control step by percentile", &compute)? {
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Distribution {
        let mut d = Distribution::new("s");
        for i in 0..5000u64 {
            d.record_ns(2_000 + (i * 7919) % 30_000 + if i % 997 == 0 { 400_000 } else { 0 });
        }
        d
    }

    #[test]
    fn bins_hold_every_count() {
        let d = sample();
        let bins = log_bins(&d, 1.0);
        assert_eq!(bins.iter().map(|b| b.1).sum::<u64>(), d.len());
        assert!(bins.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn percentile_curve_is_monotone_and_ends_at_the_max() {
        let d = sample();
        let pts = percentile_points(&d);
        assert!(pts.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
        assert_eq!(pts.last().unwrap().1, d.max_us());
    }

    #[test]
    fn labels_read_as_percentiles() {
        assert_eq!(percentile_label(1.0), "0%");
        assert_eq!(percentile_label(10.0), "90%");
        assert_eq!(percentile_label(100.0), "99%");
        assert_eq!(percentile_label(1000.0), "99.9%");
        assert_eq!(percentile_label(10000.0), "99.99%");
    }

    #[test]
    fn writes_png_files_with_embedded_font() {
        let dir = std::env::temp_dir().join(format!("bench-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let d = sample();
        let h = dir.join("h.png");
        let p = dir.join("p.png");
        assert!(histogram_png(&h, "t", &[("a", &d)]).unwrap());
        assert!(percentile_png(&p, "t", &[("a", &d)]).unwrap());
        for f in [&h, &p] {
            let bytes = std::fs::read(f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG");
        }
        let empty = Distribution::new("e");
        assert!(!histogram_png(&dir.join("x.png"), "t", &[("e", &empty)]).unwrap());
        std::fs::remove_dir_all(&dir).ok();
    }
}
