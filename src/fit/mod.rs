//! `backlash fit`: the user's own gun from its firing-trial records. A fit
//! file ([`spec`]) is resolved into a [`plan::FitPlan`]: the fitted gun
//! fields, the records read and checked. This module turns the plan into a
//! vector function for [`crate::search`]: a parameter vector becomes a gun,
//! the engine solves it once, and the dense output at the records' times
//! (never a sampled curve) and the reductions give the weighted residuals.
//! It then reports the optimum of several starts with its uncertainty,
//! identifiability and, on request, profile-likelihood intervals, and
//! writes `fit.json`, `fitted_gun.json` and `residuals.parquet`; the
//! figures are drawn from those files by `plot::fit`.
//!
//! It knows nothing of how least squares is solved (that is `search`), nor
//! of how its figures are drawn.

pub mod plan;
pub mod spec;

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use polars::prelude::{Column, DataFrame};
use serde_json::{json, Value};
use statrs::distribution::{ChiSquared, ContinuousCDF, StudentsT};

use crate::output::parquet::{TableWriter, META_TABLE, META_VERSION};
use crate::output::write_atomic;
use crate::reductions::{simulate, Reductions};
use crate::search::least_squares::{self, Open, Options, Outcome, Residuals, Uncertainty};
use crate::series::{Probe, Quantity};
use plan::{Dataset, FitPlan, Target};

/// Metadata key of the resolved fit file in `residuals.parquet`.
pub const META_FIT: &str = "backlash.fit";

/// The model of a fit: parameter values → weighted residuals, one solve each.
pub struct FitModel<'a> {
    pub plan: &'a FitPlan,
    solves: AtomicUsize,
}

/// What one evaluation gives: the residuals, and per dataset its model
/// values (each series' bias added) and the reductions.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub residuals: Vec<f64>,
    pub model: Vec<Vec<f64>>,
    pub reductions: Reductions,
}

impl<'a> FitModel<'a> {
    pub fn new(plan: &'a FitPlan) -> FitModel<'a> {
        FitModel { plan, solves: AtomicUsize::new(0) }
    }

    /// Solves the gun at `x` and compares it with every record.
    pub fn evaluate(&self, x: &[f64]) -> Result<Evaluation, String> {
        let plan = self.plan;
        let gun = plan.gun_at(x)?;
        let requests: Vec<(Quantity, &[f64])> = plan
            .datasets
            .iter()
            .filter_map(|d| match d {
                Dataset::Series(s) => Some((s.quantity, s.t.as_slice())),
                Dataset::Scalar(_) => None,
            })
            .collect();
        let mut probe = Probe::new(&requests);
        self.solves.fetch_add(1, Ordering::Relaxed);
        let result = {
            let mut extra: [&mut dyn crate::solve::Observer; 1] = [&mut probe];
            simulate(&gun, &plan.sim, &mut extra).map_err(|e| format!("the case failed: {e}"))?
        };
        if !probe.complete() {
            return Err("the solve ended before the last record's time".into());
        }
        let floats = result.reductions.floats();
        let mut residuals = Vec::with_capacity(plan.residual_count());
        let mut model = Vec::with_capacity(plan.datasets.len());
        let mut probed = probe.values.into_iter();
        for d in &plan.datasets {
            match d {
                Dataset::Series(s) => {
                    let bias = s.offset.map_or(0.0, |k| x[k]);
                    let values: Vec<f64> =
                        probed.next().expect("one probe a series").into_iter().map(|v| v + bias).collect();
                    residuals.extend(values.iter().zip(&s.y).zip(&s.sigma).map(|((m, y), sg)| (m - y) / sg));
                    model.push(values);
                }
                Dataset::Scalar(c) => {
                    let v = floats[c.index];
                    if !v.is_finite() {
                        return Err(format!(
                            "`{}` is not defined for this gun (NaN), so it cannot be fitted",
                            c.column
                        ));
                    }
                    residuals.push((v - c.value) / c.sigma);
                    model.push(vec![v]);
                }
            }
        }
        Ok(Evaluation { residuals, model, reductions: result.reductions })
    }

    /// Solves made so far.
    pub fn solves(&self) -> usize {
        self.solves.load(Ordering::Relaxed)
    }
}

impl Residuals for FitModel<'_> {
    fn residuals(&self, x: &[f64]) -> Result<Vec<f64>, String> {
        self.evaluate(x).map(|e| e.residuals)
    }
}

