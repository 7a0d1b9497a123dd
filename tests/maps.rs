//! Regime maps from a cases table: the aggregation over the other axes, the
//! boundary and ranking overlays, rendering, and the errors.

mod cli_util;
mod common;

use backlash::output::parquet::read;
use backlash::plot::map::{build, Options};
use backlash::rank::Agg;
use cli_util::{backlash, run, write_study};
use common::{col_f64, col_str};

const STUDY: &str = r#"{ "name": "m", "grid": {
    "bore_moment": ["paper", "gas_momentum"], "e": {"linspace": [-0.1, 0.1, 9]}, "d": {"linspace": [-0.6, 0.6, 13]}, "k": [1.6e7, 2.0e7] },
    "simulation": { "t_end": 0.2 } }"#;

#[test]
fn maps_aggregate_like_rank_and_carry_the_overlays() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "m", STUDY);
    let out = dir.path().join("out");
    assert!(run(&study, &out, &[]).status.success());
    let res = out.join("m");
    let opts = Options {
        x: "e".into(),
        y: "d".into(),
        metric: "abs_max".into(),
        agg: Agg::Worst,
        panel: None,
        boundary: None,
    };
    let map = build(&res, &opts).unwrap();
    assert_eq!(map.panels.len(), 2);
    assert_eq!((map.panels[0].xs.len(), map.panels[0].ys.len()), (9, 13));
    // Each cell is the worst (largest) abs_max over k, in mrad.
    let cases = read(&res.join("cases.parquet")).unwrap();
    let (bm, e, d, m) =
        (col_str(&cases, "bore_moment"), col_f64(&cases, "e"), col_f64(&cases, "d"), col_f64(&cases, "abs_max"));
    for (pi, p) in map.panels.iter().enumerate() {
        let name = ["paper", "gas_momentum"][pi];
        for (j, &y) in p.ys.iter().enumerate() {
            for (i, &x) in p.xs.iter().enumerate() {
                let worst = (0..cases.height())
                    .filter(|&r| bm[r].as_deref() == Some(name) && e[r] == Some(x) && d[r] == Some(y))
                    .map(|r| m[r].unwrap())
                    .fold(f64::NEG_INFINITY, f64::max);
                assert!((p.z[j][i] - worst * 1e3).abs() < 1e-12, "{name} ({x}, {y})");
            }
        }
    }
    // The discrete map: every cell is ±1, the same in both k.
    let dir_map = build(&res, &Options { metric: "initial_direction".into(), ..opts.clone() }).unwrap();
    assert!(dir_map.discrete);
    assert!(dir_map.panels.iter().all(|p| p.z.iter().flatten().all(|v| *v == 1.0 || *v == -1.0)));
    // The same in both k: each (e, d) cell's two cases share their
    // direction, and the cell is it (so "worst" over k merges nothing).
    let direction = common::col_i64(&cases, "initial_direction");
    let k = col_f64(&cases, "k");
    for (pi, p) in dir_map.panels.iter().enumerate() {
        let name = ["paper", "gas_momentum"][pi];
        for (j, &y) in p.ys.iter().enumerate() {
            for (i, &x) in p.xs.iter().enumerate() {
                let of = |kk: f64| {
                    (0..cases.height())
                        .find(|&r| {
                            bm[r].as_deref() == Some(name) && e[r] == Some(x) && d[r] == Some(y) && k[r] == Some(kk)
                        })
                        .map(|r| direction[r].unwrap() as f64)
                        .unwrap()
                };
                assert_eq!(of(1.6e7), of(2.0e7), "{name} ({x}, {y}): the direction differs with k");
                assert_eq!(p.z[j][i], of(1.6e7), "{name} ({x}, {y})");
            }
        }
    }
    // Overlays: the boundary in d, the ranking's best layout and Pareto set.
    let b =
        backlash().arg("boundary").arg(&study).args(["--axis", "d", "-o"]).arg(dir.path().join("b")).output().unwrap();
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let r = backlash().arg("rank").arg(&res).args(["--per", "bore_moment"]).output().unwrap();
    assert!(r.status.success());
    let full = build(&res, &Options { boundary: Some(dir.path().join("b/m")), ..opts.clone() }).unwrap();
    for p in &full.panels {
        assert!(p.best.is_some() && !p.pareto.is_empty());
    }
    assert!(full.panels.iter().map(|p| p.boundary.len()).sum::<usize>() > 0);
    // Rendered, SVG and PNG, through the CLI.
    for (metric, ext) in [("abs_max", "svg"), ("initial_direction", "png")] {
        let f = dir.path().join(format!("map.{ext}"));
        let o = backlash()
            .arg("plot")
            .arg(&res)
            .args(["--map", "e,d", "--metric", metric, "--boundary"])
            .arg(dir.path().join("b/m"))
            .arg("-o")
            .arg(&f)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let bytes = std::fs::read(&f).unwrap();
        if ext == "svg" {
            let text = String::from_utf8(bytes).unwrap();
            assert!(text.contains("bore_moment = paper") && text.contains("mrad"), "labelled panels and colour bar");
        } else {
            // A whole PNG of the map's size: two 560 × 480 panels and the
            // 110 px key (the IHDR chunk's width and height), ending in IEND.
            assert_eq!(&bytes[1..4], b"PNG");
            let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
            assert_eq!((&bytes[12..16], be(16), be(20)), (&b"IHDR"[..], 2 * 560 + 110, 480));
            assert_eq!(&bytes[bytes.len() - 8..bytes.len() - 4], b"IEND");
        }
    }
    let o = backlash().arg("plot").arg(&res).args(["--map", "e,d"]).output().unwrap();
    assert!(o.status.success());
    assert!(res.join("map-e-d-abs_max.svg").exists());
    for (args, needle) in [
        (vec!["--map", "e"], "two axes"),
        (vec!["--map", "e,zeta"], "not an axis"),
        (vec!["--map", "e,e"], "two different axes"),
        (vec!["--map", "e,d", "--agg", "median"], "worst, mean or best"),
    ] {
        let o = backlash().arg("plot").arg(&res).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
