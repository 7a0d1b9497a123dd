//! The report's section "Firing accuracy" (`studies/dispersion.json` and
//! `studies/optimize_dispersion.json`): the round-to-round dispersion of the
//! jump for three layouts (σ and the probable error, in mrad and in metres
//! at 10 km, with their intervals), its variance budget (Sobol' total
//! indices) and the layout with the smallest spread. Everything from the
//! tables and the optimiser's report.

use std::fmt::Write as _;
use std::path::Path;

use super::{run_study, Options};
use crate::optimize::{self, plan::OptimizePlan};
use crate::plot;
use crate::sensitivity::{self, Values};
use crate::statistics::{self, Summary};

pub const DISPERSION: &str = include_str!("../../studies/dispersion.json");
pub const OPTIMIZE_DISPERSION: &str = include_str!("../../studies/optimize_dispersion.json");

/// The range the dispersion is shown at, m.
pub const RANGE: f64 = 10_000.0;

fn mrad(x: f64) -> String {
    format!("{:.4}", x * 1e3)
}

/// mrad to four significant digits (a spread of 1e-4 mrad is not 0.0001).
fn mrad_sig(x: f64) -> String {
    let v = x * 1e3;
    if v != 0.0 && v.abs() < 0.01 {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

fn value_text(v: &crate::gun::field::FieldValue) -> String {
    v.to_string().trim_matches('"').to_string()
}

/// The stats row of `metric` for the combination `per` (formulation, e, d).
fn row<'a>(s: &'a Summary, per: &[String], metric: &str) -> Option<&'a statistics::Row> {
    s.rows.iter().find(|r| r.metric == metric && r.per.iter().map(|(_, v)| value_text(v)).collect::<Vec<_>>() == per)
}

