//! The accuracy check of every study: `accuracy.parquet` and the record in
//! `study.json` in every run; a study solved at a loose tolerance is
//! flagged with the case and column named (and the run still succeeds);
//! the check can be turned off or given a bound; shards check their own
//! sampled cases and the merge joins them into the unsharded run's tables.

mod cli_util;

use backlash::output::parquet::{f64_column, read, u64_column};
use backlash::study::plan::accuracy_sample;
use cli_util::{backlash, run, write_study};
use serde_json::Value;

const STUDY: &str = r#"{
  "name": "acc",
  "grid": { "k": {"linspace": [1.6e7, 2.0e7, 10]}, "zeta": [0.05, 0.2], "e": {"linspace": [-0.1, 0.1, 20]}, "d": {"linspace": [-0.6, 0.6, 50]} },
  "simulation": { "t_end": 0.2 }
}"#;

/// The `column` column of `accuracy.parquet`.
fn column_names(t: &polars::prelude::DataFrame) -> Vec<String> {
    t.column("column").unwrap().as_materialized_series().str().unwrap().iter().map(|c| c.unwrap().to_string()).collect()
}

fn study_json(p: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn every_run_checks_a_seeded_sample_and_records_it() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "acc", STUDY);
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("accuracy: 20 case(s) re-solved"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let s = study_json(&out.join("acc/study.json"));
    assert_eq!(s["accurate"], true);
    assert_eq!(s["accuracy"]["cases"], 20);
    assert_eq!(s["accuracy"]["bound"], 1e-6);
    assert_eq!(s["accuracy"]["reference"]["rtol"], 1e-10);
    assert!(s["accuracy"]["worst"]["deviation"].as_f64().unwrap() < 1e-6);
    // max(16, 0.1 %) of 20 000, drawn by case_id; every column of each.
    let t = read(&out.join("acc/accuracy.parquet")).unwrap();
    let names: Vec<String> = t.get_column_names().iter().map(|c| c.to_string()).collect();
    assert_eq!(names, ["case_id", "column", "value", "reference", "deviation"]);
    assert_eq!(t.height(), 20 * 30);
    let mut ids = u64_column(&t, "case_id").unwrap();
    ids.dedup();
    assert_eq!(ids, accuracy_sample(20_000));
    // The values are the cases table's.
    let cases = read(&out.join("acc/cases.parquet")).unwrap();
    let gmax = f64_column(&cases, "gamma_max").unwrap();
    let cols = column_names(&t);
    let values = f64_column(&t, "value").unwrap();
    let ids = u64_column(&t, "case_id").unwrap();
    for i in (0..t.height()).filter(|&i| cols[i] == "gamma_max") {
        assert_eq!(values[i], gmax[ids[i] as usize]);
    }
    // The dry run says what the check adds.
    let o = run(&study, &out, &["--dry-run"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("accuracy check: 20 sampled case(s)"));
}

#[test]
fn a_study_at_a_loose_tolerance_is_flagged_with_its_case_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "acc", &STUDY.replace(r#""t_end": 0.2"#, r#""t_end": 0.2, "rtol": 1e-3"#));
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "the run still succeeds");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning: accuracy: `") && err.contains("of case ") && err.contains("above the bound 1e-6"),
        "{err}"
    );
    let s = study_json(&out.join("acc/study.json"));
    assert_eq!(s["accurate"], false);
    let worst = s["accuracy"]["worst"]["deviation"].as_f64().unwrap();
    assert!(worst > 1e-6, "{worst}");
    // The worst row checked from outside: its case's value is the cases
    // table's, its reference is `simulate` of that case at the recorded
    // reference tolerances, and its deviation is the documented one.
    let (column, id) = (
        s["accuracy"]["worst"]["column"].as_str().unwrap().to_string(),
        s["accuracy"]["worst"]["case_id"].as_u64().unwrap(),
    );
    let (rtol, atol) =
        (s["accuracy"]["reference"]["rtol"].as_f64().unwrap(), s["accuracy"]["reference"]["atol"].as_f64().unwrap());
    assert_eq!(rtol, 1e-5, "100× tighter than 1e-3");
    let line =
        err.lines().find(|l| l.contains(&format!("`{column}` of case {id} "))).unwrap_or_else(|| panic!("{err}"));
    assert!(line.contains(&format!("{worst:.2e}")), "{line}");
    let t = read(&out.join("acc/accuracy.parquet")).unwrap();
    let cols = column_names(&t);
    let ids = u64_column(&t, "case_id").unwrap();
    let row = (0..t.height()).find(|&i| ids[i] == id && cols[i] == column).expect("the worst row is in the table");
    let (value, reference, deviation) = (
        f64_column(&t, "value").unwrap()[row].unwrap(),
        f64_column(&t, "reference").unwrap()[row].unwrap(),
        f64_column(&t, "deviation").unwrap()[row].unwrap(),
    );
    assert_eq!(deviation, worst);
    let cases = read(&out.join("acc/cases.parquet")).unwrap();
    assert_eq!(value, f64_column(&cases, &column).unwrap()[id as usize].unwrap(), "the run's value");
    let field = |c: &str| f64_column(&cases, c).unwrap()[id as usize].unwrap();
    let mut cmd = backlash();
    cmd.args(["simulate", "--json", "--t-end", "0.2", "--rtol", &rtol.to_string(), "--atol", &atol.to_string()]);
    for c in ["k", "zeta", "e", "d"] {
        cmd.args(["--set", &format!("{c}={}", field(c))]);
    }
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let alone: Value = serde_json::from_slice(&o.stdout).unwrap();
    let want = alone[column.as_str()].as_f64().unwrap();
    assert!((reference - want).abs() <= 1e-12 * want.abs(), "reference {reference} against simulate's {want}");
    // |value − reference| over max(|reference|, the case's own scale).
    let abs_max = alone["abs_max"].as_f64().unwrap().abs();
    let scale = match column.as_str() {
        "gamma_max" | "gamma_min" | "peak_to_peak" | "abs_max" | "gamma_first" | "gamma_exit" | "jump"
        | "jump_rate" => abs_max,
        "gamma_dot_exit" | "engagement_speed_max" => {
            abs_max * 2.0 * std::f64::consts::PI * alone["f_n0_hz"].as_f64().unwrap()
        }
        c if c.starts_with("t_") => 0.2,
        _ => 0.0,
    };
    let expected = (value - want).abs() / want.abs().max(scale);
    assert!(
        (deviation - expected).abs() <= 1e-9 * expected,
        "{column} of case {id}: deviation {deviation} against {expected}"
    );
    // The bound can be raised past it, and the check turned off.
    let study = write_study(
        dir.path(),
        "acc",
        &STUDY.replace(
            r#""t_end": 0.2"#,
            &format!(r#""t_end": 0.2, "rtol": 1e-3, "accuracy": {{"bound": {}}}"#, worst * 2.0),
        ),
    );
    let o = run(&study, &out, &[]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning: accuracy"));
    assert_eq!(study_json(&out.join("acc/study.json"))["accurate"], true);
    let study = write_study(dir.path(), "acc", &STUDY.replace(r#""t_end": 0.2"#, r#""t_end": 0.2, "accuracy": false"#));
    let o = run(&study, &out, &[]);
    assert!(o.status.success());
    let s = study_json(&out.join("acc/study.json"));
    assert!(s.get("accurate").is_none() && !out.join("acc/accuracy.parquet").exists());
}

#[test]
fn shards_check_their_own_sampled_cases_and_the_merge_joins_them() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "acc", STUDY);
    let (one, four) = (dir.path().join("one"), dir.path().join("four"));
    assert!(run(&study, &one, &[]).status.success());
    for i in 0..4 {
        assert!(run(&study, &four, &["--shard", &format!("{i}/4")]).status.success());
    }
    let o = backlash().arg("merge").arg(four.join("acc")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for t in ["accuracy.parquet", "study.json", "cases.parquet"] {
        assert_eq!(
            std::fs::read(one.join("acc").join(t)).unwrap(),
            std::fs::read(four.join("acc").join(t)).unwrap(),
            "{t}"
        );
    }
}

#[test]
fn a_bad_bound_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let study =
        write_study(dir.path(), "acc", &STUDY.replace(r#""t_end": 0.2"#, r#""t_end": 0.2, "accuracy": {"bound": -1}"#));
    let o = run(&study, &dir.path().join("out"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("simulation.accuracy.bound"));
}

#[test]
fn the_sample_is_max_16_or_a_thousandth_at_most_1000() {
    assert_eq!(accuracy_sample(5), vec![0, 1, 2, 3, 4]);
    assert_eq!(accuracy_sample(100).len(), 16);
    assert_eq!(accuracy_sample(50_000).len(), 50);
    assert_eq!(accuracy_sample(10_000_000).len(), 1000);
    let s = accuracy_sample(1_000_000);
    assert!(s.windows(2).all(|w| w[0] < w[1]) && *s.last().unwrap() < 1_000_000);
    assert_eq!(s, accuracy_sample(1_000_000), "seeded");
}
