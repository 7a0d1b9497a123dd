//! Beyond one run: shards merged into the tables of an unsharded run, every
//! merge error, kill -9 at any moment then `--resume`, a changed study
//! refused, and requests for more output than can be written refused.

mod cli_util;

use std::path::{Path, PathBuf};

use cli_util::{backlash, run, write_study};

fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// 260 cases with 10 001 samples each: chunks of 104 cases (the series
/// bound), so shards start and end inside chunks; with a claim.
const SERIES: &str = r#"{
  "name": "sharded",
  "grid": { "bore_moment": ["paper", "gas_momentum"], "e": {"linspace": [-0.1, 0.1, 13]}, "d": {"linspace": [0.015, 0.6, 10]} },
  "simulation": { "t_end": 0.05 },
  "series": { "dt": 5e-6 },
  "expect": [ { "id": "D", "claim": "direction follows e", "check": { "relation": "sign_equals", "metric": "initial_direction", "axis": "e" } } ]
}"#;

/// 20 000 cases, no series: chunks of 8192.
const LARGE: &str = r#"{
  "name": "large",
  "grid": { "k": {"linspace": [1.6e7, 2.0e7, 10]}, "zeta": [0.05, 0.1], "e": {"linspace": [-0.1, 0.1, 20]}, "d": {"linspace": [-0.6, 0.6, 50]} },
  "simulation": { "t_end": 0.1 }
}"#;

/// A Saltelli sample over a grid axis: the merge regenerates the design.
const SAMPLED: &str = r#"{
  "name": "sampled",
  "grid": { "bore_moment": ["paper", "gas_momentum"] },
  "sample": { "design": "saltelli", "n": 64, "seed": 3, "params": {
    "k": {"uniform": [1.6e7, 2.0e7]}, "e": {"normal": [0.03, 0.002], "within": [0.024, 0.036]}, "recoil.K_b": {"uniform": [1500, 3000]} } },
  "simulation": { "t_end": 0.1 }
}"#;

fn same_file(a: &Path, b: &Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(x == y, "`{}` and `{}` differ ({} and {} bytes)", a.display(), b.display(), x.len(), y.len());
}

fn same_tables(a: &Path, b: &Path, tables: &[&str]) {
    for t in tables {
        same_file(&a.join(t), &b.join(t));
    }
}

#[test]
fn shards_merge_into_the_unsharded_tables() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, tables) in [
        ("sharded", SERIES, &["cases.parquet", "series.parquet", "expectations.parquet", "study.json"][..]),
        ("large", LARGE, &["cases.parquet", "study.json"][..]),
        ("sampled", SAMPLED, &["cases.parquet", "study.json"][..]),
    ] {
        let study = write_study(dir.path(), name, text);
        let whole = dir.path().join(format!("{name}-whole"));
        ok(&run(&study, &whole, &[]));
        for n in [1u64, 3, 7] {
            let out = dir.path().join(format!("{name}-{n}"));
            for i in 0..n {
                let s = ok(&run(&study, &out, &["--shard", &format!("{i}/{n}")]));
                assert!(s.contains(&format!("shard {i}-of-{n}")), "{s}");
            }
            let m = ok(&backlash().arg("merge").arg(out.join(name)).output().unwrap());
            assert!(m.contains(&format!("merged {n} shards")), "{m}");
            // Row for row and value for value; here even byte for byte.
            same_tables(&whole.join(name), &out.join(name), tables);
        }
    }
}

fn merge_error(dir: &Path, needles: &[&str]) {
    let o = backlash().arg("merge").arg(dir).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
    for t in ["cases.parquet", "series.parquet", "study.json", "expectations.parquet"] {
        assert!(!dir.join(t).exists(), "a failed merge wrote {t}");
    }
}

