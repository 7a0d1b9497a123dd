//! The case driver: integrates one case phase by phase, locating phase events
//! on the dense output, stopping hard at breakpoints (t_g, table nodes), and
//! handing every piece of the solution to observers as it is produced.
//!
//! Nothing is stored: observers reduce or stream what they need, so memory per
//! case is constant whatever the horizon.

use thiserror::Error;

pub mod ensemble;
pub mod group;

use crate::integrator::{roots, Dense, IntegratorError, Rk, Settings, Stats, DOP853};
use crate::model::{Bore, Event, Gear, Model, Motion, Phase, State, GAMMA};

/// Samples per step used to bracket sign changes on the dense output, before
/// each bracket is narrowed by Brent's method.
pub const BRACKET_SAMPLES: usize = 8;
/// Absolute tolerance of located events and extrema, s (spec: ≤ 1e-10 s).
pub const ROOT_TOL: f64 = 1e-12;

/// How a case is integrated: horizon and tolerances, with defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Simulation {
    /// End of the simulated interval, s (default 0.5).
    pub t_end: f64,
    /// Relative tolerance (default 1e-8: reductions then agree with a 100×
    /// tighter solve to about 1e-8; see BENCHMARKS.md).
    pub rtol: f64,
    /// Absolute tolerance, same for all states (default 1e-12; the smallest
    /// state, γ, is of order 1e-3 rad).
    pub atol: f64,
    /// Largest step, s (default: unbounded).
    pub h_max: f64,
    /// Most steps per case (default 1e6).
    pub max_steps: u64,
}

impl Default for Simulation {
    fn default() -> Self {
        Simulation { t_end: 0.5, rtol: 1e-8, atol: 1e-12, h_max: f64::INFINITY, max_steps: 1_000_000 }
    }
}

/// A bad simulation setting (names the setting and the fix).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("simulation setting `{name}`: {msg}")]
pub struct SimulationError {
    pub name: &'static str,
    pub msg: String,
}

impl Simulation {
    /// Checks the settings against the gun they will run (t_end ≥ t_g).
    pub fn validate(&self, t_g: f64) -> Result<(), SimulationError> {
        let err = |name, msg: String| Err(SimulationError { name, msg });
        if !(self.t_end.is_finite() && self.t_end >= t_g) {
            return err("t_end", format!("must be finite and ≥ t_g = {t_g} s, got {}", self.t_end));
        }
        if !(self.rtol > 0.0 && self.rtol < 1.0) {
            return err("rtol", format!("must lie in (0, 1), got {}; 1e-8 is the default", self.rtol));
        }
        if !(self.rtol >= 1e-15) {
            return err("rtol", format!("{} is below what double precision resolves; use ≥ 1e-15", self.rtol));
        }
        if !(self.atol > 0.0 && self.atol.is_finite()) {
            return err("atol", format!("must be > 0, got {}; 1e-12 is the default", self.atol));
        }
        if !(self.h_max > 0.0) {
            return err("h_max", format!("must be > 0, got {}", self.h_max));
        }
        if self.max_steps == 0 {
            return err("max_steps", "must be ≥ 1".into());
        }
        Ok(())
    }

    /// Where a solve of `model` must stop: its breakpoints inside the
    /// horizon (t_g, table nodes), then t_end.
    pub(crate) fn stops(&self, model: &Model) -> Vec<f64> {
        let mut stops: Vec<f64> = model.breakpoints().into_iter().filter(|&b| b > 0.0 && b < self.t_end).collect();
        stops.push(self.t_end);
        stops
    }

    pub(crate) fn settings(&self) -> Settings {
        Settings {
            rtol: self.rtol,
            atol: self.atol,
            h_max: self.h_max,
            max_steps: self.max_steps,
            ..Settings::default()
        }
    }
}

/// Why one case ended without results; the case is reported as failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CaseError {
    #[error("J(t) = {j:e} kg·m² at t = {t:e} s: the elevating part's inertia reached zero; it must stay positive (check J_k0, x_R0, x_p0 and projectile_inertia)")]
    InertiaNotPositive { t: f64, j: f64 },
    #[error("{source} (J = {j:e} kg·m² there)")]
    Integrator { source: IntegratorError, j: f64 },
}

/// The two ends of a piece of the solution: times, states and derivatives.
pub struct Ends<'a> {
    pub ta: f64,
    pub tb: f64,
    pub ya: &'a State,
    pub yb: &'a State,
    pub fa: &'a State,
    pub fb: &'a State,
}

