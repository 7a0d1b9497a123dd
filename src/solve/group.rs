//! The group driver: integrates a [`Group`] of cases that share their
//! kinematics as one system with shared steps, phase by phase, exactly as
//! [`run_case`](super::run_case) integrates one case: phase events are the
//! group's (they depend on the kinematics alone) and are located on the
//! dense output of the shared components; t_g and table nodes are hard
//! stops; every piece of the solution goes to observers as it is produced.
//!
//! Step-size control is over the whole group: a step is accepted only when
//! every case's own error estimate is within its tolerance (see
//! [`crate::integrator`]), so no case is solved less accurately than alone.

use crate::integrator::{IntegratorError, Interpolant, Lanes, Poly, PolyBatch, Stepper, SubsetDense, DOP853};
use crate::model::group::{Group, SHARED, SHARED_IN_STATE};
use crate::model::{Bore, Event, Phase};

use super::{event_possible, first_event, CaseError, Run, Simulation};

/// The two ends of a piece of a group's solution.
pub struct GroupEnds<'a> {
    pub ta: f64,
    pub tb: f64,
    pub ya: &'a Lanes,
    pub yb: &'a Lanes,
    pub fa: &'a Lanes,
    pub fb: &'a Lanes,
}

/// The dense output over a piece, for all lanes of the group or for the
/// lanes observers asked for.
#[derive(Clone, Copy)]
pub struct LaneDense<'a> {
    interp: &'a Interpolant<Lanes>,
    /// Group lane of each interpolant lane; `None`: every lane, in order.
    lanes: Option<&'a [usize]>,
}

impl<'a> LaneDense<'a> {
    /// How many lanes the interpolant holds.
    pub fn len(&self) -> usize {
        self.interp.start().lanes()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The group lane of interpolant lane `i`.
    #[inline]
    pub fn lane(&self, i: usize) -> usize {
        self.lanes.map_or(i, |l| l[i])
    }

    /// Per-case component `comp` of interpolant lane `i` as a polynomial.
    #[inline]
    pub fn poly(&self, comp: usize, i: usize) -> Poly {
        self.interp.poly(self.interp.start().index(comp, i))
    }

    /// Per-case component `comp` of interpolant lanes `lanes`, as a batch of
    /// polynomials (polynomial `i` is `self.poly(comp, lanes[i])`).
    #[inline]
    pub fn polys(&self, comp: usize, lanes: &[usize], batch: &mut PolyBatch) {
        batch.gather(self.interp, comp, lanes)
    }

    /// Component `comp` of every interpolant lane at `t`, into `out`.
    #[inline]
    pub fn eval_comp(&self, t: f64, comp: usize, out: &mut [f64]) {
        self.interp.eval_into(t, self.interp.start().range(comp), out)
    }
}

/// What an observer needs of a piece's dense output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum DenseNeed {
    None,
    /// Only the lanes it marked.
    Lanes,
    /// Every lane.
    All,
}

/// A piece of a group's solution, within one phase; the dense output is
/// present when some observer asked for it.
pub struct GroupSegment<'a> {
    pub group: &'a Group,
    pub phase: Phase,
    pub ends: GroupEnds<'a>,
    pub dense: Option<LaneDense<'a>>,
}

/// Something that consumes a group's solution as it is produced (the group
/// form of [`super::Observer`], with the same calls in the same order).
pub trait GroupObserver {
    fn start(&mut self, _group: &Group, _phase: Phase, _t: f64, _y: &Lanes) {}
    /// Whether this observer needs the dense output over a piece: for every
    /// lane, or for the lanes it sets in `lanes` (never clearing others').
    /// Every observer is asked once per piece, before [`GroupObserver::segment`].
    fn wants_dense(&mut self, ends: &GroupEnds, lanes: &mut [bool]) -> DenseNeed;
    fn segment(&mut self, seg: &GroupSegment);
    /// A phase event at `(t, y)` (state before snapping).
    fn event(&mut self, _event: Event, _t: f64, _y: &Lanes) {}
    /// The projectile leaves the muzzle at `(t_g, y)`.
    fn exit(&mut self, _t: f64, _y: &Lanes) {}
    fn finish(&mut self, _t: f64, _y: &Lanes) {}
}

/// A group solve that could not finish, and the lane whose failure it was
/// (the first lane when the failure is the group's as a whole).
#[derive(Debug, Clone, PartialEq)]
pub struct GroupError {
    pub lane: usize,
    pub error: CaseError,
}