#[test]
fn every_merge_error_names_the_shard_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "large", LARGE);
    let out = dir.path().join("out");
    let res = out.join("large");
    let shards = res.join("shards");
    merge_error(&res, &["no shards"]);
    for i in 0..3 {
        ok(&run(&study, &out, &["--shard", &format!("{i}/3")]));
    }
    let mv = |a: &str, b: &str| std::fs::rename(shards.join(a), shards.join(b)).unwrap();
    // Missing.
    mv("1-of-3", "../kept");
    merge_error(&res, &["1-of-3", "missing", "--shard I/3 --resume"]);
    std::fs::rename(res.join("kept"), shards.join("1-of-3")).unwrap();
    // Incomplete: no manifest.
    let manifest = shards.join("2-of-3/manifest.json");
    std::fs::rename(&manifest, res.join("manifest.kept")).unwrap();
    merge_error(&res, &["2-of-3", "incomplete", "--shard 2/3 --resume"]);
    std::fs::rename(res.join("manifest.kept"), &manifest).unwrap();
    // Duplicate: the same shard under two names.
    let copy = shards.join("01-of-3");
    std::fs::create_dir(&copy).unwrap();
    for f in ["cases.parquet", "manifest.json"] {
        std::fs::copy(shards.join("1-of-3").join(f), copy.join(f)).unwrap();
    }
    merge_error(&res, &["both shard 1-of-3"]);
    std::fs::remove_dir_all(&copy).unwrap();
    // A manifest copied into another shard's folder.
    std::fs::copy(shards.join("0-of-3/manifest.json"), shards.join("1-of-3/manifest.json")).unwrap();
    merge_error(&res, &["says it is shard 0-of-3", "1-of-3"]);
    ok(&run(&study, &out, &["--shard", "1/3"]));
    // Shards of another N.
    ok(&run(&study, &out, &["--shard", "0/2"]));
    merge_error(&res, &["different counts", "0-of-2"]);
    std::fs::remove_dir_all(shards.join("0-of-2")).unwrap();
    // Foreign: a shard of a changed study.
    let changed = write_study(dir.path(), "large2", &LARGE.replace("\"zeta\": [0.05, 0.1]", "\"zeta\": [0.05, 0.11]"));
    ok(&run(&changed, &out, &["--shard", "2/3"]));
    merge_error(&res, &["2-of-3", "another study"]);
    ok(&run(&study, &out, &["--shard", "2/3"]));
    // Not a shard folder.
    std::fs::create_dir(shards.join("notes")).unwrap();
    merge_error(&res, &["notes", "not a shard folder"]);
    std::fs::remove_dir(shards.join("notes")).unwrap();
    // And with everything back, the merge works.
    ok(&backlash().arg("merge").arg(&res).output().unwrap());
    assert!(res.join("cases.parquet").exists());
}

/// The final tables of `dir` that exist are whole and the reference's.
fn no_partial_or_stale(dir: &Path, reference: &Path) {
    for t in ["cases.parquet", "series.parquet", "expectations.parquet", "study.json"] {
        if dir.join(t).exists() {
            same_file(&dir.join(t), &reference.join(t));
        }
    }
}

/// A `run --jobs 1` of `study` into `out` held at `point` by the runner's
/// test hook (`BACKLASH_TEST_PAUSE`), returned once it is there; with no
/// file at `gate` it waits there until killed.
fn spawn_paused(study: &Path, out: &Path, point: &str, gate: &Path) -> std::process::Child {
    let mut child = cli_util::spawn_run(study, out, &[], Some((point, gate)));
    assert!(cli_util::until(&mut child, || cli_util::reached(gate).exists()), "the run did not reach `{point}`");
    child
}

#[test]
fn killed_at_any_moment_a_resumed_run_equals_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    // 1040 cases in 10 chunks of 104 (the series bound), a claim.
    let text = SERIES.replace("\"linspace\": [0.015, 0.6, 10]", "\"linspace\": [0.015, 0.6, 40]");
    let study = write_study(dir.path(), "sharded", &text);
    let reference = dir.path().join("ref");
    ok(&run(&study, &reference, &[]));
    let reference = reference.join("sharded");
    // Killed (SIGKILL) where the run's test hook holds it: its record
    // written, 1, 3, 6 and 9 of the 10 chunks done, every chunk done (the
    // tables assembling), the cases table renamed (series, claims and
    // study.json still to come). Each point is met exactly, not raced.
    let points = ["started", "part-1", "part-3", "part-6", "part-9", "tables", "cases"];
    for (i, point) in points.iter().enumerate() {
        let out = dir.path().join(format!("k{i}"));
        let res = out.join("sharded");
        // No gate file: the run would wait there for ever.
        let gate = dir.path().join(format!("gate-{i}"));
        let mut child = spawn_paused(&study, &out, point, &gate);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        no_partial_or_stale(&res, &reference);
        let s = ok(&run(&study, &out, &["--resume"]));
        assert!(!s.contains("discarding"), "{s}");
        same_tables(&res, &reference, &["cases.parquet", "series.parquet", "expectations.parquet", "study.json"]);
        assert!(!res.join(".parts").exists(), "parts left behind");
        let leftovers: Vec<_> = std::fs::read_dir(&res)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(".partial-"))
            .collect();
        assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    }
}

