//! The report's gear-clearance section (`studies/clearance.json`): γ(t) for
//! a few free plays, the backlash angle at the muzzle and the largest
//! excursion against the free play, and the tooth impacts.

use std::fmt::Write as _;

use super::{run_study, Options};
use crate::output::parquet::{axis_column, f64_column, read, u64_column};
use crate::plot::render::qualitative;
use crate::plot::{self, Curve, Figure, Key, Panel};

pub const CLEARANCE: &str = include_str!("../../studies/clearance.json");

/// Total free plays drawn as γ(t), preloaded arrangement, rad.
const DRAWN: [f64; 4] = [0.0, 1.41421e-4, 8.27037e-4, 2e-3];

struct Row {
    id: u64,
    bore: String,
    up: f64,
    down: f64,
    gamma_exit: f64,
    abs_max: f64,
    engagements: f64,
    speed: f64,
    t_free: f64,
}

fn mrad(x: f64) -> String {
    format!("{:.4}", x * 1e3)
}

/// Runs the study, draws `clearance/clearance.svg|png`, returns the section.
pub fn clearance_section(opts: &Options) -> anyhow::Result<String> {
    let (plan, dir) = run_study(CLEARANCE, "studies/clearance.json", opts)?;
    let df = read(&dir.join("cases.parquet"))?;
    let ids = u64_column(&df, "case_id")?;
    let bore: Vec<String> =
        axis_column(&df, "bore_moment")?.iter().map(|v| v.to_string().trim_matches('"').to_string()).collect();
    let col = |n: &str| -> anyhow::Result<Vec<f64>> {
        Ok(f64_column(&df, n)?.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    };
    let (up, down, ge, am, en, sp, tf) = (
        col("clearance_up")?,
        col("clearance_down")?,
        col("gamma_exit")?,
        col("abs_max")?,
        col("gear_engagements")?,
        col("engagement_speed_max")?,
        col("t_free")?,
    );
    let rows: Vec<Row> = (0..df.height())
        .map(|r| Row {
            id: ids[r],
            bore: bore[r].clone(),
            up: up[r],
            down: down[r],
            gamma_exit: ge[r],
            abs_max: am[r],
            engagements: en[r],
            speed: sp[r],
            t_free: tf[r],
        })
        .collect();
    // γ(t) of the preloaded gear at a few free plays, one panel per formulation.
    let series = read(&dir.join("series.parquet"))?;
    let (sid, t, g) = (u64_column(&series, "case_id")?, f64_column(&series, "t")?, f64_column(&series, "gamma")?);
    let label =
        |x: f64| if x == 0.0 { "no free play (linear)".to_string() } else { format!("free play {} mrad", mrad(x)) };
    let mut panels = Vec::new();
    for b in ["paper", "gas_momentum"] {
        let mut curves = Vec::new();
        for (k, x) in DRAWN.iter().enumerate() {
            let Some(r) = rows.iter().find(|r| r.bore == b && r.up == *x && r.down == 0.0) else { continue };
            let points: Vec<(f64, f64)> = (0..sid.len())
                .filter(|&i| sid[i] == r.id)
                .map(|i| (t[i].unwrap_or(f64::NAN), g[i].unwrap_or(f64::NAN) * 1e3))
                .collect();
            curves.push(Curve { color: qualitative(k), points });
        }
        panels.push(Panel { title: format!("bore_moment = {b}"), curves });
    }
    let fig = Figure {
        title: "γ(t) with free play in the elevating gear (lower flank preloaded)".into(),
        note: None,
        x_label: "t (s)".into(),
        y_label: "γ (mrad)".into(),
        columns: panels.len(),
        panels,
        key: Key::Entries(DRAWN.iter().enumerate().map(|(k, x)| (label(*x), qualitative(k))).collect()),
    };
    plot::render::write_svg_png(&fig, &dir, "clearance")?;
    let mut out = String::new();
    let _ = writeln!(out, "## Free play in the elevating gear\n");
    let _ = writeln!(
        out,
        "{}\n\nStudy `studies/clearance.json` ({} cases); tables in `clearance/`. The gear is a dead zone (`docs/model.md`, section 8): no gear moment inside the free play, k·(γ + γ_s − δ_up) or k·(γ + γ_s + δ_down) once a flank engages (γ_s the static deflection at which the gear holds ΔM at rest, section 12), each engagement and release an event located on the dense output. `gear_engagements` counts the free-play → flank transitions, `engagement_speed_max` is the largest |γ̇| at one (how hard the teeth meet), `t_free` the time spent in the free play.\n",
        plan.resolved["description"].as_str().unwrap_or(""),
        plan.n_cases
    );
    let _ = writeln!(out, "![γ(t) with free play](clearance/clearance.svg)\n");
    let _ = writeln!(out, "| formulation | free play (mrad) | arrangement | gamma_exit (mrad) | abs_max (mrad) | engagements | fastest engagement (mrad/s) | t_free (s) |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let total = r.up + r.down;
        let arrangement = if total == 0.0 {
            "linear"
        } else if r.down == 0.0 {
            "preloaded"
        } else {
            "centred"
        };
        let _ = writeln!(
            out,
            "| `{}` | {} | {arrangement} | {} | {} | {} | {:.2} | {:.4} |",
            r.bore,
            mrad(total),
            mrad(r.gamma_exit),
            mrad(r.abs_max),
            r.engagements,
            r.speed * 1e3,
            r.t_free
        );
    }
    let _ = writeln!(out);
    for b in ["paper", "gas_momentum"] {
        let linear = rows.iter().find(|r| r.bore == b && r.up + r.down == 0.0);
        let widest = |preloaded: bool| {
            rows.iter()
                .filter(|r| r.bore == b && r.up + r.down > 0.0 && (r.down == 0.0) == preloaded)
                .max_by(|x, y| (x.up + x.down).total_cmp(&(y.up + y.down)))
        };
        let smallest = rows
            .iter()
            .filter(|r| r.bore == b && r.up + r.down > 0.0 && r.down == 0.0)
            .min_by(|x, y| x.up.total_cmp(&y.up));
        if let (Some(l), Some(p), Some(c), Some(s)) = (linear, widest(true), widest(false), smallest) {
            let _ = writeln!(
                out,
                "Under `{b}`: {} mrad of free play above a preloaded lower flank adds {} mrad to the backlash angle at the muzzle ({} → {} mrad, +{:.1} %) and {} mrad to the largest excursion; centred, the same free play adds {} and {} mrad. At small free play the angle at the muzzle grows by {:.3} mrad per mrad of play ({} mrad adds {} mrad), the largest excursion by {:.3}.\n",
                mrad(p.up),
                mrad(p.gamma_exit - l.gamma_exit),
                mrad(l.gamma_exit),
                mrad(p.gamma_exit),
                100.0 * (p.gamma_exit - l.gamma_exit) / l.gamma_exit,
                mrad(p.abs_max - l.abs_max),
                mrad(c.gamma_exit - l.gamma_exit),
                mrad(c.abs_max - l.abs_max),
                (s.gamma_exit - l.gamma_exit) / s.up,
                mrad(s.up),
                mrad(s.gamma_exit - l.gamma_exit),
                (s.abs_max - l.abs_max) / s.up
            );
        }
    }
    Ok(out)
}
