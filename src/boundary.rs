//! `backlash boundary`: where along one grid axis a result changes, for
//! every combination of the study's other axes. A discrete metric
//! (`initial_direction`) is bracketed by bisection, a continuous one's
//! crossing of a level by Brent's method, each solving new cases on demand
//! until the bracket is narrower than the tolerance. Every crossing in the
//! scanned range is reported, in order; a combination without one gets a
//! row saying so; a failed solve is reported, never bracketed over.

use std::path::Path;

use anyhow::bail;
use polars::prelude::{Column, DataFrame};
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use crate::error::InputError;
use crate::gun::field::FieldValue;
use crate::gun::Gun;
use crate::integrator::roots;
use crate::output::parquet::{value_column, Metadata, TableWriter};
use crate::reductions::{simulate, Reductions};
use crate::study::{AxisKind, Plan};

/// What to search for.
#[derive(Debug, Clone)]
pub struct Options {
    pub axis: String,
    pub metric: String,
    /// The level a continuous metric crosses.
    pub level: Option<f64>,
    /// Bracket width to stop at (default 1e-9 of the axis's span).
    pub tol: Option<f64>,
}

/// One crossing (or its absence) for one combination of the other axes.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The other axes' values (their columns in `cases.parquet`).
    pub others: Vec<(String, FieldValue)>,
    pub axis: String,
    pub metric: String,
    pub level: Option<f64>,
    /// The final bracket; the scanned range when there is no crossing.
    pub lower: Option<f64>,
    pub upper: Option<f64>,
    /// The boundary: the bracket's midpoint (discrete) or the root
    /// (continuous); `None` when there is no crossing.
    pub value: Option<f64>,
    /// The metric at `lower` and `upper`.
    pub left: Option<f64>,
    pub right: Option<f64>,
    /// Cases solved for this row: the combination's scan plus this
    /// crossing's refinement.
    pub n_solves: u64,
    /// Why a solve failed (the row then brackets the failed point).
    pub error: Option<String>,
}

/// Metrics that take whole values: bracketed by bisection.
pub fn is_discrete(metric: &str) -> bool {
    metric == "initial_direction" || metric == "gear_engagements"
}

fn metric_of(r: &Reductions, metric: &str) -> f64 {
    r.values().iter().find(|(n, _)| *n == metric).map(|(_, v)| *v).unwrap_or(f64::NAN)
}

/// The checked search: the axis's index in the plan and its scan values.
struct Search<'a> {
    plan: &'a Plan,
    axis: usize,
    /// (value, position on the axis), ascending.
    scan: Vec<(f64, usize)>,
    metric: String,
    level: Option<f64>,
    tol: f64,
}

impl Search<'_> {
    /// Solves the gun at axis positions `idx` with the axis at `x`.
    fn at(&self, idx: &[usize], x: f64) -> Result<f64, String> {
        let gun = self.plan.gun_between(idx, self.axis, x).map_err(|e| e.to_string())?;
        self.solve(&gun)
    }

    fn solve(&self, gun: &Gun) -> Result<f64, String> {
        let r = simulate(gun, &self.plan.sim, &mut []).map_err(|e| e.to_string())?.reductions;
        Ok(metric_of(&r, &self.metric))
    }

    /// `f` for the root search: the metric minus the level.
    fn f(&self, m: f64) -> f64 {
        m - self.level.unwrap_or(0.0)
    }
}

