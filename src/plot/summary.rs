//! Sheets of charts from a sensitivity analysis (Sobol' S1/ST bars with
//! confidence whiskers, or Morris μ* against σ) and from a sample's spread
//! (a histogram per metric with its limits drawn as lines).

use super::charts::{Bars, Body, Chart, Histogram, Scatter, Sheet};
use crate::gun::field::FieldValue;
use crate::results::display;
use crate::sensitivity::{Analysis, Values};
use crate::statistics::{Limit, Summary};

fn per_text(per: &[(String, FieldValue)]) -> String {
    per.iter().map(|(a, v)| format!("{a} = {}", v.to_string().trim_matches('"'))).collect::<Vec<_>>().join(", ")
}

fn title(metric: &str, per: &[(String, FieldValue)]) -> String {
    let p = per_text(per);
    if p.is_empty() {
        metric.to_string()
    } else {
        format!("{metric} — {p}")
    }
}

/// A parameter's label on a chart: its dotted path, the charge's fields
/// without their common `pressure.interior_ballistics.` (which would make
/// every label overlap its neighbours).
fn param_label(path: &str) -> String {
    path.strip_prefix("pressure.interior_ballistics.").unwrap_or(path).to_string()
}

/// One chart per metric and combination of the `per` axes.
pub fn sensitivity(a: &Analysis, study_title: &str) -> Sheet {
    let mut charts = Vec::new();
    let mut metrics: Vec<&str> = Vec::new();
    let mut i = 0;
    while i < a.rows.len() {
        let (per, metric) = (&a.rows[i].per, &a.rows[i].metric);
        let block: Vec<_> = a.rows[i..].iter().take_while(|r| &r.per == per && &r.metric == metric).collect();
        i += block.len();
        if !metrics.contains(&metric.as_str()) {
            metrics.push(metric);
        }
        let body = if a.design == "morris" {
            let (f, unit) = display(metric);
            let points = block
                .iter()
                .map(|r| match r.values {
                    Values::Morris { mu_star, sigma, .. } => (param_label(&r.param), mu_star * f, sigma * f),
                    Values::Sobol { .. } => (param_label(&r.param), f64::NAN, f64::NAN),
                })
                .collect();
            Body::Scatter(Scatter {
                points,
                x_label: format!("μ* ({unit} per unit range)"),
                y_label: format!("σ ({unit} per unit range)"),
            })
        } else {
            let pick = |k: usize| -> Vec<(f64, f64)> {
                block
                    .iter()
                    .map(|r| match r.values {
                        Values::Sobol { s1, s1_conf, st, st_conf } => [(s1, s1_conf), (st, st_conf)][k],
                        Values::Morris { .. } => (f64::NAN, f64::NAN),
                    })
                    .collect()
            };
            Body::Bars(Bars {
                categories: block.iter().map(|r| param_label(&r.param)).collect(),
                series: vec![("S1 (first order)".into(), pick(0)), ("ST (total)".into(), pick(1))],
                y_label: format!("Sobol' index ({:.0} % confidence)", a.bootstrap.confidence * 100.0),
            })
        };
        let used = block.first().map(|r| r.n_used).unwrap_or(0);
        charts.push(Chart { title: format!("{} ({used} used)", title(metric, per)), body });
    }
    let what = if a.design == "morris" { "Morris elementary effects" } else { "Sobol' indices" };
    Sheet { title: format!("{study_title}: {what}"), columns: metrics.len().max(1), charts }
}

/// One histogram per metric and combination, with its limits.
pub fn spread(s: &Summary, study_title: &str, limits: &[Limit]) -> Sheet {
    let mut charts = Vec::new();
    let mut metrics: Vec<&str> = Vec::new();
    let mut seen: Vec<(&[(String, FieldValue)], &str)> = Vec::new();
    for (r, values) in s.rows.iter().zip(&s.values) {
        if seen.contains(&(r.per.as_slice(), r.metric.as_str())) {
            continue;
        }
        seen.push((r.per.as_slice(), r.metric.as_str()));
        if !metrics.contains(&r.metric.as_str()) {
            metrics.push(&r.metric);
        }
        let (f, unit) = display(&r.metric);
        // Labelled in the axis's unit; a limit on |m| is a line at ±value.
        let lines = limits
            .iter()
            .filter(|l| l.metric == r.metric)
            .flat_map(|l| {
                let both = if l.magnitude && l.value != 0.0 { vec![1.0, -1.0] } else { vec![1.0] };
                both.into_iter().map(move |sign| (l.label(), sign * l.value * f))
            })
            .collect();
        let label = if unit.is_empty() { r.metric.clone() } else { format!("{} ({unit})", r.metric) };
        charts.push(Chart {
            title: format!("{} (n = {})", title(&r.metric, &r.per), r.n),
            body: Body::Histogram(Histogram {
                values: values.iter().map(|x| x * f).collect(),
                bins: 40,
                lines,
                x_label: label,
            }),
        });
    }
    Sheet { title: format!("{study_title}: spread"), columns: metrics.len().max(1), charts }
}
