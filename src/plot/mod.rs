//! Plots drawn from a study's result tables (`study.json`, `cases.parquet`,
//! `series.parquet`), never from the engine: a figure anyone can redraw from
//! the files alone.
//!
//! `series` builds the figure model of γ(t) curves; `render` draws a figure
//! with plotters to SVG or PNG; `charts` draws bars, scatter and histograms,
//! which `summary` builds from a sensitivity analysis or a sample's spread;
//! `map` draws a metric over two axes (regime maps), with boundaries; `fit`
//! draws a fit's data, model, residuals and profiles from its folder.

pub mod charts;
pub mod fit;
pub mod map;
pub mod optimize;
pub mod render;
pub mod series;
pub mod summary;
pub mod ticks;

/// A colour, 8-bit RGB.
pub type Rgb = (u8, u8, u8);

/// One curve: a case's γ(t) in mrad against t in s.
#[derive(Debug, Clone)]
pub struct Curve {
    pub color: Rgb,
    pub points: Vec<(f64, f64)>,
}

/// One panel of a figure (one value of the panel axes).
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub curves: Vec<Curve>,
}

/// What the colours mean, drawn beside the panels (never over them).
#[derive(Debug, Clone)]
pub enum Key {
    /// Nothing to tell apart.
    None,
    /// Named colours: a legend of `(label, colour)`.
    Entries(Vec<(String, Rgb)>),
    /// A numeric axis with many values: a colour bar from `lo` to `hi`
    /// (the sequential map of [`render::sequential`]), on a log scale when
    /// `log`.
    Bar { title: String, lo: f64, hi: f64, log: bool },
}

/// A figure: a title (and an optional note under it) over a grid of
/// panels, `columns` wide, in row-major order, and one key for all of them.
#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    pub note: Option<String>,
    pub x_label: String,
    pub y_label: String,
    pub columns: usize,
    pub panels: Vec<Panel>,
    pub key: Key,
}

/// Output formats, chosen by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Svg,
    Png,
}

impl Format {
    pub fn from_path(path: &std::path::Path) -> Option<Format> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("svg") => Some(Format::Svg),
            Some("png") => Some(Format::Png),
            _ => None,
        }
    }
}
