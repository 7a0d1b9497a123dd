//! Regime maps: a metric over two swept axes of a study, aggregated over
//! the other axes as `rank` does (worst, mean or best), one panel per value
//! of a panel axis: filled cells with a labelled colour bar and contour
//! lines at round levels, or labelled regions for a discrete metric
//! (`initial_direction`). Boundaries found by `backlash boundary` and the
//! best layout and Pareto set of a ranking beside the cases are overlaid.

use super::ticks::Axis;
use std::collections::HashMap;
use std::path::Path;

use anyhow::{anyhow, bail, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use super::render::{bands, legend, output, register_font, titled, FAMILY};
use crate::error::InputError;
use crate::gun::field::{FieldKey, FieldValue};
use crate::output::parquet::{axis_column, f64_column, ids_and_status, read};
use crate::rank::{Agg, Objective};
use crate::results::{display, study_json};
use crate::study::plan::recorded_axes;

/// What to draw.
#[derive(Debug, Clone)]
pub struct Options {
    pub x: String,
    pub y: String,
    pub metric: String,
    pub agg: Agg,
    /// Default: `bore_moment` when it is an axis other than x and y.
    pub panel: Option<String>,
    /// A results folder holding `boundary.parquet` to overlay.
    pub boundary: Option<std::path::PathBuf>,
}

/// One panel: values on the grid `xs × ys` (NaN where no or failed cases).
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    /// `z[j][i]` at (`xs[i]`, `ys[j]`), display units.
    pub z: Vec<Vec<f64>>,
    /// Boundary points (x, y).
    pub boundary: Vec<(f64, f64)>,
    /// The best layout and the Pareto set (x, y).
    pub best: Option<(f64, f64)>,
    pub pareto: Vec<(f64, f64)>,
}

/// A map figure.
#[derive(Debug, Clone)]
pub struct Map {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Colour bar label, e.g. `worst abs_max (mrad)`.
    pub z_label: String,
    pub discrete: bool,
    pub panels: Vec<Panel>,
}

fn num(v: &FieldValue) -> f64 {
    match v {
        FieldValue::Num(x) => *x,
        FieldValue::Str(_) => f64::NAN,
    }
}

fn sorted_unique(v: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    out.sort_by(f64::total_cmp);
    out.dedup();
    out
}

