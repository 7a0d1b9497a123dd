//! [`Reductions`] of every case of a group, reduced while integrating, by
//! the same rules as the single-case [`Reducer`](super::Reducer): extrema
//! are roots of each case's γ̇ on the group's dense output.
//!
//! The state is kept as arrays over the lanes; each lane goes through the
//! single-case reducer's steps in the same order, so a lane's reductions
//! are what the single-case reducer makes of the same solution.

use super::{bracket, rest_start, sign, sign_step, Bracketed, Extrema, GearStats, Reductions};
use crate::gun::PressureFigures;
use crate::integrator::{Lanes, PolyBatch};
use crate::model::group::{Group, G_S, G_VP, G_X, L_GAMMA, L_GAMMA_DOT};
use crate::model::{Event, Motion, Phase};
use crate::solve::group::{DenseNeed, GroupEnds, GroupError, GroupObserver, GroupSegment};
use crate::solve::{self, Run};

/// The group observer that computes every lane's [`Reductions`].
#[derive(Debug, Clone)]
pub struct GroupReducer {
    extrema: Vec<Extrema>,
    /// Per lane: the sign of γ̇ where it was last non-zero, and whether the
    /// current piece may hold an extremum (arrays, so they vectorise).
    last_sign: Vec<f64>,
    search: Vec<bool>,
    any_search: bool,
    /// Scratch: every lane's γ̇ at the bracketing times of a step, and per
    /// interpolant lane its sign state, start from rest and sign changes.
    samples: Vec<f64>,
    lane_last: Vec<f64>,
    lane_rest: Vec<bool>,
    lane_changes: Vec<u32>,
    /// Scratch: the extrema of a step across lanes, located together.
    found: Found,
    /// γ and γ̇ of each lane at exit; the muzzle velocity is shared.
    exit: Vec<(f64, f64)>,
    muzzle_velocity: Option<f64>,
    /// The projectile's travel at exit (shared).
    s_exit: f64,
    /// The group's pressure figures (shared: one kinematics).
    figures: Option<PressureFigures>,
    recoil_stop: Option<(f64, f64)>,
    locked: bool,
}

impl GroupReducer {
    /// A reducer for `lanes` cases solved at `sim`'s tolerances.
    pub fn new(lanes: usize, sim: &solve::Simulation) -> GroupReducer {
        GroupReducer {
            extrema: vec![Extrema::new(sim.atol, sim.rtol); lanes],
            last_sign: vec![0.0; lanes],
            search: vec![false; lanes],
            any_search: false,
            samples: Vec::new(),
            lane_last: Vec::new(),
            lane_rest: Vec::new(),
            lane_changes: Vec::new(),
            found: Found::default(),
            exit: vec![(f64::NAN, f64::NAN); lanes],
            muzzle_velocity: None,
            s_exit: f64::NAN,
            figures: None,
            recoil_stop: None,
            locked: false,
        }
    }

    /// The reductions of lane `l`.
    pub fn finish_lane(&self, group: &Group, l: usize) -> Reductions {
        let i = group.info(l);
        let (gamma_exit, gamma_dot_exit) = self.exit[l];
        let figures = self.figures.unwrap_or_else(|| group.lead.gun.pressure_figures());
        self.extrema[l].reductions(
            (gamma_exit, gamma_dot_exit, self.muzzle_velocity.unwrap_or(f64::NAN), i.x_p0 + self.s_exit),
            self.recoil_stop,
            self.locked,
            (i.f_n0, i.f_d0, i.zeta0, i.c),
            // A group's cases have no clearance (solved alone otherwise).
            GearStats::default(),
            figures,
        )
    }
}

impl GroupObserver for GroupReducer {
    fn start(&mut self, group: &Group, phase: Phase, t: f64, y: &Lanes) {
        self.locked = phase.motion == Motion::Locked;
        self.figures = Some(group.lead.gun.pressure_figures());
        for l in 0..y.lanes() {
            self.extrema[l].candidate(t, y.comp(L_GAMMA)[l]);
            self.last_sign[l] = sign(y.comp(L_GAMMA_DOT)[l]);
        }
    }

