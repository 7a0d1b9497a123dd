//! The report's regime maps (`studies/map_ed.json`): abs_max and the
//! initial direction over the (e, d) plane, and the direction-reversal
//! boundary in d for the paper's e values, stated in numbers.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

use super::{run_study, Options};
use crate::boundary::{self, Row};
use crate::gun::field::FieldValue;
use crate::plot;
use crate::rank::Agg;
use crate::study::Plan;

pub const MAP_ED: &str = include_str!("../../studies/map_ed.json");

/// The e values whose reversal in d the report states.
pub const BOUNDARY_E: [f64; 4] = [0.015, 0.03, 0.06, 0.1];

/// The boundary study: map_ed's d axis at the paper's e values.
fn boundary_plan() -> anyhow::Result<Plan> {
    let mut v: Value = serde_json::from_str(MAP_ED)?;
    v["name"] = Value::String("map_ed_boundary".into());
    v["grid"]["e"] = serde_json::json!(BOUNDARY_E);
    Ok(Plan::from_text(
        &serde_json::to_string(&v)?,
        "studies/map_ed.json (e at 0.015, 0.03, 0.06, 0.1 m)",
        Path::new("studies"),
    )?)
}

fn formulation(r: &Row) -> String {
    r.others
        .iter()
        .find(|(k, _)| k == "bore_moment")
        .map(|(_, v)| v.to_string().trim_matches('"').to_string())
        .unwrap_or_default()
}

fn e_of(r: &Row) -> f64 {
    match r.others.iter().find(|(k, _)| k == "e").map(|(_, v)| v) {
        Some(FieldValue::Num(e)) => *e,
        _ => f64::NAN,
    }
}

fn reversal_text(rows: &[Row], bore: &str, e: f64) -> String {
    let found: Vec<&Row> = rows.iter().filter(|r| formulation(r) == bore && e_of(r) == e).collect();
    let at: Vec<String> = found
        .iter()
        .filter_map(|r| r.value.map(|v| (v, r)))
        .map(|(v, r)| {
            let dir = |x: Option<f64>| if x.unwrap_or(0.0) > 0.0 { "up" } else { "down" };
            format!("d = {v:.6} m ({} below, {} above)", dir(r.left), dir(r.right))
        })
        .collect();
    if at.is_empty() {
        "no reversal in d ∈ [−0.6, 0.6] m".to_string()
    } else {
        at.join(" and ")
    }
}

/// Runs the map study and the boundary search; returns the report section
/// and the note that goes beside claim F5b.
pub fn maps_section(opts: &Options) -> anyhow::Result<(String, String)> {
    let (plan, dir) = run_study(MAP_ED, "studies/map_ed.json", opts)?;
    let bplan = boundary_plan()?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.jobs.max(1)).build()?;
    let bopts = boundary::Options { axis: "d".into(), metric: "initial_direction".into(), level: None, tol: None };
    let rows = pool.install(|| boundary::find(&bplan, &bopts))?;
    anyhow::ensure!(rows.iter().all(|r| r.error.is_none()), "map_ed_boundary: a solve failed");
    boundary::write(&bplan, &opts.out_dir, &rows)?;
    let bdir = opts.out_dir.join(&bplan.name);
    for metric in ["abs_max", "initial_direction"] {
        let mo = plot::map::Options {
            x: "e".into(),
            y: "d".into(),
            metric: metric.into(),
            agg: Agg::Worst,
            panel: None,
            boundary: Some(bdir.clone()),
        };
        let map = plot::map::build(&dir, &mo)?;
        for ext in ["svg", "png"] {
            plot::map::write(&map, &dir.join(format!("map-e-d-{metric}.{ext}")))?;
        }
    }
    let tol = rows
        .iter()
        .find_map(|r| r.upper.zip(r.lower).filter(|_| r.value.is_some()).map(|(u, l)| u - l))
        .unwrap_or(f64::NAN);
    let mut out = String::new();
    let _ = writeln!(out, "## Regime maps: the (e, d) plane and where the direction reverses\n");
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/map_ed.json` ({} cases); maps as `backlash plot results/map_ed --map e,d [--metric initial_direction] --boundary results/map_ed_boundary`. The reversal boundary in d is `backlash boundary` on the same d axis with e at {} m (`results/map_ed_boundary/boundary.parquet`): the scan's sign changes of `initial_direction`, bisected with new solves until the bracket is narrower than 1e-9 of the axis's span (final brackets {tol:.1e} m wide); it is drawn as black dots on both maps.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases,
        BOUNDARY_E.iter().map(|e| e.to_string()).collect::<Vec<_>>().join(", ")
    );
    let _ = writeln!(out, "![abs_max over (e, d)](map_ed/map-e-d-abs_max.svg)\n");
    let _ = writeln!(out, "![initial direction over (e, d)](map_ed/map-e-d-initial_direction.svg)\n");
    let _ = writeln!(out, "| e (m) | `paper`: the direction reverses at | `gas_momentum` |");
    let _ = writeln!(out, "|---|---|---|");
    for e in BOUNDARY_E {
        let _ = writeln!(
            out,
            "| {e} | {} | {} |",
            reversal_text(&rows, "paper", e),
            reversal_text(&rows, "gas_momentum", e)
        );
    }
    let paper: Vec<(f64, f64)> = BOUNDARY_E
        .iter()
        .filter_map(|&e| {
            rows.iter()
                .find(|r| formulation(r) == "paper" && e_of(r) == e && r.value.is_some())
                .map(|r| (e, r.value.unwrap_or(f64::NAN)))
        })
        .collect();
    if paper.len() >= 2 {
        let r: Vec<f64> = paper.iter().map(|(e, d)| d / e).collect();
        let (lo, hi) =
            (r.iter().copied().fold(f64::INFINITY, f64::min), r.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        let ratios: Vec<String> = r.iter().map(|x| format!("{x:.4}")).collect();
        let shape = if (hi - lo) <= 1e-3 * hi.abs() {
            "proportional to e: the boundary is a straight line through the origin of the direction map"
        } else {
            "not proportional to e"
        };
        let beyond: Vec<String> = BOUNDARY_E
            .iter()
            .filter(|e| !paper.iter().any(|(p, _)| p == *e) && (lo * **e).abs() > 0.6)
            .map(|e| format!("for e = {e} m it would lie at d ≈ {:.2} m, beyond the range", lo * e))
            .collect();
        let _ = writeln!(
            out,
            "\nUnder the paper's formulation the reversal d/e = {} for the e values with a reversal in range: the reversal d is {shape}{}.",
            ratios.join(", "),
            if beyond.is_empty() { String::new() } else { format!("; {}", beyond.join(", ")) }
        );
    }
    let _ = writeln!(out);
    let note = format!(
        "Where the reversal happens (`backlash boundary`, see *Regime maps* below): with e = 0.03 m, under the paper's formulation the direction reverses at {}; with the gas momentum, {}.",
        reversal_text(&rows, "paper", 0.03),
        reversal_text(&rows, "gas_momentum", 0.03)
    );
    Ok((out, note))
}