/// How to run a fit.
#[derive(Debug, Clone, Copy, Default)]
pub struct FitOptions {
    /// Profile-likelihood intervals for every parameter.
    pub profile: bool,
}

/// One parameter's result.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamResult {
    pub param: String,
    pub unit: String,
    pub initial: f64,
    pub bounds: (f64, f64),
    pub estimate: f64,
    pub se: f64,
    pub ci: (f64, f64),
    pub at_bound: bool,
    /// Whether the data determine it: not in a near-null direction of the
    /// Jacobian, and (with `--profile`) its profile closed on a side.
    pub determined: bool,
    /// Whether the SE and the interval mean anything: the parameter is
    /// identified, off its bounds, and the fit has degrees of freedom.
    pub se_valid: bool,
    /// The profile-likelihood interval, with `--profile` (an end is `None`
    /// when the profile does not reach the threshold before the bound).
    pub profile: Option<(Option<f64>, Option<f64>)>,
}

/// A dataset's fit: its RMS residual (model − data, its unit) and, for a
/// scalar target, the model's value.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetResult {
    pub dataset: String,
    pub quantity: String,
    pub unit: String,
    pub n: usize,
    pub rms: f64,
    /// Scalars: (model, observed, σ).
    pub scalar: Option<(f64, f64, f64)>,
}

/// Everything a fit reports; `fit.json` is [`FitReport::json`].
#[derive(Debug, Clone)]
pub struct FitReport {
    pub name: String,
    pub title: Option<String>,
    pub params: Vec<ParamResult>,
    pub correlation: Vec<Vec<f64>>,
    pub chi2: f64,
    pub dof: usize,
    pub reduced_chi2: f64,
    pub n_residuals: usize,
    pub aic: f64,
    pub bic: f64,
    pub condition_number: f64,
    pub datasets: Vec<DatasetResult>,
    pub warnings: Vec<String>,
    pub starts: Vec<Outcome>,
    /// The start that gave the optimum, and those that reached it.
    pub best: usize,
    pub at_best: Vec<usize>,
    /// Distinct minima the converged starts found: (χ², starts).
    pub minima: Vec<(f64, Vec<usize>)>,
    /// Whether the optimum's start converged.
    pub converged: bool,
    /// Model solves in all (starts, Jacobians, profiles).
    pub solves: usize,
    /// The fitted gun as JSON (usable as `--gun`).
    pub gun: Value,
    /// Residual rows: (dataset, t, observed, model, σ).
    pub rows: Vec<(String, Option<f64>, f64, f64, f64)>,
    pub profiles: Vec<least_squares::Profile>,
    pub resolved: Value,
    pub uncertainty: Uncertainty,
}

