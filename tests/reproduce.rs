//! `backlash reproduce` and `backlash plot`: the committed REPORT.md and
//! figures are what the engine produces now.

mod cli_util;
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
    assert_eq!(names, ["id", "claim", "bore_moment", "holds", "detail", "margin", "margin_at"]);
    assert_eq!(col_str(&e, "id").len(), 6);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("F6c") && stdout.contains("REPORT.md"), "{stdout}");
    // Every committed file of results/ is what reproduce writes now: the
    // tables value by value with their metadata, the rest byte for byte.
    let stale = stale_files(&repo("results"), &out);
    assert!(
        stale.is_empty(),
        "committed results are stale; run `cargo run --release -- reproduce` and commit results/:\n{}",
        stale.join("\n")
    );
}

/// The files under `committed` (but the lock files) that differ from their
/// counterparts under `now`, each with where it differs.
fn stale_files(committed: &Path, now: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![committed.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let rel = p.strip_prefix(committed).unwrap();
            if rel.file_name().is_some_and(|n| n == ".lock") {
                continue;
            }
            let other = now.join(rel);
            if !other.exists() {
                out.push(format!("{}: no longer written", rel.display()));
                continue;
            }
            if p.extension().is_some_and(|x| x == "parquet") {
                if let Some(why) = parquet_difference(&p, &other) {
                    out.push(format!("{}: {why}", rel.display()));
                }
            } else if std::fs::read(&p).unwrap() != std::fs::read(&other).unwrap() {
                out.push(format!(
                    "{}: {}",
                    rel.display(),
                    first_difference(
                        &String::from_utf8_lossy(&std::fs::read(&p).unwrap()),
                        &String::from_utf8_lossy(&std::fs::read(&other).unwrap())
                    )
                ));
            }
        }
    }
    out.sort();
    out
}

/// Where two Parquet tables differ: their key-value metadata, their
/// columns, or the first value of a column (floats by their bits), named.
fn parquet_difference(a: &Path, b: &Path) -> Option<String> {
    use backlash::output::parquet::read_metadata;
    let (da, db) = (read(a).unwrap(), read(b).unwrap());
    let (ca, cb): (Vec<String>, Vec<String>) = (
        da.get_column_names().iter().map(|c| c.to_string()).collect(),
        db.get_column_names().iter().map(|c| c.to_string()).collect(),
    );
    if ca != cb {
        return Some(format!("columns {ca:?} are now {cb:?}"));
    }
    if da.height() != db.height() {
        return Some(format!("{} rows are now {}", da.height(), db.height()));
    }
    for c in &ca {
        let (sa, sb) = (da.column(c).unwrap().as_materialized_series(), db.column(c).unwrap().as_materialized_series());
        if sa.dtype() != sb.dtype() {
            return Some(format!("column `{c}` is {:?}, now {:?}", sa.dtype(), sb.dtype()));
        }
        for i in 0..sa.len() {
            let (x, y) = (sa.get(i).unwrap(), sb.get(i).unwrap());
            let same = match (x.extract::<f64>(), y.extract::<f64>()) {
                (Some(p), Some(q)) if sa.dtype().is_float() => p.to_bits() == q.to_bits(),
                _ => x == y,
            };
            if !same {
                let show = |v: &polars::prelude::AnyValue| match v.extract::<f64>() {
                    Some(f) if sa.dtype().is_float() => format!("{f:?}"),
                    _ => v.to_string(),
                };
                return Some(format!("column `{c}`, row {i}: committed {}, now {}", show(&x), show(&y)));
            }
        }
    }
    let (ma, mb) = (read_metadata(a).unwrap(), read_metadata(b).unwrap());
    for (k, v) in &ma {
        match mb.iter().find(|(k2, _)| k2 == k) {
            None => return Some(format!("key-value metadata `{k}` is no longer written")),
            Some((_, v2)) if v2 != v => {
                return Some(format!("key-value metadata `{k}` differs: {}", first_difference(v, v2)))
            }
            _ => {}
        }
    }
    if let Some((k, _)) = mb.iter().find(|(k, _)| !ma.iter().any(|(k2, _)| k2 == k)) {
        return Some(format!("key-value metadata `{k}` is new"));
    }
    if std::fs::read(a).unwrap() != std::fs::read(b).unwrap() {
        return Some("the same values, encoded differently".into());
    }
    None
}

