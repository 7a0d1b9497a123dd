//! The γ(t) figure of a study: one curve per case, laid out by the number
//! of curves. Up to [`MAX_CURVES`] curves in a panel are told apart by
//! colour, the legend naming each curve's swept values; beyond that the
//! figure colours by one axis and splits panels by up to two others, so no
//! panel holds more than one curve per colour unless the study has more
//! axes than that. A numeric colour axis takes a sequential colour map (a
//! colour bar beyond [`MAX_ENTRIES`] values); the key is drawn beside the
//! panels, never over them. The rule is described in `docs/guide/plots.md`.

use std::path::Path;

use anyhow::{bail, Context};
use serde_json::Value;

use super::render::{qualitative, sequential};
use super::{Curve, Figure, Key, Panel, Rgb};
use crate::gun::field::{unit, FieldKey, FieldValue};
use crate::output::parquet::{axis_column, f64_column, ids_and_status, read, u64_column};
use crate::study::plan::recorded_axes;

/// Curves in one panel beyond which the figure colours by one axis and
/// panels by others.
pub const MAX_CURVES: usize = 8;
/// Values of a numeric colour axis beyond which a colour bar replaces the
/// legend's entries.
pub const MAX_ENTRIES: usize = 12;
/// An axis with more values than this is not made a row or column of panels
/// automatically.
pub const MAX_GRID: usize = 6;

/// How to build the figure.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Color (and label) the curves by this axis only.
    pub color: Option<String>,
    /// Split panels by this axis (default: `bore_moment` when it is swept).
    pub panel: Option<String>,
    /// Title (default: the study's title).
    pub title: Option<String>,
}

/// A short, exact label for a value: scientific for very large or small;
/// with an explicit `+` on axes that take both signs.
pub fn fmt_value(v: &FieldValue, signed: bool) -> String {
    match v {
        FieldValue::Num(x) if signed && *x > 0.0 => format!("+{v}"),
        FieldValue::Num(_) => v.to_string(),
        FieldValue::Str(s) => s.clone(),
    }
}

/// `axis = value unit`, e.g. `e = +0.015 m`, `k = 1.6e7 N·m/rad`,
/// `bore_moment = paper`.
pub fn axis_label(axis: &str, v: &FieldValue, signed: bool) -> String {
    let u = unit(axis);
    match v {
        FieldValue::Num(_) if !u.is_empty() => format!("{axis} = {} {u}", fmt_value(v, signed)),
        _ => format!("{axis} = {}", fmt_value(v, signed)),
    }
}

/// One swept axis of the plotted cases.
#[derive(Debug, Clone)]
pub struct Axis {
    pub name: String,
    /// Distinct values over the plotted cases, in case order.
    pub values: Vec<FieldValue>,
    pub numeric: bool,
    /// Takes both signs (labels carry an explicit `+`).
    pub signed: bool,
}

/// Which axis does what in a figure.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Layout {
    /// The axis the colours stand for (`None`: colours stand for the
    /// combinations of `labels`).
    pub color: Option<String>,
    /// Panels across, and down.
    pub columns: Option<String>,
    pub rows: Option<String>,
    /// The axes a legend entry names when no colour axis is chosen.
    pub labels: Vec<String>,
    /// Axes still varying among curves of one colour in one panel.
    pub shared: Vec<String>,
}

