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
    // The fit's record beside its file, as in `studies/fits/`.
    let scratch = tempfile_dir()?;
    std::fs::write(scratch.join("trial3.csv"), TRIAL_CSV)?;
    let plan = FitPlan::from_text(TRIAL_FIT, "studies/fits/trial_3.json", &scratch)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.jobs.max(1)).build()?;
    let report = pool.install(|| fit::run(&plan, &FitOptions { profile: true }))?;
    let _ = std::fs::remove_dir_all(&scratch);
    anyhow::ensure!(report.ok(), "the committed fit did not converge cleanly:\n{}", report.text());
    let dir = opts.out_dir.join(&plan.name);
    fit::write(&report, &dir)?;
    crate::plot::fit::write_figures(&dir, true)?;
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
    Ok(out)
}

/// A fresh scratch folder for the fit's record.
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("backlash-trial-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
