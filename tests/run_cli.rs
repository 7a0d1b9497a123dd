//! `backlash run` end to end with the real binary: the tables it writes, read
//! back, against `backlash simulate --json` for the same parameters.

mod common;

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use backlash::output::parquet::{read, read_metadata};
use backlash::reductions::Reductions;
use common::{col_f64, col_i64, col_str};

fn backlash() -> Command {
    Command::cargo_bin("backlash").unwrap()
}

fn write_study(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(format!("{name}.json"));
    std::fs::write(&p, text).unwrap();
    p
}

const SMALL: &str = r#"{
  "name": "small",
  "grid": { "e": [0.015, -0.1], "bore_moment": ["paper", "gas_momentum"] },
  "zip": [ { "k": [1.6e7, 2.0e7], "zeta": [0.05, 0.2] } ],
  "signs": ["d"],
  "simulation": { "t_end": 0.3, "rtol": 1e-9, "atol": 1e-13 },
  "series": { "dt": 1e-3 }
}"#;

fn run(study: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    backlash().arg("run").arg(study).arg("-o").arg(out).arg("--quiet").args(extra).output().unwrap()
}

#[test]
fn cases_table_matches_simulate_for_every_row() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "small", SMALL);
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("16 cases") && stdout.contains("ok 16, failed 0"), "{stdout}");

    let df = read(&out.join("small/cases.parquet")).unwrap();
    assert_eq!(df.height(), 16);
    let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
    let mut expected = vec!["case_id", "e", "bore_moment", "k", "zeta", "d", "d_sign", "status", "error"];
    expected.extend(Reductions::COLUMNS);
    assert_eq!(names, expected);
    assert_eq!(col_i64(&df, "case_id"), (0..16).map(Some).collect::<Vec<_>>());
    assert!(col_str(&df, "status").iter().all(|s| s.as_deref() == Some("ok")));
    assert!(col_str(&df, "error").iter().all(Option::is_none));
    let (e, bm, k, z, d) =
        (col_f64(&df, "e"), col_str(&df, "bore_moment"), col_f64(&df, "k"), col_f64(&df, "zeta"), col_f64(&df, "d"));
    assert_eq!(d[0..2], [Some(0.03), Some(-0.03)], "the sign axis is the fastest");
    for i in 0..16 {
        let sets = [
            format!("e={}", e[i].unwrap()),
            format!("bore_moment={}", bm[i].as_ref().unwrap()),
            format!("k={}", k[i].unwrap()),
            format!("zeta={}", z[i].unwrap()),
            format!("d={}", d[i].unwrap()),
        ];
        let mut cmd = backlash();
        cmd.args(["simulate", "--json", "--t-end", "0.3", "--rtol", "1e-9", "--atol", "1e-13"]);
        for s in &sets {
            cmd.args(["--set", s]);
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success());
        let r: Reductions = serde_json::from_slice(&o.stdout).unwrap();
        for (name, want) in r.values() {
            let got = if name == "initial_direction" || name == "gear_engagements" {
                col_i64(&df, name)[i].map(|v| v as f64)
            } else {
                col_f64(&df, name)[i]
            };
            match got {
                Some(g) if want.is_nan() => assert!(g.is_nan(), "row {i} {name}"),
                // `run` solves the cases of a study batched (one step
                // sequence for the group, each case's error within its own
                // tolerance), `simulate` alone: they agree to the batched
                // solver's contract, not to the last bit.
                Some(g) => assert!(
                    (g - want).abs() <= 1e-7 * want.abs() || (g - want).abs() <= 1e-12,
                    "row {i} {name}: run {g}, simulate {want}"
                ),
                None => panic!("row {i} {name} is null"),
            }
        }
    }

    // Each table says how it was made.
    for table in ["cases", "series"] {
        let meta = read_metadata(&out.join(format!("small/{table}.parquet"))).unwrap();
        let get = |k: &str| {
            meta.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone()).unwrap_or_else(|| panic!("{table}: no {k}"))
        };
        let study: serde_json::Value = serde_json::from_str(&get("backlash.study")).unwrap();
        assert_eq!(study["name"], "small");
        assert_eq!(study["n_cases"], 16);
        assert!(get("backlash.version").starts_with("backlash "));
        let variants: serde_json::Value = serde_json::from_str(&get("backlash.variants")).unwrap();
        assert_eq!(variants["bore_moment"], serde_json::json!(["paper", "gas_momentum"]));
        assert_eq!(get("backlash.table"), table);
    }
    let resolved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("small/study.json")).unwrap()).unwrap();
    assert_eq!(resolved["gun"]["J_k0"], 2155.0);
    assert_eq!(resolved["axes"].as_array().unwrap().len(), 4);

    let s = read(&out.join("small/series.parquet")).unwrap();
    let names: Vec<String> = s.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(names, ["case_id", "t", "gamma", "gamma_dot", "p", "psi"]);
    assert_eq!(s.height(), 16 * 301);
    let (ids, t, g) = (col_i64(&s, "case_id"), col_f64(&s, "t"), col_f64(&s, "gamma"));
    assert_eq!((ids[0], ids[301], t[0], t[300]), (Some(0), Some(1), Some(0.0), Some(0.3)));
    let gmax = col_f64(&df, "gamma_max")[0].unwrap();
    assert!(g[..301].iter().all(|x| x.unwrap() <= gmax * (1.0 + 1e-12)), "samples never exceed the located maximum");
    // Nothing partial is left behind (the folder's lock file stays: it is
    // the lock, not data).
    let leftovers: Vec<_> = std::fs::read_dir(out.join("small"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().starts_with('.') && n != ".lock")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn one_and_two_jobs_give_identical_tables() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "small", SMALL);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    assert!(run(&study, &a, &["--jobs", "1"]).status.success());
    assert!(run(&study, &b, &["--jobs", "2"]).status.success());
    for table in ["cases.parquet", "series.parquet"] {
        let (x, y) = (read(&a.join("small").join(table)).unwrap(), read(&b.join("small").join(table)).unwrap());
        assert!(x.equals_missing(&y), "{table} differs between --jobs 1 and --jobs 2");
    }
}

