//! One writer per results folder: a second run, `--resume` or merge while
//! a folder is being written is refused at once, naming the holder, and
//! changes nothing; the first's tables are a lone run's; a `kill -9`ed
//! holder releases the folder for `--resume` at once; shards still run side
//! by side; `--wait` waits instead.

mod cli_util;

use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};
use std::time::{Duration, Instant};

use cli_util::{backlash, run, write_study};

/// 300 000 cases: a second or two on two cores, long enough to meet a
/// second writer.
const STUDY: &str = r#"{
  "name": "busy",
  "grid": { "k": {"linspace": [1.6e7, 2.0e7, 20]}, "zeta": {"linspace": [0.05, 0.2, 10]}, "e": {"linspace": [-0.1, 0.1, 50]}, "d": {"linspace": [-0.6, 0.6, 30]} },
  "simulation": { "t_end": 0.3 }
}"#;

fn spawn(study: &Path, out: &Path, extra: &[&str]) -> Child {
    Proc::new(assert_cmd::cargo::cargo_bin("backlash"))
        .arg("run")
        .arg(study)
        .arg("-o")
        .arg(out)
        .args(["--quiet", "--jobs", "1"])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Waits (at most 60 s) until `cond` holds or the child ends; whether it held.
fn until(child: &mut Child, cond: impl Fn() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        if cond() {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    false
}

/// Whether a run is under way in `res`: it holds the lock and has begun.
fn started(res: &Path) -> bool {
    res.join(".parts/run.json").exists()
}

/// Every file under `dir` with its size and modification time.
fn snapshot(dir: &Path) -> Vec<(PathBuf, u64, std::time::SystemTime)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let m = e.metadata().unwrap();
            if m.is_dir() {
                stack.push(e.path());
            } else {
                out.push((e.path(), m.len(), m.modified().unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn same(a: &Path, b: &Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(x == y, "`{}` and `{}` differ", a.display(), b.display());
}

/// A lone run of the study, for reference.
fn reference(dir: &Path, study: &Path) -> PathBuf {
    let out = dir.join("alone");
    let o = run(study, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.join("busy")
}

/// The second writer's refusal: exit 2, the holder's pid, what to do.
fn refused(o: &std::process::Output, holder: u32) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is being written by another backlash process"), "{err}");
    assert!(err.contains(&format!("pid {holder}")), "the holder is named: {err}");
    assert!(err.contains("--wait") && err.contains("-o"), "{err}");
}

#[test]
fn a_second_run_or_resume_into_a_busy_folder_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    let res = out.join("busy");
    for first_args in [&[][..], &["--resume"][..]] {
        let _ = std::fs::remove_dir_all(&out);
        let mut first = spawn(&study, &out, first_args);
        assert!(until(&mut first, || started(&res)), "the first run did not start");
        let before = snapshot(&res);
        for second_args in [&[][..], &["--resume"][..]] {
            let o = run(&study, &out, second_args);
            refused(&o, first.id());
        }
        // The refused runs touched nothing (the first may have moved on: only
        // files it made since differ, none of the earlier ones is gone).
        let after = snapshot(&res);
        for (p, _, _) in &before {
            assert!(
                after.iter().any(|(q, _, _)| q == p) || !p.to_string_lossy().contains(".parts"),
                "{} vanished",
                p.display()
            );
        }
        assert!(first.wait().unwrap().success());
        let alone = reference(dir.path(), &study);
        same(&res.join("cases.parquet"), &alone.join("cases.parquet"));
        same(&res.join("study.json"), &alone.join("study.json"));
    }
}

#[test]
fn a_killed_holder_leaves_the_folder_resumable_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    let res = out.join("busy");
    let mut first = spawn(&study, &out, &[]);
    let parts = || {
        std::fs::read_dir(res.join(".parts"))
            .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().starts_with("cases-")).count())
            .unwrap_or(0)
    };
    assert!(until(&mut first, || parts() >= 2), "the run did not get under way");
    first.kill().unwrap(); // SIGKILL: no chance to unlock
    first.wait().unwrap();
    let o = run(&study, &out, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let alone = reference(dir.path(), &study);
    same(&res.join("cases.parquet"), &alone.join("cases.parquet"));
}

#[test]
fn shards_run_side_by_side_and_a_merge_waits_for_none_of_them() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    // Four shards at once: each locks only its own folder.
    let mut shards: Vec<Child> = (0..4).map(|i| spawn(&study, &out, &["--shard", &format!("{i}/4")])).collect();
    let shard3 = out.join("busy/shards/3-of-4");
    assert!(until(&mut shards[3], || started(&shard3)), "shard 3 did not start");
    // A merge while shard 3 is written is refused, naming it.
    let m = backlash().arg("merge").arg(out.join("busy")).output().unwrap();
    let err = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(2), "{err}");
    assert!(err.contains("shards/") && err.contains("is being written"), "{err}");
    assert!(!out.join("busy/cases.parquet").exists(), "the refused merge wrote nothing");
    for s in &mut shards {
        assert!(s.wait().unwrap().success());
    }
    let m = backlash().arg("merge").arg(out.join("busy")).output().unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let alone = reference(dir.path(), &study);
    same(&out.join("busy/cases.parquet"), &alone.join("cases.parquet"));
}

#[test]
fn with_wait_a_second_run_waits_for_the_first_and_then_runs() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    let res = out.join("busy");
    let mut first = spawn(&study, &out, &[]);
    assert!(until(&mut first, || started(&res)), "the first run did not start");
    let o = run(&study, &out, &["--wait"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("waiting for"));
    // The first had finished before the second began.
    assert!(first.try_wait().unwrap().is_some_and(|s| s.success()));
    let alone = reference(dir.path(), &study);
    same(&res.join("cases.parquet"), &alone.join("cases.parquet"));
}

#[test]
fn a_table_command_on_a_folder_being_written_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    let res = out.join("busy");
    let mut first = spawn(&study, &out, &[]);
    assert!(until(&mut first, || started(&res)), "the first run did not start");
    for args in [vec!["rank"], vec!["stats"], vec!["plot"]] {
        let o = backlash().args(&args).arg(&res).output().unwrap();
        refused(&o, first.id());
    }
    assert!(first.wait().unwrap().success());
}
