//! `REPORT.md`: the reproduction of the paper's figures as a readable
//! document, built from the result tables and the claims' verdicts.

use std::fmt::Write as _;

use polars::prelude::DataFrame;

use crate::expect::Verdict;
use crate::gun::field::FieldValue;
use crate::output::parquet::{axis_column, f64_column};

/// A figure's section: what was run, the picture, the reductions, verdicts.
pub struct FigureSection {
    pub number: u32,
    pub study: String,
    pub title: String,
    pub description: String,
    pub image: String,
    /// The cases table as read back, and its axis columns.
    pub cases: DataFrame,
    pub axes: Vec<String>,
    pub verdicts: Vec<Verdict>,
    /// Paragraphs after the verdicts (e.g. where F5b's reversal happens).
    pub notes: Vec<String>,
}

/// Verdicts of one claim under altered assumptions.
pub struct Sensitivity {
    /// e.g. `zeta = 0.05`.
    pub variant: String,
    pub verdicts: Vec<Verdict>,
}

fn mrad(x: Option<f64>) -> String {
    x.map(|v| format!("{:.4}", v * 1e3)).unwrap_or_else(|| "—".into())
}

fn value_text(v: &FieldValue) -> String {
    match v {
        FieldValue::Num(x) if *x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) => format!("{x:e}"),
        FieldValue::Num(x) => format!("{x}"),
        FieldValue::Str(s) => format!("`{s}`"),
    }
}

fn formulation(v: &Verdict) -> String {
    v.per.iter().map(|(_, x)| value_text(x)).collect::<Vec<_>>().join(", ")
}

/// A verdict's margin as a signed percentage (+ holds by, − fails by).
pub fn margin_text(m: f64) -> String {
    if m.is_nan() {
        "—".into()
    } else if m.abs() < 1e-3 {
        format!("{:+.2e} %", 100.0 * m)
    } else {
        format!("{:+.1} %", 100.0 * m)
    }
}

fn verdict_word(holds: bool) -> &'static str {
    if holds {
        "holds"
    } else {
        "**does not hold**"
    }
}

/// An axis column as report cells (names in code style).
fn column(df: &DataFrame, name: &str) -> Vec<String> {
    axis_column(df, name)
        .map(|v| v.iter().map(value_text).collect())
        .unwrap_or_else(|_| vec![String::new(); df.height()])
}

fn floats(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    f64_column(df, name).unwrap_or_else(|_| vec![None; df.height()])
}

/// Whether a claim's verdict for one formulation flips under any variant.
fn flips(base: &Verdict, sens: &[Sensitivity]) -> Vec<String> {
    sens.iter()
        .filter_map(|s| {
            s.verdicts
                .iter()
                .find(|v| v.id == base.id && v.per == base.per)
                .filter(|v| v.holds != base.holds)
                .map(|_| s.variant.clone())
        })
        .collect()
}

