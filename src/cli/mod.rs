//! The `backlash` command line: argument parsing, dispatch and exit codes.
//! Each subcommand lives in its own file.
//!
//! What a command prints goes through [`outln!`] and [`out!`]: to stdout,
//! or, for a command run in-process by [`run_in_process`] (the Python
//! package), into the caller's buffer.

/// `println!` to the command's output (stdout, or a capture).
macro_rules! outln {
    () => {
        $crate::cli::write_out(format_args!("\n"))
    };
    ($($t:tt)*) => {
        $crate::cli::write_out(format_args!("{}\n", format_args!($($t)*)))
    };
}

/// `print!` to the command's output (stdout, or a capture).
macro_rules! out {
    ($($t:tt)*) => {
        $crate::cli::write_out(format_args!($($t)*))
    };
}

mod bench;
mod boundary;
mod fit;
mod merge;
mod optimize;
mod plot;
mod rank;
mod reproduce;
mod run;
mod sensitivity;
mod simulate;
mod slurm;
mod stats;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use crate::gun::GunError;
use crate::solve::{Simulation, SimulationError};

/// Exit code for bad input (gun, settings, usage).
pub const EXIT_INPUT: u8 = 2;
/// Exit code when a case ran but failed (tolerance not met, J ≤ 0).
pub const EXIT_CASE_FAILED: u8 = 3;
/// Exit code of `run --check` and `merge --check` when a claim does not
/// hold (or cannot be judged).
pub const EXIT_CLAIM_FAILED: u8 = 4;

#[derive(Parser, Debug)]
#[command(name = "backlash", version, about = "Backlash-angle vibration of a gun's elevating part during firing")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// When another backlash process is writing the results folder, wait
    /// for it instead of stopping (every command that writes one).
    #[arg(long, global = true)]
    wait: bool,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Solve one firing case and print its reductions.
    Simulate(simulate::SimulateArgs),
    /// Print the resolved gun description as JSON (preset + file + --set).
    Gun(GunArgs),
    /// Run a study file: every case in parallel, results as Parquet tables.
    Run(run::RunArgs),
    /// Where along a grid axis a result changes (the direction reversal in d, say).
    Boundary(boundary::BoundaryArgs),
    /// Join the shards of a study (`run --shard`) into its tables.
    Merge(merge::MergeArgs),
    /// Write (and with --submit, submit) Slurm scripts that run a study as a job array.
    Slurm(slurm::SlurmArgs),
    /// Print the JSON Schema of study files (or of fit files, --fit, or optimisation files, --optimize).
    Schema(SchemaArgs),
    /// Calibrate a gun to firing-trial records: fitted fields with their uncertainty.
    Fit(fit::FitArgs),
    /// The best design within constraints, worst case (or another aggregate) over tolerances.
    Optimize(optimize::OptimizeArgs),
    /// Reproduce the paper's Figures 2-6, check its claims, write REPORT.md.
    Reproduce(reproduce::ReproduceArgs),
    /// Plot γ(t) of a study's results (needs `series`), or a regime map of a metric (--map X,Y).
    Plot(plot::PlotArgs),
    /// Rank layouts (default e, d) of a study's results, worst case over the rest.
    Rank(rank::RankArgs),
    /// Sobol' indices (saltelli sample) or Morris effects (morris sample) of a study's results.
    Sensitivity(sensitivity::SensitivityArgs),
    /// Spread of a study's results: moments, quantiles, share breaking a limit.
    Stats(stats::StatsArgs),
    /// Time the solver on the default case and a spread of variants.
    Bench(bench::BenchArgs),
}

/// Which schema `backlash schema` prints.
#[derive(Args, Debug)]
pub struct SchemaArgs {
    /// The schema of fit files (`backlash fit`) instead of study files.
    #[arg(long)]
    pub fit: bool,
    /// The schema of optimisation files (`backlash optimize`).
    #[arg(long)]
    pub optimize: bool,
}

