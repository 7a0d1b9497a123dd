//! The accuracy check of a run: the plan's sampled cases (a seeded sample
//! of the whole study, [`crate::study::plan::accuracy_sample`]) re-solved
//! alone at 100× tighter tolerances, every reduction column compared with
//! the run's value, the rows written as `accuracy.parquet` and the worst
//! deviation per column recorded in `study.json`.
//!
//! The deviation of a column is |value − reference| over the reference's
//! magnitude, or over the case's own scale of that quantity where the
//! reference is smaller than it (so a value near 0 is compared absolutely):
//! angles against the case's largest |γ| (`abs_max`), angular velocities
//! against `abs_max`·2π·`f_n0_hz`, times against `t_end`, counts against 1.
//! Each is a function of the case alone, so a shard's rows are the
//! unsharded run's.

use polars::prelude::{Column, DataFrame};
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::output::parquet::{f64_column, read, u64_column, TableWriter};
use crate::reductions::{simulate, Reductions};
use crate::study::Plan;

/// One compared value.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub case_id: u64,
    pub column: String,
    pub value: f64,
    pub reference: f64,
    pub deviation: f64,
}

const COLUMNS: [&str; 30] = Reductions::COLUMNS;

fn index(name: &str) -> usize {
    COLUMNS.iter().position(|c| *c == name).expect("a reduction column")
}

/// The case's own scale of column `c` (see the module's doc).
fn scale(c: &str, reference: &[f64; 30], t_end: f64) -> f64 {
    let abs_max = reference[index("abs_max")].abs();
    match c {
        "gamma_max" | "gamma_min" | "peak_to_peak" | "abs_max" | "gamma_first" | "gamma_exit" | "jump"
        | "jump_rate" => abs_max,
        "gamma_dot_exit" | "engagement_speed_max" => {
            abs_max * 2.0 * std::f64::consts::PI * reference[index("f_n0_hz")].abs()
        }
        c if c.starts_with("t_") => t_end,
        "initial_direction" | "gear_engagements" => 1.0,
        _ => 0.0,
    }
}

/// The deviation of `value` from `reference` in column `c`.
pub fn deviation(c: &str, value: f64, reference: f64, reference_row: &[f64; 30], t_end: f64) -> f64 {
    match (value.is_nan(), reference.is_nan()) {
        (true, true) => 0.0,
        (true, false) | (false, true) => f64::INFINITY,
        (false, false) => {
            let d = (value - reference).abs();
            if d == 0.0 {
                0.0
            } else {
                d / reference.abs().max(scale(c, reference_row, t_end)).max(f64::MIN_POSITIVE)
            }
        }
    }
}

/// The run's values of the sampled cases in its range, as the writer
/// meets them.
#[derive(Debug, Default)]
pub struct Sampled {
    ids: Vec<u64>,
    /// The run's reductions of each id (`None`: the case failed or is not yet seen).
    pub values: Vec<Option<[f64; 30]>>,
}

impl Sampled {
    /// The sampled ids of `plan` that lie in `range`.
    pub fn new(plan: &Plan, range: std::ops::Range<u64>) -> Sampled {
        let ids: Vec<u64> = plan
            .accuracy
            .as_ref()
            .map(|a| a.ids.iter().copied().filter(|id| range.contains(id)).collect())
            .unwrap_or_default();
        let values = vec![None; ids.len()];
        Sampled { ids, values }
    }

    fn slot(&self, id: u64) -> Option<usize> {
        self.ids.binary_search(&id).ok()
    }

    /// Takes the sampled cases among a solved chunk's rows.
    pub fn rows(&mut self, rows: &[crate::output::parquet::CaseRow]) {
        if self.ids.is_empty() {
            return;
        }
        for r in rows {
            if let (Some(i), Ok(red)) = (self.slot(r.id), &r.outcome) {
                self.values[i] = Some(red.floats());
            }
        }
    }

