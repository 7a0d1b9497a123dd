//! Resolving a study into a plan: the base gun, the axes in expansion order,
//! the output columns, and the mapping from `case_id` to a concrete gun.
//!
//! Expansion order: grid axes in file order, then zip groups, then the
//! sample's rows (one axis), then sign axes; the last varies fastest, and
//! `case_id` is the row-major index.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde_json::{json, Map, Value};
use thiserror::Error;

use super::locate::{locate, KeyPath};
use super::spec::StudySpec;
use crate::decimal;
use crate::gun::field::{Field, FieldValue, Values};
use crate::gun::{charge, spec as gunspec, Gun, GunError, GunSpec};
use crate::solve::Simulation;

/// Most cases one study may expand to.
pub const MAX_CASES: u64 = 10_000_000_000;

/// Most axis values a plan holds in memory, all axes together (a sample's
/// rows × its parameters included): about 320 MB. The cases themselves are
/// never held; only the values their axes are built from.
pub const MAX_AXIS_VALUES: u64 = 10_000_000;

/// The axes a resolved study (`study.json`) records, as [`Plan::axis_names`]
/// gave them: what readers of the result tables group and plot by.
pub fn recorded_axes(resolved: &Value) -> Vec<String> {
    resolved["axis_names"]
        .as_array()
        .map(|a| a.iter().filter_map(|c| c.as_str().map(String::from)).collect())
        .unwrap_or_default()
}

/// Which cases' guns resolving a study checks: all (a run), one shard's
/// (each shard checks its own, so N shards do the work of one run), or none
/// (the merge of shards that all checked theirs).
#[derive(Debug, Clone, Copy)]
pub enum Cases {
    All,
    Shard(super::Shard),
    None,
    /// A run's (of the whole study, or of a shard): as `All` or `Shard`,
    /// except that a sample over a charge-driven gun, whose every case's
    /// check solves that case's charge, is checked by the run itself chunk
    /// by chunk as it builds the cases (each charge is then solved once, not
    /// twice), with the error resolving would give ([`Plan::case_error`]).
    Run(Option<super::Shard>),
}

/// What a run that checks its cases itself ([`Cases::Run`]) needs for the
/// errors resolving would give: the study's file and text, where they are
/// located.
#[derive(Debug, Clone)]
pub struct RunCheck {
    file: String,
    text: String,
}

/// A bad study: names the file, the key path (with line and column when it
/// can be found) and the fix.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("study `{file}`: {}{msg}", location(.path, .at))]
pub struct StudyError {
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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisKind {
    Grid,
    Zip,
    /// The rows of the `sample` design; one field per sampled parameter.
    Sample,
    Sign,
}

impl AxisKind {
    pub fn name(self) -> &'static str {
        match self {
            AxisKind::Grid => "grid",
            AxisKind::Zip => "zip",
            AxisKind::Sample => "sample",
            AxisKind::Sign => "sign",
        }
    }
}

/// One axis of the expansion. `values[i][f]` is the value of field `f` at
/// position `i`; a sign axis has one field and the values +1, −1.
#[derive(Debug, Clone)]
pub struct Axis {
    pub kind: AxisKind,
    pub fields: Vec<Field>,
    pub values: Values,
}

impl Axis {
    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// An output column describing a case: a swept, sampled or signed field
/// holding the value actually used, a sign axis (`<field>_sign`, ±1 as i8),
/// or the sample's `sample_row` (u32) and `sample_role`.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnDef {
    pub name: String,
    pub numeric: bool,
    /// Written as u32 (`sample_row`).
    pub index: bool,
    source: ColumnSource,
}

impl ColumnDef {
    /// A sign axis's column (`e_sign`): written as i8.
    pub fn is_sign(&self) -> bool {
        matches!(self.source, ColumnSource::Sign(_))
    }
}

#[derive(Debug, Clone, PartialEq)]
enum ColumnSource {
    /// A field on a grid, zip or sign axis: an axis of the study.
    Field(Field),
    /// A sampled field: a column, not an axis to group by.
    Sampled(Field),
    Sign(usize),
    SampleRow,
    SampleRole,
}

/// A case's column values: inline for up to four columns (the usual k × ζ
/// × e × d study), so making a case allocates nothing for them, and the
/// writer thread frees nothing a worker allocated.
pub type CaseValues = smallvec::SmallVec<[FieldValue; 4]>;

/// One concrete case.
#[derive(Debug, Clone)]
pub struct Case {
    pub id: u64,
    /// Values of the plan's columns, in column order.
    pub values: CaseValues,
    /// The validated gun, or why this case's gun is invalid.
    pub gun: Result<Gun, GunError>,
}

/// The accuracy check of a study: the cases re-solved alone at 100×
/// tighter tolerances and the deviation that passes.
#[derive(Debug, Clone, PartialEq)]
pub struct Accuracy {
    /// The sampled case ids, ascending, drawn from the whole study.
    pub ids: Vec<u64>,
    pub bound: f64,
    /// The reference solve's settings.
    pub reference: Simulation,
}

/// Default bound of the accuracy check.
pub const ACCURACY_BOUND: f64 = 1e-6;

/// Cases whose charges are solved together ([`Plan::cases`]): enough for
/// the lanes to refill, few enough that a chunk has a task per worker.
pub const CHARGE_TASK: usize = 256;

/// The sampled cases of a study of `n` cases: max(16, 0.1 %), at most
/// 1000 and at most all of them, drawn without replacement from 0..n by a
/// ChaCha8 stream of seed 0, ascending. A function of `n` alone, so every
/// shard of a study samples the same cases.
pub fn accuracy_sample(n: u64) -> Vec<u64> {
    use rand::SeedableRng;
    let k = (n.div_ceil(1000)).clamp(16, 1000).min(n);
    if n <= u32::MAX as u64 {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(0);
        let mut ids: Vec<u64> =
            rand::seq::index::sample(&mut rng, n as usize, k as usize).into_iter().map(|i| i as u64).collect();
        ids.sort_unstable();
        ids
    } else {
        // Beyond u32 the crate's sampler changes algorithm; an even stride is
        // as good a sample of a grid's row-major ids.
        (0..k).map(|i| i * (n / k)).collect()
    }
}

