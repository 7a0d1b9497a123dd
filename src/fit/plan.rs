//! Resolving a fit file into a validated plan: the base gun, the fitted
//! parameters with their internal coordinates, the measured records read
//! and checked, the simulation settings. Every error names the key path
//! (with line and column), or the file, line and column of a record, the
//! value and the fix; nothing past the plan re-checks input.

use std::path::{Path, PathBuf};

use serde_json::{json, Map, Value};
use thiserror::Error;

use super::spec::{DataSpec, FitSpec, ParamSpec, ScaleSpec};
use crate::gun::field::{Field, FieldValue};
use crate::gun::{spec as gunspec, Gun, GunSpec};
use crate::reductions::Reductions;
use crate::search::coords::{Coord, Scale};
use crate::series::Quantity;
use crate::solve::Simulation;
use crate::study::locate::{locate, KeyPath};
use crate::study::plan::{base_gun, root};
use crate::table::Csv;

/// A bad fit file: names the file, the key path (with line and column when
/// it can be found) and the fix.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("fit `{file}`: {}{msg}", location(.path, .at))]
pub struct FitError {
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
    fn err(&self, path: &KeyPath, msg: impl Into<String>) -> FitError {
        FitError {
            file: self.file.clone(),
            path: path.to_string(),
            at: if path.0.is_empty() { None } else { locate(self.text, path) },
            msg: msg.into(),
        }
    }
}

/// What a fitted parameter sets.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// A gun field.
    Gun(Field),
    /// The additive bias of time series `datasets[i]`.
    Offset(usize),
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// As reported: the field's path, or `offset:<dataset>`.
    pub name: String,
    pub target: Target,
    pub initial: f64,
    pub coord: Coord,
    /// The unit the value is in, for the printed table.
    pub unit: String,
}

/// A measured time series, restricted to its window.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub quantity: Quantity,
    /// The file it was read from, as messages name it.
    pub file: String,
    pub t: Vec<f64>,
    pub y: Vec<f64>,
    pub sigma: Vec<f64>,
    /// The parameter index of its fitted bias, if any.
    pub offset: Option<usize>,
}

/// A measured reduction (the muzzle velocity by radar, say).
#[derive(Debug, Clone, PartialEq)]
pub struct Scalar {
    pub name: String,
    /// The reduction column and its index in [`Reductions::COLUMNS`].
    pub column: &'static str,
    pub index: usize,
    pub value: f64,
    pub sigma: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Dataset {
    Series(Series),
    Scalar(Scalar),
}

impl Dataset {
    pub fn name(&self) -> &str {
        match self {
            Dataset::Series(s) => &s.name,
            Dataset::Scalar(s) => &s.name,
        }
    }

    /// Residuals it contributes.
    pub fn len(&self) -> usize {
        match self {
            Dataset::Series(s) => s.t.len(),
            Dataset::Scalar(_) => 1,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A validated fit, ready to run.
#[derive(Debug, Clone)]
pub struct FitPlan {
    pub name: String,
    pub title: Option<String>,
    /// The base gun (the fitted fields at their initial values are set on
    /// it per evaluation).
    pub base: GunSpec,
    pub base_json: Value,
    pub params: Vec<Param>,
    pub datasets: Vec<Dataset>,
    pub sim: Simulation,
    pub absolute_sigma: bool,
    pub multistart: usize,
    pub seed: u64,
    /// The fit file as resolved (the base gun inlined, defaults filled in):
    /// what `fit.json` records.
    pub resolved: Value,
}

/// The fit's default integration settings: model values far more accurate
/// than any record (rtol 1e-10, atol 1e-14), the engine's horizon.
pub fn default_simulation() -> Simulation {
    Simulation { rtol: 1e-10, atol: 1e-14, ..Simulation::default() }
}

impl FitPlan {
    /// Reads and resolves a fit file; records are read relative to its folder.
    pub fn from_file(path: &Path) -> Result<FitPlan, FitError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| FitError {
            file: file.clone(),
            path: String::new(),
            at: None,
            msg: format!("cannot read it: {e}"),
        })?;
        FitPlan::from_text(&text, &file, path.parent().unwrap_or(Path::new(".")))
    }

    /// Resolves a fit given as text; `dir` is where relative paths start.
    pub fn from_text(text: &str, file: &str, dir: &Path) -> Result<FitPlan, FitError> {
        let ctx = Ctx { file: file.to_string(), text };
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: FitSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let at = (inner.line() > 0).then(|| (inner.line(), inner.column()));
            let msg = inner.to_string();
            let msg = crate::error::json_message(&path, msg.split(" at line ").next().unwrap_or(&msg));
            FitError { file: file.to_string(), path: if path == "." { String::new() } else { path }, at, msg }
        })?;
        resolve(&ctx, &spec, dir)
    }

