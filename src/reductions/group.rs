//! [`Reductions`] of every case of a group, reduced while integrating, by
//! the same rules as the single-case [`Reducer`](super::Reducer): extrema
//! are roots of each case's γ̇ on the group's dense output.
//!
//! The state is kept as arrays over the lanes; each lane goes through the
//! single-case reducer's steps in the same order, so a group of one reduces
//! to the single-case numbers bit for bit.

use super::{sign, Reductions};
use crate::integrator::Lanes;
use crate::model::group::{Group, G_VP, G_X, L_GAMMA, L_GAMMA_DOT};
use crate::model::{Event, Motion, Phase};
use crate::solve::group::{DenseNeed, GroupEnds, GroupError, GroupObserver, GroupSegment};
use crate::solve::{self, Run};

/// The group observer that computes every lane's [`Reductions`].
#[derive(Debug, Clone)]
pub struct GroupReducer {
    max: Vec<(f64, f64)>,
    min: Vec<(f64, f64)>,
    first_extremum: Vec<Option<f64>>,
    maxima: Vec<u64>,
    t_first_max: Vec<f64>,
    t_last_max: Vec<f64>,
    last_sign: Vec<f64>,
    search: Vec<bool>,
    any_search: bool,
    /// Scratch: every lane's γ̇ at the bracketing times of a step.
    samples: Vec<f64>,
    /// γ and γ̇ of each lane at exit; the muzzle velocity is shared.
    exit: Vec<(f64, f64)>,
    muzzle_velocity: Option<f64>,
    recoil_stop: Option<(f64, f64)>,
    locked: bool,
}

impl GroupReducer {
    pub fn new(lanes: usize) -> GroupReducer {
        GroupReducer {
            max: vec![(f64::NEG_INFINITY, f64::NAN); lanes],
            min: vec![(f64::INFINITY, f64::NAN); lanes],
            first_extremum: vec![None; lanes],
            maxima: vec![0; lanes],
            t_first_max: vec![f64::NAN; lanes],
            t_last_max: vec![f64::NAN; lanes],
            last_sign: vec![0.0; lanes],
            search: vec![false; lanes],
            any_search: false,
            samples: Vec::new(),
            exit: vec![(f64::NAN, f64::NAN); lanes],
            muzzle_velocity: None,
            recoil_stop: None,
            locked: false,
        }
    }

    #[inline]
    fn candidate(&mut self, l: usize, t: f64, gamma: f64) {
        if gamma > self.max[l].0 {
            self.max[l] = (gamma, t);
        }
        if gamma < self.min[l].0 {
            self.min[l] = (gamma, t);
        }
    }

    fn extremum(&mut self, l: usize, t: f64, gamma: f64, is_max: bool) {
        self.candidate(l, t, gamma);
        if self.first_extremum[l].is_none() {
            self.first_extremum[l] = Some(gamma);
        }
        if is_max {
            if self.maxima[l] == 0 {
                self.t_first_max[l] = t;
            }
            self.maxima[l] += 1;
            self.t_last_max[l] = t;
        }
    }

    /// The reductions of lane `l`.
    pub fn finish_lane(&self, group: &Group, l: usize) -> Reductions {
        let info = group.info(l);
        let (gamma_exit, gamma_dot_exit) = self.exit[l];
        let muzzle_velocity = self.muzzle_velocity.unwrap_or(f64::NAN);
        let (t_recoil, recoil_length) = match (self.recoil_stop, self.locked) {
            (Some((t, x)), _) => (t, x),
            (None, true) => (f64::NAN, 0.0),
            (None, false) => (f64::NAN, f64::NAN),
        };
        let (max, min, maxima) = (self.max[l], self.min[l], self.maxima[l]);
        let frequency_hz =
            if maxima >= 2 { (maxima - 1) as f64 / (self.t_last_max[l] - self.t_first_max[l]) } else { f64::NAN };
        let initial_direction = match self.first_extremum[l] {
            Some(g) if g > 0.0 => 1,
            Some(g) if g < 0.0 => -1,
            _ => 0,
        };
        Reductions {
            gamma_max: max.0,
            t_gamma_max: max.1,
            gamma_min: min.0,
            t_gamma_min: min.1,
            peak_to_peak: max.0 - min.0,
            abs_max: max.0.abs().max(min.0.abs()),
            initial_direction,
            gamma_exit,
            gamma_dot_exit,
            frequency_hz,
            f_n0_hz: info.f_n0,
            f_d0_hz: info.f_d0,
            zeta0: info.zeta0,
            c: info.c,
            muzzle_velocity,
            recoil_length,
            t_recoil,
        }
    }
}

