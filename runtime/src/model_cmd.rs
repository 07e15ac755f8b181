//! `hysteron model`: evaluate or invert the homogenized energy model on a CSV file.
//!
//! ```text
//! hysteron model --params actuator.toml --input field.csv --out p.csv [--initial-state negative]
//! hysteron model --params actuator.toml --inverse target.csv --out e.csv --inverse-method exact
//! ```
//!
//! `--params` is TOML with the keys of a run config's `[plant.actuator]` table (a whole run
//! config with that table also works). The input CSV has a header; `--input` needs a column
//! `E` (V/m), `--inverse` a column `P` (C/m²); both take an optional `t` (s). Without `t` the
//! samples are `--dt` apart (default 1 ms) and written with t = k·dt; the relaxation-free
//! kernels ignore time, the thermal kernel steps (2.7) over each t_k − t_{k−1} (the first
//! sample over the first interval, or `--dt` for a single row). Output: `t,E,P` for
//! `--input`, `t,P_target,E,P,residual` for `--inverse`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{CliError, Invalid};
use crate::invalid;
use anyhow::{bail, Context, Result};
use plant::{ActuatorParams, Hem, InitialState, InverseMethod, ParamError};

/// Arguments of `hysteron model`.
#[derive(clap::Args, Debug, Clone)]
pub struct ModelArgs {
    /// TOML file with the keys of a run config's [plant.actuator] table.
    #[arg(long, value_name = "FILE")]
    pub params: PathBuf,
    /// CSV with a header and a column `E` (V/m), optional `t` (s): evaluate the model.
    #[arg(
        long,
        value_name = "FIELD.csv",
        conflicts_with = "inverse",
        required_unless_present = "inverse"
    )]
    pub input: Option<PathBuf>,
    /// CSV with a header and a column `P` (C/m²), optional `t` (s): invert the model.
    #[arg(long, value_name = "TARGET.csv")]
    pub inverse: Option<PathBuf>,
    /// Output CSV.
    #[arg(long, value_name = "OUT.csv")]
    pub out: PathBuf,
    /// Initial state, overriding the file's `initial_state`.
    #[arg(long, value_name = "negative|positive|demagnetized")]
    pub initial_state: Option<String>,
    /// Inverse method; default: exact for the relaxation-free kernels, newton for thermal.
    #[arg(long, value_name = "exact|step|newton")]
    pub inverse_method: Option<String>,
    /// Field step of the step method, V/m.
    #[arg(long, value_name = "V/m")]
    pub step: Option<f64>,
    /// Sample period when the CSV has no `t` column, s.
    #[arg(long, default_value_t = 1e-3, value_name = "s")]
    pub dt: f64,
}

/// Runs `hysteron model`. Every error is invalid input (exit 2) — the parameter file, the
/// CSV, an argument, or a value the model rejects at a data row — except writing `--out`.
pub fn run(args: &ModelArgs) -> Result<(), CliError> {
    let mut params = read_params(&args.params).invalid()?;
    if let Some(s) = &args.initial_state {
        params.initial_state = match s.parse::<InitialState>() {
            Ok(state) => state,
            Err(e) => invalid!("--initial-state: {}", e.fix),
        };
    }
    if !(args.dt.is_finite() && args.dt > 0.0) {
        invalid!("--dt = {} must be a finite time step > 0 s", args.dt);
    }
    let source = std::fs::read_to_string(&args.params).unwrap_or_default();
    let mut hem = Hem::new(&params).map_err(|e| param_error(&args.params, &source, &e))?;

    let (path, column) = match (&args.input, &args.inverse) {
        (Some(p), None) => (p, "E"),
        (None, Some(p)) => (p, "P"),
        _ => invalid!("give exactly one of --input FIELD.csv and --inverse TARGET.csv"),
    };
    let table = read_csv(path, column).invalid()?;
    let times = sample_times(&table, args.dt, path).invalid()?;
    if args.input.is_some() {
        evaluate(args, &mut hem, path, &table.values, &times)
    } else {
        invert(args, &params, &mut hem, path, &table.values, &times)
    }
}

