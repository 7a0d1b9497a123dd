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

/// `backlash run STUDY -o OUT --quiet --jobs 1 EXTRA…` in the background,
/// its output dropped; with `pause = Some((point, gate))` the runner's test
/// hook (`BACKLASH_TEST_PAUSE`) holds it at `point` while `gate` exists
/// (for ever if `gate` was never made).
pub fn spawn_run(study: &Path, out: &Path, extra: &[&str], pause: Option<(&str, &Path)>) -> std::process::Child {
    let mut c = std::process::Command::new(assert_cmd::cargo::cargo_bin("backlash"));
    c.arg("run").arg(study).arg("-o").arg(out).args(["--quiet", "--jobs", "1"]).args(extra);
    if let Some((point, gate)) = pause {
        c.env(backlash::runner::pause::VAR, format!("{point}:{}", gate.display()));
    }
    c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap()
}

/// The file a run held by the test hook at `gate` creates once it is there.
pub fn reached(gate: &Path) -> PathBuf {
    PathBuf::from(format!("{}.reached", gate.display()))
}

/// Polls every 2 ms until `cond` holds or `child` ends: whether it held.
/// At most 30 000 polls, a hang guard of a minute or more, not a timing
/// bound: what is waited for is a held run, which stays there.
pub fn until(child: &mut std::process::Child, cond: impl Fn() -> bool) -> bool {
    for _ in 0..30_000 {
        if cond() {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    false
}
