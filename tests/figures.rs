//! The figures' text read back from their SVG: every tick written by the
//! one formatter (no float noise such as `0.6500000000000001`, no `-0`,
//! the power of ten in the axis label beside the unit), tick labels of an
//! axis clear of each other and of the axis title, units on the variables'
//! axes, the optimisation landscape's colour bar and its infeasible side
//! marked, a limit outside the data noted at the edge instead of stretching
//! the histogram's axis, and each limit named once.

mod cli_util;

use std::path::Path;

use cli_util::svg::{texts, Text};
use cli_util::{backlash, run, write_study};

/// The horizontal extent of a text (an estimate: 0.62 em a character).
fn extent(t: &Text) -> (f64, f64) {
    let w = 0.62 * t.size * t.content.chars().count() as f64;
    match t.anchor.as_str() {
        "end" => (t.x - w, t.x),
        "middle" => (t.x - w / 2.0, t.x + w / 2.0),
        _ => (t.x, t.x + w),
    }
}

fn is_number(s: &str) -> bool {
    !s.is_empty() && s.parse::<f64>().is_ok()
}

/// What every figure must satisfy.
fn check_figure(path: &Path) -> Vec<Text> {
    let svg = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let all = texts(&svg);
    let name = path.display();
    for t in &all {
        let c = &t.content;
        // Float noise: six or more repeated 0s or 9s after the point.
        let noisy = c
            .split(|ch: char| !ch.is_ascii_digit() && ch != '.')
            .any(|w| w.split_once('.').is_some_and(|(_, frac)| frac.contains("000000") || frac.contains("999999")));
        assert!(!noisy, "{name}: `{c}` carries float noise");
        assert!(
            !(c == "-0" || c.starts_with("-0.0") && c.trim_start_matches("-0.").chars().all(|d| d == '0')),
            "{name}: `{c}`"
        );
    }
    // Numeric tick labels on one baseline (an x axis) do not overlap.
    let ticks: Vec<&Text> = all.iter().filter(|t| is_number(&t.content) && !t.rotated).collect();
    for a in &ticks {
        for b in &ticks {
            if std::ptr::eq(*a, *b) || (a.y - b.y).abs() > 0.5 || a.x >= b.x {
                continue;
            }
            let (ea, eb) = (extent(a), extent(b));
            assert!(ea.1 <= eb.0 + 1.0, "{name}: ticks `{}` and `{}` overlap at y = {}", a.content, b.content, a.y);
        }
    }
    // A rotated axis title lies clear of the numeric ticks beside it (right
    // of them for a left axis: the title is left of the ticks' left ends).
    for title in all.iter().filter(|t| t.rotated && !is_number(&t.content)) {
        let beside: Vec<&&Text> = ticks
            .iter()
            .filter(|t| t.anchor == "end" && t.x > title.x && t.x - title.x < 120.0 && (t.y - title.y).abs() < 400.0)
            .collect();
        for t in beside {
            let left = extent(t).0;
            assert!(
                title.x + 0.5 * title.size <= left + 1.0,
                "{name}: axis title `{}` at x = {} overlaps the tick `{}` starting at {left}",
                title.content,
                title.x,
                t.content
            );
        }
    }
    all
}

fn has(texts: &[Text], needle: &str) -> bool {
    texts.iter().any(|t| t.content.contains(needle))
}

#[test]
fn the_optimisation_figure_has_units_a_colour_bar_and_its_infeasible_side_marked() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"{
      "name": "two",
      "set": { "bore_moment": "paper" },
      "variables": { "k": { "bounds": [1.2e7, 3e7], "scale": "log" }, "d": { "bounds": [0.02, 0.5] } },
      "uncertain": { "grid": { "zeta": [0.05, 0.1] } },
      "objective": { "metric": "gamma_exit", "agg": "worst" },
      "constraints": [ { "metric": "f_n0_hz", "agg": "worst", "le": 15.5 } ],
      "method": { "starts": 3, "seed": 1, "max_evaluations": 300, "landscape": 9 }
    }"#;
    std::fs::write(dir.path().join("two.json"), text).unwrap();
    let o = backlash().arg("optimize").arg(dir.path().join("two.json")).arg("-o").arg(dir.path()).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let t = check_figure(&dir.path().join("two/optimize.svg"));
    assert!(has(&t, "k (×10⁶ N·m/rad)"), "{:?}", t.iter().map(|t| &t.content).collect::<Vec<_>>());
    assert!(has(&t, "d (m)"));
    assert!(has(&t, "worst gamma_exit (mrad)"), "the colour bar's title");
    assert!(has(&t, "infeasible"));
    // k's ticks are mantissas of ×10⁶, not 14000000.0.
    assert!(!t.iter().any(|t| t.content.contains("000000")), "{:?}", t.iter().map(|t| &t.content).collect::<Vec<_>>());
}

