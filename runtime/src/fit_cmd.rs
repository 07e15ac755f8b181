//! `hysteron fit`: identify the HEM from measured loops (§2.2) with the `fit` crate.
//!
//! ```text
//! hysteron fit --data loops.csv [--data more.csv] --density lognormal_normal|galerkin|general \
//!     [--kernel boundary|relaxation_free|thermal] [--init PARAMS.toml] [--set key=value]... \
//!     [--smoothing 1e-6 --smoothing-order 1] [--validate other.csv] --out PARAMS.toml [--report DIR]
//! ```
//!
//! Each `--data` CSV has a header with `t,E,P` (s, V/m, C/m²), or `t,V,y` with
//! `--input-scale` (E = scale·V) and `--output-scale` (P = scale·y); each file is one
//! trajectory from the initial state with its own time axis. `--init` gives the actuator keys
//! the fit does not identify (kernel, quadrature, initial state, E_max, a Galerkin basis) and,
//! for lognormal × normal, the start; `--set` overrides any of its keys. Without `--init` the
//! base is Table 2.1's table with the boundary kernel and E_max the data's largest |E|.
//! The output is an actuator table that `hysteron model --params`, `[plant.actuator]` and
//! `[controller.inverse.model]` read as it is; the density has unit mass (see the `fit` crate).
//! A general density uses the relaxation-free grid (default 8 × 8 nodes, ranges 5Ē_c and twice
//! the switching width of the data unless the base sets them): its output jumps by up to a
//! cell's weight, so refine the grid with `--set quadrature.coercive_intervals=…`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plant::hem::DensityParams;
use plant::{ActuatorParams, KernelKind};

use crate::error::{CliError, Invalid};
use crate::invalid;

