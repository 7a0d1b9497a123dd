//! The `sample` block of a study: a design over some gun fields, each with
//! a law, resolved into one axis of the expansion (after grid and zip,
//! before signs) whose positions are the design's rows.

use serde_json::{json, Map, Value};

use super::locate::KeyPath;
use super::plan::Ctx;
use super::spec::SampleSpec;
use crate::design::dist::{Drawn, Law};
use crate::design::{self, Kind, Role, Settings};
use crate::gun::field::{Field, FieldValue, Values};
use crate::study::StudyError;

/// One sampled field.
#[derive(Debug, Clone)]
pub struct Param {
    pub field: Field,
    pub law: Law,
    /// A `choice`'s values.
    pub choices: Vec<FieldValue>,
    /// The law as written in the study (recorded in `study.json`).
    pub spec: Value,
}

/// A resolved sample: the design, its parameters and its rows.
#[derive(Debug, Clone)]
pub struct Sample {
    pub settings: Settings,
    pub params: Vec<Param>,
    /// Per row: the base row (saltelli), trajectory (morris) or row.
    pub base: Vec<u32>,
    pub roles: Vec<Role>,
    /// Per row, the value of every parameter (moved into the plan's axis).
    pub values: Values,
}

impl Sample {
    /// Whether rows have a role (`sample_role`): Saltelli and Morris.
    pub fn has_roles(&self) -> bool {
        matches!(self.settings.kind, Kind::Saltelli { .. } | Kind::Morris { .. })
    }

    /// The `sample_role` of row `i`: `A`, `AB:<path>`, `BA:<path>`, `B`,
    /// or for Morris `base` and the path of the parameter moved.
    pub fn role(&self, i: usize) -> String {
        let path = |p: usize| self.params[p].field.path.as_str();
        match self.roles[i] {
            Role::Point => String::new(),
            Role::A => "A".into(),
            Role::B => "B".into(),
            Role::AB(p) => format!("AB:{}", path(p)),
            Role::BA(p) => format!("BA:{}", path(p)),
            Role::Base => "base".into(),
            Role::Move(p) => path(p).to_string(),
        }
    }

    /// The resolved block, as `study.json` records it.
    pub fn resolved(&self) -> Value {
        let s = &self.settings;
        let mut o = Map::new();
        o.insert("design".into(), json!(s.kind.name()));
        o.insert("n".into(), json!(s.n));
        o.insert("seed".into(), json!(s.seed));
        match s.kind {
            Kind::Sobol => {
                o.insert("scramble".into(), json!(s.scramble));
            }
            Kind::Saltelli { second_order } => {
                o.insert("scramble".into(), json!(s.scramble));
                o.insert("second_order".into(), json!(second_order));
            }
            Kind::Morris { levels } => {
                o.insert("levels".into(), json!(levels));
                o.insert("delta".into(), json!(design::morris_delta(levels)));
            }
            _ => {}
        }
        let params: Map<String, Value> = self.params.iter().map(|p| (p.field.path.clone(), p.spec.clone())).collect();
        o.insert("params".into(), Value::Object(params));
        o.insert("rows".into(), json!(self.base.len()));
        Value::Object(o)
    }

    /// A one-line description for `run --dry-run`.
    pub fn describe(&self) -> String {
        let s = &self.settings;
        let what = match s.kind {
            Kind::Saltelli { second_order } => format!(
                "{} base rows × {} rows each (A, AB per parameter{}, B)",
                s.n,
                self.base.len() / s.n as usize,
                if second_order { ", BA per parameter" } else { "" }
            ),
            Kind::Morris { levels } => format!(
                "{} trajectories × {} points on a {levels}-level grid (Δ = {:.4})",
                s.n,
                self.params.len() + 1,
                design::morris_delta(levels)
            ),
            _ => format!("{} rows", s.n),
        };
        let scramble = match s.kind {
            Kind::Sobol | Kind::Saltelli { .. } => {
                if s.scramble {
                    ", scrambled"
                } else {
                    ", unscrambled"
                }
            }
            _ => "",
        };
        let laws: Vec<String> =
            self.params.iter().map(|p| format!("{} ~ {}", p.field.path, law_text(&p.spec))).collect();
        format!("{} (seed {}{scramble}): {what}; {}", s.kind.name(), s.seed, laws.join(", "))
    }
}

