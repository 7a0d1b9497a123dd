//! Firing accuracy (`docs/model.md` section 10): the jump's sanity values,
//! `stats`' dispersion figures (σ, the probable error, the at-range figures)
//! against the formulas written out here on the table's own column, the
//! coverage of the σ interval on seeded normal samples, `optimize` with
//! `agg: "sd"` against `run` of its optimum's cases, and the jump as a
//! ranking metric (`rank --by jump`).

mod cli_util;

use backlash::analysis::stats::sd_interval;
use backlash::gun::Gun;
use backlash::output::parquet::{f64_column, read};
use backlash::reductions::simulate;
use backlash::solve::Simulation;
use cli_util::backlash;
use rand::{RngExt, SeedableRng};
use serde_json::Value;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn the_jump_of_the_paper_gun_is_the_specification_s() {
    let mut s_exit = f64::NAN;
    let mut probe = backlash::series::Sampler::new(9e-3, |p| s_exit = p.y[2]);
    let r = simulate(&Gun::paper(), &Simulation::default(), &mut [&mut probe]).unwrap().reductions;
    // The sample at t = 9 ms (t_g) is the bore's.
    assert!(rel(s_exit, 3.2601804) <= 1e-7, "s(t_g) {s_exit}");
    let scale = r.abs_max;
    assert!((r.jump - 1.2656775e-3).abs() <= 1e-7 * scale, "jump {}", r.jump);
    assert!((r.jump_rate - 0.66695498e-3).abs() <= 1e-7 * scale, "jump_rate {}", r.jump_rate);
    // Its definition, from the columns: γ + γ̇·x_p/v.
    assert!((r.jump - (r.gamma_exit + r.gamma_dot_exit * s_exit / r.muzzle_velocity)).abs() <= 1e-12 * scale);
}

/// A small sampled study: 400 guns of the paper's with k, ζ and m spread.
const SAMPLED: &str = r#"{"name": "spread", "grid": {"bore_moment": ["paper", "gas_momentum"]},
  "sample": {"design": "lhs", "n": 200, "seed": 11, "params": {
    "k": {"normal": [1.8e7, 5e5]}, "zeta": {"normal": [0.1, 0.005]}, "m": {"normal": [15.6, 0.05]}}}}"#;

