//! [`Ensemble`]: many independent cases stepped side by side, each with its
//! own time, step size, error control and state, their stage arithmetic run
//! in vectorised loops over the lanes, as ensemble ODE solvers on GPUs do.
//!
//! Every *slot* (lane) holds one case's step as [`Stepper`] holds it for a
//! fixed-size state, and its arithmetic is the fixed-size stepper's,
//! operation for operation: the same stage sums in stage order with zero
//! weights skipped, the same products `(a·h)·k` (not fused), the same error
//! sums and controller. A lane therefore takes exactly the steps the case
//! takes alone and ends with exactly its bits, whatever its neighbours, its
//! slot, or the instruction set the kernels were compiled for (the
//! right-hand side must keep that promise too: [`EnsembleSystem`]).
//!
//! What is vectorised is what every lane does at every attempt: the stages
//! and the error sums ([`Ensemble::attempt_all`]). What only some lanes do
//! at some steps (the dense output, re-taking a step to end at an event, a
//! restart) is done lane by lane with the same arithmetic.
//!
//! The module owns stepping, and the order lanes take cases in
//! ([`run_lanes`]: a finished lane takes the next case, with none left the
//! last lanes move to the front); the caller decides how a lane starts, is
//! restarted and stops.

use nalgebra::SVector;

use super::{
    attempt, combine, dop853_norm, next_step, recip, step_factor, Dense, IntegratorError, Interpolant, Settings, Stats,
    Stepper, Tableau, MAX_STAGES,
};

/// Values per 64-byte line: a row's length is a multiple of it.
const LINE: usize = 8;

/// `N` components × `cap` lanes, component-major (row `c` holds component
/// `c` of every lane).
#[derive(Clone)]
pub struct Rows<const N: usize> {
    cap: usize,
    data: super::LineVec,
}

impl<const N: usize> Rows<N> {
    pub fn new(cap: usize) -> Rows<N> {
        Rows { cap, data: super::LineVec::zeros(N * cap) }
    }

    /// Component `c` of every lane.
    #[inline]
    pub fn row(&self, c: usize) -> &[f64] {
        &self.data[c * self.cap..(c + 1) * self.cap]
    }

    #[inline]
    pub fn row_mut(&mut self, c: usize) -> &mut [f64] {
        &mut self.data[c * self.cap..(c + 1) * self.cap]
    }

    /// Every row at once, mutable.
    #[inline]
    pub fn rows_mut(&mut self) -> [&mut [f64]; N] {
        let mut rest: &mut [f64] = &mut self.data[..N * self.cap];
        std::array::from_fn(|_| {
            let (row, tail) = std::mem::take(&mut rest).split_at_mut(self.cap);
            rest = tail;
            row
        })
    }

    /// Every row, one after the other (`cap` values each).
    #[inline]
    fn all(&self) -> &[f64] {
        &self.data[..N * self.cap]
    }

    #[inline]
    fn all_mut(&mut self) -> &mut [f64] {
        &mut self.data[..N * self.cap]
    }

    /// Lane `l`'s components.
    #[inline]
    pub fn lane(&self, l: usize) -> SVector<f64, N> {
        SVector::from_fn(|c, _| self.data[c * self.cap + l])
    }

    #[inline]
    pub fn set_lane(&mut self, l: usize, v: &SVector<f64, N>) {
        for c in 0..N {
            self.data[c * self.cap + l] = v[c];
        }
    }

    #[inline]
    fn at(&self, c: usize, l: usize) -> f64 {
        self.data[c * self.cap + l]
    }

    /// Row `i` of every component = lane `ids[i]` of `src`.
    fn gather(&mut self, src: &Rows<N>, ids: &[usize]) {
        for c in 0..N {
            let (dst, src) =
                (&mut self.data[c * self.cap..(c + 1) * self.cap], &src.data[c * src.cap..(c + 1) * src.cap]);
            for (d, &l) in dst.iter_mut().zip(ids) {
                *d = src[l];
            }
        }
    }

    /// Lane `from`'s values into lane `to`.
    fn move_lane(&mut self, from: usize, to: usize) {
        for c in 0..N {
            self.data[c * self.cap + to] = self.data[c * self.cap + from];
        }
    }
}

