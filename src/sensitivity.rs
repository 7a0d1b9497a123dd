//! `backlash sensitivity`: Sobol' indices (Saltelli designs) or Morris
//! elementary effects (Morris designs) of result metrics with respect to
//! the sampled fields, from a study's cases table alone.
//!
//! One analysis per combination of the `per` axes. The study's other
//! structural axes are pooled: each of their combinations contributes its
//! own intact base rows (trajectories), never mixed across combinations. A
//! base row or trajectory with a failed case, or without a value of the
//! metric, is dropped whole and counted.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context};
use polars::prelude::{Column, DataFrame};
use serde_json::{json, Map, Value};

use crate::analysis::morris::{self, Step};
use crate::analysis::sobol_indices::{self, Bootstrap, Outputs};
use crate::error::InputError;
use crate::gun::field::{FieldKey, FieldValue};
use crate::output::parquet::{
    axis_column, derived_metadata, f64_column, ids_and_status, read, u64_column, value_column, TableWriter,
};
use crate::results;
use crate::table::group_rows;

/// What to analyse.
#[derive(Debug, Clone)]
pub struct Options {
    pub metrics: Vec<String>,
    /// Default: every grid, zip and sign axis of the study.
    pub per: Option<Vec<String>>,
    pub bootstrap: Bootstrap,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            metrics: vec!["abs_max".into(), "gamma_exit".into()],
            per: None,
            bootstrap: Bootstrap { resamples: 1000, confidence: 0.95, seed: 0 },
        }
    }
}

/// Indices of one parameter for one metric and combination.
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    Sobol { s1: f64, s1_conf: f64, st: f64, st_conf: f64 },
    Morris { mu: f64, mu_star: f64, sigma: f64, mu_star_conf: f64 },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub per: Vec<(String, FieldValue)>,
    pub metric: String,
    pub param: String,
    pub values: Values,
    /// Base rows (trajectories) used, and dropped for a failed case or a
    /// missing value.
    pub n_used: usize,
    pub n_dropped: usize,
}

/// A second-order index.
#[derive(Debug, Clone, PartialEq)]
pub struct PairRow {
    pub per: Vec<(String, FieldValue)>,
    pub metric: String,
    pub param_i: String,
    pub param_j: String,
    pub s2: f64,
    pub s2_conf: f64,
    pub n_used: usize,
}

/// The whole analysis.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// `saltelli` or `morris`.
    pub design: String,
    pub per: Vec<String>,
    pub params: Vec<String>,
    pub rows: Vec<Row>,
    pub pairs: Vec<PairRow>,
    pub bootstrap: Bootstrap,
}

/// The sample block as `study.json` records it.
struct Design {
    kind: String,
    params: Vec<String>,
    second_order: bool,
    delta: f64,
    /// A `choice`'s values per parameter (to order its steps).
    choices: Vec<Option<Vec<FieldValue>>>,
}

fn design_of(study: &Value) -> anyhow::Result<Design> {
    let s = &study["sample"];
    let kind = s["design"].as_str().unwrap_or("");
    if !matches!(kind, "saltelli" | "morris") {
        let what = if kind.is_empty() { "no sample block".to_string() } else { format!("a `{kind}` design") };
        return Err(InputError(format!(
            "this study has {what}; sensitivity needs \"sample\": {{\"design\": \"saltelli\"}} (Sobol' indices) or \"morris\" (elementary effects). For the spread of a sample use `backlash stats`"
        ))
        .into());
    }
    let params: Vec<(String, Value)> =
        s["params"].as_object().map(|o| o.iter().map(|(k, v)| (k.clone(), v.clone())).collect()).unwrap_or_default();
    Ok(Design {
        kind: kind.to_string(),
        second_order: s["second_order"].as_bool().unwrap_or(false),
        delta: s["delta"].as_f64().unwrap_or(f64::NAN),
        choices: params
            .iter()
            .map(|(_, law)| {
                law["choice"].as_array().map(|a| {
                    a.iter()
                        .map(|v| match v {
                            Value::String(s) => FieldValue::Str(s.clone()),
                            other => FieldValue::Num(other.as_f64().unwrap_or(f64::NAN)),
                        })
                        .collect()
                })
            })
            .collect(),
        params: params.into_iter().map(|(k, _)| k).collect(),
    })
}

