//! Drawing a [`Figure`] with plotters. Text uses DejaVu Sans compiled into
//! the binary, so PNGs render the same on a headless machine without fonts.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Context};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::ticks::{number, Axis};
use super::{Figure, Format, Key, Rgb};
use crate::output::{write_atomic, Staged};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
pub(super) const FAMILY: &str = "sans-serif";

/// Tableau-10: distinct on screen and in print.
pub(super) const PALETTE: [RGBColor; 10] = [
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
];

pub(super) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled font is valid; a failure would show as missing text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// Colour `i` of the qualitative palette (Tableau-10), for names and
/// options.
pub fn qualitative(i: usize) -> Rgb {
    let c = PALETTE[i % PALETTE.len()];
    (c.0, c.1, c.2)
}

/// The sequential colour map (viridis, without its palest yellow, which
/// vanishes on white) at `f` in [0, 1], for the values of a numeric axis.
pub fn sequential(f: f64) -> Rgb {
    let c = ViridisRGB.get_color_normalized((0.88 * f.clamp(0.0, 1.0)) as f32, 0.0, 1.0);
    (c.0, c.1, c.2)
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// A rectangle in pixels, top-left corner and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: i32,
    pub y: i32,
    pub w: u32,
    pub h: u32,
}

impl Rect {
    pub fn right(&self) -> i32 {
        self.x + self.w as i32
    }
    pub fn bottom(&self) -> i32 {
        self.y + self.h as i32
    }
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x < o.right() && o.x < self.right() && self.y < o.bottom() && o.y < self.bottom()
    }
    pub fn within(&self, size: (u32, u32)) -> bool {
        self.x >= 0 && self.y >= 0 && self.right() <= size.0 as i32 && self.bottom() <= size.1 as i32
    }
}

/// Where a figure's parts go: each panel's cell (its axes, tick labels and
/// axis titles all inside it) and the key, beside the grid of cells.
#[derive(Debug, Clone)]
pub struct Layout {
    pub size: (u32, u32),
    pub cells: Vec<Rect>,
    pub key: Option<Rect>,
    /// Entries per column of the key, and its columns' width.
    pub key_rows: usize,
    pub key_column_width: u32,
}

const LEFT: i32 = 20;
const TITLE: i32 = 44;
const NOTE: i32 = 22;
const GAP: i32 = 14;
const ENTRY: i32 = 20;
/// The key starts level with the panels' plotting areas (below the captions).
const KEY_TOP: i32 = 36;
const KEY_FONT: u32 = 13;

fn text_width(text: &str, size: u32) -> u32 {
    (FAMILY, size).into_font().box_size(text).map(|(w, _)| w).unwrap_or(8 * text.chars().count() as u32)
}

/// The layout of a figure: panels in a grid of `fig.columns`, cells of
/// 560 × 476 px on one row (460 × 360 on several), the key to the right of
/// the grid, its entries in as many columns as the grid's height needs.
pub fn layout(fig: &Figure) -> Layout {
    register_font();
    let n = fig.panels.len().max(1);
    let cols = fig.columns.clamp(1, n);
    let rows = n.div_ceil(cols);
    let (cw, ch) = if rows == 1 { (560, 476) } else { (460, 360) };
    let top = TITLE + if fig.note.is_some() { NOTE } else { 0 };
    let cells = (0..fig.panels.len())
        .map(|p| Rect { x: LEFT + (p % cols) as i32 * cw, y: top + (p / cols) as i32 * ch, w: cw as u32, h: ch as u32 })
        .collect();
    let (grid_w, grid_h) = (cols as i32 * cw, rows as i32 * ch);
    let kx = LEFT + grid_w + GAP;
    let (key, key_rows, key_column_width) = match &fig.key {
        Key::None => (None, 0, 0),
        Key::Entries(e) if e.is_empty() => (None, 0, 0),
        Key::Entries(e) => {
            let text = e.iter().map(|(l, _)| text_width(l, KEY_FONT)).max().unwrap_or(0);
            let col_w = 12 + 22 + 8 + text + 10;
            let per_col = ((grid_h - KEY_TOP - 20) / ENTRY).max(1) as usize;
            let key_cols = e.len().div_ceil(per_col);
            let key_rows = e.len().min(per_col);
            let r =
                Rect { x: kx, y: top + KEY_TOP, w: key_cols as u32 * col_w, h: (key_rows as i32 * ENTRY + 12) as u32 };
            (Some(r), key_rows, col_w)
        }
        Key::Bar { title, .. } => {
            let w = (text_width(title, KEY_FONT) + 12).max(120);
            (Some(Rect { x: kx, y: top + KEY_TOP, w, h: (grid_h - KEY_TOP - 40).max(120) as u32 }), 0, 0)
        }
    };
    let width = key.map_or(LEFT + grid_w + LEFT, |k| k.right() + LEFT);
    let height = (top + grid_h + 8).max(key.map_or(0, |k| k.bottom() + 8));
    Layout { size: (width as u32, height as u32), cells, key, key_rows, key_column_width }
}

