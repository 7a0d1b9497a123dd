//! Running a planned study: cases in parallel on a rayon pool, in chunks so
//! memory stays bounded whatever the number of cases, each chunk handed to a
//! writer thread that appends it to the Parquet tables as a row group while
//! the next chunk computes.
//!
//! Results are identical whatever the number of jobs: each case is solved
//! independently and chunks are written in case order.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::expect::{evaluate, write_expectations, Table, Verdict};
use crate::model::{GAMMA, GAMMA_DOT};
use crate::output::parquet::{read, CaseRow, CasesWriter, Metadata, SeriesRows, SeriesWriter};
use crate::output::write_atomic;
use crate::reductions::simulate;
use crate::series::Sampler;
use crate::solve::Observer;
use crate::study::Plan;

/// Cases per chunk (one Parquet row group) without series.
const CHUNK: u64 = 8192;
/// Series rows per chunk, which bounds the chunk when series are asked for.
const SERIES_ROWS_PER_CHUNK: u64 = 1 << 20;

#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Parent directory; results go to `out_dir/<study name>/`.
    pub out_dir: PathBuf,
    /// Worker threads (≥ 1).
    pub jobs: usize,
    /// Show a progress bar on stderr (only drawn on a terminal).
    pub progress: bool,
}

#[derive(Debug, Clone)]
pub struct Summary {
    pub dir: PathBuf,
    pub ok: u64,
    pub failed: u64,
    pub wall_seconds: f64,
    /// Verdicts of the study's expectations (empty without `expect`).
    pub verdicts: Vec<Verdict>,
}

impl Summary {
    pub fn cases_per_second(&self) -> f64 {
        (self.ok + self.failed) as f64 / self.wall_seconds
    }
}

/// Solves one case: its row, and its sampled series when `dt` is given.
pub fn solve_case(plan: &Plan, id: u64, dt: Option<f64>) -> (CaseRow, SeriesRows) {
    let case = plan.case(id);
    let mut series = SeriesRows::default();
    let outcome = match &case.gun {
        // The plan validated every case; this is defensive.
        Err(e) => Err(e.to_string()),
        Ok(gun) => {
            let result = match dt {
                Some(dt) => {
                    let mut sampler = Sampler::new(dt, |p| {
                        series.case_id.push(id);
                        series.t.push(p.t);
                        series.gamma.push(p.y[GAMMA]);
                        series.gamma_dot.push(p.y[GAMMA_DOT]);
                    });
                    let mut extra: [&mut dyn Observer; 1] = [&mut sampler];
                    simulate(gun, &plan.sim, &mut extra)
                }
                None => simulate(gun, &plan.sim, &mut []),
            };
            result.map(|r| r.reductions).map_err(|e| e.to_string())
        }
    };
    if outcome.is_err() {
        // A failed case's partial series would only mislead.
        series = SeriesRows::default();
    }
    (CaseRow { id, values: case.values, outcome }, series)
}

fn pool(jobs: usize) -> anyhow::Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new().num_threads(jobs.max(1)).build().context("cannot start the worker threads")
}

/// Estimated wall time of the whole study, s, from a sample of up to 64
/// cases spread over the plan, solved on one thread.
pub fn estimate(plan: &Plan, jobs: usize) -> (f64, u64) {
    let n = plan.n_cases;
    let sample = n.min(64);
    let start = Instant::now();
    for i in 0..sample {
        let id = if sample <= 1 { 0 } else { i * (n - 1) / (sample - 1) };
        std::hint::black_box(solve_case(plan, id, plan.series_dt));
    }
    let per_case = start.elapsed().as_secs_f64() / sample.max(1) as f64;
    (per_case * n as f64 / jobs.max(1) as f64, sample)
}

fn progress_bar(n: u64, show: bool) -> ProgressBar {
    if !show || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("{elapsed_precise} {wide_bar} {human_pos}/{human_len} cases {per_sec} ETA {eta}")
    {
        bar.set_style(style);
    }
    bar
}

/// One chunk of results on its way to the writer thread.
type Batch = (Vec<CaseRow>, SeriesRows);

