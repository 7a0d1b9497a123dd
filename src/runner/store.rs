//! Where a run keeps its work: each finished chunk as its own pair of part
//! files (written under a temporary name, synced, renamed), a manifest of
//! the run they belong to, and the final tables assembled from them in case
//! order, by copying each part's row group as it is encoded (every chunk is
//! encoded once). Killed at any instant, a run leaves complete part files and no
//! final table that is partial or from an earlier run; `--resume` solves
//! only the chunks whose parts are missing.
//!
//! Layout of a work folder `W` (`DIR/<name>/`, or
//! `DIR/<name>/shards/<I>-of-<N>/` for a shard):
//!
//! ```text
//! W/.parts/run.json                 what the parts are of (study hash, range, chunk)
//! W/.parts/cases-<k>.parquet        chunk k's rows, encoded as in the table
//! W/.parts/series-<k>.parquet       chunk k's series (with `series`)
//! W/cases.parquet, series.parquet   the assembled tables
//! W/study.json | W/manifest.json    written last: the run is complete
//! ```

use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::Context;
use polars::prelude::DataFrame;
use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::output::assemble::Assembler;
use crate::output::parquet::{read, TableWriter};
use crate::output::write_atomic;
use crate::study::{Plan, Shard};

/// What a folder of parts belongs to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunManifest {
    study_hash: String,
    version: String,
    /// How the parts are encoded (1: LZ4 scratch files re-encoded into the
    /// tables; 2: encoded as the tables and copied into them). A run whose
    /// parts are of another format is not resumed.
    #[serde(default)]
    parts_format: u32,
    first: u64,
    end: u64,
    chunk: u64,
    series: bool,
}

/// A finished shard (`manifest.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    pub study_hash: String,
    pub version: String,
    pub shard: u64,
    pub shards: u64,
    /// Its cases: `first ≤ case_id < end`.
    pub first: u64,
    pub end: u64,
    /// Rows of its cases and series tables.
    pub rows: u64,
    pub series_rows: u64,
    /// Cases solved and failed.
    pub ok: u64,
    pub failed: u64,
    /// Sampled cases of the accuracy check whose reference solve failed.
    #[serde(default)]
    pub failed_references: usize,
    /// The study, self-contained (the merge resolves the plan from it).
    pub study: serde_json::Value,
}

/// `study.json`: the resolved study, with the accuracy check's record and
/// its verdict (`accurate`) when the check ran.
pub fn with_check(resolved: &serde_json::Value, accuracy: Option<&serde_json::Value>) -> serde_json::Value {
    let mut v = resolved.clone();
    if let (Some(o), Some(a)) = (v.as_object_mut(), accuracy) {
        o.insert("accurate".into(), a["accurate"].clone());
        o.insert("accuracy".into(), a.clone());
    }
    v
}

/// A `study.json` without the check's record: the resolved study.
pub fn without_check(study: &serde_json::Value) -> serde_json::Value {
    let mut v = study.clone();
    if let Some(o) = v.as_object_mut() {
        o.remove("accurate");
        o.remove("accuracy");
    }
    v
}

/// One chunk of the study: its index, all its cases, and those of this run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chunk {
    pub index: usize,
    pub whole: Range<u64>,
    pub cases: Range<u64>,
}

/// How a run starts.
pub enum Start {
    /// Solve every chunk.
    Fresh,
    /// Chunks already done (true) or still to solve.
    Resume(Vec<bool>),
    /// The run finished before (`--resume` of a complete run).
    Complete,
}

/// The work folder of one run (a whole study or one shard).
pub struct Work {
    pub dir: PathBuf,
    parts: PathBuf,
    pub range: Range<u64>,
    pub chunk: u64,
    pub shard: Option<Shard>,
    series: bool,
    hash: String,
    n_cases: u64,
}

const VERSION: &str = concat!("backlash ", env!("CARGO_PKG_VERSION"));
/// See [`RunManifest::parts_format`].
const PARTS_FORMAT: u32 = 2;

impl Work {
    pub fn new(plan: &Plan, out_dir: &Path, shard: Option<Shard>, chunk: u64) -> Work {
        let study = out_dir.join(&plan.name);
        let dir = match shard {
            Some(s) => study.join("shards").join(s.name()),
            None => study,
        };
        Work {
            parts: dir.join(".parts"),
            dir,
            range: shard.map(|s| s.range(plan.n_cases)).unwrap_or(0..plan.n_cases),
            chunk,
            shard,
            series: plan.series_dt.is_some(),
            hash: plan.hash(),
            n_cases: plan.n_cases,
        }
    }

