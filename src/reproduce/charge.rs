//! The report's section "The pressure from the charge"
//! (`studies/charge_temperature.json` beside `studies/charge_quintic.json`):
//! p(t) of the charge at ten temperatures beside the paper's quintic, the
//! interior-ballistics figures, and how the backlash angle at the muzzle and
//! the jump move with the charge temperature. Everything from the tables.

use std::fmt::Write as _;

use super::{run_study, Options};
use crate::output::parquet::{axis_column, f64_column, read, u64_column};
use crate::plot::render::sequential;
use crate::plot::{self, Curve, Figure, Key, Panel};

pub const CHARGE_TEMPERATURE: &str = include_str!("../../studies/charge_temperature.json");
pub const CHARGE_QUINTIC: &str = include_str!("../../studies/charge_quintic.json");

const TEMPERATURE: &str = "pressure.interior_ballistics.charge_temperature";
const KELVIN: f64 = 273.15;

/// One case's row: formulation, charge temperature (K; NaN for the
/// quintic) and its columns.
struct Row {
    id: u64,
    bore: String,
    temperature: f64,
    v0: f64,
    p_max: f64,
    t_p_max: f64,
    t_exit: f64,
    t_ignition: f64,
    gamma_exit: f64,
    jump: f64,
    jump_rate: f64,
}