/// Integrates every case of `group` from t = 0 to `sim.t_end`, feeding
/// `observers`. `sim` must have been validated against the guns.
pub fn run_group(group: &Group, sim: &Simulation, observers: &mut [&mut dyn GroupObserver]) -> Result<Run, GroupError> {
    let model = &group.lead;
    let mut rk: Stepper<Lanes> = Stepper::with_template(&DOP853, sim.settings(), &group.zeros());
    let mut phase = model.initial_phase();
    let mut y = group.initial_state();
    let mut t = 0.0;
    let stops = sim.stops(model);
    let mut stop_idx = 0;
    let mut events = 0u32;
    let t_g = model.gun.t_g;
    let mut mask = vec![false; group.len()];
    let mut active: Vec<usize> = Vec::with_capacity(group.len());
    let mut subset = SubsetDense::new(&group.zeros());
    let mut subset_evals = 0u64;
    // As for one case: an integrator that stalls where some lane's J is zero
    // to working precision stalled because of it.
    let fail = |e: IntegratorError, phase: Phase, t: f64, y: &Lanes| {
        let (lane, j) = group.min_inertia(phase.bore, y);
        if j <= 1e-9 * group.info(lane).j_k0 {
            GroupError { lane, error: CaseError::InertiaNotPositive { t, j } }
        } else {
            GroupError { lane: 0, error: CaseError::Integrator { source: e, j: group.inertia(phase.bore, y, 0) } }
        }
    };
    let not_positive = |phase: Phase, t: f64, y: &Lanes| -> Result<(), GroupError> {
        if group.inertia_positive(phase.bore, y) {
            return Ok(());
        }
        let (lane, j) = group.min_inertia(phase.bore, y);
        Err(GroupError { lane, error: CaseError::InertiaNotPositive { t, j } })
    };

    for o in observers.iter_mut() {
        o.start(group, phase, t, &y);
    }
    let mut f = group.system(phase);
    rk.restart(&mut f, t, y.clone(), sim.t_end).map_err(|e| fail(e, phase, t, &y))?;

    while t < sim.t_end {
        let t_stop = stops[stop_idx];
        rk.step(&mut f, t_stop).map_err(|e| fail(e, phase, rk.t(), rk.y()))?;
        let ta = rk.t_old();
        let yb_kin = Group::shared_state(rk.y().shared());
        let hit = if event_possible(model, phase, rk.t(), &yb_kin) {
            rk.prepare_dense(&mut f);
            let dense = rk.interpolant();
            // The event functions read the kinematics alone: the shared
            // components of the group's dense output.
            let state_at = |t: f64| {
                let mut sh = [0.0; SHARED];
                dense.eval_into(t, 0..SHARED, &mut sh);
                Group::shared_state(&sh)
            };
            let ya_kin = Group::shared_state(rk.y_old().shared());
            first_event(model, phase, (ta, &ya_kin), (rk.t(), &yb_kin), state_at)
        } else {
            None
        };
        if let Some((_, te)) = hit {
            if te < rk.t() {
                // Re-take the step to end at the event, at the method's order.
                rk.redo_to(&mut f, te).map_err(|e| fail(e, phase, ta, rk.y_old()))?;
            }
        }
        let tb = rk.t();
        not_positive(phase, tb, rk.y())?;
        {
            let mut need = DenseNeed::None;
            mask.fill(false);
            {
                let ends = GroupEnds { ta, tb, ya: rk.y_old(), yb: rk.y(), fa: rk.f_old(), fb: rk.f() };
                for o in observers.iter_mut() {
                    need = need.max(o.wants_dense(&ends, &mut mask));
                }
            }
            if need == DenseNeed::Lanes {
                active.clear();
                active.extend(mask.iter().enumerate().filter(|(_, &m)| m).map(|(l, _)| l));
                // From half the lanes on, the whole group's dense output
                // costs less than gathering the asked-for lanes' stages
                // (bench_1m: 2-4 % less CPU, BENCHMARKS.md); each lane's
                // interpolant is the same either way, bit for bit.
                if 2 * active.len() >= mask.len() {
                    need = DenseNeed::All;
                }
            }
            let dense = match need {
                DenseNeed::None => None,
                DenseNeed::All => {
                    rk.prepare_dense(&mut f);
                    Some(LaneDense { interp: rk.interpolant(), lanes: None })
                }
                DenseNeed::Lanes => {
                    subset_evals += subset.compute(&rk, &mut f, &active);
                    Some(LaneDense { interp: subset.interpolant(), lanes: Some(subset.lanes()) })
                }
            };
            let ends = GroupEnds { ta, tb, ya: rk.y_old(), yb: rk.y(), fa: rk.f_old(), fb: rk.f() };
            let seg = GroupSegment { group, phase, ends, dense };
            for o in observers.iter_mut() {
                o.segment(&seg);
            }
        }
        t = tb;
        // The state is copied out only where it is snapped or restarted from.
        if hit.is_some() || t == t_stop {
            y.clone_from(rk.y());
        }
        let mut restart = false;
        if let Some((ev, _)) = hit {
            events += 1;
            for o in observers.iter_mut() {
                o.event(ev, t, &y);
            }
            let (p, snapped) = model.after_event(phase, ev, t, &Group::shared_state(y.shared()));
            phase = p;
            for (i, &c) in SHARED_IN_STATE.iter().enumerate() {
                y.shared_mut()[i] = snapped[c];
            }
            restart = true;
        }
        if t == t_stop {
            stop_idx += 1;
            if t == t_g && phase.bore == Bore::In {
                for o in observers.iter_mut() {
                    o.exit(t, &y);
                }
                phase = model.after_exit(phase);
                not_positive(phase, t, &y)?;
            }
            restart = true;
        }
        if restart && t < sim.t_end {
            f.set_phase(phase);
            rk.restart(&mut f, t, y.clone(), sim.t_end).map_err(|e| fail(e, phase, t, &y))?;
        }
    }
    for o in observers.iter_mut() {
        o.finish(t, &y);
    }
    let mut stats = rk.stats();
    stats.evaluations += subset_evals;
    Ok(Run { stats, events })
}