/// A right-hand side for every lane at its own time, and for one lane
/// alone. Both must give the same bits for a lane, whatever the others
/// (element-wise arithmetic, no fused operations the one-lane form lacks).
pub trait EnsembleSystem<const N: usize> {
    /// `dy` = f(t[l], y[l]) for lanes `0..n`.
    fn rhs(&mut self, n: usize, t: &[f64], y: &Rows<N>, dy: &mut Rows<N>);
    /// `dy` = f(t[i], y[i]) for rows `0..ids.len()` of `y`, row `i` being
    /// lane `ids[i]`'s.
    fn rhs_subset(&mut self, ids: &[usize], t: &[f64], y: &Rows<N>, dy: &mut Rows<N>);
    /// f(t, y) for lane `l`.
    fn rhs_one(&mut self, l: usize, t: f64, y: &SVector<f64, N>) -> SVector<f64, N>;
    /// Components whose derivative is zero in every lane from `.0` on (a
    /// projectile's travel and speed after it left the bore): the passes
    /// skip their stage and error sums there, which add zeros, and hold
    /// them at their values; [`EnsembleSystem::rhs`] must still write
    /// their zero derivatives. None by default.
    fn frozen(&self) -> Option<(usize, std::ops::Range<usize>)> {
        None
    }
}

/// One lane's step control (the scalar fields of [`Stepper`]).
#[derive(Debug, Clone, Copy, Default)]
struct Lane {
    t: f64,
    t_old: f64,
    h_last: f64,
    h_next: f64,
    /// The attempt under way: its step, whether it lands on `t_stop`.
    h: f64,
    t_stop: f64,
    landing: bool,
    rejected_before: bool,
    nonfinite: bool,
    /// The last stage holds f at the new state (first same as last).
    fsal_pending: bool,
    stats: Stats,
}

/// What [`run_lanes`] asks of an ensemble's driver.
pub trait LaneDriver {
    /// Starts case `id` in the free lane `l`; false if it ended at once.
    fn start(&mut self, l: usize, id: usize) -> bool;
    /// One attempt of lanes `0..live` and what follows it; the lanes whose
    /// case ended go to `free`.
    fn pass(&mut self, live: usize, free: &mut Vec<usize>);
    /// Moves the running lane `from` into the free lane `to`.
    fn move_lane(&mut self, from: usize, to: usize);
}

/// Runs cases `0..n` in at most `cap` lanes of `d`: the first lanes filled
/// in case order, then after every pass each freed lane (lowest first)
/// refilled with the next case; with none left the last lanes still running
/// move into the holes, so the passes shorten.
pub fn run_lanes(d: &mut impl LaneDriver, cap: usize, n: usize) {
    let (mut next, mut live) = (0, 0);
    while live < cap && next < n {
        live += usize::from(d.start(live, next));
        next += 1;
    }
    let mut free: Vec<usize> = Vec::new();
    let mut holes: Vec<usize> = Vec::new();
    while live > 0 {
        d.pass(live, &mut free);
        free.sort_unstable();
        holes.clear();
        for &l in &free {
            let mut filled = false;
            while !filled && next < n {
                filled = d.start(l, next);
                next += 1;
            }
            if !filled {
                holes.push(l);
            }
        }
        free.clear();
        for &h in holes.iter().rev() {
            // Holes in decreasing order: the last lane is running or a hole
            // already dropped.
            live -= 1;
            if h < live {
                d.move_lane(live, h);
            }
        }
    }
}

/// What an attempt came to for one lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Attempt {
    /// The step is accepted: the lane is at its new time.
    Accepted,
    /// Rejected; the next attempt (a shorter step) is set up.
    Rejected,
}

