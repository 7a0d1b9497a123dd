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

use crate::integrator::{roots, Interpolant, IntegratorError, Lanes, Stepper, DOP853};
use crate::model::group::{Group, SHARED, SHARED_IN_STATE};
use crate::model::{Bore, Event, Motion, Phase};

use super::{sample_times, CaseError, Run, Simulation, ROOT_TOL};

/// The two ends of a piece of a group's solution.
pub struct GroupEnds<'a> {
    pub ta: f64,
    pub tb: f64,
    pub ya: &'a Lanes,
    pub yb: &'a Lanes,
    pub fa: &'a Lanes,
    pub fb: &'a Lanes,
}

/// A piece of a group's solution, within one phase; the dense output is
/// present when some observer asked for it.
pub struct GroupSegment<'a> {
    pub group: &'a Group,
    pub phase: Phase,
    pub ends: GroupEnds<'a>,
    pub dense: Option<&'a Interpolant<Lanes>>,
}

/// Something that consumes a group's solution as it is produced (the group
/// form of [`super::Observer`], with the same calls in the same order).
pub trait GroupObserver {
    fn start(&mut self, _group: &Group, _phase: Phase, _t: f64, _y: &Lanes) {}
    /// Whether this observer needs the dense output over a piece; every
    /// observer is asked once per piece, before [`GroupObserver::segment`].
    fn wants_dense(&mut self, ends: &GroupEnds) -> bool;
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

/// Whether an event of `phase` may lie in `(ta, tb]` (as for one case).
fn event_possible(group: &Group, phase: Phase, yb: &Lanes, tb: f64) -> bool {
    let model = &group.lead;
    if phase.motion == Motion::Held {
        return !model.events(phase).is_empty();
    }
    let y = Group::shared_state(yb.shared());
    model.events(phase).iter().any(|&ev| model.event_value(ev, phase.bore, tb, &y) <= 0.0)
}

/// Earliest event of `phase` in `(ta, tb]` on the shared components' dense
/// output, if any.
fn first_event(group: &Group, phase: Phase, dense: &Interpolant<Lanes>, ends: &GroupEnds) -> Option<(Event, f64)> {
    let model = &group.lead;
    let (ta, tb) = (ends.ta, ends.tb);
    let mut best: Option<(Event, f64)> = None;
    let ya = Group::shared_state(ends.ya.shared());
    let yb = Group::shared_state(ends.yb.shared());
    for &ev in model.events(phase) {
        let g = |t: f64| {
            let y = if t == tb {
                yb
            } else {
                let mut sh = [0.0; SHARED];
                dense.eval_into(t, 0..SHARED, &mut sh);
                Group::shared_state(&sh)
            };
            model.event_value(ev, phase.bore, t, &y)
        };
        let mut t_prev = ta;
        let mut g_prev = model.event_value(ev, phase.bore, ta, &ya);
        for t in sample_times(ta, tb).skip(1) {
            if best.is_some_and(|(_, t_best)| t_prev >= t_best) {
                break;
            }
            let gt = g(t);
            if (g_prev > 0.0 && gt <= 0.0) || (g_prev == 0.0 && gt < 0.0) {
                let root = roots::brent(g, t_prev, g_prev, t, gt, ROOT_TOL);
                if best.is_none_or(|(_, t_best)| root < t_best) {
                    best = Some((ev, root));
                }
                break;
            }
            t_prev = t;
            g_prev = gt;
        }
    }
    best
}

/// Integrates every case of `group` from t = 0 to `sim.t_end`, feeding
/// `observers`. `sim` must have been validated against the guns.
pub fn run_group(group: &Group, sim: &Simulation, observers: &mut [&mut dyn GroupObserver]) -> Result<Run, GroupError> {
    let model = &group.lead;
    let mut rk: Stepper<Lanes> = Stepper::with_template(&DOP853, sim.settings(), &group.zeros());
    let mut phase = model.initial_phase();
    let mut y = group.initial_state();
    let mut t = 0.0;
    let mut stops: Vec<f64> = model.breakpoints().into_iter().filter(|&b| b > 0.0 && b < sim.t_end).collect();
    stops.push(sim.t_end);
    let mut stop_idx = 0;
    let mut events = 0u32;
    let t_g = model.gun.t_g;
    // As for one case: an integrator that stalls where some lane's J is zero
    // to working precision stalled because of it.
    let fail = |e: IntegratorError, phase: Phase, t: f64, y: &Lanes| {
        let (lane, j) = group.min_inertia(phase.bore, y);
        if j <= 1e-9 * group.model(lane).gun.J_k0 {
            GroupError { lane, error: CaseError::InertiaNotPositive { t, j } }
        } else {
            GroupError { lane: 0, error: CaseError::Integrator { source: e, j: group.inertia(phase.bore, y, 0) } }
        }
    };
    let not_positive = |phase: Phase, t: f64, y: &Lanes| -> Result<(), GroupError> {
        let (lane, j) = group.min_inertia(phase.bore, y);
        if j > 0.0 {
            Ok(())
        } else {
            Err(GroupError { lane, error: CaseError::InertiaNotPositive { t, j } })
        }
    };

    for o in observers.iter_mut() {
        o.start(group, phase, t, &y);
    }
    rk.restart(&mut group.system(phase), t, y.clone(), sim.t_end).map_err(|e| fail(e, phase, t, &y))?;

    while t < sim.t_end {
        let t_stop = stops[stop_idx];
        let mut f = group.system(phase);
        rk.step(&mut f, t_stop).map_err(|e| fail(e, phase, rk.t(), rk.y()))?;
        let ta = rk.t_old();
        let hit = if event_possible(group, phase, rk.y(), rk.t()) {
            rk.prepare_dense(&mut f);
            let ends = GroupEnds { ta, tb: rk.t(), ya: rk.y_old(), yb: rk.y(), fa: rk.f_old(), fb: rk.f() };
            first_event(group, phase, rk.interpolant(), &ends)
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
            let mut want = false;
            {
                let ends = GroupEnds { ta, tb, ya: rk.y_old(), yb: rk.y(), fa: rk.f_old(), fb: rk.f() };
                for o in observers.iter_mut() {
                    want |= o.wants_dense(&ends);
                }
            }
            if want {
                rk.prepare_dense(&mut f);
            }
            let ends = GroupEnds { ta, tb, ya: rk.y_old(), yb: rk.y(), fa: rk.f_old(), fb: rk.f() };
            let seg = GroupSegment { group, phase, ends, dense: if want { Some(rk.interpolant()) } else { None } };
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
            rk.restart(&mut group.system(phase), t, y.clone(), sim.t_end).map_err(|e| fail(e, phase, t, &y))?;
        }
    }
    for o in observers.iter_mut() {
        o.finish(t, &y);
    }
    Ok(Run { stats: rk.stats(), events })
}
