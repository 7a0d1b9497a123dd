//! Ranking on a hand-made table whose answer is known, and `backlash rank`
//! end to end.

mod common;

use std::path::Path;

use assert_cmd::Command;
use backlash::gun::field::FieldValue;
use backlash::output::parquet::{cases_frame, read, CaseRow};
use backlash::rank::{rank, Agg, CasesTable, Objective, Spec};
use backlash::reductions::Reductions;
use backlash::study::Plan;
use common::{col_f64, col_str};

/// Layouts (e, d) ∈ {1, 2}² against k ∈ {1, 2, 3}; case ids 0-2 are
/// (1, 1), 3-5 (1, 2), 6-8 (2, 1), 9-11 (2, 2). Case 10 fails.
fn table() -> CasesTable {
    let plan = Plan::from_text(
        r#"{"name": "r", "grid": {"e": [1, 2], "d": [1, 2], "k": [1e7, 2e7, 3e7]}}"#,
        "r.json",
        Path::new("."),
    )
    .unwrap();
    let abs_max = [1.0, 5.0, 2.0, 3.0, 3.0, 3.0, 1.0, 3.0, 2.0, 0.5, f64::NAN, 0.5];
    let gamma_exit = [-0.1, -0.2, 0.1, 0.5, -0.6, 0.1, 0.3, 0.3, -0.3, 0.1, f64::NAN, 0.1];
    let rows: Vec<CaseRow> = (0..12)
        .map(|id| {
            let outcome = if id == 10 {
                Err("failed on purpose".to_string())
            } else {
                Ok(Reductions {
                    abs_max: abs_max[id],
                    gamma_exit: gamma_exit[id],
                    frequency_hz: 10.0 + id as f64,
                    ..Reductions::nan()
                })
            };
            CaseRow { id: id as u64, values: plan.case(id as u64).values, outcome }
        })
        .collect();
    let df = cases_frame(&plan.columns, &rows).unwrap();
    let metrics = ["abs_max", "gamma_exit", "frequency_hz"].map(String::from);
    CasesTable::from_frame(&df, &["e".into(), "d".into()], &metrics).unwrap()
}

fn spec(by: &[&str], agg: Agg) -> Spec {
    Spec {
        group: vec!["e".into(), "d".into()],
        per: vec![],
        by: by.iter().map(|m| Objective::parse(m).unwrap()).collect(),
        agg,
    }
}

fn order(t: &CasesTable, s: &Spec) -> Vec<(f64, f64, Option<f64>, bool, usize)> {
    rank(t, s)
        .iter()
        .map(|r| {
            let n = |i: usize| match r.layout[i].1 {
                FieldValue::Num(x) => x,
                _ => f64::NAN,
            };
            (n(0), n(1), r.objectives[0], r.pareto, r.n_failed)
        })
        .collect()
}

#[test]
fn worst_case_ranking_breaks_ties_by_case_order_and_puts_failures_last() {
    let t = table();
    let got = order(&t, &spec(&["abs_max"], Agg::Worst));
    assert_eq!(
        got,
        [
            (1.0, 2.0, Some(3.0), true, 0),
            (2.0, 1.0, Some(3.0), true, 0),
            (1.0, 1.0, Some(5.0), false, 0),
            (2.0, 2.0, None, false, 1)
        ]
    );
    let ranked = rank(&t, &spec(&["abs_max"], Agg::Worst));
    assert_eq!(ranked.iter().map(|r| r.rank).collect::<Vec<_>>(), [1, 2, 3, 4]);
    assert_eq!(
        ranked.iter().map(|r| r.n_cases).collect::<Vec<_>>(),
        [3, 3, 3, 3],
        "failed cases are counted, not dropped"
    );
}

#[test]
fn mean_and_best_aggregates() {
    let t = table();
    let mean = order(&t, &spec(&["abs_max"], Agg::Mean));
    assert_eq!(mean.iter().map(|r| (r.0, r.1)).collect::<Vec<_>>(), [(2.0, 1.0), (1.0, 1.0), (1.0, 2.0), (2.0, 2.0)]);
    assert!((mean[1].2.unwrap() - 8.0 / 3.0).abs() < 1e-15);
    let best = order(&t, &spec(&["abs_max"], Agg::Best));
    assert_eq!(
        best.iter().map(|r| (r.0, r.1, r.2)).collect::<Vec<_>>(),
        [(1.0, 1.0, Some(1.0)), (2.0, 1.0, Some(1.0)), (1.0, 2.0, Some(3.0)), (2.0, 2.0, None)]
    );
}

