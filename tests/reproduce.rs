//! `backlash reproduce` and `backlash plot`: the committed REPORT.md and
//! figures are what the engine produces now.

mod common;

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use backlash::output::parquet::read;
use common::col_str;

fn backlash() -> Command {
    Command::cargo_bin("backlash").unwrap()
}

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn first_difference(a: &str, b: &str) -> String {
    for (i, (x, y)) in a.lines().zip(b.lines()).enumerate() {
        if x != y {
            return format!("line {}:\n  committed: {x}\n  now:       {y}", i + 1);
        }
    }
    format!("lengths differ: {} vs {} lines", a.lines().count(), b.lines().count())
}

#[test]
fn committed_report_is_what_the_engine_produces_now() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let o = backlash().args(["reproduce", "--quiet", "-o"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let now = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    let committed = std::fs::read_to_string(repo("results/REPORT.md")).expect("results/REPORT.md is committed");
    assert!(
        now == committed,
        "results/REPORT.md is stale; run `cargo run --release -- reproduce` and commit results/. First difference at {}",
        first_difference(&committed, &now)
    );
    // Every figure, in both formats, and the committed ones exist too.
    for n in 2..=6 {
        let png = std::fs::read(out.join(format!("fig{n}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "fig{n}.png is a PNG");
        let svg = std::fs::read_to_string(out.join(format!("fig{n}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains(&format!("Figure {n}")), "fig{n}.svg names the paper's figure");
        assert!(
            svg.contains("bore_moment = paper") && svg.contains("bore_moment = gas_momentum"),
            "fig{n}: one panel per formulation"
        );
        assert!(repo(&format!("results/fig{n}.svg")).exists() && repo(&format!("results/fig{n}.png")).exists());
    }
    // Verdicts are also a table, one row per claim and formulation.
    let e = read(&out.join("fig6_signs/expectations.parquet")).unwrap();
    let names: Vec<String> = e.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(names, ["id", "claim", "bore_moment", "holds", "detail"]);
    assert_eq!(col_str(&e, "id").len(), 6);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("F6c") && stdout.contains("REPORT.md"), "{stdout}");
}

#[test]
fn plot_draws_any_study_with_series() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(
        &study,
        r#"{"name": "s", "title": "damping and stiffness", "grid": {"zeta": [0.05, 0.3], "k": [1.6e7, 2e7]}, "simulation": {"t_end": 0.2}, "series": {"dt": 5e-4}}"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    assert!(backlash().arg("run").arg(&study).arg("-o").arg(&out).arg("--quiet").output().unwrap().status.success());
    let png = dir.path().join("p.png");
    let o = backlash().arg("plot").arg(out.join("s")).args(["--color", "zeta", "-o"]).arg(&png).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    let o = backlash().arg("plot").arg(out.join("s")).output().unwrap();
    assert!(o.status.success());
    let svg = std::fs::read_to_string(out.join("s/plot.svg")).unwrap();
    assert!(svg.contains("zeta = 0.05, k = 1.6e7"), "the legend names the swept values");
    // An unknown axis or a study without series is a clear error.
    let o = backlash().arg("plot").arg(out.join("s")).args(["--color", "e"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("not an axis"));
    let bare = dir.path().join("b.json");
    std::fs::write(&bare, r#"{"name": "b", "grid": {"k": [1.6e7]}}"#).unwrap();
    assert!(backlash().arg("run").arg(&bare).arg("-o").arg(&out).arg("--quiet").output().unwrap().status.success());
    let o = backlash().arg("plot").arg(out.join("b")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("series"));
}

#[test]
fn committed_schema_is_current() {
    let o = backlash().arg("schema").output().unwrap();
    let committed = std::fs::read_to_string(repo("studies/study.schema.json")).unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout), committed, "run `backlash schema > studies/study.schema.json`");
    let o = backlash().args(["schema", "--fit"]).output().unwrap();
    let committed = std::fs::read_to_string(repo("studies/fit.schema.json")).unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout), committed, "run `backlash schema --fit > studies/fit.schema.json`");
}
