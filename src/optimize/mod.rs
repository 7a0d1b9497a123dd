//! `backlash optimize`: the best layout within the designer's constraints,
//! under tolerances. An optimisation file ([`spec`]) is resolved into a
//! [`plan::OptimizePlan`]: the design variables, the uncertain cases (one
//! study plan, the same cases around every design: common random numbers,
//! so the objective is a deterministic function of the variables), the
//! objective and the constraints. This module turns it into a problem for
//! [`crate::search::constrained`]: a design becomes the uncertain cases'
//! guns, the batched engine solves them in parallel, and their reductions
//! are aggregated into the objective and the constraints. It reports the
//! best feasible design of several starts (or the least violating), writes
//! `optimum.json`, `history.parquet` and, for two variables, the
//! objective's landscape; the figures are drawn from those by
//! `plot::optimize`.

pub mod plan;
pub mod spec;

use std::path::Path;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use polars::prelude::{Column, DataFrame};
use serde_json::{json, Value};

use crate::analysis::stats::quantile_sorted;
use crate::gun::field::FieldValue;
use crate::output::parquet::{TableWriter, META_TABLE, META_VERSION};
use crate::output::write_atomic;
use crate::reductions::Reductions;
use crate::search::constrained::{self, better, Evaluation, Options, Outcome, Problem, Search};
use crate::study::Plan;
use plan::{Agg, Aggregate, OptimizePlan};

/// Metadata key of the resolved optimisation file in its tables.
pub const META_OPTIMIZE: &str = "backlash.optimize";

/// A design's aggregates: the objective and each constraint's aggregate
/// value (in the metric's own terms, SI), and the cases that failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Aggregates {
    pub objective: f64,
    pub constraints: Vec<f64>,
    pub cases: usize,
    pub failed: usize,
}

/// The problem the search sees: a design → its uncertain cases solved.
pub struct Designs<'a> {
    pub plan: &'a OptimizePlan,
    /// Cases solved so far, and the time spent solving them.
    solved_cases: AtomicUsize,
    solve_nanos: AtomicU64,
}

/// The reduction values of one metric over the cases that solved.
fn values(rows: &[Result<Reductions, String>], index: usize) -> Vec<f64> {
    rows.iter().filter_map(|r| r.as_ref().ok()).map(|r| r.floats()[index]).collect()
}

/// An aggregate of `a`'s metric over the solved cases (NaN when none has a value).
pub fn aggregate(a: &Aggregate, rows: &[Result<Reductions, String>]) -> f64 {
    let raw: Vec<f64> = values(rows, a.index).into_iter().filter(|v| v.is_finite()).collect();
    if raw.is_empty() {
        return f64::NAN;
    }
    if a.agg == Agg::Sd {
        // The spread of the values as they are (not of the ranking score,
        // whose magnitude would fold a sign change into the spread).
        let read: Vec<f64> = if a.written.trim().trim_start_matches('-').starts_with('|') {
            raw.iter().map(|x| x.abs()).collect()
        } else {
            raw
        };
        return if read.len() > 1 { crate::analysis::sd(&read) } else { 0.0 };
    }
    if let Agg::Exceedance { above, limit } = a.agg {
        let read = |x: f64| if a.metric.magnitude { x.abs() } else { x };
        let n = raw.iter().filter(|&&x| if above { read(x) > limit } else { read(x) < limit }).count();
        return n as f64 / raw.len() as f64;
    }
    let mut scores: Vec<f64> = raw.iter().map(|&x| a.metric.score(x)).collect();
    let score = match a.agg {
        Agg::Worst => scores.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        Agg::Best => scores.iter().copied().fold(f64::INFINITY, f64::min),
        Agg::Mean => crate::analysis::mean(&scores),
        Agg::Quantile(q) => {
            scores.sort_by(f64::total_cmp);
            quantile_sorted(&scores, q)
        }
        Agg::MeanPlusSd(k) => {
            let sd = if scores.len() > 1 { crate::analysis::sd(&scores) } else { 0.0 };
            crate::analysis::mean(&scores) + k * sd
        }
        Agg::Exceedance { .. } | Agg::Sd => unreachable!("handled above"),
    };
    a.metric.value(score)
}