fn rows(dir: &std::path::Path, temperature: bool) -> anyhow::Result<Vec<Row>> {
    let df = read(&dir.join("cases.parquet"))?;
    let ids = u64_column(&df, "case_id")?;
    let bore: Vec<String> =
        axis_column(&df, "bore_moment")?.iter().map(|v| v.to_string().trim_matches('"').to_string()).collect();
    let col = |n: &str| -> anyhow::Result<Vec<f64>> {
        Ok(f64_column(&df, n)?.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    };
    let temp = if temperature { col(TEMPERATURE)? } else { vec![f64::NAN; df.height()] };
    let (v0, pm, tpm, te, ti, ge, j, jr) = (
        col("muzzle_velocity")?,
        col("p_max")?,
        col("t_p_max")?,
        col("t_exit")?,
        col("t_ignition")?,
        col("gamma_exit")?,
        col("jump")?,
        col("jump_rate")?,
    );
    Ok((0..df.height())
        .map(|r| Row {
            id: ids[r],
            bore: bore[r].clone(),
            temperature: temp[r],
            v0: v0[r],
            p_max: pm[r],
            t_p_max: tpm[r],
            t_exit: te[r],
            t_ignition: ti[r],
            gamma_exit: ge[r],
            jump: j[r],
            jump_rate: jr[r],
        })
        .collect())
}

/// `(t in ms, value × scale)` of case `id`'s series column `name`, where
/// the value is defined (p and ψ are NaN after exit).
fn curve(series: &polars::prelude::DataFrame, id: u64, name: &str, scale: f64) -> anyhow::Result<Vec<(f64, f64)>> {
    let (sid, t, v) = (u64_column(series, "case_id")?, f64_column(series, "t")?, f64_column(series, name)?);
    Ok((0..sid.len())
        .filter(|&i| sid[i] == id)
        .filter_map(|i| {
            let (t, v) = (t[i]?, v[i]?);
            (v.is_finite()).then_some((t * 1e3, v * scale))
        })
        .collect())
}

/// Runs both studies, draws `charge_temperature/pressure.svg|png` and
/// `charge_temperature/gamma.svg|png`, returns the section.
pub fn charge_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, dir) = run_study(CHARGE_TEMPERATURE, "studies/charge_temperature.json", opts)?;
    let (_, qdir) = run_study(CHARGE_QUINTIC, "studies/charge_quintic.json", opts)?;
    let rows = rows(&dir, true)?;
    let quintic = rows_of(&qdir)?;
    let series = read(&dir.join("series.parquet"))?;
    let qseries = read(&qdir.join("series.parquet"))?;
    let temps: Vec<f64> = {
        let mut t: Vec<f64> = rows.iter().map(|r| r.temperature).collect();
        t.sort_by(f64::total_cmp);
        t.dedup();
        t
    };
    let shade = |t: f64| sequential((t - temps[0]) / (temps[temps.len() - 1] - temps[0]));
    let celsius = |t: f64| {
        let c = (t - KELVIN).round();
        if c == 0.0 {
            "0 °C".to_string()
        } else {
            format!("{c:+} °C")
        }
    };
    // p(t): the charge at every temperature, and the quintic (black).
    let paper_rows: Vec<&Row> = rows.iter().filter(|r| r.bore == "paper").collect();
    let mut curves: Vec<Curve> = Vec::new();
    for r in &paper_rows {
        curves.push(Curve { color: shade(r.temperature), points: curve(&series, r.id, "p", 1e-6)? });
    }
    let q = quintic.iter().find(|r| r.bore == "paper").ok_or_else(|| anyhow::anyhow!("no quintic case"))?;
    curves.push(Curve { color: (0, 0, 0), points: curve(&qseries, q.id, "p", 1e-6)? });
    let mut entries: Vec<(String, plot::Rgb)> = temps.iter().map(|&t| (celsius(t), shade(t))).collect();
    entries.push(("the paper's quintic".into(), (0, 0, 0)));
    let fig = Figure {
        title: "Mean bore pressure from the charge (14/7, 5.5 kg) and the paper's quintic".into(),
        note: None,
        x_label: "t (ms)".into(),
        y_label: "p (MPa)".into(),
        columns: 1,
        panels: vec![Panel { title: "pressure until the projectile leaves the muzzle".into(), curves }],
        key: Key::Entries(entries.clone()),
    };
    plot::render::write_svg_png(&fig, &dir, "pressure")?;
    // γ(t) at every temperature, one panel per formulation.
    let mut panels = Vec::new();
    for b in ["paper", "gas_momentum"] {
        let mut curves = Vec::new();
        for r in rows.iter().filter(|r| r.bore == b) {
            curves.push(Curve { color: shade(r.temperature), points: curve(&series, r.id, "gamma", 1e3)? });
        }
        if let Some(q) = quintic.iter().find(|r| r.bore == b) {
            curves.push(Curve { color: (0, 0, 0), points: curve(&qseries, q.id, "gamma", 1e3)? });
        }
        panels.push(Panel { title: format!("bore_moment = {b}"), curves });
    }
    let fig = Figure {
        title: "γ(t) with the pressure from the charge, −40 °C to +50 °C".into(),
        note: None,
        x_label: "t (ms)".into(),
        y_label: "γ (mrad)".into(),
        columns: panels.len(),
        panels,
        key: Key::Entries(entries),
    };
    plot::render::write_svg_png(&fig, &dir, "gamma")?;

    let mut out = String::new();
    let _ = writeln!(out, "## The pressure from the charge\n");
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/charge_temperature.json` ({} cases; tables and figures in `charge_temperature/`), beside `studies/charge_quintic.json` (the paper's quintic). The pressure is the lumped-parameter interior-ballistics model of `docs/model.md` section 11 (Résal's energy equation with the covolume, the igniter gas, the two-stage form function and the burning law ż = p/I); t_g and ω follow from the charge. Every figure below is a column of the cases tables: `muzzle_velocity`, `p_max` and `t_p_max`, `t_exit` (the bore time t_g), `t_ignition` (the preliminary period before the shot starts at p0 = 30 MPa), `gamma_exit` and `jump` (`docs/model.md` section 10: γ + γ̇·x_p/v at exit).\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases
    );
    let _ = writeln!(out, "![p(t) from the charge and the quintic](charge_temperature/pressure.svg)\n");
    let _ = writeln!(out, "![γ(t) with the charge](charge_temperature/gamma.svg)\n");
    let _ = writeln!(
        out,
        "| pressure | T0 | v0 (m/s) | p_max (MPa) | at (ms) | t_g (ms) | t_ignition (ms) | gamma_exit, paper (mrad) | jump, paper (mrad) | gamma_exit, gas (mrad) | jump, gas (mrad) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
    let line = |out: &mut String, what: &str, t: &str, p: &Row, g: Option<&Row>| {
        let ms = |x: f64| if x.is_nan() { "—".to_string() } else { format!("{:.3}", x * 1e3) };
        let _ = writeln!(
            out,
            "| {what} | {t} | {:.2} | {:.1} | {} | {} | {} | {:.4} | {:.4} | {} | {} |",
            p.v0,
            p.p_max * 1e-6,
            ms(p.t_p_max),
            ms(p.t_exit),
            ms(p.t_ignition),
            p.gamma_exit * 1e3,
            p.jump * 1e3,
            g.map_or("—".into(), |g| format!("{:.4}", g.gamma_exit * 1e3)),
            g.map_or("—".into(), |g| format!("{:.4}", g.jump * 1e3)),
        );
    };
    let gas_of = |rows: &[Row], t: f64| -> Option<usize> {
        rows.iter()
            .position(|r| r.bore == "gas_momentum" && (r.temperature == t || (t.is_nan() && r.temperature.is_nan())))
    };
    if let Some(g) = gas_of(&quintic, f64::NAN) {
        line(&mut out, "the paper's quintic", "—", q, Some(&quintic[g]));
    }
    for p in &paper_rows {
        let g = gas_of(&rows, p.temperature).map(|i| &rows[i]);
        line(&mut out, "charge 14/7", &celsius(p.temperature), p, g);
    }
    let _ = writeln!(out);
    // How the muzzle figures move with temperature (the ends of the sweep).
    let (cold, hot) = (paper_rows[0], paper_rows[paper_rows.len() - 1]);
    // The sweep's temperature nearest 20 °C, where f and I_e are given.
    let conditioned = paper_rows
        .iter()
        .min_by(|a, b| (a.temperature - 293.15).abs().total_cmp(&(b.temperature - 293.15).abs()))
        .copied()
        .unwrap_or(cold);
    let span = hot.temperature - cold.temperature;
    let per10 = |a: f64, b: f64| (b - a) / span * 10.0;
    let _ = writeln!(
        out,
        "From {} to {} the charge gives {:.1} m/s more muzzle velocity ({:+.2} m/s per 10 K, {:+.2} % per 10 K), {:.0} MPa more peak pressure, and leaves {:.3} ms sooner. Against the quintic (v0 = {:.2} m/s, p_max = {:.1} MPa, t_g = {:.3} ms), the charge at {} leaves after {:.3} ms instead of {:.3} ms.\n",
        celsius(cold.temperature),
        celsius(hot.temperature),
        hot.v0 - cold.v0,
        per10(cold.v0, hot.v0),
        100.0 * per10(cold.v0, hot.v0) / cold.v0,
        (hot.p_max - cold.p_max) * 1e-6,
        (cold.t_exit - hot.t_exit) * 1e3,
        q.v0,
        q.p_max * 1e-6,
        q.t_exit * 1e3,
        celsius(conditioned.temperature),
        conditioned.t_exit * 1e3,
        q.t_exit * 1e3,
    );
    for b in ["paper", "gas_momentum"] {
        let mut r: Vec<&Row> = rows.iter().filter(|r| r.bore == b).collect();
        r.sort_by(|x, y| x.temperature.total_cmp(&y.temperature));
        let (c, h) = (r[0], r[r.len() - 1]);
        let _ = writeln!(
            out,
            "Under `{b}`: γ at exit moves from {:.4} to {:.4} mrad ({:+.4} mrad per 10 K) and the jump from {:.4} to {:.4} mrad ({:+.4} mrad per 10 K); of the jump, the muzzle's turning rate γ̇·x_p/v gives {:.4} mrad at {} and {:.4} mrad at {}. A round-to-round spread of 2 K in the charge temperature therefore spreads the jump by about {:.4} mrad.\n",
            c.gamma_exit * 1e3,
            h.gamma_exit * 1e3,
            per10(c.gamma_exit, h.gamma_exit) * 1e3,
            c.jump * 1e3,
            h.jump * 1e3,
            per10(c.jump, h.jump) * 1e3,
            c.jump_rate * 1e3,
            celsius(c.temperature),
            h.jump_rate * 1e3,
            celsius(h.temperature),
            (per10(c.jump, h.jump) * 0.2).abs() * 1e3,
        );
    }
    Ok(out)
}

fn rows_of(dir: &std::path::Path) -> anyhow::Result<Vec<Row>> {
    rows(dir, false)
}
