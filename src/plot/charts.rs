//! Charts beside the γ(t) figures: grouped bars with confidence whiskers
//! (Sobol' indices), labelled scatter (Morris μ* against σ) and histograms
//! with limit lines (sample spread), laid out as a sheet of panels and
//! drawn with plotters like every figure, with the bundled font.

use std::path::Path;

use anyhow::anyhow;
use plotters::coord::Shift;
use plotters::prelude::*;

use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::render::{legend, line_label, output, register_font, titled, FAMILY, PALETTE};
use super::ticks::{number, Axis};

/// Bars per category, one series each, with a whisker of ± the half-width.
#[derive(Debug, Clone)]
pub struct Bars {
    pub categories: Vec<String>,
    /// (label, per category (value, half-width)).
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    pub y_label: String,
}

/// Labelled points.
#[derive(Debug, Clone)]
pub struct Scatter {
    pub points: Vec<(String, f64, f64)>,
    pub x_label: String,
    pub y_label: String,
}

/// A histogram of values and vertical lines at limits.
#[derive(Debug, Clone)]
pub struct Histogram {
    pub values: Vec<f64>,
    pub bins: usize,
    pub lines: Vec<(String, f64)>,
    pub x_label: String,
}

#[derive(Debug, Clone)]
pub enum Body {
    Bars(Bars),
    Scatter(Scatter),
    Histogram(Histogram),
}

#[derive(Debug, Clone)]
pub struct Chart {
    pub title: String,
    pub body: Body,
}

/// A titled grid of charts, `columns` wide.
#[derive(Debug, Clone)]
pub struct Sheet {
    pub title: String,
    pub columns: usize,
    pub charts: Vec<Chart>,
}

const CELL: (u32, u32) = (520, 380);

fn size(s: &Sheet) -> (u32, u32) {
    let cols = s.columns.clamp(1, s.charts.len().max(1));
    let rows = s.charts.len().div_ceil(cols).max(1);
    (CELL.0 * cols as u32 + 20, CELL.1 * rows as u32 + 44)
}

fn range(lo: f64, hi: f64, include_zero: bool) -> (f64, f64) {
    let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    if include_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    let pad = 0.08 * (hi - lo).max(1e-12);
    (lo - pad, hi + pad)
}

