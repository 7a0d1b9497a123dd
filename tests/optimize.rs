//! `backlash optimize` against brute force and known answers: a
//! two-variable worst case over a k × ζ grid against a 201 × 201 grid of the
//! same objective solved by `run`; the optimum's cases re-run by `run`; a
//! constraint that cuts the unconstrained optimum off, active at the result;
//! an infeasible problem; the same bits whatever `--jobs`; relative
//! tolerances; every kind of bad file refused.

mod cli_util;

use std::path::{Path, PathBuf};

use backlash::optimize::plan::OptimizePlan;
use backlash::optimize::Designs;
use backlash::output::parquet::{f64_column, read};
use cli_util::backlash;
use serde_json::Value;

/// e and d in a box, the worst |gamma_exit| over k × ζ (3 × 3), the paper's
/// formulation: a valley where the muzzle angle crosses zero.
const TWO: &str = r#"{
  "name": "two",
  "set": { "bore_moment": "paper" },
  "variables": { "e": { "bounds": [0.01, 0.08] }, "d": { "bounds": [0.02, 0.5] } },
  "uncertain": { "grid": { "k": [1.6e7, 1.8e7, 2.0e7], "zeta": [0.05, 0.1, 0.2] } },
  "objective": { "metric": "gamma_exit", "agg": "worst" },
  "method": { "starts": 8, "seed": 1, "max_evaluations": 3000, "landscape": 11 }
}"#;

