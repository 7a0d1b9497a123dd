//! `backlash boundary` on the default gun: every boundary found is
//! confirmed by solving the ends of its final bracket, is narrower than the
//! tolerance, and does not move when the tolerance is halved or the scan
//! refined; a continuous boundary agrees with an independent root of the
//! interpolated metric on a fine scan, and with a closed form.

mod cli_util;

use std::path::Path;

use backlash::boundary::{find, Options, Row};
use backlash::gun::field::FieldValue;
use backlash::gun::Gun;
use backlash::reductions::{simulate, Reductions};
use backlash::solve::Simulation;
use backlash::study::Plan;
use cli_util::{backlash, write_study};

fn plan(text: &str) -> Plan {
    Plan::from_text(text, "t.json", Path::new(".")).unwrap()
}

fn metric(g: &Gun, m: &str) -> f64 {
    let r = simulate(g, &Simulation::default(), &mut []).unwrap().reductions;
    r.values().iter().find(|(n, _)| *n == m).unwrap().1
}

/// The gun of a row's combination with the axis at `x`.
fn gun_at(p: &Plan, r: &Row, x: f64) -> Gun {
    let mut g = Gun::paper();
    for (name, v) in &r.others {
        match (name.as_str(), v) {
            ("e", FieldValue::Num(e)) => g.e = *e,
            ("bore_moment", FieldValue::Str(s)) => {
                g.bore_moment = if s == "gas_momentum" {
                    backlash::gun::BoreMoment::GasMomentum
                } else {
                    backlash::gun::BoreMoment::Paper
                }
            }
            _ => {}
        }
    }
    match r.axis.as_str() {
        "d" => g.d = x,
        "k" => g.k = x,
        other => panic!("axis {other}"),
    }
    let _ = p;
    g
}

const REVERSAL: &str = r#"{ "name": "rev", "grid": {
    "bore_moment": ["paper", "gas_momentum"], "e": [0.015, 0.03, 0.06, 0.1], "d": {"linspace": [-0.6, 0.6, 25]} } }"#;

fn found(rows: &[Row]) -> Vec<&Row> {
    rows.iter().filter(|r| r.value.is_some()).collect()
}

#[test]
fn direction_reversals_are_confirmed_narrow_and_stable() {
    let p = plan(REVERSAL);
    let opts = Options { axis: "d".into(), metric: "initial_direction".into(), level: None, tol: None };
    let rows = find(&p, &opts).unwrap();
    // One row per combination at least; "none in [a, b]" rows are explicit.
    assert!(rows.len() >= 8);
    let crossings = found(&rows);
    assert!(crossings.len() >= 4, "{rows:?}");
    let tol = 1e-9 * 1.2;
    for r in &crossings {
        let (lo, hi) = (r.lower.unwrap(), r.upper.unwrap());
        assert!(hi - lo < tol && hi > lo, "bracket [{lo}, {hi}]");
        // Confirmed by solving the ends independently.
        let (a, b) = (metric(&gun_at(&p, r, lo), "initial_direction"), metric(&gun_at(&p, r, hi), "initial_direction"));
        assert_ne!(a, b, "{r:?}");
        assert_eq!((Some(a), Some(b)), (r.left, r.right));
        assert!(r.error.is_none());
    }
    for r in rows.iter().filter(|r| r.value.is_none()) {
        assert_eq!((r.lower, r.upper), (Some(-0.6), Some(0.6)), "a no-crossing row spans the scan");
    }
    // Halving the tolerance moves no boundary by more than it.
    let half = find(&p, &Options { tol: Some(tol / 2.0), ..opts.clone() }).unwrap();
    // A finer scan finds the same boundaries.
    let fine = find(&plan(&REVERSAL.replace("[-0.6, 0.6, 25]", "[-0.6, 0.6, 61]")), &opts).unwrap();
    for other in [&half, &fine] {
        let again = found(other);
        assert_eq!(again.len(), crossings.len());
        for (x, y) in crossings.iter().zip(&again) {
            assert_eq!(x.others, y.others);
            assert!((x.value.unwrap() - y.value.unwrap()).abs() <= tol, "{:?} vs {:?}", x.value, y.value);
        }
    }
    // Under the paper's formulation the reversal d grows with e.
    let paper: Vec<f64> = crossings
        .iter()
        .filter(|r| r.others[0].1 == FieldValue::Str("paper".into()))
        .map(|r| r.value.unwrap())
        .collect();
    assert!(paper.len() >= 3 && paper.windows(2).all(|w| w[1] > w[0]), "{paper:?}");
}

