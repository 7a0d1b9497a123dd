//! `backlash plot`: γ(t) of any study with series, from its result tables.

use std::path::PathBuf;

use clap::Args;

use super::Outcome;
use crate::plot;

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
    /// Output file, .svg or .png (default: RESULTS_DIR/plot.svg).
    #[arg(short = 'o', long = "out", value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &PlotArgs) -> anyhow::Result<Outcome> {
    let out = args.out.clone().unwrap_or_else(|| args.results_dir.join("plot.svg"));
    if plot::Format::from_path(&out).is_none() {
        anyhow::bail!("`{}`: choose the format by the extension, .svg or .png", out.display());
    }
    let opts = plot::series::Options { color: args.color.clone(), panel: args.panel.clone(), title: None };
    let fig = plot::series::figure(&args.results_dir, &opts)?;
    plot::render::write(&fig, &out)?;
    println!("wrote {}", out.display());
    Ok(Outcome::Ok)
}