/// Up to `cap` cases stepping side by side (see the module's text).
pub struct Ensemble<const N: usize> {
    tab: &'static Tableau,
    settings: Settings,
    cap: usize,
    lanes: Vec<Lane>,
    /// Start and step of every lane's attempt (what the vector pass reads).
    t_att: super::LineVec,
    h_att: super::LineVec,
    t_stage: super::LineVec,
    y: Rows<N>,
    y_old: Rows<N>,
    k: Vec<Rows<N>>,
    yi: Rows<N>,
    r5: Rows<N>,
    r3: Rows<N>,
    /// Error sums of the last pass, per lane, and what the controller
    /// makes of them: the error, the step-size factor, whether the attempt
    /// is finite.
    sa: super::LineVec,
    sb: super::LineVec,
    err: super::LineVec,
    fac: super::LineVec,
    finite: Vec<bool>,
    /// Lanes whose attempt was accepted in the last [`Ensemble::conclude_all`].
    accepted: Vec<bool>,
    sub: Subset<N>,
}

/// Scratch for the dense output of some lanes at once: their rows gathered
/// to the front, the interpolants made there.
struct Subset<const N: usize> {
    ids: Vec<usize>,
    /// The lane of every gathered row, padding included.
    pick: Vec<usize>,
    t: super::LineVec,
    h: super::LineVec,
    t_stage: super::LineVec,
    y_old: Rows<N>,
    y: Rows<N>,
    zero: Rows<N>,
    yi: Rows<N>,
    k: Vec<Rows<N>>,
    coef: Vec<Rows<N>>,
}

impl<const N: usize> Ensemble<N> {
    /// Room for `lanes` lanes (rounded up to whole lines).
    pub fn new(tab: &'static Tableau, settings: Settings, lanes: usize) -> Ensemble<N> {
        let cap = lanes.max(1).div_ceil(LINE) * LINE;
        let vec = || super::LineVec::zeros(cap);
        Ensemble {
            tab,
            settings,
            cap,
            lanes: vec![Lane::default(); cap],
            t_att: vec(),
            h_att: vec(),
            t_stage: vec(),
            y: Rows::new(cap),
            y_old: Rows::new(cap),
            k: (0..tab.stages()).map(|_| Rows::new(cap)).collect(),
            yi: Rows::new(cap),
            r5: Rows::new(cap),
            r3: Rows::new(cap),
            sa: vec(),
            sb: vec(),
            err: vec(),
            fac: vec(),
            finite: vec![false; cap],
            accepted: vec![false; cap],
            sub: Subset {
                ids: Vec::with_capacity(cap),
                pick: Vec::with_capacity(cap),
                t: vec(),
                h: vec(),
                t_stage: vec(),
                y_old: Rows::new(cap),
                y: Rows::new(cap),
                zero: Rows::new(cap),
                yi: Rows::new(cap),
                k: (0..tab.stages() + tab.dense.extra_c.len()).map(|_| Rows::new(cap)).collect(),
                coef: (0..3 + tab.dense.d.len()).map(|_| Rows::new(cap)).collect(),
            },
        }
    }

    /// How many lanes it holds.
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Starts lane `l` at `(t, y)` as [`Stepper::restart`] starts a fresh
    /// stepper: the derivative there and the initial step are the scalar
    /// stepper's own (so a lane's first step is the case's alone).
    pub fn start(
        &mut self,
        l: usize,
        f: &mut impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
        t: f64,
        y: SVector<f64, N>,
        t_bound: f64,
    ) -> Result<(), IntegratorError> {
        let mut rk: Stepper<SVector<f64, N>> = Stepper::with_template(self.tab, self.settings, &SVector::zeros());
        rk.restart(f, t, y, t_bound)?;
        let k0 = *rk.f();
        self.lanes[l] = Lane { t, t_old: t, h_next: rk.h_next, stats: rk.stats(), ..Lane::default() };
        self.y.set_lane(l, &y);
        self.y_old.set_lane(l, &y);
        self.k[0].set_lane(l, &k0);
        Ok(())
    }

    /// Restarts lane `l` at `(t, y)` with another right-hand side (after an
    /// event), keeping its step size ([`Stepper::restart`]).
    pub fn restart(
        &mut self,
        l: usize,
        f: &mut impl EnsembleSystem<N>,
        t: f64,
        y: SVector<f64, N>,
    ) -> Result<(), IntegratorError> {
        let k0 = f.rhs_one(l, t, &y);
        let lane = &mut self.lanes[l];
        lane.t = t;
        lane.t_old = t;
        lane.fsal_pending = false;
        lane.stats.evaluations += 1;
        self.y.set_lane(l, &y);
        self.y_old.set_lane(l, &y);
        self.k[0].set_lane(l, &k0);
        if !(k0.iter().all(|x| x.is_finite()) && y.iter().all(|x| x.is_finite())) {
            return Err(IntegratorError::NonFinite { t });
        }
        Ok(())
    }

