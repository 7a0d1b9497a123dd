//! The report's optimisation section (`studies/optimize_layout.json`): the
//! trunnion's place and the gear stiffness with the smallest worst-case
//! backlash angle at the muzzle under tolerances, under both moment
//! formulations, with its constraints, beside the best trunnion place `rank`
//! finds on the layouts grid at the same e.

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

/// The optimum's table: the objective and every constraint at the optimum
/// and at the box's centre, with its limit and whether it is active.
pub(super) fn optimum_table(report: &optimize::OptimumReport, objective: &str, show: impl Fn(f64) -> String) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "| | optimum | at the box's centre | limit | active |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    let _ = writeln!(out, "| {objective} | {} | {} | | |", show(report.objective), show(report.at_start.1.objective));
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
    out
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
        "{}\n\nFile `studies/optimize_layout.json` (the gas momentum included), and the same with `bore_moment = \"paper\"`, as `backlash optimize studies/optimize_layout.json`: {}, {} uncertain cases around every design (ζ0 ∈ {{0.05, 0.1, 0.2}} × a 64-point Latin hypercube of k·(1 + u), u uniform in ±5 %, and K_b), COBYLA from 8 starts. A variable is *at a bound* when it lies within 1e-4 of its range (on its scale) of it. Tables in `optimize_layout/` and `optimize_layout_paper/`.\n",
        base["description"].as_str().unwrap_or(""),
        base["variables"]
            .as_object()
            .map(|o| o
                .iter()
                .map(|(k, v)| {
                    let b = |i: usize| crate::fit::fmt_num(v["bounds"][i].as_f64().unwrap_or(f64::NAN));
                    let unit = crate::gun::field::unit(k);
                    let log = if v["scale"] == "log" { " (log scale)" } else { "" };
                    format!("{k} ∈ [{}, {}] {unit}{log}", b(0), b(1))
                })
                .collect::<Vec<_>>()
                .join(", "))
            .unwrap_or_default(),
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
            "Optimum: {}; worst |gamma_exit| = {} mrad over the {} cases ({} mrad without uncertainty). {} of {} starts reached it, in {} evaluations.\n",
            report.shown_variables(),
            mrad(report.objective),
            report.cases_per_design,
            mrad(report.nominal_optimum.objective),
            report.at_best.len(),
            report.starts.len(),
            report.evaluations
        );
        out.push_str(&optimum_table(&report, "worst \\|gamma_exit\\| (objective)", |v| format!("{} mrad", mrad(v))));
        let at_bounds: Vec<String> = plan
            .variables
            .iter()
            .zip(&x)
            .filter(|(v, &x)| v.coord.at_bound(x))
            .map(|(v, &x)| {
                format!(
                    "{} = {} (its {} bound)",
                    v.name,
                    crate::results::number(x),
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
        // The best trunnion place of the layouts grid at this problem's e,
        // by the same metric, under this problem's tolerances at the
        // optimum's k.
        let e_set = base["set"]["e"].as_f64().unwrap_or(f64::NAN);
        let num = |v: &FieldValue| match v {
            FieldValue::Num(x) => *x,
            FieldValue::Str(_) => f64::NAN,
        };
        let best = ranked
            .iter()
            .filter(|r| matches!(&r.per[0].1, FieldValue::Str(s) if s == formulation))
            .filter(|r| num(&r.layout[0].1) == e_set)
            .min_by_key(|r| r.rank);
        if let (Some(best), [_, k]) = (best, x.as_slice()) {
            let d = num(&best.layout[1].1);
            let designs = Designs::new(&plan);
            let there = pool.install(|| designs.aggregates(&[d, *k]));
            // The constraints that layout breaks here (the grid judged none).
            let broken: Vec<String> = report
                .constraints
                .iter()
                .zip(&there.constraints)
                .filter(|(c, &v)| if c.kind == "le" { v > c.limit } else { v < c.limit })
                .map(|(c, &v)| {
                    format!(
                        "{} {} = {} against {} {}",
                        c.agg,
                        c.metric,
                        shown(c, v),
                        if c.kind == "le" { "≤" } else { "≥" },
                        shown(c, c.limit)
                    )
                })
                .collect();
            let _ = writeln!(
                out,
                "`rank` on the layouts grid (`studies/layouts.json`: the worst case over its k × ζ0, by |gamma_exit|) puts first, at e = {e_set} m, d = {d} m{}, at {} mrad; under this problem's tolerances, at the optimum's k, that layout gives a worst |gamma_exit| of {} mrad, {} times the optimum's{}.\n",
                if plan.variables[0].coord.lo <= d && d <= plan.variables[0].coord.hi { "" } else { " (outside this box)" },
                mrad(best.objectives[0].unwrap_or(f64::NAN)),
                mrad(there.objective),
                format_args!("{:.2}", there.objective / report.objective),
                if broken.is_empty() {
                    ", and it keeps every constraint".to_string()
                } else {
                    format!(", but it breaks {}: the optimum is the best of the designs that keep them", broken.join(" and "))
                }
            );
        }
        let _ = writeln!(out, "![convergence of every start]({}/optimize.svg)\n", plan.name);
    }
    // The same problem with e free too, in a box holding e = 0 and d < 0:
    // where the moment arms vanish the angle does too.
    let mut v = base.clone();
    if let Some(set) = v["set"].as_object_mut() {
        set.remove("e");
    }
    let mut vars = serde_json::Map::new();
    vars.insert("e".into(), serde_json::json!({ "bounds": [-0.05, 0.08] }));
    if let Some(o) = base["variables"].as_object() {
        vars.extend(o.clone());
    }
    v["variables"] = serde_json::Value::Object(vars);
    v["name"] = serde_json::json!("optimize_layout_free_e");
    v["method"]["landscape"] = serde_json::json!(0);
    let plan =
        OptimizePlan::from_text(&serde_json::to_string(&v)?, "studies/optimize_layout.json", Path::new("studies"))?;
    let report = pool.install(|| optimize::run(&plan))?;
    let dir = opts.out_dir.join(&plan.name);
    optimize::write(&report, &plan, &dir)?;
    crate::plot::optimize::write_figures(&dir)?;
    let sig =
        |x: f64| if x != 0.0 && (x.abs() < 1e-2 || x.abs() >= 1e5) { format!("{x:.4e}") } else { format!("{x:.5}") };
    let values: Vec<String> = report.variables.iter().map(|(n, x)| format!("{n} = {}", sig(*x))).collect();
    let _ = writeln!(out, "### With e free too (`bore_moment = \"gas_momentum\"`)\n");
    let _ = writeln!(
        out,
        "The same problem with e a variable in [-0.05, 0.08] m, a box holding e = 0 and d < 0 (tables in `{}/`): the optimum, {}, worst |gamma_exit| {} mrad, {} is where the bore axis passes through the recoiling part's CG and the trunnion, so the bore force and the recoil have no arm: the answer every moment balance gives, and one a mount can seldom build. {} of {} starts reached it (within 1e-6 of its objective), {}: near zero the objective is a narrow valley (|gamma_exit| ≈ 0 along a line of (e, d)), and the starts end along it. With e given, as above, the trunnion's place is a well-posed choice.\n",
        plan.name,
        values.join(", "),
        format_args!("{:.2e}", report.objective * 1e3),
        if report.feasible { "feasible," } else { "not feasible," },
        report.at_best.len(),
        report.starts.len(),
        if report.at_best.len() * 2 > report.starts.len() { "most of them" } else { "not most of them" }
    );
    Ok(out)
}
