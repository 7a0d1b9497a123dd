//! The Parquet tables of a study run: `cases.parquet` (one row per case) and
//! `series.parquet` (long format), written in row groups as results arrive,
//! with the resolved study in the file-level key-value metadata.

use std::fs::File;
use std::path::Path;

use anyhow::Context as _;
use polars::prelude::{
    BatchedWriter, Column, CompatLevel, DataFrame, DataType, KeyValueMetadata, NamedFrom, NamedFromOwned,
    ParquetCompression, ParquetReader, ParquetWriter, SerReader, Series, StatisticsOptions,
};

use polars_parquet::parquet::page::CompressedPage;

use super::Staged;
use crate::gun::field::FieldValue;
use crate::reductions::Reductions;
use crate::study::ColumnDef;

/// Key-value metadata keys written on every table.
pub const META_STUDY: &str = "backlash.study";
pub const META_VERSION: &str = "backlash.version";
pub const META_VARIANTS: &str = "backlash.variants";
pub const META_TABLE: &str = "backlash.table";

/// One row of `cases.parquet`.
#[derive(Debug, Clone)]
pub struct CaseRow {
    pub id: u64,
    /// Values of the plan's axis columns.
    pub values: crate::study::plan::CaseValues,
    /// The reductions, or why the case failed.
    pub outcome: Result<Reductions, String>,
}

/// Sampled series of a batch of cases, long format.
#[derive(Debug, Clone, Default)]
pub struct SeriesRows {
    pub case_id: Vec<u64>,
    pub t: Vec<f64>,
    pub gamma: Vec<f64>,
    pub gamma_dot: Vec<f64>,
    /// The mean bore pressure (Pa) and the powders' burnt share (NaN after
    /// exit; ψ NaN without a charge).
    pub p: Vec<f64>,
    pub psi: Vec<f64>,
}

impl SeriesRows {
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    pub fn append(&mut self, other: &mut SeriesRows) {
        self.case_id.append(&mut other.case_id);
        self.t.append(&mut other.t);
        self.gamma.append(&mut other.gamma);
        self.gamma_dot.append(&mut other.gamma_dot);
        self.p.append(&mut other.p);
        self.psi.append(&mut other.psi);
    }
}

/// File-level metadata common to a run's tables.
#[derive(Debug, Clone)]
pub struct Metadata {
    pub study_json: String,
    pub variants_json: String,
}

impl Metadata {
    pub fn pairs(&self, table: &str) -> Vec<(String, String)> {
        vec![
            (META_STUDY.into(), self.study_json.clone()),
            (META_VERSION.into(), format!("backlash {}", env!("CARGO_PKG_VERSION"))),
            (META_VARIANTS.into(), self.variants_json.clone()),
            (META_TABLE.into(), table.into()),
        ]
    }
}

/// zstd's level 1: the tables come out as small as at its default level 3
/// (41.77 against 41.75 MB for 500 000 cases) for 1.5 k fewer instructions
/// a case (BENCHMARKS.md).
fn zstd_level() -> polars_parquet::write::ZstdLevel {
    polars_parquet::write::ZstdLevel::try_new(1).expect("zstd has a level 1")
}

/// Every table's compression: the writer's ([`TableWriter`]) and its pages'
/// ([`write_options`]), which must agree.
fn compression() -> ParquetCompression {
    ParquetCompression::Zstd(Some(zstd_level()))
}

/// The options of every table's pages: those the writer is started with
/// (see [`TableWriter`]), as polars' writer turns them into page options.
fn write_options() -> polars_parquet::write::WriteOptions {
    polars_parquet::write::WriteOptions {
        statistics: StatisticsOptions::default(),
        version: polars_parquet::write::Version::V1,
        compression: compression().into(),
        data_page_size: None,
    }
}

