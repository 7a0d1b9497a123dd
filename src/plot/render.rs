//! Drawing a [`Figure`] with plotters. Text uses DejaVu Sans compiled into
//! the binary, so PNGs render the same on a headless machine without fonts.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Context};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Figure, Format};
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

/// Width of the image for a figure with `panels` panels, px.
fn size(panels: usize) -> (u32, u32) {
    (560 * panels.max(1) as u32 + 40, 520)
}

fn draw<DB: DrawingBackend>(fig: &Figure, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    let body = titled(root, &fig.title, 20).map_err(err)?;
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
    let pad = 0.08 * (ymax - ymin).max(1e-9);
    let (ymin, ymax) = (ymin - pad, ymax + pad);
    let areas = body.split_evenly((1, fig.panels.len().max(1)));
    for (panel, area) in fig.panels.iter().zip(areas.iter()) {
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, (FAMILY, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..xmax.max(1e-9), ymin..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(fig.x_label.as_str())
            .y_desc(fig.y_label.as_str())
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 14))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(err)?;
        chart.draw_series(LineSeries::new([(0.0, 0.0), (xmax, 0.0)], BLACK.mix(0.35).stroke_width(1))).map_err(err)?;
        for c in &panel.curves {
            let color = PALETTE[c.color % PALETTE.len()];
            let series =
                chart.draw_series(LineSeries::new(c.points.iter().copied(), color.stroke_width(2))).map_err(err)?;
            if !c.label.is_empty() {
                line_label(series, &c.label, color);
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, 13).map_err(err)?;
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
    register_font();
    output(path, size(fig.panels.len()), |root| draw(fig, root), |root| draw(fig, root))
}