/// `--input`: P of every field E, written as `t,E,P`.
fn evaluate(
    args: &ModelArgs,
    hem: &mut Hem,
    path: &Path,
    fields: &[f64],
    times: &[(f64, f64)],
) -> Result<(), CliError> {
    if args.inverse_method.is_some() || args.step.is_some() {
        invalid!("--inverse-method and --step only apply with --inverse");
    }
    let mut out = String::with_capacity(64 * fields.len());
    out.push_str("t,E,P\n");
    for (k, (&e, &(t, dt))) in fields.iter().zip(times).enumerate() {
        let p = hem
            .forward(e, dt)
            .with_context(|| format!("{}: data row {}", path.display(), k + 1))
            .invalid()?;
        writeln!(out, "{t},{e},{p}").expect("write to String");
    }
    write_out(&args.out, &out)?;
    println!("wrote {} rows to {}", fields.len(), args.out.display());
    Ok(())
}

/// `--inverse`: the field E that reaches every target P, written as `t,P_target,E,P,residual`.
fn invert(
    args: &ModelArgs,
    params: &ActuatorParams,
    hem: &mut Hem,
    path: &Path,
    targets: &[f64],
    times: &[(f64, f64)],
) -> Result<(), CliError> {
    let method = match &args.inverse_method {
        Some(name) => match InverseMethod::parse(name, args.step) {
            Ok(m) => m,
            Err(e) => invalid!("--inverse-method: {}", e.fix),
        },
        None => {
            if args.step.is_some() {
                invalid!("--step needs --inverse-method step");
            }
            InverseMethod::default_for(params.kernel)
        }
    };
    if let Err(e) = params.check_method(method) {
        invalid!("--inverse-method {}: {}", method.name(), e.fix);
    }
    let mut out = String::with_capacity(64 * targets.len());
    out.push_str("t,P_target,E,P,residual\n");
    let (mut worst, mut saturated) = (0.0f64, 0usize);
    for (k, (&target, &(t, dt))) in targets.iter().zip(times).enumerate() {
        let inv = hem
            .inverse(target, dt, method)
            .with_context(|| format!("{}: data row {}", path.display(), k + 1))
            .invalid()?;
        if inv.saturated {
            saturated += 1;
        } else {
            worst = worst.max(inv.residual.abs());
        }
        writeln!(
            out,
            "{t},{target},{},{},{}",
            inv.field, inv.polarization, inv.residual
        )
        .expect("write to String");
    }
    write_out(&args.out, &out)?;
    println!(
        "wrote {} rows to {} ({} method; max |residual| {worst:.3e} C/m² off saturation; {saturated} targets beyond ±E_max)",
        targets.len(),
        args.out.display(),
        method.name()
    );
    Ok(())
}

/// Reads the actuator table: the file's top level, or its `[plant.actuator]` table.
pub fn read_params(path: &Path) -> Result<ActuatorParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read --params {}", path.display()))?;
    let value: toml::Table =
        toml::from_str(&text).with_context(|| format!("{} is not valid TOML", path.display()))?;
    let nested = value
        .get("plant")
        .and_then(|p| p.as_table())
        .and_then(|p| p.get("actuator"))
        .cloned();
    let params: ActuatorParams = match nested {
        Some(actuator) => actuator
            .try_into()
            .with_context(|| format!("{}: [plant.actuator]", path.display()))?,
        None => toml::from_str(&text)
            .with_context(|| format!("{}: actuator parameters", path.display()))?,
    };
    Ok(params)
}

/// A ParamError as invalid input, with the file and, when the key can be found, its line.
fn param_error(path: &Path, source: &str, e: &ParamError) -> CliError {
    let leaf = e.key.rsplit('.').next().unwrap_or(&e.key);
    let leaf = leaf.split('[').next().unwrap_or(leaf);
    let line = source.lines().position(|l| {
        let l = l.trim_start();
        l.strip_prefix(leaf)
            .is_some_and(|rest| rest.trim_start().starts_with('='))
    });
    match line {
        Some(n) => CliError::invalid(format!("{}:{}: {e}", path.display(), n + 1)),
        None => CliError::invalid(format!("{}: {e}", path.display())),
    }
}

