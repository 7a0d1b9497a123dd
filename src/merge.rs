//! `backlash merge`: the shards of a study joined into exactly the tables
//! an unsharded run writes (same rows, values and row groups, in case
//! order), streamed row group by row group so memory stays flat.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use polars::prelude::DataFrame;

use crate::error::InputError;
use crate::output::assemble::Assembler;
use crate::output::parquet::{empty_cases, empty_series, u64_column, Metadata, RowGroups, TableWriter};
use crate::output::write_atomic;
use crate::runner::store::ShardManifest;
use crate::runner::{chunk_size, judge};
use crate::study::Plan;
use crate::study::Shard;

/// What a merge did.
#[derive(Debug, Clone)]
pub struct Merged {
    pub shards: u64,
    pub rows: u64,
    pub series_rows: u64,
    pub ok: u64,
    pub failed: u64,
    pub seconds: f64,
    pub verdicts: Vec<crate::expect::Verdict>,
}

fn bad(msg: String) -> anyhow::Error {
    InputError(msg).into()
}

/// The shards of `dir`, checked: all there, complete, of one study and one N.
fn shards(dir: &Path) -> anyhow::Result<Vec<(PathBuf, ShardManifest)>> {
    let root = dir.join("shards");
    let entries = std::fs::read_dir(&root).map_err(|e| {
        bad(format!(
            "`{}` has no shards ({e}): run `backlash run STUDY --shard I/N` for I = 0 … N−1 with `-o` its parent first",
            root.display()
        ))
    })?;
    let mut found: Vec<(Shard, PathBuf)> = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("cannot list `{}`", root.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let shard = name
            .split_once("-of-")
            .and_then(|(i, n)| Some(Shard { index: i.parse().ok()?, count: n.parse().ok()? }))
            .filter(|s| s.count > 0 && s.index < s.count);
        match shard {
            Some(s) => found.push((s, e.path())),
            None => {
                return Err(bad(format!(
                    "`{}` is not a shard folder (they are named <I>-of-<N> by `run --shard I/N`); move it out of `{}`",
                    e.path().display(),
                    root.display()
                )))
            }
        }
    }
    if found.is_empty() {
        return Err(bad(format!("`{}` holds no shard: run `backlash run STUDY --shard I/N` first", root.display())));
    }
    found.sort_by_key(|(s, _)| (s.count, s.index));
    let n = found[0].0.count;
    if let Some((other, path)) = found.iter().find(|(s, _)| s.count != n) {
        return Err(bad(format!(
            "shards of different counts: `{}` is one of {}, `{}` one of {n}; remove the set that is not wanted",
            path.display(),
            other.count,
            found[0].1.display()
        )));
    }
    for w in found.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(bad(format!(
                "`{}` and `{}` are both shard {}: remove one",
                w[0].1.display(),
                w[1].1.display(),
                w[0].0.name()
            )));
        }
    }
    let present: Vec<u64> = found.iter().map(|(s, _)| s.index).collect();
    let missing: Vec<String> = (0..n).filter(|i| !present.contains(i)).map(|i| format!("{i}-of-{n}")).collect();
    if !missing.is_empty() {
        return Err(bad(format!(
            "shard{} {} of {n} missing from `{}`: run `backlash run STUDY --shard I/{n} --resume` for {}",
            if missing.len() == 1 { " is" } else { "s are" },
            missing.join(", "),
            root.display(),
            if missing.len() == 1 { "it" } else { "each" }
        )));
    }
    let mut out: Vec<(PathBuf, ShardManifest)> = Vec::new();
    for (s, path) in found {
        let resume = format!("run `backlash run STUDY --shard {}/{n} --resume` to finish it", s.index);
        let mpath = path.join("manifest.json");
        let text = std::fs::read_to_string(&mpath).map_err(|_| {
            bad(format!(
                "shard `{}` is incomplete (no manifest.json: its run did not finish): {resume}",
                path.display()
            ))
        })?;
        let m: ShardManifest = serde_json::from_str(&text)
            .map_err(|e| bad(format!("`{}` is not a shard manifest ({e}): {resume}", mpath.display())))?;
        if (m.shard, m.shards) != (s.index, s.count) {
            return Err(bad(format!(
                "`{}` says it is shard {}-of-{}, but its folder is {}: it was copied or renamed; run that shard again",
                mpath.display(),
                m.shard,
                m.shards,
                s.name()
            )));
        }
        if !path.join("cases.parquet").exists() || m.rows != m.end - m.first {
            return Err(bad(format!(
                "shard `{}` is incomplete ({} of {} rows, or no cases.parquet): {resume}",
                path.display(),
                m.rows,
                m.end - m.first
            )));
        }
        if let Some((first, fm)) = out.first() {
            if m.study_hash != fm.study_hash || m.version != fm.version {
                return Err(bad(format!(
                    "shard `{}` is of another study or engine version than `{}` (study hash {}… vs {}…, {} vs {}): run it again from the same study file",
                    path.display(),
                    first.display(),
                    &m.study_hash[..12.min(m.study_hash.len())],
                    &fm.study_hash[..12.min(fm.study_hash.len())],
                    m.version,
                    fm.version
                )));
            }
        }
        if let Some((prev, pm)) = out.last() {
            if pm.end != m.first {
                return Err(bad(format!(
                    "shards `{}` (cases {}..{}) and `{}` (from {}) do not join up",
                    prev.display(),
                    pm.first,
                    pm.end,
                    path.display(),
                    m.first
                )));
            }
        }
        out.push((path, m));
    }
    Ok(out)
}

