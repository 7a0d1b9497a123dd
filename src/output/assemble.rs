//! A large table assembled from the row groups of other Parquet files (a
//! run's chunk parts, a merge's shard tables) in memory that does not grow
//! with the rows.
//!
//! polars' file writer keeps every page's write record (with its
//! statistics) and every row group's metadata until the footer is written:
//! about 60 kB a row group of a cases table, 14 bytes a case, so 140 MB at
//! 10 million cases. The assembler copies each source row group's column
//! chunks as they are and keeps only what the end of the file holds
//! anyway, encoded, in unnamed temporary files beside it: each row
//! group's footer entry (its offsets moved to their place in this file)
//! and its page indexes. The sources may be removed once appended.
//!
//! The layout is polars': `PAR1`, the row groups' column chunks, every
//! column index, every offset index, the footer (thrift compact
//! `FileMetaData`), its length, `PAR1`.

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;

use anyhow::{bail, Context};
use polars::prelude::DataFrame;
use polars_parquet_format::thrift::protocol::{
    TCompactInputProtocol, TCompactOutputProtocol, TFieldIdentifier, TListIdentifier, TOutputProtocol,
    TStructIdentifier, TType,
};
use polars_parquet_format::{ColumnChunk, ColumnIndex, FileMetaData, KeyValue, OffsetIndex, PageHeader, RowGroup};

use super::Staged;

const MAGIC: &[u8; 4] = b"PAR1";

/// Largest footer read from a source (a part has one row group; a shard
/// table a few thousand).
const MAX_FOOTER: u64 = 1 << 28;

fn thrift_error(what: &str) -> impl Fn(polars_parquet_format::thrift::Error) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("{what}: {e}")
}

/// A thrift reader over `bytes` that allocates, as it counts, at most eight
/// bytes an encoded byte: a hostile length cannot ask for more.
fn input(bytes: &[u8]) -> TCompactInputProtocol<&[u8]> {
    TCompactInputProtocol::new(bytes, bytes.len() * 8 + 4096)
}

/// The thrift `FileMetaData` of the Parquet file `path`.
pub fn footer(path: &Path) -> anyhow::Result<FileMetaData> {
    let mut f = File::open(path).with_context(|| format!("cannot open `{}`", path.display()))?;
    let len = f.metadata()?.len();
    if len < 12 {
        bail!("`{}` is not a Parquet file ({len} bytes)", path.display());
    }
    f.seek(SeekFrom::End(-8))?;
    let mut tail = [0u8; 8];
    f.read_exact(&mut tail)?;
    if &tail[4..] != MAGIC {
        bail!("`{}` is not a Parquet file (no PAR1 at its end)", path.display());
    }
    let n = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]) as u64;
    if n > len - 12 || n > MAX_FOOTER {
        bail!("`{}`: its footer of {n} bytes does not fit the file of {len}", path.display());
    }
    f.seek(SeekFrom::Start(len - 8 - n))?;
    let mut buf = vec![0u8; n as usize];
    f.read_exact(&mut buf)?;
    FileMetaData::read_from_in_protocol(&mut input(&buf))
        .map_err(|e| anyhow::anyhow!("`{}`: its footer cannot be read: {e}", path.display()))
}

/// Largest page a table of ours holds, uncompressed (polars writes pages
/// of about 1 MB).
const MAX_PAGE: i32 = 1 << 30;

