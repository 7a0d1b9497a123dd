//! `backlash reproduce`: the paper's Figures 2-6, their claims and REPORT.md.

use std::path::PathBuf;

use clap::Args;

use super::Outcome;
use crate::reproduce::{self, Options};

#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// Where the studies' results, the figures and REPORT.md go.
    #[arg(short = 'o', long = "out", value_name = "DIR", default_value = "results")]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<Outcome> {
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1);
    let opts = Options { out_dir: args.out.clone(), jobs, progress: !args.quiet };
    let layouts = reproduce::layouts_section(&opts)?;
    let sensitivity = reproduce::sensitivity_section(&opts)?;
    let tolerances = reproduce::tolerances_section(&opts)?;
    let (maps, f5b) = reproduce::maps_section(&opts)?;
    let clearance = reproduce::clearance_section(&opts)?;
    let calibration = reproduce::calibration_section(&opts)?;
    let optimum = reproduce::optimum_section(&opts)?;
    let charge = reproduce::charge_section(&opts)?;
    let firing = reproduce::firing_section(&opts)?;
    let sections = [layouts, sensitivity, tolerances, maps, clearance, calibration, optimum, charge, firing];
    let r = reproduce::reproduce(&opts, &sections, &[(5, f5b)])?;
    for (study, verdicts) in &r.verdicts {
        outln!("{study}");
        out!("{}", super::run::verdict_lines(verdicts));
    }
    outln!("wrote {} and fig2-fig6 (.svg, .png) in {}", r.report.display(), args.out.display());
    Ok(Outcome::Ok)
}
