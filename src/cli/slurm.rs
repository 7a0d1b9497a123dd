//! `backlash slurm`: a study as a Slurm job array plus a merge job.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::{InputError, Outcome};
use crate::slurm::{submit, Job};
use crate::study::Plan;

#[derive(Args, Debug)]
pub struct SlurmArgs {
    /// The study file (JSON).
    pub study: PathBuf,
    /// Number of shards (array tasks).
    #[arg(long, value_name = "N")]
    pub shards: u64,
    /// Parent directory of the results, on a filesystem all nodes share.
    #[arg(short = 'o', long = "out", value_name = "DIR", default_value = "results")]
    pub out: PathBuf,
    /// Slurm partition.
    #[arg(long, value_name = "P")]
    pub partition: Option<String>,
    /// Time limit of each task (Slurm's format, e.g. 1:00:00).
    #[arg(long, value_name = "T")]
    pub time: Option<String>,
    /// CPUs per array task; each task runs with as many worker threads.
    #[arg(long, value_name = "C")]
    pub cpus_per_task: Option<u32>,
    /// Submit both scripts with sbatch (the merge after the array succeeds).
    #[arg(long)]
    pub submit: bool,
}

pub fn run(args: &SlurmArgs) -> anyhow::Result<Outcome> {
    let plan = Plan::from_file(&args.study)?;
    if args.shards == 0 || args.shards > plan.n_cases.max(1) {
        return Err(InputError(format!(
            "--shards must be between 1 and the study's {} cases, got {}",
            plan.n_cases, args.shards
        ))
        .into());
    }
    if args.cpus_per_task == Some(0) {
        return Err(InputError("--cpus-per-task must be ≥ 1".into()).into());
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create `{}`", args.out.display()))?;
    if args.out.canonicalize().is_ok_and(|p| p.starts_with("/tmp")) {
        eprintln!(
            "warning: `{}` is under /tmp, which is local to each node on most clusters: the array's tasks \
             and the merge must all see the results folder (use a shared filesystem, e.g. under your home or \
             project space), unless this is a single-node cluster",
            args.out.display()
        );
    }
    let abs = |p: &PathBuf| p.canonicalize().with_context(|| format!("cannot resolve `{}`", p.display()));
    let job = Job {
        exe: std::env::current_exe().context("cannot tell where this backlash binary is")?,
        study: abs(&args.study)?,
        name: plan.name.clone(),
        out: abs(&args.out)?,
        shards: args.shards,
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus_per_task: args.cpus_per_task,
    };
    let (array, merge) = job.write()?;
    outln!("wrote {} ({} tasks) and {}", array.display(), args.shards, merge.display());
    if args.submit {
        let (a, m) = submit(&array, &merge)?;
        outln!("submitted array job {a} and merge job {m} (runs after every task of {a} succeeds)");
        outln!("array {a}");
        outln!("merge {m}");
    }
    Ok(Outcome::Ok)
}
