//! Sampled studies end to end: the `sample` block's rows and columns, its
//! errors, reproducibility, and `backlash sensitivity` / `backlash stats` on
//! metrics whose indices are known in closed form.

mod cli_util;
mod common;

use std::path::Path;

use backlash::output::parquet::read;
use backlash::study::Plan;
use cli_util::{backlash, run, write_study};
use common::{col_f64, col_i64, col_str};
use serde_json::Value;

fn plan(text: &str) -> Plan {
    Plan::from_text(text, "t.json", Path::new(".")).unwrap()
}

const SALTELLI: &str = r#"{
  "name": "salt",
  "grid": { "bore_moment": ["paper", "gas_momentum"] },
  "sample": {
    "design": "saltelli", "n": 64, "seed": 7,
    "params": {
      "k":    { "uniform": [1.6e7, 2.0e7] },
      "zeta": { "uniform": [0.05, 0.2] },
      "e":    { "triangular": [0.01, 0.03, 0.06] },
      "d":    { "loguniform": [0.01, 0.6] }
    }
  },
  "simulation": { "t_end": 0.1 }
}"#;

#[test]
fn saltelli_rows_come_in_salib_order_and_every_grid_value_gets_them() {
    let p = plan(SALTELLI);
    assert_eq!(p.n_cases, 2 * 64 * 6);
    let names: Vec<&str> = p.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["bore_moment", "k", "zeta", "e", "d", "sample_row", "sample_role"]);
    // Sampled fields are columns, not axes to group by.
    assert_eq!(p.axis_names(), ["bore_moment"]);
    let roles = ["A", "AB:k", "AB:zeta", "AB:e", "AB:d", "B"];
    let half = 64 * 6;
    for id in 0..half as u64 {
        let a = p.case(id);
        let b = p.case(id + half as u64);
        assert_eq!(a.values[0].to_string(), "\"paper\"");
        assert_eq!(b.values[0].to_string(), "\"gas_momentum\"");
        // The same sample rows under each formulation.
        assert_eq!(a.values[1..], b.values[1..]);
        assert_eq!(a.values[5].to_string(), format!("{}", id / 6));
        assert_eq!(a.values[6].to_string(), format!("\"{}\"", roles[id as usize % 6]));
    }
    // AB:k is A with k from B.
    let row = |id: u64| p.case(id).values;
    let (a, abk, b) = (row(0), row(1), row(5));
    assert_eq!(abk[1], b[1]);
    assert_eq!(abk[2..5], a[2..5]);
    let resolved = &p.resolved["sample"];
    assert_eq!(resolved["design"], "saltelli");
    assert_eq!(resolved["scramble"], true);
    assert_eq!(resolved["rows"], 384);
    assert_eq!(resolved["params"]["e"]["triangular"][1], 0.03);
}

