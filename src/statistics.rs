//! `backlash stats`: the spread of result metrics over a study's cases (a
//! tolerance sample, typically): moments, quantiles, and how often a limit
//! is broken, with a Wilson interval. From the cases table alone.

use std::path::Path;

use anyhow::bail;
use polars::prelude::{Column, DataFrame};
use serde_json::{json, Map, Value};

use crate::analysis::stats::{quantile_sorted, sd_interval, summary, wilson, PE_PER_SD};
use crate::analysis::z_value;
use crate::error::InputError;
use crate::gun::field::{Field, FieldKey, FieldValue};
use crate::output::parquet::{
    axis_column, derived_metadata, f64_column, ids_and_status, read, value_column, TableWriter,
};
use crate::results;
use crate::table::group_rows;

/// A limit a metric must keep, e.g. `abs_max<=2e-3` or `|gamma_exit|<1e-3`.
#[derive(Debug, Clone, PartialEq)]
pub struct Limit {
    pub metric: String,
    /// Compare the magnitude (`|m|`).
    pub magnitude: bool,
    pub op: Op,
    pub value: f64,
    /// As written.
    pub text: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    Le,
    Lt,
    Ge,
    Gt,
}

/// The units a limit may be written in, with their factor to SI, by the
/// SI unit of the metric.
const LIMIT_UNITS: [(&str, &[(&str, f64)]); 5] = [
    ("rad", &[("rad", 1.0), ("mrad", 1e-3), ("µrad", 1e-6), ("urad", 1e-6)]),
    ("rad/s", &[("rad/s", 1.0), ("mrad/s", 1e-3)]),
    ("s", &[("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("us", 1e-6)]),
    ("m", &[("m", 1.0), ("mm", 1e-3), ("cm", 1e-2)]),
    ("Hz", &[("Hz", 1.0)]),
];

/// The SI unit of a result column (what a plain number in a limit is in).
fn si_unit(metric: &str) -> &'static str {
    match crate::results::display(metric).1 {
        "mrad" => "rad",
        "mrad/s" => "rad/s",
        "m/s" => "m/s",
        other => other,
    }
}

/// A limit's value in SI units: a plain number (SI), or a number with a
/// unit of the metric's kind (`2mrad`, `1.5e-3rad`, `30ms`).
fn limit_value(metric: &str, text: &str) -> Result<f64, String> {
    // The longest prefix that is a number; the rest is the unit.
    let cut = text
        .char_indices()
        .map(|(i, _)| i)
        .chain([text.len()])
        .rev()
        .find(|&i| i > 0 && text[..i].parse::<f64>().is_ok())
        .unwrap_or(0);
    let (number, unit) = text.split_at(cut);
    let x: f64 =
        number.parse().ok().filter(|v: &f64| v.is_finite()).ok_or_else(|| format!("`{text}` is not a number"))?;
    if unit.is_empty() {
        return Ok(x);
    }
    let si = si_unit(metric);
    match LIMIT_UNITS.iter().find(|(k, _)| *k == si) {
        Some((_, units)) => match units.iter().find(|(u, _)| *u == unit) {
            Some((_, f)) => Ok(x * f),
            None => Err(format!(
                "`{unit}` is not a unit of {metric}, which is in {si}; use {}",
                units.iter().map(|(u, _)| *u).collect::<Vec<_>>().join(", ")
            )),
        },
        None => Err(format!("{metric} takes a plain number ({})", if si.is_empty() { "it has no unit" } else { si })),
    }
}

impl Limit {
    /// The limit as the axis of `metric` shows it (`abs_max ≤ 2 mrad`).
    pub fn label(&self) -> String {
        let (f, unit) = crate::results::display(&self.metric);
        let op = match self.op {
            Op::Le => "≤",
            Op::Lt => "<",
            Op::Ge => "≥",
            Op::Gt => ">",
        };
        let m = if self.magnitude { format!("|{}|", self.metric) } else { self.metric.clone() };
        let v = results::number(self.value * f);
        if unit.is_empty() {
            format!("{m} {op} {v}")
        } else {
            format!("{m} {op} {v} {unit}")
        }
    }

    pub fn parse(s: &str) -> anyhow::Result<Limit> {
        let text: String = s.chars().filter(|c| !c.is_whitespace()).collect();
        let form = "write it as METRIC<=VALUE (or <, >=, >), e.g. 'abs_max<=2e-3' (SI units: angles in rad) \
                    or with a unit, 'abs_max<=2mrad'";
        let (at, op, len) =
            ["<=", ">=", "<", ">"].iter().find_map(|o| text.find(o).map(|i| (i, *o, o.len()))).ok_or_else(|| {
                let hint = if text.contains('=') { " (`=` alone is not one: use <= or >=)" } else { "" };
                InputError(format!("--limit `{s}` has no comparison{hint}; {form}"))
            })?;
        let (lhs, rhs) = (&text[..at], &text[at + len..]);
        // An operator written backwards (`=<`, `=>`) or a lone `=`.
        if lhs.ends_with('=') || rhs.starts_with('=') {
            return Err(InputError(format!("--limit `{s}`: the comparison must be one of <=, <, >=, >; {form}")).into());
        }
        let (magnitude, metric) = match lhs.strip_prefix('|').and_then(|r| r.strip_suffix('|')) {
            Some(m) => (true, m),
            None => (false, lhs),
        };
        results::check_metric(metric).map_err(|e| InputError(format!("--limit `{s}`: {e}")))?;
        let value = limit_value(metric, rhs).map_err(|why| InputError(format!("--limit `{s}`: {why}; {form}")))?;
        let op = match op {
            "<=" => Op::Le,
            "<" => Op::Lt,
            ">=" => Op::Ge,
            _ => Op::Gt,
        };
        Ok(Limit { metric: metric.to_string(), magnitude, op, value, text })
    }

    /// Whether `x` keeps the limit.
    pub fn holds(&self, x: f64) -> bool {
        let x = if self.magnitude { x.abs() } else { x };
        match self.op {
            Op::Le => x <= self.value,
            Op::Lt => x < self.value,
            Op::Ge => x >= self.value,
            Op::Gt => x > self.value,
        }
    }
}

/// What to summarise.
#[derive(Debug, Clone)]
pub struct Options {
    pub metrics: Vec<String>,
    /// Default: for a sampled study, every grid and zip axis; for a study
    /// without a sample, its option axes (`bore_moment`,
    /// `projectile_inertia`, `recoil.model`), the numeric axes pooled.
    pub per: Option<Vec<String>>,
    pub quantiles: Vec<f64>,
    pub limits: Vec<Limit>,
    /// Of the intervals (σ, PE and the limit-break shares; default 0.95).
    pub confidence: f64,
    /// A range R (m): the angle metrics' σ and PE also as σ·R and PE·R.
    pub range: Option<f64>,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            metrics: vec!["abs_max".into(), "gamma_exit".into()],
            per: None,
            quantiles: vec![0.01, 0.05, 0.5, 0.95, 0.99],
            limits: Vec::new(),
            confidence: 0.95,
            range: None,
        }
    }
}