/// The column of interest and the optional `t` column of a CSV file.
struct Table {
    values: Vec<f64>,
    times: Option<Vec<f64>>,
    /// 1-based file line of each data row, for messages.
    lines: Vec<usize>,
}

fn read_csv(path: &Path, column: &str) -> Result<Table> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((_, header)) = rows.next() else {
        bail!(
            "{} is empty: it needs a header with a column `{column}`",
            path.display()
        );
    };
    let names: Vec<&str> = header
        .split(',')
        .map(|s| s.trim().trim_matches('"'))
        .collect();
    let Some(col) = names.iter().position(|&n| n == column) else {
        bail!(
            "{}: the header `{}` has no column `{column}` ({})",
            path.display(),
            header.trim(),
            if column == "E" {
                "the applied field, V/m"
            } else {
                "the target polarization, C/m²"
            }
        );
    };
    let tcol = names.iter().position(|&n| n == "t");
    let mut table = Table {
        values: Vec::new(),
        times: tcol.map(|_| Vec::new()),
        lines: Vec::new(),
    };
    for (n, line) in rows {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize, what: &str| -> Result<f64> {
            let s = cells.get(c).with_context(|| {
                format!("{}:{}: missing column `{what}`", path.display(), n + 1)
            })?;
            let v: f64 = s.parse().with_context(|| {
                format!(
                    "{}:{}: `{what}` = \"{s}\" is not a number",
                    path.display(),
                    n + 1
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{}:{}: `{what}` = {v} must be finite",
                    path.display(),
                    n + 1
                );
            }
            Ok(v)
        };
        table.values.push(get(col, column)?);
        if let (Some(tc), Some(times)) = (tcol, table.times.as_mut()) {
            times.push(get(tc, "t")?);
        }
        table.lines.push(n + 1);
    }
    if table.values.is_empty() {
        bail!("{} has a header but no data rows", path.display());
    }
    Ok(table)
}

/// (t_k, dt_k) per row.
fn sample_times(table: &Table, dt: f64, path: &Path) -> Result<Vec<(f64, f64)>> {
    let n = table.values.len();
    let Some(t) = &table.times else {
        return Ok((0..n).map(|k| (k as f64 * dt, dt)).collect());
    };
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let step = if k == 0 {
            if n > 1 {
                t[1] - t[0]
            } else {
                dt
            }
        } else {
            t[k] - t[k - 1]
        };
        if step.is_nan() || step <= 0.0 {
            bail!(
                "{}:{}: t must increase from row to row (t = {} after {})",
                path.display(),
                table.lines[k.max(1)],
                t[k.max(1)],
                t[k.max(1) - 1]
            );
        }
        out.push((t[k], step));
    }
    Ok(out)
}