/// The bands a colour bar over `[a, b]` is drawn in: (lower, upper, middle).
pub(super) fn bands(a: f64, b: f64) -> impl Iterator<Item = (f64, f64, f64)> {
    const STEPS: usize = 200;
    (0..STEPS).map(move |k| {
        let (y0, y1) = (a + (b - a) * k as f64 / STEPS as f64, a + (b - a) * (k + 1) as f64 / STEPS as f64);
        (y0, y1, 0.5 * (y0 + y1))
    })
}

/// A colour bar's tick at `v` on its axis (log10 of the value on a log
/// bar): three significant digits on a log bar, the axis's own otherwise.
fn bar_tick(v: f64, log: bool, axis: &Axis) -> String {
    if log {
        let x = 10f64.powf(v);
        number(format!("{x:.2e}").parse().unwrap_or(x))
    } else {
        axis.fmt(v)
    }
}

fn draw<DB: DrawingBackend>(fig: &Figure, lay: &Layout, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    titled(root, &fig.title, 20).map_err(err)?;
    if let Some(note) = &fig.note {
        root.draw(&Text::new(note.clone(), (LEFT, TITLE - 2), (FAMILY, 13).into_font().color(&BLACK.mix(0.7))))
            .map_err(err)?;
    }
    let (mut ymin, mut ymax, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    for p in &fig.panels {
        for c in &p.curves {
            for &(x, y) in &c.points {
                if y.is_finite() {
                    ymin = ymin.min(y);
                    ymax = ymax.max(y);
                }
                xmax = xmax.max(x);
            }
        }
    }
    if !(ymax >= ymin) {
        (ymin, ymax) = (-1.0, 1.0);
    }
    let pad = 0.08 * (ymax - ymin).max(1e-9);
    let (ymin, ymax) = (ymin - pad, ymax + pad);
    // Many curves in a panel are drawn thinner.
    let most = fig.panels.iter().map(|p| p.curves.len()).max().unwrap_or(0);
    let width = if most > 8 { 1 } else { 2 };
    for (panel, cell) in fig.panels.iter().zip(&lay.cells) {
        let area = root.clone().shrink((cell.x, cell.y), (cell.w, cell.h));
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, (FAMILY, 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..xmax.max(1e-9), ymin..ymax)
            .map_err(err)?;
        let (tx, ty) = (Axis::new(0.0, xmax), Axis::new(ymin, ymax));
        chart
            .configure_mesh()
            .x_label_formatter(&|v| tx.fmt(*v))
            .y_label_formatter(&|v| ty.fmt(*v))
            .x_desc(tx.label(&fig.x_label))
            .y_desc(ty.label(&fig.y_label))
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 14))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(err)?;
        chart.draw_series(LineSeries::new([(0.0, 0.0), (xmax, 0.0)], BLACK.mix(0.35).stroke_width(1))).map_err(err)?;
        for c in &panel.curves {
            chart
                .draw_series(LineSeries::new(c.points.iter().copied(), rgb(c.color).stroke_width(width)))
                .map_err(err)?;
        }
    }
    if let Some(k) = lay.key {
        match &fig.key {
            Key::Entries(entries) => {
                root.draw(&Rectangle::new([(k.x, k.y), (k.right(), k.bottom())], WHITE.filled())).map_err(err)?;
                root.draw(&Rectangle::new([(k.x, k.y), (k.right(), k.bottom())], BLACK.mix(0.4).stroke_width(1)))
                    .map_err(err)?;
                let font = (FAMILY, KEY_FONT).into_font().color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
                for (i, (label, color)) in entries.iter().enumerate() {
                    let (col, row) = ((i / lay.key_rows) as i32, (i % lay.key_rows) as i32);
                    let x = k.x + 12 + col * lay.key_column_width as i32;
                    let y = k.y + 6 + row * ENTRY + ENTRY / 2;
                    root.draw(&PathElement::new(vec![(x, y), (x + 22, y)], rgb(*color).stroke_width(2)))
                        .map_err(err)?;
                    root.draw(&Text::new(label.clone(), (x + 30, y), font.clone())).map_err(err)?;
                }
            }
            Key::Bar { title, lo, hi, log } => {
                let (a, b) = if *log { (lo.log10(), hi.log10()) } else { (*lo, *hi) };
                let (a, b) = if b > a { (a, b) } else { (a - 0.5, a + 0.5) };
                let shown = if *log { title.clone() } else { Axis::new(a, b).label(title) };
                root.draw(&Text::new(shown, (k.x, k.y), (FAMILY, KEY_FONT).into_font().color(&BLACK))).map_err(err)?;
                let area = root.clone().shrink((k.x, k.y + 24), (k.w, k.h - 24));
                let mut c = ChartBuilder::on(&area)
                    .margin_top(8)
                    .margin_bottom(8)
                    .right_y_label_area_size(k.w.saturating_sub(28))
                    .build_cartesian_2d(0.0..1.0, a..b)
                    .map_err(err)?
                    .set_secondary_coord(0.0..1.0, a..b);
                c.draw_series(bands(a, b).map(|(y0, y1, m)| {
                    Rectangle::new([(0.0, y0), (1.0, y1)], rgb(sequential((m - a) / (b - a))).filled())
                }))
                .map_err(err)?;
                let log = *log;
                let axis = Axis::new(a, b);
                c.configure_secondary_axes()
                    .y_labels(6)
                    .y_label_formatter(&|v| bar_tick(*v, log, &axis))
                    .label_style((FAMILY, 12))
                    .draw()
                    .map_err(err)?;
            }
            Key::None => {}
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// A white page with `title` in a 44 px band at the top; returns the area
/// below it.
pub(super) fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    size: u32,
) -> Result<DrawingArea<DB, Shift>, DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(44);
    top.draw(&Text::new(title.to_string(), (20, 14), (FAMILY, size).into_font().color(&BLACK)))?;
    Ok(body)
}

