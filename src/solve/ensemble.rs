//! The ensemble driver: solves many cases that share nothing but their
//! structure ([`fits`](crate::model::ensemble::fits)), each in a lane of
//! its own with its own time, step size, phase, events and stops, their
//! attempts taken together in vectorised passes ([`Ensemble`]).
//!
//! Each lane runs [`run_case`](super::run_case)'s logic for its case, call
//! for call: the same steps, events located on its own dense output, the
//! same observer calls in the same order. A lane that finishes takes the
//! next case at once (refill), so lanes do not idle while others finish;
//! when no case is left the lanes still running are moved to the front and
//! the passes shorten. A case's result is its result solved alone, to the
//! bit, whichever lane and neighbours it had.

use crate::integrator::ensemble::{run_lanes, Attempt, Ensemble, LaneDriver};
use crate::integrator::{Dense, IntegratorError, DOP853};
use crate::model::ensemble::LaneModels;
use crate::model::{Event, Model, Phase, State};

use super::{
    end_of_piece, event_possible, first_event, integrator_failure, CaseError, Ends, Observer, Run, Segment, Simulation,
};

/// A lane's case: its observer and where it is in its horizon.
struct Case<O> {
    id: usize,
    obs: O,
    stops: Vec<f64>,
    stop_idx: usize,
    events: u32,
}

/// How a case ended: its id, model, observer and outcome.
pub type Ended<'a, O> = &'a mut dyn FnMut(usize, Model, O, Result<Run, CaseError>);

/// Solves cases `0..n` in at most `lanes` lanes: `case(i)` gives case `i`'s
/// model (which must [`fit`](crate::model::ensemble::fits)) and observer,
/// `ended` receives each back with its outcome as it finishes (in the order
/// they finish). `sim` must have been validated against every gun.
pub fn run_ensemble<O: Observer>(
    sim: &Simulation,
    lanes: usize,
    n: usize,
    case: &mut dyn FnMut(usize) -> (Model, O),
    ended: Ended<O>,
) {
    if n == 0 {
        return;
    }
    let cap = lanes.min(n).max(1);
    // One lane more than run: the spare a swap passes through.
    let mut ens: Ensemble<6> = Ensemble::new(&DOP853, sim.settings(), cap + 1);
    let mut models = LaneModels::new(ens.capacity());
    let mut cases: Vec<Option<Box<Case<O>>>> = (0..ens.capacity()).map(|_| None).collect();
    let mut d = Driver {
        sim,
        ens: &mut ens,
        models: &mut models,
        cases: &mut cases,
        case,
        ended,
        round: Round::default(),
        spare: cap,
    };
    run_lanes(&mut d, cap, n);
}

/// Which dense output a lane's step has, if any: from the event search or
/// made for its observers (an index into that batch).
#[derive(Debug, Clone, Copy)]
enum DenseAt {
    None,
    Events(usize),
    Observers(usize),
}

/// A lane's accepted step while its round is processed.
struct Step {
    l: usize,
    phase: Phase,
    ta: f64,
    tb: f64,
    ya: State,
    yb: State,
    fa: State,
    fb: State,
    hit: Option<(Event, f64)>,
    dense: DenseAt,
    /// Why the case ended during the step, if it did.
    failed: Option<CaseError>,
}

/// Scratch of a round, kept from one to the next.
#[derive(Default)]
struct Round {
    outcomes: Vec<Result<Attempt, IntegratorError>>,
    steps: Vec<Step>,
    ids: Vec<usize>,
    at: Vec<usize>,
    dense_events: Vec<Dense<6>>,
    dense_observers: Vec<Dense<6>>,
}

struct Driver<'a, 'b, O> {
    sim: &'a Simulation,
    ens: &'a mut Ensemble<6>,
    models: &'a mut LaneModels,
    /// Boxed, as the lanes' models: a case moves with its lane.
    cases: &'a mut Vec<Option<Box<Case<O>>>>,
    case: &'b mut dyn FnMut(usize) -> (Model, O),
    ended: Ended<'b, O>,
    round: Round,
    /// A lane no case runs in.
    spare: usize,
}