/// Analyses a results folder (`DIR/<name>/`).
pub fn analyze_dir(dir: &Path, opts: &Options) -> anyhow::Result<Analysis> {
    let study = results::study_json(dir)?;
    let design = design_of(&study)?;
    let axes = results::axis_columns(&study, &["grid", "zip", "sign"]);
    let per = match &opts.per {
        Some(p) => p.clone(),
        None => results::axis_columns(&study, &["grid", "zip"]),
    };
    results::check_per(&per, &axes)?;
    if opts.metrics.is_empty() {
        bail!(InputError("--metric needs at least one metric".into()));
    }
    for m in &opts.metrics {
        results::check_metric(m)?;
    }
    let b = opts.bootstrap;
    if !(b.confidence > 0.0 && b.confidence < 1.0) {
        bail!(InputError(format!("--confidence must be between 0 and 1 (e.g. 0.95), got {}", b.confidence)));
    }
    let df = read(&dir.join("cases.parquet"))?;
    analyze(&df, &design, &axes, &per, opts)
}

fn analyze(df: &DataFrame, d: &Design, axes: &[String], per: &[String], opts: &Options) -> anyhow::Result<Analysis> {
    let (ids, ok) = ids_and_status(df)?;
    let n = ids.len();
    let sample_row = u64_column(df, "sample_row")?;
    let roles: Vec<String> = axis_column(df, "sample_role")?
        .into_iter()
        .map(|v| match v {
            FieldValue::Str(s) => s,
            FieldValue::Num(x) => x.to_string(),
        })
        .collect();
    let per_cols: Vec<Vec<FieldValue>> = per.iter().map(|a| axis_column(df, a)).collect::<anyhow::Result<_>>()?;
    let pooled: Vec<Vec<FieldValue>> =
        axes.iter().filter(|a| !per.contains(a)).map(|a| axis_column(df, a)).collect::<anyhow::Result<_>>()?;
    let metrics: Vec<Vec<Option<f64>>> =
        opts.metrics.iter().map(|m| f64_column(df, m)).collect::<anyhow::Result<_>>()?;
    let param_cols: Vec<Vec<FieldValue>> = if d.kind == "morris" {
        d.params.iter().map(|p| axis_column(df, p)).collect::<anyhow::Result<_>>()?
    } else {
        Vec::new()
    };
    // Rows in case order, so a trajectory's steps come in the order taken.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&r| ids[r]);
    let groups = group_rows(order.iter().copied(), |r| per_cols.iter().map(|c| c[r].key()).collect::<Vec<FieldKey>>());
    let mut out = Analysis {
        design: d.kind.clone(),
        per: per.to_vec(),
        params: d.params.clone(),
        rows: Vec::new(),
        pairs: Vec::new(),
        bootstrap: opts.bootstrap,
    };
    for rows in groups {
        let per_values: Vec<(String, FieldValue)> =
            per.iter().zip(&per_cols).map(|(a, c)| (a.clone(), c[rows[0]].clone())).collect();
        // Blocks: one base row or trajectory of one pooled combination.
        let blocks = group_rows(rows.iter().copied(), |r| {
            let mut k: Vec<FieldKey> = pooled.iter().map(|c| c[r].key()).collect();
            k.push(FieldKey::Num(sample_row[r]));
            k
        });
        for (m, metric) in opts.metrics.iter().enumerate() {
            let value = |r: usize| -> Option<f64> { metrics[m][r].filter(|x| ok[r] && x.is_finite()) };
            if d.kind == "saltelli" {
                saltelli_group(&mut out, d, &blocks, &roles, &value, &per_values, metric)?;
            } else {
                morris_group(&mut out, d, &blocks, &roles, &param_cols, &value, &per_values, metric)?;
            }
        }
    }
    Ok(out)
}