/// A piece of the solution handed to observers, within one phase. The dense
/// output is present when some observer asked for it ([`Observer::wants_dense`]).
pub struct Segment<'a> {
    pub model: &'a Model,
    pub phase: Phase,
    pub ends: Ends<'a>,
    pub dense: Option<&'a Dense<6>>,
}

/// The `BRACKET_SAMPLES + 1` bracketing times from `ta` to `tb`.
pub fn sample_times(ta: f64, tb: f64) -> impl Iterator<Item = f64> {
    (0..=BRACKET_SAMPLES).map(move |i| {
        if i == BRACKET_SAMPLES {
            tb
        } else {
            ta + (tb - ta) * (i as f64 / BRACKET_SAMPLES as f64)
        }
    })
}

/// Something that consumes a solution as it is produced.
pub trait Observer {
    /// The initial point.
    fn start(&mut self, _model: &Model, _phase: Phase, _t: f64, _y: &State) {}
    /// Whether this observer needs the dense output over a piece of the
    /// solution (computing it costs extra stages, so it is done on demand).
    /// Called once per piece, before [`Observer::segment`]; every observer
    /// is asked, so it may remember its answer.
    fn wants_dense(&mut self, ends: &Ends) -> bool;
    /// A new piece of the solution; consecutive segments share end points.
    fn segment(&mut self, seg: &Segment);
    /// A phase event took place at `(t, y)` (state before snapping).
    fn event(&mut self, _event: Event, _t: f64, _y: &State) {}
    /// The projectile leaves the muzzle at `(t_g, y)`.
    fn exit(&mut self, _t: f64, _y: &State) {}
    /// The end of the horizon.
    fn finish(&mut self, _t: f64, _y: &State) {}
}

/// What the driver reports besides what observers collected.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Run {
    pub stats: Stats,
    /// Phase events located (recoil end, battery, …).
    pub events: u32,
}

/// Whether an event of `phase` may lie in `(ta, tb]`, from the state `yb` at
/// `tb`. Outside `Held`, the event functions (V, X, −V) cannot return to
/// their phase's side within a step once they reach zero, so the end value
/// decides; `Held` events involve the bore force and are always searched.
/// (One rule for one case and a group: the event functions read only the
/// kinematic components.)
pub(crate) fn event_possible(model: &Model, phase: Phase, tb: f64, yb: &State) -> bool {
    if phase.motion == Motion::Held {
        return !model.recoil_events(phase).is_empty();
    }
    model.recoil_events(phase).iter().any(|&ev| model.event_value(ev, phase.bore, tb, yb) <= 0.0)
}

/// Whether a gear event of `phase` may lie in the step: the event functions
/// are ±(γ − boundary), with slopes ±γ̇, so γ may cross a boundary and come
/// back within one step; the Hermite model of each (the extremum screening's
/// rule) decides, besides a sign change at the ends.
pub(crate) fn gear_event_possible(
    model: &Model,
    phase: Phase,
    h: f64,
    (ya, fa): (&State, &State),
    (yb, fb): (&State, &State),
) -> bool {
    model.gear_events(phase).iter().any(|&ev| {
        let (ga, gb) = (model.event_value(ev, phase.bore, 0.0, ya), model.event_value(ev, phase.bore, 0.0, yb));
        // d/dt of s·(γ − b) is s·γ̇.
        let (_, s) = model.gear_boundary(ev);
        crate::integrator::roots::may_vanish(ga, gb, s * fa[GAMMA], s * fb[GAMMA], h)
    })
}

/// Earliest gear event of `phase` in `(ta, tb]`, if any. The event functions
/// are ±(γ − boundary), so they are sampled and located on the interpolant
/// of γ alone (`gamma`), shifted by the boundary.
pub(crate) fn first_gear_event(
    model: &Model,
    phase: Phase,
    (ta, ga): (f64, f64),
    (tb, gb): (f64, f64),
    gamma: crate::integrator::Poly,
) -> Option<(Event, f64)> {
    let mut best: Option<(Event, f64)> = None;
    for &ev in model.gear_events(phase) {
        let (boundary, s) = model.gear_boundary(ev);
        let p = gamma.shifted(boundary);
        let g = |t: f64| s * if t == tb { gb - boundary } else { p.eval(t) };
        let locate = |a: f64, fa: f64, b: f64, fb: f64| p.root(a, s * fa, b, s * fb, ROOT_TOL);
        if let Some(root) = crossing((ta, s * (ga - boundary)), tb, best.map(|b| b.1), g, locate) {
            if best.is_none_or(|(_, t_best)| root < t_best) {
                best = Some((ev, root));
            }
        }
    }
    best
}