/// The dispersion of one metric: σ (n − 1) and the probable error
/// PE = Φ⁻¹(0.75)·σ, each with its chi-square interval at the summary's
/// confidence, and both times the range for an angle metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dispersion {
    pub sd_lo: f64,
    pub sd_hi: f64,
    pub pe: f64,
    pub pe_lo: f64,
    pub pe_hi: f64,
    /// σ·R and PE·R (m), for an angle metric with a range.
    pub sd_at_range: Option<f64>,
    pub pe_at_range: Option<f64>,
}

impl Dispersion {
    fn of(sd: f64, n: usize, confidence: f64, range: Option<f64>) -> Dispersion {
        let (sd_lo, sd_hi) = sd_interval(sd, n, confidence);
        Dispersion {
            sd_lo,
            sd_hi,
            pe: PE_PER_SD * sd,
            pe_lo: PE_PER_SD * sd_lo,
            pe_hi: PE_PER_SD * sd_hi,
            sd_at_range: range.map(|r| sd * r),
            pe_at_range: range.map(|r| PE_PER_SD * sd * r),
        }
    }
}

/// A limit's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Breaks {
    pub limit: String,
    pub n_break: usize,
    pub fraction: f64,
    /// 95 % Wilson interval of the fraction.
    pub lo: f64,
    pub hi: f64,
}