/// The pages of a `Float64` column, plainly encoded, as polars' writer
/// makes them with `options` but with their statistics computed here:
/// polars' min/max kernel for floats is a scalar fold (7 ns a value, 1.7 %
/// of `bench_1m`'s CPU); [`float_statistics`] gives the same values.
fn float64_pages(
    array: &dyn polars_arrow::array::Array,
    type_: &polars_parquet::write::ParquetType,
    options: polars_parquet::write::WriteOptions,
) -> polars::prelude::PolarsResult<Vec<polars_parquet::write::Page>> {
    use polars_arrow::array::PrimitiveArray;
    use polars_parquet::parquet::page::{DataPage, DataPageHeader};
    use polars_parquet::parquet::CowBuffer;
    use polars_parquet::write::{array_to_columns, Encoding, Page};
    let values: &PrimitiveArray<f64> = array.as_any().downcast_ref().expect("a Float64 array");
    let bare = polars_parquet::write::WriteOptions {
        statistics: StatisticsOptions {
            min_value: false,
            max_value: false,
            distinct_count: false,
            null_count: false,
            ..options.statistics
        },
        ..options
    };
    let mut pages = Vec::new();
    // Each page holds the next rows of the column (a long column is cut
    // into several); its statistics are those of its own rows.
    let mut first = 0;
    for leaf in array_to_columns(array, type_.clone(), bare, &[Encoding::Plain])? {
        for page in leaf {
            let page = match page? {
                Page::Data(mut p) if options.has_statistics() => {
                    let rows = p.num_rows.expect("a flat column's page counts its rows");
                    let stats = float_statistics(&values.clone().sliced(first, rows), &options.statistics);
                    first += rows;
                    let serialized = polars_parquet::parquet::statistics::PrimitiveStatistics::<f64> {
                        primitive_type: p.descriptor.primitive_type.clone(),
                        null_count: stats.null_count,
                        distinct_count: None,
                        min_value: stats.min,
                        max_value: stats.max,
                    }
                    .serialize();
                    let header = match p.header().clone() {
                        DataPageHeader::V1(mut h) => {
                            h.statistics = Some(serialized);
                            DataPageHeader::V1(h)
                        }
                        DataPageHeader::V2(mut h) => {
                            h.statistics = Some(serialized);
                            DataPageHeader::V2(h)
                        }
                    };
                    let buffer = std::mem::take(p.buffer_mut());
                    Page::Data(DataPage::new(header, CowBuffer::Owned(buffer), p.descriptor.clone(), rows))
                }
                other => other,
            };
            pages.push(page);
        }
    }
    Ok(pages)
}

/// A float page's statistics, as polars computes them.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FloatStatistics {
    null_count: Option<i64>,
    min: Option<f64>,
    max: Option<f64>,
}

/// The statistics of `values` that `options` asks for, exactly as polars'
/// writer gives them: over the valid values, the first NaN met (its bits
/// as they are) as both minimum and maximum when there is one, otherwise
/// the least and greatest value; then a zero minimum written as −0 and a
/// zero maximum as +0, as Parquet asks. None without a valid value.
fn float_statistics(values: &polars_arrow::array::PrimitiveArray<f64>, options: &StatisticsOptions) -> FloatStatistics {
    use polars_arrow::array::Array as _;
    let nulls = values.null_count();
    let (min, max) = if nulls == 0 {
        min_max(values.values())
    } else {
        // A page with failed cases: over its valid values, gathered.
        min_max(&values.non_null_values_iter().collect::<Vec<f64>>())
    };
    let norm = |x: f64, zero: f64| if x == 0.0 { zero } else { x };
    FloatStatistics {
        null_count: options.null_count.then_some(nulls as i64),
        min: min.filter(|_| options.min_value).map(|x| norm(x, -0.0)),
        max: max.filter(|_| options.max_value).map(|x| norm(x, 0.0)),
    }
}

/// The least and greatest of `xs` (the first NaN, if any, as both), in a
/// loop the compiler vectorises: eight running minima and maxima, and a
/// flag for a NaN, which is then looked up.
fn min_max(xs: &[f64]) -> (Option<f64>, Option<f64>) {
    if xs.is_empty() {
        return (None, None);
    }
    const W: usize = 8;
    let (mut lo, mut hi, mut nan) = ([f64::INFINITY; W], [f64::NEG_INFINITY; W], [false; W]);
    let blocks = xs.chunks_exact(W);
    let tail = blocks.remainder();
    for b in blocks {
        for i in 0..W {
            let x = b[i];
            lo[i] = if x < lo[i] { x } else { lo[i] };
            hi[i] = if x > hi[i] { x } else { hi[i] };
            nan[i] |= x.is_nan();
        }
    }
    for (i, &x) in tail.iter().enumerate() {
        lo[i] = if x < lo[i] { x } else { lo[i] };
        hi[i] = if x > hi[i] { x } else { hi[i] };
        nan[i] |= x.is_nan();
    }
    if nan.iter().any(|&n| n) {
        let first = *xs.iter().find(|x| x.is_nan()).expect("a NaN was seen");
        return (Some(first), Some(first));
    }
    let lo = lo.iter().fold(f64::INFINITY, |a, &x| if x < a { x } else { a });
    let hi = hi.iter().fold(f64::NEG_INFINITY, |a, &x| if x > a { x } else { a });
    (Some(lo), Some(hi))
}

/// The file under a [`TableWriter`], buffered: the Parquet writer writes
/// every page header, page and column chunk footer with a call of its own
/// (about one `write(2)` a case on a table of reductions, measured). The
/// buffer's last flush happens when the Parquet writer drops it; its error,
/// if any, is kept in `status` for [`TableWriter::finish`], so a table whose
/// end could not be written is never committed.
struct Sink {
    file: std::io::BufWriter<File>,
    status: std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>,
    /// Bytes taken since the kernel was last asked to start writing the
    /// file out ([`Sink::write_back`]).
    unsent: usize,
}