/// Where in `(ta, tb]` an event function `g` (positive inside its phase)
/// first leaves its phase, unless only after `before`: bracketed on the
/// step's sample times and located by `locate(t, g(t), t', g(t'))`. A zero
/// at `ta` is where the phase began, not where it ends.
fn crossing(
    (ta, g_a): (f64, f64),
    tb: f64,
    before: Option<f64>,
    g: impl Fn(f64) -> f64,
    locate: impl Fn(f64, f64, f64, f64) -> f64,
) -> Option<f64> {
    let (mut t_prev, mut g_prev) = (ta, g_a);
    for t in sample_times(ta, tb).skip(1) {
        if before.is_some_and(|t_best| t_prev >= t_best) {
            return None;
        }
        let gt = g(t);
        if (g_prev > 0.0 && gt <= 0.0) || (g_prev == 0.0 && gt < 0.0) {
            return Some(locate(t_prev, g_prev, t, gt));
        }
        t_prev = t;
        g_prev = gt;
    }
    None
}

/// Earliest recoil event of `phase` in `(ta, tb]`, if any: bracketed on `state_at`
/// (the dense output) and located by Brent's method. `ya`, `yb` are the
/// step's end states.
pub(crate) fn first_event(
    model: &Model,
    phase: Phase,
    (ta, ya): (f64, &State),
    (tb, yb): (f64, &State),
    state_at: impl Fn(f64) -> State,
) -> Option<(Event, f64)> {
    let mut best: Option<(Event, f64)> = None;
    for &ev in model.recoil_events(phase) {
        let g = |t: f64| {
            let y = if t == tb { *yb } else { state_at(t) };
            model.event_value(ev, phase.bore, t, &y)
        };
        let locate = |a: f64, fa: f64, b: f64, fb: f64| roots::brent(g, a, fa, b, fb, ROOT_TOL);
        let g_a = model.event_value(ev, phase.bore, ta, ya);
        if let Some(root) = crossing((ta, g_a), tb, best.map(|b| b.1), g, locate) {
            if best.is_none_or(|(_, t_best)| root < t_best) {
                best = Some((ev, root));
            }
        }
    }
    best
}

/// The error of a case whose integrator stopped at `(t, y)` in `phase`: an
/// integrator that stalls where J is zero to working precision stalled
/// because of it.
pub(crate) fn integrator_failure(model: &Model, e: IntegratorError, phase: Phase, t: f64, y: &State) -> CaseError {
    let j = model.inertia(phase.bore, y).0;
    if j <= 1e-9 * model.gun.J_k0 {
        CaseError::InertiaNotPositive { t, j }
    } else {
        CaseError::Integrator { source: e, j }
    }
}

/// The observers of one case, told in turn (every one is asked for dense
/// output).
impl Observer for [&mut dyn Observer] {
    fn start(&mut self, model: &Model, phase: Phase, t: f64, y: &State) {
        self.iter_mut().for_each(|o| o.start(model, phase, t, y));
    }
    fn wants_dense(&mut self, ends: &Ends) -> bool {
        self.iter_mut().fold(false, |want, o| o.wants_dense(ends) | want)
    }
    fn segment(&mut self, seg: &Segment) {
        self.iter_mut().for_each(|o| o.segment(seg));
    }
    fn event(&mut self, event: Event, t: f64, y: &State) {
        self.iter_mut().for_each(|o| o.event(event, t, y));
    }
    fn exit(&mut self, t: f64, y: &State) {
        self.iter_mut().for_each(|o| o.exit(t, y));
    }
    fn finish(&mut self, t: f64, y: &State) {
        self.iter_mut().for_each(|o| o.finish(t, y));
    }
}

