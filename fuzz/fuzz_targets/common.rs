//! What the targets share: each input is handed to the engine's readers as
//! a user would hand it over, and anything but a panic, an abort, a hang or
//! a runaway allocation is an acceptable answer.
#![allow(dead_code)]

use std::path::Path;

/// A study text: resolved and its first cases built.
pub fn study_text(text: &str) {
    let dir = tempfile::tempdir().expect("a temporary folder");
    if let Ok(plan) = backlash::study::Plan::from_text(text, "fuzz.json", dir.path()) {
        for id in 0..plan.n_cases.min(8) {
            let _ = plan.case(id);
        }
        let _ = plan.hash();
        let _ = backlash::budget::Output::of(&plan, plan.n_cases).describe();
    }
}

/// A folder with a study.json and a cases.parquet, for the table readers.
pub fn tables(dir: &Path) {
    let _ = backlash::rank::study_axes(dir);
    let spec = backlash::rank::Spec {
        group: vec!["e".into(), "d".into()],
        per: vec![],
        by: vec![backlash::rank::Objective::parse("abs_max").expect("a metric")],
        agg: backlash::rank::Agg::Worst,
    };
    let _ = backlash::rank::rank_dir(dir, &spec);
    let _ = backlash::statistics::summarize_dir(dir, &Default::default());
    let mut opts = backlash::sensitivity::Options::default();
    opts.bootstrap.resamples = 4;
    let _ = backlash::sensitivity::analyze_dir(dir, &opts);
    let _ = backlash::plot::series::figure(dir, &Default::default());
}

/// A study file: parsed, resolved into a plan (every case's gun checked)
/// and its first cases expanded. Any input gives a plan or an error.
pub fn study(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    study_text(text);
}

/// A gun file and `--set` values: the overrides merged onto the preset and
/// validated, as `--gun FILE` and `--set KEY=VALUE` take them.
pub fn gun(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // The first line is a gun file; each further line a KEY=VALUE.
    let mut lines = text.lines();
    let file = lines.next().unwrap_or("");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("gun.json");
    std::fs::write(&path, file).expect("the gun file is written");
    let sets: Vec<(String, String)> =
        lines.filter_map(|l| l.split_once('=').map(|(k, v)| (k.trim().to_string(), v.to_string()))).collect();
    let _ = backlash::gun::resolve(Some(&path), &sets);
    let _ = backlash::gun::resolve(None, &sets);
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(file) {
        let _ = backlash::gun::Gun::from_json(&v);
    }
}