#[test]
fn the_comparison_names_a_value_changed_in_its_last_digit() {
    // A committed table with one float moved to its next representable
    // value (and everything else kept, metadata too) is caught, with the
    // table, column and row named; so is a changed metadata value.
    let dir = tempfile::tempdir().unwrap();
    let (committed, now) = (dir.path().join("committed"), dir.path().join("now"));
    for d in [&committed, &now] {
        std::fs::create_dir_all(d.join("fig4_e")).unwrap();
    }
    let original = repo("results/fig4_e/cases.parquet");
    std::fs::copy(&original, committed.join("fig4_e/cases.parquet")).unwrap();
    let mut df = read(&original).unwrap();
    let column = df.column("gamma_exit").unwrap().f64().unwrap().clone();
    let moved: Vec<f64> = column
        .into_no_null_iter()
        .enumerate()
        .map(|(i, v)| if i == 2 { f64::from_bits(v.to_bits() + 1) } else { v })
        .collect();
    df.with_column(polars::prelude::Column::new("gamma_exit".into(), moved)).unwrap();
    // (The writer adds polars' own ARROW:schema entry.)
    let metadata: Vec<(String, String)> = backlash::output::parquet::read_metadata(&original)
        .unwrap()
        .into_iter()
        .filter(|(k, _)| k != "ARROW:schema")
        .collect();
    assert!(!metadata.is_empty());
    let write = |path: &Path, df: &polars::prelude::DataFrame, meta: &[(String, String)]| {
        let mut w = backlash::output::parquet::TableWriter::create(path, meta.to_vec()).unwrap();
        w.write(df).unwrap();
        w.finish(df.clear()).unwrap();
    };
    write(&now.join("fig4_e/cases.parquet"), &df, &metadata);
    let stale = stale_files(&committed, &now);
    assert_eq!(stale.len(), 1, "{stale:?}");
    assert!(stale[0].starts_with("fig4_e/cases.parquet: column `gamma_exit`, row 2: committed "), "{}", stale[0]);
    // The values alone, rewritten unchanged, compare equal.
    let same = read(&original).unwrap();
    write(&now.join("fig4_e/cases.parquet"), &same, &metadata);
    let stale = stale_files(&committed, &now);
    assert!(stale.iter().all(|s| s.ends_with("encoded differently")), "{stale:?}");
    let mut changed = metadata.clone();
    changed[0].1.push(' ');
    write(&now.join("fig4_e/cases.parquet"), &same, &changed);
    let stale = stale_files(&committed, &now);
    assert!(stale[0].contains("key-value metadata"), "{stale:?}");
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
    // A whole PNG of the figure's laid-out size (IHDR), ending in IEND.
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..4], b"\x89PNG");
    let fig = backlash::plot::series::figure(
        &out.join("s"),
        &backlash::plot::series::Options { color: Some("zeta".into()), ..Default::default() },
    )
    .unwrap();
    let size = backlash::plot::render::layout(&fig).size;
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    assert_eq!((&bytes[12..16], be(16), be(20)), (&b"IHDR"[..], size.0, size.1));
    assert_eq!(&bytes[bytes.len() - 8..bytes.len() - 4], b"IEND");
    let o = backlash().arg("plot").arg(out.join("s")).output().unwrap();
    assert!(o.status.success());
    let svg = std::fs::read_to_string(out.join("s/plot.svg")).unwrap();
    assert!(svg.contains("zeta = 0.05, k = 1.6e7 N·m/rad"), "the legend names the swept values with units");
    // A format by any other extension is bad input (exit 2) that writes
    // nothing, for the curves and for a map alike.
    for args in [&["-o", "p.pdf"][..], &["--map", "zeta,k", "-o", "p.pdf"][..]] {
        let o = backlash().arg("plot").arg(out.join("s")).args(args).current_dir(dir.path()).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains(".svg or .png"));
        assert!(!dir.path().join("p.pdf").exists());
    }
    // An unknown axis or a study without series is a clear error.
    let o = backlash().arg("plot").arg(out.join("s")).args(["--color", "e"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("not an axis"));
    let bare = dir.path().join("b.json");
    std::fs::write(&bare, r#"{"name": "b", "grid": {"k": [1.6e7]}}"#).unwrap();
    assert!(backlash().arg("run").arg(&bare).arg("-o").arg(&out).arg("--quiet").output().unwrap().status.success());
    let o = backlash().arg("plot").arg(out.join("b")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("series"));
}

/// `<text>` elements of an SVG drawn by plotters: (x, y, content).
fn svg_texts(svg: &str) -> Vec<(f64, f64, String)> {
    cli_util::svg::texts(svg).into_iter().map(|t| (t.x, t.y, t.content)).collect()
}

fn svg_size(svg: &str) -> (f64, f64) {
    let tag = &svg[svg.find("<svg").unwrap()..];
    let get = |name: &str| -> f64 {
        let i = tag.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
        tag[i..].split('"').next().unwrap().parse().unwrap()
    };
    (get("width"), get("height"))
}

#[test]
fn plot_of_many_curves_colours_by_one_axis_and_panels_by_others_with_the_key_clear_of_the_axes() {
    use backlash::plot::render::{layout, sequential};
    use backlash::plot::{series, Key};
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(
        &study,
        r#"{"name": "many", "grid": {"k": [1.6e7, 1.8e7, 2e7], "zeta": [0.05, 0.1, 0.2], "e": [-0.03, 0.015, 0.03, 0.06]},
            "simulation": {"t_end": 0.1}, "series": {"dt": 1e-3}}"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    assert!(backlash().arg("run").arg(&study).arg("-o").arg(&out).arg("--quiet").output().unwrap().status.success());
    let o = backlash().arg("plot").arg(out.join("many")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // 36 curves: coloured by e (four values, the sequential map in their
    // order), k across and ζ down, four curves a panel, one of each colour.
    let fig = series::figure(&out.join("many"), &series::Options::default()).unwrap();
    assert_eq!((fig.panels.len(), fig.columns), (9, 3));
    let Key::Entries(entries) = &fig.key else { panic!("{:?}", fig.key) };
    let labels: Vec<&str> = entries.iter().map(|(l, _)| l.as_str()).collect();
    assert_eq!(labels, ["e = -0.03 m", "e = +0.015 m", "e = +0.03 m", "e = +0.06 m"]);
    for (i, (_, c)) in entries.iter().enumerate() {
        assert_eq!(*c, sequential(i as f64 / 3.0));
    }
    for p in &fig.panels {
        let mut colors: Vec<_> = p.curves.iter().map(|c| c.color).collect();
        colors.sort();
        colors.dedup();
        assert_eq!((p.curves.len(), colors.len()), (4, 4), "{}", p.title);
    }
    assert_eq!(fig.panels[0].title, "k = 1.6e7 N·m/rad, zeta = 0.05");
    assert_eq!(fig.panels[5].title, "k = 2e7 N·m/rad, zeta = 0.1");
    assert!(fig.note.is_none());

    // The key lies outside every panel's cell (axes, ticks and axis titles),
    // everything inside the image.
    let lay = layout(&fig);
    let key = lay.key.unwrap();
    assert!(key.within(lay.size), "{key:?} in {:?}", lay.size);
    for c in &lay.cells {
        assert!(c.within(lay.size) && !c.overlaps(&key), "{c:?} and the key {key:?}");
    }
    // And the drawing follows the layout: every text inside the image, the
    // legend's text inside the key, each panel's axis titles drawn.
    let svg = std::fs::read_to_string(out.join("many/plot.svg")).unwrap();
    let (w, h) = svg_size(&svg);
    assert_eq!((w, h), (lay.size.0 as f64, lay.size.1 as f64));
    let texts = svg_texts(&svg);
    for (x, y, t) in &texts {
        assert!((0.0..=w).contains(x) && (0.0..=h).contains(y), "`{t}` at ({x}, {y}) outside {w} × {h}");
    }
    for l in &labels {
        let (x, y, _) = texts.iter().find(|(_, _, t)| t == l).unwrap_or_else(|| panic!("no legend entry `{l}`"));
        assert!(*x > key.x as f64 && *x < key.right() as f64 && *y > key.y as f64 && *y < key.bottom() as f64);
    }
    assert_eq!(texts.iter().filter(|(_, _, t)| t == "t (s)").count(), 9);
    assert_eq!(texts.iter().filter(|(_, _, t)| t == "γ (mrad)").count(), 9);
    for (x, y, t) in texts.iter().filter(|(_, _, t)| t == "t (s)" || t == "γ (mrad)") {
        assert!(
            lay.cells
                .iter()
                .any(|c| (c.x as f64..c.right() as f64).contains(x) && (c.y as f64..c.bottom() as f64).contains(y)),
            "`{t}` at ({x}, {y}) is in no panel"
        );
    }

    // A numeric colour axis of many values draws a colour bar (log-scaled
    // over two decades); an axis too many for the grid is said.
    let wide = dir.path().join("w.json");
    std::fs::write(
        &wide,
        r#"{"name": "wide", "grid": {"k": {"logspace": [1e7, 1e9, 20]}, "e": [0.015, 0.03], "d": [0.03, 0.3], "zeta": [0.1, 0.2]},
            "simulation": {"t_end": 0.05}, "series": {"dt": 1e-3}}"#,
    )
    .unwrap();
    assert!(backlash().arg("run").arg(&wide).arg("-o").arg(&out).arg("--quiet").output().unwrap().status.success());
    let fig = series::figure(&out.join("wide"), &series::Options::default()).unwrap();
    let Key::Bar { title, lo, hi, log } = &fig.key else { panic!("{:?}", fig.key) };
    assert_eq!((title.as_str(), *lo, *hi, *log), ("k (N·m/rad)", 1e7, 1e9, true));
    assert_eq!((fig.panels.len(), fig.columns), (4, 2));
    assert_eq!(
        fig.note.as_deref(),
        Some("curves of one colour differ in zeta (choose the axes with --color and --panel)")
    );
    let lay = layout(&fig);
    let key = lay.key.unwrap();
    assert!(lay.cells.iter().all(|c| !c.overlaps(&key)) && key.within(lay.size));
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