/// Checks every page header of the Parquet file `path` against its row
/// group before a reader decodes it: counts that are negative or exceed
/// the row group's rows, and sizes past the column chunk, are refused
/// with an error naming the file. (polars' decoder trusts a page's count:
/// a negative one asks for 2⁶¹ bytes and aborts the process, which no
/// panic guard can catch.) One small read a page.
pub fn check_pages(path: &Path) -> anyhow::Result<()> {
    let meta = footer(path)?;
    let mut f = File::open(path).with_context(|| format!("cannot open `{}`", path.display()))?;
    let size = f.metadata()?.len();
    let bad = |what: String| anyhow::anyhow!("`{}` is not a table backlash can read: {what}", path.display());
    for (g, rg) in meta.row_groups.iter().enumerate() {
        let rows = rg.num_rows;
        if rows < 0 {
            return Err(bad(format!("row group {g} has {rows} rows")));
        }
        for c in &rg.columns {
            let (start, end) = pages(c, size).map_err(|e| bad(format!("row group {g}: {e}")))?;
            let mut at = start;
            while at < end {
                let want = (end - at).min(1 << 16) as usize;
                let mut buf = vec![0u8; want.min(512)];
                let (header, len) = loop {
                    f.seek(SeekFrom::Start(at))?;
                    f.read_exact(&mut buf)?;
                    let mut cur = std::io::Cursor::new(&buf[..]);
                    let mut p = TCompactInputProtocol::new(&mut cur, buf.len() * 8 + 4096);
                    match PageHeader::read_from_in_protocol(&mut p) {
                        Ok(h) => break (h, cur.position()),
                        Err(_) if buf.len() < want => buf = vec![0u8; (buf.len() * 8).min(want)],
                        Err(e) => {
                            return Err(bad(format!("row group {g}: a page header at byte {at} cannot be read: {e}")))
                        }
                    }
                };
                let counts = [
                    header.data_page_header.as_ref().map(|d| ("values", d.num_values)),
                    header.data_page_header_v2.as_ref().map(|d| ("values", d.num_values)),
                    header.data_page_header_v2.as_ref().map(|d| ("nulls", d.num_nulls)),
                    header.data_page_header_v2.as_ref().map(|d| ("rows", d.num_rows)),
                    header.dictionary_page_header.as_ref().map(|d| ("dictionary entries", d.num_values)),
                ];
                for (what, n) in counts.into_iter().flatten() {
                    if n < 0 || n as i64 > rows {
                        return Err(bad(format!("row group {g} of {rows} rows has a page of {n} {what}")));
                    }
                }
                if let Some(v2) = &header.data_page_header_v2 {
                    let levels = v2.definition_levels_byte_length as i64 + v2.repetition_levels_byte_length as i64;
                    if v2.definition_levels_byte_length < 0
                        || v2.repetition_levels_byte_length < 0
                        || levels > header.compressed_page_size as i64
                    {
                        return Err(bad(format!(
                            "row group {g}: a page's levels do not fit its {} bytes",
                            header.compressed_page_size
                        )));
                    }
                }
                let (u, z) = (header.uncompressed_page_size, header.compressed_page_size);
                if !(0..=MAX_PAGE).contains(&u) || z < 0 {
                    return Err(bad(format!("row group {g}: a page of {z} bytes ({u} uncompressed)")));
                }
                at += len + z as u64;
                if at > end {
                    return Err(bad(format!("row group {g}: a page runs past its column chunk (byte {at} of {end})")));
                }
            }
        }
    }
    Ok(())
}

/// Where a column chunk's pages start and end in a file of `size`
/// bytes. polars writes each chunk as its pages (dictionary page first),
/// `total_compressed_size` bytes with their headers, then a copy of the
/// chunk's metadata.
fn pages(c: &ColumnChunk, size: u64) -> anyhow::Result<(u64, u64)> {
    let m = c.meta_data.as_ref().context("a column chunk without metadata")?;
    let start = match m.dictionary_page_offset {
        Some(d) if d > 0 => d.min(m.data_page_offset),
        _ => m.data_page_offset,
    };
    let end = start.checked_add(m.total_compressed_size).unwrap_or(-1);
    if start < 4 || end < start || end as u64 > size {
        bail!("a column chunk's pages run from {start} to {end}, outside the file's {size} bytes");
    }
    Ok((start as u64, end as u64))
}

/// Reads `len` bytes at `offset` of `f`, a file of `size` bytes.
fn read_at(f: &mut File, offset: i64, len: i32, size: u64) -> anyhow::Result<Vec<u8>> {
    if offset < 0 || len < 0 || offset as u64 + len as u64 > size {
        bail!("a page index at {offset} ({len} bytes) outside the file of {size} bytes");
    }
    f.seek(SeekFrom::Start(offset as u64))?;
    let mut buf = vec![0u8; len as usize];
    f.read_exact(&mut buf)?;
    Ok(buf)
}

/// Bytes kept on disk until the end of the table, in an unnamed file
/// beside it (gone with its handle).
struct Spill {
    file: BufWriter<File>,
    len: u64,
}

impl Spill {
    fn new(dir: &Path) -> anyhow::Result<Spill> {
        let file = tempfile::tempfile_in(dir)
            .with_context(|| format!("cannot create a temporary file in `{}`", dir.display()))?;
        Ok(Spill { file: BufWriter::with_capacity(1 << 16, file), len: 0 })
    }