/// Runs the fit: every start to convergence, the best kept, its
/// uncertainty and (with `profile`) every parameter's profile.
pub fn run(plan: &FitPlan, opts: &FitOptions) -> anyhow::Result<FitReport> {
    let model = FitModel::new(plan);
    let coords = plan.coords();
    let lm = Options::default();
    let starts = least_squares::starts(&coords, &plan.initial(), plan.multistart, plan.seed);
    let outcomes = least_squares::multistart(&model, &coords, &starts, &lm);
    let pick = |converged_only: bool| {
        (0..outcomes.len())
            .filter(|&i| outcomes[i].chi2.is_finite() && (!converged_only || outcomes[i].converged))
            .min_by(|&a, &b| outcomes[a].chi2.total_cmp(&outcomes[b].chi2))
    };
    let best = pick(true).or_else(|| pick(false)).ok_or_else(|| {
        anyhow::anyhow!(
            "no start could be evaluated: {}",
            outcomes.first().map(|o| o.termination.clone()).unwrap_or_default()
        )
    })?;
    let x = outcomes[best].x.clone();
    let chi2 = outcomes[best].chi2;
    let eval = model.evaluate(&x).map_err(|e| anyhow::anyhow!("the optimum cannot be evaluated again: {e}"))?;
    let jac = least_squares::jacobian(&model, &coords, &x, &eval.residuals, lm.step)
        .map_err(|e| anyhow::anyhow!("the Jacobian at the optimum cannot be evaluated: {e}"))?;
    let u = least_squares::uncertainty(&jac, chi2, plan.absolute_sigma);
    let m = plan.residual_count();
    let n = plan.params.len();
    let t975 = if u.dof > 0 {
        StudentsT::new(0.0, 1.0, u.dof as f64).map(|t| t.inverse_cdf(0.975)).unwrap_or(f64::NAN)
    } else {
        f64::NAN
    };
    let mut warnings = Vec::new();
    let unidentified: Vec<usize> = u.null_directions.iter().flatten().map(|(j, _)| *j).collect();
    for dir in &u.null_directions {
        // In the plan's order of parameters, whatever the weights' (two
        // equal weights would otherwise order the names by rounding).
        let mut dir = dir.clone();
        dir.sort_by_key(|&(j, _)| j);
        let names: Vec<&str> = dir.iter().map(|(j, _)| plan.params[*j].name.as_str()).collect();
        let msg = match names.as_slice() {
            [one] => format!(
                "{one} is not determined by these data (it moves the model too little to be fitted); its standard error is not valid"
            ),
            many => {
                let combo = dir
                    .iter()
                    .map(|(j, w)| format!("{:+.2}·{}", w, plan.params[*j].name))
                    .collect::<Vec<_>>()
                    .join(" ");
                format!(
                    "{} enter these data only together (condition number {:.1e}; the combination {combo} is not determined); their standard errors are not valid",
                    join_and(many),
                    u.condition
                )
            }
        };
        warnings.push(msg);
    }
    if u.dropped > 0 && u.null_directions.is_empty() {
        warnings.push(format!("{} singular value(s) of the Jacobian were dropped as zero", u.dropped));
    }
    let mut params = Vec::with_capacity(n);
    for (j, p) in plan.params.iter().enumerate() {
        let at_bound = matches!(p.target, Target::Gun(_)) && p.coord.at_bound(x[j]);
        if at_bound {
            warnings.push(format!(
                "{} ended at a bound ({} in [{}, {}]); the optimum may lie beyond it: its interval is not valid — widen the bounds or fix the parameter",
                p.name,
                crate::results::number(x[j]),
                fmt_num(p.coord.lo),
                fmt_num(p.coord.hi)
            ));
        }
        let se = u.se[j];
        let determined = !unidentified.contains(&j);
        let se_valid = se.is_finite() && !at_bound && determined && (u.dof > 0 || plan.absolute_sigma);
        params.push(ParamResult {
            param: p.name.clone(),
            unit: p.unit.clone(),
            initial: p.initial,
            bounds: (p.coord.lo, p.coord.hi),
            estimate: x[j],
            se,
            ci: (x[j] - t975 * se, x[j] + t975 * se),
            at_bound,
            se_valid,
            determined,
            profile: None,
        });
    }
    if u.dof == 0 {
        warnings.push("as many residuals as parameters: no degree of freedom is left to estimate the noise".into());
    }
    let converged = outcomes[best].converged;
    if !outcomes.iter().any(|o| o.converged) {
        warnings.push(format!(
            "no start converged; the best of {} is reported ({})",
            outcomes.len(),
            outcomes[best].termination
        ));
    }
    let at_best: Vec<usize> = (0..outcomes.len())
        .filter(|&i| outcomes[i].converged && least_squares::reaches(outcomes[i].chi2, chi2))
        .collect();
    let minima = least_squares::minima(&outcomes);
    if minima.len() > 1 {
        let others: usize = minima.iter().skip(1).map(|(_, s)| s.len()).sum();
        warnings.push(format!(
            "{others} of {} starts ended at other minima (χ² {}): the optimum was not found from every start",
            outcomes.len(),
            minima.iter().skip(1).map(|(c, _)| fmt_num(*c)).collect::<Vec<_>>().join(", ")
        ));
    }

    let mut profiles = Vec::new();
    if opts.profile {
        use rayon::prelude::*;
        let q = ChiSquared::new(1.0).map(|c| c.inverse_cdf(0.95)).unwrap_or(3.841458820694124);
        let threshold = if plan.absolute_sigma { q } else { q * u.reduced_chi2.max(f64::MIN_POSITIVE) };
        let best_outcome = outcomes[best].clone();
        profiles = (0..n)
            .into_par_iter()
            .map(|j| {
                let c = &coords[j];
                let step = if params[j].se.is_finite() && params[j].se > 0.0 {
                    params[j].se * 0.5
                } else if c.is_bounded() {
                    0.02 * (c.hi - c.lo)
                } else {
                    c.typical
                };
                least_squares::profile(&model, &coords, &best_outcome, j, step, threshold, 40, &lm)
            })
            .collect();
        for (p, prof) in params.iter_mut().zip(&profiles) {
            p.profile = Some((prof.lo, prof.hi));
            let why = |open: Option<Open>| match open {
                Some(Open::OtherAtBound(i)) => {
                    format!("rises only where {} reaches its bound", plan.params[i].name)
                }
                Some(Open::Bound) => "stays below it up to its bound".into(),
                Some(Open::Points) => "stays below it over every point profiled".into(),
                Some(Open::Failed) => "could not be re-fitted".into(),
                None => String::new(),
            };
            if prof.flat() {
                p.se_valid = false;
                p.determined = false;
                let (lo, hi) = (why(prof.lo_open), why(prof.hi_open));
                let sides = if lo == hi { format!("on both sides {lo}") } else { format!("below {lo} and above {hi}") };
                warnings.push(format!(
                    "{} is not determined by these data: its profile's Δχ² does not reach {} on either side ({sides}); its interval and standard error are not valid — fix it or add the data that determine it",
                    p.param,
                    fmt_num(prof.threshold)
                ));
            } else if let Some(i) = [prof.lo_open, prof.hi_open].into_iter().find_map(|o| match o {
                Some(Open::OtherAtBound(i)) => Some(i),
                _ => None,
            }) {
                warnings.push(format!(
                    "the profile of {} is open on one side: its Δχ² rises there only where {} reaches its bound",
                    p.param, plan.params[i].name
                ));
            }
        }
    }

    let mut datasets = Vec::new();
    let mut rows = Vec::new();
    for (d, values) in plan.datasets.iter().zip(&eval.model) {
        match d {
            Dataset::Series(s) => {
                let sq: f64 = values.iter().zip(&s.y).map(|(m, y)| (m - y) * (m - y)).sum();
                datasets.push(DatasetResult {
                    dataset: s.name.clone(),
                    quantity: s.quantity.name().into(),
                    unit: s.quantity.unit().into(),
                    n: s.t.len(),
                    rms: (sq / s.t.len() as f64).sqrt(),
                    scalar: None,
                });
                for (((t, y), m), sg) in s.t.iter().zip(&s.y).zip(values).zip(&s.sigma) {
                    rows.push((s.name.clone(), Some(*t), *y, *m, *sg));
                }
            }
            Dataset::Scalar(c) => {
                datasets.push(DatasetResult {
                    dataset: c.name.clone(),
                    quantity: c.column.into(),
                    unit: crate::results::display(c.column).1.replace("mrad", "rad"),
                    n: 1,
                    rms: (values[0] - c.value).abs(),
                    scalar: Some((values[0], c.value, c.sigma)),
                });
                rows.push((c.name.clone(), None, c.value, values[0], c.sigma));
            }
        }
    }
    // Signs the model does not describe the data: a reduced χ² far above
    // its sampling spread (1 ± √(2/dof)), and residuals correlated from one
    // point to the next (noise would not be).
    if u.dof > 0 && u.reduced_chi2 > 1.0 + 5.0 * (2.0 / u.dof as f64).sqrt() {
        warnings.push(format!(
            "reduced χ² = {:.1} is far above 1 (its spread for {} degrees of freedom is ±{:.2}): the residuals are {:.1}× the stated σ, so either σ is understated or the model does not describe the data{}",
            u.reduced_chi2,
            u.dof,
            (2.0 / u.dof as f64).sqrt(),
            u.reduced_chi2.sqrt(),
            if plan.absolute_sigma { "" } else { "; the standard errors, scaled by it, then measure the misfit, not the parameters' uncertainty" }
        ));
    }
    // Records in the wrong unit (mrad or mm where rad or m are read): the
    // data a thousand times the model's size, the fit hopeless. Said
    // first, as the likely cause of everything else it warns about.
    let mut unit_warnings = Vec::new();
    for (d, values) in plan.datasets.iter().zip(&eval.model) {
        if let Dataset::Series(s) = d {
            let r: Vec<f64> = values.iter().zip(&s.y).zip(&s.sigma).map(|((m, y), sg)| (m - y) / sg).collect();
            let rho = lag1_autocorrelation(&r);
            if r.len() >= 20 && rho > 0.5 {
                warnings.push(format!(
                    "the residuals of `{}` are correlated from one point to the next (lag-1 autocorrelation {rho:.2}): they are structured, not noise, a sign of a model error or a sensor drift the model does not have",
                    s.name
                ));
            }
            let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
            let (data, model) = (rms(&s.y), rms(values));
            let ratio = data / model;
            let unit = s.quantity.unit();
            let smaller = match unit {
                "rad" => Some("mrad"),
                "m" => Some("mm"),
                "rad/s" => Some("mrad/s"),
                "m/s" => Some("mm/s"),
                _ => None,
            };
            // The mean square of the normalised residuals far above 1, the
            // ratio within a factor 3 of 1000.
            let hopeless = rms(&r) > 10.0;
            if let (Some(small), true, true) = (smaller, hopeless, (1000.0 / 3.0..3000.0).contains(&ratio)) {
                unit_warnings.push(format!(
                    "the data of `{}` are about {}× the model (RMS {} against {} {unit}, σ {}): are they in {small}? records are read in SI units ({unit}); divide the column by 1000",
                    s.name,
                    g3(ratio),
                    g3(data),
                    g3(model),
                    g3(s.sigma.first().copied().unwrap_or(f64::NAN))
                ));
            }
        }
    }
    warnings.splice(0..0, unit_warnings);
    let (mf, nf) = (m as f64, n as f64);
    let (aic, bic) = if plan.absolute_sigma {
        (chi2 + 2.0 * nf, chi2 + nf * mf.ln())
    } else {
        let l = mf * (chi2 / mf).ln();
        (l + 2.0 * nf, l + nf * mf.ln())
    };
    let correlation = (0..n).map(|i| (0..n).map(|j| u.corr[(i, j)]).collect()).collect();
    Ok(FitReport {
        name: plan.name.clone(),
        title: plan.title.clone(),
        params,
        correlation,
        chi2,
        dof: u.dof,
        reduced_chi2: u.reduced_chi2,
        n_residuals: m,
        aic,
        bic,
        condition_number: u.condition,
        datasets,
        warnings,
        starts: outcomes,
        best,
        at_best,
        minima,
        converged,
        solves: model.solves(),
        gun: plan.gun_json_at(&x),
        rows,
        profiles,
        resolved: plan.resolved.clone(),
        uncertainty: u,
    })
}