    /// Takes the sampled cases of a chunk read back from its part.
    pub fn frame(&mut self, df: &DataFrame) -> anyhow::Result<()> {
        if self.ids.is_empty() {
            return Ok(());
        }
        let ids = u64_column(df, "case_id")?;
        let (_, ok) = crate::output::parquet::ids_and_status(df)?;
        let wanted: Vec<(usize, usize)> =
            ids.iter().enumerate().filter_map(|(r, id)| Some((r, self.slot(*id)?))).collect();
        if wanted.is_empty() {
            return Ok(());
        }
        let cols: Vec<Vec<Option<f64>>> = COLUMNS.iter().map(|c| f64_column(df, c)).collect::<anyhow::Result<_>>()?;
        for (r, i) in wanted {
            if ok[r] {
                self.values[i] = Some(std::array::from_fn(|c| cols[c][r].unwrap_or(f64::NAN)));
            }
        }
        Ok(())
    }

    /// Re-solves the sampled cases alone at the reference tolerances (on the
    /// current rayon pool) and compares every column: the rows, in case
    /// order, and the cases whose reference failed.
    pub fn check(&self, plan: &Plan) -> (Vec<Row>, Vec<(u64, String)>) {
        let Some(acc) = plan.accuracy.as_ref() else { return (Vec::new(), Vec::new()) };
        let refs: Vec<Option<Result<[f64; 30], String>>> = self
            .ids
            .par_iter()
            .zip(&self.values)
            .map(|(&id, v)| {
                v.as_ref()?;
                Some(plan.gun(id).map_err(|e| e.to_string()).and_then(|g| {
                    simulate(&g, &acc.reference, &mut []).map(|r| r.reductions.floats()).map_err(|e| e.to_string())
                }))
            })
            .collect();
        let mut rows = Vec::new();
        let mut failed = Vec::new();
        for ((&id, v), r) in self.ids.iter().zip(&self.values).zip(refs) {
            match (v, r) {
                (Some(v), Some(Ok(r))) => {
                    for (c, name) in COLUMNS.iter().enumerate() {
                        rows.push(Row {
                            case_id: id,
                            column: name.to_string(),
                            value: v[c],
                            reference: r[c],
                            deviation: deviation(name, v[c], r[c], &r, plan.sim.t_end),
                        });
                    }
                }
                (Some(_), Some(Err(e))) => failed.push((id, e)),
                _ => {}
            }
        }
        (rows, failed)
    }
}

/// The rows as a frame: `case_id`, `column`, `value`, `reference`, `deviation`.
pub fn frame(rows: &[Row]) -> anyhow::Result<DataFrame> {
    Ok(DataFrame::new(
        rows.len(),
        vec![
            Column::new("case_id".into(), rows.iter().map(|r| r.case_id).collect::<Vec<u64>>()),
            Column::new("column".into(), rows.iter().map(|r| r.column.clone()).collect::<Vec<String>>()),
            Column::new("value".into(), rows.iter().map(|r| r.value).collect::<Vec<f64>>()),
            Column::new("reference".into(), rows.iter().map(|r| r.reference).collect::<Vec<f64>>()),
            Column::new("deviation".into(), rows.iter().map(|r| r.deviation).collect::<Vec<f64>>()),
        ],
    )?)
}

/// Writes `accuracy.parquet`, one row group.
pub fn write(path: &std::path::Path, rows: &[Row], meta: Vec<(String, String)>) -> anyhow::Result<()> {
    let df = frame(rows)?;
    let mut t = TableWriter::create(path, meta)?;
    t.write(&df)?;
    t.finish(df)?;
    Ok(())
}