/// A study's `sample` block: the design generated and its laws applied,
/// inside an otherwise valid study.
pub fn sample(data: &[u8]) {
    let Ok(block) = std::str::from_utf8(data) else {
        return;
    };
    let text = format!(r#"{{"name": "s", "grid": {{"bore_moment": ["paper", "gas_momentum"]}}, "sample": {block}}}"#);
    study_text(&text);
}

/// A CSV table of numbers (a measured pressure, recoil force or record):
/// parsed and every column read, and as a gun's pressure table.
pub fn csv(data: &[u8]) {
    if let Ok(t) = backlash::table::Csv::parse(data, "fuzz.csv") {
        for h in t.headers().to_vec() {
            let _ = t.column(&h);
        }
    }
    let dir = tempfile::tempdir().expect("a temporary folder");
    std::fs::write(dir.path().join("p.csv"), data).expect("the table is written");
    let gun = r#"{"pressure": {"csv": "p.csv", "t": "t", "p": "p"}, "recoil": {"model": "table", "csv": "p.csv", "t": "t", "F_R": "p"}}"#;
    std::fs::write(dir.path().join("gun.json"), gun).expect("the gun is written");
    let _ = backlash::gun::resolve(Some(&dir.path().join("gun.json")), &[]);
}

const READBACK_STUDY: &str =
    r#"{"name": "r", "grid": {"e": [0.01, 0.03]}, "simulation": {"t_end": 0.02, "accuracy": false}}"#;

/// What a results folder holds as JSON, read back: `study.json` by the
/// table commands, a shard's `manifest.json` by `merge`, `.parts/run.json`
/// by `--resume`. The input's first byte chooses which.
pub fn readback(data: &[u8]) {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let dir = tempfile::tempdir().expect("a temporary folder");
    let out = dir.path().join("out");
    let study_file = dir.path().join("r.json");
    std::fs::write(&study_file, READBACK_STUDY).expect("the study is written");
    let plan = backlash::study::Plan::from_file(&study_file).expect("the fixed study is valid");
    match which % 3 {
        0 => {
            // study.json beside a real cases table.
            let opts = backlash::runner::RunOptions::new(out.clone(), 1, false);
            backlash::runner::run(&plan, &opts).expect("the fixed study runs");
            std::fs::write(out.join("r/study.json"), rest).expect("study.json is written");
            tables(&out.join("r"));
        }
        1 => {
            // A shard's manifest beside real shard tables.
            let opts = backlash::runner::RunOptions {
                shard: Some(backlash::study::Shard { index: 0, count: 1 }),
                ..backlash::runner::RunOptions::new(out.clone(), 1, false)
            };
            backlash::runner::run(&plan, &opts).expect("the fixed shard runs");
            std::fs::write(out.join("r/shards/0-of-1/manifest.json"), rest).expect("the manifest is written");
            let _ = backlash::merge::merge(&out.join("r"));
        }
        _ => {
            // An interrupted run's record of its parts, then --resume.
            std::fs::create_dir_all(out.join("r/.parts")).expect("the parts folder");
            std::fs::write(out.join("r/.parts/run.json"), rest).expect("run.json is written");
            let opts = backlash::runner::RunOptions {
                resume: true,
                ..backlash::runner::RunOptions::new(out.clone(), 1, false)
            };
            let _ = backlash::runner::run(&plan, &opts);
        }
    }
}

const PARQUET_STUDY: &str = r#"{"name": "p", "grid": {"e": [0.01, 0.03], "d": [0.03, 0.06]}, "simulation": {"t_end": 0.02, "accuracy": false}}"#;

/// A Parquet table as the readers take it: `cases.parquet` of a results
/// folder read by rank, stats, sensitivity and plot, a shard's table read
/// by `merge`, and its row groups assembled into another table.
pub fn parquet(data: &[u8]) {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let table = dir.path().join("t.parquet");
    std::fs::write(&table, data).expect("the table is written");
    let _ = backlash::output::parquet::read(&table);
    let _ = backlash::output::parquet::read_metadata(&table);
    if let Ok(groups) = backlash::output::parquet::RowGroups::open(&table) {
        for i in 0..groups.len().min(4) {
            let _ = groups.read(i);
        }
    }
    // As a part or shard table appended to an assembled table.
    let _ = backlash::output::assemble::footer(&table);
    if let Ok(mut a) = backlash::output::assemble::Assembler::create(&dir.path().join("a.parquet"), vec![]) {
        if a.append(&table).is_ok() {
            if let Ok(empty) = backlash::output::parquet::empty_series() {
                if a.finish(empty).is_ok() {
                    let _ = backlash::output::parquet::read(&dir.path().join("a.parquet"));
                }
            }
        }
    }
    // As a results folder's cases table, and as a shard's table: a copy of
    // the fixed study's results (run once per process) with the input in
    // place of the table.
    let out = dir.path().join("out");
    copy_tree(parquet_template(), &out);
    std::fs::write(out.join("p/cases.parquet"), data).expect("cases.parquet is written");
    tables(&out.join("p"));
    copy_tree(parquet_template(), &out);
    std::fs::write(out.join("p/shards/0-of-1/cases.parquet"), data).expect("the shard table is written");
    let _ = backlash::merge::merge(&out.join("p"));
}

/// The fixed study run whole into `<template>/p/` and as shard 0/1 into
/// `<template>/p/shards/0-of-1/`, once per process.
fn parquet_template() -> &'static Path {
    static TEMPLATE: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    TEMPLATE
        .get_or_init(|| {
            let dir = tempfile::tempdir().expect("a temporary folder");
            let study_file = dir.path().join("p.json");
            std::fs::write(&study_file, PARQUET_STUDY).expect("the study is written");
            let plan = backlash::study::Plan::from_file(&study_file).expect("the fixed study is valid");
            let out = dir.path().join("out");
            let opts = backlash::runner::RunOptions::new(out.clone(), 1, false);
            backlash::runner::run(&plan, &opts).expect("the fixed study runs");
            let sh = backlash::runner::RunOptions {
                shard: Some(backlash::study::Shard { index: 0, count: 1 }),
                ..backlash::runner::RunOptions::new(out, 1, false)
            };
            backlash::runner::run(&plan, &sh).expect("the fixed shard runs");
            dir
        })
        .path()
}

/// Copies the template's `out/` to `to` afresh (files and folders; the
/// lock file included).
fn copy_tree(template: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    let mut stack = vec![(template.join("out"), to.to_path_buf())];
    while let Some((from, dest)) = stack.pop() {
        std::fs::create_dir_all(&dest).expect("a folder is made");
        for e in std::fs::read_dir(&from).expect("the template is read").flatten() {
            let p = e.path();
            let d = dest.join(e.file_name());
            if p.is_dir() {
                stack.push((p, d));
            } else {
                std::fs::copy(&p, &d).expect("a file is copied");
            }
        }
    }
}