#[test]
fn a_continuous_boundary_matches_an_interpolated_fine_scan_and_a_closed_form() {
    let p = plan(r#"{ "name": "k", "grid": { "k": {"linspace": [1.2e7, 2.4e7, 7]} } }"#);
    let level = 1.55e-3;
    let rows =
        find(&p, &Options { axis: "k".into(), metric: "abs_max".into(), level: Some(level), tol: None }).unwrap();
    let c = found(&rows);
    assert_eq!(c.len(), 1, "{rows:?}");
    let k = c[0].value.unwrap();
    let (lo, hi) = (c[0].lower.unwrap(), c[0].upper.unwrap());
    assert!(hi - lo < 1e-9 * 1.2e7);
    let (a, b) = (metric(&gun_at(&p, c[0], lo), "abs_max"), metric(&gun_at(&p, c[0], hi), "abs_max"));
    assert!((a - level) * (b - level) <= 0.0, "ends {a} {b} straddle {level}");
    // Independent: a fine scan of 201 points, the crossing by linear
    // interpolation between the two points that straddle the level.
    let n = 201;
    let xs: Vec<f64> = (0..n).map(|i| 1.2e7 + 1.2e7 * i as f64 / (n - 1) as f64).collect();
    let ys: Vec<f64> = xs.iter().map(|&x| metric(&gun_at(&p, c[0], x), "abs_max")).collect();
    let i = (0..n - 1).find(|&i| (ys[i] - level) * (ys[i + 1] - level) <= 0.0).unwrap();
    let interp = xs[i] + (level - ys[i]) * (xs[i + 1] - xs[i]) / (ys[i + 1] - ys[i]);
    let h = xs[1] - xs[0];
    assert!((k - interp).abs() < 0.01 * h, "Brent {k}, interpolated {interp} (spacing {h})");
    // f_n0 = √(k/J_k0)/2π crosses 14 Hz at k = J_k0 (2π·14)².
    let rows = find(&p, &Options { axis: "k".into(), metric: "f_n0_hz".into(), level: Some(14.0), tol: None }).unwrap();
    let exact = 2155.0 * (2.0 * std::f64::consts::PI * 14.0f64).powi(2);
    let c = found(&rows);
    assert_eq!(c.len(), 1);
    assert!((c[0].value.unwrap() - exact).abs() < 1e-9 * 1.2e7, "{:?} vs {exact}", c[0].value);
    let _ = Reductions::COLUMNS;
}

#[test]
fn boundary_cli_writes_the_table_and_refuses_bad_requests() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "rev", REVERSAL);
    let out = dir.path().join("out");
    let o = backlash().arg("boundary").arg(&study).args(["--axis", "d", "--json", "-o"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v.as_array().unwrap().iter().any(|r| r["value"].is_null()), "a no-crossing row");
    let t = backlash::output::parquet::read(&out.join("rev/boundary.parquet")).unwrap();
    let names: Vec<String> = t.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(
        names,
        [
            "bore_moment",
            "e",
            "axis",
            "metric",
            "level",
            "lower",
            "upper",
            "value",
            "left",
            "right",
            "n_solves",
            "error"
        ]
    );
    for (args, needle) in [
        (vec!["--axis", "k"], "not a grid axis"),
        (vec!["--axis", "bore_moment"], "takes names"),
        (vec!["--axis", "d", "--metric", "abs_max"], "--level"),
        (vec!["--axis", "d", "--metric", "nope"], "not a result column"),
        (vec!["--axis", "d", "--level", "1"], "continuous"),
    ] {
        let o = backlash().arg("boundary").arg(&study).args(&args).arg("-o").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let one = write_study(dir.path(), "one", r#"{"name": "one", "grid": {"d": [0.1]}}"#);
    let o = backlash().arg("boundary").arg(&one).args(["--axis", "d"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("at least 2 scan points"));
}

#[test]
fn failed_solves_are_reported_never_bracketed_over() {
    // x_R0 = 1 m: J(t) reaches 0 during recoil for the smallest J_k0.
    let p = plan(r#"{ "name": "f", "set": {"x_R0": 1.0}, "grid": { "J_k0": {"linspace": [800, 3000, 12]} } }"#);
    let rows =
        find(&p, &Options { axis: "J_k0".into(), metric: "initial_direction".into(), level: None, tol: None }).unwrap();
    let failed: Vec<&Row> = rows.iter().filter(|r| r.error.is_some()).collect();
    assert!(!failed.is_empty(), "{rows:?}");
    for r in &failed {
        assert!(r.value.is_none());
        assert!(r.error.as_ref().unwrap().contains("J_k0 = "), "{:?}", r.error);
        assert!(r.lower.unwrap() <= r.upper.unwrap());
    }
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "f",
        r#"{ "name": "f", "set": {"x_R0": 1.0}, "grid": { "J_k0": {"linspace": [800, 3000, 12]} } }"#,
    );
    let o = backlash().arg("boundary").arg(&study).args(["--axis", "J_k0", "-o"]).arg(dir.path()).output().unwrap();
    assert_eq!(o.status.code(), Some(3), "a failed solve is the exit code of a failed case");
    assert!(String::from_utf8_lossy(&o.stderr).contains("failed solve"));
}