/// Joins the rows of a chunk that two shards share into the one row group
/// an unsharded run writes: rows of the cases `k·chunk ≤ case_id <
/// (k+1)·chunk`, in case order. Each joined group is encoded into a file
/// of its own beside the table, appended, and removed.
struct Rebatch {
    chunk: u64,
    pending: Option<DataFrame>,
    /// Where the joined groups are encoded, and the key-value metadata
    /// they are encoded with.
    scratch: PathBuf,
    meta: Vec<(String, String)>,
}

impl Rebatch {
    fn push(&mut self, df: DataFrame, out: &mut Assembler) -> anyhow::Result<()> {
        let mut df = match self.pending.take() {
            Some(mut p) => {
                p.vstack_mut(&df)?;
                p
            }
            None => df,
        };
        while df.height() > 0 {
            let ids = u64_column(&df, "case_id")?;
            let end = (ids[0] / self.chunk + 1) * self.chunk;
            let cut = ids.partition_point(|&c| c < end);
            if cut == ids.len() {
                self.pending = Some(df);
                return Ok(());
            }
            self.emit(df.slice(0, cut), out)?;
            df = df.slice(cut as i64, ids.len() - cut);
        }
        Ok(())
    }

    fn flush(&mut self, out: &mut Assembler) -> anyhow::Result<()> {
        match self.pending.take() {
            Some(p) => self.emit(p, out),
            None => Ok(()),
        }
    }

    fn emit(&self, mut df: DataFrame, out: &mut Assembler) -> anyhow::Result<()> {
        if df.height() > 0 {
            df.rechunk_mut();
            let mut t = TableWriter::create(&self.scratch, self.meta.clone())?;
            t.write(&df)?;
            t.finish(df.clear())?;
            let appended = out.append(&self.scratch);
            std::fs::remove_file(&self.scratch)
                .with_context(|| format!("cannot remove `{}`", self.scratch.display()))?;
            appended?;
        }
        Ok(())
    }
}