/// Builds the map from a results folder.
pub fn build(dir: &Path, opts: &Options) -> anyhow::Result<Map> {
    let study = study_json(dir)?;
    let axes = recorded_axes(&study);
    for a in [&opts.x, &opts.y].into_iter().chain(opts.panel.iter()) {
        if !axes.contains(a) {
            bail!(InputError(format!("`{a}` is not an axis of this study; its axes are {}", axes.join(", "))));
        }
    }
    if opts.x == opts.y {
        bail!(InputError(format!("--map needs two different axes, got {0},{0}", opts.x)));
    }
    let discrete = opts.metric == "initial_direction";
    let objective = if discrete {
        None
    } else {
        Some(Objective::parse(&opts.metric).map_err(|e| InputError(format!("--metric: {e}")))?)
    };
    let panel_axis = opts
        .panel
        .clone()
        .or_else(|| axes.iter().find(|a| *a == "bore_moment" && **a != opts.x && **a != opts.y).cloned());
    let df = read(&dir.join("cases.parquet"))?;
    let (_, ok) = ids_and_status(&df)?;
    let xs_col = axis_column(&df, &opts.x)?;
    let ys_col = axis_column(&df, &opts.y)?;
    if xs_col.iter().chain(&ys_col).any(|v| matches!(v, FieldValue::Str(_))) {
        bail!(InputError(format!("--map {},{}: both axes must be numeric", opts.x, opts.y)));
    }
    let panel_col = match &panel_axis {
        Some(p) => axis_column(&df, p)?,
        None => vec![FieldValue::Str(String::new()); df.height()],
    };
    let m = f64_column(&df, &opts.metric)?;
    // Per (panel, x, y): the scores of its cases (NaN for a failed one).
    let mut cells: HashMap<(FieldKey, u64, u64), Vec<f64>> = HashMap::new();
    let mut panels: Vec<FieldValue> = Vec::new();
    for r in 0..df.height() {
        if !panels.contains(&panel_col[r]) {
            panels.push(panel_col[r].clone());
        }
        let v = if ok[r] { m[r].unwrap_or(f64::NAN) } else { f64::NAN };
        let s = match &objective {
            Some(o) => o.score(v),
            None => v,
        };
        cells.entry((panel_col[r].key(), num(&xs_col[r]).to_bits(), num(&ys_col[r]).to_bits())).or_default().push(s);
    }
    let xs = sorted_unique(xs_col.iter().map(num));
    let ys = sorted_unique(ys_col.iter().map(num));
    let (factor, unit) = display(&opts.metric);
    let aggregate = |scores: &[f64]| -> f64 {
        if scores.is_empty() || scores.iter().any(|x| x.is_nan()) {
            return f64::NAN;
        }
        match &objective {
            None => {
                // A discrete metric: its value where every case agrees, 0 where they differ.
                if scores.iter().all(|x| *x == scores[0]) {
                    scores[0]
                } else {
                    0.0
                }
            }
            Some(o) => {
                o.value(match opts.agg {
                    Agg::Worst => scores.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    Agg::Best => scores.iter().copied().fold(f64::INFINITY, f64::min),
                    Agg::Mean => scores.iter().sum::<f64>() / scores.len() as f64,
                }) * factor
            }
        }
    };
    let boundary = match &opts.boundary {
        Some(b) => boundary_points(b, opts, panel_axis.as_deref())?,
        None => Vec::new(),
    };
    let ranking = ranking_points(dir, opts, panel_axis.as_deref())?;
    let out_panels = panels
        .iter()
        .map(|p| {
            let z = ys
                .iter()
                .map(|&y| {
                    xs.iter()
                        .map(|&x| {
                            cells.get(&(p.key(), x.to_bits(), y.to_bits())).map(|s| aggregate(s)).unwrap_or(f64::NAN)
                        })
                        .collect()
                })
                .collect();
            let title = match &panel_axis {
                Some(a) => format!("{a} = {}", p.to_string().trim_matches('"')),
                None => String::new(),
            };
            let pick = |list: &[(FieldValue, f64, f64, bool, bool)],
                        which: fn(&(FieldValue, f64, f64, bool, bool)) -> bool| {
                list.iter().filter(|r| r.0 == *p && which(r)).map(|r| (r.1, r.2)).collect::<Vec<_>>()
            };
            Panel {
                title,
                xs: xs.clone(),
                ys: ys.clone(),
                z,
                boundary: boundary.iter().filter(|(q, _, _)| q == p).map(|(_, x, y)| (*x, *y)).collect(),
                best: pick(&ranking, |r| r.3).first().copied(),
                pareto: pick(&ranking, |r| r.4),
            }
        })
        .collect();
    let what = match &objective {
        Some(o) => format!("{} {o}", opts.agg.name()),
        None => opts.metric.clone(),
    };
    Ok(Map {
        title: study["title"].as_str().or(study["name"].as_str()).unwrap_or("study").to_string(),
        x_label: axis_label(&opts.x),
        y_label: axis_label(&opts.y),
        z_label: if unit.is_empty() || discrete { what } else { format!("{what} ({unit})") },
        discrete,
        panels: out_panels,
    })
}

/// An axis with its unit (the layout offsets in m).
fn axis_label(name: &str) -> String {
    match name {
        "e" | "d" => format!("{name} (m)"),
        "k" => "k (N·m/rad)".into(),
        _ => name.to_string(),
    }
}

/// Boundary rows of `dir/boundary.parquet` along x or y, as (panel, x, y).
fn boundary_points(dir: &Path, opts: &Options, panel: Option<&str>) -> anyhow::Result<Vec<(FieldValue, f64, f64)>> {
    let path = dir.join("boundary.parquet");
    let df = read(&path).with_context(|| format!("--boundary: no boundary table in `{}`", dir.display()))?;
    if let Some(why) = crate::output::parquet::stale_derived(dir, "boundary.parquet") {
        eprintln!("warning: {why}");
        return Ok(Vec::new());
    }
    let axis = axis_column(&df, "axis")?;
    let value = f64_column(&df, "value")?;
    let mut out = Vec::new();
    for (along, other) in [(&opts.x, &opts.y), (&opts.y, &opts.x)] {
        let Ok(o) = axis_column(&df, other) else { continue };
        let p = match panel {
            Some(p) => axis_column(&df, p).unwrap_or_else(|_| vec![FieldValue::Str(String::new()); df.height()]),
            None => vec![FieldValue::Str(String::new()); df.height()],
        };
        for r in 0..df.height() {
            if axis[r] == FieldValue::Str(along.clone()) {
                if let Some(v) = value[r] {
                    let (x, y) = if along == &opts.x { (v, num(&o[r])) } else { (num(&o[r]), v) };
                    out.push((p[r].clone(), x, y));
                }
            }
        }
    }
    Ok(out)
}