#[test]
fn stats_gives_sd_pe_and_the_at_range_figures_of_the_column() {
    let dir = tempfile::tempdir().unwrap();
    let study = cli_util::write_study(dir.path(), "spread", SAMPLED);
    let out = dir.path().join("out");
    let o = cli_util::run(&study, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let folder = out.join("spread");
    let o = backlash()
        .arg("stats")
        .arg(&folder)
        .args(["--metric", "jump,gamma_exit,muzzle_velocity", "--range", "10000", "--confidence", "0.9", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Value = serde_json::from_slice(&o.stdout).unwrap();
    let df = read(&folder.join("cases.parquet")).unwrap();
    let bore = backlash::output::parquet::axis_column(&df, "bore_moment").unwrap();
    let mut checked = 0;
    for row in rows.as_array().unwrap() {
        let metric = row["metric"].as_str().unwrap();
        let formulation = row["bore_moment"].as_str().unwrap();
        let col = f64_column(&df, metric).unwrap();
        let xs: Vec<f64> = (0..df.height())
            .filter(|&r| bore[r].to_string().trim_matches('"') == formulation)
            .map(|r| col[r].unwrap())
            .collect();
        // Written out: the mean, σ with n − 1, PE = Φ⁻¹(0.75)·σ, and times R.
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let pe = 0.6744897501960817 * sd;
        assert_eq!(row["n"], 200);
        let close = |key: &str, want: f64| {
            let got = row[key].as_f64().unwrap_or_else(|| panic!("{metric} {key}: {}", row[key]));
            assert!((got - want).abs() <= 1e-12 * want.abs(), "{formulation} {metric} {key}: {got} against {want}");
        };
        close("mean", mean);
        close("sd", sd);
        close("pe", pe);
        if metric == "muzzle_velocity" {
            // Not an angle: no figure at a range.
            assert!(row["sd_at_range"].is_null() && row["pe_at_range"].is_null(), "{row}");
        } else {
            close("sd_at_range", sd * 1e4);
            close("pe_at_range", pe * 1e4);
        }
        // The interval at the confidence asked, PE's its σ's times Φ⁻¹(0.75).
        let (lo, hi) = sd_interval(sd, xs.len(), 0.9);
        close("sd_lo", lo);
        close("sd_hi", hi);
        close("pe_lo", 0.6744897501960817 * lo);
        close("pe_hi", 0.6744897501960817 * hi);
        assert!(lo < sd && sd < hi);
        checked += 1;
    }
    assert_eq!(checked, 6);
    // The table and stats.parquet have the columns too.
    let t = read(&folder.join("stats.parquet")).unwrap();
    for c in ["sd", "sd_lo", "sd_hi", "pe", "pe_lo", "pe_hi", "sd_at_range", "pe_at_range"] {
        assert!(t.column(c).is_ok(), "stats.parquet has no `{c}`");
    }
    // A bad range or confidence is bad input.
    for (flag, value) in [("--range", "0"), ("--range", "-5"), ("--confidence", "1.5")] {
        let o = backlash().arg("stats").arg(&folder).arg(format!("{flag}={value}")).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{flag} {value}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(flag), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

#[test]
fn the_sd_interval_covers_sigma_in_95_percent_of_seeded_normal_samples() {
    // 4000 samples of 12 draws of N(3, 2²) (Box-Muller on a seeded ChaCha).
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(2026);
    let mut normal = move || {
        let (u, v): (f64, f64) = (rng.random(), rng.random());
        (-2.0 * (1.0 - u).ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    };
    for (n, confidence) in [(12usize, 0.95), (40, 0.95), (5, 0.9)] {
        let trials = 4000;
        let mut covered = 0;
        for _ in 0..trials {
            let xs: Vec<f64> = (0..n).map(|_| 3.0 + 2.0 * normal()).collect();
            let m = xs.iter().sum::<f64>() / n as f64;
            let sd = (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
            let (lo, hi) = sd_interval(sd, n, confidence);
            covered += usize::from(lo <= 2.0 && 2.0 <= hi);
        }
        let share = covered as f64 / trials as f64;
        eprintln!("n = {n}, confidence {confidence}: coverage {share:.4}");
        assert!((share - confidence).abs() <= 0.02, "n = {n}: coverage {share} against {confidence}");
    }
}

#[test]
fn optimize_with_agg_sd_reports_the_sd_of_its_optimum_s_cases() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"{
      "name": "spread",
      "set": { "bore_moment": "gas_momentum" },
      "variables": { "e": { "bounds": [-0.05, 0.05] }, "d": { "bounds": [-0.1, 0.1] } },
      "uncertain": { "sample": { "design": "lhs", "n": 16, "seed": 4,
        "params": { "m": { "normal": [15.6, 0.05] }, "k": { "normal": [1.8e7, 5e5] } } } },
      "objective": { "metric": "jump", "agg": "sd" },
      "constraints": [ { "metric": "gamma_exit", "agg": "sd", "le": 1e-5 } ],
      "method": { "starts": 2, "seed": 1, "max_evaluations": 300 }
    }"#;
    let file = dir.path().join("spread.json");
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("out");
    let o = backlash().arg("optimize").arg(&file).arg("-o").arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let opt: Value = serde_json::from_str(&std::fs::read_to_string(out.join("spread/optimum.json")).unwrap()).unwrap();
    let objective = opt["objective"].as_f64().unwrap();
    let o = cli_util::run(&out.join("spread/optimum_study.json"), &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let df = read(&out.join("spread_optimum/cases.parquet")).unwrap();
    assert_eq!(df.height(), 16);
    let sd = |name: &str| {
        let xs: Vec<f64> = f64_column(&df, name).unwrap().into_iter().map(|v| v.unwrap()).collect();
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    let again = sd("jump");
    assert!((again - objective).abs() <= 1e-12 * objective, "run gives σ {again} against {objective}");
    // The constraint, recomputed the same way from the run.
    let c = &opt["constraints"][0];
    let value = c["value"].as_f64().unwrap();
    assert!((sd("gamma_exit") - value).abs() <= 1e-12 * value, "{c}");
    // A smaller spread than at the box's centre (where the search started).
    let centre = opt["starts"][0]["objective"].as_f64().unwrap_or(f64::INFINITY);
    assert!(objective <= centre, "{objective} against {centre}");
}

#[test]
fn the_jump_ranks_layouts_by_its_magnitude() {
    let dir = tempfile::tempdir().unwrap();
    let study = cli_util::write_study(
        dir.path(),
        "lay",
        r#"{"name": "lay", "grid": {"e": [-0.03, 0.0, 0.03], "d": [-0.03, 0.03], "k": [1.6e7, 2e7]}}"#,
    );
    let out = dir.path().join("out");
    assert!(cli_util::run(&study, &out, &[]).status.success());
    let o = backlash().arg("rank").arg(out.join("lay")).args(["--by", "jump", "--top", "1"]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The best layout has the smallest worst |jump| of the six.
    let df = read(&out.join("lay/cases.parquet")).unwrap();
    let (e, d, j) = (f64_column(&df, "e").unwrap(), f64_column(&df, "d").unwrap(), f64_column(&df, "jump").unwrap());
    let mut worst: Vec<((f64, f64), f64)> = Vec::new();
    for r in 0..df.height() {
        let key = (e[r].unwrap(), d[r].unwrap());
        match worst.iter_mut().find(|(k, _)| *k == key) {
            Some((_, w)) => *w = w.max(j[r].unwrap().abs()),
            None => worst.push((key, j[r].unwrap().abs())),
        }
    }
    let best = worst.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert!(text.contains(&format!("{:.4}", best.1 * 1e3)), "{text}\nbest {best:?}");
}