    /// Sets up lane `l`'s next step towards `t_stop` (the start of
    /// [`Stepper::step`]); the step is taken by the next [`Ensemble::attempt_all`].
    pub fn begin_step(&mut self, l: usize, t_stop: f64) -> Result<(), IntegratorError> {
        let last = self.tab.stages() - 1;
        let lane = &mut self.lanes[l];
        if lane.fsal_pending {
            lane.fsal_pending = false;
            for c in 0..N {
                let x = self.k[last].at(c, l);
                self.k[0].row_mut(c)[l] = x;
            }
        }
        lane.h = lane.h_next.min(self.settings.h_max);
        lane.t_stop = t_stop;
        lane.rejected_before = false;
        lane.nonfinite = false;
        self.set_attempt(l)
    }

    /// The top of [`Stepper::step`]'s loop for lane `l`: the step limit,
    /// landing on the stop, a step too small to advance.
    fn set_attempt(&mut self, l: usize) -> Result<(), IntegratorError> {
        let lane = &mut self.lanes[l];
        (lane.h, lane.landing) = attempt(&self.settings, lane.stats, (lane.t, lane.h, lane.t_stop), lane.nonfinite)?;
        self.t_att[l] = lane.t;
        self.h_att[l] = lane.h;
        Ok(())
    }

    /// Moves lane `from` (set up for its next attempt) into slot `to`.
    pub fn move_lane(&mut self, from: usize, to: usize) {
        self.lanes[to] = self.lanes[from];
        self.t_att[to] = self.t_att[from];
        self.h_att[to] = self.h_att[from];
        self.y.move_lane(from, to);
        self.y_old.move_lane(from, to);
        self.k[0].move_lane(from, to);
    }

    /// The attempt of every lane `0..n` (each set up by
    /// [`Ensemble::begin_step`] or a rejection): all stages and the error
    /// sums, in one vectorised pass per stage.
    pub fn attempt_all(&mut self, n: usize, f: &mut impl EnsembleSystem<N>) {
        let tab = self.tab;
        let s = tab.stages();
        let last = s - 1;
        let n8 = n.div_ceil(LINE) * LINE;
        // The frozen rows are summed over the lanes before the line where
        // they freeze (exactly, as every row is elsewhere), the others over
        // all lanes.
        let (b8, frozen) = match f.frozen() {
            Some((b, rows)) if b < n && !rows.is_empty() => (b.div_ceil(LINE) * LINE, rows),
            _ => (n8, 0..0),
        };
        let lanes_of = |c: usize| if frozen.contains(&c) { b8 } else { n8 };
        let parts = [(0..frozen.start, n8), (frozen.clone(), b8), (frozen.end..N, n8)];
        for i in 1..s {
            let (done, rest) = self.k.split_at_mut(i);
            let cap = self.cap;
            let ks = Terms::of(done, tab.a[i]);
            for (rows, m) in parts.iter().filter(|(r, _)| !r.is_empty()) {
                stage_kernel(self.yi.all_mut(), self.y.all(), &self.h_att[..*m], ks.as_slice(), cap, rows.clone());
            }
            if i == last {
                // A frozen value is its own stage sum (y + Σ (b·h)·0).
                for c in frozen.clone() {
                    self.yi.row_mut(c)[b8..n8].copy_from_slice(&self.y.row(c)[b8..n8]);
                }
                let super::tableau::ErrorEstimate::Dop853 { e5, e3 } = tab.error;
                for (out, weights) in [(&mut self.r5, e5), (&mut self.r3, e3)] {
                    let ks = Terms::of(done, weights);
                    for (rows, m) in parts.iter().filter(|(r, _)| !r.is_empty()) {
                        error_kernel(out.all_mut(), ks.as_slice(), cap, *m, rows.clone());
                    }
                }
            }
            let ci = tab.c[i];
            for ((ts, &t), &h) in self.t_stage[..n8].iter_mut().zip(&self.t_att[..n8]).zip(&self.h_att[..n8]) {
                *ts = t + ci * h;
            }
            f.rhs(n, &self.t_stage, &self.yi, &mut rest[0]);
        }
        // Error sums over each lane's components in index order.
        let st = self.settings;
        self.sa[..n8].fill(0.0);
        self.sb[..n8].fill(0.0);
        for c in 0..N {
            // A frozen row's errors are zeros: (0·w)² adds nothing.
            let m = lanes_of(c);
            sums_kernel(
                &mut self.sa[..m],
                &mut self.sb[..m],
                (&self.y.row(c)[..m], &self.yi.row(c)[..m]),
                (&self.r5.row(c)[..m], &self.r3.row(c)[..m]),
                st.atol,
                st.rtol,
            );
        }
        let yi: [&[f64]; N] = std::array::from_fn(|c| &self.yi.row(c)[..n8]);
        control_kernel(
            (&self.sa[..n8], &self.sb[..n8], &self.h_att[..n8]),
            &yi,
            &mut self.err[..n8],
            &mut self.fac[..n8],
            &mut self.finite[..n8],
            &st,
        );
    }

