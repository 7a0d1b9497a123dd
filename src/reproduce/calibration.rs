//! The report's calibration section (`studies/fits/trial_3.json`): the
//! synthetic firing trial fitted from the preset's values, its figure, the
//! parameter table beside the truth, and the correlations.

use std::fmt::Write as _;

use super::Options;
use crate::fit::{self, plan::FitPlan, FitOptions};

/// The fit file, its record and the gun that made the record, compiled in
/// so `reproduce` works from any directory.
pub const TRIAL_FIT: &str = include_str!("../../studies/fits/trial_3.json");
pub const TRIAL_CSV: &str = include_str!("../../studies/fits/trial3.csv");
pub const TRIAL_GUN: &str = include_str!("../../studies/fits/trial_gun.json");
/// The trial the fitted model cannot reproduce, its record and its gun.
pub const MODEL_ERROR_FIT: &str = include_str!("../../studies/fits/trial_model_error.json");
pub const MODEL_ERROR_CSV: &str = include_str!("../../studies/fits/trial_drift.csv");
pub const MODEL_ERROR_GUN: &str = include_str!("../../studies/fits/trial_gun_charge.json");

/// The true value of a fitted parameter (offsets: the record has none).
fn truth(gun: &serde_json::Value, param: &str) -> Option<f64> {
    if param.starts_with("offset:") {
        return Some(0.0);
    }
    match param.split_once('.') {
        Some((a, b)) => gun[a][b].as_f64(),
        None => gun[param].as_f64(),
    }
}

/// Runs the fit into `opts.out_dir/<name>/` (with profiles), draws its
/// figures and returns the section.
pub fn calibration_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, report) = run_fit(opts, TRIAL_FIT, "studies/fits/trial_3.json", ("trial3.csv", TRIAL_CSV))?;
    anyhow::ensure!(report.ok(), "the committed fit did not converge cleanly:\n{}", report.text());
    let gun: serde_json::Value = serde_json::from_str(TRIAL_GUN)?;

    let mut out = String::new();
    let _ = writeln!(out, "## Calibrating to a firing trial\n");
    let _ = writeln!(
        out,
        "A synthetic firing trial made by the engine itself: the gun of `studies/fits/trial_gun.json` (k = 2.3e7 N·m/rad, ζ0 = 0.14, K_b = 2600 N·s²/m², the gas momentum included), its γ(t) and X(t) sampled at 2 kHz from the dense output with seeded Gaussian noise of 2e-5 rad and 1 mm (`studies/fits/README.md` gives the command), and a radar muzzle velocity. `studies/fits/trial_3.json` fits ζ0, k and K_b from the `paper` preset's values (0.1, 1.8e7, 2000) with a sensor offset on X, from {} starts, as `backlash fit studies/fits/trial_3.json --profile`; tables in `{}/`.\n",
        plan.multistart, plan.name
    );
    let _ = writeln!(out, "![data, fitted model and residuals]({}/fit.svg)\n", plan.name);
    let _ =
        writeln!(out, "| parameter | truth | estimate | SE | 95 % interval | profile 95 % | (estimate − truth)/SE |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    for p in &report.params {
        let t = truth(&gun, &p.param).unwrap_or(f64::NAN);
        let (lo, hi) = p.profile.unwrap_or((None, None));
        let show = |x: Option<f64>| x.map_or("open".to_string(), |x| format!("{x:.6e}"));
        let _ = writeln!(
            out,
            "| `{}` | {} | {:.6e} | {:.3e} | [{:.6e}, {:.6e}] | [{}, {}] | {:+.2} |",
            p.param,
            fit::fmt_num(t),
            p.estimate,
            p.se,
            p.ci.0,
            p.ci.1,
            show(lo),
            show(hi),
            (p.estimate - t) / p.se
        );
    }
    let n = report.params.len();
    // How far the profile intervals' ends are from the linearised ones, as
    // a share of the interval's width.
    let apart = report
        .params
        .iter()
        .filter_map(|p| {
            let (lo, hi) = p.profile?;
            let w = p.ci.1 - p.ci.0;
            Some(((lo? - p.ci.0).abs().max((hi? - p.ci.1).abs())) / w)
        })
        .fold(0.0, f64::max);
    let _ = writeln!(
        out,
        "\nχ² = {:.2} for {} residuals and {} parameters (reduced χ² {:.4}); condition number of the scaled Jacobian {:.3}; {} of {} starts reached the optimum; {} solves. Every estimate lies within {:.0} standard errors of the truth, and the profile-likelihood intervals' ends lie within {:.1} % of the interval's width of the linearised ones: near the optimum the model is nearly linear in these parameters.\n",
        report.chi2,
        report.n_residuals,
        n,
        report.reduced_chi2,
        report.condition_number,
        report.at_best.len(),
        report.starts.len(),
        report.solves,
        report.params.iter().map(|p| ((p.estimate - truth(&gun, &p.param).unwrap_or(f64::NAN)) / p.se).abs()).fold(0.0, f64::max).ceil(),
        100.0 * apart,
    );
    let _ = writeln!(out, "Correlations of the estimates:\n");
    let _ = writeln!(
        out,
        "| | {} |",
        report.params.iter().map(|p| format!("`{}`", p.param)).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(out, "|---|{}", "---|".repeat(n));
    for (i, p) in report.params.iter().enumerate() {
        let _ = writeln!(
            out,
            "| `{}` | {} |",
            p.param,
            report.correlation[i].iter().map(|c| format!("{c:+.3}")).collect::<Vec<_>>().join(" | ")
        );
    }
    let _ = writeln!(out, "\n![profile likelihood of each parameter]({}/profiles.svg)\n", plan.name);
    out.push_str(&model_error_section(opts)?);
    Ok(out)
}