impl<'a> Designs<'a> {
    pub fn new(plan: &'a OptimizePlan) -> Designs<'a> {
        Designs { plan, solved_cases: AtomicUsize::new(0), solve_nanos: AtomicU64::new(0) }
    }

    /// The uncertain cases' plan at design `x`: the variables set on the
    /// base gun, each relative tolerance's values the variable's × (1 + u).
    pub fn cases_at(&self, x: &[f64]) -> Result<Plan, String> {
        let p = self.plan;
        let base: Vec<(&crate::gun::field::Field, FieldValue)> =
            p.variables.iter().zip(x).map(|(v, &value)| (&v.field, FieldValue::Num(value))).collect();
        let axes: Vec<(usize, usize, Vec<FieldValue>)> = p
            .relative
            .iter()
            .map(|&(axis, field, var)| {
                let values = p.cases.axes[axis]
                    .values
                    .column(field)
                    .map(|v| match v {
                        FieldValue::Num(u) => FieldValue::Num(x[var] * (1.0 + u)),
                        other => other,
                    })
                    .collect();
                (axis, field, values)
            })
            .collect();
        p.cases.with_values(&base, &axes)
    }

    /// Solves the uncertain cases at `x` (on the current rayon pool), in
    /// the chunks a `run` of the same cases uses, so every number is the
    /// one `backlash run` gives them.
    pub fn solve(&self, x: &[f64]) -> Vec<Result<Reductions, String>> {
        let started = Instant::now();
        let plan = match self.cases_at(x) {
            Ok(p) => p,
            Err(e) => return vec![Err(e)],
        };
        let chunk = crate::runner::chunk_size(&plan);
        let mut rows = Vec::with_capacity(plan.n_cases as usize);
        let mut first = 0;
        while first < plan.n_cases {
            let last = (first + chunk).min(plan.n_cases);
            rows.extend(
                crate::runner::solve_cases(&plan, first..last, None, &|_| {}).into_iter().map(|(r, _)| r.outcome),
            );
            first = last;
        }
        self.solved_cases.fetch_add(rows.len(), Ordering::Relaxed);
        self.solve_nanos.fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
        rows
    }

    /// The aggregates of design `x`.
    pub fn aggregates(&self, x: &[f64]) -> Aggregates {
        let rows = self.solve(x);
        self.aggregates_of(&rows)
    }

    pub fn aggregates_of(&self, rows: &[Result<Reductions, String>]) -> Aggregates {
        let p = self.plan;
        Aggregates {
            objective: aggregate(&p.objective, rows),
            constraints: p.constraints.iter().map(|c| aggregate(&c.aggregate, rows)).collect(),
            cases: rows.len(),
            failed: rows.iter().filter(|r| r.is_err()).count(),
        }
    }

    /// The aggregates of the nominal case (no uncertainty) at `x`.
    pub fn nominal(&self, x: &[f64]) -> Aggregates {
        let row = self
            .plan
            .nominal_gun(x)
            .and_then(|g| crate::reductions::simulate(&g, &self.plan.sim, &mut []).map_err(|e| e.to_string()))
            .map(|r| r.reductions);
        self.aggregates_of(&[row])
    }

    /// The search's evaluation of aggregates: the objective, each scaled
    /// constraint, and the share of failed cases (≤ 0 only without any).
    pub fn evaluation(&self, a: &Aggregates) -> Evaluation {
        let mut constraints: Vec<f64> = self
            .plan
            .constraints
            .iter()
            .zip(&a.constraints)
            .map(|(c, &v)| if v.is_finite() { c.scaled(v) } else { f64::INFINITY })
            .collect();
        constraints.push(a.failed as f64 / a.cases.max(1) as f64);
        Evaluation { objective: a.objective, constraints }
    }

    /// Cases solved and seconds spent solving them.
    pub fn solved(&self) -> (usize, f64) {
        (self.solved_cases.load(Ordering::Relaxed), self.solve_nanos.load(Ordering::Relaxed) as f64 * 1e-9)
    }
}

impl Problem for Designs<'_> {
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        let a = self.aggregates(x);
        self.evaluation(&a)
    }
}

/// A constraint's result at a design.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintResult {
    pub metric: String,
    pub agg: String,
    pub column: String,
    pub value: f64,
    pub limit: f64,
    /// `le` or `ge`.
    pub kind: &'static str,
    pub active: bool,
    pub satisfied: bool,
}

