//! `backlash plot`: γ(t) of any study with series, or a regime map over two
//! swept axes (`--map`), from its result tables.

use std::path::PathBuf;

use clap::Args;

use super::{InputError, Outcome};
use crate::plot;
use crate::rank::Agg;

#[derive(Args, Debug)]
pub struct PlotArgs {
    /// A study's results folder (holding study.json, cases.parquet, series.parquet).
    pub results_dir: PathBuf,
    /// Color and label the curves by this axis only.
    #[arg(long, value_name = "AXIS")]
    pub color: Option<String>,
    /// Split panels by this axis (default: bore_moment when swept).
    #[arg(long, value_name = "AXIS")]
    pub panel: Option<String>,
    /// Output file, .svg or .png (default: RESULTS_DIR/plot.svg, or
    /// RESULTS_DIR/map-<X>-<Y>-<METRIC>.svg with --map).
    #[arg(short = 'o', long = "out", value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// A map of a metric over two swept axes instead of γ(t), e.g. `e,d`.
    #[arg(long, value_name = "X,Y")]
    pub map: Option<String>,
    /// The map's metric (default abs_max; initial_direction draws regions).
    #[arg(long, value_name = "M", default_value = "abs_max")]
    pub metric: String,
    /// How a map cell's cases over the other axes combine: worst, mean or best.
    #[arg(long, default_value = "worst")]
    pub agg: String,
    /// Overlay the boundary rows of this results folder (from `backlash boundary`).
    #[arg(long, value_name = "DIR")]
    pub boundary: Option<PathBuf>,
}

pub fn run(args: &PlotArgs) -> anyhow::Result<Outcome> {
    let _lock = super::lock_results(&args.results_dir, "plot")?;
    if let Some(xy) = &args.map {
        let (x, y) = xy
            .split_once(',')
            .map(|(x, y)| (x.trim().to_string(), y.trim().to_string()))
            .ok_or_else(|| InputError(format!("--map takes two axes X,Y (e.g. e,d), got `{xy}`")))?;
        let agg = Agg::parse(&args.agg).map_err(|e| InputError(e.to_string()))?;
        let out = args.out.clone().unwrap_or_else(|| args.results_dir.join(format!("map-{x}-{y}-{}.svg", args.metric)));
        if plot::Format::from_path(&out).is_none() {
            return Err(
                InputError(format!("`{}`: choose the format by the extension, .svg or .png", out.display())).into()
            );
        }
        let opts = plot::map::Options {
            x,
            y,
            metric: args.metric.clone(),
            agg,
            panel: args.panel.clone(),
            boundary: args.boundary.clone(),
        };
        let map = plot::map::build(&args.results_dir, &opts)?;
        plot::map::write(&map, &out)?;
        outln!("wrote {}", out.display());
        return Ok(Outcome::Ok);
    }
    let out = args.out.clone().unwrap_or_else(|| args.results_dir.join("plot.svg"));
    if plot::Format::from_path(&out).is_none() {
        return Err(InputError(format!("`{}`: choose the format by the extension, .svg or .png", out.display())).into());
    }
    let opts = plot::series::Options { color: args.color.clone(), panel: args.panel.clone(), title: None };
    let fig = plot::series::figure(&args.results_dir, &opts)?;
    plot::render::write(&fig, &out)?;
    outln!("wrote {}", out.display());
    Ok(Outcome::Ok)
}