/// Bytes of a table between two requests to the kernel to start writing it
/// to disk.
const WRITE_BACK_EVERY: usize = 1 << 20;

impl Sink {
    fn new(file: File, status: std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>) -> Sink {
        Sink { file: std::io::BufWriter::with_capacity(SINK_BUFFER, file), status, unsent: 0 }
    }

    /// Every [`WRITE_BACK_EVERY`] bytes, asks Linux to start writing the
    /// file's dirty pages to disk, without waiting. A table was otherwise
    /// written out whole when it was closed and synced, with the workers
    /// done: 25 + 13 ms at the end of `bench_1m` (84 MB), 3 ms for
    /// `bench_50k` (4 MB); now 0.3 ms. Only a hint: the table is synced at
    /// its end as before.
    fn write_back(&mut self, n: usize) {
        self.unsent += n;
        if self.unsent < WRITE_BACK_EVERY {
            return;
        }
        self.unsent = 0;
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            // SAFETY: the descriptor is the open file's; the call reads no
            // memory of ours. Its result is a hint's and is ignored.
            unsafe {
                libc::sync_file_range(self.file.get_ref().as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE);
            }
        }
    }
}

impl std::io::Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.write_back(n);
        Ok(n)
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.file.write_all(buf)?;
        self.write_back(buf.len());
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Drop for Sink {
    fn drop(&mut self) {
        use std::io::Write as _;
        if let Err(e) = self.file.flush() {
            if let Ok(mut s) = self.status.lock() {
                s.get_or_insert(e);
            }
        }
    }
}

/// Bytes buffered between a table's writes to its file.
const SINK_BUFFER: usize = 1 << 20;

/// A Parquet table written batch by batch under a temporary name; on
/// [`TableWriter::finish`] it is synced to disk and renamed.
pub struct TableWriter {
    staged: Staged,
    writer: Option<BatchedWriter<Sink>>,
    /// The last flush's error of the writer's [`Sink`].
    sink_status: std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>,
    meta: Vec<(String, String)>,
    rows: u64,
}

impl TableWriter {
    pub fn create(dest: &Path, meta: Vec<(String, String)>) -> anyhow::Result<TableWriter> {
        let staged = Staged::new(dest);
        File::create(&staged.tmp).with_context(|| format!("cannot create `{}`", staged.tmp.display()))?;
        Ok(TableWriter { staged, writer: None, sink_status: Default::default(), meta, rows: 0 })
    }

    /// Appends `df` as one row group (a frame of one chunk, as this
    /// module's frames are; one row group per chunk otherwise).
    ///
    /// Encoded as polars' own batched writer encodes it, page by page, with
    /// the same options and to the same bytes, but that a float column goes
    /// straight to plain encoding. polars offers it to dictionary encoding
    /// first: it estimates the column's distinct values (a HyperLogLog over
    /// every value, then a count over its 16 384 registers) and then fails
    /// to cast floats to a dictionary, and writes them plainly after all. That
    /// was a fixed cost per float column and row group: 3 % of `bench_1m`'s
    /// CPU, 8 % of a one-case run (BENCHMARKS.md).
    pub fn write(&mut self, df: &DataFrame) -> anyhow::Result<()> {
        self.write_parallel(df, false)
    }

    /// [`TableWriter::write`]; with `parallel`, each column is encoded and
    /// compressed as a task of the current rayon pool: for a writer that
    /// would otherwise keep the run waiting, its workers being idle (a
    /// run's last chunks).
    pub fn write_parallel(&mut self, df: &DataFrame, parallel: bool) -> anyhow::Result<()> {
        use polars::prelude::{ArrowDataType, PolarsResult};
        use polars_parquet::write::{array_to_columns, compress, get_dtype_encoding, Encoding};
        use rayon::prelude::*;
        self.start(df)?;
        let what = || format!("cannot write `{}`", self.staged.tmp.display());
        let options = write_options();
        let w = self.writer.as_mut().expect("writer started");
        let fields = w.parquet_schema().fields().to_vec();
        for batch in df.iter_chunks(CompatLevel::newest(), false) {
            if batch.is_empty() {
                continue;
            }
            // A column's pages, compressed (a flat column is one leaf).
            let encode = |(array, type_): (&polars::prelude::ArrayRef, &polars_parquet::write::ParquetType)| {
                let mut pages = Vec::new();
                if array.dtype() == &ArrowDataType::Float64 {
                    for page in float64_pages(array.as_ref(), type_, options)? {
                        pages.push(compress(page, Vec::new(), options.compression)?);
                    }
                    return PolarsResult::Ok(pages);
                }
                let encoding = match array.dtype() {
                    ArrowDataType::Float32 => vec![Encoding::Plain],
                    other => get_dtype_encoding(other),
                };
                for leaf in array_to_columns(array, type_.clone(), options, &encoding)? {
                    for page in leaf {
                        pages.push(compress(page?, Vec::new(), options.compression)?);
                    }
                }
                PolarsResult::Ok(pages)
            };
            let columns: PolarsResult<Vec<Vec<CompressedPage>>> = if parallel {
                batch.columns().par_iter().zip(fields.par_iter()).map(encode).collect()
            } else {
                batch.columns().iter().zip(&fields).map(encode).collect()
            };
            let columns = columns.with_context(what)?;
            w.write_row_group(batch.len() as u64, &columns).with_context(what)?;
        }
        self.rows += df.height() as u64;
        Ok(())
    }