fn draw<DB: DrawingBackend>(sheet: &Sheet, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    let body = titled(root, &sheet.title, 20).map_err(err)?;
    let cols = sheet.columns.clamp(1, sheet.charts.len().max(1));
    let rows = sheet.charts.len().div_ceil(cols).max(1);
    let areas = body.split_evenly((rows, cols));
    for (chart, area) in sheet.charts.iter().zip(areas.iter()) {
        let builder = |area| {
            let mut b = ChartBuilder::on(area);
            b.caption(&chart.title, (FAMILY, 15)).margin(12).x_label_area_size(40).y_label_area_size(60);
            b
        };
        match &chart.body {
            Body::Bars(bars) => {
                let n = bars.categories.len().max(1);
                let mut lo = f64::INFINITY;
                let mut hi = f64::NEG_INFINITY;
                for (_, v) in &bars.series {
                    for &(x, w) in v.iter().filter(|(x, _)| x.is_finite()) {
                        let w = if w.is_finite() { w } else { 0.0 };
                        lo = lo.min(x - w);
                        hi = hi.max(x + w);
                    }
                }
                let (ylo, yhi) = range(lo, hi, true);
                let mut c = builder(area).build_cartesian_2d(-0.5..n as f64 - 0.5, ylo..yhi).map_err(err)?;
                let names = bars.categories.clone();
                let ty = Axis::new(ylo, yhi);
                c.configure_mesh()
                    .disable_x_mesh()
                    .x_labels(n + 1)
                    .x_label_formatter(&|x| {
                        let i = x.round();
                        if (x - i).abs() < 1e-6 && i >= 0.0 {
                            names.get(i as usize).cloned().unwrap_or_default()
                        } else {
                            String::new()
                        }
                    })
                    .y_label_formatter(&|v| ty.fmt(*v))
                    .y_desc(ty.label(&bars.y_label))
                    .label_style((FAMILY, 12))
                    .axis_desc_style((FAMILY, 13))
                    .light_line_style(WHITE)
                    .draw()
                    .map_err(err)?;
                let k = bars.series.len().max(1) as f64;
                let width = 0.8 / k;
                for (s, (label, values)) in bars.series.iter().enumerate() {
                    let color = PALETTE[s % PALETTE.len()];
                    let x0 = |i: usize| i as f64 - 0.4 + s as f64 * width;
                    let drawn = c
                        .draw_series(values.iter().enumerate().filter(|(_, (v, _))| v.is_finite()).map(
                            |(i, &(v, _))| {
                                Rectangle::new([(x0(i) + 0.05 * width, 0.0), (x0(i) + 0.95 * width, v)], color.filled())
                            },
                        ))
                        .map_err(err)?;
                    drawn
                        .label(label.clone())
                        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
                    c.draw_series(
                        values.iter().enumerate().filter(|(_, (v, w))| v.is_finite() && w.is_finite() && *w > 0.0).map(
                            |(i, &(v, w))| {
                                let xm = x0(i) + 0.5 * width;
                                PathElement::new(vec![(xm, v - w), (xm, v + w)], BLACK.stroke_width(1))
                            },
                        ),
                    )
                    .map_err(err)?;
                }
                c.draw_series(std::iter::once(PathElement::new(
                    vec![(-0.5, 0.0), (n as f64 - 0.5, 0.0)],
                    BLACK.mix(0.5),
                )))
                .map_err(err)?;
                legend(&mut c, SeriesLabelPosition::UpperLeft, 12).map_err(err)?;
            }
            Body::Scatter(s) => {
                let xs = s.points.iter().map(|p| p.1).filter(|x| x.is_finite());
                let ys = s.points.iter().map(|p| p.2).filter(|x| x.is_finite());
                let (xlo, xhi) =
                    range(xs.clone().fold(f64::INFINITY, f64::min), xs.fold(f64::NEG_INFINITY, f64::max), true);
                let (ylo, yhi) =
                    range(ys.clone().fold(f64::INFINITY, f64::min), ys.fold(f64::NEG_INFINITY, f64::max), true);
                let mut c = builder(area).build_cartesian_2d(xlo..xhi * 1.15, ylo..yhi).map_err(err)?;
                let (tx, ty) = (Axis::new(xlo, xhi * 1.15), Axis::new(ylo, yhi));
                c.configure_mesh()
                    .x_label_formatter(&|v| tx.fmt(*v))
                    .y_label_formatter(&|v| ty.fmt(*v))
                    .x_desc(tx.label(&s.x_label))
                    .y_desc(ty.label(&s.y_label))
                    .label_style((FAMILY, 12))
                    .axis_desc_style((FAMILY, 13))
                    .light_line_style(WHITE)
                    .draw()
                    .map_err(err)?;
                for (i, (label, x, y)) in
                    s.points.iter().enumerate().filter(|(_, p)| p.1.is_finite() && p.2.is_finite())
                {
                    let color = PALETTE[i % PALETTE.len()];
                    c.draw_series(std::iter::once(Circle::new((*x, *y), 5, color.filled()))).map_err(err)?;
                    c.draw_series(std::iter::once(Text::new(
                        label.clone(),
                        (*x, *y),
                        (FAMILY, 13).into_font().color(&BLACK),
                    )))
                    .map_err(err)?;
                }
            }
            Body::Histogram(h) => {
                // The axis spans the values; a limit beyond them is noted
                // at the edge with an arrow, not drawn by stretching the
                // axis until the histogram is one bar.
                let finite: Vec<f64> = h.values.iter().copied().filter(|x| x.is_finite()).collect();
                let mut lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
                let mut hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                if !(hi > lo) {
                    let m = if lo.is_finite() { lo } else { 0.0 };
                    (lo, hi) = (m - 0.5 * m.abs().max(1e-12), m + 0.5 * m.abs().max(1e-12));
                }
                let bins = h.bins.max(1);
                let width = (hi - lo) / bins as f64;
                let mut counts = vec![0usize; bins];
                for x in &finite {
                    counts[(((x - lo) / width) as usize).min(bins - 1)] += 1;
                }
                let pad = 0.03 * (hi - lo);
                let (xa, xb) = (lo - pad, hi + pad);
                // Room above the bars for the notes of limits beyond them.
                let notes = h.lines.iter().filter(|(_, x)| *x < xa || *x > xb).count();
                let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64
                    * if notes > 0 { 1.2 + 0.08 * notes as f64 } else { 1.1 };
                let mut c = builder(area).build_cartesian_2d(xa..xb, 0.0..top).map_err(err)?;
                let tx = Axis::new(xa, xb);
                c.configure_mesh()
                    .x_label_formatter(&|v| tx.fmt(*v))
                    .x_desc(tx.label(&h.x_label))
                    .y_desc("cases")
                    // Counts are whole: a fractional tick is left blank.
                    .y_label_formatter(&|y| {
                        if (y - y.round()).abs() < 1e-9 {
                            tx.fmt(y.round())
                        } else {
                            String::new()
                        }
                    })
                    .label_style((FAMILY, 12))
                    .axis_desc_style((FAMILY, 13))
                    .light_line_style(WHITE)
                    .draw()
                    .map_err(err)?;
                c.draw_series(counts.iter().enumerate().map(|(i, &k)| {
                    let x = lo + i as f64 * width;
                    Rectangle::new([(x, 0.0), (x + width, k as f64)], PALETTE[0].mix(0.75).filled())
                }))
                .map_err(err)?;
                // One colour and one legend entry a limit (a limit on |m|
                // is two lines at ±value).
                let mut labels: Vec<&str> = Vec::new();
                let mut beyond: Vec<(String, bool, RGBColor)> = Vec::new();
                let mut drawn: Vec<&str> = Vec::new();
                for (label, x) in &h.lines {
                    if !labels.contains(&label.as_str()) {
                        labels.push(label);
                    }
                    let i = labels.iter().position(|l| *l == label.as_str()).unwrap_or(0);
                    let color = PALETTE[(3 + i) % PALETTE.len()];
                    if *x < xa || *x > xb {
                        beyond.push((
                            format!("{label}: {} at {}", if *x > xb { "→" } else { "←" }, number(*x)),
                            *x > xb,
                            color,
                        ));
                        continue;
                    }
                    let line = c
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(*x, 0.0), (*x, top)],
                            color.stroke_width(2),
                        )))
                        .map_err(err)?;
                    if !drawn.contains(&label.as_str()) {
                        line_label(line, label, color);
                        drawn.push(label);
                    }
                }
                for (k, (text, right, color)) in beyond.iter().enumerate() {
                    let (x, pos) = if *right { (xb, HPos::Right) } else { (xa, HPos::Left) };
                    let y = top * (0.96 - 0.06 * k as f64);
                    c.draw_series(std::iter::once(Text::new(
                        text.clone(),
                        (x, y),
                        (FAMILY, 12).into_font().color(color).pos(Pos::new(pos, VPos::Center)),
                    )))
                    .map_err(err)?;
                }
                if !drawn.is_empty() {
                    legend(&mut c, SeriesLabelPosition::UpperRight, 12).map_err(err)?;
                }
            }
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes the sheet to `path` (SVG or PNG by extension), atomically.
pub fn write(sheet: &Sheet, path: &Path) -> anyhow::Result<()> {
    register_font();
    output(path, size(sheet), |root| draw(sheet, root), |root| draw(sheet, root))
}

/// Writes `DIR/<stem>.svg` and `DIR/<stem>.png`.
pub fn write_svg_png(sheet: &Sheet, dir: &Path, stem: &str) -> anyhow::Result<()> {
    for ext in ["svg", "png"] {
        write(sheet, &dir.join(format!("{stem}.{ext}")))?;
    }
    Ok(())
}