/// A validated study, ready to run.
#[derive(Debug, Clone)]
pub struct Plan {
    pub name: String,
    pub title: Option<String>,
    pub base: GunSpec,
    pub axes: Vec<Axis>,
    pub columns: Vec<ColumnDef>,
    pub sim: Simulation,
    /// Sampling interval of `series.parquet`, if asked for.
    pub series_dt: Option<f64>,
    /// The accuracy check (`None`: turned off).
    pub accuracy: Option<Accuracy>,
    pub n_cases: u64,
    /// Expectations checked after the run.
    pub claims: Vec<super::claims::Claim>,
    /// The sample block, resolved, and the index of its axis.
    pub sample: Option<(super::sample::Sample, usize)>,
    /// The study as resolved (what `study.json` and the Parquet metadata hold).
    pub resolved: Value,
    /// The study file made self-contained (its base gun inlined, `set`
    /// folded into it): resolves to the same plan anywhere, for shards.
    pub portable: Value,
    /// Set when the run checks its cases' guns itself ([`Cases::Run`]).
    pub run_check: Option<RunCheck>,
}

pub(super) struct Ctx<'a> {
    file: String,
    text: &'a str,
}

impl Ctx<'_> {
    pub(super) fn err(&self, path: &KeyPath, msg: impl Into<String>) -> StudyError {
        StudyError {
            file: self.file.clone(),
            path: path.to_string(),
            at: if path.0.is_empty() { None } else { locate(self.text, path) },
            msg: msg.into(),
        }
    }
}

pub(crate) fn root() -> KeyPath {
    KeyPath::default()
}

/// Parses an axis: a list of numbers or names, or `{"linspace"|"logspace": [start, stop, n]}`.
fn axis_values(ctx: &Ctx, path: &KeyPath, v: &Value) -> Result<Vec<FieldValue>, StudyError> {
    const FORMS: &str =
        "an axis is a list of values, {\"linspace\": [start, stop, n]} or {\"logspace\": [start, stop, n]}";
    match v {
        Value::Array(items) => {
            if items.is_empty() {
                return Err(ctx.err(path, "empty axis; give at least one value"));
            }
            items
                .iter()
                .enumerate()
                .map(|(i, item)| match item {
                    Value::Number(n) => Ok(FieldValue::Num(n.as_f64().unwrap_or(f64::NAN))),
                    Value::String(s) => Ok(FieldValue::Str(s.clone())),
                    other => Err(ctx.err(&path.clone().index(i), format!("expected a number or a name, got {other}"))),
                })
                .collect()
        }
        Value::Object(o) if o.len() == 1 && (o.contains_key("linspace") || o.contains_key("logspace")) => {
            let (kind, spec) = o.iter().next().expect("one entry");
            let p = path.clone().key(kind);
            let arr = spec
                .as_array()
                .filter(|a| a.len() == 3)
                .ok_or_else(|| ctx.err(&p, format!("expected [start, stop, n], got {spec}")))?;
            let start = arr[0].as_f64().ok_or_else(|| ctx.err(&p.clone().index(0), "start must be a number"))?;
            let stop = arr[1].as_f64().ok_or_else(|| ctx.err(&p.clone().index(1), "stop must be a number"))?;
            let n = arr[2]
                .as_u64()
                .ok_or_else(|| ctx.err(&p.clone().index(2), format!("n must be a whole number ≥ 1, got {}", arr[2])))?;
            if n == 0 {
                return Err(ctx.err(&p.clone().index(2), format!("{kind} needs n ≥ 1, got 0")));
            }
            if n > MAX_AXIS_VALUES {
                return Err(ctx.err(
                    &p.clone().index(2),
                    format!("n = {n} is more values than one axis may have ({MAX_AXIS_VALUES:e}); split the study"),
                ));
            }
            let log = kind == "logspace";
            if log && !(start > 0.0 && stop > 0.0) {
                return Err(ctx.err(&p, format!("logspace needs start and stop > 0 (they are the end values, not exponents), got {start}, {stop}")));
            }
            // The decimals meant (0.028, not 0.028000000000000004), both ends exact.
            let values = if log { decimal::logspace(start, stop, n) } else { decimal::linspace(start, stop, n) };
            Ok(values.into_iter().map(FieldValue::Num).collect())
        }
        other => Err(ctx.err(path, format!("{FORMS}; got {other}"))),
    }
}

fn resolve_field(ctx: &Ctx, path: &KeyPath, name: &str) -> Result<Field, StudyError> {
    Field::resolve(name).ok_or_else(|| ctx.err(path, gunspec::unknown_field(name, true)))
}

fn checked_values(ctx: &Ctx, path: &KeyPath, field: &Field, v: &Value) -> Result<Vec<FieldValue>, StudyError> {
    let values = axis_values(ctx, path, v)?;
    for (i, x) in values.iter().enumerate() {
        field.check(x).map_err(|m| ctx.err(&path.clone().index(i), m))?;
    }
    Ok(values)
}

fn load_base_gun(ctx: &Ctx, spec: &StudySpec, dir: &Path) -> Result<Value, StudyError> {
    base_gun(&spec.gun, &spec.set, dir).map_err(|(path, msg)| ctx.err(&path, msg))
}

/// The base gun of a study or a fit file, as JSON: the `paper` preset, then
/// `gun` (a preset name, a gun file path relative to `dir`, or an inline
/// object of fields), then every `set` in order; measured tables given as
/// CSV are read relative to the file that names them. An error gives the
/// key path (`gun`, `set.<key>`) and the message.
pub fn base_gun(gun_ref: &Value, set: &Map<String, Value>, dir: &Path) -> Result<Value, (KeyPath, String)> {
    let gun_path = root().key("gun");
    let at_gun = |msg: String| (gun_path.clone(), msg);
    let mut gun = gunspec::paper();
    match gun_ref {
        Value::String(name) => {
            if let Some(preset) = gunspec::preset(name) {
                gun = preset;
            } else {
                let file: PathBuf = dir.join(name);
                let text = std::fs::read_to_string(&file).map_err(|e| {
                    at_gun(format!(
                        "`{name}` is neither a preset ({}) nor a readable gun file ({}: {e})",
                        gunspec::PRESETS.join(", "),
                        file.display()
                    ))
                })?;
                let mut over: Value = serde_json::from_str(&text)
                    .map_err(|e| at_gun(format!("gun file {}: not valid JSON: {e}", file.display())))?;
                gunspec::read_tables(&mut over, file.parent().unwrap_or(dir))
                    .map_err(|e| at_gun(format!("gun file {}: {e}", file.display())))?;
                gunspec::apply_overrides(&mut gun, &over, name).map_err(|e| at_gun(e.to_string()))?;
            }
        }
        Value::Object(_) => {
            let mut over = gun_ref.clone();
            gunspec::read_tables(&mut over, dir).map_err(|e| at_gun(e.to_string()))?;
            gunspec::apply_overrides(&mut gun, &over, "gun").map_err(|e| at_gun(e.to_string()))?;
        }
        other => {
            return Err(at_gun(format!(
                "expected a preset name, a gun file path or an object of gun fields, got {other}"
            )))
        }
    }
    for (key, value) in set {
        let at = root().key("set").key(key);
        let mut value = value.clone();
        if key == "pressure" || key == "recoil" {
            let mut wrapped = json!({ key.as_str(): value });
            gunspec::read_tables(&mut wrapped, dir).map_err(|e| (at.clone(), e.to_string()))?;
            value = wrapped[key.as_str()].take();
        }
        gunspec::set_field(&mut gun, key, value).map_err(|e| (at.clone(), e.to_string()))?;
    }
    Ok(gun)
}

