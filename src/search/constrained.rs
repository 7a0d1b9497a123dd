//! Minimisation under bounds and inequality constraints without
//! derivatives: COBYLA (the `cobyla` crate, a translation of NLopt's
//! Powell method) from several starts, in internal coordinates scaled to the
//! unit box ([`super::coords::Coord::unit`]: a log-scaled variable in its
//! logarithm). The aggregates an optimisation minimises (a worst case, an
//! exceedance share) are not smooth, which rules out gradient methods; a
//! local method from several starts finds local optima, and says how many
//! starts reached the best.
//!
//! Every evaluation is cached by its exact variable values, so the
//! objective and the constraints COBYLA asks for one point cost one
//! evaluation, and a point seen before costs none.

use std::collections::HashMap;
use std::sync::Mutex;

use super::coords::Coord;

/// An objective and constraints `g(x) ≤ 0`, at physical variables `x`.
pub trait Problem: Sync {
    fn evaluate(&self, x: &[f64]) -> Evaluation;
}

/// One evaluation: the objective and each constraint's value (feasible
/// when ≤ 0; scale them so that 1 means "as far off as the limit is large").
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub objective: f64,
    pub constraints: Vec<f64>,
}

impl Evaluation {
    /// The largest constraint violation (0 when feasible).
    pub fn violation(&self) -> f64 {
        self.constraints.iter().fold(0.0f64, |a, &g| a.max(if g.is_nan() { f64::INFINITY } else { g }))
    }

    /// Whether every constraint holds to `tol`.
    pub fn feasible(&self, tol: f64) -> bool {
        self.violation() <= tol && self.objective.is_finite()
    }
}

/// Settings, with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Most evaluations a start may make (COBYLA's maxeval). Default 500.
    pub max_evaluations: usize,
    /// COBYLA's initial step, in units of the box. Default 0.25.
    pub rhobeg: f64,
    /// COBYLA's final step (its rhoend), in units of the box: the optimum
    /// is located to about this. Default 1e-6.
    pub xtol: f64,
    /// A constraint holds when its value is at most this. Default 1e-6.
    pub feasibility: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options { max_evaluations: 500, rhobeg: 0.25, xtol: 1e-6, feasibility: 1e-6 }
    }
}

/// One call of the method: which start made it, where, what it gave, and
/// whether it came from the cache.
#[derive(Debug, Clone, PartialEq)]
pub struct Call {
    pub start: usize,
    pub x: Vec<f64>,
    pub eval: Evaluation,
    pub cached: bool,
}

/// How one start ended: its best point (feasible first, by objective; else
/// the least violation).
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub start: usize,
    pub x0: Vec<f64>,
    pub x: Vec<f64>,
    pub eval: Evaluation,
    pub feasible: bool,
    /// Calls this start made.
    pub evaluations: usize,
    pub status: String,
}

/// Whether `a` is better than `b`: feasible before infeasible, then lower
/// objective, or lower violation.
pub fn better(a: &Evaluation, b: &Evaluation, tol: f64) -> bool {
    match (a.feasible(tol), b.feasible(tol)) {
        (true, false) => true,
        (false, true) => false,
        (true, true) => a.objective < b.objective,
        (false, false) => a.violation() < b.violation(),
    }
}

/// A search: the problem, the variables' coordinates, the cache and every call.
pub struct Search<'a> {
    problem: &'a dyn Problem,
    coords: &'a [Coord],
    opts: Options,
    cache: Mutex<HashMap<Vec<u64>, Evaluation>>,
    calls: Mutex<Vec<Call>>,
}