#[test]
fn resuming_a_changed_study_is_refused_and_a_fresh_run_discards_the_partial_one() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "large", LARGE);
    let out = dir.path().join("out");
    let res = out.join("large");
    // A partial run: parts of the first chunks only, as a kill leaves them.
    ok(&run(&study, &out, &[]));
    let parts = res.join(".parts");
    std::fs::create_dir_all(&parts).unwrap();
    // Rerun, killed after its first chunk, to leave real parts.
    let mut child = spawn_paused(&study, &out, "part-1", &dir.path().join("gate"));
    let _ = child.kill();
    let _ = child.wait();
    assert!(parts.join("run.json").exists());
    let changed = write_study(dir.path(), "large", &LARGE.replace("\"t_end\": 0.1", "\"t_end\": 0.12"));
    let o = run(&changed, &out, &["--resume"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("cannot resume") && err.contains("without --resume"), "{err}");
    assert!(parts.exists(), "a refused resume keeps the parts");
    let o = run(&changed, &out, &[]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("discarding the partial run"));
    assert!(!parts.exists());
    // A finished run resumed is left as it is.
    let s = ok(&run(&changed, &out, &["--resume"]));
    assert!(s.contains("already complete"), "{s}");
}

/// Parts encoded by an earlier version (LZ4 scratch files, before parts
/// were encoded as the tables) are not copied into a resumed run's tables.
#[test]
fn parts_of_an_earlier_format_are_not_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "large", LARGE);
    let out = dir.path().join("out");
    // The study's hash and this version's name, as a shard records them.
    ok(&run(&study, &dir.path().join("shard"), &["--shard", "0/1"]));
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("shard/large/shards/0-of-1/manifest.json")).unwrap(),
    )
    .unwrap();
    // A partial run of the same study left by that earlier version: its
    // manifest has no parts format.
    let parts = out.join("large/.parts");
    std::fs::create_dir_all(&parts).unwrap();
    let earlier = serde_json::json!({
        "study_hash": manifest["study_hash"], "version": manifest["version"],
        "first": 0, "end": manifest["end"], "chunk": 8192, "series": false,
    });
    std::fs::write(parts.join("run.json"), earlier.to_string()).unwrap();
    let o = run(&study, &out, &["--resume"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("another format") && err.contains("without --resume"), "{err}");
    assert!(!out.join("large/cases.parquet").exists(), "nothing is written");
    // Without --resume the partial run is discarded and the study solved.
    let o = run(&study, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("large/cases.parquet").exists() && !parts.exists());
}

#[test]
fn requests_for_more_output_than_can_be_written_are_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let study =
        write_study(dir.path(), "huge", r#"{"name": "huge", "grid": {"e": [0.01, 0.02]}, "series": {"dt": 1e-12}}"#);
    let out = dir.path().join("out");
    for extra in [&[][..], &["--dry-run"][..]] {
        // Refused up front: the run never reaches its first point (the
        // hook would hold it there, and say so).
        let gate = dir.path().join("gate");
        let o = backlash()
            .arg("run")
            .arg(&study)
            .arg("-o")
            .arg(&out)
            .args(extra)
            .env(backlash::runner::pause::VAR, format!("started:{}", gate.display()))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains("series.dt") && err.contains("samples per case") && err.contains("rows") && err.contains("TB"),
            "{err}"
        );
        assert!(err.contains("use dt ≥"), "{err}");
        assert!(!PathBuf::from(format!("{}.reached", gate.display())).exists(), "the run began");
        assert!(!out.exists());
    }
    let csv = dir.path().join("s.csv");
    let o = backlash().args(["simulate", "--dt", "1e-12", "--series"]).arg(&csv).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("samples per case") && err.contains("use dt ≥"), "{err}");
    assert!(!csv.exists());
    // A dry run tells each table's rows and bytes without solving series.
    let ok_study =
        write_study(dir.path(), "fine", r#"{"name": "fine", "grid": {"e": [0.01, 0.02]}, "series": {"dt": 1e-4}}"#);
    let s = ok(&run(&ok_study, &out, &["--dry-run"]));
    assert!(s.contains("cases.parquet: 2 rows") && s.contains("series.parquet: 10002 rows, about 160 kB"), "{s}");
    assert!(!out.exists());
}

#[test]
fn a_run_removes_the_temporaries_a_killed_run_left() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "large", &LARGE.replace("\"zeta\": [0.05, 0.1]", "\"zeta\": [0.05]"));
    let res = dir.path().join("out/large");
    std::fs::create_dir_all(&res).unwrap();
    // No process has this pid (above the kernel's pid_max).
    let stale = res.join(".cases.partial-2147483646.parquet");
    std::fs::write(&stale, b"partial").unwrap();
    ok(&run(&study, &dir.path().join("out"), &[]));
    assert!(!stale.exists());
}

