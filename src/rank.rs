//! Ranking layouts (e.g. the placement of trunnion and CG: e, d) from a
//! cases table: every non-layout axis is an uncertainty or operating range,
//! over which each layout's objective is aggregated (worst, mean or best).
//!
//! Works on the table alone; failed cases are never dropped: they make their
//! layout's aggregate null and rank it last.

use std::fmt;
use std::path::Path;

use anyhow::{bail, Context};
use polars::prelude::{Column, DataFrame};
use serde_json::{json, Map, Value};

use crate::gun::field::{FieldKey, FieldValue};
use crate::output::parquet::{
    axis_column, derived_metadata, f64_column, ids_and_status, read, value_column, TableWriter,
};
use crate::reductions::Reductions;
use crate::study::plan::recorded_axes;
use crate::table::group_rows;

/// How a layout's values over its cases are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agg {
    /// The least favourable value (largest of a metric to minimise).
    Worst,
    Mean,
    /// The most favourable value.
    Best,
}

impl Agg {
    pub fn parse(s: &str) -> anyhow::Result<Agg> {
        Ok(match s {
            "worst" => Agg::Worst,
            "mean" => Agg::Mean,
            "best" => Agg::Best,
            other => bail!("--agg takes worst, mean or best, not `{other}`"),
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Agg::Worst => "worst",
            Agg::Mean => "mean",
            Agg::Best => "best",
        }
    }
}

/// An objective: a reduction column, how it is read, and its direction.
///
/// Rule: angle metrics (`gamma_max`, `gamma_min`, `gamma_exit`,
/// `gamma_dot_exit`, `gamma_first`, `abs_max`, `peak_to_peak`) are ranked by magnitude,
/// since the sign of an error does not make a layout better; `|m|` asks for
/// the magnitude of any metric. Everything is minimised, unless written
/// `-m` (maximise, e.g. `-frequency_hz`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Objective {
    pub metric: String,
    pub magnitude: bool,
    pub maximise: bool,
}

const BY_MAGNITUDE: [&str; 9] = [
    "gamma_max",
    "gamma_min",
    "gamma_exit",
    "gamma_dot_exit",
    "gamma_first",
    "abs_max",
    "peak_to_peak",
    "jump",
    "jump_rate",
];

impl Objective {
    pub fn parse(s: &str) -> anyhow::Result<Objective> {
        let s = s.trim();
        let (maximise, s) = match s.strip_prefix('-') {
            Some(rest) => (true, rest),
            None => (false, s),
        };
        let (bars, name) = match s.strip_prefix('|').and_then(|r| r.strip_suffix('|')) {
            Some(inner) => (true, inner),
            None => (false, s),
        };
        if !Reductions::COLUMNS.contains(&name) || name == "initial_direction" {
            bail!(
                "`{name}` is not a metric to rank by{}; use one of {}",
                crate::error::did_you_mean(
                    name,
                    Reductions::COLUMNS.iter().copied().filter(|c| *c != "initial_direction")
                ),
                Reductions::COLUMNS
                    .iter()
                    .filter(|c| **c != "initial_direction")
                    .copied()
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        Ok(Objective { metric: name.to_string(), magnitude: bars || BY_MAGNITUDE.contains(&name), maximise })
    }

    /// The value to minimise.
    pub fn score(&self, x: f64) -> f64 {
        let v = if self.magnitude { x.abs() } else { x };
        if self.maximise {
            -v
        } else {
            v
        }
    }

    /// Back from a score to the reported value (magnitude or signed value).
    pub fn value(&self, score: f64) -> f64 {
        if self.maximise {
            -score
        } else {
            score
        }
    }

    /// The column name of an aggregate, e.g. `worst_abs_max`.
    pub fn column(&self, agg: Agg) -> String {
        format!("{}_{}", agg.name(), self.metric)
    }

    /// Display factor and unit: angles in mrad.
    pub fn display(&self) -> (f64, &'static str) {
        crate::results::display(&self.metric)
    }
}

impl fmt::Display for Objective {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sign = if self.maximise { "-" } else { "" };
        if self.magnitude {
            write!(f, "{sign}|{}|", self.metric)
        } else {
            write!(f, "{sign}{}", self.metric)
        }
    }
}

/// What to rank and how.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Layout axes (default `e, d`).
    pub group: Vec<String>,
    /// Axes whose values get separate rankings (e.g. `bore_moment`).
    pub per: Vec<String>,
    pub by: Vec<Objective>,
    pub agg: Agg,
}

