//! The report's sampled studies: which parameter drives the backlash angle
//! (Sobol' indices, `studies/sensitivity.json`) and how manufacturing
//! tolerances spread it (`studies/tolerances.json`).

use std::fmt::Write as _;

use super::{run_study, Options};
use crate::plot;
use crate::sensitivity::{self, Analysis, Values};
use crate::statistics::{self, Limit, Summary};

pub const SENSITIVITY: &str = include_str!("../../studies/sensitivity.json");
pub const TOLERANCES: &str = include_str!("../../studies/tolerances.json");

/// The limits the tolerance study is judged by (its description states them).
pub const TOLERANCE_LIMITS: [&str; 2] = ["|gamma_exit|<=0.65e-3", "abs_max<=1.6e-3"];

fn sobol(a: &Analysis, per: &str, metric: &str, param: &str) -> (f64, f64, f64, f64) {
    a.rows
        .iter()
        .find(|r| r.per[0].1.to_string().trim_matches('"') == per && r.metric == metric && r.param == param)
        .map(|r| match r.values {
            Values::Sobol { s1, s1_conf, st, st_conf } => (s1, s1_conf, st, st_conf),
            Values::Morris { .. } => (f64::NAN, f64::NAN, f64::NAN, f64::NAN),
        })
        .unwrap_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN))
}

fn formulations(a: &[(String, crate::gun::field::FieldValue)]) -> String {
    a.iter().map(|(_, v)| v.to_string().trim_matches('"').to_string()).collect::<Vec<_>>().join(", ")
}

/// The distinct combinations of the `per` axes, in order of appearance.
fn combinations<'a>(per: impl Iterator<Item = &'a [(String, crate::gun::field::FieldValue)]>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for p in per {
        let p = formulations(p);
        if !out.contains(&p) {
            out.push(p);
        }
    }
    out
}

/// Runs the sensitivity study and writes its section.
pub fn sensitivity_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, dir) = run_study(SENSITIVITY, "studies/sensitivity.json", opts)?;
    let a = sensitivity::analyze_dir(&dir, &sensitivity::Options::default())?;
    sensitivity::write(&dir, &a)?;
    let sheet = plot::summary::sensitivity(&a, "studies/sensitivity.json");
    plot::charts::write_svg_png(&sheet, &dir, "sensitivity")?;
    let (s, _) = plan.sample.as_ref().expect("the sensitivity study samples");
    let params: Vec<String> = s.params.iter().map(|p| p.field.path.clone()).collect();
    let mut out = String::new();
    let _ = writeln!(out, "## Which parameter drives the backlash angle: Sobol' indices\n");
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/sensitivity.json` ({} cases: {} base rows × {} rows × 2 formulations); indices as `backlash sensitivity results/sensitivity`: first order S1 (Saltelli 2010), total ST (Jansen), the variance of the A and B rows together, ± the 95 % half-width from {} bootstrap resamples of the base rows. S1 is the share of the metric's variance that the parameter causes alone, ST the share it takes part in, interactions included; ST − S1 is its share through interactions. The cases table is not committed (about 4 MB): `backlash reproduce` writes it again.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases,
        s.settings.n,
        s.base.len() / s.settings.n as usize,
        a.bootstrap.resamples
    );
    let _ = writeln!(out, "![Sobol' indices](sensitivity/sensitivity.svg)\n");
    let pers = combinations(a.rows.iter().map(|r| r.per.as_slice()));
    for per in &pers {
        let _ = writeln!(out, "### `bore_moment = \"{per}\"`\n");
        let _ = writeln!(out, "| parameter | gamma_exit S1 | gamma_exit ST | abs_max S1 | abs_max ST |");
        let _ = writeln!(out, "|---|---|---|---|---|");
        // Small indices in scientific form: 0.000 would hide how small.
        let cell = |x: f64, c: f64| {
            if x.abs() < 5e-4 {
                format!("{x:.1e} ± {c:.1e}")
            } else {
                format!("{x:.3} ± {c:.3}")
            }
        };
        for p in &params {
            let g = sobol(&a, per, "gamma_exit", p);
            let m = sobol(&a, per, "abs_max", p);
            let _ = writeln!(
                out,
                "| `{p}` | {} | {} | {} | {} |",
                cell(g.0, g.1),
                cell(g.2, g.3),
                cell(m.0, m.1),
                cell(m.2, m.3)
            );
        }
        for metric in ["gamma_exit", "abs_max"] {
            let mut ranked: Vec<(&String, f64, f64)> = params
                .iter()
                .map(|p| {
                    let x = sobol(&a, per, metric, p);
                    (p, x.2, x.3)
                })
                .collect();
            ranked.sort_by(|x, y| y.1.total_cmp(&x.1));
            let rest: f64 = ranked[2..].iter().map(|x| x.1).sum();
            // Below 1e-9 an index is the integrator's own noise, not an effect.
            let zero: Vec<String> = ranked.iter().filter(|x| x.1.abs() < 1e-9).map(|x| format!("`{}`", x.0)).collect();
            let _ = write!(
                out,
                "\n**{metric}**: `{}` matters most (ST = {:.3} ± {:.3}), then `{}` ({:.3} ± {:.3}); the other {} together add ST = {:.3}.",
                ranked[0].0, ranked[0].1, ranked[0].2, ranked[1].0, ranked[1].1, ranked[1].2, ranked.len() - 2, rest
            );
            if !zero.is_empty() {
                let why = if metric == "gamma_exit" && zero.iter().any(|z| z == "`b`") {
                    "; b shapes the after-effect force, which starts only when the shot has left, so the angle at exit cannot depend on it"
                } else {
                    ""
                };
                let _ = write!(
                    out,
                    " {} leave{} it unchanged beyond the integrator's tolerance (ST < 1e-9{why}).",
                    zero.join(", "),
                    if zero.len() == 1 { "s" } else { "" }
                );
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(out);
    }
    Ok(out)
}

