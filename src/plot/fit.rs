//! The figures of a fit, drawn from its folder alone (`fit.json`,
//! `residuals.parquet`): per time series the data and the fitted model
//! against t with the normalised residuals beneath, the scalar targets as a
//! small table (`fit.svg`, `fit.png`), and with profiles the Δχ² of every
//! parameter with its threshold and interval (`profiles.svg`, `profiles.png`).

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::render::{legend, line_label, output, register_font, titled, FAMILY, PALETTE};
use super::ticks::Axis;
use crate::output::parquet::{f64_column, read};

/// One time series of a fit, in display units.
struct SeriesPanel {
    title: String,
    unit: String,
    /// (t, observed, model, normalised residual).
    points: Vec<(f64, f64, f64, f64)>,
}

/// A quantity's display factor and unit: angles in mrad.
fn display(quantity: &str, unit: &str) -> (f64, String) {
    match quantity {
        "gamma" => (1e3, "mrad".into()),
        "gamma_dot" => (1e3, "mrad/s".into()),
        _ => (1.0, unit.to_string()),
    }
}

fn read_fit(dir: &Path) -> anyhow::Result<Value> {
    let path = dir.join("fit.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read `{}`", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("`{}` is not JSON", path.display()))
}

/// Draws `fit.svg` and `fit.png` (and `profiles.svg` when `profiles`) in
/// the fit's folder `dir`.
pub fn write_figures(dir: &Path, profiles: bool) -> anyhow::Result<()> {
    register_font();
    let fit = read_fit(dir)?;
    let table = read(&dir.join("residuals.parquet"))?;
    let names: Vec<String> = table
        .column("dataset")
        .context("residuals.parquet has no column `dataset`")?
        .as_materialized_series()
        .str()?
        .iter()
        .map(|s| s.unwrap_or("").to_string())
        .collect();
    let t = f64_column(&table, "t")?;
    let obs = f64_column(&table, "observed")?;
    let model = f64_column(&table, "model")?;
    let norm = f64_column(&table, "normalised")?;
    let mut series: Vec<SeriesPanel> = Vec::new();
    let mut scalars: Vec<String> = Vec::new();
    for d in fit["datasets"].as_array().into_iter().flatten() {
        let name = d["dataset"].as_str().unwrap_or("");
        let quantity = d["quantity"].as_str().unwrap_or("");
        let unit = d["unit"].as_str().unwrap_or("");
        if d.get("model").is_some() {
            let (f, u) = crate::results::display(quantity);
            let u = if u.is_empty() { unit } else { u };
            let g = |k: &str| d[k].as_f64().unwrap_or(f64::NAN) * f;
            scalars.push(format!(
                "{name} ({quantity}): model {:.6} {u}, measured {:.6} ± {:.3} {u}, {:+.2} σ",
                g("model"),
                g("observed"),
                g("sigma"),
                (g("model") - g("observed")) / g("sigma")
            ));
            continue;
        }
        let (f, u) = display(quantity, unit);
        let points = (0..names.len())
            .filter(|&i| names[i] == name)
            .filter_map(|i| Some((t[i]?, obs[i]? * f, model[i]? * f, norm[i]?)))
            .collect();
        series.push(SeriesPanel { title: format!("{name}: {quantity}"), unit: u, points });
    }
    let title = fit["title"].as_str().or(fit["name"].as_str()).unwrap_or("fit").to_string();
    let title = format!("{title}: data and fitted model");
    let cols = series.len().max(1) as u32;
    let dims = (560 * cols + 40, 620 + 22 * scalars.len() as u32);
    for ext in ["svg", "png"] {
        let path = dir.join(format!("fit.{ext}"));
        output(&path, dims, |r| draw_fit(r, &title, &series, &scalars), |r| draw_fit(r, &title, &series, &scalars))?;
    }
    if profiles {
        draw_profiles(dir, &fit)?;
    }
    Ok(())
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = 0.06 * (hi - lo).max(1e-12 * hi.abs().max(1e-300));
    (lo - pad, hi + pad)
}

