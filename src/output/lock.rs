//! One writer per results folder: an exclusive advisory lock on
//! `<folder>/.lock` (`flock`, through `std::fs::File::try_lock`), taken by
//! every command before it touches anything in the folder and held until
//! its last rename. The lock dies with its process (a `kill -9` releases
//! it), so an interrupted run is resumable at once; a second writer is
//! refused at once, naming the holder, unless asked to wait.
//!
//! The lock file holds the holder's process id, start time and command
//! line, for the message a refused writer prints.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;

use crate::error::InputError;

/// The lock file's name in a results folder.
pub const LOCK_FILE: &str = ".lock";

static WAIT: AtomicBool = AtomicBool::new(false);

/// Whether a writer that finds a folder locked waits for it (`--wait`)
/// rather than being refused: one setting for the whole process.
pub fn set_wait(wait: bool) {
    WAIT.store(wait, Ordering::Relaxed);
}

/// An exclusive lock on a results folder, released when dropped (or when
/// the process ends, however it ends).
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
    pub dir: PathBuf,
}

/// A UTC time as `2026-12-18T21:03:05Z`.
pub fn utc(t: std::time::SystemTime) -> String {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

impl FolderLock {
    /// Takes the lock of `dir` (created if missing) for `what` (`study
    /// \`bench_1m\``, say). Refused at once with exit 2 and the holder's
    /// pid, start time and command when another process holds it, unless
    /// [`set_wait`] asked to wait.
    pub fn acquire(dir: &Path, what: &str) -> anyhow::Result<FolderLock> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open the lock file `{}`", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) if WAIT.load(Ordering::Relaxed) => {
                eprintln!("waiting for `{}`: {}", dir.display(), holder(&mut file));
                file.lock().with_context(|| format!("cannot lock `{}`", path.display()))?;
            }
            Err(TryLockError::WouldBlock) => return Err(busy(what, dir, &mut file)),
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock `{}`", path.display()));
            }
        }
        // Who holds it now, for a refused writer's message.
        let me = format!(
            "pid {}, started {}: `{}`\n",
            std::process::id(),
            utc(std::time::SystemTime::now()),
            std::env::args().collect::<Vec<_>>().join(" ")
        );
        file.set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| file.write_all(me.as_bytes()))
            .and_then(|_| file.flush())
            .ok();
        Ok(FolderLock { _file: file, dir: dir.to_path_buf() })
    }
}

/// Refuses at once, as [`FolderLock::acquire`] would, when another process
/// holds `dir`'s lock, without taking it or creating anything: a command
/// checks before it prints what it is about to do (with `--wait` it goes
/// on, to wait where it takes the lock).
pub fn ensure_free(dir: &Path, what: &str) -> anyhow::Result<()> {
    let path = dir.join(LOCK_FILE);
    let Ok(mut file) = OpenOptions::new().read(true).write(true).open(&path) else { return Ok(()) };
    match file.try_lock() {
        Err(TryLockError::WouldBlock) if !WAIT.load(Ordering::Relaxed) => Err(busy(what, dir, &mut file)),
        _ => Ok(()),
    }
}

/// The refusal of a writer for `what` to a folder another process holds.
fn busy(what: &str, dir: &Path, lock: &mut File) -> anyhow::Error {
    InputError(format!(
        "{what}: the results folder `{}` is being written by another backlash process ({}); wait for it to finish (or pass --wait to wait here), or write elsewhere with -o",
        dir.display(),
        holder(lock)
    ))
    .into()
}

/// What the lock file says of its holder.
fn holder(file: &mut File) -> String {
    let mut s = String::new();
    let _ = file.rewind().and_then(|_| file.read_to_string(&mut s));
    let s = s.trim();
    if s.is_empty() {
        "holder not yet recorded".into()
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn days_become_civil_dates() {
        let t = |s: u64| utc(std::time::UNIX_EPOCH + std::time::Duration::from_secs(s));
        assert_eq!(t(0), "1970-01-01T00:00:00Z");
        assert_eq!(t(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(t(1_797_627_785), "2026-12-18T21:03:05Z");
    }

    #[test]
    fn a_second_lock_of_one_folder_is_refused_naming_the_first_and_the_first_s_drop_frees_it() {
        let dir = tempfile::tempdir().unwrap();
        let first = FolderLock::acquire(dir.path(), "study `a`").unwrap();
        let e = FolderLock::acquire(dir.path(), "study `a`").unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())) && e.contains("--wait"), "{e}");
        drop(first);
        FolderLock::acquire(dir.path(), "study `a`").unwrap();
    }
}