    fn start(&mut self, df: &DataFrame) -> anyhow::Result<()> {
        if self.writer.is_none() {
            let file = File::create(&self.staged.tmp)
                .with_context(|| format!("cannot create `{}`", self.staged.tmp.display()))?;
            let sink = Sink::new(file, self.sink_status.clone());
            let w = ParquetWriter::new(sink)
                .with_compression(compression())
                .with_statistics(StatisticsOptions::default())
                .with_key_value_metadata(Some(KeyValueMetadata::from_static(self.meta.clone())))
                .set_parallel(false)
                .batched(df.schema())
                .context("cannot start the Parquet writer")?;
            self.writer = Some(w);
        }
        Ok(())
    }

    /// Writes the footer, syncs the file and moves the table to its final
    /// name. A table that received no batch is written with `empty` as its
    /// only (empty) batch.
    pub fn finish(mut self, empty: DataFrame) -> anyhow::Result<u64> {
        if self.writer.is_none() {
            self.write(&empty)?;
        }
        let w = self.writer.take().expect("writer started");
        w.finish().with_context(|| format!("cannot finish `{}`", self.staged.tmp.display()))?;
        drop(w);
        if let Some(e) = self.sink_status.lock().ok().and_then(|mut s| s.take()) {
            return Err(anyhow::Error::new(e).context(format!("cannot write `{}`", self.staged.tmp.display())));
        }
        File::open(&self.staged.tmp)
            .and_then(|f| f.sync_all())
            .with_context(|| format!("cannot sync `{}`", self.staged.tmp.display()))?;
        self.staged.commit()?;
        Ok(self.rows)
    }
}

/// The row groups of a Parquet table, read one at a time (memory bounded by
/// the largest row group, not the table).
pub struct RowGroups {
    path: std::path::PathBuf,
    metadata: polars::prelude::FileMetadataRef,
}

impl RowGroups {
    pub fn open(path: &Path) -> anyhow::Result<RowGroups> {
        let file = File::open(path).with_context(|| format!("cannot open `{}`", path.display()))?;
        check_pages(path)?;
        let metadata = guarded(path, || {
            let mut reader = ParquetReader::new(file);
            Ok(reader.get_metadata().with_context(|| format!("cannot read `{}` as Parquet", path.display()))?.clone())
        })?;
        Ok(RowGroups { path: path.to_path_buf(), metadata })
    }

    /// Rows in the whole table.
    pub fn rows(&self) -> u64 {
        self.metadata.num_rows as u64
    }

    /// Row groups in the table.
    pub fn len(&self) -> usize {
        self.metadata.row_groups.len()
    }

    pub fn is_empty(&self) -> bool {
        self.metadata.row_groups.is_empty()
    }

    /// Row group `i`, decoded.
    pub fn read(&self, i: usize) -> anyhow::Result<DataFrame> {
        let offset: usize = self.metadata.row_groups[..i].iter().map(|rg| rg.num_rows()).sum();
        let len = self.metadata.row_groups[i].num_rows();
        let file = File::open(&self.path).with_context(|| format!("cannot open `{}`", self.path.display()))?;
        guarded(&self.path, || {
            let mut reader = ParquetReader::new(file);
            reader.set_metadata(self.metadata.clone());
            reader
                .with_slice(Some((offset, len)))
                .finish()
                .with_context(|| format!("cannot read `{}` as Parquet", self.path.display()))
        })
    }
}

/// The empty cases table of a plan's columns (a table with no rows still
/// has its schema).
pub fn empty_cases(columns: &[ColumnDef]) -> anyhow::Result<DataFrame> {
    cases_frame(columns, &[])
}

/// The empty series table.
pub fn empty_series() -> anyhow::Result<DataFrame> {
    series_frame(&SeriesRows::default())
}

