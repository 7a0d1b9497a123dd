//! Time series sampled every `dt` from the dense output (for plots and the
//! `--series` file), streamed to a sink as the solution is produced, and
//! values probed at given times (what a fit compares with measured records).

use crate::decimal::Multiples;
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

/// Bytes a row of `simulate --series` CSV takes (10 columns of about 20
/// characters).
pub const CSV_BYTES_PER_ROW: f64 = 200.0;

/// Samples t = 0, dt, … ≤ t_end of one case (as f64: a request may exceed u64).
pub fn samples_per_case(t_end: f64, dt: f64) -> f64 {
    let rough = (t_end / dt).floor();
    if !(0.0..1e15).contains(&rough) {
        return rough + 1.0;
    }
    // The samplers' own rule: the exact decimal k·dt ≤ t_end.
    let times = Multiples::new(dt);
    let mut k = rough as u64;
    while k > 0 && times.time(k) > t_end {
        k -= 1;
    }
    while times.time(k + 1) <= t_end {
        k += 1;
    }
    (k + 1) as f64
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

/// One sampled point: time, state, the moment Mo about the trunnion, and
/// the mean bore pressure p and the powders' burnt share ψ (in the bore;
/// NaN after exit, and ψ NaN without a charge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub t: f64,
    pub y: State,
    pub moment: f64,
    pub pressure: f64,
    pub psi: f64,
}

impl Point {
    fn at(model: &Model, phase: Phase, t: f64, y: State) -> Point {
        let (pressure, psi) = model.bore_pressure(phase.bore, t);
        Point { t, y, moment: model.moment(phase, t, &y), pressure, psi }
    }
}

/// Samples t = 0, dt, 2dt, … ≤ t_end, each time the f64 nearest the exact
/// decimal k·dt. A sample on a phase boundary belongs to
/// the phase that ends there (so the sample at t_g is still in the bore).
pub struct Sampler<F: FnMut(&Point)> {
    times: Multiples,
    next: u64,
    sink: F,
}

impl<F: FnMut(&Point)> Sampler<F> {
    pub fn new(dt: f64, sink: F) -> Self {
        assert!(dt > 0.0, "the sampling interval must be positive");
        Sampler { times: Multiples::new(dt), next: 0, sink }
    }

    /// The f64 nearest the exact decimal k·dt (3 · 1e-4 = 0.0003).
    fn time(&self, k: u64) -> f64 {
        self.times.time(k)
    }
}

impl<F: FnMut(&Point)> Observer for Sampler<F> {
    fn start(&mut self, model: &Model, phase: Phase, t: f64, y: &State) {
        if self.time(self.next) <= t {
            (self.sink)(&Point::at(model, phase, t, *y));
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
            // Exact decimals: a sample on tb (t_end = 200 · 1e-4) is tb.
            if t > tb {
                break;
            }
            let y = if t == tb { *yb } else { dense.eval(t) };
            (self.sink)(&Point::at(seg.model, seg.phase, t, y));
            self.next += 1;
        }
    }
}

/// The group form of [`Sampler`]: samples every lane of a group at
/// t = 0, dt, 2dt, … ≤ t_end, by the same rule, handing `(lane, t, γ, γ̇)`
/// to the sink; the mean bore pressure and ψ, the same in every lane (one
/// kinematics), are kept once per sample time in `pressure`.
pub struct GroupSampler<F: FnMut(usize, f64, f64, f64)> {
    times: Multiples,
    next: u64,
    sink: F,
    /// (p, ψ) at every sample time, in order.
    pub pressure: Vec<(f64, f64)>,
}

impl<F: FnMut(usize, f64, f64, f64)> GroupSampler<F> {
    pub fn new(dt: f64, sink: F) -> Self {
        assert!(dt > 0.0, "the sampling interval must be positive");
        GroupSampler { times: Multiples::new(dt), next: 0, sink, pressure: Vec::new() }
    }

    /// The f64 nearest the exact decimal k·dt (3 · 1e-4 = 0.0003).
    fn time(&self, k: u64) -> f64 {
        self.times.time(k)
    }
}

impl<F: FnMut(usize, f64, f64, f64)> GroupObserver for GroupSampler<F> {
    fn start(&mut self, group: &Group, phase: Phase, t: f64, y: &Lanes) {
        if self.time(self.next) <= t {
            self.pressure.push(group.lead.bore_pressure(phase.bore, t));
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
            // Exact decimals: a sample on tb (t_end = 200 · 1e-4) is tb.
            if t > tb {
                break;
            }
            if t == tb {
                g.copy_from_slice(yb.comp(L_GAMMA));
                gd.copy_from_slice(yb.comp(L_GAMMA_DOT));
            } else {
                dense.eval_comp(t, L_GAMMA, &mut g);
                dense.eval_comp(t, L_GAMMA_DOT, &mut gd);
            }
            self.pressure.push(seg.group.lead.bore_pressure(seg.phase.bore, t));
            for l in 0..n {
                (self.sink)(l, t, g[l], gd[l]);
            }
            self.next += 1;
        }
    }
}