fn law_text(spec: &Value) -> String {
    spec.as_object()
        .map(|o| o.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn numbers(ctx: &Ctx, path: &KeyPath, v: &Value, want: usize, form: &str) -> Result<Vec<f64>, StudyError> {
    let arr =
        v.as_array().filter(|a| a.len() == want).ok_or_else(|| ctx.err(path, format!("expected {form}, got {v}")))?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| x.as_f64().ok_or_else(|| ctx.err(&path.clone().index(i), format!("expected a number, got {x}"))))
        .collect()
}

const LAWS: &str = "{\"uniform\": [lo, hi]}, {\"loguniform\": [lo, hi]}, {\"normal\": [mean, sd]} (optionally with \"within\": [lo, hi]), {\"triangular\": [lo, mode, hi]} or {\"choice\": [v1, v2, …]}";

fn law(ctx: &Ctx, path: &KeyPath, field: &Field, v: &Value) -> Result<(Law, Vec<FieldValue>), StudyError> {
    let o = v.as_object().ok_or_else(|| ctx.err(path, format!("a parameter's law is one of {LAWS}; got {v}")))?;
    let kinds: Vec<&String> = o.keys().filter(|k| *k != "within").collect();
    let [kind] = kinds.as_slice() else {
        return Err(ctx.err(path, format!("give exactly one law, one of {LAWS}")));
    };
    let p = path.clone().key(kind);
    let spec = &o[kind.as_str()];
    if o.contains_key("within") && kind.as_str() != "normal" {
        return Err(
            ctx.err(&path.clone().key("within"), format!("`within` truncates a normal law; {kind} is bounded already"))
        );
    }
    if kind.as_str() != "choice" && !field.is_numeric() {
        return Err(ctx.err(
            &p,
            format!(
                "`{}` takes a name ({}), so it is sampled with {{\"choice\": [...]}}",
                field.path,
                field.choices().join(", ")
            ),
        ));
    }
    let bad = |e: String| ctx.err(&p, e);
    let law = match kind.as_str() {
        "uniform" => {
            let x = numbers(ctx, &p, spec, 2, "[lo, hi]")?;
            Law::uniform(x[0], x[1]).map_err(bad)?
        }
        "loguniform" => {
            let x = numbers(ctx, &p, spec, 2, "[lo, hi]")?;
            Law::log_uniform(x[0], x[1]).map_err(bad)?
        }
        "normal" => {
            let x = numbers(ctx, &p, spec, 2, "[mean, sd]")?;
            let within = match o.get("within") {
                Some(w) => {
                    let y = numbers(ctx, &path.clone().key("within"), w, 2, "[lo, hi]")?;
                    Some((y[0], y[1]))
                }
                None => None,
            };
            Law::normal(x[0], x[1], within).map_err(bad)?
        }
        "triangular" => {
            let x = numbers(ctx, &p, spec, 3, "[lo, mode, hi]")?;
            Law::triangular(x[0], x[1], x[2]).map_err(bad)?
        }
        "choice" => {
            let items = spec.as_array().ok_or_else(|| ctx.err(&p, format!("expected a list of values, got {spec}")))?;
            let mut values = Vec::new();
            for (i, item) in items.iter().enumerate() {
                let value = match item {
                    Value::Number(n) => FieldValue::Num(n.as_f64().unwrap_or(f64::NAN)),
                    Value::String(s) => FieldValue::Str(s.clone()),
                    other => {
                        return Err(ctx.err(&p.clone().index(i), format!("expected a number or a name, got {other}")))
                    }
                };
                field.check(&value).map_err(|m| ctx.err(&p.clone().index(i), m))?;
                values.push(value);
            }
            return Ok((Law::choice(values.len()).map_err(bad)?, values));
        }
        other => return Err(ctx.err(&p, format!("unknown law `{other}`; a law is one of {LAWS}"))),
    };
    Ok((law, Vec::new()))
}

/// Resolves the block: its parameters (fields resolved and laws checked),
/// the design and every row's values.
pub(super) fn resolve(
    ctx: &Ctx,
    spec: &SampleSpec,
    resolve_field: impl Fn(&KeyPath, &str) -> Result<Field, StudyError>,
) -> Result<Sample, StudyError> {
    let root = KeyPath::default().key("sample");
    let only = |key: &str, given: bool, designs: &str| -> Result<(), StudyError> {
        if given {
            Err(ctx.err(
                &root.clone().key(key),
                format!("`{key}` applies to {designs}, not to design `{}`; remove it", spec.design.name()),
            ))
        } else {
            Ok(())
        }
    };
    use super::spec::DesignName as D;
    let kind = match spec.design {
        D::Random => Kind::Random,
        D::Lhs => Kind::Lhs,
        D::Sobol => Kind::Sobol,
        D::Saltelli => Kind::Saltelli { second_order: spec.second_order.unwrap_or(false) },
        D::Morris => Kind::Morris { levels: spec.levels.unwrap_or(4) },
    };
    only(
        "scramble",
        spec.scramble.is_some() && !matches!(kind, Kind::Sobol | Kind::Saltelli { .. }),
        "sobol and saltelli",
    )?;
    only("second_order", spec.second_order.is_some() && !matches!(kind, Kind::Saltelli { .. }), "saltelli")?;
    only("levels", spec.levels.is_some() && !matches!(kind, Kind::Morris { .. }), "morris")?;
    if spec.params.is_empty() {
        return Err(ctx.err(
            &root.clone().key("params"),
            "no parameters; give at least one, e.g. \"params\": {\"k\": {\"uniform\": [1.6e7, 2.0e7]}}",
        ));
    }
    let mut params: Vec<Param> = Vec::new();
    for (key, v) in &spec.params {
        let path = root.clone().key("params").key(key);
        let field = resolve_field(&path, key)?;
        let (law, choices) = law(ctx, &path, &field, v)?;
        if matches!(kind, Kind::Morris { .. }) && !law.bounded() {
            return Err(ctx.err(
                &path,
                "morris moves each parameter across its whole range, so it needs a bounded law: add \"within\": [lo, hi] to the normal",
            ));
        }
        params.push(Param { field, law, choices, spec: v.clone() });
    }
    let settings =
        Settings { kind, n: spec.n, dims: params.len(), seed: spec.seed, scramble: spec.scramble.unwrap_or(true) };
    let rows = design::row_count(&settings);
    if rows > super::plan::MAX_CASES {
        return Err(ctx.err(&root.clone().key("n"), format!("the design has {rows} rows, more than a study may have")));
    }
    let held = rows.saturating_mul(params.len().max(1) as u64);
    if held > super::plan::MAX_AXIS_VALUES {
        return Err(ctx.err(
            &root.clone().key("n"),
            format!(
                "the design has {rows} rows of {} parameters, {held} values; at most {:e} are held: use a smaller n or several studies",
                params.len(),
                super::plan::MAX_AXIS_VALUES
            ),
        ));
    }
    let unit = design::generate(&settings).map_err(|m| {
        let key = if m.starts_with("levels") { "levels" } else { "n" };
        ctx.err(&root.clone().key(key), m)
    })?;
    // Field by field, each column made in its final form at once.
    let rows = unit.rows();
    let mut values = Values::new(rows);
    for (j, p) in params.iter().enumerate() {
        let drawn = (0..rows).map(|i| p.law.quantile(unit.row(i)[j]));
        if p.choices.is_empty() {
            values.push_numbers(
                drawn
                    .map(|d| match d {
                        Drawn::Num(x) => x,
                        Drawn::Index(_) => unreachable!("only a choice draws an index"),
                    })
                    .collect(),
            );
        } else {
            values.push_values(
                drawn
                    .map(|d| match d {
                        Drawn::Num(x) => FieldValue::Num(x),
                        Drawn::Index(k) => p.choices[k].clone(),
                    })
                    .collect(),
            );
        }
    }
    Ok(Sample { settings, params, base: unit.base, roles: unit.roles, values })
}