impl<'a> Search<'a> {
    pub fn new(problem: &'a dyn Problem, coords: &'a [Coord], opts: Options) -> Search<'a> {
        Search { problem, coords, opts, cache: Mutex::new(HashMap::new()), calls: Mutex::new(Vec::new()) }
    }

    fn physical(&self, w: &[f64]) -> Vec<f64> {
        self.coords.iter().zip(w).map(|(c, &w)| c.from_unit(w.clamp(0.0, 1.0))).collect()
    }

    /// The evaluation at `x`, from the cache when it was made before; the
    /// call recorded for `start`.
    pub fn evaluate(&self, start: usize, x: &[f64]) -> Evaluation {
        let key: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
        let hit = self.cache.lock().expect("the cache is not poisoned").get(&key).cloned();
        let (eval, cached) = match hit {
            Some(e) => (e, true),
            None => {
                let e = self.problem.evaluate(x);
                self.cache.lock().expect("the cache is not poisoned").insert(key, e.clone());
                (e, false)
            }
        };
        self.calls.lock().expect("the calls are not poisoned").push(Call {
            start,
            x: x.to_vec(),
            eval: eval.clone(),
            cached,
        });
        eval
    }

    /// The evaluation at `x` without recording a call (the cache is shared).
    fn lookup(&self, x: &[f64]) -> Evaluation {
        let key: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
        if let Some(e) = self.cache.lock().expect("the cache is not poisoned").get(&key) {
            return e.clone();
        }
        let e = self.problem.evaluate(x);
        self.cache.lock().expect("the cache is not poisoned").insert(key, e.clone());
        e
    }

    /// Evaluates `points` (in parallel; each a design), recorded as calls of
    /// `start` in order: a scan of the box, say.
    pub fn scan(&self, start: usize, points: &[Vec<f64>]) -> Vec<Evaluation> {
        use rayon::prelude::*;
        let evals: Vec<Evaluation> = points.par_iter().map(|x| self.lookup(x)).collect();
        let mut calls = self.calls.lock().expect("the calls are not poisoned");
        for (x, e) in points.iter().zip(&evals) {
            calls.push(Call { start, x: x.clone(), eval: e.clone(), cached: false });
        }
        evals
    }

    /// Runs COBYLA from `x0` (physical units) as start `start`.
    pub fn minimize(&self, start: usize, x0: &[f64]) -> Outcome {
        let first_call = self.calls.lock().expect("the calls are not poisoned").len();
        let w0: Vec<f64> = self.coords.iter().zip(x0).map(|(c, &x)| c.unit(x).clamp(0.0, 1.0)).collect();
        let n_cons = self.evaluate(start, x0).constraints.len();
        let objective = |w: &[f64], _: &mut ()| -> f64 {
            let e = self.evaluate(start, &self.physical(w));
            // COBYLA needs numbers: an undefined objective is a poor one.
            if e.objective.is_finite() {
                e.objective
            } else {
                f64::MAX.sqrt()
            }
        };
        // The crate's constraints are feasible where ≥ 0.
        let constraint = |i: usize| {
            move |w: &[f64], _: &mut ()| -> f64 {
                let g = self.lookup(&self.physical(w)).constraints[i];
                if g.is_finite() {
                    -g
                } else {
                    -f64::MAX.sqrt()
                }
            }
        };
        let cons: Vec<_> = (0..n_cons).map(constraint).collect();
        let bounds = vec![(0.0, 1.0); self.coords.len()];
        let stop = cobyla::StopTols { xtol_abs: vec![self.opts.xtol; self.coords.len()], ..Default::default() };
        let status = match cobyla::minimize(
            objective,
            &w0,
            &bounds,
            &cons,
            (),
            self.opts.max_evaluations,
            cobyla::RhoBeg::All(self.opts.rhobeg),
            Some(stop),
        ) {
            Ok((s, _, _)) => format!("{s:?}"),
            Err((s, _, _)) => format!("{s:?}"),
        };
        let calls = self.calls.lock().expect("the calls are not poisoned");
        let mine: Vec<&Call> = calls[first_call..].iter().filter(|c| c.start == start).collect();
        let best = mine
            .iter()
            .copied()
            .reduce(|a, b| if better(&b.eval, &a.eval, self.opts.feasibility) { b } else { a })
            .expect("the start was evaluated");
        Outcome {
            start,
            x0: x0.to_vec(),
            x: best.x.clone(),
            eval: best.eval.clone(),
            feasible: best.eval.feasible(self.opts.feasibility),
            evaluations: mine.len(),
            status,
        }
    }

    /// Every call so far, in order.
    pub fn calls(&self) -> Vec<Call> {
        self.calls.lock().expect("the calls are not poisoned").clone()
    }

    /// Distinct designs evaluated (cache misses).
    pub fn solved(&self) -> usize {
        self.cache.lock().expect("the cache is not poisoned").len()
    }
}