    /// The gun at parameter values `x` (gun fields only; offsets are not
    /// gun fields), validated, or why it is invalid.
    pub fn gun_at(&self, x: &[f64]) -> Result<Gun, String> {
        let spec = self.spec_at(x)?;
        let gun = Gun::from_spec(&spec).map_err(|e| e.to_string())?;
        self.sim.validate(gun.t_g).map_err(|e| e.to_string())?;
        Ok(gun)
    }

    /// The gun spec with the fitted fields at `x`.
    pub fn spec_at(&self, x: &[f64]) -> Result<GunSpec, String> {
        let mut spec = self.base.clone();
        for (p, &v) in self.params.iter().zip(x) {
            if let Target::Gun(f) = &p.target {
                f.set(&mut spec, &FieldValue::Num(v))?;
            }
        }
        Ok(spec)
    }

    /// The gun's JSON with the fitted fields at `x`: usable as `--gun`.
    pub fn gun_json_at(&self, x: &[f64]) -> Value {
        let mut gun = self.base_json.clone();
        for (p, &v) in self.params.iter().zip(x) {
            if let Target::Gun(f) = &p.target {
                // The plan checked every field can be set.
                let _ = gunspec::set_field(&mut gun, &f.path, json!(v));
            }
        }
        gun
    }

    /// Residuals in all (m).
    pub fn residual_count(&self) -> usize {
        self.datasets.iter().map(Dataset::len).sum()
    }

    /// The initial values of every parameter.
    pub fn initial(&self) -> Vec<f64> {
        self.params.iter().map(|p| p.initial).collect()
    }

    pub fn coords(&self) -> Vec<Coord> {
        self.params.iter().map(|p| p.coord).collect()
    }
}