#[test]
fn two_objectives_rank_lexicographically_and_flag_the_pareto_set() {
    let t = table();
    let s = spec(&["abs_max", "gamma_exit"], Agg::Worst);
    let ranked = rank(&t, &s);
    let got: Vec<(f64, f64, Vec<Option<f64>>, bool)> = ranked
        .iter()
        .map(|r| {
            let n = |i: usize| match r.layout[i].1 {
                FieldValue::Num(x) => x,
                _ => f64::NAN,
            };
            (n(0), n(1), r.objectives.clone(), r.pareto)
        })
        .collect();
    // gamma_exit ranks by magnitude: worst |gamma_exit| is 0.3 for (2, 1), 0.6 for (1, 2), 0.2 for (1, 1).
    assert_eq!(
        got,
        [
            (2.0, 1.0, vec![Some(3.0), Some(0.3)], true),
            (1.0, 2.0, vec![Some(3.0), Some(0.6)], false),
            (1.0, 1.0, vec![Some(5.0), Some(0.2)], true),
            (2.0, 2.0, vec![None, None], false),
        ]
    );
    assert_eq!(s.by[1].column(Agg::Worst), "worst_gamma_exit");
}

#[test]
fn objectives_parse_magnitude_and_maximise() {
    let t = table();
    let o = Objective::parse("gamma_exit").unwrap();
    assert!(o.magnitude && !o.maximise);
    assert_eq!(Objective::parse("|gamma_exit|").unwrap(), o);
    assert!(!Objective::parse("frequency_hz").unwrap().magnitude);
    // Maximising frequency: the worst case is the lowest frequency.
    let got = order(&t, &spec(&["-frequency_hz"], Agg::Worst));
    assert_eq!(got[0], (2.0, 1.0, Some(16.0), true, 0));
    assert!(Objective::parse("amplitude").is_err());
    assert!(Objective::parse("initial_direction").is_err());
}

#[test]
fn rank_command_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("l.json");
    std::fs::write(
        &study,
        r#"{"name": "l", "grid": {"bore_moment": ["paper", "gas_momentum"], "e": [0.015, 0.06], "d": [0.03, 0.3], "k": [1.6e7, 2e7]}, "signs": ["e"], "simulation": {"t_end": 0.3}}"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    assert!(Command::cargo_bin("backlash")
        .unwrap()
        .arg("run")
        .arg(&study)
        .arg("-o")
        .arg(&out)
        .arg("--quiet")
        .output()
        .unwrap()
        .status
        .success());
    let res = out.join("l");
    let o = Command::cargo_bin("backlash")
        .unwrap()
        .arg("rank")
        .arg(&res)
        .args(["--per", "bore_moment", "--by", "abs_max,gamma_exit", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 2 * 8, "8 layouts (signed e × d) per formulation");
    let keys: Vec<&str> = rows[0].as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        ["rank", "bore_moment", "e", "d", "worst_abs_max", "worst_gamma_exit", "n_cases", "n_failed", "pareto"]
    );
    // Check every worst case against the cases table directly.
    let cases = read(&res.join("cases.parquet")).unwrap();
    let (bm, e, d, am) =
        (col_str(&cases, "bore_moment"), col_f64(&cases, "e"), col_f64(&cases, "d"), col_f64(&cases, "abs_max"));
    for r in rows {
        let want = (0..cases.height())
            .filter(|&i| {
                bm[i].as_deref() == r["bore_moment"].as_str() && e[i] == r["e"].as_f64() && d[i] == r["d"].as_f64()
            })
            .map(|i| am[i].unwrap())
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(r["worst_abs_max"].as_f64().unwrap(), want);
        assert_eq!(r["n_cases"], 2);
    }
    for bm_name in ["paper", "gas_momentum"] {
        let ranks: Vec<f64> =
            rows.iter().filter(|r| r["bore_moment"] == bm_name).map(|r| r["worst_abs_max"].as_f64().unwrap()).collect();
        assert!(ranks.windows(2).all(|w| w[0] <= w[1]), "best first within {bm_name}");
    }
    let ranking = read(&res.join("ranking.parquet")).unwrap();
    assert_eq!(ranking.height(), 16);
    // The table output shows angles in mrad; --top limits it per group.
    let o = Command::cargo_bin("backlash")
        .unwrap()
        .arg("rank")
        .arg(&res)
        .args(["--per", "bore_moment", "--top", "2"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("worst |abs_max| (mrad)") && text.lines().count() == 5, "{text}");
    // A maximised metric's column shows its value, and says it is maximised.
    let o = Command::cargo_bin("backlash")
        .unwrap()
        .arg("rank")
        .arg(&res)
        .args(["--by=-frequency_hz", "--top", "1"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("worst frequency_hz (Hz, maximised)") && !text.contains("-frequency_hz"), "{text}");
    // Bad options name themselves.
    for (args, needle) in [
        (vec!["--group", "x"], "--group"),
        (vec!["--by", "a,b,c"], "--by"),
        (vec!["--agg", "median"], "--agg"),
        (vec!["--by", "amplitude"], "amplitude"),
    ] {
        let o = Command::cargo_bin("backlash").unwrap().arg("rank").arg(&res).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