/// Arguments of `hysteron fit`.
#[derive(clap::Args, Debug, Clone)]
pub struct FitArgs {
    /// CSV with a header `t,E,P` (or `t,V,y` with the scales); repeat for several records.
    #[arg(long = "data", value_name = "FILE.csv", required = true)]
    pub data: Vec<PathBuf>,
    /// The density to identify.
    #[arg(long, value_name = "lognormal_normal|galerkin|general")]
    pub density: String,
    /// Kernel of the fitted model (default boundary, or the --init file's).
    #[arg(long, value_name = "boundary|relaxation_free|thermal")]
    pub kernel: Option<String>,
    /// Actuator TOML: the keys the fit keeps, and the start.
    #[arg(long, value_name = "PARAMS.toml")]
    pub init: Option<PathBuf>,
    /// Override a key of the base actuator table, e.g. --set initial_state=negative.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// E = input_scale·V for `t,V,y` data, V/m per V.
    #[arg(long, value_name = "V/m per unit")]
    pub input_scale: Option<f64>,
    /// P = output_scale·y for `t,V,y` data, C/m² per unit.
    #[arg(long, value_name = "C/m² per unit")]
    pub output_scale: Option<f64>,
    /// Lognormal × normal: hold a parameter at its --init value, by its key (repeatable), e.g.
    /// --fix density.coercive_shape; with the thermal kernel, fix the five density keys to fit
    /// only thermal.well_spread and thermal.relaxation_time.
    #[arg(long = "fix", value_name = "KEY")]
    pub fix: Vec<String>,
    /// General density: Tikhonov weight λ_rel (relative to ‖A‖²/‖L‖²; 0 for none).
    #[arg(long, default_value_t = 1e-6, value_name = "λ_rel")]
    pub smoothing: f64,
    /// General density: order of the smoothing differences (1 gradient, 2 curvature).
    #[arg(long, default_value_t = 1, value_name = "1|2")]
    pub smoothing_order: usize,
    /// Data the fit does not see: its prediction error goes into the report.
    #[arg(long, value_name = "FILE.csv")]
    pub validate: Vec<PathBuf>,
    /// The fitted actuator table.
    #[arg(long, value_name = "PARAMS.toml")]
    pub out: PathBuf,
    /// Folder for fit.md and the plots.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

/// Runs `hysteron fit`: exit 2 for bad data or arguments, 1 if the fit fails or a write does.
pub fn run(args: &FitArgs) -> Result<(), CliError> {
    let data: Vec<fit::Trajectory> = args
        .data
        .iter()
        .map(|p| read_trajectory(p, args.input_scale, args.output_scale))
        .collect::<Result<_>>()
        .invalid()?;
    let validation: Vec<fit::Trajectory> = args
        .validate
        .iter()
        .map(|p| read_trajectory(p, args.input_scale, args.output_scale))
        .collect::<Result<_>>()
        .invalid()?;
    let mut base = base_params(args, &data).invalid()?;
    let started = std::time::Instant::now();
    let bar = indicatif::ProgressBar::hidden();
    let show = |n: usize| {
        if started.elapsed().as_secs_f64() > 1.0 && bar.is_hidden() {
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} fit: {pos} model runs or NNLS solves, {elapsed}",
                )
                .expect("template"),
            );
        }
        bar.set_position(n as u64);
    };
    let outcome = match args.density.as_str() {
        "lognormal_normal" => {
            let init = match (&args.init, &base.density) {
                (
                    Some(_),
                    DensityParams::LognormalNormal {
                        coercive_mean,
                        coercive_shape,
                        interaction_variance,
                        ..
                    },
                ) => {
                    let (pr, eta) = fit::identified_pair(&base);
                    Some(vec![
                        pr,
                        eta,
                        *coercive_mean,
                        *coercive_shape,
                        *interaction_variance,
                    ])
                }
                _ => None,
            };
            let mut opts = fit::LognormalOptions::new(base.clone());
            opts.init = init;
            for key in &args.fix {
                let Some(name) = fit::lognormal::NAMES.iter().find(|n| **n == key.as_str()) else {
                    invalid!(
                        "--fix {key}: use one of {}",
                        fit::lognormal::NAMES.join(", ")
                    );
                };
                if args.init.is_none() {
                    invalid!("--fix {key} holds the --init value: give --init PARAMS.toml");
                }
                opts.fixed.push(name);
            }
            opts.progress = Some(&show);
            let f = fit::fit_lognormal_normal(&data, &opts).map_err(fit_error)?;
            Outcome::Lognormal(f)
        }
        "galerkin" => {
            // A basis from --init is kept as given; the default one is centred on the data's
            // coercive field and switching width, then searched.
            let search_basis = !matches!(base.density, DensityParams::Galerkin { .. });
            if search_basis {
                base.density = default_basis(&data).map_err(fit_error)?;
            }
            let f = fit::fit_galerkin(
                &data,
                &fit::GalerkinOptions {
                    base: base.clone(),
                    init_product: None,
                    search_basis,
                    progress: Some(&show),
                },
            )
            .map_err(fit_error)?;
            Outcome::Galerkin(f)
        }
        "general" => {
            if !(args.smoothing.is_finite() && args.smoothing >= 0.0) {
                invalid!("--smoothing {}: give λ_rel ≥ 0 (0: none)", args.smoothing);
            }
            if !matches!(args.smoothing_order, 1 | 2) {
                invalid!("--smoothing-order {}: use 1 or 2", args.smoothing_order);
            }
            if args.kernel.is_none() && base.kernel != KernelKind::RelaxationFree {
                base.kernel = KernelKind::RelaxationFree;
            }
            let g = fit::InitialGuess::from_data(&data).map_err(fit_error)?;
            let e_max = base.field_max;
            let q = &mut base.quadrature;
            q.coercive_max
                .get_or_insert((5.0 * g.coercive_field).min(e_max));
            q.interaction_max
                .get_or_insert((2.0 * g.transition_width).min(e_max));
            let f = fit::fit_general(
                &data,
                &fit::GeneralOptions {
                    base: base.clone(),
                    smoothing: args.smoothing,
                    order: args.smoothing_order,
                    decay: 0.0,
                    progress: Some(&show),
                },
            )
            .map_err(fit_error)?;
            Outcome::General(f)
        }
        other => invalid!("--density {other}: use lognormal_normal, galerkin or general"),
    };
    bar.finish_and_clear();
    let params = outcome.params();
    let val = if validation.is_empty() {
        None
    } else {
        Some(fit::prediction_error(params, &validation).map_err(fit_error)?)
    };
    let toml = params_toml(&outcome).context("cannot serialize the fitted table")?;
    std::fs::write(&args.out, &toml)
        .with_context(|| format!("cannot write --out {}", args.out.display()))?;
    let (rms, max, p_sat) = outcome.stats();
    println!(
        "fit: {} on {} samples in {:.2} s, rms {:.3} % max {:.3} % of P_sat = {p_sat:.4e} C/m²{}; wrote {}",
        args.density,
        data.iter().map(fit::Trajectory::len).sum::<usize>(),
        outcome.seconds(),
        100.0 * rms / p_sat,
        100.0 * max / p_sat,
        val.map(|v| format!(
            "; validation rms {:.3} % max {:.3} %",
            v.rms_percent(),
            v.max_percent()
        ))
        .unwrap_or_default(),
        args.out.display()
    );
    if let Some(dir) = &args.report {
        write_report(dir, args, &data, &outcome, val)?;
        println!("report: {}", dir.join("fit.md").display());
    }
    Ok(())
}