    /// The outcome of lane `l`'s attempt ([`Stepper::step`]'s test and
    /// controller): accepted, or rejected with the next attempt set up.
    fn conclude(&mut self, l: usize) -> Result<Attempt, IntegratorError> {
        debug_assert!(self.tab.error_order + 1 == 8, "the vectorised controller takes the 8th root");
        let h = self.lanes[l].h;
        let (err, fac) = (self.err[l], self.fac[l]);
        let lane = &mut self.lanes[l];
        lane.stats.evaluations += self.tab.stages() as u64 - 1;
        if !self.finite[l] {
            lane.stats.rejected += 1;
            lane.rejected_before = true;
            lane.nonfinite = true;
            lane.h *= 0.25;
            self.set_attempt(l)?;
            return Ok(Attempt::Rejected);
        }
        if err <= 1.0 {
            lane.stats.accepted += 1;
            lane.t_old = lane.t;
            lane.t = if lane.landing { lane.t_stop } else { lane.t + h };
            lane.h_last = h;
            lane.h_next = next_step(h, fac, lane.rejected_before);
            lane.fsal_pending = true;
            return Ok(Attempt::Accepted);
        }
        lane.stats.rejected += 1;
        lane.rejected_before = true;
        lane.h *= fac.min(1.0);
        self.set_attempt(l)?;
        Ok(Attempt::Rejected)
    }

    /// The outcome of every lane's attempt ([`Stepper::step`]'s test and
    /// controller) into `out`: accepted (the lane at its new time and state),
    /// rejected with the next attempt set up, or an error.
    pub fn conclude_all(&mut self, n: usize, out: &mut Vec<Result<Attempt, IntegratorError>>) {
        out.clear();
        for l in 0..n {
            let r = self.conclude(l);
            self.accepted[l] = r == Ok(Attempt::Accepted);
            out.push(r);
        }
        let n8 = n.div_ceil(LINE) * LINE;
        self.accepted[n..n8].fill(false);
        for c in 0..N {
            commit_kernel(
                &self.accepted[..n8],
                &mut self.y_old.row_mut(c)[..n8],
                &mut self.y.row_mut(c)[..n8],
                &self.yi.row(c)[..n8],
            );
        }
    }