/// Checks the options against the plan.
fn search<'a>(plan: &'a Plan, opts: &Options) -> anyhow::Result<Search<'a>> {
    let grid: Vec<&str> = plan
        .axes
        .iter()
        .filter(|a| a.kind == AxisKind::Grid && a.fields.len() == 1 && a.fields[0].is_numeric())
        .map(|a| a.fields[0].path.as_str())
        .collect();
    let axis = plan
        .axes
        .iter()
        .position(|a| a.kind == AxisKind::Grid && a.fields.len() == 1 && a.fields[0].path == opts.axis)
        .ok_or_else(|| {
            InputError(format!(
                "--axis: `{}` is not a grid axis of study `{}`; its numeric grid axes are {}",
                opts.axis,
                plan.name,
                if grid.is_empty() { "none (add the field to \"grid\")".to_string() } else { grid.join(", ") }
            ))
        })?;
    if !plan.axes[axis].fields[0].is_numeric() {
        bail!(InputError(format!(
            "--axis: `{}` takes names, not numbers; a boundary lies along a numeric axis",
            opts.axis
        )));
    }
    if !Reductions::COLUMNS.contains(&opts.metric.as_str()) {
        bail!(InputError(format!(
            "--metric: `{}` is not a result column; use one of {}",
            opts.metric,
            Reductions::COLUMNS.join(", ")
        )));
    }
    let discrete = is_discrete(&opts.metric);
    match (discrete, opts.level) {
        (false, None) => bail!(InputError(format!(
            "--metric {} is continuous: give --level L, the value whose crossing to find (SI units, angles in rad, e.g. --level 1.5e-3)",
            opts.metric
        ))),
        (true, Some(_)) => bail!(InputError(format!(
            "--level applies to a continuous metric; {} takes whole values and is bracketed where it changes",
            opts.metric
        ))),
        (false, Some(l)) if !l.is_finite() => bail!(InputError(format!("--level must be a finite number, got {l}"))),
        _ => {}
    }
    let mut scan: Vec<(f64, usize)> = plan.axes[axis]
        .values
        .column(0)
        .enumerate()
        .map(|(i, v)| match v {
            FieldValue::Num(x) => (x, i),
            FieldValue::Str(_) => (f64::NAN, i),
        })
        .collect();
    scan.sort_by(|a, b| a.0.total_cmp(&b.0));
    scan.dedup_by(|a, b| a.0 == b.0);
    if scan.len() < 2 {
        bail!(InputError(format!(
            "--axis {} has {} distinct value(s); a boundary search needs at least 2 scan points, e.g. {{\"linspace\": [a, b, 20]}}",
            opts.axis,
            scan.len()
        )));
    }
    let span = scan[scan.len() - 1].0 - scan[0].0;
    let tol = opts.tol.unwrap_or(1e-9 * span);
    if !(tol > 0.0 && tol.is_finite()) {
        bail!(InputError(format!("--tol must be > 0, got {tol}")));
    }
    Ok(Search { plan, axis, scan, metric: opts.metric.clone(), level: opts.level, tol })
}

/// Finds every boundary of the study along the axis.
pub fn find(plan: &Plan, opts: &Options) -> anyhow::Result<Vec<Row>> {
    let s = search(plan, opts)?;
    // One combination of the other axes per case at the axis's first position.
    let combos: Vec<u64> = (0..plan.n_cases).filter(|&id| plan.indices(id)[s.axis] == 0).collect();
    let own = &plan.axes[s.axis].fields[0].path;
    let rows: Vec<Vec<Row>> = combos.par_iter().map(|&id| combination(&s, id, own)).collect();
    Ok(rows.into_iter().flatten().collect())
}

fn combination(s: &Search, id: u64, own: &str) -> Vec<Row> {
    let plan = s.plan;
    let idx = plan.indices(id);
    let case = plan.case(id);
    let others: Vec<(String, FieldValue)> = plan
        .columns
        .iter()
        .zip(&case.values)
        .filter(|(c, _)| c.name != own)
        .map(|(c, v)| (c.name.clone(), v.clone()))
        .collect();
    let row = |lower, upper, value, left, right, n_solves, error| Row {
        others: others.clone(),
        axis: own.to_string(),
        metric: s.metric.clone(),
        level: s.level,
        lower,
        upper,
        value,
        left,
        right,
        n_solves,
        error,
    };
    // The scan: the planned cases along the axis.
    let scan: Vec<(f64, Result<f64, String>)> = s
        .scan
        .iter()
        .map(|&(x, pos)| {
            let mut i = idx.clone();
            i[s.axis] = pos;
            let id = plan.id_of(&i);
            let m = plan.gun(id).map_err(|e| e.to_string()).and_then(|g| s.solve(&g));
            (x, m)
        })
        .collect();
    let n_scan = scan.len() as u64;
    let mut out = Vec::new();
    for (k, (x, m)) in scan.iter().enumerate() {
        if let Err(e) = m {
            let lo = if k > 0 { scan[k - 1].0 } else { *x };
            let hi = scan.get(k + 1).map(|p| p.0).unwrap_or(*x);
            out.push(row(Some(lo), Some(hi), None, None, None, n_scan, Some(format!("{own} = {x}: {e}"))));
        }
    }
    for w in scan.windows(2) {
        let ((a, ma), (b, mb)) = (&w[0], &w[1]);
        let (Ok(ma), Ok(mb)) = (ma, mb) else { continue };
        if is_discrete(&s.metric) {
            for c in bisect(s, &idx, (*a, *ma), (*b, *mb)) {
                out.push(row(Some(c.lo), Some(c.hi), c.value, Some(c.m_lo), Some(c.m_hi), n_scan + c.solves, c.error));
            }
        } else {
            let (fa, fb) = (s.f(*ma), s.f(*mb));
            if fa == 0.0 {
                out.push(row(Some(*a), Some(*a), Some(*a), Some(*ma), Some(*ma), n_scan, None));
            } else if fa * fb < 0.0 {
                let c = brent(s, &idx, (*a, fa, *ma), (*b, fb, *mb));
                out.push(row(Some(c.lo), Some(c.hi), c.value, Some(c.m_lo), Some(c.m_hi), n_scan + c.solves, c.error));
            }
        }
    }
    // A crossing exactly at the last scan point.
    if let Some((x, Ok(m))) = scan.last() {
        if !is_discrete(&s.metric) && s.f(*m) == 0.0 {
            out.push(row(Some(*x), Some(*x), Some(*x), Some(*m), Some(*m), n_scan, None));
        }
    }
    out.sort_by(|p, q| p.lower.unwrap_or(f64::NAN).total_cmp(&q.lower.unwrap_or(f64::NAN)));
    if out.is_empty() {
        let (lo, hi) = (s.scan[0].0, s.scan[s.scan.len() - 1].0);
        out.push(row(Some(lo), Some(hi), None, None, None, n_scan, None));
    }
    out
}