/// The study with its base gun inlined (preset, gun file and `set` already
/// applied), so it resolves the same from any directory.
fn portable(spec: &StudySpec, base_json: &Value) -> Value {
    let mut v = serde_json::to_value(spec).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
        o.insert("gun".into(), base_json.clone());
        o.insert("set".into(), Value::Object(Map::new()));
    }
    v
}

impl Plan {
    /// Reads and resolves a study file.
    pub fn from_file(path: &Path) -> Result<Plan, StudyError> {
        Plan::from_file_checking(path, Cases::All)
    }

    /// Reads and resolves a study file, checking the gun of the cases `which`.
    pub fn from_file_checking(path: &Path, which: Cases) -> Result<Plan, StudyError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| StudyError {
            file: file.clone(),
            path: String::new(),
            at: None,
            msg: format!("cannot read it: {e}"),
        })?;
        Plan::parse(&text, &file, path.parent().unwrap_or(Path::new(".")), which)
    }

    /// Resolves a study given as text; `dir` is where relative gun paths start.
    pub fn from_text(text: &str, file: &str, dir: &Path) -> Result<Plan, StudyError> {
        Plan::parse(text, file, dir, Cases::All)
    }

    /// Resolves a study whose every case a run has validated before (the
    /// study of finished shards, same hash): the per-case check is skipped.
    pub fn from_validated_text(text: &str, file: &str, dir: &Path) -> Result<Plan, StudyError> {
        Plan::parse(text, file, dir, Cases::None)
    }

    fn parse(text: &str, file: &str, dir: &Path, check_cases: Cases) -> Result<Plan, StudyError> {
        // A results folder's study.json, the record of a run, is read as
        // the study it records (and resolves to the same record, so a run
        // of it writes the same tables).
        let recorded = serde_json::from_str::<Value>(text).ok().as_ref().and_then(record_to_study);
        let (converted, label);
        let (text, file) = match recorded {
            Some(study) => {
                converted = serde_json::to_string_pretty(&study).unwrap_or_default();
                label = format!("{file} (read as the study this results record records)");
                (converted.as_str(), label.as_str())
            }
            None => (text, file),
        };
        let ctx = Ctx { file: file.to_string(), text };
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: StudySpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let at = (inner.line() > 0).then(|| (inner.line(), inner.column()));
            let msg = inner.to_string();
            // serde_json appends the position itself; keep the message short.
            let msg = crate::error::json_message(&path, msg.split(" at line ").next().unwrap_or(&msg));
            StudyError { file: file.to_string(), path: if path == "." { String::new() } else { path }, at, msg }
        })?;
        Plan::from_spec(&ctx, &spec, dir, check_cases)
    }

    fn from_spec(ctx: &Ctx, spec: &StudySpec, dir: &Path, check_cases: Cases) -> Result<Plan, StudyError> {
        let name_ok = !spec.name.is_empty()
            && !spec.name.starts_with('.')
            && spec.name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
        if !name_ok {
            return Err(ctx.err(
                &root().key("name"),
                format!("`{}` cannot name a results folder; use letters, digits, `_`, `-`, `.` (not first)", spec.name),
            ));
        }
        let base_json = load_base_gun(ctx, spec, dir)?;
        let base: GunSpec = gunspec::parse(&base_json).map_err(|e| ctx.err(&root().key("set"), e.to_string()))?;

        // Axes in expansion order: grid, zip groups, signs.
        let mut axes = Vec::new();
        let mut swept: Vec<(Field, KeyPath)> = Vec::new();
        for (key, v) in &spec.grid {
            let path = root().key("grid").key(key);
            let field = resolve_field(ctx, &path, key)?;
            let values = checked_values(ctx, &path, &field, v)?;
            swept.push((field.clone(), path));
            axes.push(Axis { kind: AxisKind::Grid, fields: vec![field], values: Values::single(values) });
        }
        for (gi, group) in spec.zip.iter().enumerate() {
            let gpath = root().key("zip").index(gi);
            if group.is_empty() {
                return Err(ctx.err(&gpath, "empty zip group; give lists that advance together, e.g. {\"k\": [1.6e7, 2e7], \"zeta\": [0.05, 0.2]}"));
            }
            let mut fields = Vec::new();
            let mut lists: Vec<Vec<FieldValue>> = Vec::new();
            let mut first: Option<(String, usize)> = None;
            for (key, v) in group {
                let path = gpath.clone().key(key);
                let field = resolve_field(ctx, &path, key)?;
                let values = checked_values(ctx, &path, &field, v)?;
                match &first {
                    None => first = Some((key.clone(), values.len())),
                    Some((k0, n0)) if *n0 != values.len() => {
                        return Err(ctx.err(
                            &path,
                            format!(
                                "has {} values but `{}` has {n0}; zip lists advance together and must be equally long",
                                values.len(),
                                gpath.clone().key(k0)
                            ),
                        ))
                    }
                    _ => {}
                }
                swept.push((field.clone(), path));
                fields.push(field);
                lists.push(values);
            }
            let values = Values::from_columns(lists[0].len(), lists);
            axes.push(Axis { kind: AxisKind::Zip, fields, values });
        }
        let mut sample = None;
        if let Some(block) = &spec.sample {
            let mut resolved = super::sample::resolve(ctx, block, |path, key| resolve_field(ctx, path, key))?;
            let fields: Vec<Field> = resolved.params.iter().map(|p| p.field.clone()).collect();
            for f in &fields {
                swept.push((f.clone(), root().key("sample").key("params").key(&f.path)));
            }
            let values = std::mem::take(&mut resolved.values);
            sample = Some((resolved, axes.len()));
            axes.push(Axis { kind: AxisKind::Sample, fields, values });
        }
        let mut signed: Vec<Field> = Vec::new();
        for (i, key) in spec.signs.iter().enumerate() {
            let path = root().key("signs").index(i);
            let field = resolve_field(ctx, &path, key)?;
            if !field.is_numeric() {
                return Err(ctx.err(&path, format!("`{key}` is not a number and cannot take a sign")));
            }
            if signed.contains(&field) {
                return Err(ctx.err(&path, format!("`{key}` is listed twice")));
            }
            signed.push(field.clone());
            axes.push(Axis {
                kind: AxisKind::Sign,
                fields: vec![field],
                values: Values::single(vec![FieldValue::Num(1.0), FieldValue::Num(-1.0)]),
            });
        }

        // Conflicts between set, axes and the option fields.
        for (i, (f, path)) in swept.iter().enumerate() {
            if let Some((_, earlier)) = swept[..i].iter().find(|(g, _)| g == f) {
                return Err(ctx.err(
                    path,
                    format!(
                        "`{}` is already swept or sampled at `{earlier}`; a field may be on one axis (grid, zip or sample) only",
                        f.path
                    ),
                ));
            }
            if spec.set.contains_key(&f.path) {
                return Err(ctx.err(
                    path,
                    format!("`{}` is both in `set` and on an axis (grid, zip or sample); remove one", f.path),
                ));
            }
            if f.is_recoil_parameter() && !matches!(base.recoil, gunspec::RecoilSpec::Hydraulic { .. }) {
                return Err(ctx.err(
                    path,
                    format!(
                        "`{}` is a hydraulic recoil parameter, but the gun's recoil model is {}",
                        f.path,
                        base.recoil.model_name()
                    ),
                ));
            }
        }
        let sweeps = |name: &str| swept.iter().find(|(f, _)| f.path == name).map(|(_, p)| p.clone());
        if let (Some(pz), Some(pc)) = (sweeps("zeta"), sweeps("c")) {
            return Err(ctx.err(
                &pc,
                format!(
                    "`zeta` (at `{pz}`) and `c` are both swept or sampled; vary one: zeta derives c per case from k and J_k0"
                ),
            ));
        }
        for (axis, other) in [("zeta", "c"), ("c", "zeta")] {
            if let (Some(p), true) = (sweeps(axis), spec.set.contains_key(other)) {
                return Err(ctx.err(
                    &p,
                    format!("`{axis}` is varied here while `set` gives `{other}`; give the damping one way"),
                ));
            }
        }
        if let Some(pm) = sweeps("recoil.model") {
            if let Some((f, _)) = swept.iter().find(|(f, _)| f.is_recoil_parameter()) {
                return Err(ctx.err(&pm, format!("`recoil.model` and `{}` cannot both be swept", f.path)));
            }
        }

        let held: u64 = axes.iter().map(|a| a.len() as u64 * a.fields.len() as u64).sum();
        if held > MAX_AXIS_VALUES {
            return Err(ctx.err(&root(), format!("the axes hold {held} values together, more than the {MAX_AXIS_VALUES:e} a study may hold; split the study")));
        }
        let mut n_cases: u64 = 1;
        for a in &axes {
            n_cases = n_cases.checked_mul(a.len() as u64).filter(|n| *n <= MAX_CASES).ok_or_else(|| {
                ctx.err(&root(), format!("the axes expand to more than {MAX_CASES} cases; split the study"))
            })?;
        }

        let d = Simulation::default();
        let sim = Simulation {
            t_end: spec.simulation.t_end.unwrap_or(d.t_end),
            rtol: spec.simulation.rtol.unwrap_or(d.rtol),
            atol: spec.simulation.atol.unwrap_or(d.atol),
            ..d
        };
        sim.validate(0.0).map_err(|e| ctx.err(&root().key("simulation").key(e.name), e.msg))?;
        let accuracy = match spec.simulation.accuracy {
            Some(super::spec::AccuracySpec::On(false)) => None,
            other => {
                let bound = match other {
                    Some(super::spec::AccuracySpec::Settings { bound }) => bound,
                    _ => ACCURACY_BOUND,
                };
                if !(bound > 0.0 && bound.is_finite()) {
                    return Err(ctx.err(
                        &root().key("simulation").key("accuracy").key("bound"),
                        format!("the bound must be a number > 0 (a relative deviation, e.g. 1e-6), got {bound}"),
                    ));
                }
                // 100× tighter, within what double precision resolves.
                let reference = Simulation {
                    rtol: (sim.rtol / 100.0).max(1e-15),
                    atol: sim.atol / 100.0,
                    max_steps: sim.max_steps.saturating_mul(10),
                    ..sim
                };
                Some(Accuracy { ids: accuracy_sample(n_cases), bound, reference })
            }
        };
        let series_dt = spec.series.as_ref().map(|s| s.dt);
        if let Some(dt) = series_dt {
            if !(dt > 0.0 && dt.is_finite() && dt <= sim.t_end) {
                return Err(ctx.err(
                    &root().key("series").key("dt"),
                    format!("must be > 0 s and ≤ t_end = {} s, got {dt}", sim.t_end),
                ));
            }
            crate::series::check_samples(
                sim.t_end,
                dt,
                n_cases,
                crate::series::PARQUET_BYTES_PER_ROW,
                "series.parquet",
            )
            .map_err(|m| ctx.err(&root().key("series").key("dt"), m))?;
        }

        // Output columns: every swept, sampled or signed field once, then
        // sign axes, then the sample's row and role.
        let mut columns: Vec<ColumnDef> = Vec::new();
        for a in &axes {
            for f in &a.fields {
                if !columns.iter().any(|c| c.name == f.path) {
                    let source = if a.kind == AxisKind::Sample {
                        ColumnSource::Sampled(f.clone())
                    } else {
                        ColumnSource::Field(f.clone())
                    };
                    columns.push(ColumnDef { name: f.path.clone(), numeric: f.is_numeric(), index: false, source });
                }
            }
        }
        for (i, f) in signed.iter().enumerate() {
            columns.push(ColumnDef {
                name: format!("{}_sign", f.path),
                numeric: true,
                index: false,
                source: ColumnSource::Sign(i),
            });
        }
        if let Some((s, _)) = &sample {
            columns.push(ColumnDef {
                name: "sample_row".into(),
                numeric: true,
                index: true,
                source: ColumnSource::SampleRow,
            });
            if s.has_roles() {
                columns.push(ColumnDef {
                    name: "sample_role".into(),
                    numeric: false,
                    index: false,
                    source: ColumnSource::SampleRole,
                });
            }
        }

        let mut plan = Plan {
            name: spec.name.clone(),
            title: spec.title.clone(),
            base,
            axes,
            columns,
            sim,
            series_dt,
            accuracy,
            n_cases,
            claims: Vec::new(),
            sample,
            resolved: Value::Null,
            portable: Value::Null,
            run_check: None,
        };
        let signs: Vec<String> = plan
            .axes
            .iter()
            .filter(|a| a.kind == AxisKind::Sign)
            .flat_map(|a| a.fields.iter().map(|f| format!("{}_sign", f.path)))
            .collect();
        plan.claims = super::claims::resolve(&spec.expect, &plan.axis_names(), &signs, plan.sample.is_some())
            .map_err(|(p, m)| ctx.err(&p, m))?;
        plan.portable = portable(spec, &base_json);
        plan.resolved = plan.resolve_json(spec, base_json);
        let range = match check_cases {
            Cases::All | Cases::Run(None) => Some(0..plan.n_cases),
            Cases::Shard(s) | Cases::Run(Some(s)) => Some(s.range(plan.n_cases)),
            Cases::None => None,
        };
        match range {
            Some(_) if matches!(check_cases, Cases::Run(_)) && plan.charge_per_case() => {
                plan.run_check = Some(RunCheck { file: ctx.file.clone(), text: ctx.text.to_string() });
            }
            Some(r) => plan.validate_cases(ctx, r)?,
            None => {}
        }
        Ok(plan)
    }

    /// SHA-256 of the resolved study: two runs with the same hash solve the
    /// same cases the same way (the engine version is part of it).
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let text = serde_json::to_string(&self.resolved).unwrap_or_default();
        Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
    }

    fn resolve_json(&self, spec: &StudySpec, base_json: Value) -> Value {
        let axes: Vec<Value> = self
            .axes
            .iter()
            .map(|a| {
                if a.kind == AxisKind::Sample {
                    // The rows are in cases.parquet and follow from the seed;
                    // every table's metadata carries this, so not the values.
                    return json!({"kind": a.kind.name(), "fields": a.fields.iter().map(|f| f.path.clone()).collect::<Vec<_>>(), "rows": a.len()});
                }
                let mut values = Map::new();
                for (f, field) in a.fields.iter().enumerate() {
                    values.insert(field.path.clone(), serde_json::to_value(a.values.column(f).collect::<Vec<_>>()).unwrap_or(Value::Null));
                }
                json!({"kind": a.kind.name(), "fields": a.fields.iter().map(|f| f.path.clone()).collect::<Vec<_>>(), "values": values})
            })
            .collect();
        json!({
            "name": self.name,
            "title": self.title,
            "description": spec.description,
            "engine": {"name": "backlash", "version": env!("CARGO_PKG_VERSION")},
            "gun": base_json,
            "axes": axes,
            "columns": self.columns.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
            "axis_names": self.axis_names(),
            "n_cases": self.n_cases,
            "simulation": {
                "t_end": self.sim.t_end, "rtol": self.sim.rtol, "atol": self.sim.atol, "method": "DOP853",
                "accuracy": match &self.accuracy {
                    Some(a) => json!({"bound": a.bound, "cases": a.ids.len()}),
                    None => json!(false),
                },
            },
            "series": self.series_dt.map(|dt| json!({"dt": dt})),
            "sample": self.sample.as_ref().map(|(s, _)| s.resolved()),
            "variants": self.variants(),
            "expect": spec.expect,
        })
    }

    /// The model variants present: every value of `bore_moment`,
    /// `projectile_inertia` and `recoil.model` some case uses.
    pub fn variants(&self) -> Value {
        let mut out = Map::new();
        for name in ["bore_moment", "projectile_inertia", "recoil.model"] {
            let field = Field::resolve(name).expect("option fields resolve");
            let mut used: Vec<String> = Vec::new();
            let swept = self
                .axes
                .iter()
                .flat_map(|a| a.fields.iter().enumerate().map(move |(i, f)| (a, i, f)))
                .find(|(_, _, f)| **f == field);
            match swept {
                Some((a, i, _)) => {
                    for v in a.values.column(i) {
                        if let FieldValue::Str(s) = v {
                            if !used.contains(&s) {
                                used.push(s);
                            }
                        }
                    }
                }
                None => {
                    if let Some(FieldValue::Str(s)) = field.get(&self.base) {
                        used.push(s);
                    }
                }
            }
            out.insert(name.to_string(), json!(used));
        }
        Value::Object(out)
    }

    /// The case at axis positions `idx` (the inverse of [`Plan::indices`]).
    pub fn id_of(&self, idx: &[usize]) -> u64 {
        self.axes.iter().zip(idx).fold(0u64, |id, (a, &i)| id * a.len() as u64 + i as u64)
    }

    /// Position along each axis of case `id` (row-major, last axis fastest).
    pub fn indices(&self, id: u64) -> Vec<usize> {
        let mut idx = vec![0; self.axes.len()];
        self.indices_into(id, &mut idx);
        idx
    }

    /// [`Plan::indices`] into `idx` (one slot an axis).
    fn indices_into(&self, id: u64, idx: &mut [usize]) {
        let mut rest = id;
        for (k, a) in self.axes.iter().enumerate().rev() {
            let n = a.len() as u64;
            idx[k] = (rest % n) as usize;
            rest /= n;
        }
    }

    /// This plan with some fields of the base gun set to other values, and
    /// some fields of some axes given other values (one a position): the
    /// same cases around another design, for evaluations in memory. Its
    /// `resolved` and `portable` forms still describe the original study.
    /// An error names a field that cannot take its value.
    pub fn with_values(
        &self,
        base: &[(&Field, FieldValue)],
        axes: &[(usize, usize, Vec<FieldValue>)],
    ) -> Result<Plan, String> {
        let mut p = self.clone();
        for (f, v) in base {
            f.set(&mut p.base, v)?;
        }
        for (a, f, values) in axes {
            let axis = p.axes.get_mut(*a).ok_or_else(|| format!("no axis {a}"))?;
            if values.len() != axis.values.len() {
                return Err(format!("axis {a} has {} positions, not {}", axis.values.len(), values.len()));
            }
            axis.values.set_column(*f, values.clone()).map_err(|e| format!("axis {a}: {e}"))?;
        }
        Ok(p)
    }

    /// The concrete case `id`.
    pub fn case(&self, id: u64) -> Case {
        self.at_indices(id, |idx| {
            let (g, set_error) = self.spec_at(idx);
            self.case_of(id, idx, g, set_error)
        })
    }

    /// `f` of case `id`'s axis positions.
    fn at_indices<R>(&self, id: u64, f: impl FnOnce(&[usize]) -> R) -> R {
        // The positions on the stack for the usual number of axes: this
        // runs for every case of a study.
        let mut stack = [0usize; 16];
        let mut heap = Vec::new();
        let idx: &mut [usize] = match stack.get_mut(..self.axes.len()) {
            Some(s) => s,
            None => {
                heap.resize(self.axes.len(), 0);
                &mut heap
            }
        };
        self.indices_into(id, idx);
        f(idx)
    }

    /// Case `id` at axis positions `idx`, of the gun spec `g` (and the
    /// first error setting it).
    fn case_of(&self, id: u64, idx: &[usize], g: GunSpec, set_error: Option<GunError>) -> Case {
        // A field's value read from the spec inline; the other sources in
        // a call of their own (as one closure, the loop called it per value).
        let mut values = CaseValues::new();
        for c in &self.columns {
            values.push(match &c.source {
                ColumnSource::Field(f) | ColumnSource::Sampled(f) => f.get(&g).unwrap_or(FieldValue::Num(f64::NAN)),
                other => self.value_of(other, idx),
            });
        }
        Case { id, values, gun: self.validated(&g, set_error) }
    }

    /// The cases `ids`, in order, built in parallel. When they may each
    /// have a charge of their own ([`Plan::charges_vary`]), the charges of
    /// every [`CHARGE_TASK`] cases are solved side by side first
    /// ([`charge::with_solved`]), where the cases built one by one would
    /// solve them one at a time: the same cases, bit for bit.
    pub fn cases(&self, ids: std::ops::Range<u64>) -> Vec<Case> {
        if !self.charges_vary() {
            return ids.into_par_iter().map(|id| self.case(id)).collect();
        }
        let starts: Vec<u64> = ids.clone().step_by(CHARGE_TASK).collect();
        let tasks: Vec<Vec<Case>> = starts
            .into_par_iter()
            .map(|a| {
                let task = a..(a + CHARGE_TASK as u64).min(ids.end);
                let specs: Vec<_> = task.map(|id| (id, self.at_indices(id, |idx| self.spec_at(idx)))).collect();
                let charges =
                    specs.iter().filter(|(_, (_, e))| e.is_none()).filter_map(|(_, (g, _))| Gun::charge_of(g));
                charge::with_solved(charges.collect(), || {
                    specs
                        .into_iter()
                        .map(|(id, (g, e))| self.at_indices(id, |idx| self.case_of(id, idx, g, e)))
                        .collect()
                })
            })
            .collect();
        tasks.into_iter().flatten().collect()
    }

    /// Whether the cases' guns may differ in their charge: the study's gun
    /// has one, and an axis sets a field the trajectory reads (the charge's
    /// own, or the projectile mass m, the bore area A, φ1).
    pub fn charges_vary(&self) -> bool {
        matches!(self.base.pressure, gunspec::PressureSpec::InteriorBallistics(_))
            && self
                .axes
                .iter()
                .flat_map(|a| &a.fields)
                .any(|f| matches!(f.path.as_str(), "m" | "A" | "phi1") || f.path.starts_with("pressure."))
    }

    /// A column's value at axis positions `idx` for the sources other than
    /// a field: a sample's row and role, an axis's sign.
    #[cold]
    #[inline(never)]
    fn value_of(&self, source: &ColumnSource, idx: &[usize]) -> FieldValue {
        match source {
            ColumnSource::Field(_) | ColumnSource::Sampled(_) => unreachable!("a field's value is read from the spec"),
            ColumnSource::SampleRow => {
                let (s, k) = self.sample.as_ref().expect("a sample column has a sample");
                FieldValue::Num(s.base[idx[*k]] as f64)
            }
            ColumnSource::SampleRole => {
                let (s, k) = self.sample.as_ref().expect("a sample column has a sample");
                FieldValue::Str(s.role(idx[*k]))
            }
            ColumnSource::Sign(s) => {
                let axis =
                    self.axes.iter().zip(idx).filter(|(a, _)| a.kind == AxisKind::Sign).nth(*s).expect("sign axis");
                axis.0.values.get(*axis.1, 0)
            }
        }
    }

    /// Only the validated gun of case `id` (what checking a whole plan needs).
    pub fn gun(&self, id: u64) -> Result<Gun, GunError> {
        let (g, set_error) = self.spec_at(&self.indices(id));
        self.validated(&g, set_error)
    }

    /// The validated gun at axis positions `idx`, with the single-field axis
    /// `axis` set to `value` instead of one of its values (a point between
    /// scan points, for boundary searches). Later axes (a sign of the same
    /// field, say) apply on top, as for a planned case.
    pub fn gun_between(&self, idx: &[usize], axis: usize, value: f64) -> Result<Gun, GunError> {
        let (g, set_error) = self.spec_with(idx, Some((axis, FieldValue::Num(value))));
        self.validated(&g, set_error)
    }

    /// The gun spec at axis positions `idx`, and the first error setting it.
    fn spec_at(&self, idx: &[usize]) -> (GunSpec, Option<GunError>) {
        self.spec_with(idx, None)
    }

    fn spec_with(&self, idx: &[usize], over: Option<(usize, FieldValue)>) -> (GunSpec, Option<GunError>) {
        let mut g = self.base.clone();
        let mut set_error = None;
        for (k, (a, &i)) in self.axes.iter().zip(idx).enumerate() {
            for (f, field) in a.fields.iter().enumerate() {
                let r = match a.kind {
                    _ if over.as_ref().is_some_and(|(ax, _)| *ax == k) => {
                        field.set(&mut g, &over.as_ref().expect("checked").1)
                    }
                    AxisKind::Sign => {
                        let sign = match a.values.get(i, 0) {
                            FieldValue::Num(s) => s,
                            FieldValue::Str(_) => 1.0,
                        };
                        match field.get(&g) {
                            Some(FieldValue::Num(x)) => field.set(&mut g, &FieldValue::Num(sign * x)),
                            _ => Err(format!("`{}` has no numeric value to sign", field.path)),
                        }
                    }
                    _ => field.set(&mut g, &a.values.get(i, f)),
                };
                if let Err(m) = r {
                    set_error.get_or_insert(GunError::Field { path: field.path.clone(), msg: m });
                }
            }
        }
        (g, set_error)
    }

    fn validated(&self, g: &GunSpec, set_error: Option<GunError>) -> Result<Gun, GunError> {
        match set_error {
            Some(e) => Err(e),
            None => Gun::from_spec(g).and_then(|gun| {
                self.sim
                    .validate(gun.t_g)
                    .map_err(|e| GunError::Field { path: format!("simulation.{}", e.name), msg: e.msg })?;
                Ok(gun)
            }),
        }
    }

    /// The axes claims and plots group by: the swept and signed fields (not
    /// the `_sign` columns, nor sampled fields), in column order.
    pub fn axis_names(&self) -> Vec<String> {
        self.columns.iter().filter(|c| matches!(c.source, ColumnSource::Field(_))).map(|c| c.name.clone()).collect()
    }

    /// The columns claims group by: the axes, and with a sample its
    /// `sample_row` (a relation along an axis holds it fixed).
    pub fn claim_axes(&self) -> Vec<String> {
        let mut a = self.axis_names();
        if self.sample.is_some() {
            a.push("sample_row".into());
        }
        a
    }

    /// `name = value` pairs of a case's columns, for messages.
    pub fn describe(&self, case: &Case) -> String {
        self.columns.iter().zip(&case.values).map(|(c, v)| format!("{} = {v}", c.name)).collect::<Vec<_>>().join(", ")
    }

    /// Whether a case is valid exactly when each of its axis values is
    /// (with every other axis at position 0). Each check a case's gun must
    /// pass ([`Gun::from_spec`], the simulation's test of t_g) reads one
    /// field, except for three sets of fields read together: the pressure
    /// polynomial and t_g (p(t_g) > 0), the recoil model and its
    /// parameters, ζ and c (giving one clears the other). So when each of
    /// those sets lies within one axis, and no axis signs a value (a sign
    /// axis multiplies what another axis set), validity is the conjunction
    /// over the axes.
    fn separable(&self) -> bool {
        let coupled = |path: &str| match path {
            "t_g" => Some(0),
            p if p.starts_with("pressure.") => Some(0),
            p if p.starts_with("recoil.") => Some(1),
            "zeta" | "c" => Some(2),
            _ => None,
        };
        let mut owner: [Option<usize>; 3] = [None; 3];
        for (k, a) in self.axes.iter().enumerate() {
            if a.kind == AxisKind::Sign {
                return false;
            }
            for c in a.fields.iter().filter_map(|f| coupled(&f.path)) {
                match owner[c] {
                    Some(o) if o != k => return false,
                    _ => owner[c] = Some(k),
                }
            }
        }
        true
    }

    /// The first case of `range` whose gun is invalid. For a
    /// [`Plan::separable`] study, only case 0 and each axis value with the
    /// other axes at 0 are built first (Σ axis lengths guns, not their
    /// product): an invalid case has an invalid axis value, and that
    /// value's case has an id no larger (ids grow with every axis
    /// position), so the first invalid one of them is the study's first
    /// invalid case (tested against checking every case). A shard's range
    /// is checked case by case only when that case lies before it.
    fn first_invalid(&self, range: std::ops::Range<u64>) -> Option<u64> {
        let exhaustive = |r: std::ops::Range<u64>| {
            if !self.charges_vary() {
                return r.into_par_iter().find_first(|&id| self.gun(id).is_err());
            }
            let starts: Vec<u64> = r.clone().step_by(CHARGE_TASK).collect();
            starts.into_par_iter().find_map_first(|a| {
                let block: Vec<u64> = (a..(a + CHARGE_TASK as u64).min(r.end)).collect();
                self.first_invalid_of(&block)
            })
        };
        if !self.separable() {
            return exhaustive(range);
        }
        let mut ids = Vec::with_capacity(1 + self.axes.iter().map(|a| a.len()).sum::<usize>());
        if self.n_cases > 0 {
            ids.push(0);
        }
        let mut stride = 1u64;
        for a in self.axes.iter().rev() {
            ids.extend((1..a.len() as u64).map(|i| i * stride));
            stride *= a.len() as u64;
        }
        ids.sort_unstable();
        let first = match self.charges_vary() {
            true => ids.par_chunks(CHARGE_TASK).find_map_first(|block| self.first_invalid_of(block)),
            false => ids.into_par_iter().find_first(|&id| self.gun(id).is_err()),
        };
        match first {
            None => None,
            Some(first) if first >= range.start => Some(first).filter(|id| range.contains(id)),
            Some(_) => exhaustive(range),
        }
    }

    /// The first of the cases `ids` whose gun is invalid, their charges
    /// (which differ, [`Plan::charges_vary`]) solved side by side first as
    /// [`Plan::cases`] solves them: the same guns, each charge's trajectory
    /// its own alone to the bit.
    fn first_invalid_of(&self, ids: &[u64]) -> Option<u64> {
        let specs: Vec<_> = ids.iter().map(|&id| self.spec_at(&self.indices(id))).collect();
        let charges = specs.iter().filter(|(_, e)| e.is_none()).filter_map(|(g, _)| Gun::charge_of(g));
        charge::with_solved(charges.collect(), || {
            ids.iter().zip(specs).find(|(_, (g, e))| self.validated(g, e.clone()).is_err()).map(|(&id, _)| id)
        })
    }

    fn validate_cases(&self, ctx: &Ctx, range: std::ops::Range<u64>) -> Result<(), StudyError> {
        if let Some(id) = self.first_invalid(range) {
            let case = self.case(id);
            if let Err(e) = &case.gun {
                return Err(self.invalid(ctx, &case, e));
            }
        }
        Ok(())
    }

    /// Whether checking the cases solves a charge per case: a sample over
    /// a gun whose pressure comes from its charge.
    fn charge_per_case(&self) -> bool {
        self.sample.is_some() && matches!(self.base.pressure, gunspec::PressureSpec::InteriorBallistics(_))
    }

    /// The error resolving the study gives when `case` is the first invalid
    /// one (for a run that checks its cases itself, [`Plan::run_check`]).
    pub fn case_error(&self, case: &Case) -> Option<StudyError> {
        let check = self.run_check.as_ref()?;
        let e = case.gun.as_ref().err()?;
        Some(self.invalid(&Ctx { file: check.file.clone(), text: &check.text }, case, e))
    }

    fn invalid(&self, ctx: &Ctx, case: &Case, e: &GunError) -> StudyError {
        let id = case.id;
        let at = if self.columns.is_empty() { String::new() } else { format!(" ({})", self.describe(case)) };
        // A horizon shorter than a case's bore time is the study's
        // `simulation.t_end`, not a gun field: named there, once.
        if let GunError::Field { path, msg } = e {
            if let Some(name) = path.strip_prefix("simulation.") {
                return ctx.err(
                    &root().key("simulation").key(name),
                    format!("{msg} (the bore time of case {id}{at}); every case is simulated at least until its projectile leaves the bore"),
                );
            }
        }
        ctx.err(&root(), format!("case {id}{at} is invalid: {e}"))
    }
}