/// `case_id, t, gamma, gamma_dot, p, psi` of a batch of series rows.
pub fn series_frame(r: &SeriesRows) -> anyhow::Result<DataFrame> {
    let cols = vec![
        Column::new("case_id".into(), &r.case_id),
        Column::new("t".into(), &r.t),
        Column::new("gamma".into(), &r.gamma),
        Column::new("gamma_dot".into(), &r.gamma_dot),
        Column::new("p".into(), &r.p),
        Column::new("psi".into(), &r.psi),
    ];
    Ok(DataFrame::new(r.len(), cols)?)
}

/// The cases table of a batch: `case_id`, the axis columns, `status`,
/// `error`, then every reduction (null for failed cases).
pub fn cases_frame(axis_columns: &[ColumnDef], rows: &[CaseRow]) -> anyhow::Result<DataFrame> {
    let n = rows.len();
    let mut cols = Vec::with_capacity(3 + axis_columns.len() + Reductions::COLUMNS.len());
    // Columns of plain values are handed to polars as they are
    // (`Series::new` would copy them).
    cols.push(owned("case_id", rows.iter().map(|r| r.id).collect::<Vec<u64>>()));
    for (j, c) in axis_columns.iter().enumerate() {
        let col = if c.index {
            let v: Vec<u32> = rows
                .iter()
                .map(|r| match &r.values[j] {
                    FieldValue::Num(x) => *x as u32,
                    FieldValue::Str(_) => u32::MAX,
                })
                .collect();
            owned(&c.name, v)
        } else if c.is_sign() {
            let v: Vec<i8> = rows
                .iter()
                .map(|r| match &r.values[j] {
                    FieldValue::Num(x) => x.signum() as i8,
                    FieldValue::Str(_) => 0,
                })
                .collect();
            owned(&c.name, v)
        } else if c.numeric {
            let v: Vec<f64> = rows
                .iter()
                .map(|r| match &r.values[j] {
                    FieldValue::Num(x) => *x,
                    FieldValue::Str(_) => f64::NAN,
                })
                .collect();
            owned(&c.name, v)
        } else {
            let v: Vec<String> = rows
                .iter()
                .map(|r| match &r.values[j] {
                    FieldValue::Str(s) => s.clone(),
                    FieldValue::Num(x) => x.to_string(),
                })
                .collect();
            Column::new(c.name.as_str().into(), v)
        };
        cols.push(col);
    }
    cols.push(Column::new(
        "status".into(),
        rows.iter().map(|r| if r.outcome.is_ok() { "ok" } else { "failed" }).collect::<Vec<&str>>(),
    ));
    cols.push(Column::new(
        "error".into(),
        rows.iter().map(|r| r.outcome.as_ref().err().map(String::as_str)).collect::<Vec<Option<&str>>>(),
    ));
    // Without failed cases the columns have no nulls: built from plain
    // values (polars' option builder costs several times more per value),
    // the same table. Each row's values are taken once, not once a column
    // (a failed case's are placeholders, written as nulls).
    let all_ok = rows.iter().all(|r| r.outcome.is_ok());
    // Each column allocated whole (`vec![v; n]` would clone an empty `v`
    // without its capacity, and every column but one grow by copying).
    let mut values: Vec<Vec<f64>> = (0..Reductions::COLUMNS.len()).map(|_| Vec::with_capacity(n)).collect();
    for r in rows {
        match &r.outcome {
            Ok(x) => values.iter_mut().zip(x.floats()).for_each(|(col, v)| col.push(v)),
            Err(_) => values.iter_mut().for_each(|col| col.push(f64::NAN)),
        }
    }
    for (k, name) in Reductions::COLUMNS.iter().enumerate() {
        let col = if *name == "initial_direction" {
            let v = rows.iter().map(|r| r.outcome.as_ref().ok().map(|x| x.initial_direction));
            optional_column(name, all_ok, v)
        } else if *name == "gear_engagements" {
            let v = rows.iter().map(|r| r.outcome.as_ref().ok().map(|x| x.gear_engagements));
            optional_column(name, all_ok, v)
        } else if all_ok {
            owned(name, std::mem::take(&mut values[k]))
        } else {
            let v = std::mem::take(&mut values[k]).into_iter().zip(rows).map(|(v, r)| r.outcome.is_ok().then_some(v));
            optional_column(name, all_ok, v)
        };
        cols.push(col);
    }
    Ok(DataFrame::new(n, cols)?)
}

/// A column that takes `values` as its buffer.
fn owned<T>(name: &str, values: Vec<T>) -> Column
where
    Series: NamedFromOwned<Vec<T>>,
{
    Series::from_vec(name.into(), values).into()
}

/// A column of optional values; `none_missing` says that every value is
/// present.
fn optional_column<T>(name: &str, none_missing: bool, values: impl Iterator<Item = Option<T>>) -> Column
where
    Series: NamedFrom<Vec<T>, [T]> + NamedFrom<Vec<Option<T>>, [Option<T>]>,
{
    if none_missing {
        let v: Vec<T> = values.map(|x| x.expect("no value is missing")).collect();
        Series::new(name.into(), v).into()
    } else {
        let v: Vec<Option<T>> = values.collect();
        Series::new(name.into(), v).into()
    }
}

