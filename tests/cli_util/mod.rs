//! Running the `backlash` binary from the tests: the command, a study
//! file written to a folder, and `backlash run` on it.
#![allow(dead_code)]

pub mod svg;

use std::path::{Path, PathBuf};

use assert_cmd::Command;

pub fn backlash() -> Command {
    Command::cargo_bin("backlash").unwrap()
}

/// Writes `text` as `<dir>/<name>.json`.
pub fn write_study(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(format!("{name}.json"));
    std::fs::write(&p, text).unwrap();
    p
}

/// `backlash run STUDY -o OUT --quiet EXTRA…`.
pub fn run(study: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    backlash().arg("run").arg(study).arg("-o").arg(out).arg("--quiet").args(extra).output().unwrap()
}
