//! What a run will write, estimated before anything is solved: rows and
//! bytes of each table, checked against the free space where they go, so a
//! request that cannot fit is refused up front instead of filling a disk.

use std::path::Path;

use crate::error::InputError;
use crate::series::{human_bytes, samples_per_case, PARQUET_BYTES_PER_ROW};
use crate::study::Plan;

/// Bytes a row of `cases.parquet` takes (zstd): 84 B measured on
/// `bench_1m` (4 axis columns, every reduction column), plus 8 B per
/// further axis column.
fn case_row_bytes(plan: &Plan) -> f64 {
    84.0 + 8.0 * plan.columns.len().saturating_sub(4) as f64
}

/// Rows and estimated bytes of the tables a run of `cases` cases writes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    pub case_rows: u64,
    pub case_bytes: f64,
    pub series_rows: u64,
    pub series_bytes: f64,
}

impl Output {
    pub fn of(plan: &Plan, cases: u64) -> Output {
        let series_rows = plan.series_dt.map(|dt| samples_per_case(plan.sim.t_end, dt) as u64 * cases).unwrap_or(0);
        Output {
            case_rows: cases,
            case_bytes: cases as f64 * case_row_bytes(plan),
            series_rows,
            series_bytes: series_rows as f64 * PARQUET_BYTES_PER_ROW,
        }
    }

    /// Space the run needs while it runs: the tables, and the chunk parts
    /// (encoded as the tables, so as large) they are assembled from, with
    /// margin.
    pub fn peak_bytes(&self) -> f64 {
        3.0 * (self.case_bytes + self.series_bytes)
    }

    /// The lines `run --dry-run` prints.
    pub fn describe(&self) -> String {
        let mut s = format!("cases.parquet: {} rows, about {}\n", self.case_rows, human_bytes(self.case_bytes));
        if self.series_rows > 0 {
            s.push_str(&format!(
                "series.parquet: {} rows, about {}\n",
                self.series_rows,
                human_bytes(self.series_bytes)
            ));
        }
        s.push_str(&format!("while running, up to about {} with the chunk parts\n", human_bytes(self.peak_bytes())));
        s
    }
}

/// Free bytes on the filesystem holding `path` (or its nearest existing
/// parent); `None` where it cannot be told.
pub fn free_bytes(path: &Path) -> Option<f64> {
    let existing =
        path.ancestors().map(|p| if p.as_os_str().is_empty() { Path::new(".") } else { p }).find(|p| p.exists())?;
    statvfs_free(existing)
}

#[cfg(unix)]
fn statvfs_free(path: &Path) -> Option<f64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    // SAFETY: `c` is a valid NUL-terminated path and `st` a plain struct
    // that statvfs fills in.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (r == 0).then_some(st.f_bavail as f64 * st.f_frsize as f64)
}

#[cfg(not(unix))]
fn statvfs_free(_: &Path) -> Option<f64> {
    None
}

/// Refuses to write `bytes` where there is less free space.
pub fn check_free(bytes: f64, dest: &Path, what: &str) -> anyhow::Result<()> {
    match free_bytes(dest) {
        Some(free) if bytes > free => Err(InputError(format!(
            "{what} would take about {}, more than the {} free at `{}`: ask for less (a larger dt, fewer cases, no series) or write elsewhere",
            human_bytes(bytes),
            human_bytes(free),
            dest.display()
        ))
        .into()),
        _ => Ok(()),
    }
}

/// Refuses a run of `cases` cases whose tables cannot fit under `out_dir`.
pub fn check_space(plan: &Plan, cases: u64, out_dir: &Path) -> anyhow::Result<()> {
    let o = Output::of(plan, cases);
    check_free(
        o.peak_bytes(),
        out_dir,
        &format!(
            "the run ({} case rows{}, with its chunk parts)",
            o.case_rows,
            if o.series_rows > 0 { format!(" and {} series rows", o.series_rows) } else { String::new() }
        ),
    )
}
