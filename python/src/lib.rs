//! `backlash._backlash`: the engine's commands, run in-process, and its
//! tables handed to Python through the Arrow C stream interface.
//!
//! The Python package (`python/backlash/`) builds each call's command line
//! from its keyword arguments and runs it here: the numbers are the CLI's
//! by construction. A command runs on a thread of its own while the calling
//! thread waits without the GIL, in short slices, checking for signals
//! (Ctrl-C cancels a `run`, which leaves its folder resumable) and
//! reporting progress between them.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use polars::prelude::{CompatLevel, DataFrame, SchemaExt};
use polars_arrow::array::{Array, StructArray};
use polars_arrow::datatypes::{ArrowDataType, Field};
use pyo3::exceptions::{PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyCapsule, PyDict};

use backlash::runner::{Cancelled, Control};
use backlash::solve::Simulation;

/// How often the waiting thread checks for signals and reports progress.
const SLICE: Duration = Duration::from_millis(50);

/// The Python exception for an engine error: `InputError` (with the field
/// it names) for bad input, `BacklashError` otherwise.
fn to_py(py: Python<'_>, e: anyhow::Error) -> PyErr {
    let message = format!("{e:#}");
    let raised = (|| -> PyResult<PyErr> {
        let errors = py.import("backlash._errors")?;
        let err = if backlash::cli::is_input_error(&e) {
            let field = backlash::cli::input_field(&e).unwrap_or_default();
            errors.getattr("InputError")?.call1((message.clone(), field))?
        } else {
            errors.getattr("BacklashError")?.call1((message.clone(),))?
        };
        Ok(PyErr::from_value(err))
    })();
    raised.unwrap_or_else(|_| PyValueError::new_err(message))
}

/// The error a failed case raises.
fn case_failed(py: Python<'_>, printed: &str) -> PyErr {
    let message = format!("a case failed (the CLI's exit code 3): {}", printed.trim());
    (|| -> PyResult<PyErr> {
        let errors = py.import("backlash._errors")?;
        Ok(PyErr::from_value(errors.getattr("CaseFailed")?.call1((message.clone(),))?))
    })()
    .unwrap_or_else(|_| PyValueError::new_err(message))
}

/// The process that first used polars' thread pool (0: none yet). polars
/// starts one pool per process, whose threads a `fork()` does not copy: a
/// child forked after the parent read or wrote a table would wait on them
/// for ever. Such a child is refused with an error instead (the commands
/// that never touch a table, `simulate` and `gun`, still run there).
static POOL_OWNER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// Refuses a command that uses polars in a child forked from a process that
/// had used it; otherwise records this process as the user.
fn check_fork(py: Python<'_>) -> PyResult<()> {
    use std::sync::atomic::Ordering;
    let me = std::process::id();
    match POOL_OWNER.compare_exchange(0, me, Ordering::SeqCst, Ordering::SeqCst) {
        Ok(_) => Ok(()),
        Err(owner) if owner == me => Ok(()),
        Err(owner) => Err(backlash_error(
            py,
            format!(
                "this process was forked from process {owner} after that one used backlash's tables, whose \
                 worker threads fork() does not copy: start the workers with \
                 multiprocessing.get_context(\"spawn\") (or \"forkserver\"), or fork them before the parent \
                 runs a study or reads a table (simulate() and gun() work in any process)"
            ),
        )),
    }
}

/// A `BacklashError` with `message`.
fn backlash_error(py: Python<'_>, message: String) -> PyErr {
    (|| -> PyResult<PyErr> {
        let errors = py.import("backlash._errors")?;
        Ok(PyErr::from_value(errors.getattr("BacklashError")?.call1((message.clone(),))?))
    })()
    .unwrap_or_else(|_| PyValueError::new_err(message))
}

