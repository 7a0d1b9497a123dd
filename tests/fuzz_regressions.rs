//! Every input the fuzzers (`fuzz/`) found to crash the engine (`crash-*`),
//! and a few hostile seeds per target (`seed-*`: empty, truncated, wrong
//! types, huge counts, bad bytes), kept in `tests/data/fuzz/<target>/` and
//! handed again to the same code the fuzz target runs: each must give an
//! answer or an error, never a panic. Every target has its folder; a
//! missing or empty one fails, so no target is checked over zero inputs.

#[path = "../fuzz/fuzz_targets/common.rs"]
mod common;

use std::path::Path;

/// The targets of `fuzz/fuzz_targets/` (each but `common.rs`).
const TARGETS: [&str; 6] = ["study", "gun", "sample", "csv", "readback", "parquet"];

fn each_input(target: &str, run: fn(&[u8])) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz").join(target);
    let entries = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("the corpus `{}`: {e}", dir.display()));
    let mut inputs: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    inputs.sort();
    assert!(
        inputs.len() >= 3,
        "the corpus `{}` holds {} inputs; keep the crashers and a few seeds",
        dir.display(),
        inputs.len()
    );
    for input in inputs {
        let data = std::fs::read(&input).unwrap();
        let r = std::panic::catch_unwind(|| run(&data));
        assert!(r.is_ok(), "the fuzz input `{}` still makes the `{target}` target panic", input.display());
    }
}

#[test]
fn the_inputs_that_crashed_the_parquet_readers_give_errors() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz/parquet");
    assert!(std::fs::read_dir(&dir).unwrap().count() > 0, "the inputs are kept");
    each_input("parquet", common::parquet);
    // And what the readers say of one: the file named, corrupt.
    let first = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.path()).min().unwrap();
    let e = backlash::output::parquet::read(&first).unwrap_err().to_string();
    assert!(e.contains(&first.display().to_string()), "{e}");
}

#[test]
fn every_fuzz_target_has_its_corpus_here() {
    let targets = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/fuzz_targets");
    let mut found: Vec<String> = std::fs::read_dir(&targets)
        .unwrap()
        .flatten()
        .filter_map(|e| e.path().file_stem().map(|s| s.to_string_lossy().into_owned()))
        .filter(|s| s != "common")
        .collect();
    found.sort();
    let mut listed: Vec<String> = TARGETS.iter().map(|s| s.to_string()).collect();
    listed.sort();
    assert_eq!(found, listed, "a fuzz target without its regression corpus (or the reverse)");
}

#[test]
fn the_inputs_that_crashed_the_other_targets_give_errors() {
    each_input("study", common::study);
    each_input("gun", common::gun);
    each_input("sample", common::sample);
    each_input("csv", common::csv);
    each_input("readback", common::readback);
}
