//! `backlash boundary`: where along a grid axis a result changes.

use std::path::PathBuf;

use clap::Args;

use super::{InputError, Outcome};
use crate::boundary::{find, to_json, to_table, write, Options};
use crate::study::Plan;

#[derive(Args, Debug)]
pub struct BoundaryArgs {
    /// The study file (JSON).
    pub study: PathBuf,
    /// The grid axis to search along; its values are the scan points.
    #[arg(long, value_name = "FIELD")]
    pub axis: String,
    /// The result column (`initial_direction` by default: where the
    /// vibration's direction reverses).
    #[arg(long, value_name = "M", default_value = "initial_direction")]
    pub metric: String,
    /// For a continuous metric: the level whose crossing to find (SI units, angles in rad).
    #[arg(long, value_name = "L")]
    pub level: Option<f64>,
    /// Stop when the bracket is narrower than this (default 1e-9 of the axis's span).
    #[arg(long, value_name = "T")]
    pub tol: Option<f64>,
    /// Parent directory of the results; boundary.parquet goes to DIR/<name>/.
    #[arg(short = 'o', long = "out", value_name = "DIR", default_value = "results")]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print the rows as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &BoundaryArgs) -> anyhow::Result<Outcome> {
    let plan = Plan::from_file(&args.study)?;
    let opts = Options { axis: args.axis.clone(), metric: args.metric.clone(), level: args.level, tol: args.tol };
    let jobs = match args.jobs {
        Some(0) => return Err(InputError("--jobs must be ≥ 1".into()).into()),
        Some(n) => n,
        None => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let _lock = crate::output::lock::FolderLock::acquire(
        &args.out.join(&plan.name),
        &format!("boundary of study `{}`", plan.name),
    )?;
    let rows = pool.install(|| find(&plan, &opts))?;
    let replaced = args.out.join(&plan.name).join("boundary.parquet").exists();
    let path = write(&plan, &args.out, &rows)?;
    if replaced {
        eprintln!(
            "note: {} replaced the boundary table that was there (one per study: the last `boundary` run's)",
            path.display()
        );
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&to_json(&rows))?);
    } else {
        out!("{}", to_table(&rows));
        outln!("-> {}", path.display());
    }
    let failed = rows.iter().filter(|r| r.error.is_some()).count();
    if failed > 0 {
        eprintln!("{failed} row(s) with a failed solve: see their `error`");
        return Ok(Outcome::CaseFailed);
    }
    Ok(Outcome::Ok)
}
