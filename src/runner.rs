//! Running a planned study: cases in parallel on a rayon pool, in chunks so
//! memory stays bounded whatever the number of cases, each chunk handed to a
//! writer thread that appends it to the Parquet tables as a row group while
//! the next chunk computes. A chunk's cases are grouped by their kinematics
//! and cut into groups of cases that respond alike ([`lane_order`]); the
//! next chunk is made ready so while one is solved.
//!
//! Results are identical whatever the number of jobs or shards: a case's
//! group depends only on the cases of its chunk, and chunks are written in
//! case order.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, OnceLock};
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
use rayon::prelude::*;

use crate::expect::{evaluate, write_expectations, Table, Verdict};
use crate::gun::Gun;
use crate::model::group::{kinematic_key, lane_order, same_kinematics, Group, KinematicKey};
use crate::model::{ensemble, Model, GAMMA, GAMMA_DOT};
use crate::output::assemble::Assembler;
use crate::output::parquet::{
    cases_frame, empty_cases, empty_series, ids_and_status, read, series_frame, CaseRow, Metadata, SeriesRows,
};
use crate::reductions::group::reduce_group;
use crate::reductions::{simulate, Reducer, Reductions};
use crate::series::{GroupSampler, Sampler};
use crate::solve::ensemble::run_ensemble;
use crate::solve::group::GroupObserver;
use crate::solve::{CaseError, Observer, Run, Simulation};
use crate::study::{Case, Plan, Shard};

pub mod accuracy;
pub mod pause;
pub mod store;

use polars::prelude::DataFrame;
use store::{Start, Work};

/// Cases per chunk (one Parquet row group) without series.
const CHUNK: u64 = 8192;
/// Cases per chunk when the cases' charges differ ([`Plan::charges_vary`]):
/// each case's gun then holds a trajectory of its own (about 13 kB), and a
/// chunk's guns live until the chunk is assembled, so the chunks in flight
/// bound the memory. A quarter of [`CHUNK`] cuts `bench_dispersion`'s peak
/// from about 260 to 110 MiB at the same speed, within noise (BENCHMARKS.md).
const CHARGE_CHUNK: u64 = 2048;
/// Chunks offered to the workers and not yet written, at most: one being
/// written, one solved and waiting for the writer, one being solved while
/// the next one's pieces begin.
const MAX_IN_FLIGHT: usize = 3;
/// Series rows per chunk, which bounds the chunk when series are asked for.
const SERIES_ROWS_PER_CHUNK: u64 = 1 << 19;

#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Parent directory; results go to `out_dir/<study name>/`.
    pub out_dir: PathBuf,
    /// Worker threads (≥ 1).
    pub jobs: usize,
    /// Show a progress bar on stderr (only drawn on a terminal).
    pub progress: bool,
    /// Solve only this shard of the cases.
    pub shard: Option<Shard>,
    /// Keep the finished chunks of an interrupted run of the same study.
    pub resume: bool,
    /// The caller's view of the run while it goes on (the Python package's
    /// progress and Ctrl-C).
    pub control: Option<Arc<Control>>,
}

impl RunOptions {
    /// A whole run, afresh.
    pub fn new(out_dir: PathBuf, jobs: usize, progress: bool) -> RunOptions {
        RunOptions { out_dir, jobs, progress, shard: None, resume: false, control: None }
    }
}

/// A run's link to a caller on another thread: the cases solved so far,
/// and a request to stop.
///
/// A cancelled run offers no more chunks, drops those not yet written
/// (their pieces not yet begun are skipped), and returns [`Cancelled`]
/// without finishing its tables: the chunks written stay as parts, so
/// `--resume` continues the run, and nothing is left under a final name.
#[derive(Debug, Default)]
pub struct Control {
    cancel: AtomicBool,
    done: AtomicU64,
}

impl Control {
    /// Asks the run to stop as soon as it can.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::SeqCst);
    }

    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Cases solved so far by this run.
    pub fn done(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }
}

/// The error of a run stopped by [`Control::cancel`].
#[derive(Debug, thiserror::Error)]
#[error("the run was cancelled; `backlash run --resume` continues it")]
pub struct Cancelled;

#[derive(Debug, Clone)]
pub struct Summary {
    pub dir: PathBuf,
    pub ok: u64,
    pub failed: u64,
    pub wall_seconds: f64,
    /// Cases solved by this run (fewer than ok + failed when resumed).
    pub solved: u64,
    /// Verdicts of the study's expectations (empty without `expect`).
    pub verdicts: Vec<Verdict>,
    /// The accuracy check's record (`study.json`'s `accuracy`), and a line
    /// per deviation above its bound.
    pub accuracy: Option<serde_json::Value>,
    pub accuracy_warnings: Vec<String>,
}