fn optimize(dir: &Path, name: &str, text: &str, extra: &[&str]) -> (std::process::Output, PathBuf) {
    let file = dir.join(format!("{name}.json"));
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let o = backlash().arg("optimize").arg(&file).arg("-o").arg(&out).args(extra).output().unwrap();
    (o, out)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The worst |metric| over each (e, d) of a run's cases table: (e, d, worst).
fn worst_by_layout(cases: &Path, metric: &str) -> Vec<(f64, f64, f64)> {
    let df = read(cases).unwrap();
    let (e, d, m) = (f64_column(&df, "e").unwrap(), f64_column(&df, "d").unwrap(), f64_column(&df, metric).unwrap());
    let mut out: Vec<(f64, f64, f64)> = Vec::new();
    for i in 0..df.height() {
        let (e, d, v) = (e[i].unwrap(), d[i].unwrap(), m[i].unwrap().abs());
        match out.iter_mut().find(|r| r.0 == e && r.1 == d) {
            Some(r) => r.2 = r.2.max(v),
            None => out.push((e, d, v)),
        }
    }
    out
}

#[test]
fn the_optimum_beats_a_201_by_201_grid_lies_within_two_steps_of_its_best_and_run_gives_its_objective() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = optimize(dir.path(), "two", TWO, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    // The optimum printed with its units, to six significant digits.
    let stdout = String::from_utf8_lossy(&o.stdout);
    let line = stdout.lines().find(|l| l.starts_with("feasible optimum")).unwrap();
    for part in line.split(": ").nth(1).unwrap().split(", ") {
        let (name, value) = part.split_once(" = ").unwrap();
        let (number, unit) = value.split_once(' ').unwrap_or((value, ""));
        assert_eq!(unit, "m", "{name} in {line}");
        let digits = number.trim_start_matches('-').replace('.', "").trim_start_matches('0').len();
        assert!(digits <= 6, "{name} = {number}: {digits} digits in {line}");
    }
    let opt = json(&out.join("two/optimum.json"));
    let (e, d, objective) = (
        opt["variables"]["e"].as_f64().unwrap(),
        opt["variables"]["d"].as_f64().unwrap(),
        opt["objective"].as_f64().unwrap(),
    );

    // Brute force: the same objective on a 201 × 201 grid, by `run`.
    let brute = r#"{ "name": "brute", "set": { "bore_moment": "paper" },
      "grid": { "e": {"linspace": [0.01, 0.08, 201]}, "d": {"linspace": [0.02, 0.5, 201]},
                "k": [1.6e7, 1.8e7, 2.0e7], "zeta": [0.05, 0.1, 0.2] } }"#;
    let study = cli_util::write_study(dir.path(), "brute", brute);
    assert!(cli_util::run(&study, &out, &[]).status.success());
    let grid = worst_by_layout(&out.join("brute/cases.parquet"), "gamma_exit");
    assert_eq!(grid.len(), 201 * 201);
    let best = grid.iter().copied().min_by(|a, b| a.2.total_cmp(&b.2)).unwrap();
    assert!(
        objective <= best.2 * (1.0 + 1e-9),
        "the optimum {objective} is worse than the grid's best {} at {best:?}",
        best.2
    );
    let (de, dd) = ((0.08 - 0.01) / 200.0, (0.5 - 0.02) / 200.0);
    assert!(
        (e - best.0).abs() <= 2.0 * de && (d - best.1).abs() <= 2.0 * dd,
        "optimum ({e}, {d}) against the grid's ({}, {})",
        best.0,
        best.1
    );

    // The optimum's cases as a study: `run` gives the reported objective.
    let o = cli_util::run(&out.join("two/optimum_study.json"), &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let df = read(&out.join("two_optimum/cases.parquet")).unwrap();
    assert_eq!(df.height(), 9);
    let again = f64_column(&df, "gamma_exit").unwrap().into_iter().map(|v| v.unwrap().abs()).fold(0.0, f64::max);
    assert!((again - objective).abs() <= 1e-12 * objective, "run gives {again} against {objective}");

    // Every output is there; the history has a row per evaluation.
    for f in ["optimal_gun.json", "history.parquet", "landscape.parquet", "optimize.svg", "optimize.png"] {
        assert!(out.join("two").join(f).exists(), "{f}");
    }
    let h = read(&out.join("two/history.parquet")).unwrap();
    assert_eq!(h.height() as u64, opt["evaluations"].as_u64().unwrap());
    for c in ["evaluation", "start", "e", "d", "objective", "feasible"] {
        assert!(h.column(c).is_ok(), "history.parquet has no `{c}`");
    }
    for key in ["variables", "objective", "constraints", "feasible", "evaluations", "starts", "gun"] {
        assert!(opt.get(key).is_some(), "optimum.json has no `{key}`");
    }
    for key in ["start", "objective", "feasible", "evaluations"] {
        assert!(opt["starts"][0].get(key).is_some(), "starts[0] has no `{key}`");
    }
    assert_eq!(opt["gun"]["e"].as_f64().unwrap(), e);
}

fn with_constraints(constraints: &str) -> String {
    TWO.replace(r#""method""#, &format!(r#""constraints": {constraints}, "method""#))
}

#[test]
fn a_constraint_that_cuts_the_optimum_off_holds_to_1e_6_of_its_limit_and_is_active() {
    let dir = tempfile::tempdir().unwrap();
    // Unconstrained, the worst abs_max at the optimum is about 1.4 mrad.
    let (o, out) =
        optimize(dir.path(), "two", &with_constraints(r#"[{"metric": "abs_max", "agg": "worst", "le": 1.3e-3}]"#), &[]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let opt = json(&out.join("two/optimum.json"));
    let c = &opt["constraints"][0];
    let value = c["value"].as_f64().unwrap();
    assert!(value <= 1.3e-3 * (1.0 + 1e-6), "worst abs_max {value}");
    assert!((value - 1.3e-3).abs() <= 1e-4 * 1.3e-3, "the constraint binds: {value}");
    assert_eq!(c["active"], true);
    assert_eq!(c["satisfied"], true);
    assert_eq!(opt["feasible"], true);
    // The constraint recomputed from the optimum's cases run by `run`, not
    // the value the optimiser reports.
    let o = cli_util::run(&out.join("two/optimum_study.json"), &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let df = read(&out.join("two_optimum/cases.parquet")).unwrap();
    assert_eq!(df.height(), 9);
    let worst = f64_column(&df, "abs_max").unwrap().into_iter().map(|v| v.unwrap().abs()).fold(0.0, f64::max);
    assert!(worst <= 1.3e-3 * (1.0 + 1e-6), "run of the optimum: worst abs_max {worst}");
    assert!((worst - 1.3e-3).abs() <= 1e-4 * 1.3e-3, "run of the optimum: the constraint binds, {worst}");
    assert!((worst - value).abs() <= 1e-12 * value, "run gives {worst} against the reported {value}");
    // It cut the unconstrained optimum off: the objective is worse.
    let (_, free) = optimize(dir.path(), "free", &TWO.replace("\"two\"", "\"free\""), &[]);
    let free = json(&free.join("free/optimum.json"));
    assert!(opt["objective"].as_f64().unwrap() > free["objective"].as_f64().unwrap());
}

#[test]
fn an_infeasible_problem_exits_3_with_its_least_violating_design() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) =
        optimize(dir.path(), "two", &with_constraints(r#"[{"metric": "abs_max", "agg": "worst", "le": 1e-5}]"#), &[]);
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stdout).contains("NO FEASIBLE DESIGN"));
    let opt = json(&out.join("two/optimum.json"));
    assert_eq!(opt["feasible"], false);
    assert_eq!(opt["constraints"][0]["satisfied"], false);
    // The least violating design: the smallest worst abs_max the box has,
    // against brute force, a 201 × 201 grid of the box solved by `run`.
    let value = opt["constraints"][0]["value"].as_f64().unwrap();
    let (e, d) = (opt["variables"]["e"].as_f64().unwrap(), opt["variables"]["d"].as_f64().unwrap());
    let brute = r#"{ "name": "brute", "set": { "bore_moment": "paper" },
      "grid": { "e": {"linspace": [0.01, 0.08, 201]}, "d": {"linspace": [0.02, 0.5, 201]},
                "k": [1.6e7, 1.8e7, 2.0e7], "zeta": [0.05, 0.1, 0.2] } }"#;
    let study = cli_util::write_study(dir.path(), "brute", brute);
    assert!(cli_util::run(&study, &out, &[]).status.success());
    let grid = worst_by_layout(&out.join("brute/cases.parquet"), "abs_max");
    let best = grid.iter().copied().min_by(|a, b| a.2.total_cmp(&b.2)).unwrap();
    println!("least violation {value} at ({e}, {d}); the grid's {} at ({}, {})", best.2, best.0, best.1);
    assert!(
        value <= best.2 * (1.0 + 1e-9),
        "the reported design violates more ({value}) than the grid's best {best:?}"
    );
    let (de, dd) = ((0.08 - 0.01) / 200.0, (0.5 - 0.02) / 200.0);
    assert!((e - best.0).abs() <= 2.0 * de && (d - best.1).abs() <= 2.0 * dd, "({e}, {d}) against the grid's {best:?}");
}

#[test]
fn the_same_file_gives_the_same_optimum_bits_whatever_the_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let text = with_constraints(r#"[{"metric": "abs_max", "agg": "quantile", "q": 0.9, "le": 1.3e-3}]"#);
    let (a, _) = optimize(dir.path(), "two", &text, &["--json", "--jobs", "1"]);
    let (b, _) = optimize(dir.path(), "two", &text, &["--json", "--jobs", "2"]);
    let (c, _) = optimize(dir.path(), "two", &text, &["--json", "--jobs", "3"]);
    let (a, b, c): (Value, Value, Value) = (
        serde_json::from_slice(&a.stdout).unwrap(),
        serde_json::from_slice(&b.stdout).unwrap(),
        serde_json::from_slice(&c.stdout).unwrap(),
    );
    for key in ["variables", "objective", "constraints", "evaluations", "starts"] {
        assert_eq!(a[key], b[key], "{key}");
        assert_eq!(a[key], c[key], "{key}");
    }
}

#[test]
fn a_relative_tolerance_scales_with_the_variable_and_keeps_its_draws() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"{
      "name": "rel",
      "variables": { "k": { "bounds": [1.2e7, 3e7], "scale": "log" }, "d": { "bounds": [0.02, 0.5] } },
      "uncertain": { "grid": { "zeta": [0.05, 0.2] },
        "sample": { "design": "lhs", "n": 16, "seed": 3,
          "params": { "k": { "relative": { "uniform": [-0.05, 0.05] } }, "recoil.K_b": { "normal": [2000, 100], "within": [1700, 2300] } } } },
      "objective": { "metric": "abs_max", "agg": "mean_plus_sd", "k_sd": 2 },
      "constraints": [ { "metric": "abs_max", "agg": "exceedance", "gt": 2e-3, "le": 0.1 } ]
    }"#;
    std::fs::write(dir.path().join("rel.json"), text).unwrap();
    let plan = OptimizePlan::from_file(&dir.path().join("rel.json")).unwrap();
    assert_eq!(plan.cases.n_cases, 32);
    let designs = Designs::new(&plan);
    let ks = |x: &[f64]| -> Vec<f64> {
        let p = designs.cases_at(x).unwrap();
        (0..p.n_cases).map(|id| p.gun(id).unwrap().k).collect()
    };
    let (a, b) = (ks(&[1.5e7, 0.1]), ks(&[2.5e7, 0.1]));
    for (ka, kb) in a.iter().zip(&b) {
        let (ua, ub) = (ka / 1.5e7 - 1.0, kb / 2.5e7 - 1.0);
        assert!((ua - ub).abs() < 1e-15, "the same draw u around each design: {ua} and {ub}");
        assert!(ua.abs() <= 0.05);
    }
    // The K_b draws do not move with the design (common random numbers).
    let kb = |x: &[f64]| -> Vec<f64> {
        let p = designs.cases_at(x).unwrap();
        (0..p.n_cases)
            .map(|id| match p.gun(id).unwrap().recoil {
                backlash::gun::Recoil::Hydraulic { K_b, .. } => K_b,
                _ => f64::NAN,
            })
            .collect()
    };
    assert_eq!(kb(&[1.5e7, 0.1]), kb(&[2.5e7, 0.3]));
    // And the whole file runs.
    let o = backlash()
        .arg("optimize")
        .arg(dir.path().join("rel.json"))
        .arg("-o")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    // A feasible optimum (k ends at its upper bound, which warns, not fails).
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.path().join("o/rel/optimum.json").exists());
}