/// What ends a piece of the solution at its end `(t, y)`: its phase event
/// `hit` (the state snapped, the next phase), and where the piece ends at a
/// stop (`at_stop`) that is t_g in the bore, the exit. Updates `phase` and
/// `y`, tells the observers; returns whether the integrator restarts. One
/// rule for one case and an ensemble lane.
pub(crate) fn end_of_piece<O: Observer + ?Sized>(
    model: &Model,
    phase: &mut Phase,
    (t, y): (f64, &mut State),
    hit: Option<Event>,
    at_stop: bool,
    observers: &mut O,
) -> Result<bool, CaseError> {
    let mut restart = false;
    if let Some(ev) = hit {
        observers.event(ev, t, y);
        let (p, y_new) = model.after_event(*phase, ev, t, y);
        *phase = p;
        *y = y_new;
        restart = true;
    }
    if at_stop {
        if t == model.gun.t_g && phase.bore == Bore::In {
            observers.exit(t, y);
            *phase = model.after_exit(*phase);
            let (j, _) = model.inertia(phase.bore, y);
            if !(j > 0.0) {
                return Err(CaseError::InertiaNotPositive { t, j });
            }
        }
        restart = true;
    }
    Ok(restart)
}

/// Integrates one case from t = 0 to `sim.t_end`, feeding `observers`.
/// `sim` must have been validated against the gun.
pub fn run_case(model: &Model, sim: &Simulation, observers: &mut [&mut dyn Observer]) -> Result<Run, CaseError> {
    let mut rk: Rk<6> = Rk::new(&DOP853, sim.settings());
    let mut phase = model.initial_phase();
    let mut y = model.initial_state();
    let mut t = 0.0;
    let stops = sim.stops(model);
    let mut stop_idx = 0;
    let mut events = 0u32;
    let fail = |e: IntegratorError, phase: Phase, t: f64, y: &State| integrator_failure(model, e, phase, t, y);

    observers.start(model, phase, t, &y);
    rk.restart(&mut |t: f64, y: &State| model.rhs(phase, t, y), t, y, sim.t_end).map_err(|e| fail(e, phase, t, &y))?;

    while t < sim.t_end {
        let t_stop = stops[stop_idx];
        let ph = phase;
        let mut f = |t: f64, y: &State| model.rhs(ph, t, y);
        rk.step(&mut f, t_stop).map_err(|e| fail(e, phase, rk.t(), rk.y()))?;
        let (ta, ya, fa) = (rk.t_old(), *rk.y_old(), *rk.f_old());
        let (mut tb, mut yb) = (rk.t(), *rk.y());
        let gear = phase.gear != Gear::Linear && gear_event_possible(model, phase, tb - ta, (&ya, &fa), (&yb, rk.f()));
        let recoil = event_possible(model, phase, tb, &yb);
        let hit = if gear || recoil {
            let dense: &Dense<6> = rk.dense(&mut f);
            let r = if recoil { first_event(model, phase, (ta, &ya), (tb, &yb), |t| dense.eval(t)) } else { None };
            let g = if gear {
                first_gear_event(model, phase, (ta, ya[GAMMA]), (tb, yb[GAMMA]), dense.poly(GAMMA))
            } else {
                None
            };
            // Both kinds may fall in one step: the earliest ends it, and the
            // other is found again in the steps after.
            match (r, g) {
                (Some(a), Some(b)) => Some(if b.1 < a.1 { b } else { a }),
                (a, b) => a.or(b),
            }
        } else {
            None
        };
        if let Some((_, te)) = hit {
            if te < tb {
                // Re-take the step to end at the event, at the method's order.
                rk.redo_to(&mut f, te).map_err(|e| fail(e, phase, ta, &ya))?;
                tb = te;
                yb = *rk.y();
            }
        }
        let (j, _) = model.inertia(phase.bore, &yb);
        if !(j > 0.0) {
            return Err(CaseError::InertiaNotPositive { t: tb, j });
        }
        {
            let fb = *rk.f();
            let ends = Ends { ta, tb, ya: &ya, yb: &yb, fa: &fa, fb: &fb };
            let dense = if observers.wants_dense(&ends) { Some(rk.dense(&mut f)) } else { None };
            observers.segment(&Segment { model, phase, ends, dense });
        }
        t = tb;
        y = yb;
        let at_stop = t == t_stop;
        events += u32::from(hit.is_some());
        stop_idx += usize::from(at_stop);
        let restart = end_of_piece(model, &mut phase, (t, &mut y), hit.map(|h| h.0), at_stop, observers)?;
        if restart && t < sim.t_end {
            let ph = phase;
            rk.restart(&mut |t: f64, y: &State| model.rhs(ph, t, y), t, y, sim.t_end)
                .map_err(|e| fail(e, phase, t, &y))?;
        }
    }
    observers.finish(t, &y);
    Ok(Run { stats: rk.stats(), events })
}
