//! The report's optimisation section (`studies/optimize_layout.json`): the
//! layout and stiffness with the smallest worst-case backlash angle at the
//! muzzle under tolerances, under both moment formulations, with its
//! constraints, beside the best layout `rank` finds on the layouts grid.

use std::fmt::Write as _;
use std::path::Path;

use super::Options;
use crate::gun::field::FieldValue;
use crate::optimize::{self, plan::OptimizePlan, Designs};
use crate::output::parquet::read;
use crate::rank::{rank, Agg, CasesTable, Objective, Spec};

pub const OPTIMIZE_LAYOUT: &str = include_str!("../../studies/optimize_layout.json");

fn mrad(x: f64) -> String {
    format!("{:.4}", x * 1e3)
}

fn shown(c: &optimize::ConstraintResult, v: f64) -> String {
    match c.agg.as_str() {
        "exceedance" => format!("{:.2} %", 100.0 * v),
        _ if c.metric == "f_n0_hz" => format!("{v:.3} Hz"),
        _ if c.metric == "recoil_length" => format!("{v:.4} m"),
        _ => format!("{} mrad", mrad(v)),
    }
}

/// Runs the optimisation under each formulation into `opts.out_dir`, draws
/// its figures and returns the section. The layouts study must have been run
/// into `opts.out_dir/layouts` (its ranking by the muzzle angle is made here
/// in memory, not written).
pub fn optimum_section(opts: &Options) -> anyhow::Result<String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.jobs.max(1)).build()?;
    let layouts = read(&opts.out_dir.join("layouts/cases.parquet"))?;
    let spec = Spec {
        group: vec!["e".into(), "d".into()],
        per: vec!["bore_moment".into()],
        by: vec![Objective::parse("gamma_exit")?],
        agg: Agg::Worst,
    };
    let table =
        CasesTable::from_frame(&layouts, &["e".into(), "d".into(), "bore_moment".into()], &["gamma_exit".into()])?;
    let ranked = rank(&table, &spec);

    let mut out = String::new();
    let base: serde_json::Value = serde_json::from_str(OPTIMIZE_LAYOUT)?;
    let _ = writeln!(out, "## The best layout under tolerances\n");
    let _ = writeln!(
        out,
        "{}\n\nFile `studies/optimize_layout.json` (the gas momentum included), and the same with `bore_moment = \"paper\"`, as `backlash optimize studies/optimize_layout.json`: e ∈ [0.01, 0.08] m, d ∈ [0.02, 0.5] m, k ∈ [1.2e7, 3e7] N·m/rad (log scale), {} uncertain cases around every design (ζ0 ∈ {{0.05, 0.1, 0.2}} × a 64-point Latin hypercube of k·(1 + u), u uniform in ±5 %, and K_b), COBYLA from 8 starts. Tables in `optimize_layout/` and `optimize_layout_paper/`.\n",
        base["description"].as_str().unwrap_or(""),
        3 * 64
    );
    for (label, formulation, suffix) in
        [("gas momentum included", "gas_momentum", ""), ("the paper's formulation", "paper", "_paper")]
    {
        let mut v = base.clone();
        v["set"]["bore_moment"] = serde_json::json!(formulation);
        v["name"] = serde_json::json!(format!("optimize_layout{suffix}"));
        let text = serde_json::to_string(&v)?;
        let plan = OptimizePlan::from_text(&text, "studies/optimize_layout.json", Path::new("studies"))?;
        let report = pool.install(|| optimize::run(&plan))?;
        anyhow::ensure!(
            report.feasible,
            "the committed optimisation found no feasible design:\n{}",
            report.text(&plan)
        );
        let dir = opts.out_dir.join(&plan.name);
        optimize::write(&report, &plan, &dir)?;
        crate::plot::optimize::write_figures(&dir)?;
        let x: Vec<f64> = report.variables.iter().map(|(_, v)| *v).collect();
        let _ = writeln!(out, "### `bore_moment = \"{formulation}\"` ({label})\n");
        let _ = writeln!(
            out,
            "Optimum: e = {:.5} m, d = {:.5} m, k = {:.5e} N·m/rad; worst |gamma_exit| = {} mrad over the {} cases ({} mrad without uncertainty). {} of {} starts reached it, in {} evaluations.\n",
            x[0],
            x[1],
            x[2],
            mrad(report.objective),
            report.cases_per_design,
            mrad(report.nominal_optimum.objective),
            report.at_best.len(),
            report.starts.len(),
            report.evaluations
        );
        let _ = writeln!(out, "| | optimum | at the box's centre | limit | active |");
        let _ = writeln!(out, "|---|---|---|---|---|");
        let _ = writeln!(
            out,
            "| worst \\|gamma_exit\\| (objective) | {} mrad | {} mrad | | |",
            mrad(report.objective),
            mrad(report.at_start.1.objective)
        );
        for (k, c) in report.constraints.iter().enumerate() {
            let _ = writeln!(
                out,
                "| {} {} | {} | {} | {} {} | {} |",
                c.agg,
                c.metric,
                shown(c, c.value),
                shown(c, report.at_start.1.constraints[k]),
                if c.kind == "le" { "≤" } else { "≥" },
                shown(c, c.limit),
                if c.active { "**yes**" } else { "no" }
            );
        }
        let at_bounds: Vec<String> = plan
            .variables
            .iter()
            .zip(&x)
            .filter(|(v, &x)| v.coord.at_bound(x))
            .map(|(v, &x)| {
                format!(
                    "{} = {} (its {} bound)",
                    v.name,
                    crate::fit::fmt_num(x),
                    if (x - v.coord.lo).abs() < (x - v.coord.hi).abs() { "lower" } else { "upper" }
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "\n{}",
            if at_bounds.is_empty() {
                "No variable ends at a bound.\n".to_string()
            } else {
                format!(
                    "At a bound: {}: the box's edge binds there, and a wider range would lower the objective.\n",
                    at_bounds.join(", ")
                )
            }
        );
        // The best layout of the layouts grid by the same metric, and the
        // same layout under this problem's tolerances at the optimum's k.
        let best = ranked
            .iter()
            .find(|r| r.rank == 1 && matches!(&r.per[0].1, FieldValue::Str(s) if s == formulation))
            .ok_or_else(|| anyhow::anyhow!("the layouts grid has no ranking for {formulation}"))?;
        let num = |i: usize| match best.layout[i].1 {
            FieldValue::Num(x) => x,
            FieldValue::Str(_) => f64::NAN,
        };
        let (e, d) = (num(0), num(1));
        let designs = Designs::new(&plan);
        let there = pool.install(|| designs.aggregates(&[e, d, x[2]]));
        let inside = plan.variables[0].coord.lo <= e
            && e <= plan.variables[0].coord.hi
            && plan.variables[1].coord.lo <= d
            && d <= plan.variables[1].coord.hi;
        let _ = writeln!(
            out,
            "`rank` on the layouts grid (`studies/layouts.json`: the worst case over its k × ζ0, by |gamma_exit|) puts first e = {e} m, d = {d} m ({}inside this box), at {} mrad; under this problem's tolerances, at the optimum's k, that layout gives a worst |gamma_exit| of {} mrad, {} times the optimum's.\n",
            if inside { "" } else { "not " },
            mrad(best.objectives[0].unwrap_or(f64::NAN)),
            mrad(there.objective),
            format_args!("{:.2}", there.objective / report.objective)
        );
        let _ = writeln!(out, "![convergence of every start]({}/optimize.svg)\n", plan.name);
    }
    Ok(out)
}