#[test]
fn unscrambled_sobol_rows_are_the_joe_kuo_points_after_the_origin() {
    // 8 parameters over boxes whose ends and widths are powers of two, so
    // each value is lo + u·w exactly and u is recovered exactly.
    let boxes: [(&str, f64, f64); 8] = [
        ("k", 16777216.0, 33554432.0),
        ("zeta", 0.0625, 0.125),
        ("e", 0.0, 0.0625),
        ("d", 0.0, 0.125),
        ("J_k0", 2048.0, 4096.0),
        ("rho", 512.0, 1024.0),
        ("m", 16.0, 32.0),
        ("recoil.K_b", 2048.0, 4096.0),
    ];
    let params: Vec<String> =
        boxes.iter().map(|(n, lo, hi)| format!(r#""{n}": {{"uniform": [{lo}, {hi}]}}"#)).collect();
    let p = plan(&format!(
        r#"{{"name": "s", "sample": {{"design": "sobol", "n": 1024, "scramble": false, "params": {{{}}}}}}}"#,
        params.join(", ")
    ));
    let num = |v: &backlash::gun::field::FieldValue| match v {
        backlash::gun::field::FieldValue::Num(x) => *x,
        _ => panic!(),
    };
    // SciPy's points 1..1024 from the Joe-Kuo direction numbers
    // (tests/data/sobol/joe_kuo.py writes them).
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sobol/joe_kuo_8x1024.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 1024);
    assert_eq!(p.n_cases, 1024);
    for (i, want) in rows.iter().enumerate() {
        let c = p.case(i as u64);
        for (j, (name, lo, hi)) in boxes.iter().enumerate() {
            let u = (num(&c.values[j]) - lo) / (hi - lo);
            assert_eq!(u, want[j], "row {i} {name}: u = {u}, Joe-Kuo {}", want[j]);
        }
    }
    // No role column outside saltelli and morris.
    assert!(!p.columns.iter().any(|c| c.name == "sample_role"));
}

#[test]
fn latin_hypercube_values_fill_every_stratum() {
    let p = plan(
        r#"{"name": "l", "sample": {"design": "lhs", "n": 40, "seed": 3,
            "params": {"k": {"uniform": [1.6e7, 2.0e7]}, "bore_moment": {"choice": ["paper", "gas_momentum"]}}}}"#,
    );
    let mut strata: Vec<usize> = (0..40)
        .map(|i| match p.case(i).values[0] {
            backlash::gun::field::FieldValue::Num(k) => ((k - 1.6e7) / 4e6 * 40.0) as usize,
            _ => panic!(),
        })
        .collect();
    strata.sort();
    assert_eq!(strata, (0..40).collect::<Vec<_>>());
    let paper = (0..40).filter(|&i| p.case(i).values[1].to_string() == "\"paper\"").count();
    assert_eq!(paper, 20, "choice strata split evenly");
    let mut variants: Vec<String> = p.resolved["variants"]["bore_moment"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    variants.sort();
    assert_eq!(variants, ["gas_momentum", "paper"]);
}

#[test]
fn morris_trajectories_move_one_named_parameter_per_row() {
    let p = plan(
        r#"{"name": "m", "sample": {"design": "morris", "n": 5, "seed": 1,
            "params": {"k": {"uniform": [1.6e7, 2.0e7]}, "zeta": {"normal": [0.1, 0.03], "within": [0.05, 0.2]}, "d": {"uniform": [-0.3, 0.3]}}}}"#,
    );
    assert_eq!(p.n_cases, 20);
    assert_eq!(p.resolved["sample"]["levels"], 4);
    for r in 0..5u64 {
        let rows: Vec<Vec<String>> =
            (0..4).map(|k| p.case(4 * r + k).values.iter().map(|v| v.to_string()).collect()).collect();
        assert_eq!(rows[0][4], "\"base\"");
        let mut moved: Vec<String> = Vec::new();
        for k in 1..4 {
            let role = rows[k][4].trim_matches('"').to_string();
            let col = ["k", "zeta", "d"].iter().position(|f| *f == role).expect("a parameter path");
            for (c, (now, before)) in rows[k].iter().zip(&rows[k - 1]).take(3).enumerate() {
                assert_eq!(now != before, c == col, "trajectory {r}, step {k}");
            }
            moved.push(role);
        }
        moved.sort();
        assert_eq!(moved, ["d", "k", "zeta"]);
        assert!(rows.iter().all(|row| row[3] == r.to_string()));
    }
}

#[test]
fn the_same_file_and_seed_give_the_same_table_on_any_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "salt", SALTELLI);
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    assert!(run(&study, &one, &["--jobs", "1"]).status.success());
    assert!(run(&study, &two, &["--jobs", "2"]).status.success());
    let a = read(&one.join("salt/cases.parquet")).unwrap();
    let b = read(&two.join("salt/cases.parquet")).unwrap();
    assert!(a.equals_missing(&b));
    assert_eq!(a.column("sample_row").unwrap().dtype(), &polars::prelude::DataType::UInt32);
    let other = write_study(dir.path(), "salt8", &SALTELLI.replace("\"seed\": 7", "\"seed\": 8"));
    assert!(run(&other, &dir.path().join("three"), &[]).status.success());
    let c = read(&dir.path().join("three/salt/cases.parquet")).unwrap();
    assert_ne!(col_f64(&a, "k"), col_f64(&c, "k"));
    let study_json: Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("salt/study.json")).unwrap()).unwrap();
    assert_eq!(study_json["sample"]["seed"], 7);
    assert_eq!(study_json["axes"][1]["kind"], "sample");
}