/// One metric over one combination of the `per` axes.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub per: Vec<(String, FieldValue)>,
    pub metric: String,
    /// Solved cases with a value; failed cases are counted apart.
    pub n: usize,
    pub n_failed: usize,
    pub mean: f64,
    pub sd: f64,
    pub min: f64,
    pub max: f64,
    pub quantiles: Vec<f64>,
    pub dispersion: Dispersion,
    pub breaks: Option<Breaks>,
}

/// The whole summary, with the ascending values behind each row (for the
/// figure).
#[derive(Debug, Clone)]
pub struct Summary {
    pub per: Vec<String>,
    pub quantiles: Vec<f64>,
    pub confidence: f64,
    /// The range the at-range figures are for, m.
    pub range: Option<f64>,
    pub rows: Vec<Row>,
    /// Per row: the sorted values.
    pub values: Vec<Vec<f64>>,
    /// The study's axes pooled into each row by the default `--per`.
    pub pooled: Vec<String>,
    /// Which rows the spread is computed from, when not every case's: a
    /// Saltelli design's A and B rows.
    pub rows_used: Option<String>,
    /// Cautions for the reader (a Morris design is not a random sample).
    pub notes: Vec<String>,
}

/// `q2.5` for 0.025: the percent, shortest form.
pub fn quantile_column(q: f64) -> String {
    let p = format!("{:.10}", q * 100.0);
    let p = p.trim_end_matches('0').trim_end_matches('.');
    format!("q{p}")
}

pub fn summarize_dir(dir: &Path, opts: &Options) -> anyhow::Result<Summary> {
    let study = results::study_json(dir)?;
    let axes = results::axis_columns(&study, &["grid", "zip", "sign"]);
    let sampled = study.get("sample").is_some_and(|s| !s.is_null());
    let (per, pooled) = match &opts.per {
        Some(per) => (per.clone(), Vec::new()),
        None if sampled => (results::axis_columns(&study, &["grid", "zip"]), Vec::new()),
        // A grid without a sample: one row per case would be no spread at
        // all, so only the option axes split and the numeric ones pool.
        None => axes.iter().cloned().partition(|a| Field::resolve(a).is_some_and(|f| !f.is_numeric())),
    };
    results::check_per(&per, &axes)?;
    let mut metrics = opts.metrics.clone();
    for l in &opts.limits {
        if !metrics.contains(&l.metric) {
            metrics.push(l.metric.clone());
        }
    }
    if metrics.is_empty() {
        bail!(InputError("--metric needs at least one metric".into()));
    }
    for m in &metrics {
        results::check_metric(m)?;
    }
    for &q in &opts.quantiles {
        if !(0.0..=1.0).contains(&q) {
            bail!(InputError(format!("--quantiles takes values in [0, 1] (0.05 for the 5th percentile), got {q}")));
        }
    }
    if !(opts.confidence > 0.0 && opts.confidence < 1.0) {
        bail!(InputError(format!("--confidence takes a level in (0, 1) (0.95 for 95 %), got {}", opts.confidence)));
    }
    if let Some(r) = opts.range {
        if !(r > 0.0 && r.is_finite()) {
            bail!(InputError(format!("--range takes the range in metres, > 0 (10 km is 10000), got {r}")));
        }
    }
    let df = read(&dir.join("cases.parquet"))?;
    let design = study["sample"]["design"].as_str().unwrap_or("");
    let (used, rows_used, notes) = sample_rows(&df, design)?;
    let mut s = summarize(&df, used, &per, &metrics, opts)?;
    s.pooled = pooled;
    s.rows_used = rows_used;
    s.notes = notes;
    Ok(s)
}