enum Outcome {
    Lognormal(fit::LognormalFit),
    Galerkin(fit::GalerkinFit),
    General(fit::GeneralFit),
}

impl Outcome {
    fn params(&self) -> &ActuatorParams {
        match self {
            Outcome::Lognormal(f) => &f.params,
            Outcome::Galerkin(f) => &f.params,
            Outcome::General(f) => &f.params,
        }
    }
    fn stats(&self) -> (f64, f64, f64) {
        match self {
            Outcome::Lognormal(f) => (f.rms, f.max, f.p_sat),
            Outcome::Galerkin(f) => (f.rms, f.max, f.p_sat),
            Outcome::General(f) => (f.rms, f.max, f.p_sat),
        }
    }
    fn seconds(&self) -> f64 {
        match self {
            Outcome::Lognormal(f) => f.seconds,
            Outcome::Galerkin(f) => f.seconds,
            Outcome::General(f) => f.seconds,
        }
    }
    fn model(&self) -> &[Vec<f64>] {
        match self {
            Outcome::Lognormal(f) => &f.model,
            Outcome::Galerkin(f) => &f.model,
            Outcome::General(f) => &f.model,
        }
    }
}

/// Bad data are invalid input (exit 2); an optimizer that fails is a failure (exit 1).
fn fit_error(e: fit::FitError) -> CliError {
    match e {
        fit::FitError::NotConverged { .. } | fit::FitError::Model(_) => {
            CliError::Failed(anyhow::Error::new(e))
        }
        other => CliError::Invalid(anyhow::Error::new(other)),
    }
}

/// The base actuator table: --init (top level or [plant.actuator]) or Table 2.1 with the
/// boundary kernel and E_max = the data's largest |E|; then --kernel and --set.
fn base_params(args: &FitArgs, data: &[fit::Trajectory]) -> Result<ActuatorParams> {
    let mut table: toml::Table = match &args.init {
        Some(path) => {
            let p = crate::model_cmd::read_params(path)?;
            toml::from_str::<toml::Table>(&toml::to_string(&p)?)?
        }
        None => {
            let mut p = ActuatorParams::table_2_1();
            p.kernel = KernelKind::Boundary;
            p.field_max = data
                .iter()
                .flat_map(|t| t.field.iter())
                .fold(0.0f64, |m, e| m.max(e.abs()));
            toml::from_str::<toml::Table>(&toml::to_string(&p)?)?
        }
    };
    if let Some(k) = &args.kernel {
        table.insert("kernel".into(), toml::Value::String(k.clone()));
    }
    for s in &args.sets {
        let Some((key, value)) = s.split_once('=') else {
            anyhow::bail!("--set {s}: write KEY=VALUE, e.g. --set initial_state=negative");
        };
        let value: toml::Value = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|t| t.get("v").cloned())
            .unwrap_or_else(|| toml::Value::String(value.trim().to_string()));
        let mut node = &mut table;
        let parts: Vec<&str> = key.trim().split('.').collect();
        for part in &parts[..parts.len() - 1] {
            node = node
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .with_context(|| format!("--set {key}: `{part}` is not a table"))?;
        }
        node.insert(parts[parts.len() - 1].to_string(), value);
    }
    let p: ActuatorParams = toml::Value::Table(table)
        .try_into()
        .context("the base actuator table (--init, --kernel, --set)")?;
    p.validate()
        .map_err(|e| anyhow::anyhow!("the base actuator table: {e}"))?;
    Ok(p)
}

/// A 3 × 3 Galerkin basis centred on the data's coercive field and switching width.
fn default_basis(data: &[fit::Trajectory]) -> Result<DensityParams, fit::FitError> {
    let g = fit::InitialGuess::from_data(data)?;
    let sigma = 0.5 * g.transition_width;
    Ok(DensityParams::Galerkin {
        coercive_mean: g.coercive_field,
        coercive_shape: 0.3,
        interaction_variance: sigma * sigma,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 3,
        interaction_basis: 3,
        coefficients: None,
    })
}