    /// The dense output of the last accepted step of each lane of `ids`,
    /// into `out` in that order: the fixed-size stepper's construction
    /// (`LastStep::build_dense`), the lanes' stages gathered to the front and
    /// combined in vectorised passes.
    pub fn dense_many(&mut self, ids: &[usize], f: &mut impl EnsembleSystem<N>, out: &mut Vec<Dense<N>>) {
        out.clear();
        let m = ids.len();
        if m == 0 {
            return;
        }
        let tab = self.tab;
        let s = tab.stages();
        let m8 = m.div_ceil(LINE) * LINE;
        let sub = &mut self.sub;
        sub.ids.clear();
        sub.ids.extend_from_slice(ids);
        for (i, &l) in ids.iter().enumerate() {
            debug_assert!(self.lanes[l].fsal_pending, "dense output follows an accepted step");
            sub.t[i] = self.lanes[l].t_old;
            sub.h[i] = self.lanes[l].h_last;
            self.lanes[l].stats.evaluations += tab.dense.extra_c.len() as u64;
        }
        for i in m..m8 {
            sub.t[i] = sub.t[0];
            sub.h[i] = sub.h[0];
        }
        // Padding rows repeat the first lane (finite, ignored).
        sub.pick.clear();
        sub.pick.extend((0..m8).map(|i| ids[i.min(m - 1)]));
        sub.y_old.gather(&self.y_old, &sub.pick);
        sub.y.gather(&self.y, &sub.pick);
        for j in (0..s).filter(|&j| tab.dense_reads(j)) {
            sub.k[j].gather(&self.k[j], &sub.pick);
        }
        for (e, (&ce, row)) in tab.dense.extra_c.iter().zip(tab.dense.extra_a).enumerate() {
            let (done, rest) = sub.k.split_at_mut(s + e);
            let ks = Terms::of(done, row);
            stage_kernel(sub.yi.all_mut(), sub.y_old.all(), &sub.h[..m8], ks.as_slice(), self.cap, 0..N);
            for ((ts, &t), &h) in sub.t_stage[..m8].iter_mut().zip(&sub.t[..m8]).zip(&sub.h[..m8]) {
                *ts = t + ce * h;
            }
            f.rhs_subset(&sub.ids, &sub.t_stage, &sub.yi, &mut rest[0]);
        }
        for c in 0..N {
            let (head, _) = sub.coef.split_at_mut(3);
            let [c0, c1, c2] = head else { unreachable!("three low coefficients") };
            low_coefficients_kernel(
                (&sub.y.row(c)[..m8], &sub.y_old.row(c)[..m8]),
                (&sub.k[0].row(c)[..m8], &sub.k[s - 1].row(c)[..m8], &sub.h[..m8]),
                &mut c0.row_mut(c)[..m8],
                &mut c1.row_mut(c)[..m8],
                &mut c2.row_mut(c)[..m8],
            );
        }
        for (i, row) in tab.dense.d.iter().enumerate() {
            let ks = Terms::of(&sub.k, row);
            stage_kernel(sub.coef[3 + i].all_mut(), sub.zero.all(), &sub.h[..m8], ks.as_slice(), self.cap, 0..N);
        }
        let n_coef = tab.dense_coefficients();
        for i in 0..m {
            let mut d = Interpolant::new(&SVector::<f64, N>::zeros());
            for (j, coef) in sub.coef.iter().enumerate().take(n_coef) {
                d.coef[j] = coef.lane(i);
            }
            d.n_coef = n_coef;
            d.t0 = sub.t[i];
            d.h = sub.h[i];
            d.y0 = sub.y_old.lane(i);
            out.push(d);
        }
    }

    pub fn t(&self, l: usize) -> f64 {
        self.lanes[l].t
    }

    pub fn t_old(&self, l: usize) -> f64 {
        self.lanes[l].t_old
    }

    pub fn y(&self, l: usize) -> SVector<f64, N> {
        self.y.lane(l)
    }

    pub fn y_old(&self, l: usize) -> SVector<f64, N> {
        self.y_old.lane(l)
    }

    /// f at the start of the last accepted step.
    pub fn f_old(&self, l: usize) -> SVector<f64, N> {
        self.k[0].lane(l)
    }

    /// f at the lane's state ([`Stepper::f`]).
    pub fn f(&self, l: usize) -> SVector<f64, N> {
        if self.lanes[l].fsal_pending {
            self.k[self.tab.stages() - 1].lane(l)
        } else {
            self.k[0].lane(l)
        }
    }

    pub fn stats(&self, l: usize) -> Stats {
        self.lanes[l].stats
    }

    /// Lane `l`'s stage `j` (a main stage of the last step).
    fn stage(&self, j: usize, l: usize) -> SVector<f64, N> {
        self.k[j].lane(l)
    }