fn mrad(x: f64) -> String {
    format!("{:.4}", x * 1e3)
}

fn spread_rows<'a>(s: &'a Summary, per: &str) -> Vec<&'a statistics::Row> {
    let mut seen = Vec::new();
    s.rows
        .iter()
        .filter(|r| formulations(&r.per) == per)
        .filter(|r| {
            let new = !seen.contains(&r.metric);
            seen.push(r.metric.clone());
            new
        })
        .collect()
}

/// Runs the tolerance study and writes its section.
pub fn tolerances_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, dir) = run_study(TOLERANCES, "studies/tolerances.json", opts)?;
    let limits: Vec<Limit> = TOLERANCE_LIMITS.iter().map(|l| Limit::parse(l)).collect::<anyhow::Result<_>>()?;
    let stats_opts = statistics::Options { limits: limits.clone(), ..statistics::Options::default() };
    let s = statistics::summarize_dir(&dir, &stats_opts)?;
    statistics::write(&dir, &s)?;
    let sheet = plot::summary::spread(&s, "studies/tolerances.json", &limits);
    plot::charts::write_svg_png(&sheet, &dir, "stats")?;
    let (sample, _) = plan.sample.as_ref().expect("the tolerance study samples");
    let mut out = String::new();
    let _ = writeln!(out, "## Manufacturing tolerances: the spread of the backlash angle\n");
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/tolerances.json` ({} cases: a {}-row Latin hypercube, seed {}, per formulation); statistics as `backlash stats results/tolerances {}`: sd with n − 1, quantiles interpolated between order statistics (NumPy's default), the share breaking each limit with its 95 % Wilson interval. The cases table is not committed (about 5 MB): `backlash reproduce` writes it again.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases,
        sample.settings.n,
        sample.settings.seed,
        TOLERANCE_LIMITS.iter().map(|l| format!("--limit '{l}'")).collect::<Vec<_>>().join(" ")
    );
    let _ = writeln!(out, "![Spread over tolerances](tolerances/stats.svg)\n");
    let _ = writeln!(out, "| formulation | metric | mean (mrad) | sd | 1 % | 5 % | median | 95 % | 99 % | max |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|");
    let pers = combinations(s.rows.iter().map(|r| r.per.as_slice()));
    for per in &pers {
        for r in spread_rows(&s, per) {
            let q: Vec<String> = r.quantiles.iter().map(|&x| mrad(x)).collect();
            let _ = writeln!(
                out,
                "| `{per}` | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.metric,
                mrad(r.mean),
                mrad(r.sd),
                q[0],
                q[1],
                q[2],
                q[3],
                q[4],
                mrad(r.max)
            );
        }
    }
    let _ = writeln!(out, "\n| formulation | limit | guns breaking it | share (95 % Wilson interval) |");
    let _ = writeln!(out, "|---|---|---|---|");
    for per in &pers {
        for r in s.rows.iter().filter(|r| formulations(&r.per) == *per) {
            if let Some(b) = &r.breaks {
                let _ = writeln!(
                    out,
                    "| `{per}` | `{}` | {} of {} | {:.2} % ({:.2}–{:.2} %) |",
                    b.limit,
                    b.n_break,
                    r.n,
                    b.fraction * 100.0,
                    b.lo * 100.0,
                    b.hi * 100.0
                );
            }
        }
    }
    // The numbers in words, per formulation.
    let _ = writeln!(out);
    for per in &pers {
        let rows = spread_rows(&s, per);
        let get = |m: &str| rows.iter().find(|r| r.metric == m);
        if let (Some(g), Some(m)) = (get("gamma_exit"), get("abs_max")) {
            let _ = writeln!(
                out,
                "Under `{per}` the tolerances spread the backlash angle at the muzzle to {} ± {} mrad (sd; 1-99 % range {}-{} mrad, {:.1} % of the mean either way at 2 sd) and the largest excursion to {} ± {} mrad.",
                mrad(g.mean),
                mrad(g.sd),
                mrad(g.quantiles[0]),
                mrad(g.quantiles[4]),
                200.0 * g.sd / g.mean.abs(),
                mrad(m.mean),
                mrad(m.sd)
            );
        }
    }
    if let [p0, p1] = pers.as_slice() {
        let mean = |per: &str, m: &str| spread_rows(&s, per).iter().find(|r| r.metric == m).map(|r| (r.mean, r.sd));
        for m in ["gamma_exit", "abs_max"] {
            if let (Some((a, sa)), Some((b, sb))) = (mean(p0, m), mean(p1, m)) {
                let _ = writeln!(
                    out,
                    "\nThe two formulations' mean {m} differ by {} mrad: {:.1} times the spread the tolerances cause (sd {} and {} mrad).",
                    mrad((b - a).abs()),
                    (b - a).abs() / sa.max(sb),
                    mrad(sa),
                    mrad(sb)
                );
            }
        }
    }
    Ok(out)
}