/// The layout rule. `per_panel(columns, rows)` counts the most curves any
/// panel would hold with those panel axes.
pub fn choose(axes: &[Axis], opts: &Options, per_panel: impl Fn(Option<&str>, Option<&str>) -> usize) -> Layout {
    let varying: Vec<&Axis> = axes.iter().filter(|a| a.values.len() > 1).collect();
    let mut columns =
        opts.panel.clone().or_else(|| varying.iter().find(|a| a.name == "bore_moment").map(|a| a.name.clone()));
    let mut color = opts.color.clone();
    let mut rest: Vec<&Axis> = varying
        .iter()
        .copied()
        .filter(|a| Some(&a.name) != columns.as_ref() && Some(&a.name) != color.as_ref())
        .collect();
    let crowded = per_panel(columns.as_deref(), None) > MAX_CURVES;
    let mut rows = None;
    if crowded || color.is_some() {
        if color.is_none() {
            // The numeric axis with the most values (a colour map shows its
            // order), else the option with the most.
            let best = rest
                .iter()
                .enumerate()
                .max_by_key(|(i, a)| (a.numeric, a.values.len(), std::cmp::Reverse(*i)))
                .map(|(i, _)| i);
            if let Some(i) = best {
                color = Some(rest.remove(i).name.clone());
            }
        }
        if crowded {
            // Then panels by the axes with the fewest values, across first.
            let fewest = |rest: &mut Vec<&Axis>| {
                let i = rest
                    .iter()
                    .enumerate()
                    .filter(|(_, a)| a.values.len() <= MAX_GRID)
                    .min_by_key(|(i, a)| (a.values.len(), *i))
                    .map(|(i, _)| i)?;
                Some(rest.remove(i).name.clone())
            };
            if columns.is_none() {
                columns = fewest(&mut rest);
            }
            if !rest.is_empty() {
                rows = fewest(&mut rest);
            }
        }
        let shared = rest.iter().map(|a| a.name.clone()).collect();
        Layout { color, columns, rows, labels: Vec::new(), shared }
    } else {
        let labels = rest.iter().map(|a| a.name.clone()).collect();
        Layout { color: None, columns, rows, labels, shared: Vec::new() }
    }
}

/// A plotted case: its axis values (in the order of the axes) and points.
struct Case {
    id: u64,
    values: Vec<FieldValue>,
    points: Vec<(f64, f64)>,
}

