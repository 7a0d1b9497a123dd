//! Expectations judged on hand-made tables whose verdicts are known.

use std::path::Path;

use backlash::expect::{evaluate, Table};
use backlash::gun::field::FieldValue;
use backlash::output::parquet::{cases_frame, CaseRow};
use backlash::reductions::Reductions;
use backlash::study::Plan;

fn reductions(abs_max: f64, dir: i32) -> Reductions {
    let g = Reductions::nan();
    Reductions { abs_max, gamma_max: abs_max, gamma_min: -abs_max / 2.0, initial_direction: dir, ..g }
}

type Row = (String, Vec<(String, FieldValue)>, bool, String);

/// A plan over `grid`, and a table whose metric values come from `f(values)`.
fn judge(study: &str, f: impl Fn(&[FieldValue]) -> Option<Reductions>) -> Vec<Row> {
    let plan = Plan::from_text(study, "claims.json", Path::new(".")).unwrap_or_else(|e| panic!("{e}"));
    let rows: Vec<CaseRow> = (0..plan.n_cases)
        .map(|id| {
            let case = plan.case(id);
            let outcome = f(&case.values).ok_or_else(|| "failed on purpose".to_string());
            CaseRow { id, values: case.values, outcome }
        })
        .collect();
    let df = cases_frame(&plan.columns, &rows).unwrap();
    let table = Table::from_frame(&df, &plan.claim_axes()).unwrap();
    evaluate(&plan.claims, &table).into_iter().map(|v| (v.id, v.per, v.holds, v.detail)).collect()
}

fn num(v: &FieldValue) -> f64 {
    match v {
        FieldValue::Num(x) => *x,
        FieldValue::Str(_) => f64::NAN,
    }
}

const MONO: &str = r#"{"name": "c", "grid": {"bore_moment": ["paper", "gas_momentum"], "k": [1, 2, 3]},
  "expect": [
    {"id": "inc", "claim": "abs_max grows with k", "check": {"relation": "increasing", "metric": "abs_max", "axis": "k"}},
    {"id": "dec", "claim": "abs_max falls with k", "check": {"relation": "decreasing", "metric": "abs_max", "axis": "k"}}
  ]}"#;

#[test]
fn monotone_relations_are_strict_and_split_per_other_axis() {
    // paper: 1, 2, 3 (increasing); gas_momentum: 5, 5, 4 (a tie, then down).
    let v = judge(MONO, |x| {
        let k = num(&x[1]);
        Some(reductions(if x[0] == FieldValue::Str("paper".into()) { k } else { [5.0, 5.0, 4.0][k as usize - 1] }, 1))
    });
    let verdict = |id: &str, bm: &str| {
        v.iter().find(|r| r.0 == id && r.1 == [("bore_moment".to_string(), FieldValue::Str(bm.into()))]).unwrap()
    };
    assert_eq!(v.len(), 4, "one verdict per claim and bore_moment: {v:?}");
    assert!(verdict("inc", "paper").2);
    assert!(!verdict("dec", "paper").2);
    assert!(!verdict("inc", "gas_momentum").2);
    assert!(!verdict("dec", "gas_momentum").2, "a tie is not strictly decreasing");
    assert!(verdict("dec", "gas_momentum").3.contains("not strictly monotone"));
}

