//! Judging a study's expectations from its cases table. Works on the table
//! alone (as read back from `cases.parquet`), never on the engine.

use std::collections::BTreeMap;

use std::path::Path;

use polars::prelude::{Column, DataFrame};

use crate::gun::field::FieldValue;
use crate::output::parquet::{axis_column, f64_column, ids_and_status, Metadata, TableWriter};
use crate::reductions::sign;
use crate::study::claims::{Aggregate, Check, Claim, Cond, Op};
use crate::study::spec::Agg;
use crate::study::ColumnDef;
use crate::table::group_rows;

/// The columns of a cases table that claims read.
#[derive(Debug, Clone)]
pub struct Table {
    pub n: usize,
    axes: Vec<(String, Vec<FieldValue>)>,
    signs: Vec<(String, Vec<FieldValue>)>,
    metrics: BTreeMap<String, Vec<f64>>,
    ok: Vec<bool>,
}

/// One verdict: a claim under one combination of its `per` axes.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    pub id: String,
    pub claim: String,
    pub per: Vec<(String, FieldValue)>,
    pub holds: bool,
    /// What was compared, bounded for printing: long sequences elided and,
    /// over many groups, the count that hold with the failing ones.
    pub detail: String,
    /// The same in full (every group, every value), `expectations.parquet`'s.
    pub full_detail: String,
    /// By how much it holds (> 0) or fails (≤ 0), relative: the claim's
    /// tightest part (the smallest step of a monotone claim, the nearer-zero
    /// end, the closest case to the wrong sign, the gap between two
    /// aggregates), each over its own scale; NaN when it cannot be judged.
    pub margin: f64,
    /// Where the margin is set (the step, the end, the case), in words.
    pub margin_at: String,
}

/// A check's margin: the relative size of its tightest part, and where.
#[derive(Debug, Clone)]
struct Margin {
    value: f64,
    at: String,
}

impl Margin {
    fn none() -> Margin {
        Margin { value: f64::INFINITY, at: String::new() }
    }

    /// Keeps the tighter of the two.
    fn min(self, other: Margin) -> Margin {
        if other.value < self.value || self.value.is_nan() {
            other
        } else {
            self
        }
    }
}

/// (b − a) over the larger magnitude: a relative difference in [−2, 2].
fn relative(a: f64, b: f64) -> f64 {
    let scale = a.abs().max(b.abs());
    if scale == 0.0 {
        0.0
    } else {
        (b - a) / scale
    }
}

fn num(v: &FieldValue) -> f64 {
    match v {
        FieldValue::Num(x) => *x,
        FieldValue::Str(_) => f64::NAN,
    }
}

/// A number as the details print it: integers as integers, five
/// significant digits otherwise (positional between 0.01 and 1e5).
fn sig(x: f64) -> String {
    if !x.is_finite() || (x.fract() == 0.0 && x.abs() < 1e5) {
        format!("{x}")
    } else if (1e-2..1e5).contains(&x.abs()) {
        let digits = (4 - x.abs().log10().floor() as i32).max(0) as usize;
        format!("{x:.digits$}")
    } else {
        format!("{x:.4e}")
    }
}

/// Values of one group a printed detail shows before eliding the middle.
const SHOWN_VALUES: usize = 8;
/// Groups a printed detail shows before counting the rest.
const SHOWN_GROUPS: usize = 3;

/// `items` joined, the middle elided past [`SHOWN_VALUES`].
fn bounded(items: &[String]) -> String {
    if items.len() <= SHOWN_VALUES {
        items.join(", ")
    } else {
        format!("{}, … {} values in all …, {}", items[..3].join(", "), items.len(), items[items.len() - 2..].join(", "))
    }
}

/// One group's part of a detail: whether it holds, in full and bounded.
struct Part {
    ok: bool,
    full: String,
    short: String,
}