/// The study a results record (`DIR/<name>/study.json`: it has `engine`
/// and `axes`) records: its resolved gun, its axes as grid, zip and signs
/// (in the plan's order: grids, zips, the sample, signs) and its sample,
/// settings, series and claims. None for anything else (a study file).
fn record_to_study(record: &Value) -> Option<Value> {
    let r = record.as_object()?;
    if !(r.contains_key("engine") && r.contains_key("axes")) {
        return None;
    }
    let (mut grid, mut zip, mut signs) = (Map::new(), Vec::new(), Vec::new());
    for a in r.get("axes")?.as_array()? {
        match a.get("kind")?.as_str()? {
            "grid" => grid.extend(a.get("values")?.as_object()?.clone()),
            "zip" => zip.push(a.get("values")?.clone()),
            "sign" => signs.extend(a.get("fields")?.as_array()?.iter().cloned()),
            _ => {} // the sample's rows follow from `sample`
        }
    }
    let mut s = Map::new();
    s.insert("name".into(), r.get("name")?.clone());
    for key in ["title", "description"] {
        if let Some(v) = r.get(key).filter(|v| v.is_string()) {
            s.insert(key.into(), v.clone());
        }
    }
    s.insert("gun".into(), r.get("gun")?.clone());
    if !grid.is_empty() {
        s.insert("grid".into(), Value::Object(grid));
    }
    if !zip.is_empty() {
        s.insert("zip".into(), Value::Array(zip));
    }
    if let Some(sample) = r.get("sample").and_then(Value::as_object) {
        let mut sample = sample.clone();
        sample.remove("rows");
        s.insert("sample".into(), Value::Object(sample));
    }
    if !signs.is_empty() {
        s.insert("signs".into(), Value::Array(signs));
    }
    let sim = r.get("simulation")?.as_object()?;
    let mut simulation = Map::new();
    for key in ["t_end", "rtol", "atol"] {
        simulation.insert(key.into(), sim.get(key)?.clone());
    }
    simulation.insert(
        "accuracy".into(),
        match sim.get("accuracy") {
            Some(Value::Object(a)) => json!({"bound": a.get("bound")?.clone()}),
            _ => json!(false),
        },
    );
    s.insert("simulation".into(), Value::Object(simulation));
    if let Some(series) = r.get("series").filter(|v| !v.is_null()) {
        s.insert("series".into(), series.clone());
    }
    if let Some(expect) = r.get("expect").filter(|v| v.as_array().is_some_and(|a| !a.is_empty())) {
        s.insert("expect".into(), expect.clone());
    }
    Some(Value::Object(s))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Plan {
        Plan::parse(text, "t.json", Path::new("."), Cases::None).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The first invalid case, checking every case.
    fn exhaustive(p: &Plan) -> Option<u64> {
        (0..p.n_cases).find(|&id| p.gun(id).is_err())
    }

    #[test]
    fn checking_each_axis_value_finds_the_first_invalid_case_of_a_separable_study() {
        let studies = [
            // Valid throughout.
            (true, r#"{"name": "t", "grid": {"k": [1e7, 2e7], "e": [-0.1, 0.1], "d": [-0.6, 0, 0.6]}}"#),
            // One axis with invalid values, first, middle and last.
            (true, r#"{"name": "t", "grid": {"k": [1e7, 2e7, -1e7, -2e7], "e": [0.1, 0.2, 0.3]}}"#),
            (true, r#"{"name": "t", "grid": {"e": [0.1, 0.2, 0.3], "k": [1e7, 2e7, -1e7]}}"#),
            (true, r#"{"name": "t", "grid": {"k": [-1e7, 2e7], "e": [0.1, 0.2]}}"#),
            // Several axes with invalid values: the smallest id wins.
            (true, r#"{"name": "t", "grid": {"zeta": [0.1, -0.2, 0.3], "d": [0, 1], "k": [1e7, 1e7, -1e7]}}"#),
            (
                true,
                r#"{"name": "t", "grid": {"phi": [0, 1, 2], "m": [30, 0]}, "zip": [{"e": [0, 0.1], "J_k0": [2000, -1]}]}"#,
            ),
            // t_g against t_end, on its own axis.
            (
                true,
                r#"{"name": "t", "simulation": {"t_end": 0.005}, "grid": {"k": [1e7, 2e7], "t_g": [0.004, 0.009]}}"#,
            ),
            // Coupled fields on two axes, or a sign: every case is checked.
            (false, r#"{"name": "t", "grid": {"t_g": [0.004, 0.5], "pressure.0": [-1e9, 1e8]}}"#),
            (false, r#"{"name": "t", "grid": {"k": [1e7, 2e7]}, "signs": ["k"]}"#),
            (false, r#"{"name": "t", "grid": {"recoil.F_T": [1e4, 2e4], "recoil.K_b": [1, -1]}}"#),
        ];
        for (separable, text) in studies {
            let p = plan(text);
            assert_eq!(p.separable(), separable, "{text}");
            assert_eq!(p.first_invalid(0..p.n_cases), exhaustive(&p), "{text}");
            // Every shard's range, as `run --shard` checks it.
            for a in 0..p.n_cases {
                for b in a..=p.n_cases {
                    let first = (a..b).find(|&id| p.gun(id).is_err());
                    assert_eq!(p.first_invalid(a..b), first, "{text}, cases {a}..{b}");
                }
            }
        }
        // The shortcut is not trivially right: these studies have invalid cases.
        let p = plan(studies[4].1);
        assert_eq!(exhaustive(&p), Some(2));
        let p = plan(studies[1].1);
        assert_eq!(exhaustive(&p), Some(6));
    }

    #[test]
    fn the_first_invalid_round_is_found_with_the_charges_solved_side_by_side() {
        // Shot-start pressures above the one the charge burns out at never
        // start: invalid rounds from the 251st pressure on, checked in
        // blocks of CHARGE_TASK cases whose charges are solved together.
        // Against every case built alone, on the separable path (each axis
        // value), the exhaustive one (a sign axis) and shards' ranges that
        // start and end inside blocks.
        let gun = r#""gun": {"pressure": {"interior_ballistics": {"chamber_volume": 0.0125, "travel": 4.5,
                     "powders": [{"powder": "14/7", "omega": 5.5}]}}}"#;
        let pressures = r#""pressure.interior_ballistics.shot_start_pressure": {"linspace": [3e7, 9.5e8, 300]}"#;
        let studies = [
            (true, format!(r#"{{"name": "t", {gun}, "grid": {{{pressures}, "k": [1.6e7, 2e7]}}}}"#)),
            (false, format!(r#"{{"name": "t", {gun}, "grid": {{"k": [1.6e7, 2e7], {pressures}}}, "signs": ["e"]}}"#)),
        ];
        for (separable, text) in &studies {
            let p = plan(text);
            assert!(p.charges_vary() && p.n_cases > 2 * CHARGE_TASK as u64);
            assert_eq!(p.separable(), *separable, "{text}");
            let first = exhaustive(&p);
            assert!(first.is_some_and(|f| f > CHARGE_TASK as u64), "{first:?}");
            assert_eq!(p.first_invalid(0..p.n_cases), first, "{text}");
            for (a, b) in [(0, 300), (100, 700), (300, 1100), (1000, 1200), (0, 10)] {
                let (a, b) = (a.min(p.n_cases), b.min(p.n_cases));
                let alone = (a..b).find(|&id| p.gun(id).is_err());
                assert_eq!(p.first_invalid(a..b), alone, "{text}, cases {a}..{b}");
            }
        }
    }
}