    fn write(&mut self, bytes: &[u8]) -> anyhow::Result<()> {
        self.file.write_all(bytes).context("cannot write a temporary file")?;
        self.len += bytes.len() as u64;
        Ok(())
    }

    /// The bytes written, to be read from the start.
    fn reader(self) -> anyhow::Result<std::io::BufReader<File>> {
        let mut f = self.file.into_inner().map_err(|e| e.into_error()).context("cannot write a temporary file")?;
        f.seek(SeekFrom::Start(0))?;
        Ok(std::io::BufReader::with_capacity(1 << 16, f))
    }
}

/// A writer that counts what passes through it.
struct Counted<'a, W: Write> {
    inner: &'a mut W,
    n: u64,
}

impl<W: Write> Write for Counted<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let k = self.inner.write(buf)?;
        self.n += k as u64;
        Ok(k)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// A table being assembled (under a temporary name until it is finished).
pub struct Assembler {
    staged: Staged,
    out: BufWriter<File>,
    /// Bytes written so far: where the next row group goes.
    offset: u64,
    /// Each row group's footer entry, encoded one after another, its page
    /// index offsets relative to the start of `column_indexes` and
    /// `offset_indexes`: on disk, so that memory does not grow with the
    /// row groups.
    groups: Spill,
    n_groups: usize,
    column_indexes: Spill,
    offset_indexes: Spill,
    /// A buffer for one encoding.
    scratch: Vec<u8>,
    rows: i64,
    /// The first source's footer without its row groups: the schema, the
    /// writer, the key-value metadata that ours update.
    template: Option<FileMetaData>,
    meta: Vec<(String, String)>,
}

impl Assembler {
    /// A table to be written at `dest`, with the key-value metadata `meta`
    /// (over that of its sources, whose other keys it keeps).
    pub fn create(dest: &Path, meta: Vec<(String, String)>) -> anyhow::Result<Assembler> {
        let staged = Staged::new(dest);
        let file = File::create(&staged.tmp).with_context(|| format!("cannot create `{}`", staged.tmp.display()))?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        out.write_all(MAGIC)?;
        let dir = staged.tmp.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let (groups, column_indexes, offset_indexes) = (Spill::new(dir)?, Spill::new(dir)?, Spill::new(dir)?);
        Ok(Assembler {
            staged,
            out,
            offset: 4,
            groups,
            n_groups: 0,
            column_indexes,
            offset_indexes,
            scratch: Vec::new(),
            rows: 0,
            template: None,
            meta,
        })
    }

    /// Appends every row group of `source` (of this table's schema) with
    /// rows. Returns the rows added.
    pub fn append(&mut self, source: &Path) -> anyhow::Result<u64> {
        self.append_where(source, |_, _| true)
    }