/// Why a profile's side is open, in `fit.json`.
fn open_name(o: Open) -> &'static str {
    match o {
        Open::Bound => "bound",
        Open::OtherAtBound(_) => "other_at_bound",
        Open::Points => "points",
        Open::Failed => "failed",
    }
}

fn join_and(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [a] => a.to_string(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

/// Shortest exact decimal form; scientific for very large or small values.
pub fn fmt_num(x: f64) -> String {
    if x != 0.0 && x.is_finite() && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// A number, or `null` where it is not finite (JSON has no NaN).
fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// The lag-1 autocorrelation of a sequence, Σ (r_i − r̄)(r_{i+1} − r̄) /
/// Σ (r_i − r̄)² (NaN for fewer than two values or none varying).
pub fn lag1_autocorrelation(r: &[f64]) -> f64 {
    if r.len() < 2 {
        return f64::NAN;
    }
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let den: f64 = r.iter().map(|x| (x - mean) * (x - mean)).sum();
    let num: f64 = r.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum();
    num / den
}

impl FitReport {
    /// The exit status: a usable optimum (converged, nothing at a bound,
    /// every parameter determined by the data).
    pub fn ok(&self) -> bool {
        self.converged && !self.params.iter().any(|p| p.at_bound || !p.determined)
    }

    /// `fit.json`: the resolved fit file and everything printed.
    pub fn json(&self) -> Value {
        let names: Vec<&str> = self.params.iter().map(|p| p.param.as_str()).collect();
        json!({
            "name": self.name,
            "title": self.title,
            "engine": {"name": "backlash", "version": env!("CARGO_PKG_VERSION")},
            "converged": self.converged,
            "params": self.params.iter().map(|p| json!({
                "param": p.param,
                "unit": p.unit,
                "estimate": num(p.estimate),
                "se": num(p.se),
                "se_percent": num(100.0 * p.se / p.estimate.abs()),
                "ci_lo": num(p.ci.0),
                "ci_hi": num(p.ci.1),
                "at_bound": p.at_bound,
                "se_valid": p.se_valid,
                "determined": p.determined,
                "initial": p.initial,
                "bounds": [num(p.bounds.0), num(p.bounds.1)],
                "profile_lo": p.profile.map(|(lo, _)| lo.map_or(Value::Null, num)),
                "profile_hi": p.profile.map(|(_, hi)| hi.map_or(Value::Null, num)),
            })).collect::<Vec<_>>(),
            "correlation": self.correlation.iter().map(|r| r.iter().map(|&c| num(c)).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "chi2": num(self.chi2),
            "dof": self.dof,
            "reduced_chi2": num(self.reduced_chi2),
            "n_residuals": self.n_residuals,
            "n_params": self.params.len(),
            "aic": num(self.aic),
            "bic": num(self.bic),
            "condition_number": num(self.condition_number),
            "singular_values": self.uncertainty.singular.iter().map(|&s| num(s)).collect::<Vec<_>>(),
            "datasets": self.datasets.iter().map(|d| {
                let mut o = json!({"dataset": d.dataset, "quantity": d.quantity, "unit": d.unit, "n": d.n, "rms": num(d.rms)});
                if let Some((model, observed, sigma)) = d.scalar {
                    o["model"] = num(model);
                    o["observed"] = num(observed);
                    o["sigma"] = num(sigma);
                }
                o
            }).collect::<Vec<_>>(),
            "warnings": self.warnings,
            "starts": self.starts.iter().enumerate().map(|(i, o)| json!({
                "start": i,
                "cost": num(o.chi2),
                "converged": o.converged,
                "evaluations": o.evaluations,
                "termination": o.termination,
                "initial": names.iter().zip(&o.x0).map(|(n, v)| (n.to_string(), num(*v))).collect::<serde_json::Map<_, _>>(),
                "estimate": names.iter().zip(&o.x).map(|(n, v)| (n.to_string(), num(*v))).collect::<serde_json::Map<_, _>>(),
            })).collect::<Vec<_>>(),
            "best_start": self.best,
            "starts_at_best": self.at_best.len(),
            "minima": self.minima.iter().map(|(c, s)| json!({"chi2": num(*c), "starts": s})).collect::<Vec<_>>(),
            "solves": self.solves,
            "profiles": if self.profiles.is_empty() { Value::Null } else {
                Value::Array(self.profiles.iter().map(|p| json!({
                    "param": names[p.param],
                    "threshold": num(p.threshold),
                    "ci_lo": p.lo.map_or(Value::Null, num),
                    "ci_hi": p.hi.map_or(Value::Null, num),
                    "lo_open": p.lo_open.map(open_name),
                    "hi_open": p.hi_open.map(open_name),
                    "points": p.points.iter().map(|(v, c)| json!([num(*v), num(*c)])).collect::<Vec<_>>(),
                })).collect())
            },
            "fit": self.resolved,
            "gun": self.gun,
        })
    }

    /// The printed summary: the parameter table, the statistics, the
    /// strong correlations and every warning.
    pub fn text(&self) -> String {
        let mut out = String::new();
        let profiled = self.params.iter().any(|p| p.profile.is_some());
        let mut head = vec!["param", "estimate", "SE", "SE %", "95 % interval"];
        if profiled {
            head.push("profile 95 %");
        }
        head.extend(["unit", "at bound"]);
        let mut rows = vec![head.into_iter().map(String::from).collect::<Vec<String>>()];
        for p in &self.params {
            // Values that are not valid are shown in parentheses.
            let mark = |valid: bool, s: String| if valid { s } else { format!("({s})") };
            let mut row = vec![
                p.param.clone(),
                g6(p.estimate),
                mark(p.se_valid, g3(p.se)),
                mark(p.se_valid, format!("{:.3}", 100.0 * p.se / p.estimate.abs())),
                mark(p.se_valid, format!("[{}, {}]", g6(p.ci.0), g6(p.ci.1))),
            ];
            if profiled {
                row.push(match p.profile {
                    Some((lo, hi)) => format!("[{}, {}]", lo.map_or("open".into(), g6), hi.map_or("open".into(), g6)),
                    None => String::new(),
                });
            }
            row.push(p.unit.clone());
            row.push(if p.at_bound { "yes".into() } else { String::new() });
            rows.push(row);
        }
        out.push_str(&left_aligned(&rows));
        out.push_str(&format!(
            "residuals m {}, parameters n {}, dof {}, χ² {}, reduced χ² {}\n",
            self.n_residuals,
            self.params.len(),
            self.dof,
            g6(self.chi2),
            g6(self.reduced_chi2)
        ));
        for d in &self.datasets {
            match d.scalar {
                None => out.push_str(&format!(
                    "  {} ({}, {} points): RMS {} {}\n",
                    d.dataset,
                    d.quantity,
                    d.n,
                    g3(d.rms),
                    d.unit
                )),
                Some((model, observed, sigma)) => out.push_str(&format!(
                    "  {} ({}): model {} against {} ± {} {}\n",
                    d.dataset,
                    d.quantity,
                    g6(model),
                    g6(observed),
                    g3(sigma),
                    d.unit
                )),
            }
        }
        out.push_str(&format!(
            "AIC {}, BIC {}, condition number {}, starts at the best {} of {} ({} distinct minima), {} solves\n",
            g6(self.aic),
            g6(self.bic),
            g3(self.condition_number),
            self.at_best.len(),
            self.starts.len(),
            self.minima.len(),
            self.solves
        ));
        let n = self.params.len();
        let strong: Vec<String> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .filter(|&(i, j)| self.correlation[i][j].abs() > 0.95)
            .map(|(i, j)| {
                format!("{} / {}: {:+.4}", self.params[i].param, self.params[j].param, self.correlation[i][j])
            })
            .collect();
        if !strong.is_empty() {
            out.push_str(&format!("correlations above 0.95: {}\n", strong.join("; ")));
        }
        for w in &self.warnings {
            out.push_str(&format!("warning: {w}\n"));
        }
        out
    }
}

/// Six significant digits.
fn g6(x: f64) -> String {
    sig(x, 6)
}

fn g3(x: f64) -> String {
    sig(x, 3)
}

fn sig(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return if x.is_nan() { "—".into() } else { format!("{x}") };
    }
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{:.*e}", digits - 1, x)
    } else {
        let mag = if x == 0.0 { 0 } else { x.abs().log10().floor() as i32 };
        let decimals = (digits as i32 - 1 - mag).max(0) as usize;
        format!("{x:.decimals$}")
    }
}

fn left_aligned(rows: &[Vec<String>]) -> String {
    let widths: Vec<usize> =
        (0..rows[0].len()).map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0)).collect();
    let mut out = String::new();
    for r in rows {
        let line: Vec<String> = r.iter().zip(&widths).map(|(s, w)| format!("{s:<w$}")).collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
    }
    out
}