/// Runs the dispersion study, its statistics and budget, and the
/// optimisation; draws `dispersion/stats.svg|png` and
/// `dispersion/budget.svg|png`; returns the section.
pub fn firing_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, dir) = run_study(DISPERSION, "studies/dispersion.json", opts)?;
    let stats_opts = statistics::Options {
        metrics: vec!["jump".into(), "gamma_exit".into()],
        range: Some(RANGE),
        ..statistics::Options::default()
    };
    let s = statistics::summarize_dir(&dir, &stats_opts)?;
    statistics::write(&dir, &s)?;
    let sheet = plot::summary::spread(&s, "studies/dispersion.json", &[]);
    plot::charts::write_svg_png(&sheet, &dir, "stats")?;
    let sens_opts = sensitivity::Options { metrics: vec!["jump".into()], ..sensitivity::Options::default() };
    let a = sensitivity::analyze_dir(&dir, &sens_opts)?;
    sensitivity::write(&dir, &a)?;
    let budget = plot::summary::sensitivity(&a, "studies/dispersion.json (the jump's variance budget)");
    plot::charts::write_svg_png(&budget, &dir, "budget")?;
    let (sample, _) = plan.sample.as_ref().expect("the dispersion study samples");
    let params: Vec<String> = sample.params.iter().map(|p| p.field.path.clone()).collect();

    // The paper's gun as it is (the charge section's quintic study).
    let quintic = crate::output::parquet::read(&opts.out_dir.join("charge_quintic/cases.parquet"))?;
    let pick = |n: &str| -> anyhow::Result<f64> {
        let bore = crate::output::parquet::axis_column(&quintic, "bore_moment")?;
        let col = crate::output::parquet::f64_column(&quintic, n)?;
        let r = bore.iter().position(|b| value_text(b) == "paper").ok_or_else(|| anyhow::anyhow!("no paper case"))?;
        Ok(col[r].unwrap_or(f64::NAN))
    };
    let (q_exit, q_rate, q_jump) = (pick("gamma_exit")?, pick("jump_rate")?, pick("jump")?);
    let mut out = String::new();
    let _ = writeln!(out, "## Firing accuracy: the jump and its round-to-round dispersion\n");
    let _ = writeln!(
        out,
        "What the shot carries away of the vibration is the jump (`docs/model.md` section 10): γ at exit plus the muzzle's turning rate times the projectile's distance from the trunnion over its speed, γ + γ̇·x_p/v. For the paper's gun the second term ({} mrad) is {:.2} times γ at exit ({} mrad): the jump is {} mrad (`charge_quintic/`, and beside `gamma_exit` in every figure's table above). A constant jump is taken out by the firing table; what spoils accuracy is how much it varies from round to round.\n",
        mrad(q_rate),
        q_rate / q_exit,
        mrad(q_exit),
        mrad(q_jump)
    );
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/dispersion.json` ({} cases); `backlash stats results/dispersion --metric jump,gamma_exit --range {RANGE}` (σ with n − 1 and the probable error PE = 0.6745·σ, each with its 95 % chi-square interval, from the design's {} A and B rows per layout) and `backlash sensitivity results/dispersion --metric jump`. The cases table is not committed: `backlash reproduce` writes it again.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases,
        2 * sample.settings.n
    );
    let _ = writeln!(out, "![The spread of the jump](dispersion/stats.svg)\n");
    let _ = writeln!(
        out,
        "| formulation | e (m) | d (m) | mean jump (mrad) | σ jump (mrad, 95 % CI) | PE jump (mrad, 95 % CI) | PE at 10 km (m) | σ gamma_exit (mrad) | PE gamma_exit at 10 km (m) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    let mut combos: Vec<Vec<String>> = Vec::new();
    for r in s.rows.iter().filter(|r| r.metric == "jump") {
        combos.push(r.per.iter().map(|(_, v)| value_text(v)).collect());
    }
    for per in &combos {
        let (Some(j), Some(g)) = (row(&s, per, "jump"), row(&s, per, "gamma_exit")) else { continue };
        let d = &j.dispersion;
        let _ = writeln!(
            out,
            "| `{}` | {} | {} | {} | {} ({}–{}) | {} ({}–{}) | {:.4} | {} | {:.4} |",
            per[0],
            per[1],
            per[2],
            mrad(j.mean),
            mrad(j.sd),
            mrad(d.sd_lo),
            mrad(d.sd_hi),
            mrad(d.pe),
            mrad(d.pe_lo),
            mrad(d.pe_hi),
            d.pe_at_range.unwrap_or(f64::NAN),
            mrad(g.sd),
            g.dispersion.pe_at_range.unwrap_or(f64::NAN),
        );
    }
    let _ = writeln!(out);
    // The budget: total indices of the jump, per layout.
    let _ = writeln!(out, "![The variance budget of the jump](dispersion/budget.svg)\n");
    let short = |p: &str| p.trim_start_matches("pressure.interior_ballistics.").to_string();
    let mut header = vec!["formulation".to_string(), "e (m)".into(), "d (m)".into()];
    header.extend(params.iter().map(|p| format!("ST `{}`", short(p))));
    let _ = writeln!(out, "| {} |", header.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(header.len()));
    let mut leading: Vec<(String, f64)> = Vec::new();
    for per in &combos {
        let mut cells = per.iter().map(|c| c.to_string()).collect::<Vec<_>>();
        cells[0] = format!("`{}`", cells[0]);
        let mut best = (String::new(), f64::NEG_INFINITY);
        for p in &params {
            let st = a
                .rows
                .iter()
                .find(|r| {
                    r.metric == "jump"
                        && &r.param == p
                        && r.per.iter().map(|(_, v)| value_text(v)).collect::<Vec<_>>() == *per
                })
                .and_then(|r| match r.values {
                    Values::Sobol { st, st_conf, .. } => Some((st, st_conf)),
                    Values::Morris { .. } => None,
                });
            match st {
                Some((st, c)) => {
                    if st > best.1 {
                        best = (short(p), st);
                    }
                    cells.push(format!("{st:.3} ± {c:.3}"));
                }
                None => cells.push("—".into()),
            }
        }
        leading.push(best);
        let _ = writeln!(out, "| {} |", cells.join(" | "));
    }
    let _ = writeln!(out);
    let lead = &leading[0].0;
    if leading.iter().all(|(p, _)| p == lead) {
        let lo = leading.iter().map(|(_, st)| *st).fold(f64::INFINITY, f64::min);
        let _ = writeln!(
            out,
            "In every layout `{lead}` drives the jump's variance (its total index at least {lo:.2}); the budget says where a tighter tolerance pays first.{}\n",
            if lead == "m" {
                " A 0.3 % spread of the projectile's mass moves the exit time, the exit velocity and the projectile's own moment arms together; the charge's temperature, the shot-start pressure and the lot's burning rate share the rest."
            } else {
                ""
            }
        );
    } else {
        let each: Vec<String> =
            combos.iter().zip(&leading).map(|(c, (p, st))| format!("`{p}` ({st:.2}) for {}", c.join(", "))).collect();
        let _ = writeln!(out, "The largest total index: {}.\n", each.join("; "));
    }

    // The layout with the smallest spread.
    let text = OPTIMIZE_DISPERSION;
    let oplan = OptimizePlan::from_text(text, "studies/optimize_dispersion.json", Path::new("studies"))?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.jobs.max(1)).build()?;
    let report = pool.install(|| optimize::run(&oplan))?;
    anyhow::ensure!(report.feasible, "the dispersion optimisation found no feasible design:\n{}", report.text(&oplan));
    let odir = opts.out_dir.join(&oplan.name);
    optimize::write(&report, &oplan, &odir)?;
    plot::optimize::write_figures(&odir)?;
    let base: serde_json::Value = serde_json::from_str(text)?;
    let x: Vec<f64> = report.variables.iter().map(|(_, v)| *v).collect();
    let ends = report
        .starts
        .iter()
        .filter(|o| o.feasible)
        .map(|o| o.eval.objective)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let _ = writeln!(out, "### The layout with the smallest spread\n");
    let _ = writeln!(
        out,
        "{}\n\nFile `studies/optimize_dispersion.json`, as `backlash optimize studies/optimize_dispersion.json` (objective `jump` with `agg: \"sd\"`, COBYLA from {} starts); tables in `optimize_dispersion/`.\n",
        base["description"].as_str().unwrap_or(""),
        report.starts.len()
    );
    let _ = writeln!(
        out,
        "Optimum: e = {:.5} m, d = {:.5} m, k = {:.5e} N·m/rad, where σ of the jump over the {} rounds is {} mrad (PE {:.4} m at 10 km), against {} mrad at the box's centre. {} of {} starts reached it (within 1e-6), in {} evaluations; the feasible starts ended between {} and {} mrad.\n",
        x[0],
        x[1],
        x[2],
        report.cases_per_design,
        mrad_sig(report.objective),
        crate::analysis::stats::PE_PER_SD * report.objective * RANGE,
        mrad_sig(report.at_start.1.objective),
        report.at_best.len(),
        report.starts.len(),
        report.evaluations,
        mrad_sig(ends.0),
        mrad_sig(ends.1)
    );
    out.push_str(&super::optimum::optimum_table(&report, "σ jump (objective)", |v| format!("{} mrad", mrad_sig(v))));
    let place: Vec<String> = oplan
        .variables
        .iter()
        .zip(&x)
        .map(|(v, &x)| format!("{} at {:.1} % of its range", v.name, 100.0 * v.coord.unit(x)))
        .collect();
    let at_bound: Vec<&str> =
        oplan.variables.iter().zip(&x).filter(|(v, &x)| v.coord.at_bound(x)).map(|(v, _)| v.name.as_str()).collect();
    let active: Vec<&str> = report.constraints.iter().filter(|c| c.active).map(|c| c.metric.as_str()).collect();
    let _ = writeln!(
        out,
        "\n{} ({}), and {}. The spread is smallest where the layout's moments make the jump's response to the rounds' variations cancel between its terms: a valley of the landscape rather than a bowl (along it e, d and k trade against each other at nearly the same σ), which is why the starts end apart. At the paper's layout the same variations spread the jump {} times as much (the dispersion study's σ under the gas momentum).\n",
        if at_bound.is_empty() { "Every variable ends inside its box".to_string() } else { format!("At a bound: {}", at_bound.join(", ")) },
        place.join(", "),
        if active.is_empty() { "no constraint is active".to_string() } else { format!("the constraint on {} is active", active.join(", ")) },
        combos
            .iter()
            .find(|p| p[0] == "gas_momentum" && p[1] == "0.03" && p[2] == "0.03")
            .and_then(|p| row(&s, p, "jump"))
            .map_or("—".into(), |r| format!("{:.1}", r.sd / report.objective))
    );
    Ok(out)
}
