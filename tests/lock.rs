//! One writer per results folder: a second run, `--resume` or merge while
//! a folder is being written is refused at once, naming the holder, and
//! changes nothing; the first's tables are a lone run's; a `kill -9`ed
//! holder releases the folder for `--resume` at once; shards still run side
//! by side; `--wait` waits instead. The first writer is met at a known
//! moment by the runner's test hook (`BACKLASH_TEST_PAUSE`: it stops at a
//! named point while a gate file exists), so no test races a run, whatever
//! the machine's speed or load.

mod cli_util;

use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};

use cli_util::{backlash, reached, run, spawn_run, until, write_study};

/// 30 000 cases: four chunks.
const STUDY: &str = r#"{
  "name": "busy",
  "grid": { "k": {"linspace": [1.6e7, 2.0e7, 20]}, "zeta": {"linspace": [0.05, 0.2, 10]}, "e": {"linspace": [-0.1, 0.1, 15]}, "d": {"linspace": [-0.6, 0.6, 10]} },
  "simulation": { "t_end": 0.3 }
}"#;

fn spawn(study: &Path, out: &Path, extra: &[&str]) -> Child {
    spawn_run(study, out, extra, None)
}

/// A run paused at `point` of its progress: it has got there and waits
/// while the returned gate exists (remove it to let the run go on).
fn paused(study: &Path, out: &Path, extra: &[&str], point: &str, gates: &Path) -> (Child, PathBuf) {
    std::fs::create_dir_all(gates).unwrap();
    let gate = gates.join(format!("gate-{}-{}", point, std::fs::read_dir(gates).unwrap().count()));
    std::fs::write(&gate, "").unwrap();
    let mut child = spawn_run(study, out, extra, Some((point, &gate)));
    assert!(until(&mut child, || reached(&gate).exists()), "the run did not reach `{point}`");
    (child, gate)
}

/// Every file under `dir` (the lock and the temporaries included) with its
/// bytes and modification time.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>, std::time::SystemTime)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let m = e.metadata().unwrap();
            if m.is_dir() {
                stack.push(e.path());
            } else {
                out.push((e.path(), std::fs::read(e.path()).unwrap(), m.modified().unwrap()));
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
    // Refused before it announces anything.
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.is_empty(), "a refused command printed: {out}");
}

#[test]
fn a_second_run_or_resume_into_a_busy_folder_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    let res = out.join("busy");
    for first_args in [&[][..], &["--resume"][..]] {
        let _ = std::fs::remove_dir_all(&out);
        // Held at a chunk boundary with a part written: the folder holds
        // the lock, the record, a part and the tables' temporaries.
        let (mut first, gate) = paused(&study, &out, first_args, "part-1", &dir.path().join("gates"));
        let before = snapshot(&res);
        assert!(before.iter().any(|(p, _, _)| p.ends_with(".lock")), "{before:?}");
        assert!(before.iter().any(|(p, _, _)| p.to_string_lossy().contains(".parts/cases-")));
        for second_args in [&[][..], &["--resume"][..]] {
            let o = run(&study, &out, second_args);
            refused(&o, first.id());
        }
        // The refused runs touched nothing: every file, its bytes and its
        // modification time, as before.
        let after = snapshot(&res);
        assert_eq!(after.len(), before.len(), "files came or went");
        for ((p, b, m), (q, c, n)) in before.iter().zip(&after) {
            assert_eq!(p, q);
            assert!(b == c, "{} changed", p.display());
            assert_eq!(m, n, "{} was written", p.display());
        }
        std::fs::remove_file(&gate).unwrap();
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
    // Killed where it waits after its second chunk (no gate: it would wait
    // forever).
    let gates = dir.path().join("gates");
    std::fs::create_dir_all(&gates).unwrap();
    let gate = gates.join("never");
    let mut first = spawn_run(&study, &out, &[], Some(("part-2", &gate)));
    assert!(until(&mut first, || reached(&gate).exists()), "the run did not get under way");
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
    // Shard 3 held once it has begun, the others left to run.
    let mut shards: Vec<Child> = (0..3).map(|i| spawn(&study, &out, &["--shard", &format!("{i}/4")])).collect();
    let (third, gate) = paused(&study, &out, &["--shard", "3/4"], "started", &dir.path().join("gates"));
    shards.push(third);
    // A merge while shard 3 is written is refused, naming it.
    let m = backlash().arg("merge").arg(out.join("busy")).output().unwrap();
    let err = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(2), "{err}");
    assert!(err.contains("shards/") && err.contains("is being written"), "{err}");
    assert!(!out.join("busy/cases.parquet").exists(), "the refused merge wrote nothing");
    std::fs::remove_file(&gate).unwrap();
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
    let (mut first, gate) = paused(&study, &out, &[], "part-1", &dir.path().join("gates"));
    // The second, with --wait, says it waits; only then is the first let go.
    let mut second = Proc::new(assert_cmd::cargo::cargo_bin("backlash"))
        .arg("run")
        .arg(&study)
        .arg("-o")
        .arg(&out)
        .args(["--quiet", "--wait"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = std::io::BufReader::new(second.stderr.take().unwrap());
    let mut line = String::new();
    use std::io::BufRead;
    err.read_line(&mut line).unwrap();
    assert!(line.contains("waiting for"), "{line}");
    assert!(first.try_wait().unwrap().is_none(), "the first is still held");
    std::fs::remove_file(&gate).unwrap();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let status = second.wait().unwrap();
    assert!(status.success(), "{line}{rest}");
    // The first had finished before the second could take the folder.
    assert!(first.wait().unwrap().success());
    let alone = reference(dir.path(), &study);
    same(&res.join("cases.parquet"), &alone.join("cases.parquet"));
}

#[test]
fn a_table_command_on_a_folder_being_written_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "busy", STUDY);
    let out = dir.path().join("out");
    let res = out.join("busy");
    let (mut first, gate) = paused(&study, &out, &[], "part-1", &dir.path().join("gates"));
    for args in [vec!["rank"], vec!["stats"], vec!["plot"]] {
        let o = backlash().args(&args).arg(&res).output().unwrap();
        refused(&o, first.id());
    }
    std::fs::remove_file(&gate).unwrap();
    assert!(first.wait().unwrap().success());
}