/// Writes `fit.json`, `fitted_gun.json` and `residuals.parquet` into `dir`
/// (created), each under a temporary name and renamed when complete.
pub fn write(report: &FitReport, dir: &Path) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
    let rows = &report.rows;
    let df = DataFrame::new(
        rows.len(),
        vec![
            Column::new("dataset".into(), rows.iter().map(|r| r.0.clone()).collect::<Vec<String>>()),
            Column::new("t".into(), rows.iter().map(|r| r.1).collect::<Vec<Option<f64>>>()),
            Column::new("observed".into(), rows.iter().map(|r| r.2).collect::<Vec<f64>>()),
            Column::new("model".into(), rows.iter().map(|r| r.3).collect::<Vec<f64>>()),
            Column::new("residual".into(), rows.iter().map(|r| r.3 - r.2).collect::<Vec<f64>>()),
            Column::new("normalised".into(), rows.iter().map(|r| (r.3 - r.2) / r.4).collect::<Vec<f64>>()),
            Column::new("sigma".into(), rows.iter().map(|r| r.4).collect::<Vec<f64>>()),
        ],
    )?;
    let meta = vec![
        (META_FIT.to_string(), serde_json::to_string(&report.resolved)?),
        (META_VERSION.to_string(), format!("backlash {}", env!("CARGO_PKG_VERSION"))),
        (META_TABLE.to_string(), "residuals".to_string()),
    ];
    let mut t = TableWriter::create(&dir.join("residuals.parquet"), meta)?;
    t.write(&df)?;
    t.finish(df)?;
    write_atomic(&dir.join("fitted_gun.json"), (serde_json::to_string_pretty(&report.gun)? + "\n").as_bytes())?;
    write_atomic(&dir.join("fit.json"), (serde_json::to_string_pretty(&report.json())? + "\n").as_bytes())?;
    Ok(())
}