impl<O: Observer> LaneDriver for Driver<'_, '_, O> {
    /// Starts case `id` in the free lane `l`; false if it ended at once (its
    /// outcome reported).
    fn start(&mut self, l: usize, id: usize) -> bool {
        let sim = self.sim;
        let (model, mut obs) = (self.case)(id);
        let phase = model.initial_phase();
        let y = model.initial_state();
        let stops = sim.stops(&model);
        obs.start(&model, phase, 0.0, &y);
        let started = self.ens.start(l, &mut |t: f64, y: &State| model.rhs(phase, t, y), 0.0, y, sim.t_end);
        let started = started.and_then(|()| self.ens.begin_step(l, stops[0]));
        if let Err(e) = started {
            let err = integrator_failure(&model, e, phase, 0.0, &y);
            (self.ended)(id, model, obs, Err(err));
            return false;
        }
        self.models.set(l, model, phase);
        self.cases[l] = Some(Box::new(Case { id, obs, stops, stop_idx: 0, events: 0 }));
        true
    }

    /// Moves the running lane `from` into the free lane `to`.
    fn move_lane(&mut self, from: usize, to: usize) {
        self.ens.move_lane(from, to);
        self.models.move_lane(from, to);
        self.cases[to] = self.cases[from].take();
    }

    fn pass(&mut self, live: usize, free: &mut Vec<usize>) {
        self.partition(live);
        self.ens.attempt_all(live, self.models);
        let mut round = std::mem::take(&mut self.round);
        self.round(live, &mut round, free);
        self.round = round;
    }
}

impl<O: Observer> Driver<'_, '_, O> {
    /// Puts the lanes `0..live` in the bore before those out of it, by
    /// swaps (a lane's numbers are its own wherever it runs), so that the
    /// passes run the after-exit arithmetic alone on the second part
    /// ([`LaneModels::set_out_from`]). Lanes leave the bore once and start
    /// in it, so a pass swaps about as many lanes as started or left.
    fn partition(&mut self, live: usize) {
        let inside = |m: &LaneModels, l: usize| m.in_bore(l);
        let (mut i, mut j) = (0, live);
        loop {
            while i < j && inside(self.models, i) {
                i += 1;
            }
            while i < j && !inside(self.models, j - 1) {
                j -= 1;
            }
            if i >= j {
                break;
            }
            let (a, b, spare) = (i, j - 1, self.spare);
            self.move_lane(a, spare);
            self.move_lane(b, a);
            self.move_lane(spare, b);
            i += 1;
            j -= 1;
        }
        self.models.set_out_from(i);
    }

    /// Ends lane `l`'s case with `outcome`; the lane is free after.
    fn end(&mut self, l: usize, outcome: Result<Run, CaseError>) -> bool {
        let c = self.cases[l].take().expect("a running lane holds a case");
        let model = self.models.take(l);
        (self.ended)(c.id, model, c.obs, outcome);
        false
    }