/// A ranked layout on the map: (panel, x, y, ranked first, in the Pareto set).
type Ranked = (FieldValue, f64, f64, bool, bool);

/// The ranking beside the cases, when its layouts are (x, y): per row
/// (panel, x, y, rank 1, Pareto).
fn ranking_points(dir: &Path, opts: &Options, panel: Option<&str>) -> anyhow::Result<Vec<Ranked>> {
    let path = dir.join("ranking.parquet");
    if !path.exists() {
        return Ok(Vec::new());
    }
    if let Some(why) = crate::output::parquet::stale_derived(dir, "ranking.parquet") {
        eprintln!("warning: {why}");
        return Ok(Vec::new());
    }
    let df = read(&path)?;
    let (Ok(x), Ok(y)) = (axis_column(&df, &opts.x), axis_column(&df, &opts.y)) else { return Ok(Vec::new()) };
    let rank = f64_column(&df, "rank")?;
    let pareto: Vec<bool> =
        df.column("pareto")?.as_materialized_series().bool()?.iter().map(|b| b == Some(true)).collect();
    let p = match panel {
        Some(p) => axis_column(&df, p).unwrap_or_else(|_| vec![FieldValue::Str(String::new()); df.height()]),
        None => vec![FieldValue::Str(String::new()); df.height()],
    };
    Ok((0..df.height()).map(|r| (p[r].clone(), num(&x[r]), num(&y[r]), rank[r] == Some(1.0), pareto[r])).collect())
}

/// Round contour levels over [lo, hi]: about eight, a step of 1, 2, 2.5 or 5 × 10^k.
pub fn round_levels(lo: f64, hi: f64) -> Vec<f64> {
    if !(hi > lo) {
        return Vec::new();
    }
    let raw = (hi - lo) / 8.0;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * p).find(|s| *s >= raw).unwrap_or(10.0 * p);
    let mut out = Vec::new();
    let mut v = (lo / step).ceil() * step;
    while v <= hi {
        if v > lo && v < hi {
            out.push(v);
        }
        v += step;
    }
    out
}