    /// Re-takes lane `l`'s last accepted step to end at `t_new`
    /// ([`Stepper::redo_to`]).
    pub fn redo_to(&mut self, l: usize, f: &mut impl EnsembleSystem<N>, t_new: f64) -> Result<(), IntegratorError> {
        debug_assert!(self.lanes[l].fsal_pending, "redo_to must follow an accepted step");
        let tab = self.tab;
        let t_old = self.lanes[l].t_old;
        let h = t_new - t_old;
        let y0 = self.y_old.lane(l);
        let mut k: [SVector<f64, N>; MAX_STAGES] = [SVector::zeros(); MAX_STAGES];
        k[0] = self.stage(0, l);
        let mut yi = y0;
        for i in 1..tab.stages() {
            combine(&mut yi, Some(y0.as_slice()), &k[..i], tab.a[i], h);
            k[i] = f.rhs_one(l, t_old + tab.c[i] * h, &yi);
        }
        let lane = &mut self.lanes[l];
        lane.stats.evaluations += tab.stages() as u64 - 1;
        if !yi.iter().all(|x| x.is_finite()) {
            return Err(IntegratorError::NonFinite { t: t_old });
        }
        lane.t = t_new;
        lane.h_last = h;
        self.y.set_lane(l, &yi);
        for (j, kj) in k.iter().enumerate().take(tab.stages()).skip(1) {
            self.k[j].set_lane(l, kj);
        }
        Ok(())
    }
}

/// The non-zero weights of `weights` (zipped with `ks`, in stage order) with
/// their stages, on the stack.
struct Terms<'a> {
    items: [(f64, &'a [f64]); MAX_STAGES],
    n: usize,
}

impl<'a> Terms<'a> {
    /// The stages' whole data (every component's row), for the kernels
    /// that run over all components.
    #[inline]
    fn of<const N: usize>(ks: &'a [Rows<N>], weights: &[f64]) -> Terms<'a> {
        let mut t = Terms { items: [(0.0, &[]); MAX_STAGES], n: 0 };
        for (k, &w) in ks.iter().zip(weights) {
            if w != 0.0 {
                t.items[t.n] = (w, k.all());
                t.n += 1;
            }
        }
        t
    }

    #[inline]
    fn as_slice(&self) -> &[(f64, &'a [f64])] {
        &self.items[..self.n]
    }
}

/// `out[l] = y[l] + Σ_j (w_j·h[l])·k_j[l]` for every component's row (rows
/// `cap` apart, lanes `0..h.len()`), the terms in order, each sum as
/// [`combine`] makes it (products, then sums: never fused).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn stage_kernel(
    out: &mut [f64],
    y: &[f64],
    h: &[f64],
    terms: &[(f64, &[f64])],
    cap: usize,
    rows: std::ops::Range<usize>,
) {
    let n = h.len();
    for c in rows {
        let off = c * cap;
        let (out, y) = (&mut out[off..off + n], &y[off..off + n]);
        let mut i = 0;
        while i + LINE <= n {
            let mut acc: [f64; LINE] = y[i..i + LINE].try_into().expect("a whole line");
            let hl: [f64; LINE] = h[i..i + LINE].try_into().expect("a whole line");
            for &(w, k) in terms {
                let k = &k[off + i..off + i + LINE];
                for j in 0..LINE {
                    acc[j] += (w * hl[j]) * k[j];
                }
            }
            out[i..i + LINE].copy_from_slice(&acc);
            i += LINE;
        }
    }
}

/// `out[l] = Σ_j (w_j·1)·k_j[l]` from zero for every component's row (lanes
/// `0..n`), as [`combine`] makes an error combination.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn error_kernel(out: &mut [f64], terms: &[(f64, &[f64])], cap: usize, n: usize, rows: std::ops::Range<usize>) {
    for c in rows {
        let off = c * cap;
        let out = &mut out[off..off + n];
        let mut i = 0;
        while i + LINE <= n {
            let mut acc = [0.0; LINE];
            for &(w, k) in terms {
                let ws = w * 1.0;
                let k = &k[off + i..off + i + LINE];
                for j in 0..LINE {
                    acc[j] += ws * k[j];
                }
            }
            out[i..i + LINE].copy_from_slice(&acc);
            i += LINE;
        }
    }
}

/// Adds one component's squared scaled errors to the lanes' sums: the
/// weight `1/(atol + rtol·max(|y|, |yi|))` by [`recip::recip`] (the same
/// bits as the fixed-size stepper's weight), then `sa += (r5·w)²`,
/// `sb += (r3·w)²`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn sums_kernel(
    sa: &mut [f64],
    sb: &mut [f64],
    (y, yi): (&[f64], &[f64]),
    (r5, r3): (&[f64], &[f64]),
    atol: f64,
    rtol: f64,
) {
    let n = sa.len();
    let (sb, y, yi, r5, r3) = (&mut sb[..n], &y[..n], &yi[..n], &r5[..n], &r3[..n]);
    let mut ok = true;
    for i in 0..n {
        let s = atol + rtol * y[i].abs().max(yi[i].abs());
        ok &= recip::fast_ok(s);
    }
    if ok {
        for i in 0..n {
            let w = recip::recip_fast(atol + rtol * y[i].abs().max(yi[i].abs()));
            let (x, z) = (r5[i] * w, r3[i] * w);
            sa[i] += x * x;
            sb[i] += z * z;
        }
    } else {
        for i in 0..n {
            let w = recip::recip(atol + rtol * y[i].abs().max(yi[i].abs()));
            let (x, z) = (r5[i] * w, r3[i] * w);
            sa[i] += x * x;
            sb[i] += z * z;
        }
    }
}