/// Everything an optimisation reports.
#[derive(Debug, Clone)]
pub struct OptimumReport {
    pub name: String,
    pub title: Option<String>,
    pub variables: Vec<(String, f64)>,
    /// Per variable: whether the optimum lies at one of its bounds (within
    /// 1e-4 of its range on its scale), where the box may bind it.
    pub at_bound: Vec<bool>,
    pub objective: f64,
    pub constraints: Vec<ConstraintResult>,
    pub feasible: bool,
    pub failed_cases: usize,
    /// The same aggregates at the first start's design, and without
    /// uncertainty at the optimum and at that design.
    pub at_start: (Vec<f64>, Aggregates),
    pub nominal_optimum: Aggregates,
    pub nominal_start: Aggregates,
    pub starts: Vec<Outcome>,
    pub best_start: usize,
    /// Starts whose best design reached the optimum's objective (within
    /// 1e-6 relative, feasible).
    pub at_best: Vec<usize>,
    pub calls: Vec<constrained::Call>,
    pub scan: usize,
    /// Every call of the search, the scan's included.
    pub evaluations: usize,
    /// Distinct designs solved, cases solved and the seconds solving took.
    pub designs: usize,
    pub cases_solved: usize,
    pub solve_seconds: f64,
    pub cases_per_design: u64,
    pub gun: Value,
    pub resolved: Value,
    /// The optimum's uncertain cases as a study file (`backlash run` gives
    /// the same numbers).
    pub study: Value,
    /// For two variables: the landscape grid (x values, y values,
    /// objective, constraints and feasibility per point, row-major in y).
    pub landscape: Option<Landscape>,
}

#[derive(Debug, Clone)]
pub struct Landscape {
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    pub objective: Vec<f64>,
    pub constraints: Vec<Vec<f64>>,
    pub feasible: Vec<bool>,
}

const FEASIBILITY: f64 = 1e-6;