/// A quantity a [`Probe`] reads from the solution (`docs/model.md`,
/// section 8): a state component, the moment Mo, the bore force F or the
/// recoil resistance F_R.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Gamma,
    GammaDot,
    S,
    V,
    X,
    RecoilV,
    Mo,
    F,
    FR,
}

impl Quantity {
    /// Every quantity with its name in fit files and its unit.
    pub const ALL: [(Quantity, &'static str, &'static str); 9] = [
        (Quantity::Gamma, "gamma", "rad"),
        (Quantity::GammaDot, "gamma_dot", "rad/s"),
        (Quantity::S, "s", "m"),
        (Quantity::V, "v", "m/s"),
        (Quantity::X, "X", "m"),
        (Quantity::RecoilV, "V", "m/s"),
        (Quantity::Mo, "Mo", "N·m"),
        (Quantity::F, "F", "N"),
        (Quantity::FR, "F_R", "N"),
    ];

    pub fn parse(name: &str) -> Option<Quantity> {
        Quantity::ALL.iter().find(|(_, n, _)| *n == name).map(|(q, _, _)| *q)
    }

    pub fn name(self) -> &'static str {
        Quantity::ALL.iter().find(|(q, _, _)| *q == self).map_or("", |(_, n, _)| n)
    }

    pub fn unit(self) -> &'static str {
        Quantity::ALL.iter().find(|(q, _, _)| *q == self).map_or("", |(_, _, u)| u)
    }

    fn read(self, model: &Model, phase: Phase, t: f64, y: &State) -> f64 {
        use crate::model::{GAMMA, GAMMA_DOT, S, V, V_P, X};
        match self {
            Quantity::Gamma => y[GAMMA],
            Quantity::GammaDot => y[GAMMA_DOT],
            Quantity::S => y[S],
            Quantity::V => y[V_P],
            Quantity::X => y[X],
            Quantity::RecoilV => y[V],
            Quantity::Mo => model.moment(phase, t, y),
            Quantity::F => model.force(phase.bore, t),
            Quantity::FR => model.recoil_resistance(phase, t, y),
        }
    }
}

/// Reads quantities at given times (ascending, within [0, t_end]) from the
/// dense output of the steps that hold them, exactly: never from a sampled
/// curve. A time on a phase boundary belongs to the phase that ends there
/// (so a time equal to t_g reads the bore's values), as for [`Sampler`].
pub struct Probe<'a> {
    /// `(quantity, times)` of each request; every request's times ascend.
    requests: &'a [(Quantity, &'a [f64])],
    /// The next time of each request.
    next: Vec<usize>,
    /// The values, one vector a request, in its times' order.
    pub values: Vec<Vec<f64>>,
}

impl<'a> Probe<'a> {
    pub fn new(requests: &'a [(Quantity, &'a [f64])]) -> Probe<'a> {
        Probe {
            requests,
            next: vec![0; requests.len()],
            values: requests.iter().map(|(_, t)| Vec::with_capacity(t.len())).collect(),
        }
    }

    /// Whether every time was read (the solve reached them all).
    pub fn complete(&self) -> bool {
        self.requests.iter().zip(&self.next).all(|((_, t), &n)| n == t.len())
    }

    fn take(&mut self, until: f64, mut at: impl FnMut(Quantity, f64) -> f64) {
        for (r, (q, times)) in self.requests.iter().enumerate() {
            while let Some(&t) = times.get(self.next[r]) {
                if t > until {
                    break;
                }
                self.values[r].push(at(*q, t));
                self.next[r] += 1;
            }
        }
    }
}

impl Observer for Probe<'_> {
    fn start(&mut self, model: &Model, phase: Phase, t: f64, y: &State) {
        self.take(t, |q, _| q.read(model, phase, t, y));
    }

    fn wants_dense(&mut self, ends: &Ends) -> bool {
        self.requests.iter().zip(&self.next).any(|((_, times), &n)| times.get(n).is_some_and(|&t| t <= ends.tb))
    }

    fn segment(&mut self, seg: &Segment) {
        let (tb, yb) = (seg.ends.tb, seg.ends.yb);
        let dense = seg.dense;
        self.take(tb, |q, t| {
            let y = if t == tb { *yb } else { dense.expect("the probe asked for dense output where it reads").eval(t) };
            q.read(seg.model, seg.phase, t, &y)
        });
    }
}