#[test]
fn a_limit_beyond_the_data_is_noted_not_drawn_by_stretching_the_axis_and_named_once() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "tol",
        r#"{"name": "tol", "sample": {"design": "lhs", "n": 64, "seed": 5,
              "params": {"k": {"normal": [1.8e7, 5e5]}, "e": {"uniform": [0.025, 0.035]}}},
            "simulation": {"t_end": 0.05}}"#,
    );
    let out = dir.path().join("out");
    assert!(run(&study, &out, &[]).status.success());
    // |gamma_exit| ≤ 0.65 mrad as the user types it: 0.65e-3 rad, whose
    // product with 1000 is 0.6500000000000001.
    let o = backlash()
        .arg("stats")
        .arg(out.join("tol"))
        .args(["--limit", "|gamma_exit|<=0.65mrad", "--limit", "abs_max<=1e-1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = check_figure(&out.join("tol/stats.svg"));
    // Each limit has one legend entry (its two lines at ±0.65 one colour),
    // never with float noise; the line at −0.65, beyond the data, is noted.
    let all: Vec<&String> = t.iter().map(|t| &t.content).collect();
    assert_eq!(t.iter().filter(|x| x.content == "|gamma_exit| ≤ 0.65 mrad").count(), 1, "{all:?}");
    assert_eq!(t.iter().filter(|x| x.content == "|gamma_exit| ≤ 0.65 mrad: ← at -0.65").count(), 1, "{all:?}");
    // The count axis shows whole numbers, each once.
    let counts: Vec<&str> =
        t.iter().filter(|x| is_number(&x.content) && !x.content.contains('.')).map(|x| x.content.as_str()).collect();
    let mut unique = counts.clone();
    unique.dedup();
    assert_eq!(counts, unique, "a count tick repeats: {all:?}");
    // 100 mrad is far beyond every case's abs_max: a note at the edge.
    let note = t.iter().find(|x| x.content.starts_with("abs_max ≤ 100 mrad")).expect("the note");
    assert!(note.content.contains("→ at 100"), "{}", note.content);
    // abs_max's axis spans the data, not the limit: no tick reaches 100.
    assert!(!t.iter().any(|x| is_number(&x.content) && x.content.parse::<f64>().unwrap() >= 50.0));
}

#[test]
fn the_profile_figure_labels_each_parameter_with_its_unit_clear_of_the_ticks() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("trial.csv");
    let o = backlash()
        .args([
            "simulate",
            "--rtol",
            "1e-10",
            "--atol",
            "1e-14",
            "--dt",
            "1e-3",
            "--noise",
            "gamma=2e-5",
            "--seed",
            "3",
        ])
        .args(["--set", "k=2.3e7", "--set", "zeta=0.14", "--series"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = r#"{"name": "p", "params": {"zeta": {"initial": 0.12, "bounds": [0.01, 0.5]},
        "k": {"initial": 2.2e7, "bounds": [1e7, 4e7], "scale": "log"}},
        "data": [{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 2e-5}], "multistart": 1}"#;
    std::fs::write(dir.path().join("p.json"), text).unwrap();
    let o = backlash()
        .arg("fit")
        .arg(dir.path().join("p.json"))
        .arg("-o")
        .arg(dir.path())
        .arg("--profile")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let t = check_figure(&dir.path().join("p/profiles.svg"));
    assert!(has(&t, "k (×10⁶ N·m/rad)"), "{:?}", t.iter().map(|t| &t.content).collect::<Vec<_>>());
    assert!(t.iter().any(|x| x.content == "zeta"), "a dimensionless parameter by its name alone");
    assert_eq!(t.iter().filter(|x| x.content == "Δχ²").count(), 2);
    check_figure(&dir.path().join("p/fit.svg"));
}
