//! `backlash stats`: the spread of a study's results, the share breaking
//! each limit, as a table, `stats.parquet` and a figure.

use std::path::PathBuf;

use clap::Args;

use super::{InputError, Outcome};
use crate::plot;
use crate::results::{split, study_json, study_title};
use crate::statistics::{notes, summarize_dir, to_json, to_table, write, Limit, Options};

#[derive(Args, Debug)]
pub struct StatsArgs {
    /// A study's results folder.
    pub results_dir: PathBuf,
    /// Metrics, comma-separated.
    #[arg(long, value_name = "M,…", default_value = "abs_max,gamma_exit")]
    pub metric: String,
    /// Axes summarised separately, comma-separated (default: every grid and
    /// zip axis of a sampled study; for a study without a sample, its option
    /// axes, the numeric axes pooled; '' pools every axis).
    #[arg(long, value_name = "AXES")]
    pub per: Option<String>,
    /// Quantiles, comma-separated, in [0, 1].
    #[arg(long, value_name = "Q,…", default_value = "0.01,0.05,0.5,0.95,0.99")]
    pub quantiles: String,
    /// A limit every case should keep, e.g. 'abs_max<=2e-3' (also <, >=, >;
    /// |m| for a magnitude; SI units, angles in rad). Repeatable.
    #[arg(long = "limit", value_name = "EXPR")]
    pub limits: Vec<String>,
    /// Confidence level of the intervals: σ and PE (chi-square) and the
    /// limit-break shares (Wilson).
    #[arg(long, value_name = "C", default_value_t = 0.95)]
    pub confidence: f64,
    /// A range R in metres: the angle metrics' σ and PE also as σ·R and
    /// PE·R, metres at that range (the columns sd_at_range, pe_at_range).
    #[arg(long, value_name = "METRES")]
    pub range: Option<f64>,
    /// Print the rows as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &StatsArgs) -> anyhow::Result<Outcome> {
    let quantiles = split(&args.quantiles)
        .iter()
        .map(|q| q.parse::<f64>().map_err(|_| InputError(format!("--quantiles: `{q}` is not a number (e.g. 0.05)"))))
        .collect::<Result<Vec<f64>, _>>()?;
    let limits = args.limits.iter().map(|l| Limit::parse(l)).collect::<anyhow::Result<Vec<_>>>()?;
    let opts = Options {
        metrics: split(&args.metric),
        per: args.per.as_deref().map(split),
        quantiles,
        limits,
        confidence: args.confidence,
        range: args.range,
    };
    let _lock = super::lock_results(&args.results_dir, "stats")?;
    let summary = summarize_dir(&args.results_dir, &opts)?;
    write(&args.results_dir, &summary)?;
    for n in notes(&summary) {
        eprintln!("note: {n}");
    }
    let title = study_title(&study_json(&args.results_dir)?);
    let sheet = plot::summary::spread(&summary, &title, &opts.limits);
    plot::charts::write_svg_png(&sheet, &args.results_dir, "stats")?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&to_json(&summary))?);
    } else {
        out!("{}", to_table(&summary));
    }
    Ok(Outcome::Ok)
}