fn resolve(ctx: &Ctx, spec: &FitSpec, dir: &Path) -> Result<FitPlan, FitError> {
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
        return Err(ctx.err(&root().key("simulation").key("accuracy"), "the accuracy check is a study's; a fit solves at its own tolerances (rtol 1e-10 by default): set rtol and atol"));
    }
    let defaults = default_simulation();
    let sim = Simulation {
        t_end: spec.simulation.t_end.unwrap_or(defaults.t_end),
        rtol: spec.simulation.rtol.unwrap_or(defaults.rtol),
        atol: spec.simulation.atol.unwrap_or(defaults.atol),
        ..defaults
    };
    let base_gun = Gun::from_spec(&base).map_err(|e| ctx.err(&root().key("gun"), e.to_string()))?;
    sim.validate(base_gun.t_g).map_err(|e| ctx.err(&root().key("simulation").key(e.name), e.msg))?;
    if spec.multistart == 0 {
        return Err(ctx.err(&root().key("multistart"), "needs at least 1 start (the initial values); 8 is the default"));
    }

    // The fitted gun fields.
    if spec.params.is_empty() {
        return Err(ctx.err(&root().key("params"), "no parameter to fit; name at least one gun field, e.g. {\"k\": {\"initial\": 1.8e7, \"bounds\": [1e7, 4e7]}}"));
    }
    let mut params: Vec<Param> = Vec::new();
    for (key, v) in &spec.params {
        let path = root().key("params").key(key);
        let ps: ParamSpec = serde_json::from_value(v.clone()).map_err(|e| {
            ctx.err(
                &path,
                format!("{e}; a parameter is {{\"initial\": x, \"bounds\": [lo, hi], \"scale\": \"linear\"|\"log\"}}"),
            )
        })?;
        let field = Field::resolve(key).ok_or_else(|| ctx.err(&path, gunspec::unknown_field(key, false)))?;
        if !field.is_numeric() {
            return Err(ctx.err(
                &path,
                format!(
                    "`{key}` is an option ({}), not a number: a fit varies numeric fields; set it in `set`",
                    field.choices().join(", ")
                ),
            ));
        }
        if spec.set.contains_key(key) {
            return Err(ctx.err(&path, format!("`{key}` is both in `set` and in `params`; remove one")));
        }
        if field.get(&base).is_none() && !matches!(key.as_str(), "zeta" | "c") {
            return Err(ctx.err(
                &path,
                format!(
                    "the gun has no `{key}`: {}",
                    if key.starts_with("recoil.") {
                        format!(
                            "it is a parameter of the hydraulic recoil law, and the gun's recoil model is {}",
                            base.recoil.model_name()
                        )
                    } else {
                        "its pressure is a measured table, which has no coefficients".into()
                    }
                ),
            ));
        }
        let (lo, hi) = ps.bounds;
        let bpath = path.clone().key("bounds");
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(ctx.err(&bpath, "bounds must be finite numbers"));
        }
        if !(lo < hi) {
            return Err(ctx.err(&bpath, format!("lower bound {lo} is not below the upper {hi}; give [lower, upper]")));
        }
        let scale = match ps.scale {
            Some(ScaleSpec::Log) => Scale::Log,
            _ => Scale::Linear,
        };
        if scale == Scale::Log && !(lo > 0.0) {
            return Err(ctx.err(
                &bpath,
                format!("a log scale needs bounds > 0, got [{lo}, {hi}]; use \"scale\": \"linear\" or positive bounds"),
            ));
        }
        if !(ps.initial >= lo && ps.initial <= hi) {
            return Err(ctx.err(
                &path.clone().key("initial"),
                format!("{} lies outside the bounds [{lo}, {hi}]; start inside them", ps.initial),
            ));
        }
        params.push(Param {
            name: key.clone(),
            target: Target::Gun(field),
            initial: ps.initial,
            coord: Coord::bounded(lo, hi, scale),
            unit: crate::gun::field::unit(key).to_string(),
        });
    }
    if params.iter().any(|p| p.name == "zeta") && params.iter().any(|p| p.name == "c") {
        let path = root().key("params").key("c");
        return Err(ctx.err(&path, "`zeta` and `c` are both fitted; they are two ways of giving one damping: fit one"));
    }

    // The records.
    let mut datasets: Vec<Dataset> = Vec::new();
    for (i, d) in spec.data.iter().enumerate() {
        let path = root().key("data").index(i);
        let name = d.name.clone().unwrap_or_else(|| i.to_string());
        if datasets.iter().any(|x| x.name() == name) {
            return Err(ctx.err(
                &path.clone().key("name"),
                format!("the name `{name}` is given to two datasets; name each once"),
            ));
        }
        datasets.push(read_dataset(ctx, &path, d, name, dir, &sim)?);
        if let (Some(true), Dataset::Series(s)) = (d.offset, datasets.last_mut().expect("just pushed")) {
            let typical = s.sigma.iter().copied().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
            s.offset = Some(params.len());
            params.push(Param {
                name: format!("offset:{}", s.name),
                target: Target::Offset(i),
                initial: 0.0,
                coord: Coord::free(typical),
                unit: s.quantity.unit().to_string(),
            });
        }
    }
    if datasets.is_empty() {
        return Err(ctx.err(
            &root().key("data"),
            "no data to fit; give at least one record (a CSV time series or a scalar target)",
        ));
    }
    let m: usize = datasets.iter().map(Dataset::len).sum();
    if m < params.len() {
        return Err(ctx.err(
            &root().key("data"),
            format!(
                "{m} residuals for {} parameters (offsets included): a fit needs at least as many data as parameters; add data or fit fewer parameters",
                params.len()
            ),
        ));
    }

    // Every gun the search can reach at a corner of one parameter must be a valid gun.
    let plan = FitPlan {
        name: spec.name.clone(),
        title: spec.title.clone(),
        base,
        base_json: base_json.clone(),
        params,
        datasets,
        sim,
        absolute_sigma: spec.absolute_sigma,
        multistart: spec.multistart as usize,
        seed: spec.seed,
        resolved: Value::Null,
    };
    let x0 = plan.initial();
    if let Err(e) = plan.gun_at(&x0) {
        return Err(ctx.err(&root().key("params"), format!("the gun at the initial values is invalid: {e}")));
    }
    for (j, p) in plan.params.iter().enumerate() {
        if !matches!(p.target, Target::Gun(_)) {
            continue;
        }
        for (b, which) in [(p.coord.lo, 0usize), (p.coord.hi, 1)] {
            let mut x = x0.clone();
            x[j] = b;
            if let Err(e) = plan.gun_at(&x) {
                return Err(ctx.err(
                    &root().key("params").key(&p.name).key("bounds").index(which),
                    format!(
                        "the gun is invalid at {} = {b} (the others at their initial values): {e}; narrow the bounds",
                        p.name
                    ),
                ));
            }
        }
    }
    let mut resolved = serde_json::to_value(spec).unwrap_or(Value::Null);
    if let Some(o) = resolved.as_object_mut() {
        o.remove("$schema");
        o.insert("gun".into(), base_json);
        o.insert("set".into(), Value::Object(Map::new()));
        o.insert("multistart".into(), json!(plan.multistart));
        o.insert(
            "simulation".into(),
            json!({"t_end": plan.sim.t_end, "rtol": plan.sim.rtol, "atol": plan.sim.atol, "method": "DOP853"}),
        );
    }
    Ok(FitPlan { resolved, ..plan })
}