/// One row per estimate of the report's `| parameter | value | 95 % CI |` table.
fn estimate_rows(md: &mut String, estimates: &[fit::Estimate]) {
    for e in estimates {
        writeln!(
            md,
            "| `{}` | {:.6e} | [{:.6e}, {:.6e}] |",
            e.name, e.value, e.ci_low, e.ci_high
        )
        .expect("String");
    }
}

/// The fitted table as TOML, with a header stating what was identified.
fn params_toml(o: &Outcome) -> Result<String> {
    let mut s = String::new();
    s.push_str(
        "# Fitted by `hysteron fit` (§2.2). The density has unit mass: only P_R·M and M/η are\n\
         # identified (M the density mass), so remanence and reciprocal_slope are those of the\n\
         # unit-mass density. Usable as `hysteron model --params`, [plant.actuator] and\n\
         # [controller.inverse.model].\n",
    );
    let estimates = match o {
        Outcome::Lognormal(f) => &f.estimates[..],
        Outcome::Galerkin(f) => &f.estimates[..],
        Outcome::General(_) => &[],
    };
    if !estimates.is_empty() {
        s.push_str("# 95 % confidence intervals (from the Jacobian at the optimum):\n");
        for e in estimates {
            writeln!(
                s,
                "#   {} = {:e} in [{:e}, {:e}]",
                e.name, e.value, e.ci_low, e.ci_high
            )
            .expect("String");
        }
    }
    s.push_str(&toml::to_string(o.params())?);
    Ok(s)
}

/// Reads one trajectory; errors name the file, the line and the fix.
pub fn read_trajectory(
    path: &Path,
    input_scale: Option<f64>,
    output_scale: Option<f64>,
) -> Result<fit::Trajectory> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((_, header)) = rows.next() else {
        anyhow::bail!(
            "{} is empty: it needs a header `t,E,P` (or `t,V,y` with --input-scale and --output-scale)",
            path.display()
        );
    };
    let names: Vec<&str> = header
        .split(',')
        .map(|s| s.trim().trim_matches('"'))
        .collect();
    let find = |n: &str| names.iter().position(|&c| c == n);
    let (tc, ec, pc, es, ps) = match (find("t"), find("E"), find("P"), find("V"), find("y")) {
        (Some(t), Some(e), Some(p), _, _) => (t, e, p, 1.0, 1.0),
        (Some(t), _, _, Some(v), Some(y)) => match (input_scale, output_scale) {
            (Some(a), Some(b)) if a.is_finite() && b.is_finite() && a != 0.0 && b != 0.0 => {
                (t, v, y, a, b)
            }
            _ => anyhow::bail!(
                "{}: `t,V,y` data need --input-scale (V/m per unit of V) and --output-scale \
                 (C/m² per unit of y), both finite and nonzero",
                path.display()
            ),
        },
        _ => anyhow::bail!(
            "{}:1: the header `{}` needs columns `t,E,P` (s, V/m, C/m²) or `t,V,y`",
            path.display(),
            header.trim()
        ),
    };
    let mut t = fit::Trajectory::default();
    let mut last_line = 0;
    for (n, line) in rows {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize| -> Result<f64> {
            let s = cells.get(c).with_context(|| {
                format!(
                    "{}:{}: missing column `{}`; every row needs all header columns",
                    path.display(),
                    n + 1,
                    names[c]
                )
            })?;
            let v: f64 = s
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .with_context(|| {
                    format!(
                        "{}:{}: `{}` = \"{s}\" is not a finite number; fix or remove the row",
                        path.display(),
                        n + 1,
                        names[c]
                    )
                })?;
            Ok(v)
        };
        let time = get(tc)?;
        if let Some(&prev) = t.time.last() {
            if time <= prev {
                anyhow::bail!(
                    "{}:{}: t = {time} does not increase (previous row t = {prev}); sort the rows by time \
                     and drop duplicates, or split the file where a new record starts",
                    path.display(),
                    n + 1
                );
            }
        }
        t.time.push(time);
        t.field.push(es * get(ec)?);
        t.polarization.push(ps * get(pc)?);
        last_line = n + 1;
    }
    if t.len() < 100 {
        anyhow::bail!(
            "{}:{last_line}: {} data rows are too few for a fit; record at least 100 samples (a loop)",
            path.display(),
            t.len()
        );
    }
    Ok(t)
}