    fn wants_dense(&mut self, e: &GroupEnds, lanes: &mut [bool]) -> DenseNeed {
        let h = e.tb - e.ta;
        let (a, b) = (e.ya.comp(L_GAMMA_DOT), e.yb.comp(L_GAMMA_DOT));
        let (fa, fb) = (e.fa.comp(L_GAMMA_DOT), e.fb.comp(L_GAMMA_DOT));
        self.any_search = super::may_have_extremum_lanes(a, b, fa, fb, h, &mut self.search);
        if !self.any_search {
            return DenseNeed::None;
        }
        for (m, &s) in lanes.iter_mut().zip(&self.search) {
            *m |= s;
        }
        DenseNeed::Lanes
    }

    fn segment(&mut self, seg: &GroupSegment) {
        let e = &seg.ends;
        let yb_dot = e.yb.comp(L_GAMMA_DOT);
        let ya_dot = e.ya.comp(L_GAMMA_DOT);
        let fa_dot = e.fa.comp(L_GAMMA_DOT);
        // Lanes not searched: only the sign of γ̇ at the end (branch-free).
        let any = self.any_search;
        sign_updates(&mut self.last_sign, yb_dot, &self.search, any);
        let dense = match seg.dense {
            Some(d) if self.any_search => d,
            _ => return,
        };
        // γ̇ of the interpolant's lanes at the bracketing times, one
        // vectorised pass per time (the values evaluating each lane alone
        // would give).
        let n = dense.len();
        let mut times = [0.0; solve::BRACKET_SAMPLES];
        for (x, t) in times.iter_mut().zip(solve::sample_times(e.ta, e.tb).skip(1)) {
            *x = t;
        }
        // Grown only, never refilled: every value read is written below.
        if self.samples.len() < times.len() * n {
            self.samples.resize(times.len() * n, 0.0);
        }
        for (k, &t) in times.iter().enumerate() {
            let row = &mut self.samples[k * n..(k + 1) * n];
            if t == e.tb {
                for (i, x) in row.iter_mut().enumerate() {
                    *x = yb_dot[dense.lane(i)];
                }
            } else {
                dense.eval_comp(t, L_GAMMA_DOT, row);
            }
        }
        // The sign changes of every interpolant lane by the single-case rule
        // ([`super::sign_changes`]), one vectorised pass per sample time;
        // then the extrema where a lane has some, in its time order.
        self.lane_last.resize(n, 0.0);
        self.lane_rest.resize(n, false);
        self.lane_changes.clear();
        self.lane_changes.resize(n, 0);
        for i in 0..n {
            let l = dense.lane(i);
            (self.lane_rest[i], self.lane_last[i]) = rest_start(self.last_sign[l], ya_dot[l], fa_dot[l]);
        }
        for k in 0..times.len() {
            sign_change_row(&self.samples[k * n..(k + 1) * n], &mut self.lane_last, &mut self.lane_changes, k as u32);
        }
        // Every extremum of the step, in each lane's time order; their roots
        // and values are then found for all lanes at once.
        let f = &mut self.found;
        f.clear();
        for i in 0..n {
            let l = dense.lane(i);
            if !self.search[l] {
                continue;
            }
            self.last_sign[l] = self.lane_last[i];
            let mut changes = self.lane_changes[i];
            if changes == 0 {
                continue;
            }
            let mut values = [0.0; solve::BRACKET_SAMPLES];
            for (k, v) in values.iter_mut().enumerate() {
                *v = self.samples[k * n + i];
            }
            while changes != 0 {
                let k = changes.trailing_zeros() as usize;
                changes &= changes - 1;
                let (at, is_max) = bracket(k, self.lane_rest[i], (e.ta, ya_dot[l]), &times, &values);
                f.lane.push(l);
                f.dense_lane.push(i);
                f.is_max.push(is_max);
                match at {
                    Bracketed::Root { a, fa, b, fb } => {
                        f.rooted.push(f.t.len());
                        f.rooted_lane.push(i);
                        f.t.push(f64::NAN);
                        for (v, x) in [&mut f.a, &mut f.fa, &mut f.b, &mut f.fb].into_iter().zip([a, fa, b, fb]) {
                            v.push(x);
                        }
                    }
                    Bracketed::At(t) => f.t.push(t),
                }
            }
        }
        if f.lane.is_empty() {
            return;
        }
        dense.polys(L_GAMMA_DOT, &f.rooted_lane, &mut f.dots);
        f.dots.roots(&f.a, &f.fa, &f.b, &f.fb, solve::ROOT_TOL, &mut f.roots);
        for (&j, &r) in f.rooted.iter().zip(&f.roots) {
            f.t[j] = r;
        }
        dense.polys(L_GAMMA, &f.dense_lane, &mut f.gammas);
        f.gammas.eval(&f.t, &mut f.values);
        for j in 0..f.lane.len() {
            self.extrema[f.lane[j]].extremum(f.t[j], f.values[j], f.is_max[j]);
        }
    }