fn frac(x: f64, lo: f64, hi: f64, log: bool) -> f64 {
    let (x, lo, hi) = if log { (x.log10(), lo.log10(), hi.log10()) } else { (x, lo, hi) };
    if hi > lo {
        ((x - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Builds the figure from a results directory (`DIR/<study name>/`).
pub fn figure(dir: &Path, opts: &Options) -> anyhow::Result<Figure> {
    let study_path = dir.join("study.json");
    let study: Value = serde_json::from_str(
        &std::fs::read_to_string(&study_path).with_context(|| format!("cannot read `{}`", study_path.display()))?,
    )
    .with_context(|| format!("`{}` is not JSON", study_path.display()))?;
    let series_path = dir.join("series.parquet");
    if !series_path.exists() {
        return Err(crate::error::InputError(format!(
            "`{}` has no series.parquet: add \"series\": {{\"dt\": 1e-4}} to the study and run it again \
             (or draw a map of its cases: plot --map e,d)",
            dir.display()
        ))
        .into());
    }
    let cases = read(&dir.join("cases.parquet"))?;
    let series = read(&series_path)?;
    let names = recorded_axes(&study);
    for a in opts.color.iter().chain(opts.panel.iter()) {
        if !names.contains(a) {
            return Err(crate::error::InputError(format!(
                "`{a}` is not an axis of this study; its axes are {}",
                names.join(", ")
            ))
            .into());
        }
    }
    if opts.color.is_some() && opts.color == opts.panel {
        return Err(crate::error::InputError(format!(
            "--color and --panel are both `{}`: colour by one axis and split panels by another",
            opts.color.as_deref().unwrap_or_default()
        ))
        .into());
    }

    let (ids, ok) = ids_and_status(&cases)?;
    let columns: Vec<Vec<FieldValue>> = names.iter().map(|a| axis_column(&cases, a)).collect::<Result<_, _>>()?;
    // Series rows are grouped by case in case order.
    let s_id = u64_column(&series, "case_id")?;
    let s_t = f64_column(&series, "t")?;
    let s_g = f64_column(&series, "gamma")?;
    let mut plotted = Vec::new();
    let mut start = 0;
    for (row, &id) in ids.iter().enumerate() {
        let mut end = start;
        while end < s_id.len() && s_id[end] == id {
            end += 1;
        }
        let points: Vec<(f64, f64)> =
            (start..end).map(|i| (s_t[i].unwrap_or(f64::NAN), s_g[i].unwrap_or(f64::NAN) * 1e3)).collect();
        start = end;
        if ok[row] && !points.is_empty() {
            plotted.push(Case { id, values: columns.iter().map(|c| c[row].clone()).collect(), points });
        }
    }
    if plotted.is_empty() {
        bail!("`{}` holds no successful case with a series to plot", dir.display());
    }

    let axes: Vec<Axis> = names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let mut values: Vec<FieldValue> = Vec::new();
            let mut seen = std::collections::HashSet::new();
            for c in &plotted {
                if seen.insert(c.values[k].key()) {
                    values.push(c.values[k].clone());
                }
            }
            let numeric = values.iter().all(|v| matches!(v, FieldValue::Num(_)));
            let signed = values.iter().any(|v| matches!(v, FieldValue::Num(x) if *x < 0.0))
                && values.iter().any(|v| matches!(v, FieldValue::Num(x) if *x > 0.0));
            Axis { name: name.clone(), values, numeric, signed }
        })
        .collect();
    let index = |name: &str| names.iter().position(|a| a == name);
    let key_of = |c: &Case, axis: Option<&str>| axis.and_then(index).map(|k| c.values[k].key());
    let per_panel = |cols: Option<&str>, rows: Option<&str>| {
        let mut counts: std::collections::HashMap<(Option<FieldKey>, Option<FieldKey>), usize> = Default::default();
        for c in &plotted {
            *counts.entry((key_of(c, cols), key_of(c, rows))).or_default() += 1;
        }
        counts.into_values().max().unwrap_or(0)
    };
    let layout = choose(&axes, opts, per_panel);
    let axis = |name: &str| &axes[index(name).expect("a recorded axis")];
    let label_of = |name: &str, v: &FieldValue| axis_label(name, v, axis(name).signed);

    // Colours, and the key that explains them.
    let (colors, key): (Vec<Rgb>, Key) = match &layout.color {
        Some(name) => {
            let a = axis(name);
            let k = index(name).expect("a recorded axis");
            if a.numeric {
                let mut xs: Vec<f64> =
                    a.values.iter().map(|v| if let FieldValue::Num(x) = v { *x } else { f64::NAN }).collect();
                xs.sort_by(f64::total_cmp);
                let x_of = |c: &Case| if let FieldValue::Num(x) = c.values[k] { x } else { f64::NAN };
                if xs.len() > MAX_ENTRIES {
                    let (lo, hi) = (xs[0], xs[xs.len() - 1]);
                    let log = lo > 0.0 && hi >= 10.0 * lo;
                    let colors = plotted.iter().map(|c| sequential(frac(x_of(c), lo, hi, log))).collect();
                    let u = unit(name);
                    let title = if u.is_empty() { name.clone() } else { format!("{name} ({u})") };
                    (colors, Key::Bar { title, lo, hi, log })
                } else {
                    // Evenly spaced along the map, in the order of the values.
                    let at = |x: f64| {
                        let i = xs.iter().position(|v| v.total_cmp(&x).is_eq()).unwrap_or(0);
                        sequential(if xs.len() > 1 { i as f64 / (xs.len() - 1) as f64 } else { 0.0 })
                    };
                    let entries = xs.iter().map(|&x| (label_of(name, &FieldValue::Num(x)), at(x))).collect();
                    (plotted.iter().map(|c| at(x_of(c))).collect(), Key::Entries(entries))
                }
            } else {
                let at = |v: &FieldValue| qualitative(a.values.iter().position(|w| w.key() == v.key()).unwrap_or(0));
                let entries = a.values.iter().map(|v| (label_of(name, v), at(v))).collect();
                (plotted.iter().map(|c| at(&c.values[k])).collect(), Key::Entries(entries))
            }
        }
        None if layout.labels.is_empty() => {
            // Nothing varies but the panels: one colour, or one per case if
            // the cases (a sample) are few enough to name.
            let per = per_panel(layout.columns.as_deref(), layout.rows.as_deref());
            if per > 1 && per <= MAX_CURVES {
                let entries =
                    plotted.iter().enumerate().map(|(i, c)| (format!("case {}", c.id), qualitative(i))).collect();
                ((0..plotted.len()).map(qualitative).collect(), Key::Entries(entries))
            } else {
                (vec![qualitative(0); plotted.len()], Key::None)
            }
        }
        None => {
            let ks: Vec<usize> = layout.labels.iter().map(|a| index(a).expect("a recorded axis")).collect();
            let label = |c: &Case| ks.iter().map(|&k| label_of(&names[k], &c.values[k])).collect::<Vec<_>>().join(", ");
            // Each case's label, once: the distinct labels in case order, and
            // each case's index among them.
            let mut labels: Vec<String> = Vec::new();
            let mut order: Vec<f64> = Vec::new();
            let mut which = Vec::with_capacity(plotted.len());
            for c in &plotted {
                let l = label(c);
                let i = labels.iter().position(|x| *x == l).unwrap_or_else(|| {
                    labels.push(l);
                    order.push(if let FieldValue::Num(x) = c.values[ks[0]] { x } else { f64::NAN });
                    labels.len() - 1
                });
                which.push(i);
            }
            // One numeric axis: a sequential map in the order of its values.
            let single_numeric = ks.len() == 1 && axis(&names[ks[0]]).numeric;
            let n = labels.len();
            let color_at = |i: usize| {
                if single_numeric {
                    let rank = order.iter().filter(|x| x.total_cmp(&order[i]).is_lt()).count();
                    sequential(if n > 1 { rank as f64 / (n - 1) as f64 } else { 0.0 })
                } else {
                    qualitative(i)
                }
            };
            let mut idx: Vec<usize> = (0..n).collect();
            if single_numeric {
                idx.sort_by(|&i, &j| order[i].total_cmp(&order[j]));
            }
            let entries = idx.iter().map(|&i| (labels[i].clone(), color_at(i))).collect();
            let colors = which.iter().map(|&i| color_at(i)).collect();
            (colors, Key::Entries(entries))
        }
    };

    // Panels: rows outer, columns inner, each axis in case order.
    let values_of = |a: &Option<String>| a.as_deref().map(|n| axis(n).values.clone());
    let col_values = values_of(&layout.columns);
    let row_values = values_of(&layout.rows);
    let n_cols = col_values.as_ref().map_or(1, Vec::len);
    let n_rows = row_values.as_ref().map_or(1, Vec::len);
    let mut panels: Vec<Panel> = (0..n_rows * n_cols)
        .map(|p| {
            let (r, c) = (p / n_cols, p % n_cols);
            let mut title = Vec::new();
            if let (Some(a), Some(v)) = (&layout.columns, &col_values) {
                title.push(label_of(a, &v[c]));
            }
            if let (Some(a), Some(v)) = (&layout.rows, &row_values) {
                title.push(label_of(a, &v[r]));
            }
            Panel { title: title.join(", "), curves: Vec::new() }
        })
        .collect();
    let position = |a: &Option<String>, vals: &Option<Vec<FieldValue>>, c: &Case| match (a, vals) {
        (Some(a), Some(vals)) => {
            let k = index(a).expect("a recorded axis");
            vals.iter().position(|v| v.key() == c.values[k].key()).unwrap_or(0)
        }
        _ => 0,
    };
    for (c, color) in plotted.into_iter().zip(colors) {
        let p = position(&layout.rows, &row_values, &c) * n_cols + position(&layout.columns, &col_values, &c);
        panels[p].curves.push(Curve { color, points: c.points });
    }
    let note = (!layout.shared.is_empty()).then(|| {
        format!(
            "curves of one colour differ in {} (choose the axes with --color and --panel)",
            layout.shared.join(", ")
        )
    });
    let title = opts
        .title
        .clone()
        .or_else(|| study["title"].as_str().map(String::from))
        .or_else(|| study["name"].as_str().map(String::from))
        .unwrap_or_default();
    Ok(Figure { title, note, x_label: "t (s)".into(), y_label: "γ (mrad)".into(), columns: n_cols, panels, key })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(name: &str, n: usize) -> Axis {
        Axis {
            name: name.into(),
            values: (0..n).map(|i| FieldValue::Num(i as f64)).collect(),
            numeric: true,
            signed: false,
        }
    }

    fn option(name: &str, n: usize) -> Axis {
        Axis {
            name: name.into(),
            values: (0..n).map(|i| FieldValue::Str(i.to_string())).collect(),
            numeric: false,
            signed: false,
        }
    }

    /// The most curves in a panel of a full grid over `axes`.
    fn grid(axes: &[Axis]) -> impl Fn(Option<&str>, Option<&str>) -> usize + '_ {
        move |c, r| {
            axes.iter()
                .filter(|a| Some(a.name.as_str()) != c && Some(a.name.as_str()) != r)
                .map(|a| a.values.len())
                .product()
        }
    }

    #[test]
    fn few_curves_are_named_by_all_their_axes() {
        let axes = [option("bore_moment", 2), axis("e", 2), axis("d", 2)];
        let l = choose(&axes, &Options::default(), grid(&axes));
        assert_eq!(l.columns.as_deref(), Some("bore_moment"));
        assert_eq!((l.color, l.rows), (None, None));
        assert_eq!(l.labels, ["e", "d"]);
    }

    #[test]
    fn many_curves_are_coloured_by_the_longest_numeric_axis_and_split_by_the_shortest() {
        let axes = [axis("k", 3), axis("zeta", 3), axis("e", 4)];
        let l = choose(&axes, &Options::default(), grid(&axes));
        assert_eq!(l.color.as_deref(), Some("e"));
        assert_eq!((l.columns.as_deref(), l.rows.as_deref()), (Some("k"), Some("zeta")));
        assert!(l.shared.is_empty() && l.labels.is_empty());
        // bore_moment keeps the columns; the rest go down.
        let axes = [option("bore_moment", 2), axis("k", 3), axis("zeta", 5)];
        let l = choose(&axes, &Options::default(), grid(&axes));
        assert_eq!(
            (l.color.as_deref(), l.columns.as_deref(), l.rows.as_deref()),
            (Some("zeta"), Some("bore_moment"), Some("k"))
        );
        // Options colour only when nothing is numeric.
        let axes = [option("bore_moment", 2), option("projectile_inertia", 3), option("recoil.model", 2), axis("e", 2)];
        let l = choose(&axes, &Options::default(), grid(&axes));
        assert_eq!(l.color.as_deref(), Some("e"));
    }

    #[test]
    fn an_axis_of_many_values_is_never_a_row_and_what_is_left_is_said() {
        let axes = [axis("k", 40), axis("zeta", 20), axis("e", 2), axis("d", 2), axis("phi", 2)];
        let l = choose(&axes, &Options::default(), grid(&axes));
        assert_eq!(l.color.as_deref(), Some("k"));
        assert_eq!((l.columns.as_deref(), l.rows.as_deref()), (Some("e"), Some("d")));
        assert_eq!(l.shared, ["zeta", "phi"]);
    }

    #[test]
    fn a_chosen_colour_axis_is_kept_and_the_others_shared() {
        let axes = [axis("zeta", 2), axis("k", 2)];
        let opts = Options { color: Some("zeta".into()), ..Options::default() };
        let l = choose(&axes, &opts, grid(&axes));
        assert_eq!(l.color.as_deref(), Some("zeta"));
        assert_eq!(l.columns, None);
        assert_eq!(l.shared, ["k"]);
        // An axis with one value is no axis of the layout.
        let axes = [axis("zeta", 1), axis("k", 12)];
        let l = choose(&axes, &Options::default(), grid(&axes));
        assert_eq!((l.color.as_deref(), l.columns, l.rows), (Some("k"), None, None));
    }

    #[test]
    fn labels_carry_units_and_signs() {
        assert_eq!(axis_label("e", &FieldValue::Num(0.015), true), "e = +0.015 m");
        assert_eq!(axis_label("k", &FieldValue::Num(1.6e7), false), "k = 1.6e7 N·m/rad");
        assert_eq!(axis_label("zeta", &FieldValue::Num(0.1), false), "zeta = 0.1");
        assert_eq!(axis_label("bore_moment", &FieldValue::Str("paper".into()), false), "bore_moment = paper");
        assert_eq!(axis_label("recoil.K_b", &FieldValue::Num(2000.0), false), "recoil.K_b = 2000 N·s²/m²");
    }
}
