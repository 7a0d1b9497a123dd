//! Every input the fuzzers (`fuzz/`) found to crash the engine, kept in
//! `tests/data/fuzz/<target>/` and handed again to the same code the fuzz
//! target runs: each must now give an answer or an error, never a panic.

#[path = "../fuzz/fuzz_targets/common.rs"]
mod common;

use std::path::Path;

fn each_input(target: &str, run: fn(&[u8])) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz").join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else { return };
    let mut inputs: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    inputs.sort();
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
fn the_inputs_that_crashed_the_other_targets_give_errors() {
    each_input("study", common::study);
    each_input("gun", common::gun);
    each_input("sample", common::sample);
    each_input("csv", common::csv);
    each_input("readback", common::readback);
}