/// The parts of a check over its groups, in full and bounded: beyond a few
/// groups, how many hold and the failing ones (or the first and last).
fn parts_detail(parts: &[Part]) -> (String, String) {
    let full = parts.iter().map(|p| p.full.as_str()).collect::<Vec<_>>().join("; ");
    if parts.len() <= SHOWN_GROUPS + 1 {
        return (parts.iter().map(|p| p.short.as_str()).collect::<Vec<_>>().join("; "), full);
    }
    let holding = parts.iter().filter(|p| p.ok).count();
    let failing: Vec<&str> = parts.iter().filter(|p| !p.ok).map(|p| p.short.as_str()).collect();
    let shown = if failing.is_empty() {
        format!("first and last: {}; {}", parts[0].short, parts[parts.len() - 1].short)
    } else if failing.len() > SHOWN_GROUPS {
        format!("the first {SHOWN_GROUPS} failing: {}", failing[..SHOWN_GROUPS].join("; "))
    } else {
        format!("failing: {}", failing.join("; "))
    };
    (format!("{holding} of {} groups hold; {shown} (every group in expectations.parquet)", parts.len()), full)
}

/// A metric's value as the tables show it: in its display unit (angles in
/// mrad), the unit written.
fn shown_value(metric: &str, x: f64) -> String {
    let (f, unit) = crate::results::display(metric);
    if unit.is_empty() {
        sig(x * f)
    } else {
        format!("{} {unit}", sig(x * f))
    }
}

fn cases(n: usize) -> String {
    format!("{n} case{}", if n == 1 { "" } else { "s" })
}

impl Table {
    /// Reads the axis columns, every reduction column and `status`.
    pub fn from_frame(df: &DataFrame, axes: &[String]) -> anyhow::Result<Table> {
        let mut axis_cols = Vec::new();
        for a in axes {
            axis_cols.push((a.clone(), axis_column(df, a)?));
        }
        // The sign columns (`e_sign`), which `per` and `where` may name;
        // not axes a relation holds fixed.
        let mut signs = Vec::new();
        for c in df.get_column_names() {
            if c.ends_with("_sign") && !axes.iter().any(|a| a == c.as_str()) {
                signs.push((c.to_string(), axis_column(df, c)?));
            }
        }
        let mut metrics = BTreeMap::new();
        for name in crate::reductions::Reductions::COLUMNS {
            metrics
                .insert(name.to_string(), f64_column(df, name)?.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect());
        }
        let (_, ok) = ids_and_status(df)?;
        Ok(Table { n: df.height(), axes: axis_cols, signs, metrics, ok })
    }

    fn axis(&self, name: &str) -> &[FieldValue] {
        &self.axes.iter().chain(&self.signs).find(|(a, _)| a == name).expect("claims name study axes").1
    }

    fn metric(&self, name: &str) -> &[f64] {
        &self.metrics[name]
    }

    /// Rows grouped by the values of `keys`, groups in order of first row.
    fn group(&self, rows: &[usize], keys: &[String]) -> Vec<(Vec<FieldValue>, Vec<usize>)> {
        let values = |r: usize| -> Vec<FieldValue> { keys.iter().map(|k| self.axis(k)[r].clone()).collect() };
        group_rows(rows.iter().copied(), |r| values(r).iter().map(FieldValue::key).collect::<Vec<_>>())
            .into_iter()
            .map(|g| (values(g[0]), g))
            .collect()
    }

    fn passes(&self, r: usize, filter: &[Cond]) -> bool {
        filter.iter().all(|c| match c {
            Cond::Cmp { axis, op, value } => {
                let v = &self.axis(axis)[r];
                match (v, value) {
                    (FieldValue::Str(a), FieldValue::Str(b)) => match op {
                        Op::Eq => a == b,
                        Op::Ne => a != b,
                        _ => false,
                    },
                    _ => {
                        let (a, b) = (num(v), num(value));
                        match op {
                            Op::Eq => a == b,
                            Op::Ne => a != b,
                            Op::Gt => a > b,
                            Op::Ge => a >= b,
                            Op::Lt => a < b,
                            Op::Le => a <= b,
                        }
                    }
                }
            }
            Cond::SameSign(a, b) => sign(num(&self.axis(a)[r])) == sign(num(&self.axis(b)[r])),
            Cond::OppositeSign(a, b) => sign(num(&self.axis(a)[r])) == -sign(num(&self.axis(b)[r])),
        })
    }

    fn others(&self, not: &[&str]) -> Vec<String> {
        self.axes.iter().map(|(a, _)| a.clone()).filter(|a| !not.contains(&a.as_str())).collect()
    }
}

