//! `backlash fit` against known answers: synthetic firing trials made by the
//! engine (its dense output at the records' times, with seeded Gaussian
//! noise) fitted back. Recovery from a start 20-30 % away, estimates within
//! their standard errors, calibrated intervals over many noise
//! realisations, the identifiability warning for parameters that enter the
//! data only together, local minima that only several starts escape, and
//! every kind of bad fit file refused with its key, file and row named.

mod cli_util;

use std::path::{Path, PathBuf};

use backlash::fit::plan::FitPlan;
use backlash::fit::{self, FitOptions};
use backlash::gun::{spec, Gun};
use backlash::reductions::simulate;
use backlash::series::{Probe, Quantity};
use backlash::solve::{Observer, Simulation};
use cli_util::backlash;
use rand::{RngExt, SeedableRng};
use statrs::distribution::{ContinuousCDF, Normal};

/// The truth of every synthetic trial: a gun unlike the preset.
const TRUTH: &str = r#"{"k": 2.3e7, "zeta": 0.14, "bore_moment": "gas_momentum", "recoil": {"K_b": 2600}}"#;

fn gun(overrides: &str) -> Gun {
    let mut g = spec::paper();
    spec::apply_overrides(&mut g, &serde_json::from_str(overrides).unwrap(), "test").unwrap();
    Gun::from_json(&g).unwrap()
}

/// The fit's solver settings.
fn sim() -> Simulation {
    backlash::fit::plan::default_simulation()
}

/// The exact model values of `truth` at `times` for each quantity.
fn exact(truth: &Gun, times: &[f64], quantities: &[Quantity]) -> Vec<Vec<f64>> {
    let requests: Vec<(Quantity, &[f64])> = quantities.iter().map(|&q| (q, times)).collect();
    let mut probe = Probe::new(&requests);
    {
        let mut extra: [&mut dyn Observer; 1] = [&mut probe];
        simulate(truth, &sim(), &mut extra).unwrap();
    }
    probe.values
}

/// t = i·dt for i = 0..=n, each the f64 nearest the decimal.
fn times(dt_micro: u64, n: u64) -> Vec<f64> {
    (0..=n).map(|i| format!("{}e-6", i * dt_micro).parse().unwrap()).collect()
}

/// Seeded standard normal draws (inverse CDF of ChaCha8 uniforms).
fn normals(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::standard();
    (0..n)
        .map(|_| {
            let u = ((rng.random::<u64>() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
            normal.inverse_cdf(u)
        })
        .collect()
}

/// Writes a CSV of named columns.
fn write_csv(path: &Path, names: &[&str], columns: &[&[f64]]) {
    let mut s = names.join(",") + "\n";
    for i in 0..columns[0].len() {
        s += &columns.iter().map(|c| format!("{}", c[i])).collect::<Vec<_>>().join(",");
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

/// A trial: γ every `dt_micro` µs to 0.5 s and X to 0.3 s, noise of
/// 2e-5 rad and 1e-3 m scaled by `noise` (0: exact), written to
/// `dir/trial.csv`.
fn trial(dir: &Path, dt_micro: u64, noise: f64, seed: u64) -> PathBuf {
    let t = times(dt_micro, 500_000 / dt_micro);
    let v = exact(&gun(TRUTH), &t, &[Quantity::Gamma, Quantity::X]);
    let z = normals(seed, 2 * t.len());
    let g: Vec<f64> = v[0].iter().zip(&z).map(|(x, z)| x + noise * 2e-5 * z).collect();
    let x: Vec<f64> = v[1].iter().zip(&z[t.len()..]).map(|(x, z)| x + noise * 1e-3 * z).collect();
    let path = dir.join("trial.csv");
    write_csv(&path, &["t", "gamma", "X"], &[&t, &g, &x]);
    path
}

/// A fit file of zeta, k and recoil.K_b to the trial's γ and X.
fn fit_file(dir: &Path, initial: (f64, f64, f64), multistart: u32, extra: &str) -> PathBuf {
    let text = format!(
        r#"{{
  "name": "t",
  "set": {{"bore_moment": "gas_momentum"}},
  "params": {{
    "zeta": {{"initial": {}, "bounds": [0.01, 0.5]}},
    "k": {{"initial": {}, "bounds": [1e7, 4e7], "scale": "log"}},
    "recoil.K_b": {{"initial": {}, "bounds": [500, 8000]}}
  }},
  "data": [
    {{"name": "angle", "csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 2e-5}},
    {{"name": "recoil", "csv": "trial.csv", "t": "t", "column": "X", "quantity": "X", "sigma": 1e-3, "window": [0, 0.3]}}
  ],
  "multistart": {multistart}{extra}
}}"#,
        initial.0, initial.1, initial.2
    );
    let p = dir.join("fit.json");
    std::fs::write(&p, text).unwrap();
    p
}

fn truth_of(name: &str) -> f64 {
    match name {
        "zeta" => 0.14,
        "k" => 2.3e7,
        "recoil.K_b" => 2600.0,
        n if n.starts_with("offset:") => 0.0,
        n => panic!("no truth for {n}"),
    }
}

#[test]
fn noise_free_data_give_every_parameter_back_to_1e_6_from_a_start_20_to_30_percent_away() {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 500, 0.0, 0);
    // −21 %, −24 %, +27 %, one start.
    let plan = FitPlan::from_file(&fit_file(dir.path(), (0.11, 1.75e7, 3300.0), 1, "")).unwrap();
    let r = fit::run(&plan, &FitOptions::default()).unwrap();
    assert!(r.converged && r.ok(), "{}", r.text());
    for p in &r.params {
        let truth = truth_of(&p.param);
        let rel = (p.estimate - truth).abs() / truth;
        assert!(rel < 1e-6, "{}: {} against {truth} ({rel:.2e} relative)\n{}", p.param, p.estimate, r.text());
    }
    assert!(r.chi2 < 1e-6, "χ² {} on exact data", r.chi2);
}

#[test]
fn the_committed_trial_s_estimates_lie_within_3_standard_errors_of_its_truth() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("studies/fits");
    let plan = FitPlan::from_file(&root.join("trial_3.json")).unwrap();
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("trial_gun.json")).unwrap()).unwrap();
    let r = fit::run(&plan, &FitOptions::default()).unwrap();
    assert!(r.ok(), "{}", r.text());
    assert_eq!(r.at_best.len(), r.starts.len(), "every start reaches the optimum\n{}", r.text());
    for p in &r.params {
        let t = match p.param.as_str() {
            "recoil.K_b" => truth["recoil"]["K_b"].as_f64().unwrap(),
            n if n.starts_with("offset:") => 0.0,
            n => truth[n].as_f64().unwrap(),
        };
        assert!(p.se_valid && p.se > 0.0);
        let z = (p.estimate - t) / p.se;
        assert!(z.abs() < 3.0, "{}: {} is {z:.2} SE from {t}", p.param, p.estimate);
    }
}

