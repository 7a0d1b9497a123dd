//! Resolving an optimisation file into a validated plan: the base gun, the
//! design variables with their coordinates, the uncertain cases as a study
//! plan (the same cases around every design), the objective and the
//! constraints. Every error names the key path with its line and column,
//! the value and the fix; nothing past the plan re-checks input.

use std::path::Path;

use serde_json::{json, Map, Value};
use thiserror::Error;

use super::spec::{AggName, AggregateSpec, OptimizeSpec, VariableSpec};
use crate::fit::spec::ScaleSpec;
use crate::gun::field::Field;
use crate::gun::{spec as gunspec, Gun, GunSpec};
use crate::rank::Objective;
use crate::search::coords::{Coord, Scale};
use crate::solve::Simulation;
use crate::study::locate::{locate, KeyPath};
use crate::study::plan::{base_gun, root};
use crate::study::{AxisKind, Plan};

/// A bad optimisation file: names the file, the key path (with line and
/// column when it can be found) and the fix.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("optimize `{file}`: {}{msg}", location(.path, .at))]
pub struct OptimizeError {
    pub file: String,
    pub path: String,
    pub at: Option<(usize, usize)>,
    pub msg: String,
}

fn location(path: &str, at: &Option<(usize, usize)>) -> String {
    match (path.is_empty(), at) {
        (true, None) => String::new(),
        (true, Some((l, c))) => format!("line {l}, column {c}: "),
        (false, None) => format!("`{path}`: "),
        (false, Some((l, c))) => format!("`{path}` (line {l}, column {c}): "),
    }
}

struct Ctx<'a> {
    file: String,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, path: &KeyPath, msg: impl Into<String>) -> OptimizeError {
        OptimizeError {
            file: self.file.clone(),
            path: path.to_string(),
            at: if path.0.is_empty() { None } else { locate(self.text, path) },
            msg: msg.into(),
        }
    }
}

/// One design variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub field: Field,
    pub coord: Coord,
    pub initial: Option<f64>,
}

/// How an aggregate combines the uncertain cases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Agg {
    Worst,
    Mean,
    Best,
    Quantile(f64),
    MeanPlusSd(f64),
    /// The standard deviation (n − 1) of the signed values (of the
    /// magnitude when the metric is written `|m|`): the round-to-round
    /// spread.
    Sd,
    /// The share of the cases above (`true`) or below a limit.
    Exceedance {
        above: bool,
        limit: f64,
    },
}

impl Agg {
    pub fn name(self) -> &'static str {
        match self {
            Agg::Worst => "worst",
            Agg::Mean => "mean",
            Agg::Best => "best",
            Agg::Quantile(_) => "quantile",
            Agg::MeanPlusSd(_) => "mean_plus_sd",
            Agg::Sd => "sd",
            Agg::Exceedance { .. } => "exceedance",
        }
    }
}

/// An aggregate of one reduction over the uncertain cases.
#[derive(Debug, Clone, PartialEq)]
pub struct Aggregate {
    /// The metric as written (`abs_max`, `|gamma_dot_exit|`, `-frequency_hz`).
    pub written: String,
    pub metric: Objective,
    /// Its index in the reduction columns.
    pub index: usize,
    pub agg: Agg,
}

impl Aggregate {
    /// The column naming it in `history.parquet`: `worst_abs_max`,
    /// `quantile0.95_abs_max`, `exceedance_gt0.002_abs_max`.
    pub fn column(&self) -> String {
        let m = &self.metric.metric;
        match self.agg {
            Agg::Quantile(q) => format!("quantile{q}_{m}"),
            Agg::MeanPlusSd(k) => format!("mean_plus_{k}sd_{m}"),
            Agg::Exceedance { above, limit } => format!("exceedance_{}{limit}_{m}", if above { "gt" } else { "lt" }),
            a => format!("{}_{m}", a.name()),
        }
    }
}

/// A limit on an aggregate.
#[derive(Debug, Clone, PartialEq)]
pub struct Constraint {
    pub aggregate: Aggregate,
    /// `le` (true) or `ge`, and the limit.
    pub upper: bool,
    pub limit: f64,
}

impl Constraint {
    /// Its value scaled for the search: (aggregate − limit)/|limit| for
    /// `le`, (limit − aggregate)/|limit| for `ge` (|limit| as 1 when the
    /// limit is 0); feasible when ≤ 0.
    pub fn scaled(&self, value: f64) -> f64 {
        let scale = if self.limit == 0.0 { 1.0 } else { self.limit.abs() };
        if self.upper {
            (value - self.limit) / scale
        } else {
            (self.limit - value) / scale
        }
    }
}