#[test]
fn bad_sample_blocks_name_the_key_and_the_fix_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let base = |sample: &str, extra: &str| format!(r#"{{"name": "bad", {extra} "sample": {sample}}}"#);
    let k = r#""k": {"uniform": [1.6e7, 2.0e7]}"#;
    let cases: Vec<(String, &[&str])> = vec![
        (base(&format!(r#"{{"design": "sobol", "n": 1000, "params": {{{k}}}}}"#), ""), &["sample.n", "512", "1024"]),
        (base(&format!(r#"{{"design": "saltelli", "n": 100, "params": {{{k}}}}}"#), ""), &["64", "128"]),
        (
            base(&format!(r#"{{"design": "lhs", "n": 10, "params": {{{k}}}}}"#), r#""set": {"k": 1.8e7},"#),
            &["sample.params.k", "set"],
        ),
        (
            base(&format!(r#"{{"design": "lhs", "n": 10, "params": {{{k}}}}}"#), r#""grid": {"k": [1.8e7, 1.9e7]},"#),
            &["sample.params.k", "grid.k"],
        ),
        (
            base(
                &format!(r#"{{"design": "lhs", "n": 10, "params": {{{k}}}}}"#),
                r#""zip": [{"k": [1.8e7], "e": [0.01]}],"#,
            ),
            &["sample.params.k", "zip[0].k"],
        ),
        (
            base(
                r#"{"design": "lhs", "n": 10, "params": {"zeta": {"uniform": [0.05, 0.2]}}}"#,
                r#""set": {"c": 2000},"#,
            ),
            &["sample.params.zeta", "damping one way"],
        ),
        (
            base(
                r#"{"design": "lhs", "n": 10, "params": {"c": {"uniform": [1000, 2000]}}}"#,
                r#""grid": {"zeta": [0.1, 0.2]},"#,
            ),
            &["zeta", "vary one"],
        ),
        (
            base(r#"{"design": "morris", "n": 10, "params": {"zeta": {"normal": [0.1, 0.02]}}}"#, ""),
            &["sample.params.zeta", "within"],
        ),
        (
            base(&format!(r#"{{"design": "lhs", "n": 10, "scramble": true, "params": {{{k}}}}}"#), ""),
            &["sample.scramble", "sobol and saltelli"],
        ),
        (
            base(r#"{"design": "lhs", "n": 10, "params": {"kk": {"uniform": [1, 2]}}}"#, ""),
            &["sample.params.kk", "unknown gun field"],
        ),
        (
            base(r#"{"design": "lhs", "n": 10, "params": {"k": {"uniform": [2, 1]}}}"#, ""),
            &["sample.params.k.uniform", "lo < hi"],
        ),
        (
            base(r#"{"design": "lhs", "n": 10, "params": {"k": {"gamma": [2, 1]}}}"#, ""),
            &["sample.params.k.gamma", "unknown law"],
        ),
        (
            base(r#"{"design": "lhs", "n": 10, "params": {"bore_moment": {"choice": ["paper", "other"]}}}"#, ""),
            &["sample.params.bore_moment.choice[1]", "gas_momentum"],
        ),
        (base(r#"{"design": "lhs", "n": 10, "params": {"bore_moment": {"uniform": [0, 1]}}}"#, ""), &["choice"]),
        (
            base(r#"{"design": "lhs", "n": 10, "params": {"k": {"uniform": [1.6e7, 2e7], "within": [1, 2]}}}"#, ""),
            &["within", "normal"],
        ),
        (
            base(r#"{"design": "morris", "n": 4, "levels": 5, "params": {"k": {"uniform": [1.6e7, 2e7]}}}"#, ""),
            &["sample.levels", "even"],
        ),
        (base(r#"{"design": "latin", "n": 4, "params": {}}"#, ""), &["sample.design", "lhs"]),
        (base(r#"{"design": "lhs", "n": 4, "params": {}}"#, ""), &["sample.params", "at least one"]),
        (
            base(r#"{"design": "lhs", "n": 20, "seed": 1, "params": {"k": {"normal": [1e5, 2e5]}}}"#, ""),
            &["invalid", "k"],
        ),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let study = write_study(dir.path(), &format!("bad{i}"), text);
        let out = dir.path().join(format!("out{i}"));
        let o = run(&study, &out, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "case {i}: {text}\n{err}");
        for n in *needles {
            assert!(err.contains(n), "case {i}: `{n}` not in: {err}");
        }
        assert!(!out.exists(), "case {i} wrote {}", out.display());
    }
}

#[test]
fn dry_run_shows_the_design_and_its_first_rows() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "salt", SALTELLI);
    let out = dir.path().join("out");
    let o = run(&study, &out, &["--dry-run"]);
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("768 cases") && s.contains("sample k,zeta,e,d × 384"), "{s}");
    assert!(s.contains("saltelli (seed 7, scrambled): 64 base rows × 6 rows each"), "{s}");
    assert!(s.contains("AB:zeta") && s.contains("… and 378 more") && s.contains("estimated"), "{s}");
    assert!(!out.exists());
}

/// Sobol' indices of c = 2ζ√(k J_k0) with independent uniform k and ζ:
/// for a product X·Y of independent factors, V = E[X²]E[Y²] − E[X]²E[Y]²,
/// S1_X = Var(X)·E[Y]² / V, S1_Y = E[X]²·Var(Y) / V, ST_X = 1 − S1_Y.
fn product_indices((a, b): (f64, f64), (p, q): (f64, f64)) -> (f64, f64) {
    let ex = 2.0 / 3.0 * (b.powf(1.5) - a.powf(1.5)) / (b - a); // E[√k]
    let ex2 = (a + b) / 2.0;
    let ey = (p + q) / 2.0;
    let ey2 = (p * p + p * q + q * q) / 3.0;
    let v = ex2 * ey2 - ex * ex * ey * ey;
    ((ex2 - ex * ex) * ey * ey / v, ex * ex * (ey2 - ey * ey) / v)
}

#[test]
fn sobol_indices_of_closed_form_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        SALTELLI.replace("\"n\": 64", "\"n\": 2048").replace("\"seed\": 7", "\"seed\": 7, \"second_order\": true");
    let study = write_study(dir.path(), "salt", &text);
    let out = dir.path().join("out");
    assert!(run(&study, &out, &[]).status.success());
    let results = out.join("salt");
    let o = backlash()
        .arg("sensitivity")
        .arg(&results)
        .args(["--metric", "c,f_n0_hz,abs_max", "--bootstrap", "200", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 3 * 4);
    let get = |bm: &str, metric: &str, param: &str| -> &Value {
        rows.iter().find(|r| r["bore_moment"] == bm && r["metric"] == metric && r["param"] == param).unwrap()
    };
    let (s1_k, s1_z) = product_indices((1.6e7, 2.0e7), (0.05, 0.2));
    for bm in ["paper", "gas_momentum"] {
        // c depends on k and ζ only, f_n0 on k only: the other parameters'
        // indices vanish exactly (their AB rows repeat A's value).
        for p in ["e", "d"] {
            for m in ["c", "f_n0_hz"] {
                assert_eq!(get(bm, m, p)["S1"], 0.0, "{bm} {m} {p}");
                assert_eq!(get(bm, m, p)["ST"], 0.0);
            }
        }
        assert_eq!(get(bm, "f_n0_hz", "zeta")["ST"], 0.0);
        let k = get(bm, "f_n0_hz", "k");
        assert!(
            (k["S1"].as_f64().unwrap() - 1.0).abs() < 0.02 && (k["ST"].as_f64().unwrap() - 1.0).abs() < 0.02,
            "{k}"
        );
        for (p, s1, st) in [("k", s1_k, 1.0 - s1_z), ("zeta", s1_z, 1.0 - s1_k)] {
            let r = get(bm, "c", p);
            let (g1, c1) = (r["S1"].as_f64().unwrap(), r["S1_conf"].as_f64().unwrap());
            let (gt, ct) = (r["ST"].as_f64().unwrap(), r["ST_conf"].as_f64().unwrap());
            assert!((g1 - s1).abs() < 0.03 && (g1 - s1).abs() < 3.0 * c1, "S1 of c for {p}: {g1} ± {c1}, exact {s1}");
            assert!((gt - st).abs() < 0.03 && (gt - st).abs() < 3.0 * ct, "ST of c for {p}: {gt} ± {ct}, exact {st}");
            assert_eq!(r["n_used"], 2048);
        }
        // The displacement indices: d and e matter, and the indices obey
        // what any variance decomposition must, within their confidence:
        // 0 ≤ S1 ≤ ST ≤ 1 for each, Σ S1 ≤ 1 ≤ Σ ST.
        let (mut sum_s1, mut sum_st, mut slack) = (0.0, 0.0, 0.0);
        for p in ["k", "zeta", "e", "d"] {
            let r = get(bm, "abs_max", p);
            let f = |k: &str| r[k].as_f64().unwrap();
            let (s1, c1, st, ct) = (f("S1"), f("S1_conf"), f("ST"), f("ST_conf"));
            assert!(s1 >= -3.0 * c1 && s1 <= st + 3.0 * (c1 + ct) && st <= 1.0 + 3.0 * ct, "{bm} abs_max {p}: {r}");
            (sum_s1, sum_st, slack) = (sum_s1 + s1, sum_st + st, slack + 3.0 * (c1 + ct));
        }
        assert!(sum_s1 <= 1.0 + slack && sum_st >= 1.0 - slack, "{bm} abs_max: Σ S1 {sum_s1}, Σ ST {sum_st}");
        let st_d = get(bm, "abs_max", "d")["ST"].as_f64().unwrap();
        assert!(st_d > 0.1, "{bm} abs_max: ST of d {st_d}: the offset d drives the amplitude");
    }
    // Second order: S2(k, ζ) of c is what the first orders leave, 1 − S1_k − S1_ζ.
    let pairs = v["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 2 * 3 * 6);
    let s2 = pairs
        .iter()
        .find(|r| r["bore_moment"] == "paper" && r["metric"] == "c" && r["param_i"] == "k" && r["param_j"] == "zeta")
        .unwrap();
    assert!((s2["S2"].as_f64().unwrap() - (1.0 - s1_k - s1_z)).abs() < 0.03, "{s2}");
    for f in ["sensitivity.parquet", "sensitivity_s2.parquet", "sensitivity.svg", "sensitivity.png"] {
        assert!(results.join(f).exists(), "{f}");
    }
    // The figure: a chart per formulation and metric, titled with its base
    // rows, each parameter a category, S1 and ST in the legend.
    let svg = std::fs::read_to_string(results.join("sensitivity.svg")).unwrap();
    for bm in ["paper", "gas_momentum"] {
        for m in ["c", "f_n0_hz", "abs_max"] {
            assert!(svg.contains(&format!("{m} — bore_moment = {bm} (2048 used)")), "no chart of {m}, {bm}");
        }
    }
    for needle in ["zeta", "S1 (first order)", "ST (total)", "(95 % confidence)"] {
        assert!(svg.contains(needle), "{needle:?}");
    }
    let t = read(&results.join("sensitivity.parquet")).unwrap();
    let names: Vec<String> = t.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(names, ["bore_moment", "metric", "param", "S1", "S1_conf", "ST", "ST_conf", "n_used", "n_dropped"]);
    assert_eq!(t.height(), 24);
    let t2 = read(&results.join("sensitivity_s2.parquet")).unwrap();
    assert_eq!(
        t2.get_column_names().iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        ["bore_moment", "metric", "param_i", "param_j", "S2", "S2_conf", "n_used"]
    );
    // --per pools bore_moment: one analysis, each formulation's base rows kept whole.
    let o = backlash()
        .arg("sensitivity")
        .arg(&results)
        .args(["--metric", "c", "--per", "", "--bootstrap", "50", "--json"])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"].as_array().unwrap().len(), 4);
    assert_eq!(v["rows"][0]["n_used"], 4096);
}

#[test]
fn morris_effects_of_closed_form_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "morris",
        r#"{"name": "morris", "sample": {"design": "morris", "n": 20, "seed": 4,
            "params": {"k": {"uniform": [1.6e7, 2.0e7]}, "zeta": {"uniform": [0.05, 0.2]}, "d": {"uniform": [-0.3, 0.3]}}},
            "simulation": {"t_end": 0.1}}"#,
    );
    let out = dir.path().join("out");
    assert!(run(&study, &out, &[]).status.success());
    let o = backlash()
        .arg("sensitivity")
        .arg(out.join("morris"))
        .args(["--metric", "f_n0_hz,zeta0,abs_max", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let get = |m: &str, p: &str| {
        v["rows"].as_array().unwrap().iter().find(|r| r["metric"] == m && r["param"] == p).unwrap().clone()
    };
    // ζ0 is ζ: its effect is the range, 0.15 per unit step, on every trajectory.
    let z = get("zeta0", "zeta");
    assert!((z["mu"].as_f64().unwrap() - 0.15).abs() < 1e-12 && z["sigma"].as_f64().unwrap() < 1e-12, "{z}");
    for p in ["k", "d"] {
        assert_eq!(get("zeta0", p)["mu_star"], 0.0);
    }
    // f_n0 rises with k, so every effect is positive: μ = μ*.
    let k = get("f_n0_hz", "k");
    assert_eq!(k["mu"], k["mu_star"]);
    assert!(k["mu"].as_f64().unwrap() > 0.0);
    assert_eq!(get("f_n0_hz", "d")["mu_star"], 0.0);
    assert!(get("abs_max", "d")["mu_star"].as_f64().unwrap() > 0.0);
    assert_eq!(k["n_used"], 20);
    let t = read(&out.join("morris/sensitivity.parquet")).unwrap();
    let names: Vec<String> = t.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(names, ["metric", "param", "mu", "mu_star", "sigma", "mu_star_conf", "n_used", "n_dropped"]);
}

#[test]
fn failed_cases_drop_their_base_row_whole_and_are_counted() {
    // x_R0 = 1 m: J(t) reaches 0 during recoil for the smallest J_k0.
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "f",
        r#"{"name": "f", "set": {"x_R0": 1.0},
            "sample": {"design": "saltelli", "n": 32, "seed": 2,
              "params": {"J_k0": {"uniform": [800, 3000]}, "k": {"uniform": [1.6e7, 2.0e7]}}},
            "simulation": {"t_end": 0.1}}"#,
    );
    let out = dir.path().join("out");
    let o = run(&study, &out, &[]);
    assert_eq!(o.status.code(), Some(3), "some cases fail");
    let cases = read(&out.join("f/cases.parquet")).unwrap();
    let failed: std::collections::BTreeSet<i64> = col_str(&cases, "status")
        .iter()
        .zip(col_i64(&cases, "sample_row"))
        .filter(|(s, _)| s.as_deref() == Some("failed"))
        .map(|(_, r)| r.unwrap())
        .collect();
    assert!(!failed.is_empty() && failed.len() < 32);
    let o = backlash().arg("sensitivity").arg(out.join("f")).args(["--metric", "abs_max", "--json"]).output().unwrap();
    assert!(o.status.success());
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"][0]["n_used"], 32 - failed.len());
    assert_eq!(v["rows"][0]["n_dropped"], failed.len());
    let o = backlash().arg("sensitivity").arg(out.join("f")).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("dropped"));
}

#[test]
fn stats_quantiles_and_limit_breaks_from_the_table() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "tol",
        r#"{"name": "tol", "grid": {"bore_moment": ["paper", "gas_momentum"]},
            "sample": {"design": "lhs", "n": 300, "seed": 5,
              "params": {"k": {"normal": [1.8e7, 5e5]}, "e": {"uniform": [0.025, 0.035]}, "d": {"uniform": [0.01, 0.05]}}},
            "simulation": {"t_end": 0.1}}"#,
    );
    let out = dir.path().join("out");
    assert!(run(&study, &out, &[]).status.success());
    let results = out.join("tol");
    let o = backlash()
        .arg("stats")
        .arg(&results)
        .args([
            "--quantiles",
            "0.025,0.5,0.975",
            "--limit",
            "abs_max<=1.9e-3",
            "--limit",
            "|gamma_exit|<1e-3",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let cases = read(&results.join("cases.parquet")).unwrap();
    let bm = col_str(&cases, "bore_moment");
    for r in rows {
        let metric = r["metric"].as_str().unwrap();
        let mut xs: Vec<f64> = col_f64(&cases, metric)
            .iter()
            .zip(&bm)
            .filter(|(_, b)| b.as_deref() == r["bore_moment"].as_str())
            .map(|(x, _)| x.unwrap())
            .collect();
        xs.sort_by(f64::total_cmp);
        assert_eq!(r["n"], 300);
        // Every quantile asked for, as NumPy's linear interpolation: at
        // h = (n − 1)·q, x[⌊h⌋] + (h − ⌊h⌋)·(x[⌊h⌋ + 1] − x[⌊h⌋]).
        for (key, q) in [("q2.5", 0.025), ("q50", 0.5), ("q97.5", 0.975)] {
            let h: f64 = 299.0 * q;
            let i = h.floor() as usize;
            let want = xs[i] + (h - i as f64) * (xs[(i + 1).min(299)] - xs[i]);
            let got = r[key].as_f64().unwrap_or_else(|| panic!("{metric}: no `{key}` in {r}"));
            assert!((got - want).abs() <= 1e-15 * want.abs().max(1e-3), "{metric} {key}: {got} against {want}");
        }
        assert_eq!(r["min"].as_f64().unwrap(), xs[0]);
        assert_eq!(r["max"].as_f64().unwrap(), xs[299]);
        let mean = xs.iter().sum::<f64>() / 300.0;
        assert!((r["mean"].as_f64().unwrap() - mean).abs() < 1e-15);
        // The sample standard deviation (n − 1).
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 299.0).sqrt();
        assert!((r["sd"].as_f64().unwrap() - sd).abs() <= 1e-12 * sd, "{metric} sd: {} against {sd}", r["sd"]);
        let broken = match metric {
            "abs_max" => xs.iter().filter(|&&x| x > 1.9e-3).count(),
            _ => xs.iter().filter(|&&x| x.abs() >= 1e-3).count(),
        };
        assert_eq!(r["n_break"], broken, "{r}");
        let f = broken as f64 / 300.0;
        assert_eq!(r["break_fraction"].as_f64().unwrap(), f);
        // The 95 % Wilson interval: the roots of (f − π)² = z²·π(1 − π)/n.
        let (n, z2) = (300.0, 1.959963984540054f64.powi(2));
        let (a, b, c) = (1.0 + z2 / n, -(2.0 * f + z2 / n), f * f);
        let root = (b * b - 4.0 * a * c).sqrt();
        // (At 0 and n breaks, the roots are 0 and z²/(n + z²), n/(n + z²) and
        // 1, written out: the quadratic loses digits there.)
        let (lo, hi) = match broken {
            0 => (0.0, z2 / (n + z2)),
            300 => (n / (n + z2), 1.0),
            _ => ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a)),
        };
        assert!((r["break_lo"].as_f64().unwrap() - lo).abs() < 1e-14, "{r}: lo {lo}");
        assert!((r["break_hi"].as_f64().unwrap() - hi).abs() < 1e-14, "{r}: hi {hi}");
    }
    for f in ["stats.parquet", "stats.svg", "stats.png"] {
        assert!(results.join(f).exists(), "{f}");
    }
    let t = read(&results.join("stats.parquet")).unwrap();
    let names: Vec<String> = t.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(
        names,
        [
            "bore_moment",
            "metric",
            "n",
            "n_failed",
            "mean",
            "sd",
            "min",
            "max",
            "q2.5",
            "q50",
            "q97.5",
            "sd_lo",
            "sd_hi",
            "pe",
            "pe_lo",
            "pe_hi",
            "limit",
            "n_break",
            "break_fraction",
            "break_lo",
            "break_hi"
        ]
    );
    // The printed table shows angles in mrad and the share with its interval.
    let o = backlash().arg("stats").arg(&results).args(["--limit", "abs_max<=1.9e-3"]).output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("mrad") && s.contains("abs_max<=1.9e-3") && s.contains("q99"), "{s}");
    // Bad input: exit 2 with the fix.
    for (args, needle) in [
        (vec!["--limit", "abs_max=2e-3"], "no comparison"),
        (vec!["--limit", "abs<=2e-3"], "not a result column"),
        (vec!["--per", "k"], "not a grid, zip or sign axis"),
        (vec!["--quantiles", "5"], "in [0, 1]"),
    ] {
        let o = backlash().arg("stats").arg(&results).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    // Sensitivity needs a saltelli or morris design and says so.
    let o = backlash().arg("sensitivity").arg(&results).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("backlash stats"));
}

#[test]
fn sensitivity_seed_and_confidence_do_what_they_say_and_an_incomplete_design_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "salt", SALTELLI);
    let out = dir.path().join("out");
    assert!(run(&study, &out, &[]).status.success());
    let results = out.join("salt");
    let json = |args: &[&str]| -> Vec<Value> {
        let o = backlash()
            .arg("sensitivity")
            .arg(&results)
            .args(["--metric", "abs_max", "--json"])
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        v["rows"].as_array().unwrap().clone()
    };
    let f = |r: &Value, k: &str| r[k].as_f64().unwrap();
    // The same seed, the same numbers; another seed, the same indices with
    // other bootstrap half-widths.
    let a = json(&["--seed", "3", "--bootstrap", "300"]);
    assert_eq!(a, json(&["--seed", "3", "--bootstrap", "300"]));
    let b = json(&["--seed", "4", "--bootstrap", "300"]);
    assert!(a.iter().zip(&b).all(|(x, y)| f(x, "S1") == f(y, "S1") && f(x, "ST") == f(y, "ST")));
    assert!(a.iter().zip(&b).any(|(x, y)| f(x, "S1_conf") != f(y, "S1_conf")));
    // --confidence scales the half-widths by the normal quantiles' ratio,
    // z(0.75)/z(0.975), on the same bootstrap.
    let half = json(&["--seed", "3", "--bootstrap", "300", "--confidence", "0.5"]);
    let ratio = 0.6744897501960817 / 1.959963984540054;
    for (x, y) in a.iter().zip(&half) {
        for k in ["S1_conf", "ST_conf"] {
            assert!(
                (f(y, k) - ratio * f(x, k)).abs() <= 1e-12 * f(x, k).max(1e-300),
                "{k}: {} vs {}",
                f(y, k),
                f(x, k)
            );
        }
    }
    // Bad options are bad input.
    for (args, says) in [
        (&["--confidence", "1.5"][..], "--confidence must be between 0 and 1"),
        (&["--metric", ""][..], "--metric needs at least one metric"),
    ] {
        let o = backlash().arg("sensitivity").arg(&results).args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(says), "{}", String::from_utf8_lossy(&o.stderr));
    }
    // A cases table missing one AB case of a base row is not a Saltelli
    // design: refused, naming the role, not analysed with the row skipped.
    let table = results.join("cases.parquet");
    let meta: Vec<(String, String)> = backlash::output::parquet::read_metadata(&table)
        .unwrap()
        .into_iter()
        .filter(|(k, _)| k != "ARROW:schema")
        .collect();
    let df = read(&table).unwrap();
    let roles = col_str(&df, "sample_role");
    let drop = roles.iter().position(|r| r.as_deref() == Some("AB:k")).unwrap();
    let keep: Vec<bool> = (0..df.height()).map(|i| i != drop).collect();
    let df = df.filter(&keep.into_iter().collect::<polars::prelude::BooleanChunked>()).unwrap();
    let mut w = backlash::output::parquet::TableWriter::create(&table, meta).unwrap();
    w.write(&df).unwrap();
    w.finish(df.clear()).unwrap();
    let o = backlash().arg("sensitivity").arg(&results).args(["--metric", "abs_max"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("has no `AB:k` case") && err.contains("not a whole Saltelli design"), "{err}");
}