/// Fits `count` noise realisations of one trial; per parameter the share of
/// 95 % intervals holding the truth, and the sd of the estimates over the
/// mean reported SE.
fn coverage(count: u64, first_seed: u64) -> Vec<(String, f64, f64)> {
    let dir = tempfile::tempdir().unwrap();
    let t = times(1000, 500);
    let v = exact(&gun(TRUTH), &t, &[Quantity::Gamma, Quantity::X]);
    let mut est: Vec<Vec<(f64, f64, bool)>> = Vec::new();
    for k in 0..count {
        let z = normals(first_seed + k, 2 * t.len());
        let g: Vec<f64> = v[0].iter().zip(&z).map(|(x, z)| x + 2e-5 * z).collect();
        let x: Vec<f64> = v[1].iter().zip(&z[t.len()..]).map(|(x, z)| x + 1e-3 * z).collect();
        write_csv(&dir.path().join("trial.csv"), &["t", "gamma", "X"], &[&t, &g, &x]);
        let plan = FitPlan::from_file(&fit_file(dir.path(), (0.14, 2.3e7, 2600.0), 1, "")).unwrap();
        let r = fit::run(&plan, &FitOptions::default()).unwrap();
        assert!(r.ok(), "realisation {k}\n{}", r.text());
        est.push(
            r.params
                .iter()
                .map(|p| (p.estimate, p.se, p.ci.0 <= truth_of(&p.param) && truth_of(&p.param) <= p.ci.1))
                .collect(),
        );
    }
    let names = ["zeta", "k", "recoil.K_b"];
    (0..3)
        .map(|j| {
            let n = est.len() as f64;
            let covered = est.iter().filter(|e| e[j].2).count() as f64 / n;
            let mean = est.iter().map(|e| e[j].0).sum::<f64>() / n;
            let sd = (est.iter().map(|e| (e[j].0 - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let mean_se = est.iter().map(|e| e[j].1).sum::<f64>() / n;
            (names[j].to_string(), covered, sd / mean_se)
        })
        .collect()
}

/// Over 2000 realisations (about 13 s), what docs/guide/fitting.md and
/// BENCHMARKS.md state: coverage 93-97 % and the estimates' spread equal to
/// their mean SE to 2 % (the seeds are fixed, so the figures are too).
#[test]
fn over_2000_noise_realisations_the_95_percent_intervals_are_calibrated() {
    for (name, covered, ratio) in coverage(2000, 50_000) {
        println!("{name}: coverage {covered:.4}, sd of the estimates / mean SE {ratio:.4}");
        assert!(
            (0.93..=0.97).contains(&covered),
            "{name}: the 95 % intervals hold the truth in {:.2} %",
            100.0 * covered
        );
        assert!((ratio - 1.0).abs() <= 0.02, "{name}: sd of the estimates is {ratio:.4} × the mean SE");
    }
}

/// F_f0 and F_T fitted to X(t) over the recoil stroke alone (0 to 0.15 s),
/// where they act only as their sum.
const STROKE_FIT: &str = r#"{
  "name": "t",
  "set": {"bore_moment": "gas_momentum", "k": 2.3e7, "zeta": 0.14, "recoil.K_b": 2600},
  "params": {
    "recoil.F_f0": {"initial": 18000, "bounds": [5000, 40000]},
    "recoil.F_T": {"initial": 4000, "bounds": [500, 10000]}
  },
  "data": [{"csv": "trial.csv", "t": "t", "column": "X", "quantity": "X", "sigma": 1e-3, "window": [0, 0.15]}],
  "multistart": 1
}"#;

#[test]
fn the_preload_and_the_friction_enter_the_recoil_stroke_only_as_their_sum() {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 500, 1.0, 7);
    let text = STROKE_FIT;
    std::fs::write(dir.path().join("fit.json"), text).unwrap();
    let plan = FitPlan::from_file(&dir.path().join("fit.json")).unwrap();
    let r = fit::run(&plan, &FitOptions::default()).unwrap();
    let w = r.warnings.join("\n");
    assert!(w.contains("recoil.F_f0 and recoil.F_T enter these data only together"), "{}", r.text());
    assert!(r.params.iter().all(|p| !p.se_valid), "{}", r.text());
    assert!(r.condition_number > 1e8, "{}", r.condition_number);
    // An arbitrary split is not a usable optimum: the command exits 3.
    assert!(!r.ok() && r.params.iter().all(|p| !p.determined), "{}", r.text());
    // Their sum is pinned down: the fit found the valley.
    let sum: f64 = r.params.iter().map(|p| p.estimate).sum();
    assert!((sum - 23000.0).abs() < 300.0, "F_f0 + F_T = {sum}");
    // The same fit over the counter-recoil too separates them.
    let text = text.replace("[0, 0.15]", "[0, 0.5]");
    std::fs::write(dir.path().join("fit.json"), text).unwrap();
    let plan = FitPlan::from_file(&dir.path().join("fit.json")).unwrap();
    let r = fit::run(&plan, &FitOptions::default()).unwrap();
    assert!(r.warnings.iter().all(|w| !w.contains("only together")), "{}", r.text());
    assert!(r.params.iter().all(|p| p.se_valid), "{}", r.text());
    assert!(r.ok(), "{}", r.text());
}

/// k alone, from far below the truth, on a lightly damped gun (ζ = 0.03)
/// whose record is its free vibration after the recoil (0.25 to 0.7 s): the
/// phase slips by whole cycles as k moves, so χ²(k) has a minimum per
/// cycle (at about 1.48e7, 2.3e7 and 3.4e7 here).
fn k_alone(dir: &Path, multistart: u32) -> fit::FitReport {
    let truth = gun(r#"{"k": 2.3e7, "zeta": 0.03, "bore_moment": "gas_momentum", "recoil": {"K_b": 2600}}"#);
    let t: Vec<f64> = times(1000, 700).into_iter().filter(|&t| t >= 0.25).collect();
    let s = Simulation { t_end: 0.7, ..sim() };
    let requests: Vec<(Quantity, &[f64])> = vec![(Quantity::Gamma, &t)];
    let mut probe = Probe::new(&requests);
    {
        let mut extra: [&mut dyn Observer; 1] = [&mut probe];
        simulate(&truth, &s, &mut extra).unwrap();
    }
    let g: Vec<f64> = probe.values[0].iter().zip(normals(11, t.len())).map(|(x, z)| x + 2e-5 * z).collect();
    write_csv(&dir.join("free.csv"), &["t", "gamma"], &[&t, &g]);
    let text = format!(
        r#"{{
      "name": "t",
      "set": {{"bore_moment": "gas_momentum", "zeta": 0.03, "recoil.K_b": 2600}},
      "params": {{"k": {{"initial": 1.2e7, "bounds": [1e7, 4e7], "scale": "log"}}}},
      "data": [{{"csv": "free.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 2e-5}}],
      "multistart": {multistart},
      "simulation": {{"t_end": 0.7}}
    }}"#
    );
    std::fs::write(dir.join("fit.json"), text).unwrap();
    fit::run(&FitPlan::from_file(&dir.join("fit.json")).unwrap(), &FitOptions::default()).unwrap()
}

#[test]
fn one_start_locks_onto_the_wrong_cycle_where_the_default_starts_find_k() {
    let dir = tempfile::tempdir().unwrap();
    let one = k_alone(dir.path(), 1);
    let eight = k_alone(dir.path(), 8);
    let (k1, k8) = (one.params[0].estimate, eight.params[0].estimate);
    assert!(one.converged && (k1 / 2.3e7 - 1.0).abs() > 0.2, "one start ended at k = {k1}\n{}", one.text());
    assert!(one.chi2 > 100.0 * eight.chi2, "χ² {} against {}", one.chi2, eight.chi2);
    assert!(((k8 - 2.3e7) / eight.params[0].se).abs() < 3.0, "eight starts ended at k = {k8}\n{}", eight.text());
    assert!(eight.minima.len() > 1, "several minima were found\n{}", eight.text());
    assert!(eight.warnings.iter().any(|w| w.contains("other minima")), "{}", eight.text());
}

#[test]
fn a_pressure_table_of_the_polynomial_at_10_microseconds_gives_its_reductions_to_1e_6() {
    let dir = tempfile::tempdir().unwrap();
    let paper = Gun::paper();
    let t: Vec<f64> = times(10, 901);
    let p: Vec<f64> = t.iter().map(|&t| paper.pressure_at(t)).collect();
    write_csv(&dir.path().join("p.csv"), &["time", "pressure"], &[&t, &p]);
    let file = dir.path().join("gun.json");
    std::fs::write(&file, r#"{"pressure": {"csv": "p.csv", "t": "time", "p": "pressure"}}"#).unwrap();
    let (value, table) = backlash::gun::resolve(Some(&file), &[]).unwrap();
    assert!(value["pressure"]["table"]["t"].as_array().unwrap().len() == 902);
    let s = Simulation::default();
    let (a, b) = (simulate(&paper, &s, &mut []).unwrap().reductions, simulate(&table, &s, &mut []).unwrap().reductions);
    for ((name, x), (_, y)) in a.values().iter().zip(b.values().iter()) {
        // A table's largest pressure is at one of its nodes, 10 µs apart:
        // checked below against that spacing.
        if *name == "p_max" || *name == "t_p_max" || (x.is_nan() && y.is_nan()) {
            continue;
        }
        // The jump's terms are angles, on γ's scale.
        let own = if name.starts_with("jump") { a.abs_max } else { x.abs() };
        let scale = own.max(if name.starts_with("t_") { 1e-3 } else { 1e-12 });
        assert!((x - y).abs() <= 1e-6 * scale, "{name}: {x} against {y}");
    }
    // The node nearest the maximum lies within 5 µs of it, where the
    // quintic's curvature (p'' ≈ 1e13 Pa/s²) moves p by < 1.5e2 Pa.
    assert!((a.t_p_max - b.t_p_max).abs() <= 5e-6, "t_p_max {} against {}", a.t_p_max, b.t_p_max);
    assert!((a.p_max - b.p_max).abs() <= 1e-6 * a.p_max, "p_max {} against {}", a.p_max, b.p_max);
    // Every node in the bore is a stop: the table case takes more steps.
    let steps = |g: &Gun| simulate(g, &s, &mut []).unwrap().run.stats.accepted;
    assert!(steps(&table) > 900 && steps(&paper) < 200);
}

/// `backlash gun --set pressure=…` for a bad table: exit 2 and the words.
fn bad_gun(set: &str, words: &str) {
    let out = backlash().args(["gun", "--set", &format!("pressure={set}")]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{set}: {err}");
    assert!(err.contains(words), "{set}: `{err}` lacks `{words}`");
}

#[test]
fn bad_pressure_tables_are_refused_with_the_node_and_the_fix() {
    bad_gun(r#"{"table": {"t": [0, 0.005, 0.004, 0.01], "p": [1e7, 5e7, 5e7, 4e7]}}"#, "pressure.table.t.2");
    bad_gun(r#"{"table": {"t": [0.001, 0.01], "p": [1e7, 4e7]}}"#, "at or before the shot");
    bad_gun(r#"{"table": {"t": [0, 0.005], "p": [1e7, 4e7]}}"#, "before the projectile's exit");
    bad_gun(r#"{"table": {"t": [0, 0.01], "p": [1e7]}}"#, "one p (Pa) per time");
    bad_gun(r#"{"table": {"t": [0, 0.01], "p": [1e7, -1e7]}}"#, "p(t_g)");
    bad_gun(r#"{"table": {"t": [0, "x"], "p": [1e7, 1e7]}}"#, "pressure.table.t.1");
    bad_gun(r#"{"table": {"t": [0, 0.01], "q": [1e7, 1e7]}}"#, "pressure.table.q");
    bad_gun(r#"[1, 2, 3]"#, "six coefficients");
    bad_gun(r#"{"csv": "no_such_file.csv", "t": "t", "p": "p"}"#, "no_such_file.csv");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("p.csv"), "t,p\n0,1e7\n0.005,nan\n0.01,2e7\n").unwrap();
    let out = backlash()
        .current_dir(dir.path())
        .args(["gun", "--set", r#"pressure={"csv": "p.csv", "t": "t", "p": "p"}"#])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(err.contains("line 3, column `p`") && err.contains("not a finite number"), "{err}");
    // A table's coefficient cannot be set.
    let out = backlash()
        .args(["gun", "--set", r#"pressure={"table": {"t": [0, 0.01], "p": [5e7, 5e7]}}"#, "--set", "pressure.2=1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("measured table"));
}

/// A fit folder with the trial and `fit.json` from `text`: `backlash fit`
/// must exit 2 naming `words`, and write nothing.
fn refused(text: &str, csv: Option<&str>, words: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 5000, 1.0, 3);
    if let Some(c) = csv {
        std::fs::write(dir.path().join("bad.csv"), c).unwrap();
    }
    std::fs::write(dir.path().join("f.json"), text).unwrap();
    let out_dir = dir.path().join("out");
    let out = backlash().arg("fit").arg(dir.path().join("f.json")).arg("-o").arg(&out_dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{text}\n{err}");
    for w in words {
        assert!(err.contains(w), "`{err}` lacks `{w}`");
    }
    assert!(!out_dir.exists(), "a refused fit wrote {}", out_dir.display());
}

/// A fit file with one parameter and one dataset, each given as JSON text.
fn one(param: &str, data: &str) -> String {
    format!(r#"{{"name": "t", "params": {{{param}}}, "data": [{data}]}}"#)
}

const ZETA: &str = r#""zeta": {"initial": 0.1, "bounds": [0.01, 0.5]}"#;
const ANGLE: &str = r#"{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 2e-5}"#;

#[test]
fn every_kind_of_bad_fit_file_is_refused_naming_the_key_the_file_and_the_row() {
    refused(
        &one(ZETA, r#"{"csv": "none.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 1}"#),
        None,
        &["data[0].csv", "none.csv", "cannot read"],
    );
    refused(
        &one(ZETA, r#"{"csv": "trial.csv", "t": "t", "column": "angle", "quantity": "gamma", "sigma": 1}"#),
        None,
        &["data[0].column", "no column `angle`", "`t`, `gamma`, `X`"],
    );
    refused(
        &one(ZETA, r#"{"csv": "bad.csv", "t": "t", "column": "g", "quantity": "gamma", "sigma": 1}"#),
        Some("t,g\n0,0\n0.1,1\n0.1,2\n"),
        &["data[0].t", "line 4", "repeats"],
    );
    refused(
        &one(ZETA, r#"{"csv": "bad.csv", "t": "t", "column": "g", "quantity": "gamma", "sigma": 1}"#),
        Some("t,g\n0,0\n0.2,1\n0.1,2\n"),
        &["line 4", "comes before"],
    );
    refused(
        &one(ZETA, r#"{"csv": "bad.csv", "t": "t", "column": "g", "quantity": "gamma", "sigma": 1}"#),
        Some("t,g\n0,0\n0.1,inf\n"),
        &["line 3, column `g`", "not a finite number"],
    );
    refused(
        &one(ZETA, r#"{"csv": "bad.csv", "t": "t", "column": "g", "quantity": "gamma", "sigma": 1}"#),
        Some("t,g\n0,0\n0.1,NaN\n"),
        &["line 3"],
    );
    refused(
        &one(ZETA, r#"{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 0}"#),
        None,
        &["data[0].sigma", "σ must be > 0"],
    );
    refused(
        &one(ZETA, r#"{"csv": "bad.csv", "t": "t", "column": "g", "quantity": "gamma", "sigma": "s"}"#),
        Some("t,g,s\n0,0,1\n0.1,1,-1\n"),
        &["line 3, column `s`", "must be > 0"],
    );
    refused(
        &one(ZETA, r#"{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "theta", "sigma": 1}"#),
        None,
        &["data[0].quantity", "`theta` is not a quantity", "gamma_dot"],
    );
    refused(
        &one(ZETA, r#"{"quantity": "muzzle_speed", "value": 700, "sigma": 1}"#),
        None,
        &["`muzzle_speed` is not a result column", "muzzle_velocity"],
    );
    refused(&one(r#""kk": {"initial": 1, "bounds": [0, 2]}"#, ANGLE), None, &["params.kk", "unknown gun field `kk`"]);
    refused(
        &one(r#""bore_moment": {"initial": 1, "bounds": [0, 2]}"#, ANGLE),
        None,
        &["params.bore_moment", "is an option"],
    );
    refused(
        &format!(
            r#"{{"name": "t", "params": {{{ZETA}, "c": {{"initial": 4e4, "bounds": [1e4, 1e5]}}}}, "data": [{ANGLE}]}}"#
        ),
        None,
        &["params.c", "`zeta` and `c` are both fitted"],
    );
    refused(
        &one(r#""zeta": {"initial": 0.9, "bounds": [0.01, 0.5]}"#, ANGLE),
        None,
        &["params.zeta.initial", "outside the bounds"],
    );
    refused(
        &one(r#""zeta": {"initial": 0.1, "bounds": [0.5, 0.01]}"#, ANGLE),
        None,
        &["params.zeta.bounds", "is not below the upper"],
    );
    refused(
        &one(r#""e": {"initial": 0.1, "bounds": [0, 0.5], "scale": "log"}"#, ANGLE),
        None,
        &["params.e.bounds", "a log scale needs bounds > 0"],
    );
    refused(&one(r#""zeta": {"initial": "x", "bounds": [0.01, 0.5]}"#, ANGLE), None, &["params.zeta"]);
    refused(
        &format!(
            r#"{{"name": "t", "params": {{{ZETA}, "k": {{"initial": 2e7, "bounds": [1e7, 3e7]}}}}, "data": [{{"quantity": "muzzle_velocity", "value": 700, "sigma": 1}}]}}"#
        ),
        None,
        &["1 residuals for 2 parameters"],
    );
    refused(
        &one(
            ZETA,
            r#"{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 1, "window": [0.6, 0.7]}"#,
        ),
        None,
        &["data[0].window", "holds none of the record's times"],
    );
    refused(
        &format!(r#"{{"name": "t", "params": {{{ZETA}}}, "data": [{ANGLE}], "simulation": {{"t_end": 0.2}}}}"#),
        None,
        &["data[0].t", "beyond the simulated interval", "t_end = 0.2"],
    );
    refused(
        &one(ZETA, r#"{"csv": "bad.csv", "t": "t", "column": "g", "quantity": "gamma", "sigma": 1}"#),
        Some("t,g\n-0.001,0\n0.1,1\n"),
        &["line 2", "before the shot"],
    );
    refused(&one(ZETA, r#"{"quantity": "gamma", "sigma": 1}"#), None, &["give `csv`"]);
    refused(r#"{"name": "t", "params": {}, "data": []}"#, None, &["params", "no parameter"]);
    refused(
        &one(r#""k": {"initial": 1e7, "bounds": [0, 4e7]}"#, ANGLE),
        None,
        &["params.k.bounds[0]", "the gun is invalid at k = 0"],
    );
    refused(
        r#"{"name": "t", "params": {"zeta": {"initial": 0.1, "bounds": [0.01, 0.5]}}, "data": [], "typo": 1}"#,
        None,
        &["unknown field `typo`"],
    );
    // The key's line and column are given.
    refused("{\"name\": \"t\",\n \"params\": {\"zeta\": {\"initial\": 0.9, \"bounds\": [0.01, 0.5]}},\n \"data\": [{\"quantity\": \"c\", \"value\": 1, \"sigma\": 1}]}", None, &["(line 2, column"]);
}

#[test]
fn a_parameter_at_its_bound_exits_3_with_the_tables_written_and_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 1000, 1.0, 5);
    let text = r#"{"name": "b", "set": {"bore_moment": "gas_momentum", "k": 2.3e7, "recoil.K_b": 2600},
        "params": {"zeta": {"initial": 0.3, "bounds": [0.2, 0.5]}},
        "data": [{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 2e-5}]}"#;
    std::fs::write(dir.path().join("b.json"), text).unwrap();
    let out = backlash().arg("fit").arg(dir.path().join("b.json")).arg("-o").arg(dir.path()).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(3), "{stdout}");
    assert!(stdout.contains("zeta ended at a bound"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("b/fit.json")).unwrap()).unwrap();
    assert_eq!(report["params"][0]["at_bound"], true);
    assert_eq!(report["params"][0]["se_valid"], false);
    for f in ["fitted_gun.json", "residuals.parquet", "fit.svg", "fit.png"] {
        assert!(dir.path().join("b").join(f).exists(), "{f}");
    }
}

#[test]
fn the_cli_writes_every_output_and_its_json_matches_the_file() {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 1000, 1.0, 9);
    let f = fit_file(dir.path(), (0.1, 1.8e7, 2000.0), 4, r#", "title": "CLI""#);
    let out = backlash()
        .arg("fit")
        .arg(&f)
        .arg("-o")
        .arg(dir.path().join("o"))
        .args(["--json", "--profile", "--jobs", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let folder = dir.path().join("o/t");
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("fit.json")).unwrap()).unwrap();
    assert_eq!(printed, file);
    for key in [
        "params",
        "correlation",
        "chi2",
        "dof",
        "reduced_chi2",
        "n_residuals",
        "condition_number",
        "warnings",
        "starts",
        "gun",
    ] {
        assert!(file.get(key).is_some(), "fit.json has no `{key}`");
    }
    for key in ["param", "estimate", "se", "ci_lo", "ci_hi", "at_bound", "se_valid"] {
        assert!(file["params"][0].get(key).is_some(), "params[0] has no `{key}`");
    }
    for key in ["start", "cost", "converged", "evaluations"] {
        assert!(file["starts"][0].get(key).is_some(), "starts[0] has no `{key}`");
    }
    assert_eq!(file["correlation"].as_array().unwrap().len(), 3);
    for f in ["fitted_gun.json", "residuals.parquet", "fit.svg", "fit.png", "profiles.svg"] {
        assert!(folder.join(f).exists(), "{f}");
    }
    // The fitted gun is a gun file: simulate takes it (at the fit's
    // tolerances) and finds the fit's model γ at every point of the record.
    let series = dir.path().join("fitted.csv");
    let sim = backlash()
        .args(["simulate", "--rtol", "1e-10", "--atol", "1e-14", "--dt", "0.001", "--series"])
        .arg(&series)
        .arg("--gun")
        .arg(folder.join("fitted_gun.json"))
        .output()
        .unwrap();
    assert_eq!(sim.status.code(), Some(0), "{}", String::from_utf8_lossy(&sim.stderr));
    let fitted: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("fitted_gun.json")).unwrap()).unwrap();
    for (j, key) in [(0, "zeta"), (1, "k")] {
        assert_eq!(fitted[key].as_f64(), file["params"][j]["estimate"].as_f64(), "fitted_gun.json {key}");
    }
    let text = std::fs::read_to_string(&series).unwrap();
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let (it, ig) = (head.iter().position(|h| *h == "t").unwrap(), head.iter().position(|h| *h == "gamma").unwrap());
    let simulated: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[it].parse().unwrap(), v[ig].parse().unwrap())
        })
        .collect();
    // The residual table: one row a point, its normalised column (model − data)/σ.
    let df = backlash::output::parquet::read(&folder.join("residuals.parquet")).unwrap();
    assert_eq!(df.height(), 501 + 301);
    for c in ["dataset", "t", "observed", "model", "residual", "normalised"] {
        assert!(df.column(c).is_ok(), "residuals.parquet has no `{c}`");
    }
    let (ds, tc, mc) = (
        df.column("dataset").unwrap().str().unwrap(),
        df.column("t").unwrap().f64().unwrap(),
        df.column("model").unwrap().f64().unwrap(),
    );
    let angle: Vec<(f64, f64)> = (0..df.height())
        .filter(|&i| ds.get(i) == Some("angle"))
        .map(|i| (tc.get(i).unwrap(), mc.get(i).unwrap()))
        .collect();
    assert_eq!(angle.len(), 501);
    let scale = angle.iter().fold(0.0f64, |a, p| a.max(p.1.abs()));
    for (i, (t, m)) in angle.iter().enumerate() {
        let (ts, g) = simulated[i];
        assert!((ts - t).abs() <= 1e-15, "row {i}: simulate's t {ts} against {t}");
        assert!((g - m).abs() <= 1e-9 * scale, "t = {t}: simulate's γ {g} against the fit's model {m}");
    }
    let meta = backlash::output::parquet::read_metadata(&folder.join("residuals.parquet")).unwrap();
    assert!(meta.iter().any(|(k, _)| k == "backlash.fit") && meta.iter().any(|(k, _)| k == "backlash.version"));
    // The same file at --jobs 2 gives the same numbers.
    let out2 = backlash()
        .arg("fit")
        .arg(&f)
        .arg("-o")
        .arg(dir.path().join("o2"))
        .args(["--json", "--profile", "--jobs", "2"])
        .output()
        .unwrap();
    let printed2: serde_json::Value = serde_json::from_slice(&out2.stdout).unwrap();
    assert_eq!(printed["params"], printed2["params"]);
    assert_eq!(printed["chi2"], printed2["chi2"]);
}

#[test]
fn a_study_over_measured_tables_read_from_csv_batches_its_cases_and_agrees_with_simulate() {
    let dir = tempfile::tempdir().unwrap();
    let paper = Gun::paper();
    let t: Vec<f64> = times(50, 181);
    let p: Vec<f64> = t.iter().map(|&t| paper.pressure_at(t)).collect();
    write_csv(&dir.path().join("p.csv"), &["t", "p"], &[&t, &p]);
    write_csv(&dir.path().join("r.csv"), &["t", "F"], &[&[0.0, 0.01, 0.3], &[3e4, 8e4, 4e4]]);
    std::fs::write(
        dir.path().join("g.json"),
        r#"{"pressure": {"csv": "p.csv", "t": "t", "p": "p"}, "recoil": {"model": "table", "csv": "r.csv", "t": "t", "F_R": "F"}}"#,
    )
    .unwrap();
    std::fs::write(
        dir.path().join("s.json"),
        r#"{"name": "s", "gun": "g.json", "grid": {"k": [1.6e7, 1.8e7, 2e7], "e": [-0.03, 0.03]}}"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = cli_util::run(&dir.path().join("s.json"), &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let df = backlash::output::parquet::read(&out.join("s/cases.parquet")).unwrap();
    let ge = backlash::output::parquet::f64_column(&df, "gamma_exit").unwrap();
    // The study's resolved gun holds the tables inline.
    let study: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("s/study.json")).unwrap()).unwrap();
    assert_eq!(study["gun"]["pressure"]["table"]["t"].as_array().unwrap().len(), 182);
    assert_eq!(study["gun"]["recoil"]["F_R"][1], 8e4);
    for (row, (k, e)) in [1.6e7, 1.8e7, 2e7].iter().flat_map(|k| [(*k, -0.03), (*k, 0.03)]).enumerate() {
        let (_, g) = backlash::gun::resolve(
            Some(&dir.path().join("g.json")),
            &[("k".into(), k.to_string()), ("e".into(), e.to_string())],
        )
        .unwrap();
        let alone = simulate(&g, &Simulation::default(), &mut []).unwrap().reductions.gamma_exit;
        let batched = ge[row].unwrap();
        assert!(
            (alone - batched).abs() <= 1e-7 * alone.abs(),
            "k = {k}, e = {e}: {alone} alone, {batched} in the study"
        );
    }
}

/// χ² of γ data `(t, y)` with σ against the gun `TRUTH` with `zeta` and
/// `k` put in, computed here from `simulate` (not the fit's residuals).
fn chi2_gamma(t: &[f64], y: &[f64], sigma: f64, zeta: f64, k: f64) -> f64 {
    let g =
        gun(&format!(r#"{{"k": {k:e}, "zeta": {zeta:e}, "bore_moment": "gas_momentum", "recoil": {{"K_b": 2600}}}}"#));
    let m = &exact(&g, t, &[Quantity::Gamma])[0];
    m.iter().zip(y).map(|(m, y)| ((m - y) / sigma).powi(2)).sum()
}

/// min over k of χ²(ζ, k) by golden-section search in ln k on a bracket
/// about the truth where χ²(k) has one minimum.
fn profiled_over_k(t: &[f64], y: &[f64], sigma: f64, zeta: f64) -> f64 {
    let f = |lk: f64| chi2_gamma(t, y, sigma, zeta, lk.exp());
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (2.1e7f64.ln(), 2.5e7f64.ln());
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    while b - a > 1e-11 {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - r * (b - a);
            fc = f(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + r * (b - a);
            fd = f(d);
        }
    }
    fc.min(fd)
}

/// Where the brute profile min_k χ²(ζ, k) − `chi2_min` crosses
/// `threshold` between `inside` (below) and `outside` (above), by bisection.
fn brute_end(t: &[f64], y: &[f64], sigma: f64, chi2_min: f64, threshold: f64, inside: f64, outside: f64) -> f64 {
    let rise = |z: f64| profiled_over_k(t, y, sigma, z) - chi2_min - threshold;
    assert!(rise(inside) < 0.0 && rise(outside) > 0.0, "the bracket [{inside}, {outside}] does not hold the end");
    let (mut a, mut b) = (inside, outside);
    for _ in 0..40 {
        let m = 0.5 * (a + b);
        if rise(m) < 0.0 {
            a = m
        } else {
            b = m
        }
    }
    0.5 * (a + b)
}

#[test]
fn a_well_posed_profile_equals_a_brute_chi2_scan_with_and_without_absolute_sigma() {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 2000, 1.0, 11);
    let csv = std::fs::read_to_string(dir.path().join("trial.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    let t: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    let y: Vec<f64> = rows.iter().map(|r| r[1]).collect();
    let sigma = 2e-5;
    for absolute in [true, false] {
        let text = format!(
            r#"{{"name": "w", "set": {{"bore_moment": "gas_momentum", "recoil.K_b": 2600}},
            "params": {{"zeta": {{"initial": 0.12, "bounds": [0.01, 0.5]}},
                        "k": {{"initial": 2.2e7, "bounds": [1e7, 4e7], "scale": "log"}}}},
            "data": [{{"csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": {sigma}}}],
            "absolute_sigma": {absolute}, "multistart": 1}}"#
        );
        std::fs::write(dir.path().join("w.json"), text).unwrap();
        let plan = FitPlan::from_file(&dir.path().join("w.json")).unwrap();
        let r = fit::run(&plan, &FitOptions { profile: true }).unwrap();
        assert!(r.ok(), "{}", r.text());
        let zeta = &r.params[0];
        let (lo, hi) = zeta.profile.unwrap();
        let (lo, hi) = (lo.expect("closed below"), hi.expect("closed above"));
        // The brute scan's own minimum and threshold.
        let chi2_min = r.chi2.min(profiled_over_k(&t, &y, sigma, zeta.estimate));
        let dof = (t.len() - 2) as f64;
        let threshold = if absolute { 3.841458820694124 } else { 3.841458820694124 * chi2_min / dof };
        assert!(
            (r.profiles[0].threshold - threshold).abs() <= 1e-9 * threshold,
            "{} against {threshold}",
            r.profiles[0].threshold
        );
        let b_lo = brute_end(&t, &y, sigma, chi2_min, threshold, zeta.estimate, zeta.estimate - 4.0 * zeta.se);
        let b_hi = brute_end(&t, &y, sigma, chi2_min, threshold, zeta.estimate, zeta.estimate + 4.0 * zeta.se);
        let half = 0.5 * (b_hi - b_lo);
        println!("absolute_sigma {absolute}: profile [{lo}, {hi}], brute [{b_lo}, {b_hi}]");
        assert!((lo - b_lo).abs() <= 2e-4 * half, "absolute_sigma {absolute}: lower end {lo} against {b_lo}");
        assert!((hi - b_hi).abs() <= 2e-4 * half, "absolute_sigma {absolute}: upper end {hi} against {b_hi}");
    }
}

#[test]
fn the_profile_of_a_preload_fitted_beside_the_friction_on_the_stroke_is_open_and_the_fit_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    trial(dir.path(), 500, 1.0, 7);
    let text = &STROKE_FIT.replace(r#""name": "t""#, r#""name": "u""#);
    std::fs::write(dir.path().join("u.json"), text).unwrap();
    let out = backlash()
        .arg("fit")
        .arg(dir.path().join("u.json"))
        .arg("-o")
        .arg(dir.path())
        .args(["--profile", "--jobs", "2"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(3), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("u/fit.json")).unwrap()).unwrap();
    for (i, name) in ["recoil.F_f0", "recoil.F_T"].iter().enumerate() {
        let p = &report["params"][i];
        assert_eq!(p["param"], *name);
        assert!(p["profile_lo"].is_null() && p["profile_hi"].is_null(), "{name}: {p}");
        assert_eq!(p["se_valid"], false, "{name}");
        assert_eq!(p["determined"], false, "{name}");
        assert!(stdout.contains(&format!("{name} is not determined by these data")), "{stdout}");
        // F_f0's box is wider than the sum leaves room for: its profile rises
        // where F_T reaches a bound. F_T's box lies inside: flat to its own.
        let prof = &report["profiles"][i];
        let why = if i == 0 { "other_at_bound" } else { "bound" };
        assert_eq!(prof["lo_open"], why, "{name}: {prof}");
        assert_eq!(prof["hi_open"], why, "{name}: {prof}");
    }
    assert!(stdout.contains("[open, open]"), "{stdout}");
    for f in ["fitted_gun.json", "residuals.parquet", "fit.svg", "profiles.svg"] {
        assert!(dir.path().join("u").join(f).exists(), "{f}");
    }
    // The brute check of flatness: F_f0 at 16 000 with the friction making
    // up the sum fits as well as the optimum, within the threshold.
    let csv = std::fs::read_to_string(dir.path().join("trial.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    let (t, x): (Vec<f64>, Vec<f64>) = rows.iter().filter(|r| r[0] <= 0.15).map(|r| (r[0], r[2])).unzip();
    let sum = report["params"][0]["estimate"].as_f64().unwrap() + report["params"][1]["estimate"].as_f64().unwrap();
    let chi2 = |f_f0: f64| {
        let g = gun(&format!(
            r#"{{"k": 2.3e7, "zeta": 0.14, "bore_moment": "gas_momentum", "recoil": {{"K_b": 2600, "F_f0": {f_f0}, "F_T": {}}}}}"#,
            sum - f_f0
        ));
        let m = &exact(&g, &t, &[Quantity::X])[0];
        m.iter().zip(&x).map(|(m, x)| ((m - x) / 1e-3).powi(2)).sum::<f64>()
    };
    let best = report["chi2"].as_f64().unwrap();
    for f_f0 in [14000.0, 16000.0, 20000.0, 22000.0] {
        assert!((chi2(f_f0) - best).abs() < 0.1 * report["profiles"][0]["threshold"].as_f64().unwrap(), "F_f0 {f_f0}");
    }
}

#[test]
fn the_committed_trial_s_estimates_covariance_and_correlation_are_scipy_curve_fit_s() {
    // tests/scipy/curve_fit_trial_3.py ran SciPy's curve_fit on the same
    // residuals (the model through the Python package) and committed what
    // it found; `backlash fit` must find the same to 1e-6.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scipy: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("tests/data/scipy/trial_3.json")).unwrap()).unwrap();
    let plan = FitPlan::from_file(&root.join("studies/fits/trial_3.json")).unwrap();
    let r = fit::run(&plan, &FitOptions::default()).unwrap();
    let names: Vec<&str> = r.params.iter().map(|p| p.param.as_str()).collect();
    let theirs: Vec<&str> = scipy["params"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(names, theirs);
    let num = |v: &serde_json::Value| v.as_f64().unwrap();
    let cov = &r.uncertainty.cov;
    let (mut worst_x, mut worst_cov, mut worst_corr) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..names.len() {
        let x = num(&scipy["estimate"][i]);
        let se = num(&scipy["covariance"][i][i]).sqrt();
        // Relative, or against the SE for an estimate near 0 (the offset).
        let dx = (r.params[i].estimate - x).abs() / x.abs().max(se);
        worst_x = worst_x.max(dx);
        assert!(dx <= 1e-6, "{}: {} against curve_fit's {x}", names[i], r.params[i].estimate);
        for j in 0..names.len() {
            let scale = (num(&scipy["covariance"][i][i]) * num(&scipy["covariance"][j][j])).sqrt();
            let dc = (cov[(i, j)] - num(&scipy["covariance"][i][j])).abs() / scale;
            let dr = (r.correlation[i][j] - num(&scipy["correlation"][i][j])).abs();
            worst_cov = worst_cov.max(dc);
            worst_corr = worst_corr.max(dr);
            assert!(
                dc <= 1e-6,
                "cov[{}, {}]: {} against {}",
                names[i],
                names[j],
                cov[(i, j)],
                scipy["covariance"][i][j]
            );
            assert!(
                dr <= 1e-6,
                "corr[{}, {}]: {} against {}",
                names[i],
                names[j],
                r.correlation[i][j],
                scipy["correlation"][i][j]
            );
        }
    }
    assert!((r.chi2 - num(&scipy["chi2"])).abs() <= 1e-9 * r.chi2);
    println!("against curve_fit: estimates {worst_x:.1e}, covariance {worst_cov:.1e} (of √(c_ii·c_jj)), correlation {worst_corr:.1e}");
}

#[test]
fn records_in_milliradians_against_a_sigma_in_radians_are_named_as_a_unit_slip() {
    let dir = tempfile::tempdir().unwrap();
    let t = times(1000, 500);
    let v = exact(&gun(TRUTH), &t, &[Quantity::Gamma]);
    let mrad: Vec<f64> = v[0].iter().map(|x| 1000.0 * x).collect();
    write_csv(&dir.path().join("trial.csv"), &["t", "gamma"], &[&t, &mrad]);
    let text = r#"{"name": "u", "set": {"bore_moment": "gas_momentum", "recoil.K_b": 2600, "zeta": 0.14},
        "params": {"k": {"initial": 2.2e7, "bounds": [1e7, 4e7], "scale": "log"}},
        "data": [{"name": "angle", "csv": "trial.csv", "t": "t", "column": "gamma", "quantity": "gamma", "sigma": 2e-5}],
        "multistart": 1}"#;
    std::fs::write(dir.path().join("u.json"), text).unwrap();
    let out = backlash().arg("fit").arg(dir.path().join("u.json")).arg("-o").arg(dir.path()).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let first = stdout.lines().find(|l| l.starts_with("warning")).unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        first.contains("the data of `angle` are about ")
            && first.contains("× the model")
            && first.contains("are they in mrad?"),
        "{stdout}"
    );
    // The same data in rad get no such warning.
    write_csv(&dir.path().join("trial.csv"), &["t", "gamma"], &[&t, &v[0]]);
    let out = backlash().arg("fit").arg(dir.path().join("u.json")).arg("-o").arg(dir.path()).output().unwrap();
    assert!(!String::from_utf8_lossy(&out.stdout).contains("are they in"));
}