fn draw_fit<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[SeriesPanel],
    scalars: &[String],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    let body = titled(root, title, 20).map_err(err)?;
    let (plots, table) = body.split_vertically(576);
    let columns = plots.split_evenly((1, series.len().max(1)));
    for (s, area) in series.iter().zip(columns.iter()) {
        let (top, bottom) = area.split_vertically(380);
        let (t0, t1) = bounds(s.points.iter().map(|p| p.0));
        let (y0, y1) = bounds(s.points.iter().flat_map(|p| [p.1, p.2]));
        let mut c = ChartBuilder::on(&top)
            .caption(&s.title, (FAMILY, 16))
            .margin(10)
            .x_label_area_size(28)
            .y_label_area_size(64)
            .build_cartesian_2d(t0..t1, y0..y1)
            .map_err(err)?;
        let (tt, ty) = (Axis::new(t0, t1), Axis::new(y0, y1));
        c.configure_mesh()
            .x_label_formatter(&|v| tt.fmt(*v))
            .y_label_formatter(&|v| ty.fmt(*v))
            .y_desc(ty.label(&format!("{} ({})", s.title.split(": ").nth(1).unwrap_or(""), s.unit)))
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 13))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(err)?;
        let data = c
            .draw_series(s.points.iter().map(|p| Circle::new((p.0, p.1), 1, PALETTE[7].mix(0.6).filled())))
            .map_err(err)?;
        data.label("measured").legend(|(x, y)| Circle::new((x + 10, y), 3, PALETTE[7].filled()));
        let fitted = c
            .draw_series(LineSeries::new(s.points.iter().map(|p| (p.0, p.2)), PALETTE[0].stroke_width(2)))
            .map_err(err)?;
        line_label(fitted, "fitted model", PALETTE[0]);
        // The legend where the curve is not: it ends high, so below it.
        let ends_high = s.points.last().is_some_and(|p| p.2 > y0 + 0.6 * (y1 - y0));
        let at = if ends_high { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight };
        legend(&mut c, at, 12).map_err(err)?;

        let (r0, r1) = bounds(s.points.iter().map(|p| p.3).chain([-3.0, 3.0]));
        let mut r = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(t0..t1, r0..r1)
            .map_err(err)?;
        let tr = Axis::new(r0, r1);
        r.configure_mesh()
            .x_label_formatter(&|v| tt.fmt(*v))
            .y_label_formatter(&|v| tr.fmt(*v))
            .x_desc(tt.label("t (s)"))
            .y_desc(tr.label("residual / σ"))
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 13))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(err)?;
        for level in [-2.0, 0.0, 2.0] {
            r.draw_series(LineSeries::new([(t0, level), (t1, level)], BLACK.mix(if level == 0.0 { 0.5 } else { 0.2 })))
                .map_err(err)?;
        }
        r.draw_series(s.points.iter().map(|p| Circle::new((p.0, p.3), 1, PALETTE[3].mix(0.7).filled())))
            .map_err(err)?;
    }
    for (i, line) in scalars.iter().enumerate() {
        table
            .draw(&Text::new(line.clone(), (24, 8 + 22 * i as i32), (FAMILY, 14).into_font().color(&BLACK)))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// `profiles.svg`: Δχ² against each parameter, the others re-fitted.
fn draw_profiles(dir: &Path, fit: &Value) -> anyhow::Result<()> {
    let profiles: Vec<&Value> = fit["profiles"].as_array().map(|a| a.iter().collect()).unwrap_or_default();
    if profiles.is_empty() {
        return Ok(());
    }
    let chi2 = fit["chi2"].as_f64().unwrap_or(0.0);
    let estimates: Vec<(String, f64, String)> = fit["params"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| {
            (
                p["param"].as_str().unwrap_or("").to_string(),
                p["estimate"].as_f64().unwrap_or(f64::NAN),
                p["unit"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    let cols = profiles.len().min(3);
    let rows = profiles.len().div_ceil(cols);
    let dims = (480 * cols as u32 + 20, 360 * rows as u32 + 44);
    let title = format!("{}: profile likelihood", fit["title"].as_str().or(fit["name"].as_str()).unwrap_or("fit"));
    for ext in ["svg", "png"] {
        output(
            &dir.join(format!("profiles.{ext}")),
            dims,
            |r| draw_profile_sheet(r, &title, &profiles, chi2, &estimates, rows, cols),
            |r| draw_profile_sheet(r, &title, &profiles, chi2, &estimates, rows, cols),
        )?;
    }
    Ok(())
}

fn draw_profile_sheet<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    profiles: &[&Value],
    chi2: f64,
    estimates: &[(String, f64, String)],
    rows: usize,
    cols: usize,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    let body = titled(root, title, 20).map_err(err)?;
    let areas = body.split_evenly((rows, cols));
    for (p, area) in profiles.iter().zip(areas.iter()) {
        let name = p["param"].as_str().unwrap_or("");
        let threshold = p["threshold"].as_f64().unwrap_or(f64::NAN);
        let pts: Vec<(f64, f64)> = p["points"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|q| Some((q[0].as_f64()?, q[1].as_f64()? - chi2)))
            .collect();
        let (x0, x1) = bounds(pts.iter().map(|q| q.0));
        let (_, y1) = bounds(pts.iter().map(|q| q.1).chain([0.0, 1.5 * threshold]));
        let unit = estimates.iter().find(|(n, _, _)| n == name).map_or("", |(_, _, u)| u.as_str());
        let mut c = ChartBuilder::on(area)
            .caption(name, (FAMILY, 15))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, 0.0..y1)
            .map_err(err)?;
        let (tx, ty) = (Axis::new(x0, x1), Axis::new(0.0, y1));
        let x_label = if unit.is_empty() { name.to_string() } else { format!("{name} ({unit})") };
        c.configure_mesh()
            .x_label_formatter(&|v| tx.fmt(*v))
            .y_label_formatter(&|v| ty.fmt(*v))
            .x_desc(tx.label(&x_label))
            .y_desc(ty.label("Δχ²"))
            .x_labels(5)
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 13))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(err)?;
        let line = c.draw_series(LineSeries::new(pts.iter().copied(), PALETTE[0].stroke_width(2))).map_err(err)?;
        line_label(line, "profile", PALETTE[0]);
        c.draw_series(pts.iter().map(|&q| Circle::new(q, 2, PALETTE[0].filled()))).map_err(err)?;
        let th = c
            .draw_series(LineSeries::new([(x0, threshold), (x1, threshold)], PALETTE[3].stroke_width(1)))
            .map_err(err)?;
        line_label(th, "95 % threshold", PALETTE[3]);
        for end in [p["ci_lo"].as_f64(), p["ci_hi"].as_f64()].into_iter().flatten() {
            c.draw_series(LineSeries::new([(end, 0.0), (end, threshold)], PALETTE[3].mix(0.6))).map_err(err)?;
        }
        if let Some((_, e, _)) = estimates.iter().find(|(n, _, _)| n == name) {
            c.draw_series(LineSeries::new([(*e, 0.0), (*e, y1)], BLACK.mix(0.3))).map_err(err)?;
        }
        legend(&mut c, SeriesLabelPosition::UpperMiddle, 12).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
