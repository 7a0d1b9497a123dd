//! Running a planned study: cases in parallel on a rayon pool, in chunks so
//! memory stays bounded whatever the number of cases, each chunk handed to a
//! writer thread that appends it to the Parquet tables as a row group while
//! the next chunk computes.
//!
//! Results are identical whatever the number of jobs: each case is solved
//! independently and chunks are written in case order.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
use rayon::prelude::*;

use crate::expect::{evaluate, write_expectations, Table, Verdict};
use crate::gun::Gun;
use crate::model::group::{kinematic_key, Group, KinematicKey};
use crate::model::{GAMMA, GAMMA_DOT};
use crate::output::parquet::{read, CaseRow, CasesWriter, Metadata, SeriesRows, SeriesWriter};
use crate::output::write_atomic;
use crate::reductions::group::simulate_group;
use crate::reductions::{simulate, Reductions};
use crate::series::{GroupSampler, Sampler};
use crate::solve::group::GroupObserver;
use crate::solve::{Observer, Simulation};
use crate::study::{Case, Plan};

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

/// Solves one case alone: its row, and its sampled series when `dt` is
/// given. (Studies run by [`solve_cases`]; this is the single-case path.)
pub fn solve_case(plan: &Plan, id: u64, dt: Option<f64>) -> (CaseRow, SeriesRows) {
    let case = plan.case(id);
    let (outcome, mut series) = match &case.gun {
        // The plan validated every case; this is defensive.
        Err(e) => (Err(e.to_string()), SeriesRows::default()),
        Ok(gun) => solve_single(gun, &plan.sim, dt),
    };
    series.case_id = vec![id; series.t.len()];
    (CaseRow { id, values: case.values, outcome }, series)
}

/// One case on the single-case path (a group of one gives the same bits,
/// slower): its outcome and series (without case ids; empty if it failed).
fn solve_single(gun: &Gun, sim: &Simulation, dt: Option<f64>) -> (Result<Reductions, String>, SeriesRows) {
    let mut series = SeriesRows::default();
    let result = match dt {
        Some(dt) => {
            let mut sampler = Sampler::new(dt, |p| {
                series.t.push(p.t);
                series.gamma.push(p.y[GAMMA]);
                series.gamma_dot.push(p.y[GAMMA_DOT]);
            });
            let mut extra: [&mut dyn Observer; 1] = [&mut sampler];
            simulate(gun, sim, &mut extra)
        }
        None => simulate(gun, sim, &mut []),
    };
    match result {
        Ok(r) => (Ok(r.reductions), series),
        // A failed case's partial series would only mislead.
        Err(e) => (Err(e.to_string()), SeriesRows::default()),
    }
}

/// Most cases integrated as one group. The group's stages take about 270
/// bytes a case (110 kB for 256, inside the 2 MB L2 of this machine's cores);
/// larger groups spread the per-step costs (kinematics, step control, the
/// subset dense output's set-up) over more cases. Measured: 256 and 512
/// equally fastest of 16-1024 (BENCHMARKS.md).
pub const GROUP_LANES: usize = 256;

/// Solves one group of cases that share their kinematics, in case order:
/// each case's outcome and sampled series. If the group cannot be solved as
/// a whole (one case's J reaches zero, say), each case is solved alone, so a
/// failed case is reported with its own reason and never takes others down.
fn solve_group(guns: &[&Gun], sim: &Simulation, dt: Option<f64>) -> Vec<(Result<Reductions, String>, SeriesRows)> {
    if guns.len() == 1 {
        return vec![solve_single(guns[0], sim, dt)];
    }
    let group = Group::new(guns);
    let mut series: Vec<SeriesRows> = vec![SeriesRows::default(); guns.len()];
    let result = match dt {
        Some(dt) => {
            let mut sampler = GroupSampler::new(dt, |l, t, g, gd| {
                let s = &mut series[l];
                s.t.push(t);
                s.gamma.push(g);
                s.gamma_dot.push(gd);
            });
            let mut extra: [&mut dyn GroupObserver; 1] = [&mut sampler];
            simulate_group(&group, sim, &mut extra)
        }
        None => simulate_group(&group, sim, &mut []),
    };
    match result {
        Ok((reductions, _)) => reductions.into_iter().map(Ok).zip(series).collect(),
        // One case failed the group: each alone, so it fails with its own
        // reason and the others are solved.
        Err(_) => guns.iter().map(|g| solve_single(g, sim, dt)).collect(),
    }
}

/// The valid cases grouped by kinematic key, groups in order of their first
/// case and cases in order. Runs of equal keys (the usual study, where no
/// kinematic field varies fastest) cost one comparison a case, not a hash.
fn group_by_key(keys: &[Option<KinematicKey>]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut index: HashMap<&KinematicKey, usize> = HashMap::new();
    let mut last: Option<(&KinematicKey, usize)> = None;
    for (i, key) in keys.iter().enumerate() {
        let Some(key) = key else { continue };
        let g = match last {
            Some((k, g)) if k == key => g,
            _ => *index.entry(key).or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            }),
        };
        groups[g].push(i);
        last = Some((key, g));
    }
    groups
}