/// Names a drawn line in the legend, with a short stroke of its colour.
pub(super) fn line_label<'a, DB: DrawingBackend + 'a>(
    series: &mut plotters::chart::SeriesAnno<'a, DB>,
    label: &str,
    color: RGBColor,
) {
    series
        .label(label.to_string())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2)));
}

/// Draws the legend of the named series at `pos`, in a light box.
pub(super) fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    pos: SeriesLabelPosition,
    font: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(pos)
        .label_font((FAMILY, font))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
}

/// Writes a drawing of `dims` px to `path`, SVG or PNG by its extension,
/// atomically: `svg` and `png` draw on the two backends.
pub(super) fn output(
    path: &Path,
    dims: (u32, u32),
    svg: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()>,
    png: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    match Format::from_path(path) {
        Some(Format::Svg) => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, dims).into_drawing_area();
                svg(&root)?;
            }
            write_atomic(path, text.as_bytes())
        }
        Some(Format::Png) => {
            let staged = Staged::new(path);
            {
                let root = BitMapBackend::new(&staged.tmp, dims).into_drawing_area();
                png(&root).with_context(|| format!("cannot draw `{}`", path.display()))?;
            }
            staged.commit()
        }
        None => Err(anyhow!("`{}`: the plot format is chosen by the extension, .svg or .png", path.display())),
    }
}

/// Writes the figure to `path` (SVG or PNG by extension), atomically.
pub fn write(fig: &Figure, path: &Path) -> anyhow::Result<()> {
    let lay = layout(fig);
    output(path, lay.size, |root| draw(fig, &lay, root), |root| draw(fig, &lay, root))
}

/// [`write`] as `dir/stem.svg` and `dir/stem.png`.
pub fn write_svg_png(fig: &Figure, dir: &Path, stem: &str) -> anyhow::Result<()> {
    for ext in ["svg", "png"] {
        write(fig, &dir.join(format!("{stem}.{ext}")))?;
    }
    Ok(())
}
