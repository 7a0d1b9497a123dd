//! `backlash optimize`: the best design within the constraints, under the
//! uncertain cases around it; the tables and figures under `DIR/<name>/`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::Outcome;
use crate::optimize::{self, plan::OptimizePlan};

#[derive(Args, Debug)]
pub struct OptimizeArgs {
    /// The optimisation file (JSON; `backlash schema --optimize` prints its schema).
    pub file: PathBuf,
    /// Parent folder of the results; they go to DIR/<name>/.
    #[arg(short = 'o', long = "out", value_name = "DIR", default_value = "results")]
    pub out: PathBuf,
    /// Print the optimum.json object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

pub fn run(args: &OptimizeArgs) -> anyhow::Result<Outcome> {
    let plan = OptimizePlan::from_file(&args.file)?;
    let jobs = super::run::jobs(args.jobs)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let dir = args.out.join(&plan.name);
    let _lock = crate::output::lock::FolderLock::acquire(&dir, &format!("optimize `{}`", plan.name))?;
    let started = Instant::now();
    let report = pool.install(|| optimize::run(&plan))?;
    let wall = started.elapsed().as_secs_f64();
    optimize::write(&report, &plan, &dir)?;
    crate::plot::optimize::write_figures(&dir)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report.json())?);
    } else {
        outln!(
            "optimize {}: {} variables, {} uncertain cases a design, {} starts, {:.2} s on {jobs} thread(s) ({:.0} evaluations/s)",
            plan.name,
            plan.variables.len(),
            plan.cases.n_cases,
            plan.starts,
            wall,
            report.evaluations as f64 / wall,
        );
        out!("{}", report.text(&plan));
        let extra = if plan.variables.len() == 2 && plan.landscape >= 2 { ", landscape.parquet" } else { "" };
        outln!(
            "wrote {} (optimum.json, optimal_gun.json, optimum_study.json, history.parquet{extra}, optimize.svg, optimize.png)",
            dir.display()
        );
    }
    if report.feasible {
        Ok(Outcome::Ok)
    } else {
        if !args.json {
            eprintln!("optimize: no design satisfies every constraint (exit 3); the least violating one is reported");
        }
        Ok(Outcome::CaseFailed)
    }
}