fn read_dataset(
    ctx: &Ctx,
    path: &KeyPath,
    d: &DataSpec,
    name: String,
    dir: &Path,
    sim: &Simulation,
) -> Result<Dataset, FitError> {
    let quantities = || Quantity::ALL.iter().map(|(_, n, _)| *n).collect::<Vec<_>>().join(", ");
    match (&d.csv, d.value) {
        (Some(_), Some(_)) => Err(ctx.err(
            &path.clone().key("value"),
            "a dataset is a CSV time series or a scalar target, not both; remove `value` or `csv`",
        )),
        (None, None) => {
            Err(ctx.err(path, "give `csv` (with `t` and `column`) for a time series, or `value` for a scalar target"))
        }
        (None, Some(value)) => {
            let index = Reductions::COLUMNS.iter().position(|c| *c == d.quantity).ok_or_else(|| {
                ctx.err(
                    &path.clone().key("quantity"),
                    format!(
                        "`{}` is not a result column; a scalar target is one of {} (a time series, with `csv`, is one of {})",
                        d.quantity,
                        Reductions::COLUMNS.join(", "),
                        quantities()
                    ),
                )
            })?;
            for key in ["t", "column", "window", "offset"] {
                let given = match key {
                    "t" => d.t.is_some(),
                    "column" => d.column.is_some(),
                    "window" => d.window.is_some(),
                    _ => d.offset.is_some(),
                };
                if given {
                    return Err(ctx.err(
                        &path.clone().key(key),
                        format!(
                            "`{key}` belongs to a CSV time series; a scalar target has `quantity`, `value` and `sigma`"
                        ),
                    ));
                }
            }
            let sigma = d.sigma.as_f64().ok_or_else(|| {
                ctx.err(
                    &path.clone().key("sigma"),
                    format!("a scalar target's σ is a number in SI units, got {}", d.sigma),
                )
            })?;
            if !(sigma > 0.0 && sigma.is_finite()) {
                return Err(ctx.err(
                    &path.clone().key("sigma"),
                    format!("σ must be > 0, got {sigma}; give the measurement's standard deviation"),
                ));
            }
            Ok(Dataset::Scalar(Scalar { name, column: Reductions::COLUMNS[index], index, value, sigma }))
        }
        (Some(file), None) => {
            let quantity = Quantity::parse(&d.quantity).ok_or_else(|| {
                ctx.err(
                    &path.clone().key("quantity"),
                    format!(
                        "`{}` is not a quantity of a time series; use one of {} (a scalar target, with `value`, is a result column)",
                        d.quantity,
                        quantities()
                    ),
                )
            })?;
            let t_col = d.t.as_deref().ok_or_else(|| {
                ctx.err(
                    &path.clone().key("t"),
                    format!("missing: name the column of `{file}` that holds the times (s)"),
                )
            })?;
            let y_col = d.column.as_deref().ok_or_else(|| {
                ctx.err(
                    &path.clone().key("column"),
                    format!("missing: name the column of `{file}` that holds the measured {}", d.quantity),
                )
            })?;
            let full: PathBuf = dir.join(file);
            let shown = full.display().to_string();
            let table = Csv::read(&full, &shown).map_err(|m| ctx.err(&path.clone().key("csv"), m))?;
            let t = table.column(t_col).map_err(|m| ctx.err(&path.clone().key("t"), m))?;
            let y = table.column(y_col).map_err(|m| ctx.err(&path.clone().key("column"), m))?;
            if let Some(i) = (1..t.len()).find(|&i| t[i] <= t[i - 1]) {
                let what = if t[i] == t[i - 1] { "repeats" } else { "comes before" };
                return Err(ctx.err(
                    &path.clone().key("t"),
                    format!(
                        "`{shown}` line {}: time {} {what} the time {} of line {}; the times of a record must increase strictly",
                        table.line(i),
                        t[i],
                        t[i - 1],
                        table.line(i - 1)
                    ),
                ));
            }
            let sigma: Vec<f64> = match &d.sigma {
                Value::Number(n) => {
                    let s = n.as_f64().unwrap_or(f64::NAN);
                    if !(s > 0.0 && s.is_finite()) {
                        return Err(ctx.err(
                            &path.clone().key("sigma"),
                            format!("σ must be > 0, got {s}; give the measurement's standard deviation in SI units"),
                        ));
                    }
                    vec![s; t.len()]
                }
                Value::String(col) => {
                    let s = table.column(col).map_err(|m| ctx.err(&path.clone().key("sigma"), m))?;
                    if let Some(i) = s.iter().position(|&x| !(x > 0.0)) {
                        return Err(ctx.err(
                            &path.clone().key("sigma"),
                            format!("`{shown}` line {}, column `{col}`: σ = {} must be > 0", table.line(i), s[i]),
                        ));
                    }
                    s
                }
                other => {
                    return Err(ctx.err(
                        &path.clone().key("sigma"),
                        format!("σ is a number (SI units) or the name of a column, got {other}"),
                    ))
                }
            };
            let (t0, t1) = d.window.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
            if d.window.is_some() && !(t0 < t1) {
                return Err(
                    ctx.err(&path.clone().key("window"), format!("[{t0}, {t1}] is empty; give [t0, t1] with t0 < t1"))
                );
            }
            let keep: Vec<usize> = (0..t.len()).filter(|&i| t[i] >= t0 && t[i] <= t1).collect();
            if keep.is_empty() {
                let msg = if t.is_empty() {
                    format!("`{shown}` holds no rows of data")
                } else {
                    format!(
                        "the window [{t0}, {t1}] s holds none of the record's times ({} to {} s); widen it",
                        t[0],
                        t[t.len() - 1]
                    )
                };
                return Err(ctx.err(&path.clone().key(if d.window.is_some() { "window" } else { "csv" }), msg));
            }
            if let Some(&i) = keep.iter().find(|&&i| t[i] < 0.0) {
                return Err(ctx.err(
                    &path.clone().key("t"),
                    format!("`{shown}` line {}: t = {} s is before the shot (t = 0), where the model starts; give a `window` from 0 or shift the times", table.line(i), t[i]),
                ));
            }
            if let Some(&i) = keep.iter().find(|&&i| t[i] > sim.t_end) {
                return Err(ctx.err(
                    &path.clone().key("t"),
                    format!(
                        "`{shown}` line {}: t = {} s is beyond the simulated interval (t_end = {} s); raise `simulation.t_end` or give a `window`",
                        table.line(i),
                        t[i],
                        sim.t_end
                    ),
                ));
            }
            let pick = |v: &[f64]| keep.iter().map(|&i| v[i]).collect::<Vec<f64>>();
            Ok(Dataset::Series(Series {
                name,
                quantity,
                file: shown.clone(),
                t: pick(&t),
                y: pick(&y),
                sigma: pick(&sigma),
                offset: None,
            }))
        }
    }
}