/// Solves cases `ids` of `plan` (on the current rayon pool) and returns their
/// rows and series in the order given. Cases that share their kinematics
/// ([`kinematic_key`]) are solved together in groups of at most
/// [`GROUP_LANES`]; `progress` is told of each group as it finishes.
pub fn solve_cases(
    plan: &Plan,
    ids: std::ops::Range<u64>,
    dt: Option<f64>,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<(CaseRow, SeriesRows)> {
    let cases: Vec<Case> = ids.into_par_iter().map(|id| plan.case(id)).collect();
    let keys: Vec<Option<KinematicKey>> = cases.par_iter().map(|c| c.gun.as_ref().ok().map(kinematic_key)).collect();
    let groups = group_by_key(&keys);
    let pieces: Vec<&[usize]> = groups.iter().flat_map(|g| g.chunks(GROUP_LANES)).collect();
    let solved: Vec<Vec<(Result<Reductions, String>, SeriesRows)>> = pieces
        .par_iter()
        .map(|piece| {
            let guns: Vec<&Gun> = piece.iter().map(|&i| cases[i].gun.as_ref().expect("valid case")).collect();
            let out = solve_group(&guns, &plan.sim, dt);
            progress(piece.len() as u64);
            out
        })
        .collect();
    let mut outcomes: Vec<Option<(Result<Reductions, String>, SeriesRows)>> = (0..cases.len()).map(|_| None).collect();
    for (piece, results) in pieces.iter().zip(solved) {
        for (&i, r) in piece.iter().zip(results) {
            outcomes[i] = Some(r);
        }
    }
    // Assembled in parallel too: on 2 cores a sequential tail per chunk
    // showed as one worker busier than the other.
    cases
        .into_par_iter()
        .zip(outcomes)
        .map(|(case, solved)| {
            // A failed case comes with no series (`solve_single`).
            let (outcome, mut series) = match (solved, &case.gun) {
                (Some(r), _) => r,
                // The plan validated every case; this is defensive.
                (None, Err(e)) => {
                    progress(1);
                    (Err(e.to_string()), SeriesRows::default())
                }
                (None, Ok(_)) => unreachable!("every valid case is in a group"),
            };
            series.case_id = vec![case.id; series.t.len()];
            (CaseRow { id: case.id, values: case.values, outcome }, series)
        })
        .collect()
}

fn pool(jobs: usize) -> anyhow::Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new().num_threads(jobs.max(1)).build().context("cannot start the worker threads")
}

/// Estimated wall time of the whole study, s: up to four runs of one
/// group's worth of consecutive cases spread over the plan (so they group as
/// the run groups them), solved the way the run solves them on one thread,
/// scaled to the study and `jobs`.
pub fn estimate(plan: &Plan, jobs: usize) -> (f64, u64) {
    let n = plan.n_cases;
    let block = (GROUP_LANES as u64).min(n);
    let blocks = n.checked_div(block).unwrap_or(0).min(4);
    let ranges: Vec<std::ops::Range<u64>> = (0..blocks)
        .map(|b| {
            let first = if blocks <= 1 { 0 } else { b * (n - block) / (blocks - 1) };
            first..first + block
        })
        .collect();
    let sample: u64 = ranges.iter().map(|r| r.end - r.start).sum();
    let one = match pool(1) {
        Ok(p) => p,
        Err(_) => return (f64::NAN, 0),
    };
    let start = Instant::now();
    one.install(|| {
        for r in &ranges {
            std::hint::black_box(solve_cases(plan, r.clone(), plan.series_dt, &|_| {}));
        }
    });
    let per_case = start.elapsed().as_secs_f64() / sample.max(1) as f64;
    (per_case * n as f64 / jobs.max(1) as f64, sample)
}

fn progress_bar(n: u64, show: bool) -> ProgressBar {
    if !show || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("{elapsed_precise} {wide_bar} {human_pos}/{human_len} cases {rate} ETA {eta}")
    {
        // Whole cases per second with thousands separators (indicatif's own
        // `per_sec` prints `14,701.4485/s`).
        bar.set_style(style.with_key("rate", |s: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = write!(w, "{}/s", thousands(s.per_sec()));
        }));
    }
    bar
}

/// `x` rounded to a whole number, with `,` between thousands.
pub fn thousands(x: f64) -> String {
    if !x.is_finite() {
        return "-".into();
    }
    let digits = format!("{:.0}", x.abs());
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    if x < -0.5 {
        out.insert(0, '-');
    }
    out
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
            let results = workers.install(|| solve_cases(plan, first..last, plan.series_dt, &|n| bar.inc(n)));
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
    let mut rows = Vec::with_capacity(plan.n_cases as usize);
    let mut first = 0;
    while first < plan.n_cases {
        let last = (first + CHUNK).min(plan.n_cases);
        rows.extend(workers.install(|| solve_cases(plan, first..last, None, &|_| {})).into_iter().map(|(r, _)| r));
        first = last;
    }
    Ok(rows)
}