    /// Appends the row groups `g` of `source` for which `keep(g, number of
    /// row groups)` holds, each one's column chunks copied as they are;
    /// empty ones are skipped. Returns the rows added.
    pub fn append_where(&mut self, source: &Path, keep: impl Fn(usize, usize) -> bool) -> anyhow::Result<u64> {
        let mut meta = footer(source)?;
        let mut f = File::open(source).with_context(|| format!("cannot open `{}`", source.display()))?;
        let size = f.metadata()?.len();
        let bad = |e: anyhow::Error| e.context(format!("`{}`", source.display()));
        match &self.template {
            None => {
                let mut t = meta.clone();
                t.row_groups.clear();
                self.template = Some(t);
            }
            Some(t) => {
                if t.schema != meta.schema {
                    bail!("`{}` has another schema than the table it is appended to", source.display());
                }
            }
        }
        let n = meta.row_groups.len();
        let mut rows = 0u64;
        for (g, mut rg) in std::mem::take(&mut meta.row_groups).into_iter().enumerate() {
            if rg.num_rows <= 0 || !keep(g, n) {
                continue;
            }
            rg.file_offset = Some(self.offset as i64);
            for c in &mut rg.columns {
                // The pages as they are, then the chunk's metadata copy
                // with its offsets moved, as polars writes it.
                let (lo, hi) = pages(c, size).map_err(bad)?;
                f.seek(SeekFrom::Start(lo))?;
                let copied = std::io::copy(&mut (&mut f).take(hi - lo), &mut self.out).with_context(|| {
                    format!("cannot copy `{}` into `{}`", source.display(), self.staged.tmp.display())
                })?;
                if copied != hi - lo {
                    bail!("`{}` ended inside a row group", source.display());
                }
                let shift = self.offset as i64 - lo as i64;
                c.file_offset += shift;
                let m = c.meta_data.as_mut().expect("checked by `pages`");
                m.data_page_offset += shift;
                m.dictionary_page_offset = m.dictionary_page_offset.map(|x| x + shift);
                m.index_page_offset = m.index_page_offset.map(|x| x + shift);
                self.offset += hi - lo;
                let mut copy = Vec::new();
                m.write_to_out_protocol(&mut TCompactOutputProtocol::new(&mut copy))
                    .map_err(thrift_error("cannot encode a column chunk's metadata"))?;
                self.out.write_all(&copy)?;
                self.offset += copy.len() as u64;
                // The column index holds no offsets: kept as it is (checked
                // to be one).
                match (c.column_index_offset, c.column_index_length) {
                    (Some(o), Some(l)) => {
                        let bytes = read_at(&mut f, o, l, size).map_err(bad)?;
                        ColumnIndex::read_from_in_protocol(&mut input(&bytes))
                            .map_err(thrift_error("a column index cannot be read"))
                            .map_err(bad)?;
                        c.column_index_offset = Some(self.column_indexes.len as i64);
                        self.column_indexes.write(&bytes)?;
                    }
                    _ => (c.column_index_offset, c.column_index_length) = (None, None),
                }
                // The offset index's page locations move with the pages.
                match (c.offset_index_offset, c.offset_index_length) {
                    (Some(o), Some(l)) => {
                        let bytes = read_at(&mut f, o, l, size).map_err(bad)?;
                        let mut index = OffsetIndex::read_from_in_protocol(&mut input(&bytes))
                            .map_err(thrift_error("an offset index cannot be read"))
                            .map_err(bad)?;
                        for loc in &mut index.page_locations {
                            loc.offset += shift;
                        }
                        self.scratch.clear();
                        index
                            .write_to_out_protocol(&mut TCompactOutputProtocol::new(&mut self.scratch))
                            .map_err(thrift_error("cannot encode an offset index"))?;
                        c.offset_index_offset = Some(self.offset_indexes.len as i64);
                        c.offset_index_length = Some(self.scratch.len() as i32);
                        self.offset_indexes.write(&self.scratch)?;
                    }
                    _ => (c.offset_index_offset, c.offset_index_length) = (None, None),
                }
            }
            rg.ordinal = i16::try_from(self.n_groups).ok();
            self.scratch.clear();
            rg.write_to_out_protocol(&mut TCompactOutputProtocol::new(&mut self.scratch))
                .map_err(thrift_error("cannot encode a row group's metadata"))?;
            self.groups.write(&self.scratch)?;
            self.n_groups += 1;
            self.rows += rg.num_rows;
            rows += rg.num_rows as u64;
        }
        Ok(rows)
    }

    /// Rows appended so far.
    pub fn rows(&self) -> u64 {
        self.rows as u64
    }

