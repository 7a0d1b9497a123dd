//! The report's opening findings, "What matters to a designer": the model's
//! form against the tolerances, which formulation to trust, why k barely
//! moves the angle at the muzzle, and the jump. Every number is read from
//! the tables the other sections wrote (the figures', the tolerance study's
//! statistics, the sensitivity study's indices, the dispersion study's
//! statistics).

use std::fmt::Write as _;
use std::path::Path;

use polars::prelude::DataFrame;

use crate::gun::field::FieldValue;
use crate::output::parquet::{axis_column, f64_column, read};
use crate::report::FigureSection;

fn text(v: &FieldValue) -> String {
    v.to_string().trim_matches('"').to_string()
}

/// Column `value` of the first row where every `(column, text)` matches.
fn pick(df: &DataFrame, wanted: &[(&str, &str)], value: &str) -> anyhow::Result<f64> {
    let cols: Vec<Vec<FieldValue>> = wanted.iter().map(|(c, _)| axis_column(df, c)).collect::<anyhow::Result<_>>()?;
    let values = f64_column(df, value)?;
    (0..df.height())
        .find(|&r| wanted.iter().zip(&cols).all(|((_, want), col)| text(&col[r]) == *want))
        .and_then(|r| values[r])
        .ok_or_else(|| anyhow::anyhow!("no row {wanted:?} with a `{value}`"))
}

/// The paper gun's row of the stiffness figure (k = 1.8e7) under `bore`.
fn paper_gun(fig2: &FigureSection, bore: &str, value: &str) -> anyhow::Result<f64> {
    pick(&fig2.cases, &[("bore_moment", bore), ("k", "1.8e7")], value)
}

/// The section, from the figures and the tables under `out_dir`.
pub fn headline(out_dir: &Path, figures: &[FigureSection]) -> anyhow::Result<String> {
    let fig2 = figures.iter().find(|f| f.number == 2).ok_or_else(|| anyhow::anyhow!("no Figure 2"))?;
    let (p, g) = (paper_gun(fig2, "paper", "gamma_exit")?, paper_gun(fig2, "gas_momentum", "gamma_exit")?);
    let tol = read(&out_dir.join("tolerances/stats.parquet"))?;
    let (sp, sg) = (
        pick(&tol, &[("bore_moment", "paper"), ("metric", "gamma_exit")], "sd")?,
        pick(&tol, &[("bore_moment", "gas_momentum"), ("metric", "gamma_exit")], "sd")?,
    );
    let sens = read(&out_dir.join("sensitivity/sensitivity.parquet"))?;
    let st = |bore: &str| pick(&sens, &[("bore_moment", bore), ("metric", "gamma_exit"), ("param", "k")], "ST");
    let (kp, kg) = (st("paper")?, st("gas_momentum")?);
    let (t_g, f_n0) = (paper_gun(fig2, "paper", "t_exit")?, paper_gun(fig2, "paper", "f_n0_hz")?);
    let (jp, jg) = (paper_gun(fig2, "paper", "jump")?, paper_gun(fig2, "gas_momentum", "jump")?);
    let disp = read(&out_dir.join("dispersion/stats.parquet"))?;
    let layout = |bore: &str, value: &str| {
        pick(&disp, &[("bore_moment", bore), ("e", "0.03"), ("d", "0.03"), ("metric", "jump")], value)
    };
    let (dsd, dpe) = (layout("gas_momentum", "sd")?, layout("gas_momentum", "pe_at_range")?);
    let mrad = |x: f64| format!("{:.4}", x * 1e3);
    // The claims whose verdict differs between the formulations.
    let mut differ: Vec<String> = Vec::new();
    for f in figures {
        for v in &f.verdicts {
            let other = f.verdicts.iter().find(|w| w.id == v.id && w.per != v.per);
            if other.is_some_and(|w| w.holds != v.holds) && !differ.contains(&v.id) {
                differ.push(v.id.clone());
            }
        }
    }

    let mut out = String::new();
    let _ = writeln!(out, "## What matters to a designer\n");
    let _ = writeln!(
        out,
        "- **The model's form matters more than any tolerance.** For the paper's gun the two moment formulations give a backlash angle at the muzzle of {} mrad (`paper`) and {} mrad (`gas_momentum`): {} mrad apart, {:.0}× and {:.0}× the standard deviation the manufacturing tolerances cause ({} and {} mrad, `studies/tolerances.json`). Which moment acts on the cradle must be settled before any tolerance study means anything.",
        mrad(p),
        mrad(g),
        mrad(g - p),
        (g - p).abs() / sp,
        (g - p).abs() / sg,
        mrad(sp),
        mrad(sg)
    );
    let _ = writeln!(
        out,
        "- **Trust the formulation with the gas's momentum.** With κ = 1 (`gas_momentum`) the moment is the classical dynamic couple of gun dynamics, F·e + F_R·d: the propellant gas, accelerated down the bore and leaving the muzzle after the projectile, carries angular momentum about the trunnion as the projectile does. The paper's κ = 1/(1 + ω/2m) in the bore and 0 after exit drops the gas's share and the whole after-effect's moment. The claims below are judged under both; where they differ ({}) the `gas_momentum` verdict is the one to design by.",
        differ.join(", ")
    );
    let _ = writeln!(
        out,
        "- **The gear's stiffness barely moves the angle at the muzzle.** k's total Sobol' index for `gamma_exit` is {kp:.1e} (`paper`) and {kg:.1e} (`gas_momentum`) (`studies/sensitivity.json`): the bore time, t_g = {:.1} ms, is short against the natural period 1/f_n0 = {:.1} ms, so by exit the elevating part has only begun its first swing, driven by the firing moment against its inertia, and the gear has hardly been loaded yet. k sets what follows (the largest excursion, the frequency), not the angle the shot leaves at.",
        t_g * 1e3,
        1e3 / f_n0
    );
    let _ = writeln!(
        out,
        "- **What the shot carries away is the jump, and what matters is its spread.** γ + γ̇·x_p/v at exit is {} mrad (`paper`) and {} mrad (`gas_momentum`), {:.1}× and {:.1}× γ at exit: the muzzle's turning rate counts as much as the angle. A constant jump is in the firing table; from round to round (charge temperature and mass, shot-start pressure, projectile mass, the lot's burning rate: `studies/dispersion.json`) it spreads by σ = {} mrad at the paper's layout with the gas's momentum, a probable error of {:.3} m at 10 km, most of it from the projectile's mass (*Firing accuracy* below).\n",
        mrad(jp),
        mrad(jg),
        jp / p,
        jg / g,
        mrad(dsd),
        dpe
    );
    Ok(out)
}