/// Reads `accuracy.parquet` back (a shard's, for the merge).
pub fn read_rows(path: &std::path::Path) -> anyhow::Result<Vec<Row>> {
    let df = read(path)?;
    let ids = u64_column(&df, "case_id")?;
    let cols: Vec<String> =
        df.column("column")?.as_materialized_series().str()?.iter().map(|s| s.unwrap_or("").to_string()).collect();
    let (v, r, d) = (f64_column(&df, "value")?, f64_column(&df, "reference")?, f64_column(&df, "deviation")?);
    Ok((0..df.height())
        .map(|i| Row {
            case_id: ids[i],
            column: cols[i].clone(),
            value: v[i].unwrap_or(f64::NAN),
            reference: r[i].unwrap_or(f64::NAN),
            deviation: d[i].unwrap_or(f64::NAN),
        })
        .collect())
}

/// The check's record in `study.json`: the cases compared, the bound, the
/// reference tolerances, per column its worst deviation and case, whether
/// every deviation is within the bound.
pub fn summary(plan: &Plan, rows: &[Row], failed_references: usize) -> Option<Value> {
    let acc = plan.accuracy.as_ref()?;
    let mut worst = serde_json::Map::new();
    let mut overall = (0.0f64, Value::Null);
    for name in COLUMNS {
        let w = rows.iter().filter(|r| r.column == name).max_by(|a, b| a.deviation.total_cmp(&b.deviation));
        if let Some(w) = w {
            let dev = if w.deviation.is_finite() { json!(w.deviation) } else { json!("inf") };
            worst.insert(name.to_string(), json!({"deviation": dev, "case_id": w.case_id}));
            if !(w.deviation <= overall.0) {
                overall = (w.deviation, json!({"column": name, "case_id": w.case_id, "deviation": dev}));
            }
        }
    }
    let cases = rows.iter().map(|r| r.case_id).collect::<std::collections::BTreeSet<_>>().len();
    let accurate = rows.iter().all(|r| r.deviation <= acc.bound);
    Some(json!({
        "cases": cases,
        "bound": acc.bound,
        "reference": {"rtol": acc.reference.rtol, "atol": acc.reference.atol},
        "accurate": accurate,
        "worst": overall.1,
        "columns": worst,
        "failed_references": failed_references,
    }))
}

/// A line per deviation above the bound (the worst per column), for stderr.
pub fn warnings(plan: &Plan, rows: &[Row]) -> Vec<String> {
    let Some(acc) = plan.accuracy.as_ref() else { return Vec::new() };
    let mut out = Vec::new();
    for name in COLUMNS {
        if let Some(w) = rows
            .iter()
            .filter(|r| r.column == name && !(r.deviation <= acc.bound))
            .max_by(|a, b| a.deviation.total_cmp(&b.deviation))
        {
            out.push(format!(
                "accuracy: `{name}` of case {} deviates by {:.2e} from its solve at 100× tighter tolerances ({} against {}), above the bound {:e}; tighten simulation.rtol/atol",
                w.case_id, w.deviation, w.value, w.reference, acc.bound
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_deviation_is_relative_or_to_the_case_s_own_scale_near_0() {
        let mut r = [1.0; 30];
        r[super::index("abs_max")] = 2e-3;
        r[super::index("f_n0_hz")] = 10.0;
        // Relative where the reference is large.
        assert!((super::deviation("gamma_max", 2e-3 * (1.0 + 1e-7), 2e-3, &r, 0.5) - 1e-7).abs() < 1e-15);
        // Near 0, against abs_max.
        assert!((super::deviation("gamma_exit", 1e-12, 0.0, &r, 0.5) - 5e-10).abs() < 1e-20);
        // Times against t_end, NaNs equal, one NaN infinite, directions exact.
        assert!((super::deviation("t_first", 1e-6 + 5e-13, 1e-6, &r, 0.5) - 1e-12).abs() < 1e-20);
        assert_eq!(super::deviation("t_recoil", f64::NAN, f64::NAN, &r, 0.5), 0.0);
        assert_eq!(super::deviation("t_recoil", 0.2, f64::NAN, &r, 0.5), f64::INFINITY);
        assert_eq!(super::deviation("initial_direction", -1.0, 1.0, &r, 0.5), 2.0);
    }
}