#[test]
fn a_failed_case_is_a_row_and_the_study_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "f", r#"{"name": "f", "grid": {"J_k0": [2155, 20, 3000]}}"#);
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("ok 2, failed 1"));
    let df = read(&out.join("f/cases.parquet")).unwrap();
    assert_eq!(col_str(&df, "status"), [Some("ok".into()), Some("failed".into()), Some("ok".into())]);
    let err = col_str(&df, "error");
    assert!(err[0].is_none() && err[1].as_ref().unwrap().contains("J(t)"), "{err:?}");
    let gmax = col_f64(&df, "gamma_max");
    assert!(gmax[0].is_some() && gmax[1].is_none() && gmax[2].is_some());
}

#[test]
fn a_step_limit_failure_fails_its_case_in_simulate_and_in_run() {
    // A gear 5 × 10^4 times stiffer than a gun's, resolved to atol 1e-22:
    // the integrator needs more than its 10^6 steps. simulate exits 3 naming
    // t and J; in a run the case is a failed row with the same reason and
    // the other case is solved.
    let o = backlash().args(["simulate", "--set", "k=1e15", "--atol", "1e-22", "--rtol", "1e-12"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("more than 1000000 steps before t = ") && err.contains("J = "), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "s",
        r#"{"name": "s", "grid": {"k": [1.8e7, 1e15]}, "simulation": {"atol": 1e-22, "rtol": 1e-12, "t_end": 0.3}}"#,
    );
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    let df = read(&out.join("s/cases.parquet")).unwrap();
    assert_eq!(col_str(&df, "status"), [Some("ok".into()), Some("failed".into())]);
    let e = col_str(&df, "error");
    assert!(e[0].is_none() && e[1].as_ref().unwrap().starts_with("more than 1000000 steps before t = "), "{e:?}");
    assert!(col_f64(&df, "gamma_max")[0].is_some());
}

fn assert_bad_study(text: &str, key: &str) {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "bad", text);
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{text}: {err}");
    assert!(err.contains(key), "{text}: message must name `{key}`: {err}");
    assert!(!out.exists(), "{text}: a bad study creates no output directory");
}

