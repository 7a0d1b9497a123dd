//! The report's sampled studies: which parameter drives the backlash angle
//! (Sobol' indices, `studies/sensitivity.json`) and how manufacturing
//! tolerances spread it (`studies/tolerances.json`).

use std::fmt::Write as _;

use super::{run_study, Options};
use crate::output::parquet::{axis_column, f64_column, read};
use crate::plot;
use crate::sensitivity::{self, Analysis, Values};
use crate::statistics::{self, Summary};

pub const SENSITIVITY: &str = include_str!("../../studies/sensitivity.json");
pub const TOLERANCES: &str = include_str!("../../studies/tolerances.json");

/// The limits the tolerance study's exceedance is tabulated at, relative to
/// the nominal gun's value of each metric (+2 % … +20 %); the curve spans
/// 0 to 30 %.
pub const TOLERANCE_STEPS: [f64; 4] = [0.02, 0.05, 0.10, 0.20];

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

/// Runs the tolerance study and writes its section: the spread, and the
/// share of guns whose |metric| exceeds the nominal gun's by more than a
/// given fraction, as a curve over that fraction (a limit's place decides
/// the share it reports, so the curve, not one number).
pub fn tolerances_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, dir) = run_study(TOLERANCES, "studies/tolerances.json", opts)?;
    // The nominal gun under both formulations (no tolerance).
    let (_, ndir) = run_study(super::CHARGE_QUINTIC, "studies/charge_quintic.json", opts)?;
    let stats_opts = statistics::Options::default();
    let s = statistics::summarize_dir(&dir, &stats_opts)?;
    statistics::write(&dir, &s)?;
    let sheet = plot::summary::spread(&s, "studies/tolerances.json", &[]);
    plot::charts::write_svg_png(&sheet, &dir, "stats")?;
    let (sample, _) = plan.sample.as_ref().expect("the tolerance study samples");
    let cases = read(&dir.join("cases.parquet"))?;
    let nominal = read(&ndir.join("cases.parquet"))?;
    let bore = axis_column(&cases, "bore_moment")?;
    let nbore = axis_column(&nominal, "bore_moment")?;
    let text = |v: &crate::gun::field::FieldValue| v.to_string().trim_matches('"').to_string();
    let metrics = ["gamma_exit", "abs_max"];
    // (formulation, metric) → (|nominal|, the tolerance sample's |values|).
    let mut sets: Vec<(String, &str, f64, Vec<f64>)> = Vec::new();
    for b in ["paper", "gas_momentum"] {
        for m in metrics {
            let col = f64_column(&cases, m)?;
            let xs: Vec<f64> =
                (0..cases.height()).filter(|&r| text(&bore[r]) == b).filter_map(|r| col[r]).map(f64::abs).collect();
            let ncol = f64_column(&nominal, m)?;
            let nom = (0..nominal.height()).find(|&r| text(&nbore[r]) == b).and_then(|r| ncol[r]).map(f64::abs);
            let nom = nom.ok_or_else(|| anyhow::anyhow!("no nominal {m} for {b}"))?;
            sets.push((b.to_string(), m, nom, xs));
        }
    }
    let share_above = |xs: &[f64], limit: f64| xs.iter().filter(|&&x| x > limit).count();
    // The curve: 0 to 30 % above nominal in 0.5 % steps.
    let mut curves = Vec::new();
    let mut key = Vec::new();
    for (k, (b, m, nom, xs)) in sets.iter().enumerate() {
        let points: Vec<(f64, f64)> = (0..=60)
            .map(|i| {
                let r = i as f64 * 0.005;
                (100.0 * r, 100.0 * share_above(xs, nom * (1.0 + r)) as f64 / xs.len() as f64)
            })
            .collect();
        let colour = crate::plot::render::qualitative(k);
        curves.push(crate::plot::Curve { color: colour, points });
        key.push((format!("|{m}|, {b}"), colour));
    }
    let fig = crate::plot::Figure {
        title: "Guns built to tolerance whose angle exceeds the nominal gun's by more than a margin".into(),
        note: None,
        x_label: "limit above the nominal gun's value (%)".into(),
        y_label: "guns exceeding it (%)".into(),
        columns: 1,
        panels: vec![crate::plot::Panel { title: "studies/tolerances.json".into(), curves }],
        key: crate::plot::Key::Entries(key),
    };
    plot::render::write_svg_png(&fig, &dir, "exceedance")?;
    let mut out = String::new();
    let _ = writeln!(out, "## Manufacturing tolerances: the spread of the backlash angle\n");
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/tolerances.json` ({} cases: a {}-row Latin hypercube, seed {}, per formulation); statistics as `backlash stats results/tolerances`: sd with n − 1, quantiles interpolated between order statistics (NumPy's default). The cases table is not committed (about 5 MB): `backlash reproduce` writes it again.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases,
        sample.settings.n,
        sample.settings.seed,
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
    // The exceedance, relative to nominal: where a limit is put decides the
    // share, so the share at several places and the curve over them.
    let _ = writeln!(
        out,
        "\n![Exceedance over the limit](tolerances/exceedance.svg)\n\nA limit on an angle decides the share of guns it rejects by where it is put, so the share is given over the limit's place, relative to the nominal gun (`studies/charge_quintic.json`: no tolerance): a limit at +x % rejects the guns whose |angle| exceeds the nominal's by more than x %. Shares with their 95 % Wilson interval.\n"
    );
    let mut header = vec!["formulation".to_string(), "metric".into(), "nominal (mrad)".into()];
    header.extend(TOLERANCE_STEPS.iter().map(|r| format!("above +{:.0} %", 100.0 * r)));
    let _ = writeln!(out, "| {} |", header.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(header.len()));
    let z = crate::analysis::z_value(0.95);
    for (b, m, nom, xs) in &sets {
        let mut cells = vec![format!("`{b}`"), format!("\\|{m}\\|"), mrad(*nom)];
        for r in TOLERANCE_STEPS {
            let k = share_above(xs, nom * (1.0 + r));
            let (lo, hi) = crate::analysis::stats::wilson(k, xs.len(), z);
            cells.push(format!("{:.2} % ({:.2}–{:.2})", 100.0 * k as f64 / xs.len() as f64, 100.0 * lo, 100.0 * hi));
        }
        let _ = writeln!(out, "| {} |", cells.join(" | "));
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