impl GroupObserver for GroupReducer {
    fn start(&mut self, _group: &Group, phase: Phase, t: f64, y: &Lanes) {
        self.locked = phase.motion == Motion::Locked;
        for l in 0..y.lanes() {
            self.candidate(l, t, y.comp(L_GAMMA)[l]);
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
        // Lanes not searched: only the sign of γ̇ at the end (branch-free).
        let any = self.any_search;
        for ((last, &g), &searched) in self.last_sign.iter_mut().zip(yb_dot).zip(&self.search) {
            let s = sign(g);
            let keep = (any && searched) || s == 0.0;
            *last = if keep { *last } else { s };
        }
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
        for i in 0..n {
            let l = dense.lane(i);
            if !self.search[l] {
                continue;
            }
            let mut t_prev = e.ta;
            let mut g_prev = ya_dot[l];
            for (k, &t) in times.iter().enumerate() {
                let g = self.samples[k * n + i];
                let s = sign(g);
                let last = self.last_sign[l];
                if s != 0.0 && s != last && last != 0.0 {
                    // γ̇ changed sign in [t_prev, t]: an extremum of γ.
                    let root = if g_prev == 0.0 {
                        t_prev
                    } else {
                        dense.poly(L_GAMMA_DOT, i).root(t_prev, g_prev, t, g, solve::ROOT_TOL)
                    };
                    let gamma = dense.poly(L_GAMMA, i).eval(root);
                    self.extremum(l, root, gamma, last > 0.0);
                }
                if s != 0.0 {
                    self.last_sign[l] = s;
                }
                t_prev = t;
                g_prev = g;
            }
        }
    }

    fn event(&mut self, event: Event, t: f64, y: &Lanes) {
        if event == Event::RecoilStops && self.recoil_stop.is_none() {
            self.recoil_stop = Some((t, y.shared()[G_X]));
        }
    }

    fn exit(&mut self, _t: f64, y: &Lanes) {
        self.muzzle_velocity = Some(y.shared()[G_VP]);
        for l in 0..y.lanes() {
            self.exit[l] = (y.comp(L_GAMMA)[l], y.comp(L_GAMMA_DOT)[l]);
        }
    }

    fn finish(&mut self, t: f64, y: &Lanes) {
        for l in 0..y.lanes() {
            self.candidate(l, t, y.comp(L_GAMMA)[l]);
        }
    }
}

/// Solves a group and reduces every case; `extra` observers (a series
/// sampler, say) see the same solution.
pub fn simulate_group(
    group: &Group,
    sim: &solve::Simulation,
    extra: &mut [&mut dyn GroupObserver],
) -> Result<(Vec<Reductions>, Run), GroupError> {
    let mut reducer = GroupReducer::new(group.len());
    let run = {
        let mut observers: Vec<&mut dyn GroupObserver> = Vec::with_capacity(1 + extra.len());
        observers.push(&mut reducer);
        for o in extra.iter_mut() {
            observers.push(&mut **o);
        }
        solve::group::run_group(group, sim, &mut observers)?
    };
    Ok(((0..group.len()).map(|l| reducer.finish_lane(group, l)).collect(), run))
}