/// The fit with a model the trial does not follow (`studies/fits/
/// trial_model_error.json`): what model error does to the estimates, the
/// reduced χ², the residuals and the warnings. The clean fit above is the
/// method's check; this one is what a real trial looks like to it.
fn model_error_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, report) =
        run_fit(opts, MODEL_ERROR_FIT, "studies/fits/trial_model_error.json", ("trial_drift.csv", MODEL_ERROR_CSV))?;
    let dir = opts.out_dir.join(&plan.name);
    let gun: serde_json::Value = serde_json::from_str(MODEL_ERROR_GUN)?;
    // The residuals' structure, from the table the fit wrote.
    let res = crate::output::parquet::read(&dir.join("residuals.parquet"))?;
    let names = crate::output::parquet::axis_column(&res, "dataset")?;
    let normalised = crate::output::parquet::f64_column(&res, "normalised")?;
    let mut out = String::new();
    let _ = writeln!(out, "### When the model is not the trial's\n");
    let _ = writeln!(
        out,
        "{}\n\nThe record (`studies/fits/trial_drift.csv`, `studies/fits/README.md` gives the command) follows a model the fit does not have, as a real trial does: its pressure is the charge's, not the quintic, the gas's momentum acts, and the angle sensor drifts. `backlash fit studies/fits/trial_model_error.json --profile`; tables in `{}/`.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.name
    );
    let _ = writeln!(out, "![data, fitted model and residuals]({}/fit.svg)\n", plan.name);
    let _ = writeln!(out, "| parameter | truth | estimate | SE | profile 95 % | (estimate − truth)/SE |");
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    for p in report.params.iter().filter(|p| !p.param.starts_with("offset:")) {
        let t = truth(&gun, &p.param).unwrap_or(f64::NAN);
        let (lo, hi) = p.profile.unwrap_or((None, None));
        let show = |x: Option<f64>| x.map_or("open".to_string(), |x| format!("{x:.4e}"));
        let _ = writeln!(
            out,
            "| `{}` | {} | {:.4e} | {:.2e} | [{}, {}] | {:+.1} |",
            p.param,
            fit::fmt_num(t),
            p.estimate,
            p.se,
            show(lo),
            show(hi),
            (p.estimate - t) / p.se
        );
    }
    let mut lines = Vec::new();
    for d in &report.datasets {
        match d.scalar {
            Some((model, value, sigma)) => lines.push(format!(
                "`{}`: the model's {} is {} against the record's {} ± {} {}: no parameter of this fit moves it",
                d.dataset,
                d.quantity,
                g4(model),
                fit::fmt_num(value),
                fit::fmt_num(sigma),
                d.unit
            )),
            None => {
                let r: Vec<f64> = (0..res.height())
                    .filter(|&i| names[i].to_string().trim_matches('"') == d.dataset)
                    .filter_map(|i| normalised[i])
                    .collect();
                lines.push(format!(
                    "`{}`: RMS residual {} {} against σ {}, lag-1 autocorrelation of the normalised residuals {:.3} (noise gives about 0)",
                    d.dataset,
                    g4(d.rms),
                    d.unit,
                    fit::fmt_num(plan.datasets.iter().find_map(|x| match x {
                        fit::plan::Dataset::Series(s) if s.name == d.dataset => s.sigma.first().copied(),
                        _ => None,
                    }).unwrap_or(f64::NAN)),
                    fit::lag1_autocorrelation(&r)
                ));
            }
        }
    }
    let worst = report
        .params
        .iter()
        .filter(|p| !p.param.starts_with("offset:"))
        .map(|p| ((p.estimate - truth(&gun, &p.param).unwrap_or(f64::NAN)) / p.se).abs())
        .fold(0.0, f64::max);
    let _ = writeln!(
        out,
        "\nReduced χ² {:.1} for {} degrees of freedom; {} of {} starts reached the optimum. {}.\n\nThe estimates are biased, up to {:.0} standard errors from the truth, although every start agrees and the profiles are as tight and as nearly linear as the clean fit's: agreement of the starts and narrow intervals say the optimum is well determined, not that the model is right. What says it is not: the reduced χ² far above 1, the residuals' structure (correlated from point to point, where noise would not be), and the radar's muzzle velocity, which none of the fitted parameters can move. The fit says so in its warnings:\n",
        report.reduced_chi2,
        report.dof,
        report.at_best.len(),
        report.starts.len(),
        lines.join("; "),
        worst
    );
    for w in &report.warnings {
        let _ = writeln!(out, "- {w}");
    }
    let _ = writeln!(out);
    Ok(out)
}

/// Runs a committed fit (its `text`, named `file`, with its record
/// `(name, contents)` laid beside it as in `studies/fits/`) with profiles
/// into `opts.out_dir/<name>/`, and draws its figures.
fn run_fit(
    opts: &Options,
    text: &str,
    file: &str,
    (csv, contents): (&str, &str),
) -> anyhow::Result<(FitPlan, fit::FitReport)> {
    let scratch = tempfile_dir()?;
    std::fs::write(scratch.join(csv), contents)?;
    let plan = FitPlan::from_text(text, file, &scratch)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.jobs.max(1)).build()?;
    let report = pool.install(|| fit::run(&plan, &FitOptions { profile: true }))?;
    let _ = std::fs::remove_dir_all(&scratch);
    let dir = opts.out_dir.join(&plan.name);
    fit::write(&report, &dir)?;
    crate::plot::fit::write_figures(&dir, true)?;
    Ok((plan, report))
}

/// Four significant digits.
fn g4(x: f64) -> String {
    if x != 0.0 && (x.abs() < 1e-2 || x.abs() >= 1e5) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// A fresh scratch folder for the fit's record.
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("backlash-trial-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
