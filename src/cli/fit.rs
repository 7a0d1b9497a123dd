//! `backlash fit`: a gun calibrated to firing-trial records, with its
//! uncertainty; the tables and figures under `DIR/<name>/`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::Outcome;
use crate::fit::{self, plan::FitPlan};

#[derive(Args, Debug)]
pub struct FitArgs {
    /// The fit file (JSON; `backlash schema --fit` prints its schema).
    pub fit: PathBuf,
    /// Parent folder of the results; they go to DIR/<name>/.
    #[arg(short = 'o', long = "out", value_name = "DIR", default_value = "results")]
    pub out: PathBuf,
    /// Also compute profile-likelihood intervals (and profiles.svg).
    #[arg(long)]
    pub profile: bool,
    /// Print the fit.json object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

pub fn run(args: &FitArgs) -> anyhow::Result<Outcome> {
    let plan = FitPlan::from_file(&args.fit)?;
    let jobs = super::run::jobs(args.jobs)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let dir = args.out.join(&plan.name);
    let _lock = crate::output::lock::FolderLock::acquire(&dir, &format!("fit `{}`", plan.name))?;
    let started = Instant::now();
    let report = pool.install(|| fit::run(&plan, &fit::FitOptions { profile: args.profile }))?;
    let wall = started.elapsed().as_secs_f64();
    fit::write(&report, &dir)?;
    crate::plot::fit::write_figures(&dir, args.profile)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report.json())?);
    } else {
        outln!(
            "fit {}: {} parameters to {} residuals ({} datasets), {} starts, {:.2} s on {jobs} thread(s)",
            plan.name,
            plan.params.len(),
            plan.residual_count(),
            plan.datasets.len(),
            plan.multistart,
            wall
        );
        out!("{}", report.text());
        let figures = if args.profile { "fit.svg, fit.png, profiles.svg" } else { "fit.svg, fit.png" };
        outln!("wrote {} (fit.json, fitted_gun.json, residuals.parquet, {figures})", dir.display());
    }
    if report.ok() {
        Ok(Outcome::Ok)
    } else {
        if !args.json {
            eprintln!(
                "{}",
                if report.converged {
                    "fit: a parameter ended at a bound (exit 3); the tables are written and say so"
                } else {
                    "fit: no start converged (exit 3); the tables are written and say so"
                }
            );
        }
        Ok(Outcome::CaseFailed)
    }
}