/// A validated optimisation, ready to run.
#[derive(Debug, Clone)]
pub struct OptimizePlan {
    pub name: String,
    pub title: Option<String>,
    pub base: GunSpec,
    pub base_json: Value,
    pub variables: Vec<Variable>,
    /// The uncertain cases around the base gun; a relative field's sample
    /// values are its u (the variable's factor is 1 + u).
    pub cases: Plan,
    /// (axis, field, variable) of each relative tolerance.
    pub relative: Vec<(usize, usize, usize)>,
    pub objective: Aggregate,
    pub constraints: Vec<Constraint>,
    pub starts: usize,
    pub seed: u64,
    pub max_evaluations: usize,
    pub scan: usize,
    pub landscape: usize,
    pub sim: Simulation,
    /// The file as resolved (the base gun inlined, defaults filled in).
    pub resolved: Value,
    /// The uncertain block as written, for the study of a design.
    pub uncertain: Value,
}

impl OptimizePlan {
    pub fn from_file(path: &Path) -> Result<OptimizePlan, OptimizeError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| OptimizeError {
            file: file.clone(),
            path: String::new(),
            at: None,
            msg: format!("cannot read it: {e}"),
        })?;
        OptimizePlan::from_text(&text, &file, path.parent().unwrap_or(Path::new(".")))
    }

    pub fn from_text(text: &str, file: &str, dir: &Path) -> Result<OptimizePlan, OptimizeError> {
        let ctx = Ctx { file: file.to_string(), text };
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: OptimizeSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let at = (inner.line() > 0).then(|| (inner.line(), inner.column()));
            let msg = inner.to_string();
            let msg = crate::error::json_message(&path, msg.split(" at line ").next().unwrap_or(&msg));
            OptimizeError { file: file.to_string(), path: if path == "." { String::new() } else { path }, at, msg }
        })?;
        let raw: Value = serde_json::from_str(text).unwrap_or(Value::Null);
        resolve(&ctx, &spec, &raw, dir)
    }

    /// The box's coordinates of every variable.
    pub fn coords(&self) -> Vec<Coord> {
        self.variables.iter().map(|v| v.coord).collect()
    }

    /// The gun at design `x` without uncertainty (the nominal case).
    pub fn nominal_gun(&self, x: &[f64]) -> Result<Gun, String> {
        let mut spec = self.base.clone();
        for (v, &value) in self.variables.iter().zip(x) {
            v.field.set(&mut spec, &crate::gun::field::FieldValue::Num(value))?;
        }
        let gun = Gun::from_spec(&spec).map_err(|e| e.to_string())?;
        self.sim.validate(gun.t_g).map_err(|e| e.to_string())?;
        Ok(gun)
    }

    /// The gun JSON at design `x` (usable as `--gun`).
    pub fn gun_json_at(&self, x: &[f64]) -> Value {
        let mut gun = self.base_json.clone();
        for (v, &value) in self.variables.iter().zip(x) {
            let _ = gunspec::set_field(&mut gun, &v.name, json!(value));
        }
        gun
    }
}