/// Which gun: a preset, a file of overrides, then `--set`s.
#[derive(Args, Debug, Clone)]
pub struct GunArgs {
    /// The preset the gun starts from: `paper` (the paper's Table 1 and its
    /// formulation) or `physical` (the same numbers with the gas momentum
    /// and the rigid-body projectile inertia).
    #[arg(long, value_name = "NAME", default_value = "paper")]
    pub preset: String,
    /// JSON file of gun fields overriding the preset.
    #[arg(long, value_name = "FILE")]
    pub gun: Option<PathBuf>,
    /// Override one field, e.g. `k=2e7`, `recoil.K_b=1500`, `recoil.model=locked`,
    /// `bore_moment=gas_momentum`. VALUE is JSON or a bare string. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_key_value)]
    pub sets: Vec<(String, String)>,
}

/// Integration settings shared by the commands that solve cases.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// End of the simulated interval, s.
    #[arg(long, value_name = "SECONDS", default_value_t = Simulation::default().t_end)]
    pub t_end: f64,
    /// Relative tolerance of the integrator.
    #[arg(long, default_value_t = Simulation::default().rtol)]
    pub rtol: f64,
    /// Absolute tolerance of the integrator.
    #[arg(long, default_value_t = Simulation::default().atol)]
    pub atol: f64,
}

impl SimArgs {
    pub fn simulation(&self) -> Simulation {
        Simulation { t_end: self.t_end, rtol: self.rtol, atol: self.atol, ..Simulation::default() }
    }
}

fn parse_key_value(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.to_string())),
        _ => Err(format!("expected KEY=VALUE (e.g. k=2e7), got `{s}`")),
    }
}

pub use crate::error::InputError;

thread_local! {
    /// The output of a command run in-process on this thread.
    static CAPTURE: std::cell::RefCell<Option<Vec<u8>>> = const { std::cell::RefCell::new(None) };
    /// The caller's control of a `run` on this thread.
    static CONTROL: std::cell::RefCell<Option<std::sync::Arc<crate::runner::Control>>> =
        const { std::cell::RefCell::new(None) };
}

/// Writes a command's output: into this thread's capture, or to stdout.
pub fn write_out(args: std::fmt::Arguments) {
    use std::io::Write;
    CAPTURE.with(|c| match c.borrow_mut().as_mut() {
        Some(buf) => {
            let _ = buf.write_fmt(args);
        }
        None => {
            let mut o = std::io::stdout().lock();
            let _ = o.write_fmt(args);
        }
    })
}

/// The control that a `run` on this thread reports to, if its caller gave one.
fn control() -> Option<std::sync::Arc<crate::runner::Control>> {
    CONTROL.with(|c| c.borrow().clone())
}

/// A command run in-process: `argv` without the program's name, as the
/// command line takes it. Returns whether every case solved (`false`:
/// exit code 3) and what the command printed; `control` sees a `run`'s
/// progress and may cancel it. Nothing is printed to stdout.
pub fn run_in_process(
    argv: &[String],
    control: Option<std::sync::Arc<crate::runner::Control>>,
) -> (anyhow::Result<bool>, String) {
    let args = std::iter::once("backlash".to_string()).chain(argv.iter().cloned());
    let result = match Cli::try_parse_from(args) {
        Err(e) => Err(anyhow::Error::new(InputError(e.render().to_string().trim_end().to_string()))),
        Ok(cli) => {
            CAPTURE.with(|c| *c.borrow_mut() = Some(Vec::new()));
            CONTROL.with(|c| *c.borrow_mut() = control);
            let r = dispatch(cli).map(|o| matches!(o, Outcome::Ok));
            CONTROL.with(|c| *c.borrow_mut() = None);
            r
        }
    };
    let printed = CAPTURE.with(|c| c.borrow_mut().take()).unwrap_or_default();
    (result, String::from_utf8_lossy(&printed).into_owned())
}

/// Whether `e` is bad input (exit code 2): a gun, setting, study, fit or
/// optimisation file, or command-line value that does not fit.
pub fn is_input_error(e: &anyhow::Error) -> bool {
    input_field(e).is_some() || e.downcast_ref::<InputError>().is_some()
}