/// The rows that form a random sample of the design's law: a Saltelli
/// design's A and B rows (its AB and BA rows each copy all but one column of
/// them, so they are not independent draws); every row otherwise. With the
/// description of the choice and any caution.
fn sample_rows(df: &DataFrame, design: &str) -> anyhow::Result<(Vec<usize>, Option<String>, Vec<String>)> {
    let all: Vec<usize> = (0..df.height()).collect();
    match design {
        "saltelli" => {
            let roles = axis_column(df, "sample_role")?;
            let used: Vec<usize> =
                all.into_iter().filter(|&r| matches!(&roles[r], FieldValue::Str(s) if s == "A" || s == "B")).collect();
            let how = format!(
                "the A and B rows of the Saltelli design ({} of {} cases): its AB and BA rows share all but one \
                 column with them and are not a random sample",
                used.len(),
                df.height()
            );
            Ok((used, Some(how), Vec::new()))
        }
        "morris" => Ok((
            all,
            None,
            vec!["a Morris design's trajectories are not a random sample: its quantiles, intervals and \
                  shares describe the trajectory points, not the parameters' law (use a random, lhs or sobol \
                  sample for the spread)"
                .into()],
        )),
        _ => Ok((all, None, Vec::new())),
    }
}

fn summarize(
    df: &DataFrame,
    used: Vec<usize>,
    per: &[String],
    metrics: &[String],
    opts: &Options,
) -> anyhow::Result<Summary> {
    let (_, ok) = ids_and_status(df)?;
    let per_cols: Vec<Vec<FieldValue>> = per.iter().map(|a| axis_column(df, a)).collect::<anyhow::Result<_>>()?;
    let z = z_value(opts.confidence);
    let mut out = Summary {
        per: per.to_vec(),
        quantiles: opts.quantiles.clone(),
        confidence: opts.confidence,
        range: opts.range,
        rows: Vec::new(),
        values: Vec::new(),
        pooled: Vec::new(),
        rows_used: None,
        notes: Vec::new(),
    };
    let groups = group_rows(used, |r| per_cols.iter().map(|c| c[r].key()).collect::<Vec<FieldKey>>());
    // Each metric's column read once, not once per combination.
    let columns: Vec<Vec<Option<f64>>> = metrics.iter().map(|m| f64_column(df, m)).collect::<anyhow::Result<_>>()?;
    for rows in groups {
        let per_values: Vec<(String, FieldValue)> =
            per.iter().zip(&per_cols).map(|(a, c)| (a.clone(), c[rows[0]].clone())).collect();
        for (metric, col) in metrics.iter().zip(&columns) {
            let n_failed = rows.iter().filter(|&&r| !ok[r]).count();
            // A solved case without the metric (no frequency with fewer than
            // two maxima) is neither counted nor failed.
            let mut xs: Vec<f64> =
                rows.iter().filter(|&&r| ok[r]).filter_map(|&r| col[r]).filter(|x| x.is_finite()).collect();
            xs.sort_by(f64::total_cmp);
            let s = summary(&xs);
            let quantiles: Vec<f64> = opts.quantiles.iter().map(|&q| quantile_sorted(&xs, q)).collect();
            // The at-range figures for the angles (shown in mrad) only.
            let range = opts.range.filter(|_| results::display(metric).1 == "mrad");
            let dispersion = Dispersion::of(s.sd, s.n, opts.confidence, range);
            let base = Row {
                per: per_values.clone(),
                metric: metric.clone(),
                n: s.n,
                n_failed,
                mean: s.mean,
                sd: s.sd,
                min: s.min,
                max: s.max,
                quantiles,
                dispersion,
                breaks: None,
            };
            let limits: Vec<&Limit> = opts.limits.iter().filter(|l| l.metric == *metric).collect();
            if !opts.metrics.contains(metric) && limits.is_empty() {
                continue;
            }
            if limits.is_empty() {
                out.rows.push(base);
                out.values.push(xs);
                continue;
            }
            for l in limits {
                let k = xs.iter().filter(|&&x| !l.holds(x)).count();
                let (lo, hi) = wilson(k, xs.len(), z);
                let fraction = if xs.is_empty() { f64::NAN } else { k as f64 / xs.len() as f64 };
                out.rows.push(Row {
                    breaks: Some(Breaks { limit: l.text.clone(), n_break: k, fraction, lo, hi }),
                    ..base.clone()
                });
                out.values.push(xs.clone());
            }
        }
    }
    Ok(out)
}

