//! `backlash sensitivity`: Sobol' indices or Morris effects of a study's
//! results, as a table, `sensitivity.parquet` and a figure.

use std::path::PathBuf;

use clap::Args;

use super::{InputError, Outcome};
use crate::analysis::sobol_indices::Bootstrap;
use crate::plot;
use crate::results::{split, study_json, study_title};
use crate::sensitivity::{analyze_dir, to_json, to_table, write, Options};

#[derive(Args, Debug)]
pub struct SensitivityArgs {
    /// A study's results folder, from a study with a saltelli or morris sample.
    pub results_dir: PathBuf,
    /// Metrics, comma-separated.
    #[arg(long, value_name = "M,…", default_value = "abs_max,gamma_exit")]
    pub metric: String,
    /// Axes analysed separately, comma-separated (default: every grid and
    /// zip axis); the study's other axes are pooled.
    #[arg(long, value_name = "AXES")]
    pub per: Option<String>,
    /// Bootstrap resamples of the base rows (trajectories) for the confidence half-widths.
    #[arg(long, value_name = "B", default_value_t = 1000)]
    pub bootstrap: usize,
    /// Confidence level of the half-widths.
    #[arg(long, value_name = "C", default_value_t = 0.95)]
    pub confidence: f64,
    /// Seed of the bootstrap.
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// Print the rows as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &SensitivityArgs) -> anyhow::Result<Outcome> {
    if args.bootstrap < 2 {
        return Err(InputError(format!(
            "--bootstrap needs at least 2 resamples (1000 is usual), got {}",
            args.bootstrap
        ))
        .into());
    }
    let opts = Options {
        metrics: split(&args.metric),
        per: args.per.as_deref().map(split),
        bootstrap: Bootstrap { resamples: args.bootstrap, confidence: args.confidence, seed: args.seed },
    };
    let _lock = super::lock_results(&args.results_dir, "sensitivity")?;
    let analysis = analyze_dir(&args.results_dir, &opts)?;
    write(&args.results_dir, &analysis)?;
    let title = study_title(&study_json(&args.results_dir)?);
    let sheet = plot::summary::sensitivity(&analysis, &title);
    plot::charts::write_svg_png(&sheet, &args.results_dir, "sensitivity")?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&to_json(&analysis))?);
    } else {
        out!("{}", to_table(&analysis));
        let dropped: usize = analysis.rows.iter().filter(|r| r.param == analysis.params[0]).map(|r| r.n_dropped).sum();
        if dropped > 0 {
            outln!(
                "{dropped} base row(s) or trajectories dropped over all metrics for a failed case or a missing value"
            );
        }
    }
    Ok(Outcome::Ok)
}