/// A refined crossing.
struct Crossing {
    lo: f64,
    hi: f64,
    m_lo: f64,
    m_hi: f64,
    value: Option<f64>,
    solves: u64,
    error: Option<String>,
}

/// Every change of a discrete metric in [a, b]: bisection from the left
/// end; if the right end of a refined bracket still differs from `b`'s
/// value, the rest of the interval is searched the same way.
fn bisect(s: &Search, idx: &[usize], (a, ma): (f64, f64), (b, mb): (f64, f64)) -> Vec<Crossing> {
    let mut out = Vec::new();
    let (mut start, mut m_start) = (a, ma);
    while m_start != mb {
        let (mut lo, mut hi, mut m_hi) = (start, b, mb);
        let mut solves = 0;
        let mut error = None;
        while hi - lo >= s.tol {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            solves += 1;
            match s.at(idx, mid) {
                Ok(m) if m == m_start => lo = mid,
                Ok(m) => {
                    hi = mid;
                    m_hi = m;
                }
                Err(e) => {
                    error = Some(format!("{} = {mid}: {e}", s.plan.axes[s.axis].fields[0].path));
                    break;
                }
            }
        }
        let failed = error.is_some();
        out.push(Crossing {
            lo,
            hi,
            m_lo: m_start,
            m_hi,
            value: if failed { None } else { Some(0.5 * (lo + hi)) },
            solves,
            error,
        });
        if failed {
            break;
        }
        // A third value inside (0 between −1 and +1, say): more crossings.
        start = hi;
        m_start = m_hi;
    }
    out
}

/// The crossing of the level in [a, b] (f(a)·f(b) < 0) by Brent's method
/// (the engine's own, [`roots::brent_bracket`]), each evaluation a new solve,
/// until the bracket is narrower than the tolerance.
fn brent(s: &Search, idx: &[usize], (a, fa, ma): (f64, f64, f64), (b, fb, mb): (f64, f64, f64)) -> Crossing {
    let axis = &s.plan.axes[s.axis].fields[0].path;
    // Every point solved, so the bracket's ends report the metric as solved.
    let mut solved: Vec<(f64, f64)> = vec![(a, ma), (b, mb)];
    let mut solves = 0;
    // Brent stops at a half-width of 0.5·tol plus rounding: 0.98·T keeps
    // the bracket narrower than T.
    let result = roots::brent_bracket(
        |x| {
            solves += 1;
            let m = s.at(idx, x).map_err(|e| format!("{axis} = {x}: {e}"))?;
            solved.push((x, m));
            Ok(s.f(m))
        },
        a,
        fa,
        b,
        fb,
        0.98 * s.tol,
    );
    let metric_at = |x: f64| solved.iter().rev().find(|(p, _)| *p == x).map(|(_, m)| *m).unwrap_or(f64::NAN);
    match result {
        Ok(r) => {
            let (lo, hi) = (r.best.min(r.other), r.best.max(r.other));
            let converged = hi - lo < s.tol || r.f_best == 0.0 || hi - lo <= 4.0 * f64::EPSILON * r.best.abs();
            Crossing {
                lo,
                hi,
                m_lo: metric_at(lo),
                m_hi: metric_at(hi),
                value: Some(r.best),
                solves,
                error: (!converged).then(|| "Brent's method did not converge in 200 steps".to_string()),
            }
        }
        Err(error) => {
            Crossing { lo: a, hi: b, m_lo: f64::NAN, m_hi: f64::NAN, value: None, solves, error: Some(error) }
        }
    }
}

fn opt(x: Option<f64>) -> Option<f64> {
    x.filter(|v| v.is_finite())
}

