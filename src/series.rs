//! Time series sampled every `dt` from the dense output (for plots and the
//! `--series` file), streamed to a sink as the solution is produced.

use crate::integrator::Lanes;
use crate::model::group::{Group, L_GAMMA, L_GAMMA_DOT};
use crate::model::{Model, Phase, State};
use crate::solve::group::{DenseNeed, GroupEnds, GroupObserver, GroupSegment};
use crate::solve::{Ends, Observer, Segment};

/// Most samples one case's series may have: 10⁷ (about 160 MB of
/// `series.parquet`, 1.5 GB of CSV). A finer request is refused before
/// anything is solved.
pub const MAX_SAMPLES_PER_CASE: u64 = 10_000_000;

/// Bytes a series row takes in `series.parquet` (zstd), measured on the
/// committed figure studies (15.8 B), rounded up.
pub const PARQUET_BYTES_PER_ROW: f64 = 16.0;

/// Bytes a row of `simulate --series` CSV takes (9 columns of about 20
/// characters).
pub const CSV_BYTES_PER_ROW: f64 = 180.0;

/// Samples t = 0, dt, … ≤ t_end of one case (as f64: a request may exceed u64).
pub fn samples_per_case(t_end: f64, dt: f64) -> f64 {
    (t_end / dt).floor() + 1.0
}

/// Checks that one case's series stays within [`MAX_SAMPLES_PER_CASE`]; the
/// message gives what `cases` such cases would write and the fix.
pub fn check_samples(t_end: f64, dt: f64, cases: u64, bytes_per_row: f64, file: &str) -> Result<u64, String> {
    let per_case = samples_per_case(t_end, dt);
    if per_case <= MAX_SAMPLES_PER_CASE as f64 {
        return Ok(per_case as u64);
    }
    let rows = per_case * cases as f64;
    Err(format!(
        "dt = {dt} s asks for {per_case:.3e} samples per case (t_end / dt + 1 with t_end = {t_end} s){}, {} of {file}; at most {MAX_SAMPLES_PER_CASE:e} samples per case are written: use dt ≥ {:.3e} s",
        if cases > 1 { format!(", {rows:.3e} rows for {cases} cases") } else { String::new() },
        human_bytes(rows * bytes_per_row),
        t_end / (MAX_SAMPLES_PER_CASE - 1) as f64
    ))
}

/// `1.2 GB`, `340 MB`, `12 kB`.
pub fn human_bytes(b: f64) -> String {
    const UNITS: [&str; 7] = ["B", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut x = b.max(0.0);
    let mut u = 0;
    while x >= 1000.0 && u + 1 < UNITS.len() {
        x /= 1000.0;
        u += 1;
    }
    if u + 1 == UNITS.len() && x >= 1000.0 {
        return format!("{b:.1e} B");
    }
    if x >= 100.0 || u == 0 {
        format!("{x:.0} {}", UNITS[u])
    } else {
        format!("{x:.1} {}", UNITS[u])
    }
}

/// One sampled point: time, state and the moment Mo about the trunnion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub t: f64,
    pub y: State,
    pub moment: f64,
}

/// Samples t = 0, dt, 2dt, … ≤ t_end. A sample on a phase boundary belongs to
/// the phase that ends there (so the sample at t_g is still in the bore).
pub struct Sampler<F: FnMut(&Point)> {
    dt: f64,
    next: u64,
    sink: F,
}

impl<F: FnMut(&Point)> Sampler<F> {
    pub fn new(dt: f64, sink: F) -> Self {
        assert!(dt > 0.0, "the sampling interval must be positive");
        Sampler { dt, next: 0, sink }
    }

    fn time(&self, k: u64) -> f64 {
        k as f64 * self.dt
    }
}

impl<F: FnMut(&Point)> Observer for Sampler<F> {
    fn start(&mut self, model: &Model, phase: Phase, t: f64, y: &State) {
        if self.time(self.next) <= t {
            (self.sink)(&Point { t, y: *y, moment: model.moment(phase, t, y) });
            self.next += 1;
        }
    }

    fn wants_dense(&mut self, _ends: &Ends) -> bool {
        true
    }

    fn segment(&mut self, seg: &Segment) {
        let dense = seg.dense.expect("the sampler asked for dense output");
        let (tb, yb) = (seg.ends.tb, seg.ends.yb);
        loop {
            let t = self.time(self.next);
            // Times are multiples of dt; allow a rounding slack at the end.
            if t > tb * (1.0 + 4.0 * f64::EPSILON) {
                break;
            }
            let t = t.min(tb);
            let y = if t == tb { *yb } else { dense.eval(t) };
            (self.sink)(&Point { t, y, moment: seg.model.moment(seg.phase, t, &y) });
            self.next += 1;
        }
    }
}

/// The group form of [`Sampler`]: samples every lane of a group at
/// t = 0, dt, 2dt, … ≤ t_end, by the same rule, handing `(lane, t, γ, γ̇)`
/// to the sink.
pub struct GroupSampler<F: FnMut(usize, f64, f64, f64)> {
    dt: f64,
    next: u64,
    sink: F,
}

impl<F: FnMut(usize, f64, f64, f64)> GroupSampler<F> {
    pub fn new(dt: f64, sink: F) -> Self {
        assert!(dt > 0.0, "the sampling interval must be positive");
        GroupSampler { dt, next: 0, sink }
    }

    fn time(&self, k: u64) -> f64 {
        k as f64 * self.dt
    }
}

impl<F: FnMut(usize, f64, f64, f64)> GroupObserver for GroupSampler<F> {
    fn start(&mut self, _group: &Group, _phase: Phase, t: f64, y: &Lanes) {
        if self.time(self.next) <= t {
            let (g, gd) = (y.comp(L_GAMMA), y.comp(L_GAMMA_DOT));
            for l in 0..y.lanes() {
                (self.sink)(l, t, g[l], gd[l]);
            }
            self.next += 1;
        }
    }

    fn wants_dense(&mut self, _ends: &GroupEnds, _lanes: &mut [bool]) -> DenseNeed {
        DenseNeed::All
    }

    fn segment(&mut self, seg: &GroupSegment) {
        let dense = seg.dense.expect("the sampler asked for dense output");
        let (tb, yb) = (seg.ends.tb, seg.ends.yb);
        let n = yb.lanes();
        let (mut g, mut gd) = (vec![0.0; n], vec![0.0; n]);
        loop {
            let t = self.time(self.next);
            // Times are multiples of dt; allow a rounding slack at the end.
            if t > tb * (1.0 + 4.0 * f64::EPSILON) {
                break;
            }
            let t = t.min(tb);
            if t == tb {
                g.copy_from_slice(yb.comp(L_GAMMA));
                gd.copy_from_slice(yb.comp(L_GAMMA_DOT));
            } else {
                dense.eval_comp(t, L_GAMMA, &mut g);
                dense.eval_comp(t, L_GAMMA_DOT, &mut gd);
            }
            for l in 0..n {
                (self.sink)(l, t, g[l], gd[l]);
            }
            self.next += 1;
        }
    }
}