/// A column of axis values: f64 when all are numbers, else names.
pub fn value_column(name: &str, values: Vec<&FieldValue>) -> Column {
    if values.iter().all(|v| matches!(v, FieldValue::Num(_))) {
        let xs: Vec<f64> = values
            .iter()
            .map(|v| match v {
                FieldValue::Num(x) => *x,
                FieldValue::Str(_) => f64::NAN,
            })
            .collect();
        Column::new(name.into(), xs)
    } else {
        Column::new(name.into(), values.iter().map(|v| v.to_string().trim_matches('"').to_string()).collect::<Vec<_>>())
    }
}

/// The tables made from a study's cases or plan by the commands that add
/// tables beside it (rank, stats, sensitivity, boundary).
pub const DERIVED_TABLES: [&str; 5] =
    ["ranking.parquet", "stats.parquet", "sensitivity.parquet", "sensitivity_s2.parquet", "boundary.parquet"];

/// The hash of the resolved study a table was made from (SHA-256 of its
/// `backlash.study` metadata, as `study::Plan::hash`), if it records one.
pub fn study_hash(path: &Path) -> Option<String> {
    use sha2::{Digest, Sha256};
    let meta = read_metadata(path).ok()?;
    let (_, study) = meta.iter().find(|(k, _)| k == META_STUDY)?;
    Some(Sha256::digest(study.as_bytes()).iter().map(|b| format!("{b:02x}")).collect())
}

/// Whether the derived table `name` beside `dir/cases.parquet` was made from
/// the same study as the cases; a warning to print when it was not.
pub fn stale_derived(dir: &Path, name: &str) -> Option<String> {
    let (mine, cases) = (study_hash(&dir.join(name)), study_hash(&dir.join("cases.parquet")));
    match (mine, cases) {
        (Some(a), Some(b)) if a != b => Some(format!(
            "`{}` was made from another run of the study than its cases.parquet (the study changed since): \
             not drawn; make it again (`backlash {}`)",
            dir.join(name).display(),
            if name.starts_with("boundary") { "boundary" } else { "rank" }
        )),
        _ => None,
    }
}

/// The file-level metadata of `cases.parquet` for a table derived from it
/// (`table` names it), plus `extra` pairs.
pub fn derived_metadata(
    cases: &Path,
    table: &str,
    extra: Vec<(String, String)>,
) -> anyhow::Result<Vec<(String, String)>> {
    let mut meta: Vec<(String, String)> =
        read_metadata(cases)?.into_iter().filter(|(k, _)| k.starts_with("backlash.") && k != META_TABLE).collect();
    meta.push((META_TABLE.into(), table.into()));
    meta.extend(extra);
    Ok(meta)
}

/// An axis column read back: names for string columns, numbers otherwise.
pub fn axis_column(df: &DataFrame, name: &str) -> anyhow::Result<Vec<FieldValue>> {
    let s = df.column(name).with_context(|| format!("the table has no column `{name}`"))?.as_materialized_series();
    Ok(if s.dtype() == &DataType::String {
        s.str()?.iter().map(|v| FieldValue::Str(v.unwrap_or("").to_string())).collect()
    } else {
        s.cast(&DataType::Float64)?.f64()?.iter().map(|v| FieldValue::Num(v.unwrap_or(f64::NAN))).collect()
    })
}

/// A numeric column read back as f64 (nulls as `None`).
pub fn f64_column(df: &DataFrame, name: &str) -> anyhow::Result<Vec<Option<f64>>> {
    let s = df.column(name).with_context(|| format!("the table has no column `{name}`"))?;
    Ok(s.as_materialized_series().cast(&DataType::Float64)?.f64()?.iter().collect())
}

/// An integer column read back as u64 (`case_id`).
pub fn u64_column(df: &DataFrame, name: &str) -> anyhow::Result<Vec<u64>> {
    let s = df.column(name).with_context(|| format!("the table has no column `{name}`"))?;
    Ok(s.as_materialized_series().cast(&DataType::UInt64)?.u64()?.iter().map(|v| v.unwrap_or(0)).collect())
}

/// `case_id` and whether each case's `status` is ok.
pub fn ids_and_status(df: &DataFrame) -> anyhow::Result<(Vec<u64>, Vec<bool>)> {
    let ok = df.column("status")?.as_materialized_series().str()?.iter().map(|s| s == Some("ok")).collect();
    Ok((u64_column(df, "case_id")?, ok))
}

