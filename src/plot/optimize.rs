//! The figure of an optimisation, drawn from its folder alone
//! (`optimum.json`, `history.parquet`, `landscape.parquet`): the best
//! feasible objective against the evaluations of every start, and with two
//! variables the objective over their box with the constraints' boundaries,
//! each start's path and the optimum (`optimize.svg`, `optimize.png`).

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;

use super::map::contour;
use super::render::{bands, legend, line_label, output, register_font, titled, FAMILY, PALETTE};
use super::ticks::{number, Axis};
use crate::output::parquet::{f64_column, read};

struct Landscape {
    /// The variables' names with their units, as the axes show them.
    x_name: String,
    y_name: String,
    /// The objective with its unit, as the colour bar shows it.
    z_label: String,
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// Objective in display units, row-major in y.
    z: Vec<Vec<f64>>,
    /// Each constraint's scaled value (≤ 0 feasible), row-major in y.
    cons: Vec<Vec<Vec<f64>>>,
    /// Each start's path through (x, y).
    paths: Vec<Vec<(f64, f64)>>,
    optimum: (f64, f64),
}

struct Figure {
    title: String,
    y_label: String,
    /// Per start: (its own evaluation count, best feasible objective so far).
    progress: Vec<Vec<(f64, f64)>>,
    landscape: Option<Landscape>,
}

fn bools(df: &polars::prelude::DataFrame, name: &str) -> anyhow::Result<Vec<bool>> {
    Ok(df
        .column(name)
        .with_context(|| format!("the table has no column `{name}`"))?
        .as_materialized_series()
        .bool()?
        .iter()
        .map(|b| b.unwrap_or(false))
        .collect())
}

fn build(dir: &Path) -> anyhow::Result<Figure> {
    let path = dir.join("optimum.json");
    let opt: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("cannot read `{}`", path.display()))?,
    )
    .with_context(|| format!("`{}` is not JSON", path.display()))?;
    let history = read(&dir.join("history.parquet"))?;
    let metric = opt["optimize"]["objective"]["metric"].as_str().unwrap_or("objective").to_string();
    let agg = opt["optimize"]["objective"]["agg"].as_str().unwrap_or("").to_string();
    let bare = metric.trim_start_matches('-').trim_matches('|');
    let (factor, unit) = crate::results::display(bare);
    let starts: Vec<Option<f64>> = f64_column(&history, "start")?;
    let objective = f64_column(&history, "objective")?;
    let feasible = bools(&history, "feasible")?;
    let n_starts = opt["starts"].as_array().map_or(0, Vec::len);
    let mut progress = vec![Vec::new(); n_starts];
    let mut best = vec![f64::INFINITY; n_starts];
    for i in 0..starts.len() {
        let Some(s) = starts[i].filter(|s| *s >= 0.0).map(|s| s as usize) else { continue };
        if s >= n_starts {
            continue;
        }
        if feasible[i] {
            if let Some(o) = objective[i] {
                best[s] = best[s].min(o * factor);
            }
        }
        let k = progress[s].len() as f64 + 1.0;
        if best[s].is_finite() {
            progress[s].push((k, best[s]));
        }
    }
    let variables: Vec<String> = opt["variables"].as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
    let lpath = dir.join("landscape.parquet");
    let landscape = if variables.len() == 2 && lpath.exists() {
        let l = read(&lpath)?;
        let x = f64_column(&l, &variables[0])?;
        let y = f64_column(&l, &variables[1])?;
        let z = f64_column(&l, "objective")?;
        let mut xs: Vec<f64> = x.iter().flatten().copied().collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        let mut ys: Vec<f64> = y.iter().flatten().copied().collect();
        ys.sort_by(f64::total_cmp);
        ys.dedup();
        let grid = |v: &[Option<f64>], f: f64| -> Vec<Vec<f64>> {
            ys.iter()
                .enumerate()
                .map(|(j, _)| (0..xs.len()).map(|i| v[j * xs.len() + i].map_or(f64::NAN, |v| v * f)).collect())
                .collect()
        };
        let cons: Vec<Vec<Vec<f64>>> = l
            .get_column_names()
            .iter()
            .filter(|n| n.ends_with("_scaled"))
            .map(|n| f64_column(&l, n).map(|c| grid(&c, 1.0)))
            .collect::<anyhow::Result<_>>()?;
        let hx = f64_column(&history, &variables[0])?;
        let hy = f64_column(&history, &variables[1])?;
        let mut paths = vec![Vec::new(); n_starts];
        for i in 0..starts.len() {
            if let (Some(s), Some(px), Some(py)) = (starts[i].filter(|s| *s >= 0.0), hx[i], hy[i]) {
                if (s as usize) < n_starts {
                    paths[s as usize].push((px, py));
                }
            }
        }
        let ox = opt["variables"][&variables[0]].as_f64().unwrap_or(f64::NAN);
        let oy = opt["variables"][&variables[1]].as_f64().unwrap_or(f64::NAN);
        let with_unit = |v: &str| match crate::gun::field::unit(v) {
            "" => v.to_string(),
            u => format!("{v} ({u})"),
        };
        let shown_unit = if unit.is_empty() { String::new() } else { format!(" ({unit})") };
        Some(Landscape {
            x_name: with_unit(&variables[0]),
            y_name: with_unit(&variables[1]),
            z_label: format!("{agg} {metric}{shown_unit}"),
            z: grid(&z, factor),
            xs,
            ys,
            cons,
            paths,
            optimum: (ox, oy),
        })
    } else {
        None
    };
    let title = opt["title"].as_str().or(opt["name"].as_str()).unwrap_or("optimize").to_string();
    let unit = if unit.is_empty() { String::new() } else { format!(" ({unit})") };
    Ok(Figure { title, y_label: format!("best feasible {agg} {metric}{unit}"), progress, landscape })
}