/// Runs the optimisation: an optional scan, every start to convergence
/// within the evaluation budget, the best kept, and its report.
pub fn run(plan: &OptimizePlan) -> anyhow::Result<OptimumReport> {
    let designs = Designs::new(plan);
    let coords = plan.coords();
    let initial: Vec<Option<f64>> = plan.variables.iter().map(|v| v.initial).collect();
    let mut starts = constrained::starts(&coords, &initial, plan.starts, plan.seed);
    let per_start = (plan.max_evaluations - plan.scan) / plan.starts;
    let search = Search::new(
        &designs,
        &coords,
        Options { max_evaluations: per_start.max(2), feasibility: FEASIBILITY, ..Options::default() },
    );
    if plan.scan > 0 {
        // The scan's best points seed every start but the first.
        let points: Vec<Vec<f64>> = crate::search::sobol_points(coords.len(), plan.scan, plan.seed ^ 0x5ca0)
            .into_iter()
            .map(|w| coords.iter().zip(&w).map(|(c, &w)| c.from_unit(w)).collect())
            .collect();
        let evals = search.scan(usize::MAX, &points);
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by(|&a, &b| {
            if better(&evals[a], &evals[b], FEASIBILITY) {
                std::cmp::Ordering::Less
            } else if better(&evals[b], &evals[a], FEASIBILITY) {
                std::cmp::Ordering::Greater
            } else {
                a.cmp(&b)
            }
        });
        for (k, &i) in order.iter().take(plan.starts.saturating_sub(1)).enumerate() {
            starts[k + 1] = points[i].clone();
        }
    }
    let outcomes: Vec<Outcome> = starts.iter().enumerate().map(|(i, x0)| search.minimize(i, x0)).collect();
    let best = (0..outcomes.len())
        .reduce(|a, b| if better(&outcomes[b].eval, &outcomes[a].eval, FEASIBILITY) { b } else { a })
        .expect("at least one start");
    let x = outcomes[best].x.clone();
    let rows = designs.solve(&x);
    let agg = designs.aggregates_of(&rows);
    let feasible = outcomes[best].feasible;
    let at_best: Vec<usize> = (0..outcomes.len())
        .filter(|&i| {
            outcomes[i].feasible == feasible
                && if feasible {
                    (outcomes[i].eval.objective - agg.objective).abs() <= 1e-6 * agg.objective.abs().max(1e-300)
                } else {
                    (outcomes[i].eval.violation() - outcomes[best].eval.violation()).abs()
                        <= 1e-6 * outcomes[best].eval.violation()
                }
        })
        .collect();
    let constraints = plan
        .constraints
        .iter()
        .zip(&agg.constraints)
        .map(|(c, &v)| {
            let g = c.scaled(v);
            ConstraintResult {
                metric: c.aggregate.written.clone(),
                agg: c.aggregate.agg.name().into(),
                column: c.aggregate.column(),
                value: v,
                limit: c.limit,
                kind: if c.upper { "le" } else { "ge" },
                active: g.abs() <= 1e-4,
                satisfied: g <= FEASIBILITY,
            }
        })
        .collect();
    let x_start = starts[0].clone();
    let at_start = designs.aggregates(&x_start);
    let nominal_optimum = designs.nominal(&x);
    let nominal_start = designs.nominal(&x_start);
    let calls = search.calls();
    let designs_solved = search.solved();

    let landscape = if plan.variables.len() == 2 && plan.landscape >= 2 {
        let n = plan.landscape;
        let axis = |c: &crate::search::coords::Coord| -> Vec<f64> {
            (0..n).map(|i| c.from_unit(i as f64 / (n - 1) as f64)).collect()
        };
        let (xs, ys) = (axis(&coords[0]), axis(&coords[1]));
        let points: Vec<Vec<f64>> = ys.iter().flat_map(|&y| xs.iter().map(move |&x| vec![x, y])).collect();
        use rayon::prelude::*;
        let aggs: Vec<Aggregates> = points.par_iter().map(|p| designs.aggregates(p)).collect();
        Some(Landscape {
            xs,
            ys,
            objective: aggs.iter().map(|a| a.objective).collect(),
            constraints: (0..plan.constraints.len())
                .map(|k| aggs.iter().map(|a| plan.constraints[k].scaled(a.constraints[k])).collect())
                .collect(),
            feasible: aggs.iter().map(|a| designs.evaluation(a).feasible(FEASIBILITY)).collect(),
        })
    } else {
        None
    };
    // Every solve counted, the landscape's included.
    let (cases_solved, solve_seconds) = designs.solved();
    Ok(OptimumReport {
        name: plan.name.clone(),
        title: plan.title.clone(),
        variables: plan.variables.iter().zip(&x).map(|(v, &x)| (v.name.clone(), x)).collect(),
        at_bound: plan.variables.iter().zip(&x).map(|(v, &x)| v.coord.at_bound(x)).collect(),
        objective: agg.objective,
        constraints,
        feasible,
        failed_cases: agg.failed,
        at_start: (x_start, at_start),
        nominal_optimum,
        nominal_start,
        starts: outcomes,
        best_start: best,
        at_best,
        evaluations: calls.len(),
        scan: plan.scan,
        calls,
        designs: designs_solved,
        cases_solved,
        solve_seconds,
        cases_per_design: plan.cases.n_cases,
        gun: plan.gun_json_at(&x),
        resolved: plan.resolved.clone(),
        study: study_at(plan, &designs, &x)?,
        landscape,
    })
}

/// The uncertain cases at design `x` as a study file: the variables set,
/// the grid, zip and sign axes as written, and the sample's rows as a zip
/// group of their values (after any other zip group, where the sample sits
/// in the expansion), so `backlash run` solves exactly these cases in this
/// order.
pub fn study_at(plan: &OptimizePlan, designs: &Designs, x: &[f64]) -> anyhow::Result<Value> {
    let cases = designs.cases_at(x).map_err(|e| anyhow::anyhow!(e))?;
    let mut gun = plan.base_json.clone();
    for (v, &value) in plan.variables.iter().zip(x) {
        crate::gun::spec::set_field(&mut gun, &v.name, json!(value)).map_err(|e| anyhow::anyhow!(e.to_string()))?;
    }
    let u = &plan.uncertain;
    let mut study = json!({
        "name": format!("{}_optimum", plan.name),
        "title": format!("The uncertain cases of {}'s optimum", plan.name),
        "gun": gun,
        "simulation": {"t_end": plan.sim.t_end, "rtol": plan.sim.rtol, "atol": plan.sim.atol},
    });
    for k in ["grid", "signs"] {
        if let Some(v) = u.get(k).filter(|v| !v.is_null()) {
            study[k] = v.clone();
        }
    }
    let mut zip: Vec<Value> = u.get("zip").and_then(Value::as_array).cloned().unwrap_or_default();
    if let Some((_, axis)) = cases.sample.as_ref() {
        let a = &cases.axes[*axis];
        let mut group = serde_json::Map::new();
        for (f, field) in a.fields.iter().enumerate() {
            group.insert(field.path.clone(), json!(a.values.column(f).collect::<Vec<FieldValue>>()));
        }
        zip.push(Value::Object(group));
    }
    if !zip.is_empty() {
        study["zip"] = json!(zip);
    }
    Ok(study)
}