/// `boundary.parquet`: the other axes, `axis`, `metric`, `level`, `lower`,
/// `upper`, `value`, `left`, `right`, `n_solves`, `error`.
pub fn frame(rows: &[Row]) -> anyhow::Result<DataFrame> {
    let mut cols: Vec<Column> = Vec::new();
    if let Some(first) = rows.first() {
        for (i, (name, _)) in first.others.iter().enumerate() {
            cols.push(value_column(name, rows.iter().map(|r| &r.others[i].1).collect()));
        }
    }
    cols.push(Column::new("axis".into(), rows.iter().map(|r| r.axis.as_str()).collect::<Vec<_>>()));
    cols.push(Column::new("metric".into(), rows.iter().map(|r| r.metric.as_str()).collect::<Vec<_>>()));
    for (name, get) in [
        ("level", (|r: &Row| r.level) as fn(&Row) -> Option<f64>),
        ("lower", |r| r.lower),
        ("upper", |r| r.upper),
        ("value", |r| r.value),
        ("left", |r| r.left),
        ("right", |r| r.right),
    ] {
        cols.push(Column::new(name.into(), rows.iter().map(|r| opt(get(r))).collect::<Vec<_>>()));
    }
    cols.push(Column::new("n_solves".into(), rows.iter().map(|r| r.n_solves).collect::<Vec<u64>>()));
    cols.push(Column::new("error".into(), rows.iter().map(|r| r.error.as_deref()).collect::<Vec<_>>()));
    Ok(DataFrame::new(rows.len(), cols)?)
}

/// Writes `DIR/<name>/boundary.parquet`.
pub fn write(plan: &Plan, out_dir: &Path, rows: &[Row]) -> anyhow::Result<std::path::PathBuf> {
    let dir = out_dir.join(&plan.name);
    std::fs::create_dir_all(&dir)?;
    let meta = Metadata {
        study_json: serde_json::to_string(&plan.resolved)?,
        variants_json: serde_json::to_string(&plan.resolved["variants"])?,
    };
    let path = dir.join("boundary.parquet");
    let df = frame(rows)?;
    let mut t = TableWriter::create(&path, meta.pairs("boundary"))?;
    t.write(&df)?;
    t.finish(df)?;
    Ok(path)
}

/// The rows as JSON objects.
pub fn to_json(rows: &[Row]) -> Value {
    Value::Array(
        rows.iter()
            .map(|r| {
                let mut o = Map::new();
                for (k, v) in &r.others {
                    o.insert(k.clone(), json!(v));
                }
                o.insert("axis".into(), json!(r.axis));
                o.insert("metric".into(), json!(r.metric));
                for (k, x) in [
                    ("level", r.level),
                    ("lower", r.lower),
                    ("upper", r.upper),
                    ("value", r.value),
                    ("left", r.left),
                    ("right", r.right),
                ] {
                    o.insert(k.into(), opt(x).map(|v| json!(v)).unwrap_or(Value::Null));
                }
                o.insert("n_solves".into(), json!(r.n_solves));
                o.insert("error".into(), json!(r.error));
                Value::Object(o)
            })
            .collect(),
    )
}

/// The rows as an aligned table.
pub fn to_table(rows: &[Row]) -> String {
    let mut header: Vec<String> =
        rows.first().map(|r| r.others.iter().map(|(k, _)| k.clone()).collect()).unwrap_or_default();
    header.extend(
        ["axis", "metric", "level", "lower", "upper", "value", "left", "right", "solves", "error"].map(String::from),
    );
    let f = |x: Option<f64>| opt(x).map(|v| format!("{v:.10}")).unwrap_or_else(|| "—".into());
    let mut out = vec![header];
    for r in rows {
        let mut row: Vec<String> = r.others.iter().map(|(_, v)| v.to_string().trim_matches('"').to_string()).collect();
        row.extend([r.axis.clone(), r.metric.clone()]);
        row.push(r.level.map(|l| format!("{l:e}")).unwrap_or_else(|| "—".into()));
        row.extend([f(r.lower), f(r.upper), f(r.value)]);
        // A discrete metric's sides are whole numbers (+1, −1); a
        // continuous one's are values.
        row.extend([r.left, r.right].map(|x| {
            opt(x)
                .map(|v| if v.fract() == 0.0 && v.abs() < 1e9 { format!("{v:+}") } else { format!("{v:.6e}") })
                .unwrap_or_else(|| "—".into())
        }));
        row.push(r.n_solves.to_string());
        row.push(r.error.clone().unwrap_or_default());
        out.push(row);
    }
    crate::table::aligned(&out)
}