fn saltelli_group(
    out: &mut Analysis,
    d: &Design,
    blocks: &[Vec<usize>],
    roles: &[String],
    value: &dyn Fn(usize) -> Option<f64>,
    per: &[(String, FieldValue)],
    metric: &str,
) -> anyhow::Result<()> {
    let dims = d.params.len();
    let index: HashMap<String, usize> = {
        let mut m = HashMap::new();
        m.insert("A".to_string(), 0);
        m.insert("B".to_string(), 1);
        for (i, p) in d.params.iter().enumerate() {
            m.insert(format!("AB:{p}"), 2 + i);
            if d.second_order {
                m.insert(format!("BA:{p}"), 2 + dims + i);
            }
        }
        m
    };
    let slots = index.len();
    let mut o =
        Outputs { a: vec![], b: vec![], ab: vec![vec![]; dims], ba: d.second_order.then(|| vec![vec![]; dims]) };
    let mut dropped = 0;
    for block in blocks {
        let mut y: Vec<Option<Option<f64>>> = vec![None; slots];
        for &r in block {
            let slot = *index
                .get(&roles[r])
                .with_context(|| format!("sample_role `{}` is not a role of this Saltelli design", roles[r]))?;
            anyhow::ensure!(y[slot].is_none(), "sample_role `{}` appears twice in one base row", roles[r]);
            y[slot] = Some(value(r));
        }
        if let Some(missing) = y.iter().position(Option::is_none) {
            let name = index.iter().find(|(_, &v)| v == missing).map(|(k, _)| k.clone()).unwrap_or_default();
            bail!("a base row has no `{name}` case: the cases table is not a whole Saltelli design");
        }
        let Some(y): Option<Vec<f64>> = y.into_iter().map(|v| v.flatten()).collect() else {
            dropped += 1;
            continue;
        };
        o.a.push(y[0]);
        o.b.push(y[1]);
        for i in 0..dims {
            o.ab[i].push(y[2 + i]);
            if let Some(ba) = &mut o.ba {
                ba[i].push(y[2 + dims + i]);
            }
        }
    }
    let used = o.a.len();
    let r = if used > 0 { Some(sobol_indices::indices(&o, out.bootstrap)) } else { None };
    for (i, p) in d.params.iter().enumerate() {
        let nan = f64::NAN;
        out.rows.push(Row {
            per: per.to_vec(),
            metric: metric.to_string(),
            param: p.clone(),
            values: match &r {
                Some(r) => Values::Sobol { s1: r.s1[i], s1_conf: r.s1_conf[i], st: r.st[i], st_conf: r.st_conf[i] },
                None => Values::Sobol { s1: nan, s1_conf: nan, st: nan, st_conf: nan },
            },
            n_used: used,
            n_dropped: dropped,
        });
    }
    if let Some(r) = &r {
        for &(i, j, s2, conf) in &r.s2 {
            out.pairs.push(PairRow {
                per: per.to_vec(),
                metric: metric.to_string(),
                param_i: d.params[i].clone(),
                param_j: d.params[j].clone(),
                s2,
                s2_conf: conf,
                n_used: used,
            });
        }
    }
    Ok(())
}

/// Where a value sits along its parameter: the number itself, or a
/// choice's position in its list.
fn position(v: &FieldValue, choices: Option<&Vec<FieldValue>>) -> f64 {
    match (choices, v) {
        (Some(c), v) => c.iter().position(|x| x == v).map(|i| i as f64).unwrap_or(f64::NAN),
        (None, FieldValue::Num(x)) => *x,
        (None, FieldValue::Str(_)) => f64::NAN,
    }
}

#[allow(clippy::too_many_arguments)]
fn morris_group(
    out: &mut Analysis,
    d: &Design,
    blocks: &[Vec<usize>],
    roles: &[String],
    params: &[Vec<FieldValue>],
    value: &dyn Fn(usize) -> Option<f64>,
    per: &[(String, FieldValue)],
    metric: &str,
) -> anyhow::Result<()> {
    let dims = d.params.len();
    let mut trajectories = Vec::new();
    let mut dropped = 0;
    for block in blocks {
        anyhow::ensure!(
            block.len() == dims + 1 && roles[block[0]] == "base",
            "a Morris trajectory has {} cases, or does not start at `base`: the cases table is not a whole Morris design",
            block.len()
        );
        let y: Option<Vec<f64>> = block.iter().map(|&r| value(r)).collect();
        let Some(y) = y else {
            dropped += 1;
            continue;
        };
        let mut steps = Vec::with_capacity(dims);
        for k in 1..block.len() {
            let (prev, next) = (block[k - 1], block[k]);
            let i =
                d.params.iter().position(|p| *p == roles[next]).with_context(|| {
                    format!("sample_role `{}` is not a parameter of this Morris design", roles[next])
                })?;
            // Every law's quantile rises with u, so the unit step has the
            // sign of the change of the value (or of a choice's position).
            let change =
                position(&params[i][next], d.choices[i].as_ref()) - position(&params[i][prev], d.choices[i].as_ref());
            let delta = if change < 0.0 { -d.delta } else { d.delta };
            steps.push(Step { param: i, delta, before: y[k - 1], after: y[k] });
        }
        trajectories.push(steps);
    }
    let used = trajectories.len();
    let ee = morris::elementary_effects(&trajectories, dims);
    let effects = morris::summarize(&ee, out.bootstrap);
    for (i, p) in d.params.iter().enumerate() {
        let e = &effects[i];
        out.rows.push(Row {
            per: per.to_vec(),
            metric: metric.to_string(),
            param: p.clone(),
            values: Values::Morris { mu: e.mu, mu_star: e.mu_star, sigma: e.sigma, mu_star_conf: e.mu_star_conf },
            n_used: used,
            n_dropped: dropped,
        });
    }
    Ok(())
}