fn metric(ctx: &Ctx, path: &KeyPath, a: &AggregateSpec, objective: bool) -> Result<Aggregate, OptimizeError> {
    let m = Objective::parse(&a.metric).map_err(|e| ctx.err(&path.clone().key("metric"), e.to_string()))?;
    let index = crate::reductions::Reductions::COLUMNS
        .iter()
        .position(|c| *c == m.metric)
        .expect("a parsed metric is a column");
    let given = |k: &str| match k {
        "q" => a.q.is_some(),
        "k_sd" => a.k_sd.is_some(),
        "gt" => a.gt.is_some(),
        "lt" => a.lt.is_some(),
        "le" => a.le.is_some(),
        _ => a.ge.is_some(),
    };
    let only = |allowed: &[&str]| -> Result<(), OptimizeError> {
        for k in ["q", "k_sd", "gt", "lt", "le", "ge"] {
            if given(k) && !allowed.contains(&k) {
                let why = match k {
                    "le" | "ge" if objective => {
                        "the objective is minimised, it has no limit; give limits in `constraints`".to_string()
                    }
                    _ => format!("`{k}` does not belong to agg `{}`", a.agg.name()),
                };
                return Err(ctx.err(&path.clone().key(k), why));
            }
        }
        Ok(())
    };
    let limits: &[&str] = if objective { &[] } else { &["le", "ge"] };
    let with = |extra: &[&'static str]| -> Vec<&str> { limits.iter().copied().chain(extra.iter().copied()).collect() };
    let agg = match a.agg {
        AggName::Worst => {
            only(&with(&[]))?;
            Agg::Worst
        }
        AggName::Mean => {
            only(&with(&[]))?;
            Agg::Mean
        }
        AggName::Best => {
            only(&with(&[]))?;
            Agg::Best
        }
        AggName::Quantile => {
            only(&with(&["q"]))?;
            let q = a.q.ok_or_else(|| {
                ctx.err(&path.clone().key("q"), "missing: `quantile` needs its level q in (0, 1), e.g. 0.95")
            })?;
            if !(q > 0.0 && q < 1.0) {
                return Err(ctx.err(&path.clone().key("q"), format!("q must lie in (0, 1), got {q}")));
            }
            Agg::Quantile(q)
        }
        AggName::MeanPlusSd => {
            only(&with(&["k_sd"]))?;
            let k = a.k_sd.ok_or_else(|| {
                ctx.err(
                    &path.clone().key("k_sd"),
                    "missing: `mean_plus_sd` needs k_sd, the standard deviations added (e.g. 3)",
                )
            })?;
            if !k.is_finite() {
                return Err(ctx.err(&path.clone().key("k_sd"), "k_sd must be a finite number"));
            }
            Agg::MeanPlusSd(k)
        }
        AggName::Sd => {
            only(&with(&[]))?;
            Agg::Sd
        }
        AggName::Exceedance => {
            if objective {
                return Err(ctx.err(&path.clone().key("agg"), "`exceedance` is a share of cases, for constraints; the objective takes worst, mean, best, quantile, mean_plus_sd or sd"));
            }
            only(&with(&["gt", "lt"]))?;
            match (a.gt, a.lt) {
                (Some(l), None) => Agg::Exceedance { above: true, limit: l },
                (None, Some(l)) => Agg::Exceedance { above: false, limit: l },
                _ => {
                    return Err(ctx.err(
                        &path.clone().key("agg"),
                        "`exceedance` needs exactly one of `gt` (the share above a limit) or `lt` (below)",
                    ))
                }
            }
        }
    };
    Ok(Aggregate { written: a.metric.clone(), metric: m, index, agg })
}

fn resolve(ctx: &Ctx, spec: &OptimizeSpec, raw: &Value, dir: &Path) -> Result<OptimizePlan, OptimizeError> {
    let name_ok = !spec.name.is_empty()
        && !spec.name.starts_with('.')
        && spec.name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
    if !name_ok {
        return Err(ctx.err(
            &root().key("name"),
            format!("`{}` cannot name a results folder; use letters, digits, `_`, `-`, `.` (not first)", spec.name),
        ));
    }
    let base_json = base_gun(&spec.gun, &spec.set, dir).map_err(|(p, m)| ctx.err(&p, m))?;
    let base: GunSpec = gunspec::parse(&base_json).map_err(|e| ctx.err(&root().key("set"), e.to_string()))?;
    if spec.simulation.accuracy.is_some() {
        return Err(ctx.err(
            &root().key("simulation").key("accuracy"),
            "the accuracy check is a study's: run `optimum_study.json` to check the optimum's cases",
        ));
    }

    // The variables.
    if spec.variables.is_empty() {
        return Err(ctx.err(
            &root().key("variables"),
            "no design variable; name at least one gun field, e.g. {\"d\": {\"bounds\": [0.02, 0.5]}}",
        ));
    }
    let mut variables = Vec::new();
    for (key, v) in &spec.variables {
        let path = root().key("variables").key(key);
        let vs: VariableSpec = serde_json::from_value(v.clone()).map_err(|e| {
            ctx.err(
                &path,
                format!("{e}; a variable is {{\"bounds\": [lo, hi], \"scale\": \"linear\"|\"log\", \"initial\": x}}"),
            )
        })?;
        let field = Field::resolve(key).ok_or_else(|| ctx.err(&path, gunspec::unknown_field(key, false)))?;
        if !field.is_numeric() {
            return Err(ctx.err(
                &path,
                format!("`{key}` is an option, not a number; sweep its values in `uncertain.grid` or fix it in `set`"),
            ));
        }
        if spec.set.contains_key(key) {
            return Err(ctx.err(&path, format!("`{key}` is both in `set` and a variable; remove one")));
        }
        if field.get(&base).is_none() && !matches!(key.as_str(), "zeta" | "c") {
            return Err(ctx.err(&path, format!("the gun has no `{key}` (a hydraulic recoil parameter on a {} recoil, or a coefficient of a measured pressure table)", base.recoil.model_name())));
        }
        let (lo, hi) = vs.bounds;
        let bpath = path.clone().key("bounds");
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(ctx.err(&bpath, format!("bounds must be finite with lower < upper, got [{lo}, {hi}]")));
        }
        let scale = match vs.scale {
            Some(ScaleSpec::Log) => Scale::Log,
            _ => Scale::Linear,
        };
        if scale == Scale::Log && !(lo > 0.0) {
            return Err(ctx.err(&bpath, format!("a log scale needs bounds > 0, got [{lo}, {hi}]")));
        }
        if let Some(i) = vs.initial {
            if !(i >= lo && i <= hi) {
                return Err(ctx.err(&path.clone().key("initial"), format!("{i} lies outside the bounds [{lo}, {hi}]")));
            }
        }
        variables.push(Variable {
            name: key.clone(),
            field,
            coord: Coord::bounded(lo, hi, scale),
            initial: vs.initial,
        });
    }
    if variables.iter().any(|v| v.name == "zeta") && variables.iter().any(|v| v.name == "c") {
        return Err(ctx.err(
            &root().key("variables").key("c"),
            "`zeta` and `c` are both variables; they are two ways of giving one damping",
        ));
    }
    let is_var = |k: &str| variables.iter().position(|v| v.name == k);

    // The uncertain cases: the study blocks, relative tolerances replaced by their laws.
    let u = &spec.uncertain;
    let upath = root().key("uncertain");
    let both = |path: KeyPath, k: &str| {
        ctx.err(&path, format!("`{k}` is a design variable and uncertain; a variable's tolerance is written in `uncertain.sample.params` as {{\"relative\": LAW}} (its value × (1 + u))"))
    };
    for k in u.grid.keys() {
        if is_var(k).is_some() {
            return Err(both(upath.clone().key("grid").key(k), k));
        }
    }
    for (i, g) in u.zip.iter().enumerate() {
        for k in g.keys() {
            if is_var(k).is_some() {
                return Err(both(upath.clone().key("zip").index(i).key(k), k));
            }
        }
    }
    for (i, k) in u.signs.iter().enumerate() {
        if is_var(k).is_some() {
            return Err(both(upath.clone().key("signs").index(i), k));
        }
    }
    let mut sample = u.sample.clone();
    let mut relative_vars: Vec<(String, usize)> = Vec::new();
    if let Some(Value::Object(s)) = sample.as_mut() {
        if let Some(Value::Object(params)) = s.get_mut("params") {
            for (k, law) in params.iter_mut() {
                let ppath = upath.clone().key("sample").key("params").key(k);
                let rel = law.as_object().and_then(|o| o.get("relative")).cloned();
                match (rel, is_var(k)) {
                    (Some(inner), Some(j)) => {
                        if law.as_object().is_some_and(|o| o.len() != 1) {
                            return Err(ctx.err(&ppath, "a relative tolerance is {\"relative\": LAW} alone"));
                        }
                        *law = inner;
                        relative_vars.push((k.clone(), j));
                    }
                    (Some(_), None) => {
                        return Err(ctx.err(&ppath.key("relative"), format!("`{k}` is not a design variable; a relative tolerance is of a variable (give its law as in a study otherwise)")))
                    }
                    (None, Some(_)) => return Err(both(ppath, k)),
                    (None, None) => {}
                }
            }
        }
    }
    let mut study = Map::new();
    study.insert("name".into(), json!(spec.name));
    study.insert("gun".into(), base_json.clone());
    if !u.grid.is_empty() {
        study.insert("grid".into(), Value::Object(u.grid.clone()));
    }
    if !u.zip.is_empty() {
        study.insert("zip".into(), json!(u.zip));
    }
    if let Some(s) = &sample {
        study.insert("sample".into(), s.clone());
    }
    if !u.signs.is_empty() {
        study.insert("signs".into(), json!(u.signs));
    }
    study.insert("simulation".into(), serde_json::to_value(&spec.simulation).unwrap_or(Value::Null));
    let text = serde_json::to_string(&Value::Object(study)).expect("JSON");
    let cases = Plan::from_validated_text(&text, ctx.file.as_str(), dir).map_err(|e| {
        // The path is the study's: the same under `uncertain` here (or the
        // top-level key, for the simulation).
        let inner = raw.get("uncertain").cloned().unwrap_or(Value::Null);
        let path = if e.path.is_empty() || e.path.starts_with("simulation") {
            KeyPath::parse_in(&e.path, raw)
        } else {
            let p = KeyPath::parse_in(&e.path, &inner);
            KeyPath(upath.0.iter().cloned().chain(p.0).collect())
        };
        ctx.err(&path, e.msg)
    })?;
    let mut relative = Vec::new();
    if let Some((_, axis)) = cases.sample.as_ref() {
        let a = &cases.axes[*axis];
        debug_assert_eq!(a.kind, AxisKind::Sample);
        for (k, j) in &relative_vars {
            let f = a.fields.iter().position(|f| f.path == *k).expect("a sampled field is on the sample axis");
            relative.push((*axis, f, *j));
        }
    }

    let objective = metric(ctx, &root().key("objective"), &spec.objective, true)?;
    let mut constraints = Vec::new();
    for (i, c) in spec.constraints.iter().enumerate() {
        let path = root().key("constraints").index(i);
        let aggregate = metric(ctx, &path, c, false)?;
        if c.le.is_none() && c.ge.is_none() {
            return Err(ctx.err(&path, "a constraint needs a limit: `le` (at most) and/or `ge` (at least)"));
        }
        for (limit, upper, key) in [(c.le, true, "le"), (c.ge, false, "ge")] {
            if let Some(l) = limit {
                if !l.is_finite() {
                    return Err(ctx.err(&path.clone().key(key), "the limit must be a finite number"));
                }
                constraints.push(Constraint { aggregate: aggregate.clone(), upper, limit: l });
            }
        }
    }
    let m = &spec.method;
    if m.starts == 0 {
        return Err(ctx.err(&root().key("method").key("starts"), "needs at least 1 start"));
    }
    if (m.max_evaluations as u64) < (m.starts as u64 + m.scan as u64) {
        return Err(ctx.err(
            &root().key("method").key("max_evaluations"),
            format!(
                "{} evaluations cannot give {} starts (and a scan of {}) one each; raise it",
                m.max_evaluations, m.starts, m.scan
            ),
        ));
    }
    if m.landscape == 1 {
        return Err(ctx
            .err(&root().key("method").key("landscape"), "a landscape needs at least 2 points a side (0 draws none)"));
    }
    // The nominal gun must be valid across the box (each variable at each
    // bound, the others at their first start).
    let first: Vec<f64> = variables.iter().map(|v| v.initial.unwrap_or_else(|| v.coord.from_unit(0.5))).collect();
    let probe = |x: &[f64]| -> Result<(), String> {
        let mut g = base.clone();
        for (v, &value) in variables.iter().zip(x) {
            v.field.set(&mut g, &crate::gun::field::FieldValue::Num(value))?;
        }
        let gun = Gun::from_spec(&g).map_err(|e| e.to_string())?;
        cases.sim.validate(gun.t_g).map_err(|e| e.to_string())
    };
    probe(&first)
        .map_err(|e| ctx.err(&root().key("variables"), format!("the gun at the first start is invalid: {e}")))?;
    for (j, v) in variables.iter().enumerate() {
        for (b, which) in [(v.coord.lo, 0usize), (v.coord.hi, 1)] {
            let mut x = first.clone();
            x[j] = b;
            probe(&x).map_err(|e| {
                ctx.err(
                    &root().key("variables").key(&v.name).key("bounds").index(which),
                    format!("the gun is invalid at {} = {b}: {e}; narrow the bounds", v.name),
                )
            })?;
        }
    }
    let mut resolved = serde_json::to_value(spec).unwrap_or(Value::Null);
    if let Some(o) = resolved.as_object_mut() {
        o.remove("$schema");
        o.insert("gun".into(), base_json.clone());
        o.insert("set".into(), Value::Object(Map::new()));
        o.insert(
            "simulation".into(),
            json!({"t_end": cases.sim.t_end, "rtol": cases.sim.rtol, "atol": cases.sim.atol, "method": "DOP853"}),
        );
        o.insert("method".into(), serde_json::to_value(&spec.method).unwrap_or(Value::Null));
    }
    Ok(OptimizePlan {
        name: spec.name.clone(),
        title: spec.title.clone(),
        base,
        base_json,
        sim: cases.sim,
        variables,
        cases,
        relative,
        objective,
        constraints,
        starts: m.starts as usize,
        seed: m.seed,
        max_evaluations: m.max_evaluations as usize,
        scan: m.scan as usize,
        landscape: m.landscape as usize,
        resolved,
        uncertain: serde_json::to_value(&spec.uncertain).unwrap_or(Value::Null),
    })
}