impl Summary {
    /// Cases this run solved per second of its wall time.
    pub fn cases_per_second(&self) -> f64 {
        self.solved as f64 / self.wall_seconds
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

/// One case on the single-case path (a group of one agrees to rounding,
/// slower): its outcome and series (without case ids; empty if it failed).
fn solve_single(gun: &Gun, sim: &Simulation, dt: Option<f64>) -> (Result<Reductions, String>, SeriesRows) {
    let mut series = SeriesRows::default();
    let result = match dt {
        Some(dt) => {
            let mut sampler = Sampler::new(dt, |p| {
                series.t.push(p.t);
                series.gamma.push(p.y[GAMMA]);
                series.gamma_dot.push(p.y[GAMMA_DOT]);
                series.p.push(p.pressure);
                series.psi.push(p.psi);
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

/// What a solved case gives: its outcome and its sampled series.
type Solved = (Result<Reductions, String>, SeriesRows);

/// Solves one group of cases that share their kinematics and hands each
/// case's outcome and sampled series to `emit` with the case's index in
/// `guns`, in case order (straight from the reducer, not through a vector
/// of outcomes). If the group cannot be solved as a whole (one case's J
/// reaches zero, say), each case is solved alone, so a failed case is
/// reported with its own reason and never takes others down.
fn solve_group(guns: &[&Gun], sim: &Simulation, dt: Option<f64>, emit: &mut dyn FnMut(usize, Solved)) {
    if guns.len() == 1 {
        return emit(0, solve_single(guns[0], sim, dt));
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
            let r = reduce_group(&group, sim, &mut extra);
            // Every lane is sampled at the same times: the group's p and ψ.
            let pressure = std::mem::take(&mut sampler.pressure);
            drop(sampler);
            for s in &mut series {
                s.p.extend(pressure.iter().map(|x| x.0));
                s.psi.extend(pressure.iter().map(|x| x.1));
            }
            r
        }
        None => reduce_group(&group, sim, &mut []),
    };
    match result {
        Ok((reducer, _)) => {
            for (l, s) in series.into_iter().enumerate() {
                emit(l, (Ok(reducer.finish_lane(&group, l)), s));
            }
        }
        // One case failed the group: each alone, so it fails with its own
        // reason and the others are solved.
        Err(_) => guns.iter().enumerate().for_each(|(l, g)| emit(l, solve_single(g, sim, dt))),
    }
}

/// Groups smaller than this are solved in ensemble lanes (when their
/// structure allows): measured on `bench_kinematic` (BENCHMARKS.md).
pub const ENSEMBLE_BELOW: usize = 32;
/// Lanes of an ensemble.
pub const ENSEMBLE_LANES: usize = 256;
/// Most cases of one ensemble task: lanes refill from them, so the lanes
/// idle only at the task's end.
const ENSEMBLE_TASK: usize = 2048;

/// Solves cases that fit an ensemble lane ([`ensemble::fits_gun`]) each in
/// a lane of its own, and hands each case's outcome to `emit` as it ends:
/// the same numbers as [`solve_single`] gives (to the bit), faster.
fn solve_ensemble(guns: &[&Gun], sim: &Simulation, dt: Option<f64>, emit: &mut dyn FnMut(usize, Solved)) {
    assert!(dt.is_none(), "series are solved on the group and single-case paths");
    let mut case = |i: usize| (Model::new(guns[i]), Reducer::new(sim));
    let mut ended = |i: usize, model: Model, reducer: Reducer, outcome: Result<Run, CaseError>| {
        let r = outcome.map(|_| reducer.finish_for(guns[i], &model)).map_err(|e| e.to_string());
        emit(i, (r, SeriesRows::default()));
    };
    run_ensemble(sim, ENSEMBLE_LANES, guns.len(), &mut case, &mut ended);
}

/// The valid cases (`guns`, `None` for an invalid case) grouped by
/// kinematic key, groups in order of their first case and cases in order.
/// Runs of equal kinematics (the usual study, where no kinematic field varies
/// fastest) cost one comparison of fields a case against the run's first
/// case; a key is built and hashed only where a run ends.
fn group_by_key<'a>(guns: impl Iterator<Item = Option<&'a Gun>>) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut index: HashMap<KinematicKey, usize> = HashMap::new();
    let mut last: Option<(&Gun, usize)> = None;
    for (i, gun) in guns.enumerate() {
        let Some(gun) = gun else { continue };
        let g = match last {
            Some((lead, g)) if same_kinematics(lead, gun) => g,
            _ => *index.entry(kinematic_key(gun)).or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            }),
        };
        groups[g].push(i);
        // The run's first case stays its lead: the comparison is the same
        // whichever case of the run it is made against.
        if last.is_none_or(|(_, lg)| lg != g) {
            last = Some((gun, g));
        }
    }
    groups
}

/// A [`lane_order`] key as integers that sort as the key's values do
/// (`f64::total_cmp` on each component), so a sort compares words.
fn sortable(key: [f64; 4]) -> [u64; 4] {
    key.map(|x| {
        let b = x.to_bits();
        if b >> 63 == 1 {
            !b
        } else {
            b | (1 << 63)
        }
    })
}

/// Cuts each group of the chunk into pieces of at most [`GROUP_LANES`]
/// cases: a large group in the order of `order` (cases that respond alike
/// share their steps), ties in case order. Each piece lists its cases in
/// case order, so its numbers depend on which cases it holds only.
fn cut_pieces(groups: &[Vec<usize>], order: impl Fn(usize) -> [u64; 4] + Sync, n: usize) -> Vec<Vec<usize>> {
    const NONE: u32 = u32::MAX;
    let mut piece_of = vec![NONE; n];
    let mut sizes: Vec<usize> = Vec::new();
    for g in groups {
        if g.len() <= GROUP_LANES {
            g.iter().for_each(|&i| piece_of[i] = sizes.len() as u32);
            sizes.push(g.len());
            continue;
        }
        let mut sorted: Vec<([u64; 4], u32)> = g.par_iter().map(|&i| (order(i), i as u32)).collect();
        sorted.par_sort_unstable();
        for p in sorted.chunks(GROUP_LANES) {
            p.iter().for_each(|&(_, i)| piece_of[i as usize] = sizes.len() as u32);
            sizes.push(p.len());
        }
    }
    let mut pieces: Vec<Vec<usize>> = sizes.into_iter().map(Vec::with_capacity).collect();
    for (i, &p) in piece_of.iter().enumerate() {
        if p != NONE {
            pieces[p as usize].push(i);
        }
    }
    pieces
}

/// Solves cases `ids` of `plan` (on the current rayon pool) and returns their
/// rows and series in the order given. Cases that share their kinematics
/// ([`kinematic_key`]) are solved together in groups of at most
/// [`GROUP_LANES`], cut in the order of [`lane_order`]; `progress` is told
/// of each group as it finishes.
pub fn solve_cases(
    plan: &Plan,
    ids: std::ops::Range<u64>,
    dt: Option<f64>,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<(CaseRow, SeriesRows)> {
    solve_chunk(plan, ids.clone(), ids, dt, progress)
}

/// Solves the cases `keep` of the chunk `chunk`, grouped as the whole chunk
/// groups them: a group's step sizes depend on all its cases, so a shard
/// that ends inside a chunk solves the groups it shares with the next shard
/// whole and keeps its own rows. Every case's numbers are then the same
/// whatever the shards.
pub fn solve_chunk(
    plan: &Plan,
    chunk: std::ops::Range<u64>,
    keep: std::ops::Range<u64>,
    dt: Option<f64>,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<(CaseRow, SeriesRows)> {
    let (rows, series) = Prepared::new(plan, chunk, keep, dt.is_none()).solve(plan, dt, progress);
    rows.into_iter().zip(series).collect()
}

/// A chunk's cases, grouped and cut into the pieces that are solved, before
/// any is: what can be made ready while the chunk before is being solved.
struct Prepared {
    first: u64,
    keep: std::ops::Range<u64>,
    cases: Vec<Case>,
    /// Indices into `cases`, each piece in case order: the groups, then
    /// (from `ensembles` on) the ensemble tasks.
    pieces: Vec<Vec<usize>>,
    ensembles: usize,
}

impl Prepared {
    /// The chunk `chunk` of `plan`, to keep the cases `keep`; with
    /// `ensembles`, the cases of small groups go to ensemble tasks (not for
    /// series, which the group and single-case paths sample).
    fn new(plan: &Plan, chunk: std::ops::Range<u64>, keep: std::ops::Range<u64>, ensembles: bool) -> Prepared {
        let first = chunk.start;
        let cases = plan.cases(chunk);
        let mut p = Prepared { first, keep, cases, pieces: Vec::new(), ensembles: 0 };
        let cases = &p.cases;
        // A case with gear clearance has gear events of its own: it is
        // solved alone, on the single-case path.
        let clearance = |i: usize| cases[i].gun.as_ref().is_ok_and(|g| g.clearance_up > 0.0 || g.clearance_down > 0.0);
        let mut groups = group_by_key(cases.iter().map(|c| c.gun.as_ref().ok()));
        let alone: Vec<Vec<usize>> =
            groups.iter().flatten().copied().filter(|&i| clearance(i)).map(|i| vec![i]).collect();
        if !alone.is_empty() {
            groups.iter_mut().for_each(|g| g.retain(|&i| !clearance(i)));
            groups.retain(|g| !g.is_empty());
            groups.extend(alone);
        }
        let mut pieces = cut_pieces(&groups, |i| sortable(lane_order(p.gun(i))), cases.len());
        pieces.retain(|piece| piece.iter().any(|&i| p.kept(i)));
        // Cases whose group is small are solved in ensemble lanes, each
        // with its own kinematics; their numbers are their own alone, so
        // only the kept ones are solved.
        let (shared, own): (Vec<_>, Vec<_>) = pieces.into_iter().partition(|piece| {
            !ensembles || piece.len() >= ENSEMBLE_BELOW || !piece.iter().all(|&i| ensemble::fits_gun(p.gun(i)))
        });
        let mut lone: Vec<usize> = own.into_iter().flatten().filter(|&i| p.kept(i)).collect();
        lone.sort_unstable();
        p.ensembles = shared.len();
        p.pieces = shared;
        // As many tasks as workers at least (a design's few hundred cases
        // are shared by both), at most ENSEMBLE_TASK cases each.
        let per_task = lone.len().div_ceil(rayon::current_num_threads().max(1)).clamp(1, ENSEMBLE_TASK);
        p.pieces.extend(lone.chunks(per_task).map(|c| c.to_vec()));
        p
    }

    /// Whether case `i` of the chunk is one of the cases kept.
    fn kept(&self, i: usize) -> bool {
        self.keep.contains(&(self.first + i as u64))
    }

    /// The study's error for the first invalid case this chunk keeps, when
    /// the run checks its cases itself ([`Plan::run_check`]).
    fn first_error(&self, plan: &Plan) -> Option<crate::study::StudyError> {
        plan.run_check.as_ref()?;
        (0..self.cases.len()).filter(|&i| self.kept(i)).find_map(|i| plan.case_error(&self.cases[i]))
    }

    /// The gun of case `i`, which is in a piece.
    fn gun(&self, i: usize) -> &Gun {
        self.cases[i].gun.as_ref().expect("a grouped case is valid")
    }

    /// An empty outcome slot for each kept case.
    fn slots(&self) -> Vec<OnceLock<Solved>> {
        self.keep.clone().map(|_| OnceLock::new()).collect()
    }

    /// Solves piece `j`: each kept case's outcome goes straight to its
    /// slot, from the worker that solved it.
    fn solve_piece(
        &self,
        j: usize,
        plan: &Plan,
        dt: Option<f64>,
        slots: &[OnceLock<Solved>],
        progress: &(dyn Fn(u64) + Sync),
    ) {
        let offset = (self.keep.start - self.first) as usize;
        let piece = &self.pieces[j];
        let guns: Vec<&Gun> = piece.iter().map(|&i| self.gun(i)).collect();
        let solve = if j >= self.ensembles { solve_ensemble } else { solve_group };
        solve(&guns, &plan.sim, dt, &mut |l, r| {
            let i = piece[l];
            if self.kept(i) {
                assert!(slots[i - offset].set(r).is_ok(), "a case is in one piece");
            }
        });
        progress(piece.iter().filter(|&&i| self.kept(i)).count() as u64);
    }

    /// Solves the pieces and returns the kept cases' rows and series in
    /// case order, as two vectors (the writer joins the series).
    fn solve(self, plan: &Plan, dt: Option<f64>, progress: &(dyn Fn(u64) + Sync)) -> (Vec<CaseRow>, Vec<SeriesRows>) {
        let slots = self.slots();
        // One piece a task: rayon would otherwise hand a worker a run of
        // several pieces as one task, which the other worker cannot share.
        (0..self.pieces.len())
            .into_par_iter()
            .with_max_len(1)
            .for_each(|j| self.solve_piece(j, plan, dt, &slots, progress));
        self.assemble(slots, progress)
    }

    /// The kept cases' rows and series in case order, once every piece is
    /// solved.
    fn assemble(
        self,
        mut slots: Vec<OnceLock<Solved>>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> (Vec<CaseRow>, Vec<SeriesRows>) {
        let offset = (self.keep.start - self.first) as usize;
        // Assembled in parallel too: on 2 cores a sequential tail per chunk
        // showed as one worker busier than the other.
        let mine = slots.len();
        let mut cases = self.cases;
        // Taken in place, so a case's gun and its outcome's cell are not
        // moved through the iterators (a few hundred bytes each, a case).
        cases[offset..offset + mine]
            .par_iter_mut()
            .zip(slots.par_iter_mut())
            .map(|(case, slot)| {
                // A failed case comes with no series (`solve_single`).
                let (outcome, mut series) = match (slot.take(), &case.gun) {
                    (Some(r), _) => r,
                    // The plan validated every case; this is defensive.
                    (None, Err(e)) => {
                        progress(1);
                        (Err(e.to_string()), SeriesRows::default())
                    }
                    // Every valid case is in a piece: one skipped by a
                    // cancelled run (whose writer drops the chunk).
                    (None, Ok(_)) => (Err("not solved: the run was cancelled".into()), SeriesRows::default()),
                };
                series.case_id = vec![case.id; series.t.len()];
                (CaseRow { id: case.id, values: std::mem::take(&mut case.values), outcome }, series)
            })
            .unzip()
    }
}

/// A chunk whose pieces are being solved, shared by its pieces' tasks: the
/// task that drops the last reference assembles the chunk.
struct Solving {
    /// The chunk's place in the run's order of chunks.
    pos: usize,
    k: usize,
    prepared: Prepared,
    slots: Vec<OnceLock<Solved>>,
}

/// Items numbered 0, 1, 2, … that arrive in any order, given back in order.
#[derive(Debug)]
struct InOrder<T> {
    next: usize,
    early: std::collections::BTreeMap<usize, T>,
}

impl<T> Default for InOrder<T> {
    fn default() -> Self {
        InOrder { next: 0, early: Default::default() }
    }
}

impl<T> InOrder<T> {
    fn push(&mut self, pos: usize, item: T) {
        assert!(pos >= self.next && self.early.insert(pos, item).is_none(), "item {pos} arrived twice");
    }

    /// The next item in order, once it has arrived.
    fn pop(&mut self) -> Option<T> {
        let item = self.early.remove(&self.next)?;
        self.next += 1;
        Some(item)
    }

    /// Whether no item waits for an earlier one.
    fn is_empty(&self) -> bool {
        self.early.is_empty()
    }
}

/// Waits a moment on a worker: runs one task of the pool if there is one,
/// else sleeps briefly.
fn wait_a_little() {
    if !matches!(rayon::yield_now(), Some(rayon::Yield::Executed)) {
        std::thread::sleep(std::time::Duration::from_micros(20));
    }
}

fn pool(jobs: usize) -> anyhow::Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new().num_threads(jobs.max(1)).build().context("cannot start the worker threads")
}

/// Estimated wall time of the whole study, s: up to four runs of one
/// group's worth of consecutive cases spread over the plan (so they group as
/// the run groups them), solved the way the run solves them on one thread,
/// scaled to the study and `jobs`. Series are not sampled (a request for
/// too many samples is refused before this).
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
            std::hint::black_box(solve_cases(plan, r.clone(), None, &|_| {}));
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

/// One chunk on its way to the writer thread: solved now, or done by an
/// earlier run and read back from its parts.
enum Batch {
    /// A chunk just solved: its place in the run's order, its index, its
    /// rows, and its cases' series in case order.
    Solved(usize, usize, Vec<CaseRow>, Vec<SeriesRows>),
    /// A chunk finished by an earlier run: its place and its index.
    Stored(usize, usize),
}

/// Cases per chunk of a plan: every run and shard of a study cuts the same
/// chunks, so parts, row groups and a merge line up, and a group of cases
/// that share their kinematics is cut the same way in each (so are the
/// in-memory runs, [`run_in_memory`], and `optimize`'s designs).
pub fn chunk_size(plan: &Plan) -> u64 {
    match plan.series_dt {
        Some(dt) => (SERIES_ROWS_PER_CHUNK / series_rows_per_case(plan.sim.t_end, dt)).clamp(1, CHUNK),
        None if plan.charges_vary() => CHARGE_CHUNK,
        None => CHUNK,
    }
}

/// Samples one case's series has: t = 0, dt, … ≤ t_end (a plan has
/// checked that it fits, [`crate::series::check_samples`]).
pub fn series_rows_per_case(t_end: f64, dt: f64) -> u64 {
    crate::series::samples_per_case(t_end, dt) as u64
}

/// How a run of `plan` (or of its `shard`) names itself as a folder's writer.
fn writer(plan: &Plan, shard: Option<Shard>) -> String {
    match shard {
        Some(s) => format!("study `{}`, shard {}", plan.name, s.name()),
        None => format!("study `{}`", plan.name),
    }
}

/// Refuses at once, as [`run`] would, a run whose results folder another
/// process is writing, before anything is announced or created.
pub fn ensure_free(plan: &Plan, out_dir: &Path, shard: Option<Shard>) -> anyhow::Result<()> {
    let work = Work::new(plan, out_dir, shard, chunk_size(plan));
    crate::output::lock::ensure_free(&work.dir, &writer(plan, shard))
}

/// Runs every case of `plan` (or of one shard), writing `cases.parquet`,
/// `series.parquet` (when asked), `expectations.parquet` (with claims) and
/// `study.json` into `out_dir/<name>/` (a shard: its tables and
/// `manifest.json` into `out_dir/<name>/shards/<I>-of-<N>/`). Each chunk is
/// kept as its own part until the tables are complete, so a killed run can
/// be resumed (`opts.resume`).
pub fn run(plan: &Plan, opts: &RunOptions) -> anyhow::Result<Summary> {
    let work = Work::new(plan, &opts.out_dir, opts.shard, chunk_size(plan));
    // A run that cannot fit is refused before anything is created.
    crate::budget::check_space(plan, work.range.end - work.range.start, &opts.out_dir)?;
    // One writer per folder, from before the folder is touched (its stale
    // temporaries removed, a partial run discarded) to the last rename.
    let _lock = crate::output::lock::FolderLock::acquire(&work.dir, &writer(plan, opts.shard))?;
    let done = match work.start(plan, opts.resume)? {
        Start::Complete => return completed(plan, &work),
        Start::Fresh => vec![false; work.chunks().len()],
        Start::Resume(done) => done,
    };
    let pause = pause::Pause::from_env();
    pause::Pause::at(&pause, "started");
    let meta = Metadata {
        study_json: serde_json::to_string(&plan.resolved)?,
        variants_json: serde_json::to_string(&plan.resolved["variants"])?,
    };
    let chunks = work.chunks();
    let todo: u64 = chunks.iter().zip(&done).filter(|(_, d)| !**d).map(|(c, _)| c.cases.end - c.cases.start).sum();
    let bar = progress_bar(todo, opts.progress);
    let start = Instant::now();
    let workers = pool(opts.jobs)?;
    let (tx, rx) = mpsc::sync_channel::<Batch>(1);
    // Chunks whose pieces have been offered and that the writer has not yet
    // written: at most `MAX_IN_FLIGHT`, which bounds the memory whatever the
    // order in which the workers take the pieces.
    let in_flight = AtomicUsize::new(0);
    // The study's error for the first invalid case, when the run checks its
    // cases itself and meets one.
    let invalid: std::sync::Mutex<Option<crate::study::StudyError>> = std::sync::Mutex::new(None);
    let (counts, sampled) = std::thread::scope(|scope| -> anyhow::Result<(Counts, accuracy::Sampled)> {
        let in_flight = &in_flight;
        let invalid = &invalid;
        // A cancelled run, or one that met an invalid case, solves and
        // writes nothing more.
        let halted = move || {
            opts.control.as_ref().is_some_and(|c| c.cancelled())
                || invalid.lock().unwrap_or_else(|e| e.into_inner()).is_some()
        };
        let work = &work;
        let meta = &meta;
        let workers = &workers;
        let pause = &pause;
        let last_chunk = chunks.last().map_or(0, |c| c.index + 1);
        let mut sampled = accuracy::Sampled::new(plan, work.range.clone());
        let writer = scope.spawn(move || -> anyhow::Result<(Counts, accuracy::Sampled)> {
            // A shard's tables are encoded as the merged ones will be: the
            // merge copies their row groups as they are.
            let mut cases = Assembler::create(&work.table("cases.parquet"), meta.pairs("cases"))?;
            let mut series = match plan.series_dt {
                Some(_) => Some(Assembler::create(&work.table("series.parquet"), meta.pairs("series"))?),
                None => None,
            };
            let (no_cases, no_series) = (empty_cases(&plan.columns)?, empty_series()?);
            let mut n = Counts::default();
            // Chunks may be solved out of their order (the next one's
            // pieces begin while this one's last are still solved); they are
            // written in order, a chunk that arrives early waiting here.
            let mut in_order = InOrder::default();
            let mut written = 0u64;
            for batch in rx {
                // A halted run writes nothing more (a chunk may have pieces
                // it skipped).
                if halted() {
                    if let Batch::Solved(..) = batch {
                        in_flight.fetch_sub(1, Ordering::AcqRel);
                    }
                    continue;
                }
                let pos = match &batch {
                    Batch::Solved(pos, ..) | Batch::Stored(pos, _) => *pos,
                };
                in_order.push(pos, batch);
                while let Some(batch) = in_order.pop() {
                    // Each chunk is encoded once, into its part; the tables get
                    // the part's row groups as they are: as just encoded, or
                    // read back from the part of an earlier run.
                    match batch {
                        Batch::Solved(_, k, rows, case_series) => {
                            sampled.rows(&rows);
                            let df = cases_frame(&plan.columns, &rows)?;
                            let sdf = match series {
                                Some(_) => {
                                    let mut srows = SeriesRows::default();
                                    for mut s in case_series {
                                        srows.append(&mut s);
                                    }
                                    Some(series_frame(&srows)?)
                                }
                                None => None,
                            };
                            // The last two chunks' parts are encoded by the
                            // workers, who have nothing left to solve but the
                            // last chunk: the run waits for these alone.
                            let parallel = k + 2 >= last_chunk;
                            let write = || work.write_part(k, &df, sdf.as_ref(), &meta.pairs("part"), parallel);
                            if parallel { workers.install(write) } else { write() }?;
                            n.add(&df)?;
                            work.copy_part("cases", k, &mut cases)?;
                            if let Some(w) = series.as_mut() {
                                n.series_rows += work.copy_part("series", k, w)?;
                            }
                            in_flight.fetch_sub(1, Ordering::AcqRel);
                            written += 1;
                            if pause.is_some() {
                                pause::Pause::at(pause, &format!("part-{written}"));
                            }
                        }
                        Batch::Stored(_, k) => {
                            let part = work.read_part_cases(k)?;
                            n.add(&part)?;
                            sampled.frame(&part)?;
                            work.copy_part("cases", k, &mut cases)?;
                            if let Some(w) = series.as_mut() {
                                n.series_rows += work.copy_part("series", k, w)?;
                            }
                        }
                    }
                }
            }
            if halted() {
                // The tables' temporary files go with them; the parts stay.
                return Err(Cancelled.into());
            }
            anyhow::ensure!(in_order.is_empty(), "a chunk did not reach the writer");
            pause::Pause::at(pause, "tables");
            cases.finish(no_cases)?;
            pause::Pause::at(pause, "cases");
            if let Some(w) = series {
                w.finish(no_series)?;
            }
            Ok((n, sampled))
        });
        // A run that checks its cases itself stops at the first chunk
        // holding an invalid one, with the study's error for it (chunks are
        // prepared in order, so it is the first invalid case of the run).
        let prepare = |c: &store::Chunk| {
            let p = Prepared::new(plan, c.whole.clone(), c.cases.clone(), plan.series_dt.is_none());
            match p.first_error(plan) {
                Some(e) => Err(e),
                None => Ok(p),
            }
        };
        // Hands a batch to the writer, or sets `stopped` if the writer has
        // stopped (on an error, reported below). It is called on a worker:
        // a full channel is waited on by running other work of the pool,
        // since the writer may itself be waiting on the pool to encode the
        // last chunks.
        let stopped = AtomicBool::new(false);
        let send = |mut batch: Batch| loop {
            match tx.try_send(batch) {
                Ok(()) => return,
                Err(mpsc::TrySendError::Disconnected(_)) => return stopped.store(true, Ordering::Relaxed),
                Err(mpsc::TrySendError::Full(b)) => {
                    batch = b;
                    wait_a_little();
                }
            }
        };
        // The chunk loop runs on a worker. A chunk's pieces are tasks of one
        // scope: the next chunk's pieces are offered while this chunk's last
        // ones are solved, so no worker waits at a chunk's end. The scope is
        // first in, first out: pieces are taken in the order offered, so
        // chunks finish in order (taken last offered first, with one worker
        // three chunks finished at once, and the writer waited, then the
        // worker: `bench_50k` on one thread 9 % slower). The task
        // that finishes a chunk's last piece assembles it and hands it to the
        // writer. At most `MAX_IN_FLIGHT` chunks are in flight; the next one
        // is prepared on this thread meanwhile.
        let progress = |n| {
            bar.inc(n);
            if let Some(c) = &opts.control {
                c.done.fetch_add(n, Ordering::Relaxed);
            }
        };
        workers.install(|| {
            rayon::scope_fifo(|scope| {
                let (send, stopped, progress) = (&send, &stopped, &progress);
                let mut ahead: Option<Result<Prepared, crate::study::StudyError>> = None;
                for (pos, (c, stored)) in chunks.iter().zip(&done).enumerate() {
                    if stopped.load(Ordering::Relaxed) || halted() {
                        return;
                    }
                    if *stored {
                        send(Batch::Stored(pos, c.index));
                        continue;
                    }
                    let this = match ahead.take().unwrap_or_else(|| prepare(c)) {
                        Ok(p) => p,
                        Err(e) => {
                            *invalid.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                            return stopped.store(true, Ordering::Relaxed);
                        }
                    };
                    // (A writer that stopped on an error writes nothing more.)
                    while in_flight.load(Ordering::Acquire) >= MAX_IN_FLIGHT {
                        if writer.is_finished() || halted() {
                            return stopped.store(true, Ordering::Relaxed);
                        }
                        wait_a_little();
                    }
                    in_flight.fetch_add(1, Ordering::AcqRel);
                    let slots = this.slots();
                    let pieces = this.pieces.len();
                    let chunk = Arc::new(Solving { pos, k: c.index, prepared: this, slots });
                    // The last reference dropped, by a piece's task or (a chunk
                    // without pieces, or all solved already) by this thread,
                    // assembles the chunk.
                    let finish = move |chunk: Arc<Solving>| {
                        if let Some(done) = Arc::into_inner(chunk) {
                            let (rows, series) = done.prepared.assemble(done.slots, progress);
                            send(Batch::Solved(done.pos, done.k, rows, series));
                        }
                    };
                    for j in 0..pieces {
                        let chunk = Arc::clone(&chunk);
                        scope.spawn_fifo(move |_| {
                            if !halted() {
                                chunk.prepared.solve_piece(j, plan, plan.series_dt, &chunk.slots, progress);
                            }
                            finish(chunk);
                        });
                    }
                    finish(chunk);
                    let next = chunks.iter().zip(&done).skip(pos + 1).find(|(_, d)| !**d).map(|(c, _)| c);
                    ahead = next.map(prepare);
                }
            });
        });
        let send_failed = stopped.load(Ordering::Relaxed) && !halted();
        drop(tx);
        let done = writer.join().map_err(|_| anyhow::anyhow!("the writer thread panicked"))?;
        if let Some(e) = invalid.lock().unwrap_or_else(|e| e.into_inner()).take() {
            return Err(e.into());
        }
        let done = done?;
        anyhow::ensure!(!send_failed, "the writer stopped early");
        Ok(done)
    })?;
    // The accuracy check: the sampled cases of this run's range, alone, at
    // 100× tighter tolerances.
    let (check, failed_references) = workers.install(|| sampled.check(plan));
    let accuracy = accuracy::summary(plan, &check, failed_references.len());
    if plan.accuracy.is_some() {
        accuracy::write(&work.table("accuracy.parquet"), &check, meta.pairs("accuracy"))?;
    }
    let mut accuracy_warnings = accuracy::warnings(plan, &check);
    for (id, e) in &failed_references {
        accuracy_warnings.push(format!("accuracy: the reference solve of case {id} failed ({e}); it is not compared"));
    }
    bar.finish_and_clear();
    let wall_seconds = start.elapsed().as_secs_f64();
    // A shard's claims are judged by the merge, on the whole table.
    let verdicts = if work.shard.is_none() { judge(plan, &work.dir, &meta)? } else { Vec::new() };
    work.finish(plan, counts.ok + counts.failed, counts.series_rows, counts.ok, counts.failed, accuracy.as_ref())?;
    Ok(Summary {
        dir: work.dir.clone(),
        ok: counts.ok,
        failed: counts.failed,
        wall_seconds,
        solved: todo,
        verdicts,
        accuracy,
        accuracy_warnings,
    })
}

/// Rows, solved and failed cases, and series rows written.
#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    ok: u64,
    failed: u64,
    series_rows: u64,
}

impl Counts {
    fn add(&mut self, cases: &DataFrame) -> anyhow::Result<()> {
        let (_, ok) = ids_and_status(cases)?;
        let good = ok.iter().filter(|x| **x).count() as u64;
        self.ok += good;
        self.failed += ok.len() as u64 - good;
        Ok(())
    }
}

/// Judges the claims from the cases table in `dir` as written (like any
/// reader would) and writes `expectations.parquet`.
pub fn judge(plan: &Plan, dir: &Path, meta: &Metadata) -> anyhow::Result<Vec<Verdict>> {
    if plan.claims.is_empty() {
        return Ok(Vec::new());
    }
    let table = Table::from_frame(&read(&dir.join("cases.parquet"))?, &plan.claim_axes())?;
    let verdicts = evaluate(&plan.claims, &table);
    write_expectations(&dir.join("expectations.parquet"), &verdicts, &plan.columns, meta)?;
    Ok(verdicts)
}

/// The summary of a run that had finished before (`--resume`).
fn completed(plan: &Plan, work: &Work) -> anyhow::Result<Summary> {
    let df = read(&work.table("cases.parquet"))?;
    let mut n = Counts::default();
    n.add(&df)?;
    let verdicts = if work.shard.is_none() && !plan.claims.is_empty() {
        evaluate(&plan.claims, &Table::from_frame(&df, &plan.claim_axes())?)
    } else {
        Vec::new()
    };
    let accuracy = std::fs::read_to_string(work.table("study.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("accuracy").cloned());
    Ok(Summary {
        dir: work.dir.clone(),
        ok: n.ok,
        failed: n.failed,
        wall_seconds: 0.0,
        solved: 0,
        verdicts,
        accuracy,
        accuracy_warnings: Vec::new(),
    })
}

/// Solves every case of a small plan in memory (no files, no series) and
/// returns the rows in case order: for quick what-if evaluations of claims.
pub fn run_in_memory(plan: &Plan, jobs: usize) -> anyhow::Result<Vec<CaseRow>> {
    let workers = pool(jobs)?;
    let mut rows = Vec::with_capacity(plan.n_cases as usize);
    let chunk = chunk_size(plan);
    let mut first = 0;
    while first < plan.n_cases {
        let last = (first + chunk).min(plan.n_cases);
        rows.extend(workers.install(|| solve_cases(plan, first..last, None, &|_| {})).into_iter().map(|(r, _)| r));
        first = last;
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gun::Recoil;

    #[test]
    fn cases_are_grouped_by_their_kinematics_in_runs_and_out_of_them() {
        let a = Gun::paper();
        let b = Gun { m: a.m * 1.01, ..a.clone() };
        let c = Gun { recoil: Recoil::Locked, ..a.clone() };
        // Same kinematics as `a`, another rotation: the same group.
        let a2 = Gun { k: a.k * 2.0, d: -a.d, ..a.clone() };
        let guns = [Some(&a), Some(&a2), Some(&b), Some(&a), Some(&b), Some(&b), None, Some(&c), Some(&a2)];
        let groups = group_by_key(guns.iter().copied());
        assert_eq!(groups, vec![vec![0, 1, 3, 8], vec![2, 4, 5], vec![7]]);
        assert!(group_by_key([None, None].into_iter()).is_empty());
    }

    #[test]
    fn pieces_follow_lane_order_and_list_their_cases_in_case_order() {
        // Two groups: one of 600 cases, cut into 256 + 256 + 88 by a key that
        // puts the cases in reverse, and one of 3, kept whole.
        let big: Vec<usize> = (0..600).map(|i| 2 * i).collect();
        let small = vec![1, 3, 5];
        let key = |i: usize| [0, (10_000 - i) as u64, 0, 0];
        let pieces = cut_pieces(&[big.clone(), small.clone()], key, 1200);
        let mut expect: Vec<Vec<usize>> = big.rchunks(GROUP_LANES).map(|p| p.to_vec()).collect();
        expect.push(small);
        expect.sort();
        let mut got = pieces.clone();
        got.sort();
        assert_eq!(got, expect);
        assert!(pieces.iter().all(|p| p.windows(2).all(|w| w[0] < w[1])));
        // Ties keep case order.
        let pieces = cut_pieces(std::slice::from_ref(&big), |_| [7; 4], 1200);
        assert_eq!(pieces, big.chunks(GROUP_LANES).map(|p| p.to_vec()).collect::<Vec<_>>());
    }

    #[test]
    fn chunks_that_arrive_out_of_order_are_given_back_in_order() {
        let mut q = InOrder::default();
        let mut out = Vec::new();
        for pos in [2, 0, 1, 5, 3, 4] {
            q.push(pos, pos * 10);
            while let Some(x) = q.pop() {
                out.push(x);
            }
        }
        assert_eq!(out, [0, 10, 20, 30, 40, 50]);
        assert!(q.is_empty());
        q.push(7, 70);
        assert_eq!(q.pop(), None, "6 has not arrived");
        assert!(!q.is_empty());
    }

    #[test]
    #[should_panic(expected = "arrived twice")]
    fn a_chunk_that_arrives_twice_is_a_bug() {
        let mut q = InOrder::default();
        q.push(0, ());
        assert!(q.pop().is_some());
        q.push(0, ());
    }

    #[test]
    fn sortable_keys_sort_as_their_values_do() {
        let xs = [-f64::INFINITY, -3.5, -1e-300, -0.0, 0.0, 1e-300, 2.0, 7.5e10, f64::INFINITY];
        for w in xs.windows(2) {
            assert!(sortable([w[0], 0.0, 0.0, 0.0]) < sortable([w[1], 0.0, 0.0, 0.0]), "{} < {}", w[0], w[1]);
        }
        assert!(sortable([1.0, -2.0, 0.0, 0.0]) < sortable([1.0, 3.0, 0.0, 0.0]));
    }
}