/// An optimisation file refused with exit 2, naming `words`, writing nothing.
fn refused(text: &str, words: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = optimize(dir.path(), "bad", text, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{text}\n{err}");
    for w in words {
        assert!(err.contains(w), "`{err}` lacks `{w}`");
    }
    assert!(!out.exists());
}

fn file(variables: &str, uncertain: &str, objective: &str, constraints: &str) -> String {
    format!(
        r#"{{"name": "bad", "variables": {{{variables}}}, "uncertain": {{{uncertain}}}, "objective": {objective}, "constraints": [{constraints}]}}"#
    )
}

const D: &str = r#""d": {"bounds": [0.02, 0.5]}"#;
const WORST: &str = r#"{"metric": "gamma_exit", "agg": "worst"}"#;

#[test]
fn every_kind_of_bad_optimisation_file_is_refused_naming_the_key() {
    refused(&file(r#""dd": {"bounds": [0, 1]}"#, "", WORST, ""), &["variables.dd", "unknown gun field `dd`"]);
    refused(&file(r#""bore_moment": {"bounds": [0, 1]}"#, "", WORST, ""), &["variables.bore_moment", "is an option"]);
    refused(&file(r#""d": {"bounds": [0.5, 0.02]}"#, "", WORST, ""), &["variables.d.bounds", "lower < upper"]);
    refused(&file(r#""e": {"bounds": [0, 0.1], "scale": "log"}"#, "", WORST, ""), &["variables.e.bounds", "log scale"]);
    refused(
        &file(r#""d": {"bounds": [0.02, 0.5], "initial": 0.7}"#, "", WORST, ""),
        &["variables.d.initial", "outside the bounds"],
    );
    refused(
        &file(r#""k": {"bounds": [0, 3e7]}"#, "", WORST, ""),
        &["variables.k.bounds[0]", "the gun is invalid at k = 0"],
    );
    refused(
        &file(D, r#""grid": {"d": [0.1, 0.2]}"#, WORST, ""),
        &["uncertain.grid.d", "is a design variable and uncertain", "relative"],
    );
    refused(&file(D, r#""signs": ["d"]"#, WORST, ""), &["uncertain.signs[0]", "is a design variable"]);
    refused(
        &file(
            D,
            r#""sample": {"design": "lhs", "n": 4, "params": {"e": {"relative": {"uniform": [-0.1, 0.1]}}}}"#,
            WORST,
            "",
        ),
        &["uncertain.sample.params.e.relative", "not a design variable"],
    );
    refused(
        &file(
            D,
            r#""sample": {"design": "lhs", "n": 4, "params": {"recoil.K_b": {"uniform": [3000, 1000]}}}"#,
            WORST,
            "",
        ),
        &["uncertain.sample.params.recoil.K_b", "(line 1, column"],
    );
    refused(&file(D, r#""grid": {"kk": [1, 2]}"#, WORST, ""), &["uncertain.grid.kk", "unknown gun field"]);
    refused(&file(D, "", r#"{"metric": "gamma_exitt", "agg": "worst"}"#, ""), &["objective.metric", "not a metric"]);
    refused(
        &file(D, "", r#"{"metric": "abs_max", "agg": "exceedance", "gt": 1e-3}"#, ""),
        &["objective.agg", "for constraints"],
    );
    refused(&file(D, "", r#"{"metric": "abs_max", "agg": "quantile"}"#, ""), &["objective.q", "needs its level"]);
    refused(&file(D, "", r#"{"metric": "abs_max", "agg": "quantile", "q": 1.5}"#, ""), &["objective.q", "(0, 1)"]);
    refused(&file(D, "", r#"{"metric": "abs_max", "agg": "worst", "le": 1}"#, ""), &["objective.le", "has no limit"]);
    refused(&file(D, "", r#"{"metric": "abs_max", "agg": "mean_plus_sd"}"#, ""), &["objective.k_sd"]);
    refused(
        &file(D, "", r#"{"metric": "abs_max", "agg": "worst_case"}"#, ""),
        &["objective.agg", "unknown `worst_case`"],
    );
    refused(&file(D, "", WORST, r#"{"metric": "abs_max", "agg": "worst"}"#), &["constraints[0]", "needs a limit"]);
    refused(
        &file(D, "", WORST, r#"{"metric": "abs_max", "agg": "exceedance", "le": 0.01}"#),
        &["constraints[0].agg", "exactly one of `gt`"],
    );
    refused(
        &file(D, "", WORST, r#"{"metric": "abs_max", "agg": "worst", "gt": 1, "le": 2}"#),
        &["constraints[0].gt", "does not belong"],
    );
    refused(
        r#"{"name": "bad", "variables": {}, "objective": {"metric": "abs_max", "agg": "worst"}}"#,
        &["variables", "no design variable"],
    );
    refused(
        r#"{"name": "bad", "set": {"d": 0.1}, "variables": {"d": {"bounds": [0.02, 0.5]}}, "objective": {"metric": "abs_max", "agg": "worst"}}"#,
        &["variables.d", "both in `set` and a variable"],
    );
    refused(&TWO.replace(r#""starts": 8"#, r#""starts": 0"#), &["method.starts"]);
    refused(&TWO.replace(r#""max_evaluations": 3000"#, r#""max_evaluations": 4"#), &["method.max_evaluations"]);
}

#[test]
fn the_committed_schema_is_current() {
    let o = backlash().args(["schema", "--optimize"]).output().unwrap();
    let committed =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("studies/optimize.schema.json"))
            .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        committed,
        "run `backlash schema --optimize > studies/optimize.schema.json`"
    );
    let o = backlash().args(["schema", "--optimize", "--fit"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_variable_at_its_bound_is_flagged_with_a_warning() {
    // γ at the muzzle grows with e under the gas momentum: the optimum
    // takes e's lower bound; k, which hardly moves γ at the muzzle, is
    // checked the other way against the rule itself.
    let text = r#"{
      "name": "edge",
      "set": { "bore_moment": "gas_momentum" },
      "variables": { "e": { "bounds": [0.02, 0.08] }, "k": { "bounds": [1.2e7, 3.0e7], "scale": "log" } },
      "uncertain": { "grid": { "zeta": [0.05, 0.2] } },
      "objective": { "metric": "gamma_exit", "agg": "worst" },
      "method": { "starts": 2, "seed": 1, "max_evaluations": 400, "landscape": 0 }
    }"#;
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = optimize(dir.path(), "edge", text, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let opt = json(&out.join("edge/optimum.json"));
    let e = opt["variables"]["e"].as_f64().unwrap();
    assert!((e - 0.02).abs() <= 1e-4 * 0.06, "e = {e}");
    assert_eq!(opt["at_bound"]["e"], true, "{}", opt["at_bound"]);
    assert!(stdout.contains("warning: e ended at a bound (0.02 in [0.02, 0.08])"), "{stdout}");
    // k: flagged exactly when within 1e-4 of its log range of a bound.
    let k = opt["variables"]["k"].as_f64().unwrap();
    let w = (k.ln() - 1.2e7f64.ln()) / (3.0e7f64.ln() - 1.2e7f64.ln());
    let near = !(1e-4..=1.0 - 1e-4).contains(&w);
    assert_eq!(opt["at_bound"]["k"], near, "k = {k} at {w} of its range");
    assert_eq!(stdout.contains("warning: k ended at a bound"), near, "{stdout}");
}
