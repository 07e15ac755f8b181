//! `report.md` with PNG plots (plotters, bitmap backend). Text is drawn with the DejaVu Sans
//! bytes embedded by the `dejavu` crate through plotters' `ab_glyph` feature, so no system
//! font or fontconfig is needed on a fresh machine.
//!
//! ```no_run
//! use runtime::report::{Series, plot_lines};
//! let t = vec![0.0, 1.0, 2.0];
//! let y = vec![0.0, 1.0, 0.5];
//! plot_lines(std::path::Path::new("/tmp/x.png"), "demo", "t (s)", "y", &t, &[("y", &y)]).unwrap();
//! let _ = Series::default();
//! ```

use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use plotters::backend::DrawingBackend;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

/// Register the embedded font for the family plotters calls "sans-serif".
pub fn register_fonts() {
    FONT.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            let bytes = match style {
                FontStyle::Bold => dejavu::sans::bold(),
                _ => dejavu::sans::regular(),
            };
            let _ = plotters::style::register_font("sans-serif", style, bytes);
        }
    });
}

/// Decimated time series for the plots.
#[derive(Debug, Default, Clone)]
pub struct Series {
    /// Time.
    pub t: Vec<f64>,
    /// Reference.
    pub r: Vec<f64>,
    /// Desired output.
    pub ym: Vec<f64>,
    /// Position.
    pub y: Vec<f64>,
    /// Desired actuator output.
    pub u_d: Vec<f64>,
    /// Actuator output.
    pub u: Vec<f64>,
    /// Field.
    pub v: Vec<f64>,
    /// Times at which a node was restarted (marked on the plots).
    pub marks: Vec<f64>,
}

fn finite_range(series: &[&[f64]]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in series {
        for &x in s.iter() {
            if x.is_finite() {
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-300 {
        let pad = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        return (lo - pad, hi + pad);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

/// Plain decimals where they read well, engineering notation elsewhere.
fn axis_label(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        "0".into()
    } else if (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.2e}")
    }
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Line plot of several series against `t`; NaN breaks a line.
pub fn plot_lines(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    t: &[f64],
    series: &[(&str, &[f64])],
) -> Result<()> {
    plot_lines_marked(path, title, xlabel, ylabel, t, series, &[])
}

/// What drawing on the bitmap backend can fail with.
type Drawn =
    Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

/// [`plot_lines`] with vertical marks (restarts, swaps).
pub fn plot_lines_marked(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    t: &[f64],
    series: &[(&str, &[f64])],
    marks: &[f64],
) -> Result<()> {
    register_fonts();
    let draw = || -> Drawn {
        let root = BitMapBackend::new(path, (1000, 450)).into_drawing_area();
        root.fill(&WHITE)?;
        let (x0, x1) = finite_range(&[t]);
        let all: Vec<&[f64]> = series.iter().map(|(_, s)| *s).collect();
        let (y0, y1) = finite_range(&all);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .label_style(("sans-serif", 14))
            .y_label_formatter(&|v| axis_label(*v))
            .draw()?;
        for &m in marks {
            chart.draw_series(LineSeries::new([(m, y0), (m, y1)], BLACK.mix(0.5)))?;
        }
        for (i, (name, s)) in series.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            // Split at NaN so a missing value does not draw a line to nowhere.
            let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for (&x, &y) in t.iter().zip(s.iter()) {
                if x.is_finite() && y.is_finite() {
                    segments.last_mut().expect("non-empty").push((x, y));
                } else if !segments.last().expect("non-empty").is_empty() {
                    segments.push(Vec::new());
                }
            }
            let mut first = true;
            for seg in segments.into_iter().filter(|s| !s.is_empty()) {
                let drawn = chart.draw_series(LineSeries::new(seg, color.stroke_width(2)))?;
                if first {
                    drawn.label(*name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
                    first = false;
                }
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().with_context(|| format!("cannot draw {}", path.display()))
}

/// Histogram of a latency distribution (ns values), x in µs, log count axis.
pub fn plot_histogram(path: &Path, title: &str, h: &Histogram<u64>) -> Result<()> {
    register_fonts();
    let draw =
        || -> Drawn {
            let root = BitMapBackend::new(path, (1000, 450)).into_drawing_area();
            root.fill(&WHITE)?;
            let bins = 80usize;
            let (hi_us, counts) = if h.is_empty() {
                (1.0, vec![0u64; bins])
            } else {
                // Show up to p99.9 (×1.5) so the body is visible; everything beyond lands in the
                // last bin, and the title says how far the maximum went.
                let top = (h.value_at_quantile(0.999) as f64 * 1.5).max(1.0) / 1e3;
                let mut counts = vec![0u64; bins];
                for v in h.iter_recorded() {
                    let x = v.value_iterated_to() as f64 / 1e3;
                    let b = ((x / top) * bins as f64) as usize;
                    counts[b.min(bins - 1)] += v.count_at_value();
                }
                (top, counts)
            };
            let cmax = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
            let full_title = if h.is_empty() {
                format!("{title} (no samples)")
            } else {
                format!(
                    "{title}: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                    h.value_at_quantile(0.5) as f64 / 1e3,
                    h.value_at_quantile(0.99) as f64 / 1e3,
                    h.max() as f64 / 1e3
                )
            };
            let mut chart = ChartBuilder::on(&root)
                .caption(full_title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..hi_us, (0.8..cmax * 2.0).log_scale())?;
            chart
                .configure_mesh()
                .x_desc("µs")
                .y_desc("periods")
                .label_style(("sans-serif", 14))
                .draw()?;
            let w = hi_us / bins as f64;
            chart.draw_series(counts.iter().enumerate().filter(|(_, &c)| c > 0).map(
                |(i, &c)| {
                    Rectangle::new(
                        [(i as f64 * w, 0.8), ((i + 1) as f64 * w, c as f64)],
                        COLORS[0].filled(),
                    )
                },
            ))?;
            root.present()?;
            Ok(())
        };
    draw().with_context(|| format!("cannot draw {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_labels_read_well() {
        assert_eq!(axis_label(0.0), "0");
        assert_eq!(axis_label(0.25), "0.25");
        assert_eq!(axis_label(-3.0), "-3");
        assert_eq!(axis_label(1.5e-6), "1.50e-6");
        assert_eq!(axis_label(1.8e6), "1.80e6");
    }

    #[test]
    fn plots_are_written_without_system_fonts() {
        let dir = std::env::temp_dir().join(format!("hysteron-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t: Vec<f64> = (0..500).map(|i| i as f64 * 1e-3).collect();
        let y: Vec<f64> = t.iter().map(|t| (10.0 * t).sin()).collect();
        let mut z = y.clone();
        z[100] = f64::NAN;
        let p = dir.join("lines.png");
        plot_lines_marked(&p, "y", "t (s)", "m", &t, &[("y", &y), ("z", &z)], &[0.2]).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
        for v in [10_000u64, 12_000, 11_000, 500_000] {
            h.record(v).unwrap();
        }
        let p = dir.join("hist.png");
        plot_histogram(&p, "latency", &h).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        plot_histogram(
            &dir.join("empty.png"),
            "latency",
            &Histogram::new(3).unwrap(),
        )
        .unwrap();
    }
}