fn nullable(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// `stats.parquet`: the per axes, `metric`, `n`, `n_failed`, `mean`, `sd`,
/// `min`, `max`, one `q…` column per quantile, and `limit`, `n_break`,
/// `break_fraction`, `break_lo`, `break_hi` (null for a row without limit).
pub fn frame(s: &Summary) -> anyhow::Result<DataFrame> {
    let rows = &s.rows;
    let mut cols: Vec<Column> = s
        .per
        .iter()
        .enumerate()
        .map(|(i, name)| value_column(name, rows.iter().map(|r| &r.per[i].1).collect()))
        .collect();
    cols.push(Column::new("metric".into(), rows.iter().map(|r| r.metric.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new("n".into(), rows.iter().map(|r| r.n as u64).collect::<Vec<u64>>()));
    cols.push(Column::new("n_failed".into(), rows.iter().map(|r| r.n_failed as u64).collect::<Vec<u64>>()));
    for (name, get) in
        [("mean", (|r: &Row| r.mean) as fn(&Row) -> f64), ("sd", |r| r.sd), ("min", |r| r.min), ("max", |r| r.max)]
    {
        cols.push(Column::new(name.into(), rows.iter().map(|r| nullable(get(r))).collect::<Vec<_>>()));
    }
    for (k, &q) in s.quantiles.iter().enumerate() {
        cols.push(Column::new(
            quantile_column(q).as_str().into(),
            rows.iter().map(|r| nullable(r.quantiles[k])).collect::<Vec<_>>(),
        ));
    }
    for (name, get) in dispersion_columns(s.range.is_some()) {
        cols.push(Column::new(
            name.into(),
            rows.iter().map(|r| get(&r.dispersion).and_then(nullable)).collect::<Vec<_>>(),
        ));
    }
    fn b(r: &Row) -> Option<&Breaks> {
        r.breaks.as_ref()
    }
    cols.push(Column::new("limit".into(), rows.iter().map(|r| b(r).map(|b| b.limit.as_str())).collect::<Vec<_>>()));
    cols.push(Column::new("n_break".into(), rows.iter().map(|r| b(r).map(|b| b.n_break as u64)).collect::<Vec<_>>()));
    for (name, get) in [
        ("break_fraction", (|b: &Breaks| b.fraction) as fn(&Breaks) -> f64),
        ("break_lo", |b| b.lo),
        ("break_hi", |b| b.hi),
    ] {
        cols.push(Column::new(
            name.into(),
            rows.iter().map(|r| b(r).and_then(|b| nullable(get(b)))).collect::<Vec<_>>(),
        ));
    }
    Ok(DataFrame::new(rows.len(), cols)?)
}

/// The dispersion columns, in table order: `sd_lo`, `sd_hi`, `pe`, `pe_lo`,
/// `pe_hi`, and with a range `sd_at_range`, `pe_at_range` (m; null for a
/// metric that is no angle).
#[allow(clippy::type_complexity)]
fn dispersion_columns(range: bool) -> Vec<(&'static str, fn(&Dispersion) -> Option<f64>)> {
    let mut c: Vec<(&'static str, fn(&Dispersion) -> Option<f64>)> = vec![
        ("sd_lo", |d| Some(d.sd_lo)),
        ("sd_hi", |d| Some(d.sd_hi)),
        ("pe", |d| Some(d.pe)),
        ("pe_lo", |d| Some(d.pe_lo)),
        ("pe_hi", |d| Some(d.pe_hi)),
    ];
    if range {
        c.push(("sd_at_range", |d| d.sd_at_range));
        c.push(("pe_at_range", |d| d.pe_at_range));
    }
    c
}

/// Writes `stats.parquet` beside the cases table.
pub fn write(dir: &Path, s: &Summary) -> anyhow::Result<()> {
    let how = json!({"per": s.per, "pooled": s.pooled, "rows": s.rows_used, "quantiles": s.quantiles,
        "confidence": s.confidence, "range": s.range})
    .to_string();
    let meta = derived_metadata(&dir.join("cases.parquet"), "stats", vec![("backlash.stats".into(), how)])?;
    let df = frame(s)?;
    let mut t = TableWriter::create(&dir.join("stats.parquet"), meta)?;
    t.write(&df)?;
    t.finish(df)?;
    Ok(())
}

/// The rows as JSON objects, SI units (the parquet columns).
pub fn to_json(s: &Summary) -> Value {
    let f = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    Value::Array(
        s.rows
            .iter()
            .map(|r| {
                let mut o = Map::new();
                for (k, v) in &r.per {
                    o.insert(k.clone(), json!(v));
                }
                o.insert("metric".into(), json!(r.metric));
                o.insert("n".into(), json!(r.n));
                o.insert("n_failed".into(), json!(r.n_failed));
                for (k, x) in [("mean", r.mean), ("sd", r.sd), ("min", r.min), ("max", r.max)] {
                    o.insert(k.into(), f(x));
                }
                for (q, x) in s.quantiles.iter().zip(&r.quantiles) {
                    o.insert(quantile_column(*q), f(*x));
                }
                for (name, get) in dispersion_columns(s.range.is_some()) {
                    o.insert(name.into(), get(&r.dispersion).map_or(Value::Null, f));
                }
                if let Some(b) = &r.breaks {
                    o.insert("limit".into(), json!(b.limit));
                    o.insert("n_break".into(), json!(b.n_break));
                    o.insert("break_fraction".into(), f(b.fraction));
                    o.insert("break_lo".into(), f(b.lo));
                    o.insert("break_hi".into(), f(b.hi));
                }
                Value::Object(o)
            })
            .collect(),
    )
}

/// What a reader of the rows should know: the axes pooled, the rows used,
/// cautions. One line each.
pub fn notes(s: &Summary) -> Vec<String> {
    let mut out = Vec::new();
    if !s.pooled.is_empty() {
        out.push(format!(
            "pooled over {} (a study without a sample: each row is the spread over its grid; --per {} splits it)",
            s.pooled.join(", "),
            s.pooled[0]
        ));
    }
    if let Some(how) = &s.rows_used {
        out.push(format!("the spread uses {how}"));
    }
    out.extend(s.notes.iter().cloned());
    out
}

/// The summary as an aligned table, in display units (angles in mrad).
pub fn to_table(s: &Summary) -> String {
    let mut header: Vec<String> = s.per.clone();
    header.extend(["metric", "unit", "n", "failed", "mean", "sd"].map(String::from));
    header.push(format!("sd {:.0} % CI", 100.0 * s.confidence));
    header.push("pe".into());
    header.push("min".into());
    header.extend(s.quantiles.iter().map(|&q| quantile_column(q)));
    header.push("max".into());
    if let Some(r) = s.range {
        header.push(format!("sd at {} m (m)", r));
        header.push(format!("pe at {} m (m)", r));
    }
    let has_limits = s.rows.iter().any(|r| r.breaks.is_some());
    if has_limits {
        header.extend(["limit", "broken", "share (95 % CI)"].map(String::from));
    }
    let mut rows = vec![header];
    for r in &s.rows {
        let (f, unit) = results::display(&r.metric);
        let num = |x: f64| if x.is_finite() { format!("{:.5}", x * f) } else { "null".into() };
        let mut row: Vec<String> = r.per.iter().map(|(_, v)| v.to_string().trim_matches('"').to_string()).collect();
        row.extend([r.metric.clone(), unit.to_string(), r.n.to_string(), r.n_failed.to_string()]);
        let d = &r.dispersion;
        row.extend([num(r.mean), num(r.sd), format!("{}–{}", num(d.sd_lo), num(d.sd_hi)), num(d.pe), num(r.min)]);
        row.extend(r.quantiles.iter().map(|&x| num(x)));
        row.push(num(r.max));
        if s.range.is_some() {
            let m = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:.4}"));
            row.extend([m(d.sd_at_range), m(d.pe_at_range)]);
        }
        if has_limits {
            match &r.breaks {
                Some(b) => row.extend([
                    b.limit.clone(),
                    b.n_break.to_string(),
                    format!("{:.4} ({:.4}–{:.4})", b.fraction, b.lo, b.hi),
                ]),
                None => row.extend([String::new(), String::new(), String::new()]),
            }
        }
        rows.push(row);
    }
    crate::table::aligned(&rows)
}
