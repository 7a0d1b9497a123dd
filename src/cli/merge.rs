//! `backlash merge`: join a study's shards into its tables.

use std::path::PathBuf;

use clap::Args;

use super::Outcome;
use crate::merge::merge;

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The study's results folder, DIR/<name>, holding shards/<I>-of-<N>/.
    pub results_dir: PathBuf,
    /// Exit 4 when any claim of the study does not hold (or cannot be
    /// judged), printing the failing verdicts last, as `run --check`.
    #[arg(long)]
    pub check: bool,
}

pub fn run(args: &MergeArgs) -> anyhow::Result<Outcome> {
    let m = merge(&args.results_dir)?;
    outln!(
        "merged {} shards: {} cases ({} ok, {} failed), {} series rows in {:.3} s ({} cases/s{}) -> {}",
        m.shards,
        m.rows,
        m.ok,
        m.failed,
        m.series_rows,
        m.seconds,
        crate::runner::thousands(m.rows as f64 / m.seconds.max(1e-9)),
        if m.series_rows > 0 {
            format!(", {} series rows/s", crate::runner::thousands(m.series_rows as f64 / m.seconds.max(1e-9)))
        } else {
            String::new()
        },
        args.results_dir.display()
    );
    out!("{}", super::run::verdict_lines(&m.verdicts));
    let outcome = if m.failed > 0 { Outcome::CaseFailed } else { Outcome::Ok };
    Ok(if args.check { super::run::check_claims(&m.verdicts, outcome) } else { outcome })
}