/// The starts: `initial` (or the box's centre on each variable's scale),
/// then Sobol' points (seeded) of the box, `count` in all.
pub fn starts(coords: &[Coord], initial: &[Option<f64>], count: usize, seed: u64) -> Vec<Vec<f64>> {
    let first: Vec<f64> = coords.iter().zip(initial).map(|(c, i)| i.unwrap_or_else(|| c.from_unit(0.5))).collect();
    let mut out = vec![first];
    for w in super::sobol_points(coords.len(), count.saturating_sub(1), seed) {
        out.push(coords.iter().zip(&w).map(|(c, &w)| c.from_unit(w)).collect());
    }
    out.truncate(count.max(1));
    out
}

#[cfg(test)]
mod tests {
    use super::super::coords::{Coord, Scale};
    use super::*;

    struct Quadratic;

    impl Problem for Quadratic {
        /// min (x − 3)² + (y − 2)² subject to x + y ≤ 4: the optimum is on the
        /// line, at (2.5, 1.5), with objective 0.5.
        fn evaluate(&self, x: &[f64]) -> Evaluation {
            Evaluation {
                objective: (x[0] - 3.0).powi(2) + (x[1] - 2.0).powi(2),
                constraints: vec![(x[0] + x[1] - 4.0) / 4.0],
            }
        }
    }

    #[test]
    fn a_constrained_quadratic_ends_on_its_active_constraint() {
        let coords = [Coord::bounded(0.0, 5.0, Scale::Linear), Coord::bounded(0.0, 5.0, Scale::Linear)];
        let s = Search::new(&Quadratic, &coords, Options::default());
        let o = s.minimize(0, &[0.5, 0.5]);
        assert!(o.feasible, "{o:?}");
        assert!((o.x[0] - 2.5).abs() < 1e-4 && (o.x[1] - 1.5).abs() < 1e-4, "{o:?}");
        assert!((o.eval.objective - 0.5).abs() < 1e-5, "{o:?}");
        assert!(o.eval.constraints[0].abs() < 1e-6, "active: {}", o.eval.constraints[0]);
        // Each point costs one evaluation, however many functions COBYLA asks for.
        assert_eq!(s.solved(), s.calls().iter().filter(|c| !c.cached).count());
    }

    struct Infeasible;

    impl Problem for Infeasible {
        /// x ≥ 6 on the box [0, 5]: no point is feasible; the least violating
        /// is x = 5.
        fn evaluate(&self, x: &[f64]) -> Evaluation {
            Evaluation { objective: x[0], constraints: vec![(6.0 - x[0]) / 6.0] }
        }
    }

    #[test]
    fn an_infeasible_problem_ends_at_its_least_violating_point() {
        let coords = [Coord::bounded(0.0, 5.0, Scale::Linear)];
        let s = Search::new(&Infeasible, &coords, Options::default());
        let o = s.minimize(0, &[1.0]);
        assert!(!o.feasible);
        assert!((o.x[0] - 5.0).abs() < 1e-5, "{o:?}");
    }

    #[test]
    fn starts_begin_at_the_centre_on_each_scale() {
        let coords = [Coord::bounded(1e7, 4e7, Scale::Log), Coord::bounded(0.0, 1.0, Scale::Linear)];
        let s = starts(&coords, &[None, Some(0.3)], 4, 1);
        assert_eq!(s.len(), 4);
        assert!((s[0][0] - 2e7).abs() < 1.0 && s[0][1] == 0.3);
        assert!(s.iter().all(|x| x[0] >= 1e7 && x[0] <= 4e7));
    }
}