#[test]
fn sign_opposite_and_greater_relations() {
    let study = r#"{"name": "c", "set": {"e": 0.03, "d": 0.03}, "signs": ["e", "d"],
      "expect": [
        {"id": "sgn", "claim": "direction follows e", "check": {"relation": "sign_equals", "metric": "initial_direction", "axis": "e"}, "per": []},
        {"id": "ends", "claim": "direction reverses along d", "check": {"relation": "opposite_at_ends", "metric": "initial_direction", "axis": "d"}},
        {"id": "gt", "claim": "opposite signs are worse", "check": {"relation": "greater",
            "left": {"metric": "abs_max", "agg": "min", "where": {"opposite_sign": ["e", "d"]}},
            "right": {"metric": "abs_max", "agg": "max", "where": {"same_sign": ["e", "d"]}}}},
        {"id": "flt", "claim": "e > 0 and d < 0 beats e > 0 and d > 0", "check": [
            {"relation": "greater", "left": {"metric": "abs_max", "agg": "max", "where": {"e": {"gt": 0}, "d": {"lt": 0}}},
             "right": {"metric": "abs_max", "agg": "mean", "where": {"e": {"gt": 0}, "d": {"gt": 0}}}},
            {"relation": "greater", "left": {"metric": "abs_max", "agg": "spread"}, "right": {"metric": "abs_max", "agg": "min"}}
        ]}
      ]}"#;
    // abs_max: same sign 1, opposite sign 3; direction = sign(e) · sign(d).
    let v = judge(study, |x| {
        let (e, d) = (num(&x[0]), num(&x[1]));
        let same = e.signum() == d.signum();
        Some(reductions(if same { 1.0 } else { 3.0 }, (e.signum() * d.signum()) as i32))
    });
    let get = |id: &str| v.iter().filter(|r| r.0 == id).collect::<Vec<_>>();
    // direction = sign(e)·sign(d) ≠ sign(e) when d < 0.
    assert_eq!(get("sgn").len(), 1);
    assert!(!get("sgn")[0].2 && get("sgn")[0].3.contains("in 2 of 4 cases"), "{:?}", get("sgn"));
    // Along d (with e fixed): +1 → −1 for e > 0 and −1 → +1 for e < 0; `per` defaults to e.
    assert_eq!(get("ends").len(), 2);
    assert!(get("ends").iter().all(|r| r.2));
    assert!(get("gt")[0].2, "{:?}", get("gt"));
    // Values in the tables' unit: abs_max in mrad.
    assert!(get("gt")[0].3.contains("= 3000 mrad >") && get("gt")[0].3.contains("= 1000 mrad"), "{}", get("gt")[0].3);
    // 3 > mean(1); spread 2 > min 1.
    assert!(get("flt")[0].2, "{:?}", get("flt"));
}

#[test]
fn failed_cases_make_a_verdict_unjudgeable() {
    let v = judge(MONO, |x| {
        if num(&x[1]) == 2.0 && x[0] == FieldValue::Str("paper".into()) {
            None
        } else {
            Some(reductions(num(&x[1]), 1))
        }
    });
    let paper: Vec<_> = v.iter().filter(|r| r.1[0].1 == FieldValue::Str("paper".into())).collect();
    assert!(paper.iter().all(|r| !r.2 && r.3.contains("cannot judge: 1 of 3 cases failed")), "{paper:?}");
    let gas: Vec<_> = v.iter().filter(|r| r.1[0].1 == FieldValue::Str("gas_momentum".into())).collect();
    assert!(gas.iter().any(|r| r.0 == "inc" && r.2));
}