/// Shortest exact decimal; scientific for very large or small values.
/// What the printed table adds to a constraint's value: ` (violated)`, or
/// for a value past its limit by less than the feasibility tolerance (so
/// satisfied) ` (≈ the limit, within 1e-6)`, not a bare `15.000012 ≤ 15`.
fn constraint_note(c: &ConstraintResult) -> String {
    let past = (c.kind == "le" && c.value > c.limit) || (c.kind == "ge" && c.value < c.limit);
    match (c.satisfied, past) {
        (false, _) => " (violated)".to_string(),
        (true, true) => format!(" (≈ the limit, within {FEASIBILITY:e})"),
        (true, false) => String::new(),
    }
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

impl OptimumReport {
    /// `optimum.json`.
    pub fn json(&self) -> Value {
        let aggs = |a: &Aggregates| {
            json!({
                "objective": num(a.objective),
                "constraints": a.constraints.iter().map(|&v| num(v)).collect::<Vec<_>>(),
                "cases": a.cases,
                "failed": a.failed,
            })
        };
        json!({
            "name": self.name,
            "title": self.title,
            "engine": {"name": "backlash", "version": env!("CARGO_PKG_VERSION")},
            "variables": self.variables.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "at_bound": self.variables.iter().zip(&self.at_bound).map(|((n, _), b)| (n.clone(), json!(b))).collect::<serde_json::Map<_, _>>(),
            "objective": num(self.objective),
            "constraints": self.constraints.iter().map(|c| json!({
                "metric": c.metric, "agg": c.agg, "column": c.column, "value": num(c.value), "limit": c.limit,
                "kind": c.kind, "active": c.active, "satisfied": c.satisfied,
            })).collect::<Vec<_>>(),
            "feasible": self.feasible,
            "failed_cases": self.failed_cases,
            "evaluations": self.evaluations,
            "scan": self.scan,
            "designs": self.designs,
            "cases_per_design": self.cases_per_design,
            "cases_solved": self.cases_solved,
            "starts": self.starts.iter().map(|o| json!({
                "start": o.start,
                "objective": num(o.eval.objective),
                "feasible": o.feasible,
                "violation": num(o.eval.violation()),
                "evaluations": o.evaluations,
                "status": o.status,
                "initial": self.variables.iter().zip(&o.x0).map(|((n, _), v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "variables": self.variables.iter().zip(&o.x).map(|((n, _), v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
            })).collect::<Vec<_>>(),
            "best_start": self.best_start,
            "starts_at_best": self.at_best.len(),
            "at_start": {
                "variables": self.variables.iter().zip(&self.at_start.0).map(|((n, _), v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "uncertain": aggs(&self.at_start.1),
                "nominal": aggs(&self.nominal_start),
            },
            "nominal": aggs(&self.nominal_optimum),
            "optimize": self.resolved,
            "gun": self.gun,
        })
    }

    /// The optimum's variables as printed: six significant digits, each
    /// with its unit (`d = -0.0734645 m, k = 1.94881e7 N·m/rad`).
    pub fn shown_variables(&self) -> String {
        self.variables
            .iter()
            .map(|(n, v)| match crate::gun::field::unit(n) {
                "" => format!("{n} = {}", short(*v)),
                u => format!("{n} = {} {u}", short(*v)),
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The printed summary.
    pub fn text(&self, plan: &OptimizePlan) -> String {
        let (f, unit) = plan.objective.metric.display();
        let show = |v: f64, a: &Aggregate| -> String {
            if matches!(a.agg, Agg::Exceedance { .. }) {
                format!("{:.4} %", 100.0 * v)
            } else {
                let (f, u) = a.metric.display();
                format!("{} {u}", sig(v * f))
            }
        };
        let mut out = String::new();
        out.push_str(&format!(
            "{} optimum ({}): {}\n",
            if self.feasible { "feasible" } else { "NO FEASIBLE DESIGN; the least violating" },
            plan.objective.column(),
            self.shown_variables()
        ));
        let mut rows = vec![vec![
            "".to_string(),
            "optimum".into(),
            "at the start".into(),
            "nominal at the optimum".into(),
            "nominal at the start".into(),
            "limit".into(),
            "active".into(),
        ]];
        rows.push(vec![
            format!("objective {}", plan.objective.column()),
            show(self.objective, &plan.objective),
            show(self.at_start.1.objective, &plan.objective),
            show(self.nominal_optimum.objective, &plan.objective),
            show(self.nominal_start.objective, &plan.objective),
            String::new(),
            String::new(),
        ]);
        for (k, c) in self.constraints.iter().enumerate() {
            let a = &plan.constraints[k].aggregate;
            rows.push(vec![
                c.column.clone(),
                format!("{}{}", show(c.value, a), constraint_note(c)),
                show(self.at_start.1.constraints[k], a),
                show(self.nominal_optimum.constraints[k], a),
                show(self.nominal_start.constraints[k], a),
                format!("{} {}", if c.kind == "le" { "≤" } else { "≥" }, show(c.limit, a)),
                if c.active { "yes".into() } else { String::new() },
            ]);
        }
        out.push_str(&crate::table::aligned(&rows));
        for ((v, x), spec) in self.variables.iter().zip(&self.at_bound).zip(&plan.variables) {
            if *x {
                out.push_str(&format!(
                    "warning: {} ended at a bound ({} in [{}, {}]): the box binds the optimum there, and a wider range may move it; widen the bound if it is not a physical limit\n",
                    v.0,
                    short(v.1),
                    short(spec.coord.lo),
                    short(spec.coord.hi)
                ));
            }
        }
        let _ = (f, unit);
        out.push_str(&format!(
            "{} evaluations ({} distinct designs of {} cases, {} scanned), {} of {} starts reached the best; {} cases solved in {:.2} s of solving{}\n",
            self.evaluations,
            self.designs,
            self.cases_per_design,
            self.scan,
            self.at_best.len(),
            self.starts.len(),
            self.cases_solved,
            self.solve_seconds,
            match &self.landscape {
                Some(l) => format!(" (the landscape's {} designs included)", l.xs.len() * l.ys.len()),
                None => String::new(),
            }
        ));
        if self.failed_cases > 0 {
            out.push_str(&format!("warning: {} of the optimum's cases failed to solve\n", self.failed_cases));
        }
        out
    }
}

/// Six significant digits, trailing zeros dropped (0.02, 3e7, 1.84511e7).
fn short(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let trim = |m: String| {
        if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            m
        }
    };
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        let s = format!("{x:.5e}");
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        format!("{}e{e}", trim(m.to_string()))
    } else {
        let digits = if x == 0.0 { 0 } else { (5 - x.abs().log10().floor() as i32).max(0) as usize };
        trim(format!("{x:.digits$}"))
    }
}

fn sig(x: f64) -> String {
    if !x.is_finite() {
        return "—".into();
    }
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{x:.6e}")
    } else {
        format!("{x:.6}")
    }
}

/// Writes `optimum.json`, `optimal_gun.json`, `optimum_study.json`,
/// `history.parquet` and, for two variables, `landscape.parquet` into `dir`.
pub fn write(report: &OptimumReport, plan: &OptimizePlan, dir: &Path) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
    let meta = || {
        vec![
            (META_OPTIMIZE.to_string(), serde_json::to_string(&report.resolved).unwrap_or_default()),
            (META_VERSION.to_string(), format!("backlash {}", env!("CARGO_PKG_VERSION"))),
        ]
    };
    let calls = &report.calls;
    let mut cols = vec![
        Column::new("evaluation".into(), (0..calls.len() as u32).collect::<Vec<u32>>()),
        Column::new(
            "start".into(),
            calls.iter().map(|c| if c.start == usize::MAX { -1 } else { c.start as i32 }).collect::<Vec<i32>>(),
        ),
    ];
    for (j, v) in plan.variables.iter().enumerate() {
        cols.push(Column::new(v.name.as_str().into(), calls.iter().map(|c| c.x[j]).collect::<Vec<f64>>()));
    }
    cols.push(Column::new("objective".into(), calls.iter().map(|c| c.eval.objective).collect::<Vec<f64>>()));
    let names = constraint_columns(plan);
    for (k, name) in names.iter().enumerate() {
        let c = &plan.constraints[k];
        // The aggregate itself, from its scaled value.
        let back = |g: f64| {
            let scale = if c.limit == 0.0 { 1.0 } else { c.limit.abs() };
            if c.upper {
                c.limit + g * scale
            } else {
                c.limit - g * scale
            }
        };
        cols.push(Column::new(
            name.as_str().into(),
            calls.iter().map(|call| back(call.eval.constraints[k])).collect::<Vec<f64>>(),
        ));
    }
    let n_cons = plan.constraints.len();
    cols.push(Column::new(
        "failed_share".into(),
        calls.iter().map(|c| c.eval.constraints[n_cons]).collect::<Vec<f64>>(),
    ));
    cols.push(Column::new("violation".into(), calls.iter().map(|c| c.eval.violation()).collect::<Vec<f64>>()));
    cols.push(Column::new(
        "feasible".into(),
        calls.iter().map(|c| c.eval.feasible(FEASIBILITY)).collect::<Vec<bool>>(),
    ));
    cols.push(Column::new("cached".into(), calls.iter().map(|c| c.cached).collect::<Vec<bool>>()));
    let df = DataFrame::new(calls.len(), cols)?;
    let mut m = meta();
    m.push((META_TABLE.into(), "history".into()));
    let mut t = TableWriter::create(&dir.join("history.parquet"), m)?;
    t.write(&df)?;
    t.finish(df)?;
    if let Some(l) = &report.landscape {
        let n = l.objective.len();
        let mut cols = vec![
            Column::new(
                plan.variables[0].name.as_str().into(),
                l.ys.iter().flat_map(|_| l.xs.iter().copied()).collect::<Vec<f64>>(),
            ),
            Column::new(
                plan.variables[1].name.as_str().into(),
                l.ys.iter().flat_map(|&y| std::iter::repeat_n(y, l.xs.len())).collect::<Vec<f64>>(),
            ),
            Column::new("objective".into(), l.objective.clone()),
        ];
        for (k, name) in names.iter().enumerate() {
            cols.push(Column::new(format!("{name}_scaled").into(), l.constraints[k].clone()));
        }
        cols.push(Column::new("feasible".into(), l.feasible.clone()));
        let df = DataFrame::new(n, cols)?;
        let mut m = meta();
        m.push((META_TABLE.into(), "landscape".into()));
        let mut t = TableWriter::create(&dir.join("landscape.parquet"), m)?;
        t.write(&df)?;
        t.finish(df)?;
    }
    write_atomic(&dir.join("optimum_study.json"), (serde_json::to_string_pretty(&report.study)? + "\n").as_bytes())?;
    write_atomic(&dir.join("optimal_gun.json"), (serde_json::to_string_pretty(&report.gun)? + "\n").as_bytes())?;
    write_atomic(&dir.join("optimum.json"), (serde_json::to_string_pretty(&report.json())? + "\n").as_bytes())?;
    Ok(())
}

/// The history's constraint columns: `<agg>_<metric>`, with `_le` or `_ge`
/// where one aggregate has both limits.
pub fn constraint_columns(plan: &OptimizePlan) -> Vec<String> {
    let base: Vec<String> = plan.constraints.iter().map(|c| c.aggregate.column()).collect();
    base.iter()
        .enumerate()
        .map(|(k, b)| {
            if base.iter().filter(|x| *x == b).count() > 1 {
                format!("{b}_{}", if plan.constraints[k].upper { "le" } else { "ge" })
            } else {
                b.clone()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constraint_past_its_limit_within_the_tolerance_reads_as_at_the_limit() {
        let c = |value: f64, kind: &'static str, satisfied: bool| ConstraintResult {
            metric: "f_n0_hz".into(),
            agg: "worst".into(),
            column: "worst_f_n0_hz".into(),
            value,
            limit: 15.0,
            kind,
            active: true,
            satisfied,
        };
        assert_eq!(constraint_note(&c(15.000012, "le", true)), " (≈ the limit, within 1e-6)");
        assert_eq!(constraint_note(&c(14.9, "le", true)), "");
        assert_eq!(constraint_note(&c(14.99, "ge", true)), " (≈ the limit, within 1e-6)");
        assert_eq!(constraint_note(&c(16.0, "le", false)), " (violated)");
    }
}