#[test]
fn slurm_scripts_run_each_shard_and_then_the_merge() {
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(dir.path(), "large", LARGE);
    let out = dir.path().join("out");
    let s = ok(&backlash()
        .args(["slurm"])
        .arg(&study)
        .args(["--shards", "4", "--cpus-per-task", "2", "--time", "0:10:00", "-o"])
        .arg(&out)
        .output()
        .unwrap());
    assert!(s.contains("array.sbatch") && s.contains("4 tasks"), "{s}");
    let array = std::fs::read_to_string(out.join("large/slurm/array.sbatch")).unwrap();
    assert!(array.contains("#SBATCH --array=0-3") && array.contains("--shard \"$SLURM_ARRAY_TASK_ID/4\" --resume"));
    assert!(array.contains("#SBATCH --time=0:10:00") && array.contains("#SBATCH --cpus-per-task=2"));
    let merge = std::fs::read_to_string(out.join("large/slurm/merge.sbatch")).unwrap();
    assert!(merge.contains(" merge '"), "{merge}");
    let o = backlash().args(["slurm"]).arg(&study).args(["--shards", "0"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_run_larger_than_the_free_space_is_refused_before_anything_is_written() {
    // 10^6 cases with series at 10 µs: some 5·10^10 series rows, terabytes,
    // more than any test machine has free. Refused at once (exit 2) with the
    // size, the free space and the fix; no folder is created.
    let dir = tempfile::tempdir().unwrap();
    let study = write_study(
        dir.path(),
        "big",
        r#"{"name": "big", "grid": {"k": {"linspace": [1.2e7, 3e7, 1000]}, "zeta": {"linspace": [0.05, 0.3, 1000]}},
            "series": {"dt": 1e-5}}"#,
    );
    let out = dir.path().join("out");
    let free = backlash::budget::free_bytes(dir.path()).expect("statvfs answers here");
    if free > 2.4e12 {
        // (The run would fit: only the check itself below is tested here.)
        eprintln!("{free:e} bytes free: more than the run needs, its refusal is not tried");
    } else {
        refused(&study, &out);
    }
    // And the check itself: more than the free space is refused, less is not.
    assert!(backlash::budget::check_free(free * 2.0 + 1e9, dir.path(), "x").is_err());
    assert!(backlash::budget::check_free(1.0, dir.path(), "x").is_ok());
}

fn refused(study: &Path, out: &Path) {
    let o = run(study, out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("50001000000 series rows") && err.contains("TB, more than the") && err.contains("free at"),
        "{err}"
    );
    assert!(err.contains("ask for less"), "{err}");
    assert!(!out.exists(), "a refused run created {}", out.display());
}

#[test]
fn slurm_submit_parses_the_job_ids_chains_the_merge_and_reports_sbatch_s_failures() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/fig2_stiffness.json");
    // A stand-in sbatch: logs its arguments and answers as $FAKE_SBATCH says.
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let log = dir.path().join("sbatch.log");
    let script = format!(
        r#"#!/bin/sh
echo "$*" >> '{log}'
n=$(wc -l < '{log}')
case "$FAKE_SBATCH" in
  ok) if [ "$n" = 1 ]; then echo "4242;backlash-ci"; else echo "4243"; fi ;;
  fail) echo "sbatch: error: Batch job submission failed: Invalid account" >&2; exit 1 ;;
  garbage) echo "Submitted batch job 12" ;;
esac
"#,
        log = log.display()
    );
    std::fs::write(bin.join("sbatch"), script).unwrap();
    std::fs::set_permissions(bin.join("sbatch"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let submit = |mode: &str, path: &str| {
        let _ = std::fs::remove_file(&log);
        let out = dir.path().join(format!("out-{mode}"));
        backlash()
            .arg("slurm")
            .arg(&study)
            .args(["--shards", "2", "--submit", "-o"])
            .arg(&out)
            .env("FAKE_SBATCH", mode)
            .env("PATH", path)
            .output()
            .unwrap()
    };
    let o = submit("ok", &path);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("submitted array job 4242 and merge job 4243"), "{text}");
    let calls = std::fs::read_to_string(&log).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 2, "{calls:?}");
    assert!(calls[0].starts_with("--parsable ") && calls[0].ends_with("/slurm/array.sbatch"), "{calls:?}");
    assert!(calls[1].starts_with("--parsable --dependency=afterok:4242 ") && calls[1].ends_with("/slurm/merge.sbatch"));
    // sbatch's refusal is passed on; so is an answer that is no job id.
    let o = submit("fail", &path);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("failed: sbatch: error: Batch job submission failed: Invalid account"),
        "{err}"
    );
    let o = submit("garbage", &path);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("printed `Submitted batch job 12`, not a job id"), "{err}");
    // No sbatch at all: said, and the scripts are still written.
    let o = submit("none", bin.join("nothing-here").to_str().unwrap());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cannot run `sbatch`"), "{err}");
    assert!(dir.path().join("out-none/fig2_stiffness/slurm/array.sbatch").exists());
}