/// One ranked layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Ranked {
    pub per: Vec<(String, FieldValue)>,
    pub rank: usize,
    pub layout: Vec<(String, FieldValue)>,
    /// Aggregated objectives, in `Spec::by` order (null with failed cases).
    pub objectives: Vec<Option<f64>>,
    pub n_cases: usize,
    pub n_failed: usize,
    pub pareto: bool,
    /// The smallest case_id of the layout (the tie-breaker).
    pub first_case: u64,
}

/// The columns of a cases table that ranking reads.
pub struct CasesTable {
    pub case_id: Vec<u64>,
    pub ok: Vec<bool>,
    axes: Vec<(String, Vec<FieldValue>)>,
    metrics: Vec<(String, Vec<Option<f64>>)>,
}

impl CasesTable {
    /// Reads the axis columns named, the metrics needed and `status`.
    pub fn from_frame(df: &DataFrame, axes: &[String], metrics: &[String]) -> anyhow::Result<CasesTable> {
        let (case_id, ok) = ids_and_status(df)?;
        let mut axis_cols = Vec::new();
        for a in axes {
            axis_cols.push((a.clone(), axis_column(df, a)?));
        }
        let mut metric_cols = Vec::new();
        for m in metrics {
            metric_cols.push((m.clone(), f64_column(df, m)?));
        }
        Ok(CasesTable { case_id, ok, axes: axis_cols, metrics: metric_cols })
    }

    fn axis(&self, name: &str) -> &[FieldValue] {
        &self.axes.iter().find(|(a, _)| a == name).expect("axis was read").1
    }

    fn metric(&self, name: &str) -> &[Option<f64>] {
        &self.metrics.iter().find(|(m, _)| m == name).expect("metric was read").1
    }
}

/// Whether `a` dominates `b`: at least as good in every objective and better
/// in one (all minimised).
fn dominates(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x <= y) && a.iter().zip(b).any(|(x, y)| x < y)
}

