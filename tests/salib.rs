//! Sobol' indices as SALib computes them: on a committed Saltelli design's
//! outputs (an engine study, `tests/data/salib/study.json`), S1, ST and S2
//! equal SALib 1.6's `sobol.analyze` (its numbers, computed once, kept in
//! `tests/data/salib/salib_indices.json`) to 1e-12; without SALib's
//! standardisation of the outputs first, the first-order indices would not.

use backlash::analysis::sobol_indices::{indices, Bootstrap, Outputs};
use backlash::table::Csv;
use serde_json::Value;

fn data(p: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/salib").join(p)
}

/// The outputs of `metric` in SALib's layout: per base row A, AB_1..AB_D,
/// BA_1..BA_D, B.
fn outputs(metric: &str, n: usize, d: usize) -> Outputs {
    let csv = Csv::read(&data("saltelli_outputs.csv"), "saltelli_outputs.csv").unwrap();
    let y = csv.column(metric).unwrap();
    assert_eq!(y.len(), n * (2 * d + 2));
    let at = |j: usize, k: usize| y[j * (2 * d + 2) + k];
    Outputs {
        a: (0..n).map(|j| at(j, 0)).collect(),
        b: (0..n).map(|j| at(j, 2 * d + 1)).collect(),
        ab: (0..d).map(|i| (0..n).map(|j| at(j, 1 + i)).collect()).collect(),
        ba: Some((0..d).map(|i| (0..n).map(|j| at(j, 1 + d + i)).collect()).collect()),
    }
}

#[test]
fn s1_st_and_s2_equal_salib_s_to_1e_12() {
    let salib: Value = serde_json::from_str(&std::fs::read_to_string(data("salib_indices.json")).unwrap()).unwrap();
    let (n, d) = (salib["N"].as_u64().unwrap() as usize, salib["D"].as_u64().unwrap() as usize);
    for (metric, want) in salib["metrics"].as_object().unwrap() {
        let r = indices(&outputs(metric, n, d), Bootstrap { resamples: 100, confidence: 0.95, seed: 0 });
        for i in 0..d {
            let (s1, st) = (want["S1"][i].as_f64().unwrap(), want["ST"][i].as_f64().unwrap());
            assert!((r.s1[i] - s1).abs() <= 1e-12, "{metric} S1[{i}]: {} against SALib's {s1}", r.s1[i]);
            assert!((r.st[i] - st).abs() <= 1e-12, "{metric} ST[{i}]: {} against SALib's {st}", r.st[i]);
            for j in i + 1..d {
                let s2 = want["S2"][i][j].as_f64().unwrap();
                let ours = r.s2.iter().find(|p| p.0 == i && p.1 == j).unwrap().2;
                assert!((ours - s2).abs() <= 1e-12, "{metric} S2[{i},{j}]: {ours} against SALib's {s2}");
            }
            // The intervals are SALib's method (a bootstrap of base rows, z · sd
            // with n − 1) with another random stream: of the same size.
            let conf = want["S1_conf"][i].as_f64().unwrap();
            assert!(
                r.s1_conf[i] > 0.5 * conf && r.s1_conf[i] < 2.0 * conf,
                "{metric} S1_conf[{i}]: {} against {conf}",
                r.s1_conf[i]
            );
        }
    }
}

#[test]
fn without_standardising_the_outputs_first_order_would_differ_from_salib() {
    let salib: Value = serde_json::from_str(&std::fs::read_to_string(data("salib_indices.json")).unwrap()).unwrap();
    let o = outputs("abs_max", 256, 4);
    // Saltelli 2010 on the raw outputs.
    let n = o.a.len() as f64;
    let all: Vec<f64> = o.a.iter().chain(&o.b).copied().collect();
    let m = all.iter().sum::<f64>() / all.len() as f64;
    let var = all.iter().map(|y| (y - m) * (y - m)).sum::<f64>() / all.len() as f64;
    let raw: Vec<f64> =
        (0..4).map(|i| (0..o.a.len()).map(|j| o.b[j] * (o.ab[i][j] - o.a[j])).sum::<f64>() / n / var).collect();
    let worst =
        (0..4).map(|i| (raw[i] - salib["metrics"]["abs_max"]["S1"][i].as_f64().unwrap()).abs()).fold(0.0, f64::max);
    assert!(worst > 1e-4, "the raw estimator differs from SALib's by {worst}");
}

/// The Saltelli estimators' bootstrap half-widths are calibrated: over 400
/// independent designs of Y = X1·X2 (X uniform on [0, 1]; S1 = 3/7 and
/// ST = 4/7 for each, by symmetry), the 95 % intervals S ± conf hold the
/// exact indices about 95 % of the time.
#[test]
fn the_sobol_confidence_intervals_cover_the_exact_indices() {
    use backlash::analysis::sobol_indices::{indices, Bootstrap, Outputs};
    // SplitMix64: independent uniform designs, one per seed.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let f = |x: [f64; 2]| x[0] * x[1];
    let (s1_exact, st_exact) = (3.0 / 7.0, 4.0 / 7.0);
    let (reps, n) = (400, 512);
    let (mut covered, mut total) = (0usize, 0usize);
    for r in 0..reps {
        let a: Vec<[f64; 2]> = (0..n).map(|_| [uniform(), uniform()]).collect();
        let b: Vec<[f64; 2]> = (0..n).map(|_| [uniform(), uniform()]).collect();
        let ab = |i: usize| -> Vec<f64> {
            a.iter()
                .zip(&b)
                .map(|(x, y)| {
                    let mut z = *x;
                    z[i] = y[i];
                    f(z)
                })
                .collect()
        };
        let o = Outputs {
            a: a.iter().map(|x| f(*x)).collect(),
            b: b.iter().map(|x| f(*x)).collect(),
            ab: vec![ab(0), ab(1)],
            ba: None,
        };
        let ix = indices(&o, Bootstrap { resamples: 300, confidence: 0.95, seed: r as u64 });
        for i in 0..2 {
            covered += ((ix.s1[i] - s1_exact).abs() <= ix.s1_conf[i]) as usize;
            covered += ((ix.st[i] - st_exact).abs() <= ix.st_conf[i]) as usize;
            total += 2;
        }
    }
    let share = covered as f64 / total as f64;
    eprintln!("95 % intervals covering the exact indices: {covered} of {total} ({:.1} %)", 100.0 * share);
    // 1600 intervals: a binomial 95 % has sd 0.55 %; ±2 points is ±3.6 sd.
    assert!((0.93..=0.97).contains(&share), "coverage {share}");
}
