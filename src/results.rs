//! What the table-level commands (`sensitivity`, `stats`) need from a
//! study's results folder besides the cases table: the resolved study
//! (`study.json`), its structural axes as columns, and the metric checks.

use std::path::Path;

use anyhow::Context;
use serde_json::Value;

use crate::error::InputError;
use crate::reductions::Reductions;

/// The resolved study of a results folder.
pub fn study_json(dir: &Path) -> anyhow::Result<Value> {
    let path = dir.join("study.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| InputError(format!("cannot read `{}` ({e}): give a study's results folder", path.display())))?;
    serde_json::from_str(&text).with_context(|| format!("`{}` is not JSON", path.display()))
}

/// A study's title, or its name.
pub fn study_title(study: &Value) -> String {
    study["title"].as_str().or(study["name"].as_str()).unwrap_or("study").to_string()
}

/// The columns that name a study's structural axes, in expansion order:
/// each grid or zip field, and `<field>_sign` for each sign axis. Sampled
/// fields are not among them.
pub fn axis_columns(study: &Value, kinds: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    for a in study["axes"].as_array().into_iter().flatten() {
        let kind = a["kind"].as_str().unwrap_or("");
        if !kinds.contains(&kind) {
            continue;
        }
        for f in a["fields"].as_array().into_iter().flatten().filter_map(Value::as_str) {
            out.push(if kind == "sign" { format!("{f}_sign") } else { f.to_string() });
        }
    }
    out
}

/// Checks `--per` axes against the study's structural axes.
pub fn check_per(per: &[String], axes: &[String]) -> anyhow::Result<()> {
    for a in per {
        if !axes.contains(a) {
            return Err(InputError(format!(
                "--per: `{a}` is not a grid, zip or sign axis of this study; its axes are {}",
                if axes.is_empty() { "none".to_string() } else { axes.join(", ") }
            ))
            .into());
        }
    }
    Ok(())
}

/// Checks a metric name: any reduction column.
pub fn check_metric(m: &str) -> anyhow::Result<()> {
    if Reductions::COLUMNS.contains(&m) {
        Ok(())
    } else {
        Err(InputError(format!(
            "--metric: `{m}` is not a result column; use one of {}",
            Reductions::COLUMNS.join(", ")
        ))
        .into())
    }
}

/// Display factor and unit of a metric: angles in mrad.
pub fn display(metric: &str) -> (f64, &'static str) {
    match metric {
        "gamma_dot_exit" | "engagement_speed_max" => (1e3, "mrad/s"),
        "gamma_max" | "gamma_min" | "gamma_exit" | "gamma_first" | "abs_max" | "peak_to_peak" | "jump"
        | "jump_rate" => (1e3, "mrad"),
        "p_max" | "p_exit" => (1e-6, "MPa"),
        "frequency_hz" | "f_n0_hz" | "f_d0_hz" => (1.0, "Hz"),
        "muzzle_velocity" => (1.0, "m/s"),
        "recoil_length" => (1.0, "m"),
        "c" => (1.0, "N·m·s/rad"),
        m if m.starts_with("t_") => (1.0, "s"),
        _ => (1.0, ""),
    }
}

/// Comma-separated list, blanks dropped.
pub fn split(s: &str) -> Vec<String> {
    s.split(',').map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect()
}

/// Significant digits a number keeps in a label ([`number`]).
const DIGITS: i32 = 10;

/// `x` for a label (a limit, a note, a figure's tick through
/// `plot::ticks`): rounded to ten
/// significant digits and printed shortest, so 0.65 reads 0.65; scientific
/// below 1e-3 and from 1e5.
pub fn number(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    if !x.is_finite() {
        return format!("{x}");
    }
    let e = x.abs().log10().floor() as i32;
    let q = 10f64.powi(e - DIGITS + 1);
    let r = (x / q).round() * q;
    let shortest: f64 = format!("{r:.*e}", (DIGITS - 1) as usize).parse().unwrap_or(r);
    if (1e-3..1e5).contains(&shortest.abs()) {
        format!("{shortest}")
    } else {
        format!("{shortest:e}")
    }
}