/// Ranks the layouts of `t`; groups in order of first case, best first.
pub fn rank(t: &CasesTable, spec: &Spec) -> Vec<Ranked> {
    struct Acc {
        per: Vec<FieldValue>,
        layout: Vec<FieldValue>,
        first: u64,
        scores: Vec<Vec<f64>>,
        n: usize,
        failed: usize,
    }
    let values = |axes: &[String], r: usize| -> Vec<FieldValue> { axes.iter().map(|a| t.axis(a)[r].clone()).collect() };
    let key = |r: usize| -> Vec<FieldKey> { spec.per.iter().chain(&spec.group).map(|a| t.axis(a)[r].key()).collect() };
    let layouts: Vec<Acc> = group_rows(0..t.case_id.len(), key)
        .into_iter()
        .map(|rows| {
            let mut l = Acc {
                per: values(&spec.per, rows[0]),
                layout: values(&spec.group, rows[0]),
                first: rows.iter().map(|&r| t.case_id[r]).min().unwrap_or(0),
                scores: vec![Vec::new(); spec.by.len()],
                n: rows.len(),
                failed: 0,
            };
            for r in rows {
                if !t.ok[r] {
                    l.failed += 1;
                    continue;
                }
                // A NaN reduction of a solved case (no frequency with fewer
                // than two maxima) makes the aggregate null without counting
                // as a failure.
                for (k, o) in spec.by.iter().enumerate() {
                    l.scores[k].push(o.score(t.metric(&o.metric)[r].unwrap_or(f64::NAN)));
                }
            }
            l
        })
        .collect();
    let aggregate = |scores: &[f64]| -> Option<f64> {
        if scores.is_empty() || scores.iter().any(|x| x.is_nan()) {
            return None;
        }
        Some(match spec.agg {
            Agg::Worst => scores.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            Agg::Best => scores.iter().copied().fold(f64::INFINITY, f64::min),
            Agg::Mean => scores.iter().sum::<f64>() / scores.len() as f64,
        })
    };
    // Per group, in order of first appearance.
    let mut groups: Vec<Vec<FieldValue>> = Vec::new();
    for l in &layouts {
        if !groups.contains(&l.per) {
            groups.push(l.per.clone());
        }
    }
    let mut out = Vec::new();
    for g in groups {
        let mut rows: Vec<(Option<Vec<f64>>, &Acc)> = layouts
            .iter()
            .filter(|l| l.per == g)
            .map(|l| {
                let s: Option<Vec<f64>> =
                    if l.failed > 0 { None } else { l.scores.iter().map(|s| aggregate(s)).collect() };
                (s, l)
            })
            .collect();
        rows.sort_by(|(a, la), (b, lb)| {
            let ord = match (a, b) {
                (Some(x), Some(y)) => x
                    .iter()
                    .zip(y)
                    .map(|(p, q)| p.total_cmp(q))
                    .find(|o| o.is_ne())
                    .unwrap_or(std::cmp::Ordering::Equal),
                (Some(_), None) => std::cmp::Ordering::Less,
                (None, Some(_)) => std::cmp::Ordering::Greater,
                (None, None) => std::cmp::Ordering::Equal,
            };
            ord.then(la.first.cmp(&lb.first))
        });
        let scored: Vec<&Vec<f64>> = rows.iter().filter_map(|(s, _)| s.as_ref()).collect();
        for (i, (s, l)) in rows.iter().enumerate() {
            let pareto = s.as_ref().is_some_and(|s| !scored.iter().any(|o| dominates(o, s)));
            out.push(Ranked {
                per: spec.per.iter().cloned().zip(g.iter().cloned()).collect(),
                rank: i + 1,
                layout: spec.group.iter().cloned().zip(l.layout.iter().cloned()).collect(),
                objectives: match s {
                    Some(s) => spec.by.iter().zip(s).map(|(o, v)| Some(o.value(*v))).collect(),
                    None => vec![None; spec.by.len()],
                },
                n_cases: l.n,
                n_failed: l.failed,
                pareto,
                first_case: l.first,
            });
        }
    }
    out
}

/// The study's axes (swept and signed fields) from `study.json`.
pub fn study_axes(dir: &Path) -> anyhow::Result<Vec<String>> {
    let path = dir.join("study.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read `{}`: give a study's results folder", path.display()))?;
    let v: Value = serde_json::from_str(&text).with_context(|| format!("`{}` is not JSON", path.display()))?;
    Ok(recorded_axes(&v))
}

/// The ranking as JSON objects, best first.
pub fn to_json(ranked: &[Ranked], spec: &Spec) -> Value {
    Value::Array(
        ranked
            .iter()
            .map(|r| {
                let mut o = Map::new();
                o.insert("rank".into(), json!(r.rank));
                for (a, v) in r.per.iter().chain(&r.layout) {
                    o.insert(a.clone(), json!(v));
                }
                for (obj, v) in spec.by.iter().zip(&r.objectives) {
                    o.insert(obj.column(spec.agg), json!(v));
                }
                o.insert("n_cases".into(), json!(r.n_cases));
                o.insert("n_failed".into(), json!(r.n_failed));
                o.insert("pareto".into(), json!(r.pareto));
                Value::Object(o)
            })
            .collect(),
    )
}