    /// The study's chunks that hold cases of this run, in order. Chunks are
    /// cut from case 0 for every run and shard alike.
    pub fn chunks(&self) -> Vec<Chunk> {
        if self.range.is_empty() {
            return Vec::new();
        }
        let (first, last) = (self.range.start / self.chunk, (self.range.end - 1) / self.chunk);
        (first..=last)
            .map(|k| {
                let whole = k * self.chunk..((k + 1) * self.chunk).min(self.n_cases);
                let cases = whole.start.max(self.range.start)..whole.end.min(self.range.end);
                Chunk { index: k as usize, whole, cases }
            })
            .collect()
    }

    fn manifest(&self) -> RunManifest {
        RunManifest {
            study_hash: self.hash.clone(),
            version: VERSION.into(),
            parts_format: PARTS_FORMAT,
            first: self.range.start,
            end: self.range.end,
            chunk: self.chunk,
            series: self.series,
        }
    }

    fn part(&self, kind: &str, k: usize) -> PathBuf {
        self.parts.join(format!("{kind}-{k:06}.parquet"))
    }

    /// The final table `name` (`cases.parquet`, …) of this run.
    pub fn table(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The file whose presence says the run finished: `study.json` for a
    /// study, `manifest.json` for a shard.
    fn done_mark(&self) -> PathBuf {
        self.dir.join(if self.shard.is_some() { "manifest.json" } else { "study.json" })
    }

    /// Whether a finished run of the same study is in the folder.
    fn complete(&self, plan: &Plan) -> anyhow::Result<Option<bool>> {
        let mark = self.done_mark();
        if !mark.exists() || !self.table("cases.parquet").exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&mark).with_context(|| format!("cannot read `{}`", mark.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or(serde_json::Value::Null);
        Ok(Some(if self.shard.is_some() {
            v["study_hash"].as_str() == Some(self.hash.as_str())
        } else {
            without_check(&v) == plan.resolved
        }))
    }

    /// Prepares the folder: without `resume` any earlier work is discarded;
    /// with it, the parts of the same study are kept (a changed study is
    /// refused). Final tables of an unfinished run are removed either way,
    /// so none is ever stale.
    pub fn start(&self, plan: &Plan, resume: bool) -> anyhow::Result<Start> {
        std::fs::create_dir_all(&self.dir).with_context(|| format!("cannot create `{}`", self.dir.display()))?;
        clean_temporaries(&self.dir);
        let run_json = self.parts.join("run.json");
        let earlier: Option<RunManifest> =
            std::fs::read_to_string(&run_json).ok().and_then(|t| serde_json::from_str(&t).ok());
        let what = match self.shard {
            Some(s) => format!("shard {}", s.name()),
            None => format!("study `{}`", plan.name),
        };
        if resume {
            match &earlier {
                Some(m) if *m != self.manifest() => {
                    let why = if m.study_hash != self.hash {
                        "the study file changed since (its resolved form has another hash)".to_string()
                    } else if m.parts_format != PARTS_FORMAT {
                        format!(
                            "its parts were written by an earlier {} in another format (parts format {}, this version writes {PARTS_FORMAT})",
                            m.version, m.parts_format
                        )
                    } else {
                        format!("it was made by {} with other chunks", m.version)
                    };
                    return Err(InputError(format!(
                        "cannot resume {what} in `{}`: {why}. Restore the study it was started with, or run without --resume to discard the partial run and start afresh",
                        self.dir.display()
                    ))
                    .into());
                }
                Some(_) => {
                    let done: Vec<bool> = self
                        .chunks()
                        .iter()
                        .map(|c| {
                            self.part("cases", c.index).exists() && (!self.series || self.part("series", c.index).exists())
                        })
                        .collect();
                    self.clear_tables()?;
                    return Ok(Start::Resume(done));
                }
                None => match self.complete(plan)? {
                    Some(true) => return Ok(Start::Complete),
                    Some(false) => {
                        return Err(InputError(format!(
                            "cannot resume {what} in `{}`: its finished results are of another version of the study. Run without --resume to replace them",
                            self.dir.display()
                        ))
                        .into())
                    }
                    None => {}
                },
            }
        } else if let Some(m) = &earlier {
            let done = self.chunks().iter().filter(|c| self.part("cases", c.index).exists()).count();
            eprintln!(
                "discarding the partial run of {what} in `{}` ({done} of {} chunks done{}); use --resume to continue one",
                self.dir.display(),
                self.chunks().len(),
                if m.study_hash == self.hash { "" } else { ", of another version of the study" }
            );
        }
        if self.parts.exists() {
            std::fs::remove_dir_all(&self.parts)
                .with_context(|| format!("cannot remove `{}`", self.parts.display()))?;
        }
        self.clear_tables()?;
        std::fs::create_dir_all(&self.parts).with_context(|| format!("cannot create `{}`", self.parts.display()))?;
        write_atomic(&run_json, serde_json::to_string_pretty(&self.manifest())?.as_bytes())?;
        Ok(Start::Fresh)
    }

    /// Removes this run's final tables (the done mark first).
    fn clear_tables(&self) -> anyhow::Result<()> {
        let names = [
            "study.json",
            "manifest.json",
            "cases.parquet",
            "series.parquet",
            "expectations.parquet",
            "accuracy.parquet",
        ];
        for name in names {
            let p = self.dir.join(name);
            if p.exists() {
                std::fs::remove_file(&p).with_context(|| format!("cannot remove `{}`", p.display()))?;
            }
        }
        // The tables made from the run this one replaces, when that was a
        // run of another study (the same study gives the same tables again).
        for name in crate::output::parquet::DERIVED_TABLES {
            let p = self.dir.join(name);
            if p.exists() && crate::output::parquet::study_hash(&p).as_deref() != Some(self.hash.as_str()) {
                std::fs::remove_file(&p).with_context(|| format!("cannot remove `{}`", p.display()))?;
                eprintln!("removed {}: it was made from the run this one replaces, of another study", p.display());
            }
        }
        Ok(())
    }

    /// Writes chunk `k`'s parts: series first, then cases, whose presence
    /// marks the chunk done. `parallel`: each column encoded as a task of
    /// the current rayon pool ([`TableWriter::write_parallel`]).
    pub fn write_part(
        &self,
        k: usize,
        cases: &DataFrame,
        series: Option<&DataFrame>,
        meta: &[(String, String)],
        parallel: bool,
    ) -> anyhow::Result<()> {
        if let Some(s) = series {
            let mut t = TableWriter::create(&self.part("series", k), meta.to_vec())?;
            t.write_parallel(s, parallel)?;
            t.finish(s.clone())?;
        }
        let mut t = TableWriter::create(&self.part("cases", k), meta.to_vec())?;
        t.write_parallel(cases, parallel)?;
        t.finish(cases.clone())?;
        Ok(())
    }

    /// Appends chunk `k`'s `kind` part (`cases` or `series`) to `table` as
    /// it is encoded: a part is encoded exactly as the final table, so
    /// every chunk is encoded once. A part without rows adds nothing.
    /// Returns the rows added.
    pub fn copy_part(&self, kind: &str, k: usize, table: &mut Assembler) -> anyhow::Result<u64> {
        table.append(&self.part(kind, k))
    }

    /// Reads chunk `k`'s cases part back.
    pub fn read_part_cases(&self, k: usize) -> anyhow::Result<DataFrame> {
        read(&self.part("cases", k))
    }

    /// Writes the done mark and removes the parts: the run is complete.
    pub fn finish(
        &self,
        plan: &Plan,
        rows: u64,
        series_rows: u64,
        ok: u64,
        failed: u64,
        accuracy: Option<&serde_json::Value>,
    ) -> anyhow::Result<()> {
        let mark = match self.shard {
            Some(s) => serde_json::to_string_pretty(&ShardManifest {
                study_hash: self.hash.clone(),
                version: VERSION.into(),
                shard: s.index,
                shards: s.count,
                first: self.range.start,
                end: self.range.end,
                rows,
                series_rows,
                ok,
                failed,
                failed_references: accuracy.and_then(|a| a["failed_references"].as_u64()).unwrap_or(0) as usize,
                study: plan.portable.clone(),
            })?,
            None => serde_json::to_string_pretty(&with_check(&plan.resolved, accuracy))?,
        };
        write_atomic(&self.done_mark(), mark.as_bytes())?;
        std::fs::remove_dir_all(&self.parts).with_context(|| format!("cannot remove `{}`", self.parts.display()))?;
        Ok(())
    }
}

/// Removes the temporary files (`.<name>.partial-<pid>.<ext>`) that a run
/// killed before it could rename them left in `dir`, unless their process
/// is still running.
pub fn clean_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix('.').and_then(|n| n.split_once(".partial-")).map(|(_, r)| r) else {
            continue;
        };
        let pid: Option<u32> = rest.split('.').next().and_then(|p| p.parse().ok());
        if pid.is_some_and(|p| p != std::process::id() && !alive(p)) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn alive(pid: u32) -> bool {
    // A killed process nobody has reaped yet is a zombie: dead for us.
    if let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        return !stat.rsplit_once(") ").is_some_and(|(_, rest)| rest.starts_with('Z'));
    }
    #[cfg(unix)]
    {
        // SAFETY: signal 0 only checks that the process exists.
        let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}