/// Reads a Parquet table whole.
pub fn read(path: &Path) -> anyhow::Result<DataFrame> {
    let file = File::open(path).with_context(|| format!("cannot open `{}`", path.display()))?;
    check_pages(path)?;
    guarded(path, || {
        ParquetReader::new(file).finish().with_context(|| format!("cannot read `{}` as Parquet", path.display()))
    })
}

/// [`super::assemble::check_pages`] before a table is decoded: a hostile
/// page count is an error, not an abort.
fn check_pages(path: &Path) -> anyhow::Result<()> {
    super::assemble::check_pages(path).with_context(|| format!("cannot read `{}` as Parquet", path.display()))
}

/// The file-level key-value metadata of a Parquet table.
pub fn read_metadata(path: &Path) -> anyhow::Result<Vec<(String, String)>> {
    let file = File::open(path).with_context(|| format!("cannot open `{}`", path.display()))?;
    guarded(path, || {
        let mut reader = ParquetReader::new(file);
        let md = reader.get_metadata().with_context(|| format!("cannot read `{}` as Parquet", path.display()))?;
        Ok(md
            .key_value_metadata()
            .as_ref()
            .map(|kv| kv.iter().map(|k| (k.key.clone(), k.value.clone().unwrap_or_default())).collect())
            .unwrap_or_default())
    })
}

/// Reads of a table by polars in progress: a panic of polars' meanwhile is
/// a corrupt file's (see [`guarded`]).
static GUARDED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Runs `read`, a read of the table `path` by polars, turning a panic into
/// an error. polars' Parquet reader trusts a file's metadata and pages: a
/// corrupt or hostile table (a bad offset, a page shorter than it says)
/// makes it index out of bounds, and it panics rather than failing. Found
/// by fuzzing (`fuzz/`, target `parquet`); the inputs are in
/// `tests/data/fuzz/parquet/`.
pub fn guarded<T>(path: &Path, read: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    use std::sync::atomic::Ordering;
    install_panic_filter();
    GUARDED.fetch_add(1, Ordering::SeqCst);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(read));
    GUARDED.fetch_sub(1, Ordering::SeqCst);
    r.unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| panic.downcast_ref::<&str>().copied())
            .unwrap_or("no reason given");
        Err(anyhow::anyhow!(
            "`{}` is not a readable Parquet table: it is corrupt ({why}); make it again with the command that wrote it",
            path.display()
        ))
    })
}