/// Merges `dir/shards/*` into `dir`'s tables.
pub fn merge(dir: &Path) -> anyhow::Result<Merged> {
    let start = Instant::now();
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let _lock = crate::output::lock::FolderLock::acquire(dir, &format!("the merge of study `{name}`"))?;
    // No shard may be written while it is read: each one's lock too, taken
    // before any is judged complete.
    let mut _shard_locks = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir.join("shards")) {
        // Shard folders only (`<I>-of-<N>`): a stray folder is reported
        // below, not written into.
        let shard_like = |p: &Path| {
            p.file_name().and_then(|n| n.to_str()).and_then(|n| n.split_once("-of-")).is_some_and(|(i, n)| {
                !i.is_empty()
                    && !n.is_empty()
                    && i.chars().all(|c| c.is_ascii_digit())
                    && n.chars().all(|c| c.is_ascii_digit())
            })
        };
        let mut folders: Vec<PathBuf> =
            entries.flatten().map(|e| e.path()).filter(|p| p.is_dir() && shard_like(p)).collect();
        folders.sort();
        for f in folders {
            let shown = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            _shard_locks.push(crate::output::lock::FolderLock::acquire(
                &f,
                &format!("the merge of study `{name}` (shard {shown})"),
            )?);
        }
    }
    let shards = shards(dir)?;
    let study = &shards[0].1.study;
    // Every shard validated all the cases of this study (same hash).
    let plan = Plan::from_validated_text(
        &serde_json::to_string(study)?,
        &format!("{}/manifest.json", shards[0].0.display()),
        dir,
    )?;
    anyhow::ensure!(
        plan.hash() == shards[0].1.study_hash,
        "the shards' study resolves differently with this engine ({}); merge with the version that ran them ({})",
        env!("CARGO_PKG_VERSION"),
        shards[0].1.version
    );
    anyhow::ensure!(
        shards.last().map(|(_, m)| m.end) == Some(plan.n_cases),
        "the shards cover {} of the study's {} cases",
        shards.last().map(|(_, m)| m.end).unwrap_or(0),
        plan.n_cases
    );
    let meta = Metadata {
        study_json: serde_json::to_string(&plan.resolved)?,
        variants_json: serde_json::to_string(&plan.resolved["variants"])?,
    };
    // The merged tables replace whatever an earlier run or merge left.
    for name in ["study.json", "cases.parquet", "series.parquet", "expectations.parquet", "accuracy.parquet"] {
        let p = dir.join(name);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("cannot remove `{}`", p.display()))?;
        }
    }
    crate::runner::store::clean_temporaries(dir);
    let chunk = chunk_size(&plan);
    let mut tables = vec![("cases", empty_cases(&plan.columns)?)];
    if plan.series_dt.is_some() {
        tables.push(("series", empty_series()?));
    }
    let mut rows = [0u64; 2];
    for (t, (name, empty)) in tables.into_iter().enumerate() {
        let mut out = Assembler::create(&dir.join(format!("{name}.parquet")), meta.pairs(name))?;
        let scratch = dir.join(format!(".{name}-joined.partial-{}.parquet", std::process::id()));
        let mut shared = Rebatch { chunk, pending: None, scratch, meta: meta.pairs(name) };
        for (path, m) in &shards {
            // Each row group of a shard is one chunk's rows (of the chunks
            // it has rows in); only a chunk cut by the shard's ends is
            // shared with a neighbour and must be joined and encoded again.
            // Every other row group is copied as encoded.
            let table = path.join(format!("{name}.parquet"));
            let groups = RowGroups::open(&table)?;
            let first_cut = m.first % chunk != 0;
            let last_cut = m.end % chunk != 0 && m.end != plan.n_cases;
            let n = groups.len();
            let cut = |j: usize| (j == 0 && first_cut) || (j + 1 == n && last_cut);
            if n > 0 && cut(0) {
                shared.push(groups.read(0)?, &mut out)?;
            }
            if (0..n).any(|j| !cut(j)) {
                shared.flush(&mut out)?;
                out.append_where(&table, |j, _| !cut(j))?;
            }
            if n > 1 && cut(n - 1) {
                shared.push(groups.read(n - 1)?, &mut out)?;
            }
        }
        shared.flush(&mut out)?;
        rows[t] = out.finish(empty)?;
    }
    let verdicts = judge(&plan, dir, &meta)?;
    // The shards' accuracy rows, joined in case order (each shard checked
    // the sampled cases of its range).
    let mut accuracy = None;
    if plan.accuracy.is_some() {
        let mut check = Vec::new();
        for (path, _) in &shards {
            check.extend(crate::runner::accuracy::read_rows(&path.join("accuracy.parquet"))?);
        }
        crate::runner::accuracy::write(&dir.join("accuracy.parquet"), &check, meta.pairs("accuracy"))?;
        let failed = shards.iter().map(|(_, m)| m.failed_references).sum();
        accuracy = crate::runner::accuracy::summary(&plan, &check, failed);
    }
    let study = crate::runner::store::with_check(&plan.resolved, accuracy.as_ref());
    write_atomic(&dir.join("study.json"), serde_json::to_string_pretty(&study)?.as_bytes())?;
    Ok(Merged {
        shards: shards.len() as u64,
        rows: rows[0],
        series_rows: rows[1],
        ok: shards.iter().map(|(_, m)| m.ok).sum(),
        failed: shards.iter().map(|(_, m)| m.failed).sum(),
        seconds: start.elapsed().as_secs_f64(),
        verdicts,
    })
}