    fn event(&mut self, event: Event, t: f64, y: &Lanes) {
        if event == Event::RecoilStops && self.recoil_stop.is_none() {
            self.recoil_stop = Some((t, y.shared()[G_X]));
        }
    }

    fn exit(&mut self, _t: f64, y: &Lanes) {
        self.muzzle_velocity = Some(y.shared()[G_VP]);
        self.s_exit = y.shared()[G_S];
        for l in 0..y.lanes() {
            self.exit[l] = (y.comp(L_GAMMA)[l], y.comp(L_GAMMA_DOT)[l]);
        }
    }

    fn finish(&mut self, t: f64, y: &Lanes) {
        for l in 0..y.lanes() {
            self.extrema[l].end(t, y.comp(L_GAMMA)[l]);
        }
    }
}

/// The extrema of one step across a group's lanes: for each, its lane,
/// kind and time (a root of γ̇ for those in `rooted`), then γ there.
#[derive(Debug, Clone, Default)]
struct Found {
    /// Group lane and interpolant lane.
    lane: Vec<usize>,
    dense_lane: Vec<usize>,
    is_max: Vec<bool>,
    t: Vec<f64>,
    values: Vec<f64>,
    gammas: PolyBatch,
    /// The extrema located as roots: their index, γ̇'s interpolant and
    /// bracket.
    rooted: Vec<usize>,
    rooted_lane: Vec<usize>,
    dots: PolyBatch,
    a: Vec<f64>,
    fa: Vec<f64>,
    b: Vec<f64>,
    fb: Vec<f64>,
    roots: Vec<f64>,
}

impl Found {
    fn clear(&mut self) {
        for v in [&mut self.t, &mut self.values, &mut self.a, &mut self.fa, &mut self.b, &mut self.fb, &mut self.roots]
        {
            v.clear();
        }
        for v in [&mut self.lane, &mut self.dense_lane, &mut self.rooted, &mut self.rooted_lane] {
            v.clear();
        }
        self.is_max.clear();
    }
}

/// One sample time `k` of [`super::sign_changes`] for every interpolant
/// lane: bit `k` of `changes` set where γ̇'s value in `row` changes sign.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn sign_change_row(row: &[f64], last: &mut [f64], changes: &mut [u32], k: u32) {
    let n = last.len();
    let (row, changes) = (&row[..n], &mut changes[..n]);
    for i in 0..n {
        let (change, next) = sign_step(last[i], row[i]);
        changes[i] |= (change as u32) << k;
        last[i] = next;
    }
}

/// `last` = the sign of `g` for every lane not `searched` (all lanes when
/// none is: `any` false) where `g` is not 0; the rest keep theirs.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn sign_updates(last: &mut [f64], g: &[f64], searched: &[bool], any: bool) {
    let n = last.len();
    let (g, searched) = (&g[..n], &searched[..n]);
    for i in 0..n {
        let s = sign(g[i]);
        let keep = (any & searched[i]) | (s == 0.0);
        last[i] = if keep { last[i] } else { s };
    }
}

/// Solves a group and reduces every case; `extra` observers (a series
/// sampler, say) see the same solution.
pub fn simulate_group(
    group: &Group,
    sim: &solve::Simulation,
    extra: &mut [&mut dyn GroupObserver],
) -> Result<(Vec<Reductions>, Run), GroupError> {
    let (reducer, run) = reduce_group(group, sim, extra)?;
    Ok(((0..group.len()).map(|l| reducer.finish_lane(group, l)).collect(), run))
}

/// [`simulate_group`] with the reducer itself returned, each lane's
/// [`Reductions`] to be taken with [`GroupReducer::finish_lane`] where it
/// is needed (the runner hands them straight to their rows).
pub fn reduce_group(
    group: &Group,
    sim: &solve::Simulation,
    extra: &mut [&mut dyn GroupObserver],
) -> Result<(GroupReducer, Run), GroupError> {
    let mut reducer = GroupReducer::new(group.len(), sim);
    let run = {
        let mut observers: Vec<&mut dyn GroupObserver> = Vec::with_capacity(1 + extra.len());
        observers.push(&mut reducer);
        for o in extra.iter_mut() {
            observers.push(&mut **o);
        }
        solve::group::run_group(group, sim, &mut observers)?
    };
    Ok((reducer, run))
}
