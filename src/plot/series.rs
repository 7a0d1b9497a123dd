//! The γ(t) figure of a study: one curve per case, legend by the swept
//! values, one panel per value of the panel axis (`bore_moment` when swept).

use std::path::Path;

use anyhow::{bail, Context};
use serde_json::Value;

use super::{Curve, Figure, Panel};
use crate::gun::field::FieldValue;
use crate::output::parquet::{axis_column, f64_column, ids_and_status, read, u64_column};
use crate::study::plan::recorded_axes;

/// How to build the figure.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Color (and label) the curves by this axis only.
    pub color: Option<String>,
    /// Split panels by this axis (default: `bore_moment` when it is an axis).
    pub panel: Option<String>,
    /// Title (default: the study's title).
    pub title: Option<String>,
}

/// A short, exact label for a value: scientific for very large or small;
/// with an explicit `+` on axes that take both signs.
pub fn fmt_value(v: &FieldValue, signed: bool) -> String {
    match v {
        FieldValue::Num(x) if signed && *x > 0.0 => format!("+{v}"),
        FieldValue::Num(_) => v.to_string(),
        FieldValue::Str(s) => s.clone(),
    }
}

/// Builds the figure from a results directory (`DIR/<study name>/`).
pub fn figure(dir: &Path, opts: &Options) -> anyhow::Result<Figure> {
    let study_path = dir.join("study.json");
    let study: Value = serde_json::from_str(
        &std::fs::read_to_string(&study_path).with_context(|| format!("cannot read `{}`", study_path.display()))?,
    )
    .with_context(|| format!("`{}` is not JSON", study_path.display()))?;
    let series_path = dir.join("series.parquet");
    if !series_path.exists() {
        return Err(crate::error::InputError(format!(
            "`{}` has no series.parquet: add \"series\": {{\"dt\": 1e-4}} to the study and run it again \
             (or draw a map of its cases: plot --map e,d)",
            dir.display()
        ))
        .into());
    }
    let cases = read(&dir.join("cases.parquet"))?;
    let series = read(&series_path)?;
    let axes = recorded_axes(&study);
    for a in opts.color.iter().chain(opts.panel.iter()) {
        if !axes.contains(a) {
            return Err(crate::error::InputError(format!(
                "`{a}` is not an axis of this study; its axes are {}",
                axes.join(", ")
            ))
            .into());
        }
    }
    let panel_axis = opts.panel.clone().or_else(|| axes.iter().find(|a| *a == "bore_moment").cloned());
    let label_axes: Vec<String> = match &opts.color {
        Some(c) => vec![c.clone()],
        None => axes.iter().filter(|a| Some(*a) != panel_axis.as_ref()).cloned().collect(),
    };

    let (ids, ok) = ids_and_status(&cases)?;
    let mut axis_values = Vec::new();
    for a in &axes {
        axis_values.push((a.clone(), axis_column(&cases, a)?));
    }
    let get = |name: &str, row: usize| axis_values.iter().find(|(a, _)| a == name).map(|(_, v)| v[row].clone());
    let signed = |name: &str| {
        axis_values.iter().any(|(a, v)| a == name && v.iter().any(|x| matches!(x, FieldValue::Num(x) if *x < 0.0)))
    };

    // Series rows are grouped by case in case order.
    let s_id = u64_column(&series, "case_id")?;
    let s_t = f64_column(&series, "t")?;
    let s_g = f64_column(&series, "gamma")?;

    let mut panels: Vec<(Option<FieldValue>, Panel)> = Vec::new();
    let mut color_keys: Vec<String> = Vec::new();
    let mut start = 0;
    for (row, &id) in ids.iter().enumerate() {
        let mut end = start;
        while end < s_id.len() && s_id[end] == id {
            end += 1;
        }
        let points: Vec<(f64, f64)> =
            (start..end).map(|i| (s_t[i].unwrap_or(f64::NAN), s_g[i].unwrap_or(f64::NAN) * 1e3)).collect();
        start = end;
        if !ok[row] || points.is_empty() {
            continue;
        }
        let label = label_axes
            .iter()
            .map(|a| format!("{a} = {}", get(a, row).map(|v| fmt_value(&v, signed(a))).unwrap_or_default()))
            .collect::<Vec<_>>()
            .join(", ");
        let label = if label.is_empty() { format!("case {id}") } else { label };
        let color = match color_keys.iter().position(|k| *k == label) {
            Some(i) => i,
            None => {
                color_keys.push(label.clone());
                color_keys.len() - 1
            }
        };
        let pkey = panel_axis.as_ref().and_then(|a| get(a, row));
        let idx = match panels.iter().position(|(k, _)| *k == pkey) {
            Some(i) => i,
            None => {
                let title = match (&panel_axis, &pkey) {
                    (Some(a), Some(v)) => format!("{a} = {}", fmt_value(v, signed(a))),
                    _ => String::new(),
                };
                panels.push((pkey.clone(), Panel { title, curves: Vec::new() }));
                panels.len() - 1
            }
        };
        // One legend entry per label and panel when coloring by one axis.
        let dup = opts.color.is_some() && panels[idx].1.curves.iter().any(|c| c.label == label);
        panels[idx].1.curves.push(Curve { label: if dup { String::new() } else { label }, color, points });
    }
    if panels.is_empty() {
        bail!("`{}` holds no successful case with a series to plot", dir.display());
    }
    let title = opts
        .title
        .clone()
        .or_else(|| study["title"].as_str().map(String::from))
        .or_else(|| study["name"].as_str().map(String::from))
        .unwrap_or_default();
    Ok(Figure {
        title,
        x_label: "t (s)".into(),
        y_label: "γ (mrad)".into(),
        panels: panels.into_iter().map(|(_, p)| p).collect(),
    })
}