fn describe_key(keys: &[String], values: &[FieldValue]) -> String {
    keys.iter().zip(values).map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

/// (holds, detail bounded, detail in full, margin) of one check over `rows`.
fn judge(t: &Table, check: &Check, rows: &[usize], per: &[String]) -> (bool, String, String, Margin) {
    // Axes fixed by the verdict's own group need not be repeated in its detail.
    let shown = |fixed: &[String], key: &[FieldValue]| {
        let pairs: Vec<(String, FieldValue)> =
            fixed.iter().cloned().zip(key.iter().cloned()).filter(|(a, _)| !per.contains(a)).collect();
        let names: Vec<String> = pairs.iter().map(|p| p.0.clone()).collect();
        let values: Vec<FieldValue> = pairs.into_iter().map(|p| p.1).collect();
        describe_key(&names, &values)
    };
    let prefix = |fixed: &[String], key: &[FieldValue]| {
        let text = shown(fixed, key);
        if text.is_empty() {
            text
        } else {
            format!("[{text}] ")
        }
    };
    match check {
        Check::Monotone { metric, axis, increasing, magnitude } => {
            let fixed = t.others(&[axis]);
            let mut all = true;
            let mut parts = Vec::new();
            let along = |x: f64| if *magnitude { x.abs() } else { x };
            let shown_axis = if *magnitude { format!("|{axis}|") } else { axis.clone() };
            let mut margin = Margin::none();
            for (key, g) in t.group(rows, &fixed) {
                let mut pts: Vec<(f64, f64)> =
                    g.iter().map(|&r| (along(num(&t.axis(axis)[r])), t.metric(metric)[r])).collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                // (Along |axis| two cases of one magnitude and opposite
                // signs tie: strictly monotone cannot hold, said below.)
                let ok = pts.len() >= 2
                    && pts
                        .windows(2)
                        .all(|w| w[1].0 > w[0].0 && if *increasing { w[1].1 > w[0].1 } else { w[1].1 < w[0].1 });
                all &= ok;
                // Each step's relative change in the claimed direction.
                let dir = if *increasing { 1.0 } else { -1.0 };
                for w in pts.windows(2) {
                    let step = if w[1].0 > w[0].0 { dir * relative(w[0].1, w[1].1) } else { 0.0 };
                    let at = format!(
                        "{}{shown_axis} {} → {}",
                        prefix(&fixed, &key),
                        FieldValue::Num(w[0].0),
                        FieldValue::Num(w[1].0)
                    );
                    margin = margin.min(Margin { value: step, at });
                }
                if pts.len() < 2 {
                    margin = margin.min(Margin { value: f64::NAN, at: "fewer than two values".into() });
                }
                let items: Vec<String> = pts
                    .iter()
                    .map(|(x, m)| format!("{shown_axis} = {}: {}", FieldValue::Num(*x), shown_value(metric, *m)))
                    .collect();
                let prefix = prefix(&fixed, &key);
                let tied = pts.windows(2).any(|w| w[1].0 == w[0].0);
                let sign_column = format!("{axis}_sign");
                let why = match (ok, tied) {
                    (true, _) => String::new(),
                    (false, true) if t.signs.iter().any(|(c, _)| *c == sign_column) => format!(
                        " (not strictly monotone: {shown_axis} repeats; split the verdicts with \"per\": [\"{sign_column}\"])"
                    ),
                    (false, true) => format!(" (not strictly monotone: {shown_axis} repeats within the group)"),
                    (false, false) => " (not strictly monotone)".to_string(),
                };
                parts.push(Part {
                    ok,
                    full: format!("{prefix}{metric} {}{why}", items.join(", ")),
                    short: format!("{prefix}{metric} {}{why}", bounded(&items)),
                });
            }
            let word = if *increasing { "increasing" } else { "decreasing" };
            let (short, full) = parts_detail(&parts);
            (all, format!("{word}? {short}"), format!("{word}? {full}"), margin)
        }
        Check::OppositeAtEnds { metric, axis } => {
            let fixed = t.others(&[axis]);
            let mut all = true;
            let mut parts = Vec::new();
            let mut margin = Margin::none();
            for (key, g) in t.group(rows, &fixed) {
                let lo = g.iter().copied().min_by(|&a, &b| num(&t.axis(axis)[a]).total_cmp(&num(&t.axis(axis)[b])));
                let hi = g.iter().copied().max_by(|&a, &b| num(&t.axis(axis)[a]).total_cmp(&num(&t.axis(axis)[b])));
                let (Some(lo), Some(hi)) = (lo, hi) else { continue };
                let (ml, mh) = (t.metric(metric)[lo], t.metric(metric)[hi]);
                let ok = lo != hi && sign(ml) != 0.0 && sign(ml) == -sign(mh);
                all &= ok;
                // The nearer-zero end over the other: how far from a sign
                // change (or, failing, from having one).
                let small = ml.abs().min(mh.abs()) / ml.abs().max(mh.abs()).max(f64::MIN_POSITIVE);
                let value = if ok { small } else { -small };
                margin = margin.min(Margin { value, at: format!("{}the ends of {axis}", prefix(&fixed, &key)) });
                let prefix = prefix(&fixed, &key);
                let text = format!(
                    "{prefix}{metric} = {} at {axis} = {}, {} at {axis} = {}",
                    shown_value(metric, ml),
                    t.axis(axis)[lo],
                    shown_value(metric, mh),
                    t.axis(axis)[hi]
                );
                parts.push(Part { ok, full: text.clone(), short: text });
            }
            let (short, full) = parts_detail(&parts);
            (all, format!("opposite at the ends? {short}"), format!("opposite at the ends? {full}"), margin)
        }
        Check::SignEquals { metric, axis } => {
            let bad: Vec<usize> =
                rows.iter().copied().filter(|&r| sign(t.metric(metric)[r]) != sign(num(&t.axis(axis)[r]))).collect();
            let mut detail =
                format!("sign({metric}) = sign({axis}) in {} of {} cases", rows.len() - bad.len(), rows.len());
            // The case nearest the wrong sign: sign(axis)·metric over the
            // largest |metric|.
            let largest = rows.iter().map(|&r| t.metric(metric)[r].abs()).fold(0.0, f64::max);
            let mut margin = Margin::none();
            for &r in rows {
                let v = sign(num(&t.axis(axis)[r])) * t.metric(metric)[r] / largest.max(f64::MIN_POSITIVE);
                let key = describe_key(&t.others(&[]), &t.axes.iter().map(|(_, v)| v[r].clone()).collect::<Vec<_>>());
                margin = margin.min(Margin { value: v, at: format!("[{key}]") });
            }
            if !bad.is_empty() {
                let shown: Vec<String> = bad
                    .iter()
                    .take(4)
                    .map(|&r| {
                        let key =
                            describe_key(&t.others(&[]), &t.axes.iter().map(|(_, v)| v[r].clone()).collect::<Vec<_>>());
                        format!("[{key}] {metric} = {}", shown_value(metric, t.metric(metric)[r]))
                    })
                    .collect();
                detail.push_str(&format!("; not in {}", shown.join("; ")));
            }
            (bad.is_empty() && !rows.is_empty(), detail.clone(), detail, margin)
        }
        Check::Greater { left, right } => {
            let (l, ld) = aggregate(t, left, rows);
            let (r, rd) = aggregate(t, right, rows);
            let ok = l.is_finite() && r.is_finite() && l > r;
            let margin = Margin { value: relative(r, l), at: "left over right".into() };
            let detail = format!(
                "{ld} = {} {} {rd} = {}",
                shown_value(&left.metric, l),
                if ok { ">" } else { "is not >" },
                shown_value(&right.metric, r)
            );
            (ok, detail.clone(), detail, margin)
        }
    }
}

fn aggregate(t: &Table, a: &Aggregate, rows: &[usize]) -> (f64, String) {
    let vals: Vec<f64> =
        rows.iter().copied().filter(|&r| t.passes(r, &a.filter)).map(|r| t.metric(&a.metric)[r]).collect();
    let v = if vals.is_empty() {
        f64::NAN
    } else {
        let (mn, mx) = vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        match a.agg {
            Agg::Min => mn,
            Agg::Max => mx,
            Agg::Spread => mx - mn,
            Agg::Mean => vals.iter().sum::<f64>() / vals.len() as f64,
        }
    };
    let agg = match a.agg {
        Agg::Min => "min",
        Agg::Max => "max",
        Agg::Spread => "spread (max − min)",
        Agg::Mean => "mean",
    };
    let filter = if a.filter.is_empty() {
        String::new()
    } else {
        format!(" [{}]", a.filter.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "))
    };
    (v, format!("{agg} {}{filter} over {}", a.metric, cases(vals.len())))
}

/// Every claim's verdicts, claims in order, `per` groups in case order.
pub fn evaluate(claims: &[Claim], t: &Table) -> Vec<Verdict> {
    let all: Vec<usize> = (0..t.n).collect();
    let mut out = Vec::new();
    for c in claims {
        for (key, rows) in t.group(&all, &c.per) {
            let failed = rows.iter().filter(|&&r| !t.ok[r]).count();
            let (holds, detail, full_detail, margin) = if failed > 0 {
                let d = format!("cannot judge: {failed} of {} cases failed", rows.len());
                (false, d.clone(), d, Margin { value: f64::NAN, at: String::new() })
            } else {
                let judged: Vec<(bool, String, String, Margin)> =
                    c.checks.iter().map(|ch| judge(t, ch, &rows, &c.per)).collect();
                let holds = judged.iter().all(|j| j.0);
                let margin = judged.iter().map(|j| j.3.clone()).fold(Margin::none(), Margin::min);
                let join = |f: fn(&(bool, String, String, Margin)) -> &str| {
                    judged.iter().map(f).collect::<Vec<_>>().join(" AND ")
                };
                (holds, join(|j| j.1.as_str()), join(|j| j.2.as_str()), margin)
            };
            out.push(Verdict {
                id: c.id.clone(),
                claim: c.claim.clone(),
                per: c.per.iter().cloned().zip(key).collect(),
                holds,
                detail,
                full_detail,
                margin: if margin.value.is_infinite() { f64::NAN } else { margin.value },
                margin_at: margin.at,
            });
        }
    }
    out
}

/// Writes `expectations.parquet`: `id`, `claim`, one column per axis that
/// splits some claim's verdicts (null where a claim does not split by it),
/// `holds`, `detail`, `margin` (relative: > 0 holds by that much, ≤ 0
/// fails by it; null when it cannot be judged) and `margin_at`.
pub fn write_expectations(
    dest: &Path,
    verdicts: &[Verdict],
    axes: &[ColumnDef],
    meta: &Metadata,
) -> anyhow::Result<()> {
    let used: Vec<&ColumnDef> =
        axes.iter().filter(|c| verdicts.iter().any(|v| v.per.iter().any(|(a, _)| *a == c.name))).collect();
    let mut cols = vec![
        Column::new("id".into(), verdicts.iter().map(|v| v.id.as_str()).collect::<Vec<_>>()),
        Column::new("claim".into(), verdicts.iter().map(|v| v.claim.as_str()).collect::<Vec<_>>()),
    ];
    for c in used {
        let get = |v: &Verdict| v.per.iter().find(|(a, _)| *a == c.name).map(|(_, x)| x.clone());
        let col = if c.numeric {
            let xs: Vec<Option<f64>> = verdicts
                .iter()
                .map(|v| match get(v) {
                    Some(FieldValue::Num(x)) => Some(x),
                    _ => None,
                })
                .collect();
            Column::new(c.name.as_str().into(), xs)
        } else {
            let xs: Vec<Option<String>> = verdicts
                .iter()
                .map(|v| match get(v) {
                    Some(FieldValue::Str(s)) => Some(s),
                    _ => None,
                })
                .collect();
            Column::new(c.name.as_str().into(), xs)
        };
        cols.push(col);
    }
    cols.push(Column::new("holds".into(), verdicts.iter().map(|v| v.holds).collect::<Vec<bool>>()));
    cols.push(Column::new("detail".into(), verdicts.iter().map(|v| v.full_detail.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new(
        "margin".into(),
        verdicts.iter().map(|v| v.margin.is_finite().then_some(v.margin)).collect::<Vec<Option<f64>>>(),
    ));
    cols.push(Column::new("margin_at".into(), verdicts.iter().map(|v| v.margin_at.as_str()).collect::<Vec<_>>()));
    let df = DataFrame::new(verdicts.len(), cols)?;
    let mut t = TableWriter::create(dest, meta.pairs("expectations"))?;
    t.write(&df)?;
    t.finish(df)?;
    Ok(())
}