    /// Writes the page indexes and the footer, syncs the file and moves it
    /// to its final name. Returns the rows. A table without a row group
    /// is written by polars from `empty`, a frame of its schema.
    pub fn finish(mut self, empty: DataFrame) -> anyhow::Result<u64> {
        let Some(template) = self.template.take().filter(|_| self.n_groups > 0) else {
            drop(self.out);
            let dest = self.staged.dest.clone();
            drop(self.staged);
            return super::parquet::TableWriter::create(&dest, self.meta)?.finish(empty);
        };
        let (column_start, offset_start) = (self.offset, self.offset + self.column_indexes.len);
        std::io::copy(&mut self.column_indexes.reader()?, &mut self.out).context("cannot copy the column indexes")?;
        std::io::copy(&mut self.offset_indexes.reader()?, &mut self.out).context("cannot copy the offset indexes")?;
        let mut groups = self.groups.reader()?;

        // The key-value metadata: the sources', ours over it.
        let mut kv = template.key_value_metadata.clone().unwrap_or_default();
        for (k, v) in &self.meta {
            match kv.iter_mut().find(|x| &x.key == k) {
                Some(x) => x.value = Some(v.clone()),
                None => kv.push(KeyValue { key: k.clone(), value: Some(v.clone()) }),
            }
        }
        // The footer, streamed into the file.
        let mut counted = Counted { inner: &mut self.out, n: 0 };
        {
            let e = thrift_error("cannot encode the footer");
            let o = &mut TCompactOutputProtocol::new(&mut counted);
            let field =
                |o: &mut TCompactOutputProtocol<&mut Counted<BufWriter<File>>>, name: &str, t: TType, id: i16| {
                    o.write_field_begin(&TFieldIdentifier::new(name, t, id)).map(|_| ())
                };
            o.write_struct_begin(&TStructIdentifier::new("FileMetaData")).map_err(&e)?;
            field(o, "version", TType::I32, 1).map_err(&e)?;
            o.write_i32(template.version).map_err(&e)?;
            field(o, "schema", TType::List, 2).map_err(&e)?;
            o.write_list_begin(&TListIdentifier::new(TType::Struct, template.schema.len() as u32)).map_err(&e)?;
            for s in &template.schema {
                s.write_to_out_protocol(o).map_err(&e)?;
            }
            o.write_list_end().map_err(&e)?;
            field(o, "num_rows", TType::I64, 3).map_err(&e)?;
            o.write_i64(self.rows).map_err(&e)?;
            // The row groups, one decoded at a time, their page indexes'
            // offsets now known.
            field(o, "row_groups", TType::List, 4).map_err(&e)?;
            o.write_list_begin(&TListIdentifier::new(TType::Struct, self.n_groups as u32)).map_err(&e)?;
            for _ in 0..self.n_groups {
                let mut rg = RowGroup::read_from_in_protocol(&mut TCompactInputProtocol::new(&mut groups, usize::MAX))
                    .map_err(thrift_error("cannot read back a row group's metadata"))?;
                for c in &mut rg.columns {
                    c.column_index_offset = c.column_index_offset.map(|x| x + column_start as i64);
                    c.offset_index_offset = c.offset_index_offset.map(|x| x + offset_start as i64);
                }
                rg.write_to_out_protocol(o).map_err(&e)?;
            }
            o.write_list_end().map_err(&e)?;
            field(o, "key_value_metadata", TType::List, 5).map_err(&e)?;
            o.write_list_begin(&TListIdentifier::new(TType::Struct, kv.len() as u32)).map_err(&e)?;
            for x in &kv {
                x.write_to_out_protocol(o).map_err(&e)?;
            }
            o.write_list_end().map_err(&e)?;
            if let Some(created_by) = &template.created_by {
                field(o, "created_by", TType::String, 6).map_err(&e)?;
                o.write_string(created_by).map_err(&e)?;
            }
            if let Some(orders) = &template.column_orders {
                field(o, "column_orders", TType::List, 7).map_err(&e)?;
                o.write_list_begin(&TListIdentifier::new(TType::Struct, orders.len() as u32)).map_err(&e)?;
                for x in orders {
                    x.write_to_out_protocol(o).map_err(&e)?;
                }
                o.write_list_end().map_err(&e)?;
            }
            o.write_field_stop().map_err(&e)?;
            o.write_struct_end().map_err(&e)?;
        }
        let n = u32::try_from(counted.n).context("a footer of more than 4 GB")?;
        self.out.write_all(&n.to_le_bytes())?;
        self.out.write_all(MAGIC)?;
        let file = self
            .out
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write `{}`", self.staged.tmp.display()))?;
        file.sync_all().with_context(|| format!("cannot sync `{}`", self.staged.tmp.display()))?;
        self.staged.commit()?;
        Ok(self.rows as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::parquet::{read, TableWriter};
    use polars::prelude::*;

    fn frame(from: i64, n: i64) -> DataFrame {
        let ids: Vec<u64> = (from..from + n).map(|i| i as u64).collect();
        let x: Vec<Option<f64>> =
            (from..from + n).map(|i| if i % 7 == 3 { None } else { Some(i as f64 * 0.1) }).collect();
        df!("case_id" => ids, "x" => x).unwrap()
    }

    fn write(path: &Path, frames: &[DataFrame], meta: &[(&str, &str)]) {
        let mut t =
            TableWriter::create(path, meta.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()).unwrap();
        for f in frames {
            t.write(f).unwrap();
        }
        t.finish(frames[0].clear()).unwrap();
    }

    #[test]
    fn a_table_assembled_from_one_file_is_that_file_byte_for_byte() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("a.parquet");
        write(&src, &[frame(0, 1000), frame(1000, 10), frame(1010, 5000)], &[("table", "cases"), ("k", "v")]);
        let dest = dir.path().join("b.parquet");
        let mut a = Assembler::create(&dest, vec![("table".into(), "cases".into())]).unwrap();
        assert_eq!(a.append(&src).unwrap(), 6010);
        assert_eq!(a.finish(frame(0, 0)).unwrap(), 6010);
        assert_eq!(std::fs::read(&src).unwrap(), std::fs::read(&dest).unwrap());
    }

    #[test]
    fn a_table_assembled_from_several_files_reads_as_their_rows_with_its_own_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let mut parts = Vec::new();
        for (i, n) in [(0, 300), (300, 1), (301, 4000)] {
            let p = dir.path().join(format!("part-{i}.parquet"));
            write(&p, &[frame(i, n)], &[("table", "part"), ("study", "s")]);
            parts.push(p);
        }
        let dest = dir.path().join("t.parquet");
        let mut a =
            Assembler::create(&dest, vec![("table".into(), "cases".into()), ("extra".into(), "1".into())]).unwrap();
        for p in &parts {
            a.append(p).unwrap();
            std::fs::remove_file(p).unwrap();
        }
        a.finish(frame(0, 0)).unwrap();
        let got = read(&dest).unwrap();
        assert!(got.equals_missing(&frame(0, 4301)));
        // The same rows written by polars in one go, row group by row group:
        // the same bytes.
        let whole = dir.path().join("whole.parquet");
        write(
            &whole,
            &[frame(0, 300), frame(300, 1), frame(301, 4000)],
            &[("table", "cases"), ("study", "s"), ("extra", "1")],
        );
        let (w, d) = (format!("{:?}", footer(&whole).unwrap()), format!("{:?}", footer(&dest).unwrap()));
        if let Some(i) = w.bytes().zip(d.bytes()).position(|(a, b)| a != b) {
            panic!(
                "footers differ: …{}… against …{}…",
                &w[i.saturating_sub(300)..(i + 100).min(w.len())],
                &d[i.saturating_sub(300)..(i + 100).min(d.len())]
            );
        }
        assert_eq!(std::fs::read(&whole).unwrap(), std::fs::read(&dest).unwrap());
    }

