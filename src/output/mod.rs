//! Result files and printed tables. Every file is written under a temporary
//! name beside its destination and renamed only when complete, so an
//! interrupted or failed run never leaves a truncated file under the final
//! name.

pub mod csv;
pub mod text;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;

/// A file being written; it appears under its final name on [`commit`].
///
/// [`commit`]: AtomicFile::commit
pub struct AtomicFile {
    tmp: PathBuf,
    dest: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    pub fn create(dest: &Path) -> anyhow::Result<AtomicFile> {
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let tmp = dest.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        let file =
            File::create(&tmp).with_context(|| format!("cannot create `{}`", tmp.display()))?;
        Ok(AtomicFile {
            tmp,
            dest: dest.to_path_buf(),
            writer: Some(BufWriter::new(file)),
        })
    }

    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer.as_mut().expect("file is open until commit")
    }

    /// Flushes, syncs and renames the file to its final name.
    pub fn commit(mut self) -> anyhow::Result<()> {
        let w = self.writer.take().expect("file is open until commit");
        let file = w
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write `{}`", self.tmp.display()))?;
        file.sync_all().ok();
        std::fs::rename(&self.tmp, &self.dest).with_context(|| {
            format!(
                "cannot rename `{}` to `{}`",
                self.tmp.display(),
                self.dest.display()
            )
        })
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // Not committed: remove the partial file.
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer().flush()
    }
}