#[test]
fn bad_expectations_are_named() {
    let bad = |expect: &str, needle: &str| {
        let text = format!(r#"{{"name": "c", "grid": {{"k": [1e7, 2e7]}}, "expect": [{expect}]}}"#);
        let e = Plan::from_text(&text, "claims.json", Path::new(".")).expect_err("must be rejected").to_string();
        assert!(e.contains(needle), "{expect}: {e}");
    };
    bad(
        r#"{"id": "a", "claim": "x", "check": {"relation": "increasing", "metric": "amplitude", "axis": "k"}}"#,
        "expect[0].check.metric",
    );
    bad(
        r#"{"id": "a", "claim": "x", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e"}}"#,
        "expect[0].check.axis",
    );
    bad(
        r#"{"id": "a", "claim": "x", "check": {"relation": "rising", "metric": "abs_max", "axis": "k"}}"#,
        "expect[0].check",
    );
    bad(r#"{"id": "a", "claim": "x", "check": []}"#, "expect[0].check");
    bad(
        r#"{"id": "a", "claim": "x", "check": {"relation": "greater", "left": {"metric": "abs_max", "agg": "max", "where": {"d": 1}}, "right": {"metric": "abs_max", "agg": "min"}}}"#,
        "expect[0].check.left.where.d",
    );
    bad(
        r#"{"id": "a", "claim": "x", "check": {"relation": "increasing", "metric": "abs_max", "axis": "k"}, "per": ["k"]}"#,
        "expect[0].per[0]",
    );
    bad(
        r#"{"id": "a", "claim": "x", "check": {"relation": "increasing", "metric": "abs_max", "axis": "k"}}, {"id": "a", "claim": "y", "check": {"relation": "decreasing", "metric": "abs_max", "axis": "k"}}"#,
        "expect[1].id",
    );
}

#[test]
fn sign_columns_split_and_filter_verdicts_and_magnitude_orders_by_size() {
    // e on a sign axis runs -0.1, -0.03, 0.03, 0.1; the metric is 10·|e|
    // (plus 1 for negative e): it falls then rises along e, rises along |e|
    // on either side, and the two sides tie in |e| when pooled.
    let study = |expect: &str| {
        format!(r#"{{"name": "s", "grid": {{"e": [0.03, 0.1], "k": [1, 2]}}, "signs": ["e"], "expect": [{expect}]}}"#)
    };
    let f = |x: &[FieldValue]| {
        let e = num(&x[0]);
        Some(reductions(10.0 * e.abs() + if e < 0.0 { 1.0 } else { 0.0 }, 1))
    };
    let plain = judge(
        &study(r#"{"id": "a", "claim": "c", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e"}}"#),
        f,
    );
    assert!(plain.iter().all(|r| !r.2), "along the signed axis it is not monotone: {plain:?}");
    let per_sign = judge(
        &study(
            r#"{"id": "a", "claim": "c", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e", "magnitude": true}, "per": ["e_sign"]}"#,
        ),
        f,
    );
    assert_eq!(per_sign.len(), 2, "a verdict per side: {per_sign:?}");
    assert!(per_sign.iter().all(|r| r.2), "{per_sign:?}");
    assert_eq!(per_sign[0].1, vec![("e_sign".to_string(), FieldValue::Num(1.0))]);
    assert!(per_sign[0].3.contains("|e| = 0.03"), "{}", per_sign[0].3);
    // Along |e| without splitting by side, |e| repeats: it cannot hold, and says why.
    let pooled = judge(
        &study(
            r#"{"id": "a", "claim": "c", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e", "magnitude": true}, "per": ["k"]}"#,
        ),
        f,
    );
    assert!(pooled.iter().all(|r| !r.2 && r.3.contains(r#"split the verdicts with "per": ["e_sign"]"#)), "{pooled:?}");
    // `where` on the sign column keeps one side.
    let side = judge(
        &study(
            r#"{"id": "g", "claim": "c", "check": {"relation": "greater", "left": {"metric": "abs_max", "agg": "min", "where": {"e_sign": -1}}, "right": {"metric": "abs_max", "agg": "min", "where": {"e_sign": 1}}}}"#,
        ),
        f,
    );
    assert!(side.iter().all(|r| r.2), "{side:?}");
    // Without a sign axis there is no sign column to name.
    let e = Plan::from_text(
        r#"{"name": "s", "grid": {"e": [0.03, 0.1]}, "expect": [{"id": "a", "claim": "c", "check": {"relation": "increasing", "metric": "abs_max", "axis": "e"}, "per": ["e_sign"]}]}"#,
        "s.json",
        Path::new("."),
    )
    .unwrap_err();
    assert!(e.to_string().contains("`e_sign` is not an axis of this study"), "{e}");
}

#[test]
fn every_verdict_carries_its_margin_known_by_hand() {
    // paper: abs_max 1, 2, 3 along k; the smallest step 2 → 3 is (3 − 2)/3.
    // gas_momentum: 5, 5, 4: the tie gives 0, the fall 5 → 4 gives −1/5
    // (the worst), where it fails.
    let plan = Plan::from_text(MONO, "claims.json", Path::new(".")).unwrap();
    let rows: Vec<CaseRow> = (0..plan.n_cases)
        .map(|id| {
            let case = plan.case(id);
            let k = num(&case.values[1]);
            let paper = case.values[0] == FieldValue::Str("paper".into());
            let m = if paper { k } else { [5.0, 5.0, 4.0][k as usize - 1] };
            CaseRow { id, values: case.values, outcome: Ok(reductions(m, 1)) }
        })
        .collect();
    let df = cases_frame(&plan.columns, &rows).unwrap();
    let table = Table::from_frame(&df, &plan.claim_axes()).unwrap();
    let v = evaluate(&plan.claims, &table);
    let margin = |id: &str, bm: &str| {
        let x = v.iter().find(|x| x.id == id && x.per[0].1 == FieldValue::Str(bm.into())).unwrap();
        (x.margin, x.margin_at.clone(), x.holds)
    };
    let (m, at, holds) = margin("inc", "paper");
    assert!(holds && (m - 1.0 / 3.0).abs() < 1e-15, "{m} at {at}");
    assert!(at.contains("k 2 → 3"), "{at}");
    let (m, at, holds) = margin("inc", "gas_momentum");
    assert!(!holds && (m + 1.0 / 5.0).abs() < 1e-15, "{m} at {at}");
    assert!(at.contains("k 2 → 3"), "{at}");
    // Decreasing along paper's 1, 2, 3: both steps go the wrong way; the
    // worse is 1 → 2, (2 − 1)/2 against.
    let (m, _, holds) = margin("dec", "paper");
    assert!(!holds && (m + 0.5).abs() < 1e-15, "{m}");
    // gas_momentum decreasing: the tie 5 → 5 is the tightest, 0: fails.
    let (m, at, holds) = margin("dec", "gas_momentum");
    assert!(!holds && m == 0.0 && at.contains("k 1 → 2"), "{m} at {at}");
    // A greater: (left − right)/max(|left|, |right|).
    let study = r#"{"name": "c", "grid": {"k": [1, 2, 4]}, "expect": [
        {"id": "gt", "claim": "the largest beats twice the smallest", "check": {"relation": "greater",
          "left": {"metric": "abs_max", "agg": "max"}, "right": {"metric": "abs_max", "agg": "mean"}}, "per": []}]}"#;
    let plan = Plan::from_text(study, "claims.json", Path::new(".")).unwrap();
    let rows: Vec<CaseRow> = (0..plan.n_cases)
        .map(|id| {
            let case = plan.case(id);
            let k = num(&case.values[0]);
            CaseRow { id, values: case.values, outcome: Ok(reductions(k, 1)) }
        })
        .collect();
    let df = cases_frame(&plan.columns, &rows).unwrap();
    let v = evaluate(&plan.claims, &Table::from_frame(&df, &plan.axis_names()).unwrap());
    // max 4, mean 7/3: (4 − 7/3)/4 = 5/12.
    assert!((v[0].margin - 5.0 / 12.0).abs() < 1e-15, "{}", v[0].margin);
}

/// Every verdict of `study` on a table whose metric is `f(values)`.
fn verdicts(study: &str, f: impl Fn(&[FieldValue]) -> Option<Reductions>) -> Vec<backlash::expect::Verdict> {
    let plan = Plan::from_text(study, "claims.json", Path::new(".")).unwrap_or_else(|e| panic!("{e}"));
    let rows: Vec<CaseRow> = (0..plan.n_cases)
        .map(|id| {
            let case = plan.case(id);
            CaseRow { id, values: case.values.clone(), outcome: f(&case.values).ok_or_else(|| "failed".to_string()) }
        })
        .collect();
    let df = cases_frame(&plan.columns, &rows).unwrap();
    evaluate(&plan.claims, &Table::from_frame(&df, &plan.claim_axes()).unwrap())
}

#[test]
fn a_claim_along_a_grid_axis_beside_a_sample_is_judged_per_sample_row_with_a_bounded_detail() {
    // k on a grid of 3, e sampled 200 times: abs_max = e + 1/k falls with k
    // for every sampled gun, though not over the pooled cases (a gun with
    // a larger e at a larger k has a larger value).
    let study = |expect: &str| {
        format!(
            r#"{{"name": "s", "grid": {{"k": [1, 2, 3]}},
               "sample": {{"design": "lhs", "n": 200, "seed": 2, "params": {{"e": {{"uniform": [0, 1]}}}}}},
               "expect": [{expect}]}}"#
        )
    };
    let claim = r#"{"id": "f", "claim": "falls with k", "check": {"relation": "decreasing", "metric": "abs_max", "axis": "k"}}"#;
    let at = |x: &[FieldValue]| (num(&x[0]), num(&x[1]));
    let f = |x: &[FieldValue]| {
        let (k, e) = at(x);
        Some(reductions(e + 1.0 / k, 1))
    };
    let pooled = verdicts(&study(claim), f);
    assert_eq!(pooled.len(), 1, "one verdict over the sample by default");
    let v = &pooled[0];
    assert!(v.holds, "{}", v.detail);
    assert!(
        v.detail.starts_with("decreasing? 200 of 200 groups hold; first and last: [sample_row = 0]"),
        "{}",
        v.detail
    );
    assert!(v.detail.contains("(every group in expectations.parquet)") && v.detail.len() < 600, "{}", v.detail);
    // In full, every sampled gun's sequence.
    assert_eq!(v.full_detail.matches("[sample_row = ").count(), 200);
    // A verdict per sampled gun, on request.
    let per_row = verdicts(&study(&claim.replace(r#""check""#, r#""per": ["sample_row"], "check""#)), f);
    assert_eq!(per_row.len(), 200);
    assert!(per_row.iter().all(|v| v.holds));
    assert_eq!(per_row[7].per, vec![("sample_row".to_string(), FieldValue::Num(7.0))]);
    // One gun where it rises (the one with the largest e): the pooled
    // verdict fails, and its printed detail names that gun alone.
    let plan = Plan::from_text(&study(claim), "c.json", Path::new(".")).unwrap();
    let e_max = (0..plan.n_cases).map(|id| at(&plan.case(id).values).1).fold(f64::MIN, f64::max);
    let bad = |x: &[FieldValue]| {
        let (k, e) = at(x);
        Some(reductions(if e == e_max { e + k } else { e + 1.0 / k }, 1))
    };
    let v = &verdicts(&study(claim), bad)[0];
    assert!(!v.holds);
    assert!(v.detail.starts_with("decreasing? 199 of 200 groups hold; failing: [sample_row = "), "{}", v.detail);
    assert_eq!(v.detail.matches("[sample_row = ").count(), 1, "{}", v.detail);
    // A long sequence along the axis is elided in print, whole in full.
    let long = verdicts(
        &format!(
            r#"{{"name": "s", "grid": {{"k": {{"linspace": [1, 40, 40]}}}},
               "expect": [{claim}]}}"#
        ),
        |x: &[FieldValue]| Some(reductions(1.0 / num(&x[0]), 1)),
    );
    assert!(long[0].holds && long[0].detail.contains("… 40 values in all …"), "{}", long[0].detail);
    assert_eq!(long[0].full_detail.matches("k = ").count(), 40);
    // No relation runs along the sample's row number.
    let e = Plan::from_text(
        &study(r#"{"id": "r", "claim": "c", "check": {"relation": "decreasing", "metric": "abs_max", "axis": "sample_row"}}"#),
        "s.json",
        Path::new("."),
    )
    .unwrap_err();
    assert!(e.to_string().contains("`sample_row` is not an axis"), "{e}");
}