/// Runs every case of `plan`, writing `cases.parquet`, `series.parquet`
/// (when asked) and `study.json` into `out_dir/<name>/`.
pub fn run(plan: &Plan, opts: &RunOptions) -> anyhow::Result<Summary> {
    let dir = opts.out_dir.join(&plan.name);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
    let meta = Metadata {
        study_json: serde_json::to_string(&plan.resolved)?,
        variants_json: serde_json::to_string(&plan.resolved["variants"])?,
    };
    let series_path = dir.join("series.parquet");
    let cases = CasesWriter::create(&dir.join("cases.parquet"), &plan.columns, &meta)?;
    let series = match plan.series_dt {
        Some(_) => Some(SeriesWriter::create(&series_path, &meta)?),
        None => None,
    };
    let chunk = match plan.series_dt {
        Some(dt) => {
            let per_case = (plan.sim.t_end / dt).floor() as u64 + 1;
            (SERIES_ROWS_PER_CHUNK / per_case).clamp(1, CHUNK)
        }
        None => CHUNK,
    };

    let bar = progress_bar(plan.n_cases, opts.progress);
    let start = Instant::now();
    let workers = pool(opts.jobs)?;
    let (tx, rx) = mpsc::sync_channel::<Batch>(1);
    let (ok, failed) = std::thread::scope(|scope| -> anyhow::Result<(u64, u64)> {
        let writer = scope.spawn(move || -> anyhow::Result<(u64, u64)> {
            let (mut cases, mut series) = (cases, series);
            let (mut ok, mut failed) = (0u64, 0u64);
            for (rows, mut srows) in rx {
                for r in &rows {
                    if r.outcome.is_ok() {
                        ok += 1;
                    } else {
                        failed += 1;
                    }
                }
                cases.write(&rows)?;
                if let Some(s) = series.as_mut() {
                    s.write(&std::mem::take(&mut srows))?;
                }
            }
            cases.finish()?;
            if let Some(s) = series {
                s.finish()?;
            }
            Ok((ok, failed))
        });
        let mut first = 0;
        let mut send_failed = false;
        while first < plan.n_cases {
            let last = (first + chunk).min(plan.n_cases);
            let results: Vec<(CaseRow, SeriesRows)> = workers.install(|| {
                (first..last)
                    .into_par_iter()
                    .map(|id| {
                        let r = solve_case(plan, id, plan.series_dt);
                        bar.inc(1);
                        r
                    })
                    .collect()
            });
            let mut srows = SeriesRows::default();
            let rows = results
                .into_iter()
                .map(|(row, mut s)| {
                    srows.append(&mut s);
                    row
                })
                .collect();
            if tx.send((rows, srows)).is_err() {
                // The writer stopped on an error; it is reported below.
                send_failed = true;
                break;
            }
            first = last;
        }
        drop(tx);
        let counts = writer.join().map_err(|_| anyhow::anyhow!("the writer thread panicked"))??;
        anyhow::ensure!(!send_failed, "the writer stopped early");
        Ok(counts)
    })?;
    bar.finish_and_clear();
    let wall_seconds = start.elapsed().as_secs_f64();
    let expectations_path = dir.join("expectations.parquet");
    let verdicts = if plan.claims.is_empty() {
        Vec::new()
    } else {
        // Claims are judged from the table as written, like any reader would.
        let table = Table::from_frame(&read(&dir.join("cases.parquet"))?, &plan.axis_names())?;
        let verdicts = evaluate(&plan.claims, &table);
        write_expectations(&expectations_path, &verdicts, &plan.columns, &meta)?;
        verdicts
    };
    // Tables from an earlier run of the same study that this run did not
    // write would not match it.
    for (stale, written) in [(&series_path, plan.series_dt.is_some()), (&expectations_path, !plan.claims.is_empty())] {
        if !written && stale.exists() {
            std::fs::remove_file(stale).with_context(|| format!("cannot remove stale `{}`", stale.display()))?;
        }
    }
    write_atomic(&dir.join("study.json"), serde_json::to_string_pretty(&plan.resolved)?.as_bytes())?;
    Ok(Summary { dir, ok, failed, wall_seconds, verdicts })
}

/// Solves every case of a small plan in memory (no files, no series) and
/// returns the rows in case order: for quick what-if evaluations of claims.
pub fn run_in_memory(plan: &Plan, jobs: usize) -> anyhow::Result<Vec<CaseRow>> {
    let workers = pool(jobs)?;
    Ok(workers.install(|| (0..plan.n_cases).into_par_iter().map(|id| solve_case(plan, id, None).0).collect()))
}