fn per_columns(names: &[String], rows: &[&[(String, FieldValue)]]) -> Vec<Column> {
    names.iter().enumerate().map(|(i, name)| value_column(name, rows.iter().map(|r| &r[i].1).collect())).collect()
}

fn nullable(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The analysis as a table of columns (`sensitivity.parquet`).
pub fn frame(a: &Analysis) -> anyhow::Result<DataFrame> {
    let rows = &a.rows;
    let mut cols = per_columns(&a.per, &rows.iter().map(|r| r.per.as_slice()).collect::<Vec<_>>());
    cols.push(Column::new("metric".into(), rows.iter().map(|r| r.metric.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new("param".into(), rows.iter().map(|r| r.param.as_str()).collect::<Vec<_>>()));
    let names: [&str; 4] = if a.design == "morris" {
        ["mu", "mu_star", "sigma", "mu_star_conf"]
    } else {
        ["S1", "S1_conf", "ST", "ST_conf"]
    };
    for (k, name) in names.iter().enumerate() {
        let v: Vec<Option<f64>> = rows
            .iter()
            .map(|r| {
                let x = match r.values {
                    Values::Sobol { s1, s1_conf, st, st_conf } => [s1, s1_conf, st, st_conf][k],
                    Values::Morris { mu, mu_star, sigma, mu_star_conf } => [mu, mu_star, sigma, mu_star_conf][k],
                };
                nullable(x)
            })
            .collect();
        cols.push(Column::new((*name).into(), v));
    }
    cols.push(Column::new("n_used".into(), rows.iter().map(|r| r.n_used as u64).collect::<Vec<u64>>()));
    cols.push(Column::new("n_dropped".into(), rows.iter().map(|r| r.n_dropped as u64).collect::<Vec<u64>>()));
    Ok(DataFrame::new(rows.len(), cols)?)
}

/// The second-order indices as a table (`sensitivity_s2.parquet`).
pub fn pairs_frame(a: &Analysis) -> anyhow::Result<DataFrame> {
    let rows = &a.pairs;
    let mut cols = per_columns(&a.per, &rows.iter().map(|r| r.per.as_slice()).collect::<Vec<_>>());
    cols.push(Column::new("metric".into(), rows.iter().map(|r| r.metric.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new("param_i".into(), rows.iter().map(|r| r.param_i.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new("param_j".into(), rows.iter().map(|r| r.param_j.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new("S2".into(), rows.iter().map(|r| nullable(r.s2)).collect::<Vec<_>>()));
    cols.push(Column::new("S2_conf".into(), rows.iter().map(|r| nullable(r.s2_conf)).collect::<Vec<_>>()));
    cols.push(Column::new("n_used".into(), rows.iter().map(|r| r.n_used as u64).collect::<Vec<u64>>()));
    Ok(DataFrame::new(rows.len(), cols)?)
}

/// Writes `sensitivity.parquet` (and `sensitivity_s2.parquet` with second
/// order) beside the cases table.
pub fn write(dir: &Path, a: &Analysis) -> anyhow::Result<()> {
    let how = json!({
        "design": a.design, "per": a.per,
        "bootstrap": a.bootstrap.resamples, "confidence": a.bootstrap.confidence, "seed": a.bootstrap.seed,
    })
    .to_string();
    let cases = dir.join("cases.parquet");
    let mut tables = vec![("sensitivity", frame(a)?)];
    if a.design == "saltelli" && !a.pairs.is_empty() {
        tables.push(("sensitivity_s2", pairs_frame(a)?));
    }
    for (name, df) in tables {
        let meta = derived_metadata(&cases, name, vec![("backlash.sensitivity".into(), how.clone())])?;
        let mut t = TableWriter::create(&dir.join(format!("{name}.parquet")), meta)?;
        t.write(&df)?;
        t.finish(df)?;
    }
    Ok(())
}

/// The rows as JSON objects (the parquet columns; `pairs` for S2).
pub fn to_json(a: &Analysis) -> Value {
    let obj = |per: &[(String, FieldValue)], fields: Vec<(&str, Value)>| {
        let mut o = Map::new();
        for (k, v) in per {
            o.insert(k.clone(), json!(v));
        }
        for (k, v) in fields {
            o.insert(k.to_string(), v);
        }
        Value::Object(o)
    };
    let f = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    let rows: Vec<Value> = a
        .rows
        .iter()
        .map(|r| {
            let mut fields = vec![("metric", json!(r.metric)), ("param", json!(r.param))];
            match r.values {
                Values::Sobol { s1, s1_conf, st, st_conf } => {
                    fields.extend([("S1", f(s1)), ("S1_conf", f(s1_conf)), ("ST", f(st)), ("ST_conf", f(st_conf))])
                }
                Values::Morris { mu, mu_star, sigma, mu_star_conf } => fields.extend([
                    ("mu", f(mu)),
                    ("mu_star", f(mu_star)),
                    ("sigma", f(sigma)),
                    ("mu_star_conf", f(mu_star_conf)),
                ]),
            }
            fields.extend([("n_used", json!(r.n_used)), ("n_dropped", json!(r.n_dropped))]);
            obj(&r.per, fields)
        })
        .collect();
    let pairs: Vec<Value> = a
        .pairs
        .iter()
        .map(|p| {
            obj(
                &p.per,
                vec![
                    ("metric", json!(p.metric)),
                    ("param_i", json!(p.param_i)),
                    ("param_j", json!(p.param_j)),
                    ("S2", f(p.s2)),
                    ("S2_conf", f(p.s2_conf)),
                    ("n_used", json!(p.n_used)),
                ],
            )
        })
        .collect();
    json!({"design": a.design, "rows": rows, "pairs": pairs})
}

fn cell(x: f64, conf: Option<f64>) -> String {
    match (x.is_finite(), conf) {
        (false, _) => "null".into(),
        (true, Some(c)) if c.is_finite() => format!("{x:.4} ± {c:.4}"),
        (true, _) => format!("{x:.4}"),
    }
}

/// The analysis as an aligned table. Morris effects are in the metric's
/// display unit per unit step of the parameter's range.
pub fn to_table(a: &Analysis) -> String {
    let mut header: Vec<String> = a.per.clone();
    header.extend(["metric", "param"].map(String::from));
    if a.design == "morris" {
        header.extend(["mu", "mu_star", "sigma"].map(String::from));
    } else {
        header.extend(["S1", "ST"].map(String::from));
    }
    header.extend(["used", "dropped"].map(String::from));
    let mut rows = vec![header];
    for r in &a.rows {
        let mut row: Vec<String> = r.per.iter().map(|(_, v)| v.to_string().trim_matches('"').to_string()).collect();
        row.push(r.metric.clone());
        row.push(r.param.clone());
        match r.values {
            Values::Sobol { s1, s1_conf, st, st_conf } => {
                row.push(cell(s1, Some(s1_conf)));
                row.push(cell(st, Some(st_conf)));
            }
            Values::Morris { mu, mu_star, sigma, mu_star_conf } => {
                let (f, unit) = results::display(&r.metric);
                let u = if unit.is_empty() { String::new() } else { format!(" {unit}") };
                row.push(format!("{}{u}", cell(mu * f, None)));
                row.push(format!("{}{u}", cell(mu_star * f, Some(mu_star_conf * f))));
                row.push(format!("{}{u}", cell(sigma * f, None)));
            }
        }
        row.push(r.n_used.to_string());
        row.push(r.n_dropped.to_string());
        rows.push(row);
    }
    let mut out = crate::table::aligned(&rows);
    if !a.pairs.is_empty() {
        let mut header: Vec<String> = a.per.clone();
        header.extend(["metric", "param_i", "param_j", "S2"].map(String::from));
        let mut rows = vec![header];
        for p in &a.pairs {
            let mut row: Vec<String> = p.per.iter().map(|(_, v)| v.to_string().trim_matches('"').to_string()).collect();
            row.extend([p.metric.clone(), p.param_i.clone(), p.param_j.clone(), cell(p.s2, Some(p.s2_conf))]);
            rows.push(row);
        }
        out.push('\n');
        out.push_str(&crate::table::aligned(&rows));
    }
    out
}
