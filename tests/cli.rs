//! The real `backlash` binary: output formats, the series file, and every
//! class of bad input (non-zero exit, a message naming the field, nothing
//! written).

use std::path::Path;

use assert_cmd::Command;
use backlash::reductions::Reductions;

fn backlash() -> Command {
    Command::cargo_bin("backlash").unwrap()
}

fn simulate(args: &[&str]) -> std::process::Output {
    backlash().arg("simulate").args(args).output().unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `cmd`, which must succeed.
fn ok(cmd: &mut Command) -> std::process::Output {
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    o
}

#[test]
fn json_output_has_exactly_the_spec_columns() {
    let o = simulate(&["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, Reductions::COLUMNS);
    let r: Reductions = serde_json::from_value(v).unwrap();
    assert!((r.gamma_max - 1.5015066e-3).abs() < 1e-8);
}

#[test]
fn table_output_shows_angles_in_mrad() {
    let o = simulate(&[]);
    assert!(o.status.success());
    let out = String::from_utf8(o.stdout).unwrap();
    let line = out.lines().find(|l| l.starts_with("gamma_max")).unwrap();
    assert!(line.contains("1.501506") && line.ends_with("mrad"), "{line}");
}

#[test]
fn set_overrides_fields_models_and_damping() {
    let base: serde_json::Value = serde_json::from_slice(&simulate(&["--json"]).stdout).unwrap();
    let o = simulate(&[
        "--json",
        "--set",
        "k=2e7",
        "--set",
        "bore_moment=gas_momentum",
        "--set",
        "recoil.K_b=1500",
        "--set",
        "c=6e4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["c"], 6e4);
    assert!((v["zeta0"].as_f64().unwrap() - 6e4 / (2.0 * (2e7f64 * 2155.0).sqrt())).abs() < 1e-15);
    assert!(
        v["recoil_length"].as_f64().unwrap() > base["recoil_length"].as_f64().unwrap(),
        "a weaker brake recoils further"
    );
    // Switching to the locked model drops the hydraulic fields.
    let o = simulate(&["--json", "--set", "recoil.model=locked"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["recoil_length"], 0.0);
    let o = backlash().args(["gun", "--set", "recoil.model=locked"]).output().unwrap();
    let g: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(g["recoil"], serde_json::json!({"model": "locked"}));
}

#[test]
fn gun_file_overrides_the_preset() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("gun.json");
    std::fs::write(&file, r#"{"e": -0.03, "recoil": {"K_b": 2500}, "c": 50000}"#).unwrap();
    let o = simulate(&["--json", "--gun", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["c"], 5e4);
    assert_eq!(v["initial_direction"], -1, "the bore axis below the CG turns the muzzle down first");
}

#[test]
fn series_file_samples_the_dense_output() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("s.csv");
    let o = simulate(&["--json", "--series", file.to_str().unwrap(), "--dt", "1e-3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: Reductions = serde_json::from_slice(&o.stdout).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,gamma,gamma_dot,s,v,X,V,Mo,p,psi"));
    // p and ψ are empty after exit (ψ throughout without a charge).
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| if x.is_empty() { f64::NAN } else { x.parse().unwrap() }).collect())
        .collect();
    // In the bore p is the quintic at the sample's time; after exit none.
    let paper = backlash::gun::Gun::paper();
    for r in &rows {
        if r[0] <= paper.t_g {
            assert_eq!(r[8], paper.pressure_at(r[0]), "p at t = {}", r[0]);
        } else {
            assert!(r[8].is_nan(), "p after exit at t = {}", r[0]);
        }
        assert!(r[9].is_nan(), "ψ without a charge");
    }
    assert_eq!(rows.len(), 501);
    assert_eq!(rows[0][0], 0.0);
    assert!((rows[500][0] - 0.5).abs() < 1e-12);
    let exit = rows.iter().min_by(|a, b| (a[0] - 0.009).abs().total_cmp(&(b[0] - 0.009).abs())).unwrap();
    assert!((exit[1] - r.gamma_exit).abs() < 1e-9 * r.gamma_exit.abs().max(1e-3), "{exit:?} vs {}", r.gamma_exit);
    assert!((exit[4] - r.muzzle_velocity).abs() < 1e-6, "v at exit");
    // No sample exceeds the located extrema.
    assert!(rows.iter().all(|r_| r_[1] <= r.gamma_max * (1.0 + 1e-12) && r_[1] >= r.gamma_min * (1.0 + 1e-12)));
    // The moment at t = 0 is κF(d+e) − (F − F_R)d − m g x_p cos φ with x_p = 0.
    let f0 = 0.00785 * 5.55e7;
    let kappa = 1.0 / (1.0 + 5.5 / (2.0 * 15.6));
    let fr0 = 20e3 + 3e3 - 1550.0 * 9.80665 * std::f64::consts::FRAC_PI_4.sin();
    let mo0 = kappa * f0 * 0.06 - (f0 - fr0) * 0.03;
    assert!((rows[0][7] - mo0).abs() < 1e-9 * mo0.abs(), "{} vs {mo0}", rows[0][7]);
}

fn assert_bad(args: &[&str], field: &str) {
    let dir = tempfile::tempdir().unwrap();
    let series = dir.path().join("series.csv");
    let mut all: Vec<&str> = args.to_vec();
    let s = series.to_str().unwrap().to_string();
    all.extend(["--series", &s]);
    let o = simulate(&all);
    let err = stderr(&o);
    assert!(!o.status.success(), "{args:?} must fail");
    assert!(err.contains(field), "{args:?}: message must name `{field}`: {err}");
    assert!(!series.exists(), "{args:?}: nothing written");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "{args:?}: no partial files left");
}

#[test]
fn unknown_fields_are_named() {
    assert_bad(&["--set", "kk=1"], "kk");
    assert_bad(&["--set", "recoil.Kb=1"], "Kb");
    assert_bad(&["--set", "pressure.6=1"], "pressure.6");
}

#[test]
fn wrong_types_are_named() {
    assert_bad(&["--set", "k=stiff"], "k");
    assert_bad(&["--set", "bore_moment=gas"], "bore_moment");
    assert_bad(&["--set", "recoil.model=spring"], "recoil");
    assert_bad(&["--set", "pressure=[1,2]"], "pressure");
}

#[test]
fn non_finite_numbers_are_named() {
    for v in ["inf", "NaN", "1e999", "-inf"] {
        assert_bad(&["--set", &format!("e={v}")], "e");
    }
}

#[test]
fn non_positive_physical_quantities_are_named() {
    for field in ["m", "M", "omega", "A", "J_k0", "k", "t_g", "b", "rho"] {
        for v in ["0", "-1"] {
            assert_bad(&["--set", &format!("{field}={v}")], &format!("`{field}`"));
        }
    }
}

#[test]
fn both_or_neither_zeta_and_c_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let both = dir.path().join("both.json");
    std::fs::write(&both, r#"{"zeta": 0.1, "c": 1000}"#).unwrap();
    let o = simulate(&["--gun", both.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("zeta") && stderr(&o).contains("both"), "{}", stderr(&o));
    let neither = dir.path().join("neither.json");
    std::fs::write(&neither, r#"{"zeta": null}"#).unwrap();
    let o = simulate(&["--gun", neither.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("neither"), "{}", stderr(&o));
}

#[test]
fn bad_gun_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"k": 1e7,, }"#).unwrap();
    let o = simulate(&["--gun", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.json") && stderr(&o).contains("line 1"), "{}", stderr(&o));
    let unknown = dir.path().join("unknown.json");
    std::fs::write(&unknown, r#"{"stiffness": 1e7}"#).unwrap();
    let o = simulate(&["--gun", unknown.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("stiffness"), "{}", stderr(&o));
    let o = simulate(&["--gun", dir.path().join("missing.json").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("missing.json"), "{}", stderr(&o));
}

#[test]
fn bad_recoil_tables_are_named() {
    assert_bad(&["--set", r#"recoil={"model":"table","t":[0,1],"F_R":[1]}"#], "recoil.F_R");
    assert_bad(&["--set", r#"recoil={"model":"table","t":[0,0],"F_R":[1,1]}"#], "recoil.t.1");
    assert_bad(&["--set", "recoil.model=table"], "recoil");
}

#[test]
fn bad_settings_are_named() {
    assert_bad(&["--rtol", "0"], "rtol");
    assert_bad(&["--atol=-1"], "atol");
    assert_bad(&["--t-end", "0.001"], "t_end");
    assert_bad(&["--dt", "0"], "dt");
}

#[test]
fn inertia_reaching_zero_fails_the_case_with_exit_3_and_names_t_and_j() {
    let dir = tempfile::tempdir().unwrap();
    let series = dir.path().join("series.csv");
    let o = simulate(&["--set", "J_k0=20", "--series", series.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("J") && err.contains("t = "), "{err}");
    assert!(!Path::new(&series).exists(), "a failed case leaves no series file");
}

#[test]
fn a_recoil_field_the_model_lacks_is_refused_alike_by_simulate_gun_and_run() {
    let why = "`recoil.K_b` is a hydraulic recoil parameter, but the gun's recoil model is locked";
    for args in [
        vec!["simulate", "--set", "recoil.model=locked", "--set", "recoil.K_b=1500"],
        vec!["gun", "--set", "recoil.model=locked", "--set", "recoil.K_b=1500"],
    ] {
        let o = backlash().args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(why) && stderr(&o).contains("recoil.model=hydraulic"), "{}", stderr(&o));
    }
    let dir = tempfile::tempdir().unwrap();
    let gun = dir.path().join("g.json");
    std::fs::write(&gun, r#"{"recoil": {"model": "table", "t": [0, 1], "F_R": [1e4, 1e4], "K_cb": 3}}"#).unwrap();
    let o = backlash().args(["simulate", "--gun"]).arg(&gun).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("`recoil.K_cb` is a hydraulic recoil parameter, but the gun's recoil model is table"));
    // A study says the same, in `set` and on an axis.
    for study in [
        r#"{"name": "x", "set": {"recoil.model": "locked", "recoil.K_b": 1500}, "grid": {"k": [2e7]}}"#,
        r#"{"name": "x", "set": {"recoil.model": "locked"}, "grid": {"recoil.K_b": [1500]}}"#,
    ] {
        let path = dir.path().join("s.json");
        std::fs::write(&path, study).unwrap();
        let o = backlash().arg("run").arg(&path).arg("-o").arg(dir.path().join("o")).output().unwrap();
        assert_eq!(o.status.code(), Some(2));
        assert!(stderr(&o).contains(why), "{}", stderr(&o));
        assert!(!dir.path().join("o").exists());
    }
    // The model changed after its field: the later --set wins, as before.
    assert!(backlash()
        .args(["simulate", "--set", "recoil.K_b=1500", "--set", "recoil.model=locked"])
        .output()
        .unwrap()
        .status
        .success());
}

#[test]
fn first_user_slips_get_pointed_messages() {
    // A misspelt field gets its likely name.
    let o = simulate(&["--set", "zeat=0.2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no such gun field (did you mean `zeta`?)"), "{}", stderr(&o));
    // An angle in degrees: the unit and the conversion.
    let o = simulate(&["--set", "phi=45"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("angles are in radians: 45° is 0.785398 rad"), "{}", stderr(&o));
    // A value far outside any gun runs, with a warning naming the unit.
    let o = simulate(&["--set", "e=30", "--json"]);
    assert!(o.status.success());
    assert!(stderr(&o).contains("warning: `e` = 30 m is far outside what a gun has"), "{}", stderr(&o));
    assert!(stderr(&simulate(&["--json"])).is_empty(), "the paper's gun warns of nothing");
    // A stiffness per degree (1.8e7 N·m/rad is 3.14e5 N·m/deg) is named.
    let o = simulate(&["--set", "k=3.14e5", "--json"]);
    assert!(o.status.success());
    assert!(
        stderr(&o).contains("warning: `k` = 3.14e5 N·m/rad is far outside what a gun has (1e6 to 1e9 N·m/rad)")
            && stderr(&o).contains("if 3.14e5 is N·m/deg, it is 1.79909e7 N·m/rad"),
        "{}",
        stderr(&o)
    );
    // Milliseconds typed as seconds: the unit, not the pressure there.
    let o = simulate(&["--set", "t_g=9"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("gun field `t_g`: t_g = 9 s is far outside what a gun has")
            && stderr(&o).contains("9 ms is 0.009"),
        "{}",
        stderr(&o)
    );
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(&study, r#"{"name": "s", "grid": {"e": [0.03, 30]}, "simulation": {"t_end": 0.1}}"#).unwrap();
    let o = backlash().arg("run").arg(&study).arg("-o").arg(dir.path().join("o")).arg("--quiet").output().unwrap();
    assert!(o.status.success());
    assert!(stderr(&o).contains("warning: on an axis: `e` = 30 m"), "{}", stderr(&o));
    // A series file in a missing folder names the folder, not a temporary file.
    let missing = dir.path().join("nodir").join("x.csv");
    let o = backlash().args(["simulate", "--series"]).arg(&missing).output().unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("does not exist") && !stderr(&o).contains(".partial"), "{}", stderr(&o));
    // --shard 0/0 says what N is.
    let o = backlash().arg("run").arg(&study).args(["--shard", "0/0"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("N is the number of shards and must be ≥ 1, e.g. 0/4 … 3/4"), "{}", stderr(&o));
    // plot without series is a usage error (2), like an unknown axis.
    let o = backlash().arg("plot").arg(dir.path().join("o/s")).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("has no series.parquet"));
}

#[test]
fn smaller_first_user_slips() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // A limit's operator written backwards blames the operator, not --metric
    // (before any table is read: the committed folder has none).
    let o = backlash()
        .arg("stats")
        .arg(root.join("results/tolerances"))
        .args(["--limit", "abs_max=<2e-3"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("the comparison must be one of <=, <, >=, >") && !stderr(&o).contains("--metric"),
        "{}",
        stderr(&o)
    );
    let o = backlash()
        .arg("stats")
        .arg(root.join("results/tolerances"))
        .args(["--limit", "abs_max=2e-3"])
        .output()
        .unwrap();
    assert!(stderr(&o).contains("`=` alone is not one"), "{}", stderr(&o));
    // boundary: discrete sides as +1/−1, and a replaced table said so.
    let study = dir.path().join("b.json");
    std::fs::write(&study, r#"{"name": "b", "grid": {"e": [0.015], "d": [-0.3, 0.3]}, "simulation": {"t_end": 0.1}}"#)
        .unwrap();
    let boundary =
        || backlash().arg("boundary").arg(&study).args(["--axis", "d", "-o"]).arg(dir.path()).output().unwrap();
    let o = boundary();
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(table.contains(" +1 ") && table.contains(" -1 ") && !table.contains("e0"), "{table}");
    assert!(!stderr(&o).contains("replaced"));
    let o = boundary();
    assert!(stderr(&o).contains("replaced the boundary table that was there"), "{}", stderr(&o));
    // merge reports cases/s, and series rows/s only with series.
    let small = dir.path().join("m.json");
    std::fs::write(&small, r#"{"name": "m", "grid": {"k": [1.6e7, 2e7]}, "simulation": {"t_end": 0.1}}"#).unwrap();
    for i in 0..2 {
        let shard = format!("{i}/2");
        let o = backlash()
            .arg("run")
            .arg(&small)
            .arg("-o")
            .arg(dir.path())
            .args(["--quiet", "--shard", &shard])
            .output()
            .unwrap();
        assert!(o.status.success());
    }
    let o = backlash().arg("merge").arg(dir.path().join("m")).output().unwrap();
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(said.contains("cases/s)") && !said.contains("rows/s"), "{said}");
    // slurm into /tmp warns that it is node-local (scripts are still written).
    let tmp = tempfile::Builder::new().tempdir_in("/tmp").unwrap();
    let o = backlash().arg("slurm").arg(&small).args(["--shards", "2", "-o"]).arg(tmp.path()).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("local to each node"), "{}", stderr(&o));
}

#[test]
fn tables_of_a_replaced_run_are_removed_and_stale_ones_are_not_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let study = |e: &str| {
        let p = dir.path().join("m.json");
        std::fs::write(
            &p,
            format!(r#"{{"name": "m", "grid": {{"e": {e}, "d": [-0.3, 0.3, 0.6]}}, "simulation": {{"t_end": 0.1}}}}"#),
        )
        .unwrap();
        p
    };
    let wide = study("[-0.1, 0.015, 0.1]");
    ok(backlash().arg("run").arg(&wide).arg("-o").arg(&out).arg("--quiet"));
    ok(backlash().arg("rank").arg(out.join("m")));
    ok(backlash().arg("stats").arg(out.join("m")));
    ok(backlash().arg("boundary").arg(&wide).args(["--axis", "d", "-o"]).arg(&out));
    let folder = out.join("m");
    for t in ["ranking.parquet", "stats.parquet", "boundary.parquet"] {
        assert!(folder.join(t).exists(), "{t}");
    }
    // The same study again: its derived tables still hold, and stay.
    ok(backlash().arg("run").arg(&wide).arg("-o").arg(&out).arg("--quiet"));
    assert!(folder.join("ranking.parquet").exists() && folder.join("boundary.parquet").exists());
    let stale = dir.path().join("stale-ranking.parquet");
    std::fs::copy(folder.join("ranking.parquet"), &stale).unwrap();
    // A narrower grid under the same name: the old tables go, said so.
    let narrow = study("[0.015, 0.03]");
    let o = ok(backlash().arg("run").arg(&narrow).arg("-o").arg(&out).arg("--quiet"));
    for t in ["ranking.parquet", "stats.parquet", "boundary.parquet"] {
        assert!(!folder.join(t).exists(), "{t} of the wide grid is still there");
        assert!(stderr(&o).contains(&format!("removed {}", folder.join(t).display())), "{}", stderr(&o));
    }
    // A stale table put back is not drawn on the new map, with a warning.
    std::fs::copy(&stale, folder.join("ranking.parquet")).unwrap();
    let o = ok(backlash().arg("plot").arg(&folder).args(["--map", "e,d", "-o"]).arg(dir.path().join("map.svg")));
    assert!(stderr(&o).contains("was made from another run of the study than its cases.parquet"), "{}", stderr(&o));
    // Made again, it is drawn without a word.
    ok(backlash().arg("rank").arg(&folder));
    let o = ok(backlash().arg("plot").arg(&folder).args(["--map", "e,d", "-o"]).arg(dir.path().join("map.svg")));
    assert!(!stderr(&o).contains("another run"), "{}", stderr(&o));
}

/// A small run of `studies/tolerances.json` (400 guns per formulation, the
/// committed results keep only its derived tables), into `dir/tol`.
fn small_tolerance_run(dir: &std::path::Path) -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("studies/tolerances.json")).unwrap();
    let text = text.replace("\"n\": 10000", "\"n\": 400").replace("\"name\": \"tolerances\"", "\"name\": \"tol\"");
    assert!(text.contains("\"n\": 400"), "the tolerance study's sample size moved");
    let study = dir.join("tol.json");
    std::fs::write(&study, text).unwrap();
    ok(backlash().arg("run").arg(&study).arg("-o").arg(dir).arg("--quiet"));
    dir.join("tol")
}

#[test]
fn limits_take_units_and_are_drawn_in_the_axis_unit() {
    let dir = tempfile::tempdir().unwrap();
    let copy = small_tolerance_run(dir.path());
    let json = |limit: &str| {
        let o = backlash()
            .arg("stats")
            .arg(&copy)
            .args(["--metric", "abs_max,gamma_exit", "--limit", limit, "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        rows.as_array().unwrap().iter().map(|r| r["n_break"].as_u64().unwrap_or(0)).sum::<u64>()
    };
    // The same limit in rad and in mrad breaks the same cases.
    assert_eq!(json("abs_max<=2mrad"), json("abs_max<=2e-3"));
    assert_eq!(json("|gamma_exit|<=0.9mrad"), json("|gamma_exit|<=0.9e-3rad"));
    assert!(json("abs_max<=2mrad") > 0);
    // A unit of another kind names the metric's.
    let o = backlash().arg("stats").arg(&copy).args(["--limit", "abs_max<=2Hz"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("`Hz` is not a unit of abs_max, which is in rad; use rad, mrad"), "{}", stderr(&o));
    // Drawn in mrad, a limit on |m| as two lines.
    let o = backlash()
        .arg("stats")
        .arg(&copy)
        .args(["--metric", "abs_max,gamma_exit", "--limit", "abs_max<=2mrad", "--limit", "|gamma_exit|<=0.9e-3rad"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let svg = std::fs::read_to_string(copy.join("stats.svg")).unwrap();
    let panels = 2; // one per formulation
    assert_eq!(svg.matches("abs_max ≤ 2 mrad").count(), panels, "one line a panel");
    assert_eq!(svg.matches("|gamma_exit| ≤ 0.9 mrad").count(), 2 * panels, "a line at ±0.9 mrad a panel");
    assert!(!svg.contains("4e-3") && !svg.contains("<=2mrad"));
}

#[test]
fn linspace_values_and_series_times_are_the_decimals_meant() {
    use backlash::output::parquet::{f64_column, read};
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("lin.json");
    std::fs::write(
        &study,
        r#"{"name": "lin", "grid": {"e": {"linspace": [0.01, 0.06, 26]}, "k": {"logspace": [1e6, 1e9, 4]}},
            "simulation": {"t_end": 0.02}, "series": {"dt": 1e-4}}"#,
    )
    .unwrap();
    ok(backlash().arg("run").arg(&study).arg("-o").arg(dir.path()).arg("--quiet"));
    let folder = dir.path().join("lin");
    let cases = read(&folder.join("cases.parquet")).unwrap();
    let e: Vec<f64> = f64_column(&cases, "e").unwrap().into_iter().map(Option::unwrap).collect();
    // Value i is the decimal 0.01 + i·0.002, exactly as parsed from it
    // (a + (b − a)·i/(n − 1) gives 0.028000000000000004 for i = 9).
    for i in 0..26 {
        let want: f64 = format!("{}e-3", 10 + 2 * i).parse().unwrap();
        assert!(e.contains(&want), "e = {want} is not a value of the axis");
    }
    assert!(e.iter().all(|x| x.to_string().len() <= 5), "{e:?}");
    let k: Vec<f64> = f64_column(&cases, "k").unwrap().into_iter().map(Option::unwrap).collect();
    for want in [1e6, 1e7, 1e8, 1e9] {
        assert!(k.contains(&want), "k = {want:e} is not a value of the logspace");
    }
    let series = read(&folder.join("series.parquet")).unwrap();
    let t: Vec<f64> = f64_column(&series, "t").unwrap().into_iter().map(Option::unwrap).collect();
    // t == 0.0003 matches rows (3 · 1e-4 as floats is 0.00030000000000000003).
    assert_eq!(t.iter().filter(|&&x| x == 0.0003).count(), 26 * 4);
    for k in 0..=20 {
        let want: f64 = format!("{k}e-4").parse().unwrap();
        assert!(t.contains(&want), "no sample at t = {want}: {:?}", &t[..30]);
    }
    // Printed as the decimals they are.
    let o = ok(backlash().arg("rank").arg(&folder).args(["--top", "26", "--group", "e"]));
    let out = String::from_utf8(o.stdout).unwrap();
    assert!(out.contains("0.028") && !out.contains("0.02800000"), "{out}");
}

#[test]
fn stats_of_a_grid_pools_its_numeric_axes_and_of_a_saltelli_design_uses_a_and_b() {
    let dir = tempfile::tempdir().unwrap();
    let grid = dir.path().join("g.json");
    std::fs::write(
        &grid,
        r#"{"name": "g", "grid": {"bore_moment": ["paper", "gas_momentum"], "e": [0.015, 0.03, 0.06],
            "d": [0.03, 0.3]}, "signs": ["d"], "simulation": {"t_end": 0.05}}"#,
    )
    .unwrap();
    ok(backlash().arg("run").arg(&grid).arg("-o").arg(dir.path()).arg("--quiet"));
    let o = ok(backlash().arg("stats").arg(dir.path().join("g")).args(["--metric", "abs_max", "--json"]));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    // One row per formulation, each the spread over the 3 × 2 × 2 grid.
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert!(rows.iter().all(|r| r["n"] == 12 && r.get("e").is_none()), "{rows:?}");
    assert!(stderr(&o).contains("note: pooled over e, d, d_sign"), "{}", stderr(&o));
    // --per splits as asked, and says nothing of pooling.
    let o = ok(backlash().arg("stats").arg(dir.path().join("g")).args(["--metric", "abs_max", "--per", "e", "--json"]));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 3);
    assert!(!stderr(&o).contains("pooled"), "{}", stderr(&o));

    // A Saltelli design: 64 base rows, 2 parameters → A, B, AB:k, AB:zeta.
    let salt = dir.path().join("s.json");
    std::fs::write(
        &salt,
        r#"{"name": "s", "sample": {"design": "saltelli", "n": 64, "seed": 1,
            "params": {"k": {"uniform": [1.6e7, 2e7]}, "zeta": {"uniform": [0.05, 0.2]}}},
            "simulation": {"t_end": 0.05}}"#,
    )
    .unwrap();
    ok(backlash().arg("run").arg(&salt).arg("-o").arg(dir.path()).arg("--quiet"));
    let o = ok(backlash().arg("stats").arg(dir.path().join("s")).args(["--metric", "abs_max", "--per", "", "--json"]));
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows[0]["n"], 128, "the A and B rows only: {rows:?}");
    assert!(stderr(&o).contains("the A and B rows of the Saltelli design (128 of 256 cases)"), "{}", stderr(&o));
    // A Morris design is said not to be a random sample.
    let morris = dir.path().join("m.json");
    std::fs::write(
        &morris,
        r#"{"name": "m", "sample": {"design": "morris", "n": 8, "seed": 1,
            "params": {"k": {"uniform": [1.6e7, 2e7]}, "zeta": {"uniform": [0.05, 0.2]}}},
            "simulation": {"t_end": 0.05}}"#,
    )
    .unwrap();
    ok(backlash().arg("run").arg(&morris).arg("-o").arg(dir.path()).arg("--quiet"));
    let o = ok(backlash().arg("stats").arg(dir.path().join("m")).args(["--metric", "abs_max"]));
    assert!(stderr(&o).contains("Morris design's trajectories are not a random sample"), "{}", stderr(&o));
}

#[test]
fn sign_columns_are_int8() {
    use polars::prelude::DataType;
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(
        &study,
        r#"{"name": "s", "grid": {"e": [0.015, 0.03], "d": [0.03]}, "signs": ["e"], "simulation": {"t_end": 0.05}}"#,
    )
    .unwrap();
    ok(backlash().arg("run").arg(&study).arg("-o").arg(dir.path()).arg("--quiet"));
    let cases = backlash::output::parquet::read(&dir.path().join("s/cases.parquet")).unwrap();
    let col = cases.column("e_sign").unwrap();
    assert_eq!(col.dtype(), &DataType::Int8);
    let signs: Vec<i8> = col.i8().unwrap().into_no_null_iter().collect();
    assert_eq!(signs, [1, -1, 1, -1]);
    // Read back as numbers by every reader: split per sign.
    let o = ok(backlash().arg("stats").arg(dir.path().join("s")).args(["--per", "e_sign", "--metric", "abs_max"]));
    let out = String::from_utf8(o.stdout).unwrap();
    assert!(out.lines().any(|l| l.trim_start().starts_with("-1 ")), "{out}");
}

#[test]
fn slurm_refuses_zero_cpus_or_shards_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/fig2_stiffness.json");
    for (args, says) in [
        (&["--shards", "2", "--cpus-per-task", "0"][..], "--cpus-per-task must be ≥ 1"),
        (&["--shards", "0"][..], "--shards must be between 1 and the study's 6 cases, got 0"),
        (&["--shards", "7"][..], "--shards must be between 1 and the study's 6 cases, got 7"),
    ] {
        let o = backlash().arg("slurm").arg(&study).args(args).arg("-o").arg(dir.path()).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
        assert!(!dir.path().join("fig2_stiffness").exists(), "{args:?} wrote scripts");
    }
}

#[test]
fn bench_times_the_solver_and_reports_its_accuracy() {
    // One pass of each mode: the case set is solved (its steps and
    // evaluations counted) and checked against a tighter solve.
    let o = ok(backlash().args(["bench", "--repeat", "1"]));
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    let line = text.lines().find(|l| l.starts_with("median ")).unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains("µs per case") && line.contains("steps and") && line.contains("f evals per case"), "{line}");
    // The number printed after `marker` on a line.
    let after = |line: &str, marker: &str| -> f64 {
        line.split(marker).nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap()
    };
    let worst = after(line, "worst reduction error ");
    assert!(worst > 0.0 && worst < 1e-7, "{line}");
    let o = ok(backlash().args(["bench", "--repeat", "1", "--batched"]));
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(text.contains("256 cases (k × ζ × e × d)"), "{text}");
    let line = text.lines().find(|l| l.starts_with("median ")).unwrap_or_else(|| panic!("{text}"));
    let diff = after(line, "largest difference from the single-case path ");
    assert!(diff < 1e-6, "{line}");
    // The ensemble: its guns solved in lanes (a failed one fails the
    // command), and the arithmetic's share of a case is its time per lane
    // attempt times the attempts a case takes alone.
    let o = ok(backlash().args(["bench", "--repeat", "1", "--ensemble", "--lanes", "64"]));
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(text.contains("2048 guns") && text.contains("64 lanes"), "{text}");
    // In the bore and after exit, then weighted by the share of the steps
    // a case takes in the bore.
    let line =
        text.lines().find(|l| l.starts_with("arithmetic alone, in the bore: ")).unwrap_or_else(|| panic!("{text}"));
    let (inside, outside) = (after(line, "median "), after(line, "after exit: "));
    assert!(inside > 0.0 && outside > 0.0, "{line}");
    let line = text.lines().find(|l| l.starts_with("arithmetic alone: ")).unwrap_or_else(|| panic!("{text}"));
    let (share, ns, attempts) = (after(line, "arithmetic alone: ") / 100.0, after(line, ", so "), after(line, " × "));
    let limit = after(line, "attempts per case alone = ");
    assert!(share > 0.05 && share < 0.5 && (60.0..120.0).contains(&attempts), "{line}");
    assert!((ns - (share * inside + (1.0 - share) * outside)).abs() <= 0.1 + 1e-3 * ns, "{line}");
    assert!((limit - ns * attempts / 1e3).abs() <= 0.01 + 1e-3 * limit, "{line}");
    let line = text.lines().find(|l| l.starts_with("median ")).unwrap_or_else(|| panic!("{text}"));
    assert!(after(line, "median ") > 0.0 && line.contains("the arithmetic is "), "{line}");
    let o = backlash().args(["bench", "--lanes", "8"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--batched or --ensemble"), "{}", stderr(&o));
}

/// A file refused with exit 2 by `backlash COMMAND FILE`; its stderr.
fn refused_file(command: &str, text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("f.json");
    std::fs::write(&f, text).unwrap();
    let o = backlash().arg(command).arg(&f).arg("-o").arg(dir.path().join("o")).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!dir.path().join("o").exists(), "nothing written");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn near_misses_get_their_spelling_and_json_slips_their_fix() {
    // A recoil field, a grid axis and a metric a letter off.
    let e = stderr(&simulate(&["--set", "recoil.Kb=3"]));
    assert!(e.contains("`recoil.Kb`") && e.contains("(did you mean `K_b`?)"), "{e}");
    let e = refused_file("run", r#"{"name": "t", "grid": {"kk": [2e7]}}"#);
    assert!(e.contains("`grid.kk` (line 1") && e.contains("(did you mean `k`?)"), "{e}");
    let optimize = |objective: &str| {
        format!(
            r#"{{"name": "o", "variables": {{"d": {{"bounds": [0.02, 0.5]}}}}, "uncertain": {{"grid": {{"zeta": [0.05, 0.1]}}}}, "objective": {objective}}}"#
        )
    };
    let e = refused_file("optimize", &optimize(r#"{"metric": "absmax", "agg": "worst"}"#));
    assert!(e.contains("`objective.metric`") && e.contains("(did you mean `abs_max`?)"), "{e}");
    // An objective's agg: the largest is `worst`, and `exceedance` (a
    // constraint's) is not offered.
    let e = refused_file("optimize", &optimize(r#"{"metric": "abs_max", "agg": "max"}"#));
    assert!(e.contains("`objective.agg`") && e.contains("the largest is `worst`"), "{e}");
    assert!(!e.contains("`sd`, `exceedance`") && e.contains("is for constraints"), "{e}");
    // JSON has no NaN: said, with the key.
    let e = refused_file("run", r#"{"name": "t", "grid": {"k": [NaN]}}"#);
    assert!(e.contains("`grid.k[0]`") && e.contains("JSON has no NaN"), "{e}");
}