#[test]
fn bad_studies_exit_2_and_write_nothing() {
    assert_bad_study(r#"{"name": "x", "gird": {}}"#, "gird");
    assert_bad_study(r#"{"name": "x", "grid": {"k": 5}}"#, "grid.k");
    assert_bad_study(r#"{"name": "x", "grid": {"e": []}}"#, "grid.e");
    assert_bad_study(r#"{"name": "x", "grid": {"k": {"linspace": [1, 2, 0]}}}"#, "grid.k.linspace[2]");
    assert_bad_study(r#"{"name": "x", "grid": {"e": [1e999]}}"#, "grid.e");
    assert_bad_study(r#"{"name": "x", "set": {"stiffness": 1}}"#, "set.stiffness");
    assert_bad_study(r#"{"name": "x", "set": {"k": 1e7}, "grid": {"k": [2e7]}}"#, "grid.k");
    assert_bad_study(r#"{"name": "x", "zip": [{"k": [1e7], "d": [1, 2]}]}"#, "zip[0].d");
    assert_bad_study(r#"{"name": "x", "zip": [{"zeta": [0.1], "c": [1e4]}]}"#, "zip[0].c");
    assert_bad_study(r#"{"name": "x", "grid": {"m": [15.6, 0]}}"#, "m = 0");
    assert_bad_study(r#"{"name": "x", "grid": {"e": [0.1]"#, "line 1");
}

#[test]
fn dry_run_estimates_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "small", SMALL);
    let out = dir.path().join("out");
    let o = run(&study, &out, &["--dry-run"]);
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("16 cases") && stdout.contains("estimated"), "{stdout}");
    assert!(!out.exists());
}

#[test]
fn schema_describes_study_files() {
    let o = backlash().arg("schema").output().unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let props = v["properties"].as_object().unwrap();
    for key in ["name", "gun", "set", "grid", "signs", "zip", "simulation", "series", "$schema"] {
        assert!(props.contains_key(key), "schema lacks {key}");
    }
    let gun = &v["$defs"]["GunSpec"];
    assert!(
        gun["properties"]["J_k0"].is_object() && gun.get("required").is_none(),
        "gun fields are optional overrides"
    );
}

#[test]
fn check_makes_a_failed_claim_fail_the_run() {
    // e along both signs: abs_max falls then rises, so "increasing along e"
    // fails every verdict; "decreasing along k" holds.
    let dir = tempfile::tempdir().unwrap();
    let failing = write_study(
        dir.path(),
        "claims",
        r#"{"name": "claims", "set": {"d": 0.03}, "grid": {"e": [0.015, 0.1], "k": [1.6e7, 2e7]}, "signs": ["e"],
            "simulation": {"t_end": 0.1},
            "expect": [
              {"id": "K", "claim": "amplitude falls with k", "check": {"relation": "decreasing", "metric": "abs_max", "axis": "k"}, "per": ["e"]},
              {"id": "E", "claim": "amplitude grows with e", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e"}, "per": ["k"]}
            ]}"#,
    );
    let out = dir.path().join("out");
    // Without --check a failed claim is a result: exit 0.
    let o = run(&failing, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&failing, &out, &["--check"]);
    assert_eq!(o.status.code(), Some(4), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("check: 2 of 6 verdict(s) do not hold"), "{err}");
    // The failing verdicts are printed last, and only they.
    let tail = err.rsplit("do not hold:").next().unwrap();
    assert_eq!(tail.matches("FAILS").count(), 2, "{err}");
    assert!(!tail.contains("HOLDS") && tail.contains(" E [k = "), "{err}");
    // The tables are written as without --check.
    assert!(out.join("claims/expectations.parquet").exists());

    // All claims holding: exit 0 and said so.
    let holding = write_study(
        dir.path(),
        "holds",
        r#"{"name": "holds", "grid": {"k": [1.6e7, 2e7]}, "simulation": {"t_end": 0.1},
            "expect": [{"id": "K", "claim": "amplitude falls with k", "check": {"relation": "decreasing", "metric": "abs_max", "axis": "k"}}]}"#,
    );
    let o = run(&holding, &out, &["--check"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).contains("check: all 1 verdict(s) hold"));

    // A shard judges no claims: --check goes to merge, which exits 4 too.
    let o = run(&failing, &out, &["--check", "--shard", "0/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("give --check to `backlash merge`"));
    let sharded = dir.path().join("sharded");
    for i in 0..2 {
        let shard = format!("{i}/2");
        assert!(run(&failing, &sharded, &["--shard", shard.as_str()]).status.success());
    }
    let o = backlash().arg("merge").arg(sharded.join("claims")).arg("--check").output().unwrap();
    assert_eq!(o.status.code(), Some(4), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("check: 2 of 6 verdict(s) do not hold"));
}