/// The whole report.
pub fn render(
    figures: &[FigureSection],
    sensitivity: &[(String, Vec<Sensitivity>)],
    preamble: &str,
    extra_sections: &[String],
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Reproduction of the paper's Figures 2-6\n");
    let _ = writeln!(out, "{preamble}\n");

    // Summary.
    let _ = writeln!(out, "## Summary of the claims\n");
    let _ = writeln!(out, "| claim | the paper says | formulation | verdict | flips when |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    let mut depends_formulation = Vec::new();
    let mut depends_assumption = Vec::new();
    for f in figures {
        let sens = sensitivity.iter().find(|(s, _)| *s == f.study).map(|(_, v)| v.as_slice()).unwrap_or(&[]);
        let mut ids: Vec<&str> = f.verdicts.iter().map(|v| v.id.as_str()).collect();
        ids.dedup();
        for id in ids {
            let vs: Vec<&Verdict> = f.verdicts.iter().filter(|v| v.id == id).collect();
            if vs.iter().any(|v| v.holds) && vs.iter().any(|v| !v.holds) {
                depends_formulation.push(id.to_string());
            }
            for v in &vs {
                let fl = flips(v, sens);
                if !fl.is_empty() {
                    depends_assumption.push(format!("{id} under {} (flips with {})", formulation(v), fl.join("; ")));
                }
                let _ = writeln!(
                    out,
                    "| {id} | {} | {} | {} | {} |",
                    v.claim,
                    formulation(v),
                    verdict_word(v.holds),
                    if fl.is_empty() { "—".to_string() } else { fl.join("; ") }
                );
            }
        }
    }
    let _ = writeln!(out);
    if depends_formulation.is_empty() {
        let _ = writeln!(out, "No claim's verdict depends on the moment formulation.\n");
    } else {
        let _ = writeln!(
            out,
            "**Depends on the formulation:** {} — the verdict differs between `bore_moment = \"paper\"` (κ = 1/(1 + ω/2m) in the bore, 0 after exit) and `\"gas_momentum\"` (κ = 1, the propellant gas's angular momentum included).\n",
            depends_formulation.join(", ")
        );
    }
    if depends_assumption.is_empty() {
        let _ = writeln!(out, "No verdict changes under the altered assumptions of the sensitivity section.\n");
    } else {
        let _ = writeln!(
            out,
            "**Depends on an assumed parameter** (values the paper does not give, `docs/model.md` section 4): {}.\n",
            depends_assumption.join("; ")
        );
    }

    for f in figures {
        let _ = writeln!(out, "## {}\n", f.title);
        let _ = writeln!(out, "{}\n", f.description);
        let _ = writeln!(out, "Study `studies/{}.json`; tables in `{}/`.\n", f.study, f.study);
        let _ = writeln!(out, "![Figure {}]({})\n", f.number, f.image);
        let mut header = f.axes.clone();
        header.extend(
            ["abs_max (mrad)", "gamma_exit (mrad)", "jump (mrad)", "frequency (Hz)", "initial direction"]
                .map(String::from),
        );
        let _ = writeln!(out, "| {} |", header.join(" | "));
        let _ = writeln!(out, "|{}", "---|".repeat(header.len()));
        let axis_cols: Vec<Vec<String>> = f.axes.iter().map(|a| column(&f.cases, a)).collect();
        let (am, ge, jump, fr, dir) = (
            floats(&f.cases, "abs_max"),
            floats(&f.cases, "gamma_exit"),
            floats(&f.cases, "jump"),
            floats(&f.cases, "frequency_hz"),
            floats(&f.cases, "initial_direction"),
        );
        for r in 0..f.cases.height() {
            let mut cells: Vec<String> = axis_cols.iter().map(|c| c[r].clone()).collect();
            cells.push(mrad(am[r]));
            cells.push(mrad(ge[r]));
            cells.push(mrad(jump[r]));
            cells.push(fr[r].map(|x| format!("{x:.4}")).unwrap_or_else(|| "—".into()));
            cells.push(dir[r].map(|x| format!("{:+}", x as i32)).unwrap_or_else(|| "—".into()));
            let _ = writeln!(out, "| {} |", cells.join(" | "));
        }
        let _ = writeln!(out);
        let _ = writeln!(out, "| claim | formulation | verdict | margin | where | the numbers that decided it |");
        let _ = writeln!(out, "|---|---|---|---|---|---|");
        for v in &f.verdicts {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} |",
                v.id,
                formulation(v),
                verdict_word(v.holds),
                margin_text(v.margin),
                v.margin_at.replace('|', "\\|"),
                v.detail.replace('|', "\\|")
            );
        }
        let _ = writeln!(out);
        for n in &f.notes {
            let _ = writeln!(out, "{n}\n");
        }
    }

    if !sensitivity.is_empty() {
        let _ = writeln!(out, "## Sensitivity to the assumed parameters\n");
        let _ = writeln!(
            out,
            "The paper does not give the damping ratio, the recoil-resistance law or the recuperator preload, and its eq. (14) leaves the sign of the projectile term in J(t) open; `docs/model.md` states the values and the reading assumed. Each claim is judged again with one assumption changed at a time (every other field as above):\n"
        );
        let variants: Vec<String> =
            sensitivity.iter().flat_map(|(_, v)| v.iter().map(|s| s.variant.clone())).fold(Vec::new(), |mut acc, v| {
                if !acc.contains(&v) {
                    acc.push(v);
                }
                acc
            });
        let _ = writeln!(out, "| claim | formulation | as assumed | {} |", variants.join(" | "));
        let _ = writeln!(out, "|---|---|---|{}", "---|".repeat(variants.len()));
        for f in figures {
            let sens = sensitivity.iter().find(|(s, _)| *s == f.study).map(|(_, v)| v.as_slice()).unwrap_or(&[]);
            for v in &f.verdicts {
                let cells: Vec<String> = variants
                    .iter()
                    .map(|name| {
                        sens.iter()
                            .find(|s| s.variant == *name)
                            .and_then(|s| s.verdicts.iter().find(|x| x.id == v.id && x.per == v.per))
                            .map(|x| if x.holds { "holds".to_string() } else { "fails".to_string() })
                            .unwrap_or_else(|| "(swept)".into())
                    })
                    .collect();
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} |",
                    v.id,
                    formulation(v),
                    if v.holds { "holds" } else { "fails" },
                    cells.join(" | ")
                );
            }
        }
        let _ = writeln!(out);
    }
    for s in extra_sections {
        let _ = writeln!(out, "{s}");
    }
    out
}
