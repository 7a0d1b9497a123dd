//! Study expansion: order, case ids, signs, zip, ranges, string axes.

use std::path::Path;

use backlash::gun::field::FieldValue;
use backlash::gun::BoreMoment;
use backlash::study::{AxisKind, Plan};

fn plan(text: &str) -> Plan {
    Plan::from_text(text, "test.json", Path::new(".")).unwrap_or_else(|e| panic!("{e}"))
}

fn num(v: &FieldValue) -> f64 {
    match v {
        FieldValue::Num(x) => *x,
        FieldValue::Str(s) => panic!("expected a number, got {s}"),
    }
}

#[test]
fn expansion_is_row_major_grid_then_zip_then_signs() {
    let p = plan(
        r#"{"name": "t", "grid": {"e": [0.01, 0.02, 0.03], "d": [0.1, 0.2]},
            "zip": [{"k": [1.6e7, 2e7], "zeta": [0.05, 0.2]}], "signs": ["e"]}"#,
    );
    assert_eq!(p.n_cases, 3 * 2 * 2 * 2);
    let kinds: Vec<AxisKind> = p.axes.iter().map(|a| a.kind).collect();
    assert_eq!(kinds, [AxisKind::Grid, AxisKind::Grid, AxisKind::Zip, AxisKind::Sign]);
    let names: Vec<&str> = p.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["e", "d", "k", "zeta", "e_sign"]);
    let mut id = 0;
    for e in [0.01, 0.02, 0.03] {
        for d in [0.1, 0.2] {
            for (k, z) in [(1.6e7, 0.05), (2e7, 0.2)] {
                for s in [1.0, -1.0] {
                    let c = p.case(id);
                    assert_eq!(c.id, id);
                    let v: Vec<f64> = c.values.iter().map(num).collect();
                    assert_eq!(v, [s * e, d, k, z, s], "case {id}");
                    let g = c.gun.unwrap();
                    assert_eq!((g.e, g.d, g.k, g.zeta0()), (s * e, d, k, z));
                    // ζ on an axis: c follows k per case.
                    assert!((g.c() - 2.0 * z * (k * g.J_k0).sqrt()).abs() < 1e-9);
                    id += 1;
                }
            }
        }
    }
    assert_eq!(p.indices(13), vec![1, 1, 0, 1]);
}

#[test]
fn a_sign_on_a_field_not_swept_signs_its_base_value() {
    let p = plan(r#"{"name": "t", "set": {"d": 0.3}, "signs": ["e", "d"]}"#);
    assert_eq!(p.n_cases, 4);
    let names: Vec<&str> = p.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["e", "d", "e_sign", "d_sign"]);
    let rows: Vec<Vec<f64>> = (0..4).map(|i| p.case(i).values.iter().map(num).collect()).collect();
    assert_eq!(
        rows,
        [[0.03, 0.3, 1.0, 1.0], [0.03, -0.3, 1.0, -1.0], [-0.03, 0.3, -1.0, 1.0], [-0.03, -0.3, -1.0, -1.0]]
    );
}