/// Runs a command of the command line in-process (`argv` without the
/// program's name) and returns what it printed. `progress(done)` is called
/// with a `run`'s cases solved so far; Ctrl-C cancels the command and
/// raises `KeyboardInterrupt`. `allow_case_failure`: a failed case is not
/// an error (a study with failed cases is a result).
#[pyfunction]
#[pyo3(signature = (argv, progress=None, allow_case_failure=false))]
fn command(
    py: Python<'_>,
    argv: Vec<String>,
    progress: Option<Py<PyAny>>,
    allow_case_failure: bool,
) -> PyResult<String> {
    if !matches!(argv.first().map(String::as_str), Some("gun" | "simulate")) {
        check_fork(py)?;
    }
    let control = Arc::new(Control::default());
    let (tx, rx) = std::sync::mpsc::channel();
    let worker_control = Arc::clone(&control);
    let worker = std::thread::Builder::new()
        .name("backlash-command".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(|| backlash::cli::run_in_process(&argv, Some(worker_control)));
            let _ = tx.send(r);
        })
        .map_err(|e| PyValueError::new_err(format!("cannot start the engine's thread: {e}")))?;
    let mut reported = u64::MAX;
    let mut interrupted: Option<PyErr> = None;
    let mut rx = rx;
    let outcome = loop {
        // (The receiver is moved to the detached closure and back: it is
        // not shareable.)
        let (got, back) = py.detach(move || (rx.recv_timeout(SLICE), rx));
        rx = back;
        match got {
            Ok(r) => break r,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                break Err(Box::new("the engine's thread ended without an answer") as Box<dyn std::any::Any + Send>)
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if interrupted.is_none() {
            if let Err(e) = py.check_signals() {
                // Ctrl-C (or another signal's exception): stop the run and
                // wait for it to let go of its folder.
                control.cancel();
                interrupted = Some(e);
                continue;
            }
            if let Some(p) = &progress {
                let done = control.done();
                if done != reported {
                    reported = done;
                    if let Err(e) = p.call1(py, (done,)) {
                        control.cancel();
                        interrupted = Some(e);
                    }
                }
            }
        }
    };
    let _ = worker.join();
    if let Some(e) = interrupted {
        return Err(e);
    }
    let (result, printed) = outcome.map_err(|panic| {
        let why = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        to_py(py, anyhow::anyhow!("internal error in the engine (please report it): {why}"))
    })?;
    if let Some(p) = &progress {
        let _ = p.call1(py, (control.done(),));
    }
    match result {
        Ok(true) => Ok(printed),
        Ok(false) if allow_case_failure => Ok(printed),
        Ok(false) => Err(case_failed(py, &printed)),
        Err(e) if e.downcast_ref::<Cancelled>().is_some() => Err(PyKeyboardInterrupt::new_err(e.to_string())),
        Err(e) => Err(to_py(py, e)),
    }
}

/// A table handed to Python: any reader of the Arrow PyCapsule interface
/// (`polars.DataFrame(t)`, `pyarrow.table(t)`, DuckDB) takes its buffers
/// as they are, without a copy.
#[pyclass(module = "backlash._backlash", frozen)]
struct Table {
    df: DataFrame,
}

#[pymethods]
impl Table {
    /// Rows of the table.
    #[getter]
    fn height(&self) -> usize {
        self.df.height()
    }

    /// The Arrow C stream of the table's record batches, in a capsule.
    #[pyo3(signature = (requested_schema=None))]
    fn __arrow_c_stream__<'py>(
        &self,
        py: Python<'py>,
        requested_schema: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyCapsule>> {
        // A requested schema is a hint the producer may ignore.
        let _ = requested_schema;
        let mut df = self.df.clone();
        df.rechunk_mut();
        let fields: Vec<Field> =
            df.schema().to_arrow(CompatLevel::newest()).iter_values().cloned().collect::<Vec<Field>>();
        let dtype = ArrowDataType::Struct(fields);
        let batches: Vec<Box<dyn Array>> = df
            .iter_chunks(CompatLevel::newest(), false)
            .map(|b| {
                let len = b.height();
                Box::new(StructArray::new(dtype.clone(), len, b.into_arrays(), None)) as Box<dyn Array>
            })
            .collect();
        let stream = polars_arrow::ffi::export_iterator(
            Box::new(batches.into_iter().map(Ok)),
            Field::new("".into(), dtype, false),
        );
        PyCapsule::new_with_value(py, stream, c"arrow_array_stream")
    }

    /// The address of the first values buffer of the float column `name`:
    /// a reader that took the table without a copy has its data there.
    fn buffer_address(&self, name: &str) -> PyResult<usize> {
        let column = self.df.column(name).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let values = column
            .as_materialized_series()
            .f64()
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .downcast_iter()
            .next()
            .map(|a| a.values().as_ptr() as usize);
        values.ok_or_else(|| PyValueError::new_err(format!("column `{name}` has no data")))
    }

    fn __repr__(&self) -> String {
        format!("<backlash table: {} rows × {} columns>", self.df.height(), self.df.width())
    }
}

