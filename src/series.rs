//! Time series sampled every `dt` from the dense output (for plots and the
//! `--series` file), streamed to a sink as the solution is produced.

use crate::integrator::Lanes;
use crate::model::group::{Group, L_GAMMA, L_GAMMA_DOT};
use crate::model::{Model, Phase, State};
use crate::solve::group::{DenseNeed, GroupEnds, GroupObserver, GroupSegment};
use crate::solve::{Ends, Observer, Segment};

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