#[test]
fn linspace_and_logspace_hit_their_end_points_exactly() {
    let p =
        plan(r#"{"name": "t", "grid": {"k": {"linspace": [1.2e7, 2.4e7, 10]}, "zeta": {"logspace": [0.02, 0.3, 7]}}}"#);
    let k: Vec<f64> = p.axes[0].values.column(0).map(|v| num(&v)).collect();
    let z: Vec<f64> = p.axes[1].values.column(0).map(|v| num(&v)).collect();
    assert_eq!(k.len(), 10);
    assert_eq!((k[0], k[9]), (1.2e7, 2.4e7));
    assert!((k[3] - 1.6e7).abs() < 1e-6);
    assert!(k.windows(2).all(|w| w[1] > w[0]));
    assert_eq!((z[0], z[6]), (0.02, 0.3));
    let ratio = (0.3f64 / 0.02).powf(1.0 / 6.0);
    for w in z.windows(2) {
        assert!((w[1] / w[0] - ratio).abs() < 1e-12);
    }
    let one = plan(r#"{"name": "t", "grid": {"k": {"linspace": [2e7, 3e7, 1]}}}"#);
    assert_eq!(one.n_cases, 1);
    assert_eq!(num(&one.axes[0].values.get(0, 0)), 2e7);
}

#[test]
fn string_axes_set_the_options() {
    let p = plan(
        r#"{"name": "t", "grid": {"bore_moment": ["paper", "gas_momentum"], "projectile_inertia": ["none", "rigid_body"]}}"#,
    );
    assert!(!p.columns[0].numeric);
    let c = p.case(2);
    assert_eq!(c.values[..], [FieldValue::Str("gas_momentum".into()), FieldValue::Str("none".into())]);
    assert_eq!(c.gun.unwrap().bore_moment, BoreMoment::GasMomentum);
    assert_eq!(p.variants()["bore_moment"], serde_json::json!(["paper", "gas_momentum"]));
    assert_eq!(p.variants()["recoil.model"], serde_json::json!(["hydraulic"]));
}

#[test]
fn recoil_fields_and_presets_resolve() {
    let p = plan(
        r#"{"$schema": "./schema.json", "name": "t", "gun": {"recoil": {"K_b": 2500}}, "set": {"zeta": 0.2},
            "grid": {"recoil.K_b": [1500, 2500], "pressure.0": [5e7, 6e7], "recoil.F_T": [0, 3000]}}"#,
    );
    assert_eq!(p.n_cases, 8);
    let g = p.case(7).gun.unwrap();
    assert_eq!(g.pressure_at(0.0), 6e7);
    assert_eq!(g.zeta0(), 0.2);
    match g.recoil {
        backlash::gun::Recoil::Hydraulic { K_b, F_T, .. } => {
            assert_eq!((K_b, F_T), (2500.0, 3000.0))
        }
        ref other => panic!("{other:?}"),
    }
    let locked = plan(r#"{"name": "t", "grid": {"recoil.model": ["hydraulic", "locked"]}}"#);
    assert_eq!(locked.case(1).gun.unwrap().recoil, backlash::gun::Recoil::Locked);
}

#[test]
fn case_ids_are_stable_and_the_resolved_study_lists_the_axes() {
    let text = r#"{"name": "t", "grid": {"e": [0.01, 0.02]}, "zip": [{"k": [1e7, 2e7, 3e7]}]}"#;
    let (a, b) = (plan(text), plan(text));
    for id in 0..a.n_cases {
        assert_eq!(a.case(id).values, b.case(id).values);
    }
    let r = &a.resolved;
    assert_eq!(r["n_cases"], 6);
    assert_eq!(r["axes"][1]["kind"], "zip");
    assert_eq!(r["axes"][1]["values"]["k"], serde_json::json!([1e7, 2e7, 3e7]));
    assert_eq!(r["gun"]["k"], 1.8e7, "the preset is expanded");
    assert_eq!(r["simulation"]["rtol"], 1e-8, "defaults are filled in");
}

fn bad(text: &str, needles: &[&str]) {
    match Plan::from_text(text, "bad.json", Path::new(".")) {
        Ok(_) => panic!("must be rejected: {text}"),
        Err(e) => {
            let msg = e.to_string();
            for n in needles {
                assert!(msg.contains(n), "message for {text} must contain {n:?}: {msg}");
            }
        }
    }
}

#[test]
fn bad_studies_name_the_key_and_position() {
    bad(r#"{"name": "t", "grdi": {}}"#, &["grdi", "line 1"]);
    bad(r#"{"name": "t", "simulation": {"rtol": 1e-9, "tol": 1}}"#, &["simulation", "tol"]);
    bad(r#"{"name": 5}"#, &["name", "invalid type"]);
    bad(r#"{"name": "t", "grid": {"e": "x"}}"#, &["grid.e", "line 1"]);
    bad("{\"name\": \"t\",\n \"grid\": {\"e\": []}}", &["grid.e", "line 2", "empty"]);
    bad(r#"{"name": "t", "grid": {"k": {"linspace": [1e7, 2e7, 0]}}}"#, &["grid.k.linspace[2]", "n ≥ 1"]);
    bad(r#"{"name": "t", "grid": {"k": {"linspace": [1e7, 2e7, 2.5]}}}"#, &["grid.k.linspace[2]", "whole number"]);
    bad(r#"{"name": "t", "grid": {"k": {"logspace": [0, 2e7, 3]}}}"#, &["grid.k.logspace", "> 0"]);
    bad(r#"{"name": "t", "grid": {"e": [1e999]}}"#, &["grid.e", "line 1"]);
    bad(r#"{"name": "t", "set": {"kk": 1}}"#, &["set.kk"]);
    bad(r#"{"name": "t", "grid": {"kk": [1]}}"#, &["grid.kk", "unknown gun field"]);
    bad(r#"{"name": "t", "zip": [{"k": [1e7], "kk": [1]}]}"#, &["zip[0].kk", "unknown gun field"]);
    bad(r#"{"name": "t", "set": {"e": 0.1}, "grid": {"e": [0.2]}}"#, &["grid.e", "both in `set` and on an axis"]);
    bad(r#"{"name": "t", "zip": [{"k": [1e7, 2e7], "zeta": [0.1]}]}"#, &["zip[0].zeta", "zip[0].k", "equally long"]);
    bad(r#"{"name": "t", "grid": {"zeta": [0.1]}, "zip": [{"c": [1e4]}]}"#, &["zip[0].c", "both swept"]);
    bad(r#"{"name": "t", "grid": {"e": [0.1]}, "zip": [{"e": [0.2]}]}"#, &["zip[0].e", "already swept"]);
    bad(r#"{"name": "t", "grid": {"bore_moment": ["paper", "gas"]}}"#, &["grid.bore_moment[1]", "gas_momentum"]);
    bad(r#"{"name": "t", "grid": {"k": ["stiff"]}}"#, &["grid.k[0]", "number"]);
    bad(r#"{"name": "t", "signs": ["bore_moment"]}"#, &["signs[0]", "sign"]);
    bad(r#"{"name": "../x"}"#, &["name"]);
    bad(r#"{"name": "t", "gun": "nosuchgun"}"#, &["gun", "preset"]);
    bad(
        r#"{"name": "t", "set": {"recoil.model": "locked"}, "grid": {"recoil.K_b": [1]}}"#,
        &["grid.recoil.K_b", "locked"],
    );
    bad(r#"{"name": "t", "series": {"dt": 0}}"#, &["series.dt"]);
    bad(r#"{"name": "t", "simulation": {"rtol": 0}}"#, &["simulation.rtol"]);
    // A case that fails the gun validation: the first one is reported with its values.
    bad(
        r#"{"name": "t", "grid": {"k": [1e7, -1e7, -2e7], "e": [0.1, 0.2]}}"#,
        &["case 2", "k = -1e7", "e = 0.1", "`k`", "> 0"],
    );
    bad(
        r#"{"name": "t", "simulation": {"t_end": 0.005}, "grid": {"t_g": [0.004, 0.009]}}"#,
        &["`simulation.t_end` (line 1, column", "case 1", "t_g = 0.009", "bore time"],
    );
}

#[test]
fn a_results_record_resolves_to_the_study_it_records() {
    // Every committed study.json (grids, zips, signs, samples, series,
    // claims, table recoil) is read as the study it records: the same
    // resolved study, so the same hash and the same tables.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut seen = 0;
    for entry in std::fs::read_dir(root.join("results")).unwrap().flatten() {
        let record = entry.path().join("study.json");
        let name = entry.file_name().to_string_lossy().into_owned();
        let Ok(original) = backlash::study::Plan::from_file(&root.join("studies").join(format!("{name}.json"))) else {
            continue;
        };
        let replayed = backlash::study::Plan::from_file(&record).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(replayed.hash(), original.hash(), "{name}");
        assert_eq!(replayed.n_cases, original.n_cases, "{name}");
        seen += 1;
    }
    assert!(seen >= 8, "only {seen} committed studies compared");
}

#[test]
fn a_run_of_a_results_record_writes_the_same_tables() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(
        &study,
        r#"{"name": "s", "set": {"d": 0.03}, "grid": {"e": {"linspace": [0.01, 0.06, 3]}},
            "zip": [{"k": [1.6e7, 2e7], "zeta": [0.05, 0.2]}], "signs": ["d"],
            "simulation": {"t_end": 0.2, "accuracy": {"bound": 1e-5}}, "series": {"dt": 1e-3},
            "expect": [{"id": "A", "claim": "c", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e"}}]}"#,
    )
    .unwrap();
    let sampled = dir.path().join("m.json");
    std::fs::write(
        &sampled,
        r#"{"name": "m", "sample": {"design": "saltelli", "n": 16, "seed": 4, "params": {"k": {"uniform": [1.6e7, 2e7]}, "e": {"normal": [0.03, 0.005]}}},
            "simulation": {"t_end": 0.1, "accuracy": false}}"#,
    )
    .unwrap();
    for (file, name, files) in [(&study, "s", 5), (&sampled, "m", 2)] {
        let (first, second) = (dir.path().join("first"), dir.path().join("second"));
        let ok = |args: &[&std::ffi::OsStr]| {
            let o = assert_cmd::Command::cargo_bin("backlash").unwrap().args(args).output().unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        };
        ok(&["run".as_ref(), file.as_os_str(), "-o".as_ref(), first.as_os_str(), "--quiet".as_ref()]);
        let record = first.join(name).join("study.json");
        ok(&["run".as_ref(), record.as_os_str(), "-o".as_ref(), second.as_os_str(), "--quiet".as_ref()]);
        let mut compared = 0;
        for entry in std::fs::read_dir(first.join(name)).unwrap().flatten() {
            let p = entry.path();
            if p.is_file() && p.file_name().is_some_and(|n| n != ".lock") {
                let other = second.join(name).join(p.file_name().unwrap());
                assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&other).unwrap(), "{} differs", p.display());
                compared += 1;
            }
        }
        assert_eq!(compared, files, "files compared");
        assert_eq!(
            std::fs::read_dir(second.join(name)).unwrap().count(),
            std::fs::read_dir(first.join(name)).unwrap().count()
        );
    }
}