/// Width of the landscape's colour bar, px.
const BAR: i32 = 150;

fn draw<DB: DrawingBackend>(fig: &Figure, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    // A long title in a smaller font, so it fits the figure's width.
    let width = root.dim_in_pixel().0 as usize;
    let size = if fig.title.chars().count() * 11 > width {
        (width / fig.title.chars().count().max(1) * 2).clamp(11, 20)
    } else {
        20
    };
    let body = titled(root, &fig.title, size as u32).map_err(err)?;
    let panels = body.split_evenly((1, if fig.landscape.is_some() { 2 } else { 1 }));
    let all: Vec<(f64, f64)> = fig.progress.iter().flatten().copied().collect();
    let xmax = all.iter().map(|p| p.0).fold(1.0, f64::max);
    let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    // A log axis when the objective spans decades, as a converging one does.
    let log = lo > 0.0 && hi / lo > 20.0;
    let (ya, yb) = if log {
        (lo.log10() - 0.05 * (hi / lo).log10(), hi.log10() + 0.05 * (hi / lo).log10())
    } else {
        let pad = 0.06 * (hi - lo).max(1e-12 * hi.abs().max(1e-300));
        (lo - pad, hi + pad)
    };
    let ty = |v: f64| if log { v.log10() } else { v };
    let mut c = ChartBuilder::on(&panels[0])
        .caption("convergence of every start", (FAMILY, 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..xmax, ya..yb)
        .map_err(err)?;
    let (tx, tyy) = (Axis::new(0.0, xmax), Axis::new(ya, yb));
    let label_of = |v: &f64| {
        if log {
            let x = 10f64.powf(*v);
            number(format!("{x:.2e}").parse().unwrap_or(x))
        } else {
            tyy.fmt(*v)
        }
    };
    c.configure_mesh()
        .x_label_formatter(&|v| tx.fmt(*v))
        .y_label_formatter(&label_of)
        .x_desc(tx.label("evaluations of the start"))
        .y_desc(if log { fig.y_label.clone() } else { tyy.label(&fig.y_label) })
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 13))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(err)?;
    for (s, p) in fig.progress.iter().enumerate() {
        let color = PALETTE[s % PALETTE.len()];
        let series =
            c.draw_series(LineSeries::new(p.iter().map(|q| (q.0, ty(q.1))), color.stroke_width(2))).map_err(err)?;
        line_label(series, &format!("start {s}"), color);
    }
    if fig.progress.len() <= 10 {
        legend(&mut c, SeriesLabelPosition::UpperRight, 12).map_err(err)?;
    }
    if let Some(l) = &fig.landscape {
        let (x0, x1) = (l.xs[0], l.xs[l.xs.len() - 1]);
        let (y0, y1) = (l.ys[0], l.ys[l.ys.len() - 1]);
        let finite: Vec<f64> = l.z.iter().flatten().copied().filter(|v| v.is_finite()).collect();
        let (zlo, zhi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let (plot, bar) = panels[1].split_horizontally(panels[1].dim_in_pixel().0 as i32 - BAR);
        let mut m = ChartBuilder::on(&plot)
            .caption("objective over the box, constraints, paths", (FAMILY, 16))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        let (tx, ty) = (Axis::new(x0, x1), Axis::new(y0, y1));
        m.configure_mesh()
            .disable_mesh()
            .x_labels(6)
            .x_label_formatter(&|v| tx.fmt(*v))
            .y_label_formatter(&|v| ty.fmt(*v))
            .x_desc(tx.label(&l.x_name))
            .y_desc(ty.label(&l.y_name))
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 13))
            .draw()
            .map_err(err)?;
        let half = |v: &[f64], i: usize| -> (f64, f64) {
            let a = if i == 0 { v[0] } else { 0.5 * (v[i - 1] + v[i]) };
            let b = if i + 1 == v.len() { v[i] } else { 0.5 * (v[i] + v[i + 1]) };
            (a, b)
        };
        m.draw_series(l.z.iter().enumerate().flat_map(|(j, row)| {
            row.iter().enumerate().map(move |(i, &v)| {
                let (xa, xb) = half(&l.xs, i);
                let (ya, yb) = half(&l.ys, j);
                let color = if v.is_finite() {
                    ViridisRGB.get_color_normalized(v as f32, zlo as f32, zhi.max(zlo + 1e-300) as f32)
                } else {
                    RGBColor(200, 200, 200)
                };
                Rectangle::new([(xa, ya), (xb, yb)], color.filled())
            })
        }))
        .map_err(err)?;
        for level in super::map::round_levels(zlo, zhi) {
            m.draw_series(
                contour(&l.xs, &l.ys, &l.z, level)
                    .into_iter()
                    .map(|s| PathElement::new(vec![s[0], s[1]], WHITE.mix(0.7))),
            )
            .map_err(err)?;
        }
        // The infeasible side of the constraints washed out: where any
        // scaled constraint is above 0.
        let infeasible = |i: usize, j: usize| l.cons.iter().any(|g| g[j][i] > 0.0);
        let shaded = m
            .draw_series((0..l.ys.len()).flat_map(|j| {
                (0..l.xs.len()).filter(move |&i| infeasible(i, j)).map(move |i| {
                    let (xa, xb) = half(&l.xs, i);
                    let (ya, yb) = half(&l.ys, j);
                    Rectangle::new([(xa, ya), (xb, yb)], WHITE.mix(0.6).filled())
                })
            }))
            .map_err(err)?;
        if !l.cons.is_empty() {
            shaded
                .label("infeasible (washed out)")
                .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], RGBColor(200, 200, 200).filled()));
        }
        for (k, g) in l.cons.iter().enumerate() {
            let s = m
                .draw_series(
                    contour(&l.xs, &l.ys, g, 0.0)
                        .into_iter()
                        .map(|s| PathElement::new(vec![s[0], s[1]], RED.stroke_width(3))),
                )
                .map_err(err)?;
            if k == 0 {
                s.label("constraint boundary")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(3)));
            }
        }
        for (s, p) in l.paths.iter().enumerate() {
            let color = PALETTE[s % PALETTE.len()].mix(0.9);
            m.draw_series(LineSeries::new(p.iter().copied(), WHITE.stroke_width(1))).map_err(err)?;
            m.draw_series(p.iter().map(|&q| Circle::new(q, 2, color.filled()))).map_err(err)?;
        }
        m.draw_series(std::iter::once(TriangleMarker::new(l.optimum, 10, RED.filled())))
            .map_err(err)?
            .label("optimum")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 7, RED.filled()));
        legend(&mut m, SeriesLabelPosition::LowerRight, 12).map_err(err)?;
        // The colour bar of the objective.
        let (za, zb) = if zhi > zlo { (zlo, zhi) } else { (zlo - 0.5, zlo + 0.5) };
        let mut c = ChartBuilder::on(&bar)
            .margin_top(40)
            .margin_bottom(56)
            .margin_left(16)
            .margin_right(12)
            .y_label_area_size(0)
            .right_y_label_area_size(BAR as u32 - 84)
            .build_cartesian_2d(0.0..1.0, za..zb)
            .map_err(err)?
            .set_secondary_coord(0.0..1.0, za..zb);
        c.draw_series(bands(za, zb).map(|(a, b, m)| {
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ViridisRGB.get_color_normalized(m as f32, za as f32, zb as f32).filled(),
            )
        }))
        .map_err(err)?;
        let tz = Axis::new(za, zb);
        c.configure_secondary_axes()
            .y_labels(6)
            .y_label_formatter(&|v| tz.fmt(*v))
            .y_desc(tz.label(&l.z_label))
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 12))
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Draws `optimize.svg` and `optimize.png` in the optimisation's folder `dir`.
pub fn write_figures(dir: &Path) -> anyhow::Result<()> {
    register_font();
    let fig = build(dir)?;
    let dims = if fig.landscape.is_some() { (1260, 560) } else { (900, 520) };
    for ext in ["svg", "png"] {
        output(&dir.join(format!("optimize.{ext}")), dims, |r| draw(&fig, r), |r| draw(&fig, r))?;
    }
    Ok(())
}