    /// Every lane after the pass, as [`run_case`](super::run_case)'s loop body
    /// after a step, in stages so that the dense outputs the lanes need are
    /// made together: the attempts concluded; the event search (on the
    /// dense output of the lanes where an event may lie); the steps re-taken
    /// to end at their events; the observers' requests for dense output;
    /// then each lane's segment, events, stops and next step. Lanes that
    /// end are pushed to `free`.
    fn round(&mut self, live: usize, r: &mut Round, free: &mut Vec<usize>) {
        self.ens.conclude_all(live, &mut r.outcomes);
        r.steps.clear();
        for l in 0..live {
            match r.outcomes[l] {
                Ok(Attempt::Rejected) => {}
                Ok(Attempt::Accepted) => r.steps.push(Step {
                    l,
                    phase: self.models.phase(l),
                    ta: self.ens.t_old(l),
                    tb: self.ens.t(l),
                    ya: self.ens.y_old(l),
                    yb: self.ens.y(l),
                    fa: self.ens.f_old(l),
                    fb: State::zeros(),
                    hit: None,
                    dense: DenseAt::None,
                    failed: None,
                }),
                Err(ref e) => {
                    let (t, y) = (self.ens.t(l), self.ens.y(l));
                    let err = integrator_failure(self.models.model(l), e.clone(), self.models.phase(l), t, &y);
                    self.end(l, Err(err));
                    free.push(l);
                }
            }
        }
        // Events: searched on the dense output where one may lie.
        r.ids.clear();
        r.at.clear();
        for (i, st) in r.steps.iter().enumerate() {
            if event_possible(self.models.model(st.l), st.phase, st.tb, &st.yb) {
                r.ids.push(st.l);
                r.at.push(i);
            }
        }
        self.ens.dense_many(&r.ids, self.models, &mut r.dense_events);
        for (k, &i) in r.at.iter().enumerate() {
            let st = &mut r.steps[i];
            let d = &r.dense_events[k];
            st.hit = first_event(self.models.model(st.l), st.phase, (st.ta, &st.ya), (st.tb, &st.yb), |t| d.eval(t));
            st.dense = DenseAt::Events(k);
        }
        // Steps re-taken to end at their events, lane by lane; J > 0 at
        // each step's end; then the observers' requests.
        r.ids.clear();
        for st in r.steps.iter_mut() {
            if let Some((_, te)) = st.hit {
                if te < st.tb {
                    match self.ens.redo_to(st.l, self.models, te) {
                        Ok(()) => {
                            st.tb = te;
                            st.yb = self.ens.y(st.l);
                            st.dense = DenseAt::None;
                        }
                        Err(e) => {
                            st.failed = Some(integrator_failure(self.models.model(st.l), e, st.phase, st.ta, &st.ya));
                            continue;
                        }
                    }
                }
            }
            let (j, _) = self.models.model(st.l).inertia(st.phase.bore, &st.yb);
            if !(j > 0.0) {
                st.failed = Some(CaseError::InertiaNotPositive { t: st.tb, j });
                continue;
            }
            st.fb = self.ens.f(st.l);
            let case = self.cases[st.l].as_mut().expect("a running lane holds a case");
            let ends = Ends { ta: st.ta, tb: st.tb, ya: &st.ya, yb: &st.yb, fa: &st.fa, fb: &st.fb };
            if case.obs.wants_dense(&ends) && matches!(st.dense, DenseAt::None) {
                st.dense = DenseAt::Observers(r.ids.len());
                r.ids.push(st.l);
            }
        }
        self.ens.dense_many(&r.ids, self.models, &mut r.dense_observers);
        for st in r.steps.iter_mut() {
            if let Some(e) = st.failed.take() {
                self.end(st.l, Err(e));
                free.push(st.l);
                continue;
            }
            let dense = match st.dense {
                DenseAt::None => None,
                DenseAt::Events(k) => Some(&r.dense_events[k]),
                DenseAt::Observers(k) => Some(&r.dense_observers[k]),
            };
            let running = match self.finish_step(st, dense) {
                Ok(true) => true,
                Ok(false) => {
                    let events = self.cases[st.l].as_ref().map_or(0, |c| c.events);
                    let run = Run { stats: self.ens.stats(st.l), events };
                    self.end(st.l, Ok(run))
                }
                Err(e) => self.end(st.l, Err(e)),
            };
            if !running {
                free.push(st.l);
            }
        }
    }

    /// The rest of the loop body for a lane's step: its segment to the
    /// observers, its event and stop, a restart, its next step set up.
    /// Ok(false) when the horizon is reached.
    fn finish_step(&mut self, st: &Step, dense: Option<&Dense<6>>) -> Result<bool, CaseError> {
        let t_end = self.sim.t_end;
        let l = st.l;
        let mut phase = st.phase;
        let case = self.cases[l].as_mut().expect("a running lane holds a case");
        let model = self.models.model(l);
        {
            let ends = Ends { ta: st.ta, tb: st.tb, ya: &st.ya, yb: &st.yb, fa: &st.fa, fb: &st.fb };
            case.obs.segment(&Segment { model, phase, ends, dense });
        }
        let t = st.tb;
        let mut y = st.yb;
        let at_stop = t == case.stops[case.stop_idx];
        case.events += u32::from(st.hit.is_some());
        case.stop_idx += usize::from(at_stop);
        let restart = end_of_piece(model, &mut phase, (t, &mut y), st.hit.map(|h| h.0), at_stop, &mut case.obs)?;
        if restart {
            self.models.set_phase(l, phase);
        }
        if restart && t < t_end {
            self.ens
                .restart(l, self.models, t, y)
                .map_err(|e| integrator_failure(self.models.model(l), e, phase, t, &y))?;
        }
        if !(t < t_end) {
            case.obs.finish(t, &y);
            return Ok(false);
        }
        let t_stop = case.stops[case.stop_idx];
        self.ens
            .begin_step(l, t_stop)
            .map_err(|e| integrator_failure(self.models.model(l), e, phase, self.ens.t(l), &self.ens.y(l)))?;
        Ok(true)
    }
}