/// The ranking as an aligned table, angles in mrad.
pub fn to_table(ranked: &[Ranked], spec: &Spec) -> String {
    let mut header: Vec<String> = vec!["rank".into()];
    header.extend(spec.per.iter().cloned());
    header.extend(spec.group.iter().cloned());
    for o in &spec.by {
        let (_, unit) = o.display();
        // The value shown is the metric's (|m| for a magnitude), so the
        // header names it so; a maximised one says it is.
        let shown = if o.magnitude { format!("|{}|", o.metric) } else { o.metric.clone() };
        let goal = if o.maximise { ", maximised" } else { "" };
        header.push(format!("{} {shown} ({unit}{goal})", spec.agg.name()));
    }
    header.extend(["cases", "failed", "pareto"].map(String::from));
    let mut rows = vec![header];
    for r in ranked {
        let mut row = vec![r.rank.to_string()];
        row.extend(r.per.iter().chain(&r.layout).map(|(_, v)| v.to_string().trim_matches('"').to_string()));
        for (o, v) in spec.by.iter().zip(&r.objectives) {
            let (f, _) = o.display();
            row.push(v.map(|x| format!("{:.4}", x * f)).unwrap_or_else(|| "null".into()));
        }
        row.push(r.n_cases.to_string());
        row.push(r.n_failed.to_string());
        row.push(if r.pareto { "yes".into() } else { "".into() });
        rows.push(row);
    }
    crate::table::aligned(&rows)
}

/// Ranks a results folder and writes `ranking.parquet` beside its cases.
pub fn rank_dir(dir: &Path, spec: &Spec) -> anyhow::Result<Vec<Ranked>> {
    let cases_path = dir.join("cases.parquet");
    let df = read(&cases_path)?;
    let mut axes = spec.group.clone();
    axes.extend(spec.per.iter().cloned());
    let metrics: Vec<String> = spec.by.iter().map(|o| o.metric.clone()).collect();
    let table = CasesTable::from_frame(&df, &axes, &metrics)?;
    let ranked = rank(&table, spec);
    let how = json!({
        "group": spec.group, "per": spec.per, "agg": spec.agg.name(),
        "by": spec.by.iter().map(|o| o.to_string()).collect::<Vec<_>>(),
    });
    let meta = derived_metadata(&cases_path, "ranking", vec![("backlash.ranking".into(), how.to_string())])?;
    let columns: Vec<String> = spec.by.iter().map(|o| o.column(spec.agg)).collect();
    write_ranking(&dir.join("ranking.parquet"), &ranked, &columns, meta)?;
    Ok(ranked)
}

/// Writes `ranking.parquet`: the `per` axes, `rank`, the layout axes, one
/// column per objective (`<agg>_<metric>`, SI, null when a layout has failed
/// cases), `n_cases`, `n_failed`, `pareto`.
pub fn write_ranking(
    dest: &Path,
    ranked: &[Ranked],
    objective_columns: &[String],
    meta: Vec<(String, String)>,
) -> anyhow::Result<()> {
    let mut cols = Vec::new();
    let first = ranked.first();
    for (i, (name, _)) in first.map(|r| r.per.as_slice()).unwrap_or(&[]).iter().enumerate() {
        cols.push(value_column(name, ranked.iter().map(|r| &r.per[i].1).collect()));
    }
    cols.push(Column::new("rank".into(), ranked.iter().map(|r| r.rank as u32).collect::<Vec<u32>>()));
    for (i, (name, _)) in first.map(|r| r.layout.as_slice()).unwrap_or(&[]).iter().enumerate() {
        cols.push(value_column(name, ranked.iter().map(|r| &r.layout[i].1).collect()));
    }
    for (k, name) in objective_columns.iter().enumerate() {
        cols.push(Column::new(
            name.as_str().into(),
            ranked.iter().map(|r| r.objectives[k]).collect::<Vec<Option<f64>>>(),
        ));
    }
    cols.push(Column::new("n_cases".into(), ranked.iter().map(|r| r.n_cases as u64).collect::<Vec<u64>>()));
    cols.push(Column::new("n_failed".into(), ranked.iter().map(|r| r.n_failed as u64).collect::<Vec<u64>>()));
    cols.push(Column::new("pareto".into(), ranked.iter().map(|r| r.pareto).collect::<Vec<bool>>()));
    let df = DataFrame::new(ranked.len(), cols)?;
    let mut t = TableWriter::create(dest, meta)?;
    t.write(&df)?;
    t.finish(df)?;
    Ok(())
}