/// Marching squares: the segments of the level set z = level on the grid.
pub fn contour(xs: &[f64], ys: &[f64], z: &[Vec<f64>], level: f64) -> Vec<[(f64, f64); 2]> {
    let mut out = Vec::new();
    for j in 0..ys.len().saturating_sub(1) {
        for i in 0..xs.len().saturating_sub(1) {
            let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let v: Vec<f64> = c.iter().map(|&(a, b)| z[b][a]).collect();
            if v.iter().any(|x| !x.is_finite()) {
                continue;
            }
            let mut pts = Vec::new();
            for e in 0..4 {
                let (p, q) = (e, (e + 1) % 4);
                let (a, b) = (v[p] - level, v[q] - level);
                if (a < 0.0) != (b < 0.0) {
                    let t = a / (a - b);
                    let (xp, yp) = (xs[c[p].0], ys[c[p].1]);
                    let (xq, yq) = (xs[c[q].0], ys[c[q].1]);
                    pts.push((xp + t * (xq - xp), yp + t * (yq - yp)));
                }
            }
            match pts.len() {
                2 => out.push([pts[0], pts[1]]),
                4 => {
                    // A saddle: join by the centre's side.
                    let centre = v.iter().sum::<f64>() / 4.0 - level;
                    if (centre < 0.0) == (v[0] - level < 0.0) {
                        out.push([pts[0], pts[3]]);
                        out.push([pts[1], pts[2]]);
                    } else {
                        out.push([pts[0], pts[1]]);
                        out.push([pts[2], pts[3]]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// Cell edges: midpoints between grid values, the ends half a step out.
fn edges(v: &[f64]) -> Vec<f64> {
    let n = v.len();
    if n == 1 {
        return vec![v[0] - 0.5, v[0] + 0.5];
    }
    let mut e = Vec::with_capacity(n + 1);
    e.push(v[0] - 0.5 * (v[1] - v[0]));
    for i in 0..n - 1 {
        e.push(0.5 * (v[i] + v[i + 1]));
    }
    e.push(v[n - 1] + 0.5 * (v[n - 1] - v[n - 2]));
    e
}

const CELL: (u32, u32) = (560, 480);
const BAR: u32 = 110;

fn draw<DB: DrawingBackend>(map: &Map, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    let body = titled(root, &map.title, 18).map_err(err)?;
    let width = body.dim_in_pixel().0;
    let (plots, bar) = body.split_horizontally(width - BAR);
    let all: Vec<f64> =
        map.panels.iter().flat_map(|p| p.z.iter().flatten().copied()).filter(|v| v.is_finite()).collect();
    let (zlo, zhi) =
        (all.iter().copied().fold(f64::INFINITY, f64::min), all.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    let (zlo, zhi) = if zhi > zlo { (zlo, zhi) } else { (zlo - 1.0, zlo + 1.0) };
    let color = |v: f64| -> RGBColor {
        if !v.is_finite() {
            return RGBColor(200, 200, 200);
        }
        if map.discrete {
            return match v {
                v if v > 0.0 => RGBColor(230, 126, 34),
                v if v < 0.0 => RGBColor(52, 120, 190),
                _ => RGBColor(160, 160, 160),
            };
        }
        ViridisRGB.get_color_normalized(v as f32, zlo as f32, zhi as f32)
    };
    let levels = if map.discrete { Vec::new() } else { round_levels(zlo, zhi) };
    let areas = plots.split_evenly((1, map.panels.len().max(1)));
    for (p, area) in map.panels.iter().zip(areas.iter()) {
        let (ex, ey) = (edges(&p.xs), edges(&p.ys));
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, (FAMILY, 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(ex[0]..ex[ex.len() - 1], ey[0]..ey[ey.len() - 1])
            .map_err(err)?;
        let (tx, ty) = (Axis::new(ex[0], ex[ex.len() - 1]), Axis::new(ey[0], ey[ey.len() - 1]));
        chart
            .configure_mesh()
            .disable_mesh()
            .x_label_formatter(&|v| tx.fmt(*v))
            .y_label_formatter(&|v| ty.fmt(*v))
            .x_desc(tx.label(&map.x_label))
            .y_desc(ty.label(&map.y_label))
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 13))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(p.z.iter().enumerate().flat_map(|(j, row)| {
                let (ex, ey) = (&ex, &ey);
                row.iter()
                    .enumerate()
                    .map(move |(i, &v)| Rectangle::new([(ex[i], ey[j]), (ex[i + 1], ey[j + 1])], color(v).filled()))
            }))
            .map_err(err)?;
        for &l in &levels {
            chart
                .draw_series(
                    contour(&p.xs, &p.ys, &p.z, l)
                        .into_iter()
                        .map(|s| PathElement::new(vec![s[0], s[1]], WHITE.mix(0.8).stroke_width(1))),
                )
                .map_err(err)?;
        }
        if map.discrete {
            // Region labels at each region's centre of mass.
            for (v, label) in [(1.0, "+1 muzzle up"), (-1.0, "−1 muzzle down"), (0.0, "mixed")] {
                let cells: Vec<(f64, f64)> =
                    p.z.iter()
                        .enumerate()
                        .flat_map(|(j, row)| {
                            row.iter().enumerate().filter(move |(_, z)| **z == v).map(move |(i, _)| (i, j))
                        })
                        .map(|(i, j)| (p.xs[i], p.ys[j]))
                        .collect();
                if cells.len() >= 2 {
                    let n = cells.len() as f64;
                    let (cx, cy) =
                        (cells.iter().map(|c| c.0).sum::<f64>() / n, cells.iter().map(|c| c.1).sum::<f64>() / n);
                    chart
                        .draw_series(std::iter::once(Text::new(
                            label,
                            (cx, cy),
                            (FAMILY, 14).into_font().color(&BLACK),
                        )))
                        .map_err(err)?;
                }
            }
        }
        if !p.boundary.is_empty() {
            chart
                .draw_series(p.boundary.iter().map(|&(x, y)| Circle::new((x, y), 4, BLACK.filled())))
                .map_err(err)?
                .label("boundary")
                .legend(|(x, y)| Circle::new((x + 8, y), 4, BLACK.filled()));
        }
        if !p.pareto.is_empty() {
            chart
                .draw_series(p.pareto.iter().map(|&(x, y)| Circle::new((x, y), 6, RED.stroke_width(2))))
                .map_err(err)?
                .label("Pareto set")
                .legend(|(x, y)| Circle::new((x + 8, y), 6, RED.stroke_width(2)));
        }
        if let Some((x, y)) = p.best {
            chart
                .draw_series(std::iter::once(TriangleMarker::new((x, y), 9, RED.filled())))
                .map_err(err)?
                .label("best layout")
                .legend(|(x, y)| TriangleMarker::new((x + 8, y), 7, RED.filled()));
        }
        if !p.boundary.is_empty() || !p.pareto.is_empty() || p.best.is_some() {
            legend(&mut chart, SeriesLabelPosition::LowerRight, 12).map_err(err)?;
        }
    }
    // The colour bar (or the discrete legend), labelled.
    let bar = bar.margin(40, 60, 10, 40);
    if map.discrete {
        for (k, (v, label)) in [(1.0, "+1 up"), (-1.0, "−1 down"), (0.0, "mixed")].iter().enumerate() {
            let y = 20 + 28 * k as i32;
            bar.draw(&Rectangle::new([(0, y), (18, y + 18)], color(*v).filled())).map_err(err)?;
            bar.draw(&Text::new(*label, (24, y + 2), (FAMILY, 12).into_font())).map_err(err)?;
        }
    } else {
        let mut c = ChartBuilder::on(&bar)
            .y_label_area_size(0)
            .right_y_label_area_size(40)
            .build_cartesian_2d(0.0..1.0, zlo..zhi)
            .map_err(err)?
            .set_secondary_coord(0.0..1.0, zlo..zhi);
        c.draw_series(bands(zlo, zhi).map(|(a, b, m)| Rectangle::new([(0.0, a), (1.0, b)], color(m).filled())))
            .map_err(err)?;
        let tz = Axis::new(zlo, zhi);
        c.configure_secondary_axes()
            .y_label_formatter(&|v| tz.fmt(*v))
            .y_desc(tz.label(&map.z_label))
            .label_style((FAMILY, 12))
            .axis_desc_style((FAMILY, 12))
            .draw()
            .map_err(err)?;
        for &l in &levels {
            c.draw_series(std::iter::once(PathElement::new(vec![(0.0, l), (1.0, l)], WHITE.stroke_width(1))))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes the map to `path` (SVG or PNG by extension), atomically.
pub fn write(map: &Map, path: &Path) -> anyhow::Result<()> {
    register_font();
    let dims = (CELL.0 * map.panels.len().max(1) as u32 + BAR, CELL.1);
    output(path, dims, |root| draw(map, root), |root| draw(map, root))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contour_of_a_plane_is_a_straight_line() {
        // z = x + y on a 3 × 3 grid: the level 1 is the line x + y = 1.
        let (xs, ys) = (vec![0.0, 0.5, 1.0], vec![0.0, 0.5, 1.0]);
        let z: Vec<Vec<f64>> = ys.iter().map(|y| xs.iter().map(|x| x + y).collect()).collect();
        let segs = contour(&xs, &ys, &z, 1.0 + 1e-9);
        assert!(!segs.is_empty());
        for s in segs {
            for (x, y) in s {
                assert!((x + y - 1.0).abs() < 1e-6, "({x}, {y})");
            }
        }
    }

    #[test]
    fn round_levels_are_round() {
        let l = round_levels(0.3, 1.9);
        assert!(l.len() >= 5 && l.len() <= 10, "{l:?}");
        for w in l.windows(2) {
            assert!(((w[1] - w[0]) - 0.2).abs() < 1e-12);
        }
        assert!((l[0] - 0.4).abs() < 1e-12);
    }
}