/// The field or key path that bad input names (empty when it names none).
pub fn input_field(e: &anyhow::Error) -> Option<String> {
    if let Some(g) = e.downcast_ref::<GunError>() {
        return Some(match g {
            GunError::Field { path, .. } => path.clone(),
            // The gun file itself: the `gun` argument (`--gun`).
            GunError::File { .. } => "gun".into(),
        });
    }
    if let Some(s) = e.downcast_ref::<SimulationError>() {
        return Some(s.name.to_string());
    }
    if let Some(s) = e.downcast_ref::<crate::study::StudyError>() {
        return Some(s.path.clone());
    }
    if let Some(s) = e.downcast_ref::<crate::fit::plan::FitError>() {
        return Some(s.path.clone());
    }
    if let Some(s) = e.downcast_ref::<crate::optimize::plan::OptimizeError>() {
        return Some(s.path.clone());
    }
    None
}

/// The lock of a study's results folder for a command that reads its
/// tables and writes beside them; a folder that does not exist is left for
/// the command to report (nothing is created).
fn lock_results(dir: &std::path::Path, command: &str) -> anyhow::Result<Option<crate::output::lock::FolderLock>> {
    if !dir.is_dir() {
        return Ok(None);
    }
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    crate::output::lock::FolderLock::acquire(dir, &format!("{command} of `{name}`")).map(Some)
}

/// What a command achieved, mapped to the exit code.
pub enum Outcome {
    Ok,
    CaseFailed,
    /// `--check` and a claim that does not hold (exit 4).
    ClaimFailed,
}

fn run() -> anyhow::Result<Outcome> {
    dispatch(Cli::parse())
}

fn dispatch(cli: Cli) -> anyhow::Result<Outcome> {
    crate::output::lock::set_wait(cli.wait);
    match cli.command {
        Command::Simulate(args) => simulate::run(&args),
        Command::Gun(args) => {
            let (value, _) = crate::gun::resolve_preset(&args.preset, args.gun.as_deref(), &args.sets)?;
            for w in crate::gun::implausible(&value) {
                eprintln!("warning: {w}");
            }
            outln!("{}", serde_json::to_string_pretty(&value)?);
            Ok(Outcome::Ok)
        }
        Command::Run(args) => run::run(&args),
        Command::Merge(args) => merge::run(&args),
        Command::Boundary(args) => boundary::run(&args),
        Command::Slurm(args) => slurm::run(&args),
        Command::Schema(args) => {
            let schema = match (args.fit, args.optimize) {
                (true, true) => return Err(InputError("schema: give --fit or --optimize, not both".into()).into()),
                (true, false) => crate::fit::spec::json_schema(),
                (false, true) => crate::optimize::spec::json_schema(),
                (false, false) => crate::study::spec::json_schema(),
            };
            outln!("{}", serde_json::to_string_pretty(&schema)?);
            Ok(Outcome::Ok)
        }
        Command::Fit(args) => fit::run(&args),
        Command::Optimize(args) => optimize::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Rank(args) => rank::run(&args),
        Command::Sensitivity(args) => sensitivity::run(&args),
        Command::Stats(args) => stats::run(&args),
        Command::Bench(args) => bench::run(&args),
    }
}

/// Restores the default SIGPIPE action, so `backlash … | head` ends quietly
/// like any Unix tool instead of panicking on a closed pipe.
fn reset_sigpipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal disposition to its default before any thread
    // is started has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Keeps freed memory in the process for reuse. glibc's malloc hands every
/// block of 128 kB or more back to the kernel when it is freed, and trims
/// the heaps' free tops, so each chunk of a run (its cases, rows, frames and
/// encoded pages, a few MB) was faulted in afresh: 190 000-250 000 page
/// faults and 0.5-0.7 s of system time for `bench_1m`. With blocks of up to
/// 32 MiB from the heaps and no trimming: 15 000 faults, 0.2 s, and a peak
/// RSS 8 MB higher (BENCHMARKS.md). Other C libraries keep their defaults.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets malloc's tunables; it is called before any
    // thread is started, and a refused value leaves the default in place.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX);
    }
}

/// Runs the command line and returns the process exit code.
pub fn main() -> ExitCode {
    reset_sigpipe();
    keep_freed_memory();
    match run() {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::CaseFailed) => ExitCode::from(EXIT_CASE_FAILED),
        Ok(Outcome::ClaimFailed) => ExitCode::from(EXIT_CLAIM_FAILED),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(if is_input_error(&e) { EXIT_INPUT } else { 1 })
        }
    }
}
