//! Result files and printed tables. Every file is written under a temporary
//! name beside its destination and renamed only when complete, so an
//! interrupted or failed run never leaves a truncated file under the final
//! name.

pub mod assemble;
pub mod csv;
pub mod lock;
pub mod parquet;
pub mod text;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;

/// A temporary path beside `dest`, removed on drop unless committed.
pub struct Staged {
    pub tmp: PathBuf,
    pub dest: PathBuf,
    committed: bool,
}

impl Staged {
    pub fn new(dest: &Path) -> Staged {
        // Keep the extension last: some writers (PNG) choose the format by it.
        let stem = dest.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
        let ext = dest.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
        let tmp = dest.with_file_name(format!(".{stem}.partial-{}{ext}", std::process::id()));
        Staged { tmp, dest: dest.to_path_buf(), committed: false }
    }

    /// Renames the finished temporary file to its final name.
    pub fn commit(mut self) -> anyhow::Result<()> {
        std::fs::rename(&self.tmp, &self.dest)
            .with_context(|| format!("cannot rename `{}` to `{}`", self.tmp.display(), self.dest.display()))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// A buffered file being written; it appears under its final name on
/// [`AtomicFile::commit`] and is removed if dropped before.
pub struct AtomicFile {
    staged: Staged,
    writer: BufWriter<File>,
}

impl AtomicFile {
    pub fn create(dest: &Path) -> anyhow::Result<AtomicFile> {
        if let Some(parent) = dest.parent().filter(|p| !p.as_os_str().is_empty() && !p.is_dir()) {
            anyhow::bail!("cannot create `{}`: the folder `{}` does not exist", dest.display(), parent.display());
        }
        let staged = Staged::new(dest);
        let file = File::create(&staged.tmp).with_context(|| format!("cannot create `{}`", staged.tmp.display()))?;
        Ok(AtomicFile { staged, writer: BufWriter::new(file) })
    }

    pub fn writer(&mut self) -> &mut BufWriter<File> {
        &mut self.writer
    }

    /// Flushes, syncs and renames the file to its final name.
    pub fn commit(self) -> anyhow::Result<()> {
        let AtomicFile { staged, writer } = self;
        let file = writer
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write `{}`", staged.tmp.display()))?;
        file.sync_all().ok();
        staged.commit()
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer.flush()
    }
}

/// Writes a whole small file (JSON, Markdown) atomically.
pub fn write_atomic(dest: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let mut f = AtomicFile::create(dest)?;
    f.write_all(bytes).with_context(|| format!("cannot write `{}`", dest.display()))?;
    f.commit()
}