    #[test]
    fn selected_row_groups_and_an_empty_table() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("a.parquet");
        write(&src, &[frame(0, 10), frame(10, 10), frame(20, 10)], &[("table", "cases")]);
        let dest = dir.path().join("b.parquet");
        let mut a = Assembler::create(&dest, vec![]).unwrap();
        assert_eq!(a.append_where(&src, |g, n| g == 0 || g + 1 == n).unwrap(), 20);
        a.finish(frame(0, 0)).unwrap();
        let got = read(&dest).unwrap();
        let ids = crate::output::parquet::u64_column(&got, "case_id").unwrap();
        assert_eq!(ids, (0..10).chain(20..30).collect::<Vec<u64>>());
        let empty = dir.path().join("e.parquet");
        let a = Assembler::create(&empty, vec![("table".into(), "cases".into())]).unwrap();
        assert_eq!(a.finish(frame(0, 0)).unwrap(), 0);
        assert_eq!(read(&empty).unwrap().height(), 0);
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(left.len(), 3, "no temporary file is left: {left:?}");
    }

    #[test]
    fn a_source_that_is_not_parquet_or_of_another_schema_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.parquet");
        std::fs::write(&junk, b"PAR1 not really PAR1").unwrap();
        let dest = dir.path().join("b.parquet");
        let mut a = Assembler::create(&dest, vec![]).unwrap();
        assert!(a.append(&junk).is_err());
        let src = dir.path().join("a.parquet");
        write(&src, &[frame(0, 10)], &[]);
        a.append(&src).unwrap();
        let other = dir.path().join("o.parquet");
        let mut t = TableWriter::create(&other, vec![]).unwrap();
        let df = df!("y" => [1.0f64]).unwrap();
        t.write(&df).unwrap();
        t.finish(df.clear()).unwrap();
        let e = a.append(&other).unwrap_err().to_string();
        assert!(e.contains("another schema"), "{e}");
        drop(a);
        assert!(!dest.exists());
    }
}