fn write_report(
    dir: &Path,
    args: &FitArgs,
    data: &[fit::Trajectory],
    o: &Outcome,
    val: Option<fit::ErrorStats>,
) -> Result<(), CliError> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut md = String::new();
    let (rms, max, p_sat) = o.stats();
    writeln!(md, "# HEM fit: {}\n", args.density).expect("String");
    writeln!(
        md,
        "Data: {}. Kernel `{}`, initial state `{}`. Unit-mass density: only P_R·M and M/η are \
         identified, the table gives P_R and η for M = 1.\n",
        args.data
            .iter()
            .map(|p| format!("`{}`", p.display()))
            .collect::<Vec<_>>()
            .join(", "),
        o.params().kernel.name(),
        o.params().initial_state.name()
    )
    .expect("String");
    writeln!(
        md,
        "| RMS error | max error | P_sat (data) | time |\n|---|---|---|---|\n| {:.4} % | {:.4} % | {p_sat:.4e} C/m² | {:.2} s |\n",
        100.0 * rms / p_sat,
        100.0 * max / p_sat,
        o.seconds()
    )
    .expect("String");
    match o {
        Outcome::Lognormal(f) => {
            writeln!(
                md,
                "Levenberg–Marquardt: {} model runs, {}.\n\n| parameter | value | 95 % CI |\n|---|---|---|",
                f.evaluations, f.termination
            )
            .expect("String");
            estimate_rows(&mut md, &f.estimates);
            md.push_str("\nPoorly separated pairs (|correlation| > 0.9):\n\n");
            let mut any = false;
            let n = f.estimates.len();
            for a in 0..n {
                for b in a + 1..n {
                    let c = f.correlation[(a, b)];
                    if c.abs() > 0.9 {
                        any = true;
                        writeln!(
                            md,
                            "- `{}` / `{}`: {c:+.3}",
                            f.estimates[a].name, f.estimates[b].name
                        )
                        .expect("String");
                    }
                }
            }
            if !any {
                md.push_str("- none\n");
            }
        }
        Outcome::General(_) => {}
        Outcome::Galerkin(f) => {
            writeln!(
                md,
                "Variable projection: {} NNLS solves, {}; P_R·η = {:.6e} V/m.\n\nΘ (Σ = 1, coercive index major): {:?}\n\n| parameter | value | 95 % CI |\n|---|---|---|",
                f.evaluations, f.termination, f.product, f.coefficients
            )
            .expect("String");
            estimate_rows(&mut md, &f.estimates);
            md.push_str(
                "\nIntervals from the Jacobian at the optimum over the positive coefficients (a \
                 coefficient at its bound 0 has none), conditional on the basis.\n",
            );
        }
    }
    if let Outcome::General(f) = o {
        writeln!(
            md,
            "Variable projection: {} NNLS solves, {}; P_R·η = {:.6e} V/m; {} × {} density values \
             (unit mass on the quadrature, interaction mirrored), smoothing λ_rel = {} of order {}.",
            f.evaluations,
            f.termination,
            f.product,
            f.nc,
            f.ni,
            args.smoothing,
            args.smoothing_order
        )
        .expect("String");
    }
    if let Some(v) = val {
        writeln!(
            md,
            "\nValidation ({}): rms {:.4} %, max {:.4} % of its P_sat {:.4e} C/m².",
            args.validate
                .iter()
                .map(|p| format!("`{}`", p.display()))
                .collect::<Vec<_>>()
                .join(", "),
            v.rms_percent(),
            v.max_percent(),
            v.p_sat
        )
        .expect("String");
    }
    md.push('\n');
    for (i, (t, m)) in data.iter().zip(o.model()).enumerate() {
        let resid: Vec<f64> = m.iter().zip(&t.polarization).map(|(a, b)| a - b).collect();
        let loops = format!("loop_{i}.png");
        let time = format!("time_{i}.png");
        let res = format!("residual_{i}.png");
        crate::report::plot_lines(
            &dir.join(&loops),
            &format!("P–E, record {i}"),
            "E (V/m)",
            "P (C/m²)",
            &t.field,
            &[("data", &t.polarization), ("model", m)],
        )?;
        crate::report::plot_lines(
            &dir.join(&time),
            &format!("P over time, record {i}"),
            "t (s)",
            "P (C/m²)",
            &t.time,
            &[("data", &t.polarization), ("model", m)],
        )?;
        crate::report::plot_lines(
            &dir.join(&res),
            &format!("residual (model − data), record {i}"),
            "t (s)",
            "C/m²",
            &t.time,
            &[("residual", &resid)],
        )?;
        writeln!(md, "![]({loops})\n![]({time})\n![]({res})\n").expect("String");
    }
    std::fs::write(dir.join("fit.md"), md)
        .with_context(|| format!("cannot write {}", dir.join("fit.md").display()))?;
    Ok(())
}