fn write_out(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write --out {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("hysteron-model-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const PARAMS: &str = r#"
kernel = "boundary"
remanence = 0.045
reciprocal_slope = 4.0e8
initial_state = "negative"
[density]
kind = "lognormal_normal"
coercive_mean = 1.05e5
coercive_shape = 0.3018
interaction_variance = 2.1924e11
[quadrature]
coercive_intervals = 16
"#;

    fn args(d: &Path) -> ModelArgs {
        ModelArgs {
            params: d.join("a.toml"),
            input: None,
            inverse: None,
            out: d.join("out.csv"),
            initial_state: None,
            inverse_method: None,
            step: None,
            dt: 1e-3,
        }
    }

    fn column(text: &str, name: &str) -> Vec<f64> {
        let mut lines = text.lines();
        let h: Vec<&str> = lines.next().unwrap().split(',').collect();
        let c = h.iter().position(|&n| n == name).unwrap();
        lines
            .map(|l| l.split(',').nth(c).unwrap().parse().unwrap())
            .collect()
    }

    #[test]
    fn forward_then_inverse_round_trips() {
        let d = dir().join("rt");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("a.toml"), PARAMS).unwrap();
        let mut csv = String::from("t,E\n");
        for k in 0..200 {
            let t = k as f64 * 1e-3;
            writeln!(csv, "{t},{}", 1.5e6 * (t * 20.0).sin()).unwrap();
        }
        std::fs::write(d.join("e.csv"), &csv).unwrap();
        let mut a = args(&d);
        a.input = Some(d.join("e.csv"));
        run(&a).unwrap();
        let fwd = std::fs::read_to_string(&a.out).unwrap();
        assert!(fwd.starts_with("t,E,P\n"));
        let p = column(&fwd, "P");
        let e = column(&fwd, "E");
        // invert the polarization back from the same initial state
        let mut csv = String::from("P\n");
        for v in &p {
            writeln!(csv, "{v}").unwrap();
        }
        std::fs::write(d.join("p.csv"), &csv).unwrap();
        let mut b = args(&d);
        b.inverse = Some(d.join("p.csv"));
        b.out = d.join("inv.csv");
        run(&b).unwrap();
        let inv = std::fs::read_to_string(&b.out).unwrap();
        assert!(inv.starts_with("t,P_target,E,P,residual\n"));
        let e2 = column(&inv, "E");
        let res = column(&inv, "residual");
        for k in 0..p.len() {
            assert!(res[k].abs() < 1e-12, "row {k}: {}", res[k]);
            assert!(
                (e2[k] - e[k]).abs() < 1e-3,
                "row {k}: {} vs {}",
                e2[k],
                e[k]
            );
        }
    }

    #[test]
    fn bad_inputs_are_reported_with_their_place() {
        let d = dir().join("bad");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("a.toml"),
            PARAMS.replace("reciprocal_slope = 4.0e8", "reciprocal_slope = -4.0e8"),
        )
        .unwrap();
        std::fs::write(d.join("e.csv"), "t,E\n0,1\n").unwrap();
        let mut a = args(&d);
        a.input = Some(d.join("e.csv"));
        let msg = run(&a).unwrap_err().to_string();
        assert!(
            msg.contains("a.toml:4") && msg.contains("reciprocal_slope"),
            "{msg}"
        );

        std::fs::write(d.join("a.toml"), PARAMS).unwrap();
        std::fs::write(d.join("e.csv"), "t,E\n0,1\n0.001,abc\n").unwrap();
        let msg = format!("{:#}", run(&a).unwrap_err());
        assert!(msg.contains("e.csv:3") && msg.contains("abc"), "{msg}");
        std::fs::write(d.join("e.csv"), "t,field\n0,1\n").unwrap();
        let msg = run(&a).unwrap_err().to_string();
        assert!(msg.contains("no column `E`"), "{msg}");
        std::fs::write(d.join("e.csv"), "t,E\n0,1\n0,2\n").unwrap();
        let msg = run(&a).unwrap_err().to_string();
        assert!(msg.contains("t must increase"), "{msg}");
        std::fs::write(d.join("e.csv"), "t,E\n0,1\n").unwrap();
        a.initial_state = Some("sideways".into());
        assert!(run(&a).unwrap_err().to_string().contains("--initial-state"));
    }

    #[test]
    fn nested_run_config_and_thermal_kernel() {
        let d = dir().join("nested");
        std::fs::create_dir_all(&d).unwrap();
        let nested = format!(
            "[plant]\nmodel = \"second_order\"\n[plant.actuator]\n{}\n[plant.actuator.thermal]\nwell_spread = 2e-5\nrelaxation_time = 1e-6\n",
            PARAMS
                .replace("kernel = \"boundary\"", "kernel = \"thermal\"")
                .replace("[density]", "[plant.actuator.density]")
                .replace("[quadrature]", "[plant.actuator.quadrature]")
        );
        std::fs::write(d.join("a.toml"), nested).unwrap();
        std::fs::write(d.join("p.csv"), "P\n0.01\n0.02\n-0.01\n").unwrap();
        let mut a = args(&d);
        a.inverse = Some(d.join("p.csv"));
        run(&a).unwrap();
        let res = column(&std::fs::read_to_string(&a.out).unwrap(), "residual");
        assert!(res.iter().all(|r| r.abs() < 1e-9), "{res:?}");
        a.inverse_method = Some("exact".into());
        assert!(run(&a).unwrap_err().to_string().contains("newton"));
    }
}