/// Keeps a panic of polars' code during a [`guarded`] read off stderr (it
/// becomes that read's error); every other panic goes to the hook there
/// was before. Installed once, by the first guarded read.
pub fn install_panic_filter() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let before = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let in_polars = info.location().is_some_and(|l| l.file().contains("/polars"));
            if !(in_polars && GUARDED.load(std::sync::atomic::Ordering::SeqCst) > 0) {
                before(info);
            }
        }));
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bytes polars' own batched writer gives a frame.
    fn written_by_polars(df: &DataFrame, path: &Path) -> Vec<u8> {
        let sink = File::create(path).unwrap();
        let mut w = ParquetWriter::new(sink)
            .with_compression(compression())
            .with_statistics(StatisticsOptions::default())
            .set_parallel(false)
            .batched(df.schema())
            .unwrap();
        w.write_batch(df).unwrap();
        w.finish().unwrap();
        std::fs::read(path).unwrap()
    }

    #[test]
    fn tables_are_the_bytes_polars_writes_and_read_back_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let n = 5000;
        // Floats of three values and of all different ones (NaN among them),
        // integers, strings: every kind of column the tables have.
        let k: Vec<f64> = (0..n).map(|i| [1.2e7, 1.8e7, 2.4e7][i % 3]).collect();
        let g: Vec<f64> = (0..n).map(|i| if i % 7 == 0 { f64::NAN } else { (i as f64).sin() * 1e-3 }).collect();
        let id: Vec<u64> = (0..n as u64).collect();
        let pos: Vec<u32> = (0..n as u32).map(|i| i % 4).collect();
        let status: Vec<&str> = (0..n).map(|i| if i % 11 == 0 { "failed" } else { "ok" }).collect();
        // Floats whose statistics are computed here, not by polars: nulls,
        // zeros of both signs, infinities, a NaN with other bits first.
        let opt: Vec<Option<f64>> =
            (0..n).map(|i| if i % 5 == 0 { None } else { Some([-0.0, 0.0, 3.5, -2.0][i % 4]) }).collect();
        let zeros: Vec<f64> = (0..n).map(|i| [0.0, -0.0, 0.0][i % 3]).collect();
        let odd_nan = f64::from_bits(0xfff8_0000_0000_0001);
        let nan_first: Vec<f64> = (0..n).map(|i| if i == 0 { odd_nan } else { i as f64 }).collect();
        let inf: Vec<f64> = (0..n).map(|i| [f64::INFINITY, -1.0, f64::NEG_INFINITY][i % 3]).collect();
        let none: Vec<Option<f64>> = vec![None; n];
        let cols = vec![
            Column::new("case_id".into(), &id),
            Column::new("k".into(), &k),
            Column::new("k_index".into(), &pos),
            Column::new("status".into(), &status),
            Column::new("gamma_max".into(), &g),
            Column::new("opt".into(), &opt),
            Column::new("zeros".into(), &zeros),
            Column::new("nan_first".into(), &nan_first),
            Column::new("inf".into(), &inf),
            Column::new("none".into(), &none),
        ];
        let df = DataFrame::new(n, cols).unwrap();
        let mut t = TableWriter::create(&path, vec![]).unwrap();
        t.write(&df).unwrap();
        assert_eq!(t.finish(df.clear()).unwrap(), n as u64);
        assert!(read(&path).unwrap().equals_missing(&df));
        let polars = written_by_polars(&df, &dir.path().join("p.parquet"));
        assert!(std::fs::read(&path).unwrap() == polars, "the same bytes as polars' writer");
        // Column by column on a pool of workers: the same bytes again.
        let par = dir.path().join("par.parquet");
        let mut t = TableWriter::create(&par, vec![]).unwrap();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        pool.install(|| t.write_parallel(&df, true)).unwrap();
        t.finish(df.clear()).unwrap();
        assert!(std::fs::read(&par).unwrap() == polars, "the same bytes encoded in parallel");
    }

    #[test]
    fn a_long_float_column_has_each_page_s_own_statistics() {
        // 300 000 floats are cut into several pages; the NaN and the least
        // value lie in the last, a null in the first.
        let dir = tempfile::tempdir().unwrap();
        let n = 300_000;
        let x: Vec<f64> = (0..n).map(|i| if i == 250_000 { f64::NAN } else { (i as f64).cos() }).collect();
        let y: Vec<Option<f64>> = (0..n).map(|i| if i == 3 { None } else { Some(-(i as f64)) }).collect();
        let df = DataFrame::new(n, vec![Column::new("x".into(), &x), Column::new("y".into(), &y)]).unwrap();
        let path = dir.path().join("t.parquet");
        let mut t = TableWriter::create(&path, vec![]).unwrap();
        t.write(&df).unwrap();
        t.finish(df.clear()).unwrap();
        let polars = written_by_polars(&df, &dir.path().join("p.parquet"));
        let ours = std::fs::read(&path).unwrap();
        // The pages of the first column, as its offset index lists them.
        let c = &crate::output::assemble::footer(&path).unwrap().row_groups[0].columns[0];
        let (at, len) = (c.offset_index_offset.unwrap() as usize, c.offset_index_length.unwrap() as usize);
        let bytes = &ours[at..at + len];
        let mut p = polars_parquet_format::thrift::protocol::TCompactInputProtocol::new(bytes, usize::MAX);
        let pages = polars_parquet_format::OffsetIndex::read_from_in_protocol(&mut p).unwrap().page_locations.len();
        assert!(pages > 1, "the column is cut into pages ({pages})");
        assert!(ours == polars, "the same bytes as polars' writer");
    }

    #[test]
    fn float_minima_and_maxima_are_polars_fold_s() {
        // Every length up to three blocks of the vectorised loop, a NaN or
        // a zero at every position.
        let fold = |xs: &[f64]| {
            xs.iter().copied().map(|x| (x, x)).reduce(|(lo, hi), (x, _)| {
                (if lo < x || lo.is_nan() { lo } else { x }, if hi > x || hi.is_nan() { hi } else { x })
            })
        };
        for n in 0..27 {
            for special in [None, Some(f64::NAN), Some(f64::from_bits(0x7ff0_0000_0000_0042)), Some(-0.0)] {
                for at in 0..n.max(1) {
                    let mut xs: Vec<f64> = (0..n).map(|i| ((i * 7919) % 23) as f64 - 11.0).collect();
                    if let (Some(s), true) = (special, at < n) {
                        xs[at] = s;
                        // Another NaN after the first: the first one's bits count.
                        if s.is_nan() && at + 1 < n {
                            xs[n - 1] = f64::from_bits(0xfff8_0000_0000_0007);
                        }
                    }
                    let want = fold(&xs);
                    let got = min_max(&xs);
                    let bits = |x: Option<f64>| x.map(f64::to_bits);
                    match want {
                        None => assert_eq!(got, (None, None)),
                        Some((lo, hi)) if lo.is_nan() => {
                            assert_eq!((bits(got.0), bits(got.1)), (Some(lo.to_bits()), Some(hi.to_bits())))
                        }
                        // Zeros of either sign are written as −0 and +0.
                        Some((lo, hi)) => assert_eq!(got, (Some(lo), Some(hi)), "{xs:?}"),
                    }
                }
            }
        }
    }
}