/// Reads a Parquet table the engine wrote.
#[pyfunction]
fn read_table(py: Python<'_>, path: PathBuf) -> PyResult<Table> {
    check_fork(py)?;
    // One chunk per column, so that the stream hands the buffers over as
    // they are.
    let df = py
        .detach(|| {
            backlash::output::parquet::read(&path).map(|mut df| {
                df.rechunk_mut();
                df
            })
        })
        .map_err(|e| to_py(py, e))?;
    Ok(Table { df })
}

/// A study file's name (its results folder), number of cases and the bytes
/// its run needs on disk while it runs, read without checking its cases
/// (the run checks them).
#[pyfunction]
fn study_info(py: Python<'_>, path: PathBuf) -> PyResult<(String, u64, f64)> {
    let plan = py
        .detach(|| backlash::study::Plan::from_file_checking(&path, backlash::study::plan::Cases::None))
        .map_err(|e| to_py(py, e.into()))?;
    let bytes = backlash::budget::Output::of(&plan, plan.n_cases).peak_bytes();
    Ok((plan.name.clone(), plan.n_cases, bytes))
}

/// The `name` of a fit or optimisation file (its results folder).
#[pyfunction]
fn file_name(py: Python<'_>, command: &str, path: PathBuf) -> PyResult<String> {
    let name = match command {
        "fit" => backlash::fit::plan::FitPlan::from_file(&path).map(|p| p.name).map_err(anyhow::Error::from),
        _ => backlash::optimize::plan::OptimizePlan::from_file(&path).map(|p| p.name).map_err(anyhow::Error::from),
    };
    name.map_err(|e| to_py(py, e))
}

/// One case's reductions as a dict, as `backlash simulate --json` prints
/// them (and `json.loads` reads them: integers, floats, None for null): the same functions the command calls after reading its flags
/// (`gun::resolve`, `Simulation::validate`, `reductions::simulate`), without
/// the command line's parsing, which costs several times a solve. A failed
/// case raises `CaseFailed` with the command's message.
#[pyfunction]
#[pyo3(signature = (gun_file, sets, rtol, atol, t_end))]
fn simulate_dict(
    py: Python<'_>,
    gun_file: Option<PathBuf>,
    sets: Vec<(String, String)>,
    rtol: f64,
    atol: f64,
    t_end: f64,
) -> PyResult<Bound<'_, PyDict>> {
    let solved = py.detach(|| {
        std::panic::catch_unwind(|| -> anyhow::Result<Result<serde_json::Value, String>> {
            let (_, gun) = backlash::gun::resolve(gun_file.as_deref(), &sets)?;
            let sim = Simulation { t_end, rtol, atol, ..Simulation::default() };
            sim.validate(gun.t_g)?;
            match backlash::reductions::simulate(&gun, &sim, &mut []) {
                Ok(r) => Ok(Ok(serde_json::to_value(r.reductions)?)),
                Err(e) => Ok(Err(format!("case failed: {e}"))),
            }
        })
    });
    match solved {
        Ok(Ok(Ok(serde_json::Value::Object(fields)))) => {
            let dict = PyDict::new(py);
            for (key, value) in fields {
                match value {
                    serde_json::Value::Number(n) => match n.as_i64() {
                        Some(i) => dict.set_item(key, i)?,
                        None => dict.set_item(key, n.as_f64())?,
                    },
                    serde_json::Value::Bool(b) => dict.set_item(key, b)?,
                    serde_json::Value::String(s) => dict.set_item(key, s)?,
                    _ => dict.set_item(key, py.None())?,
                }
            }
            Ok(dict)
        }
        Ok(Ok(Ok(_))) => Err(to_py(py, anyhow::anyhow!("internal error: the reductions are not a JSON object"))),
        Ok(Ok(Err(failed))) => Err(case_failed(py, &failed)),
        Ok(Err(e)) => Err(to_py(py, e)),
        Err(_) => Err(to_py(py, anyhow::anyhow!("internal error in the engine (please report it)"))),
    }
}

/// The engine's version.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _backlash(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(command, m)?)?;
    m.add_function(wrap_pyfunction!(read_table, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_function(wrap_pyfunction!(study_info, m)?)?;
    m.add_function(wrap_pyfunction!(file_name, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_dict, m)?)?;
    m.add_class::<Table>()?;
    Ok(())
}