/// The controller's view of each lane's attempt: the error norm
/// `|h|·e5²·sqrt(1/(N·(e5² + 0.01·e3²)))` (Hairer's DOP853 norm, the
/// denominator 1 where it is not positive), the step-size factor
/// `safety/err^(1/8)` clamped (by three square roots, as the fixed-size
/// stepper takes it; `fac_max` for a zero error), and whether the error and
/// the new state are finite.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn control_kernel<const N: usize>(
    (sa, sb, h): (&[f64], &[f64], &[f64]),
    yi: &[&[f64]; N],
    err: &mut [f64],
    fac: &mut [f64],
    finite: &mut [bool],
    st: &Settings,
) {
    let n = err.len();
    let (sa, sb, h, fac, finite) = (&sa[..n], &sb[..n], &h[..n], &mut fac[..n], &mut finite[..n]);
    for i in 0..n {
        let e = dop853_norm(h[i], sa[i], sb[i], N);
        err[i] = e;
        fac[i] = step_factor(st, e, 8);
        let mut ok = e.is_finite();
        for row in yi {
            ok &= row[i].is_finite();
        }
        finite[i] = ok;
    }
}

/// `y_old = y`, `y = yi` in the lanes whose attempt was accepted.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn commit_kernel(accepted: &[bool], y_old: &mut [f64], y: &mut [f64], yi: &[f64]) {
    let n = accepted.len();
    let (y_old, y, yi) = (&mut y_old[..n], &mut y[..n], &yi[..n]);
    for i in 0..n {
        let a = accepted[i];
        y_old[i] = if a { y[i] } else { y_old[i] };
        y[i] = if a { yi[i] } else { y[i] };
    }
}

/// The dense output's three low coefficients: Δy, h·f0 − Δy and
/// 2Δy − h·(f0 + f1).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn low_coefficients_kernel(
    (y, y_old): (&[f64], &[f64]),
    (k0, ks, h): (&[f64], &[f64], &[f64]),
    c0: &mut [f64],
    c1: &mut [f64],
    c2: &mut [f64],
) {
    let n = c0.len();
    let (y, y_old, k0, ks, h, c1, c2) = (&y[..n], &y_old[..n], &k0[..n], &ks[..n], &h[..n], &mut c1[..n], &mut c2[..n]);
    for i in 0..n {
        let dy = y[i] - y_old[i];
        c0[i] = dy;
        c1[i] = k0[i] * h[i] - dy;
        c2[i] = dy * 2.0 - (k0[i] + ks[i]) * h[i];
    }
}
