//! `backlash`: the elevating-part vibration ("backlash angle") of a gun mount
//! during firing, solved exactly and fast enough for large design studies.
//!
//! Modules, in dependency order (each uses only those above it):
//! - [`error`]: the bad-input error (exit code 2).
//! - [`table`]: generic helpers for tables of rows (grouping, aligned text).
//! - [`decimal`]: exact decimals (linspace values, sampling times) rounded
//!   once to the nearest f64.
//! - [`design`], [`analysis`]: sampling designs and the laws of sampled
//!   parameters; Sobol'/Morris estimators and sample statistics. Both know
//!   nothing of guns.
//! - [`search`]: least squares and constrained minimisation over a vector of
//!   parameters (multistart, covariance, profiles); knows nothing of guns.
//! - [`integrator`]: embedded Runge-Kutta with dense output and root finding,
//!   one stepping loop for one case or a group of cases in lockstep
//!   (`Lanes`); knows nothing of guns.
//! - [`ballistics`]: interior ballistics: the mean bore pressure of a charge
//!   and the projectile's travel under it, solved once per charge; knows
//!   nothing of the elevating part.
//! - [`gun`]: the gun description: JSON input, presets, typed fields, validation.
//! - [`model`]: the physics of `docs/model.md` for one case, and for a group
//!   of cases sharing their kinematics (`model::group`, with the kinematic
//!   key); knows nothing of integrators.
//! - [`solve`]: drives the integrator through the model's phases and events,
//!   for one case or a group (`solve::group`).
//! - [`reductions`], [`series`]: per-case results and sampled time series,
//!   computed while integrating.
//! - [`study`]: study files resolved into a validated plan of cases and claims.
//! - [`output`]: result files (Parquet, CSV, all written atomically) and tables.
//! - [`expect`], [`rank`]: claims and layout rankings judged from the tables.
//! - [`results`], [`sensitivity`], [`statistics`]: a results folder's study
//!   and axes; Sobol'/Morris indices and the spread of a sample, from the
//!   cases table.
//! - [`budget`]: the rows and bytes a run will write, checked before it starts.
//! - [`runner`]: runs a plan in parallel, cases grouped by kinematic key and
//!   solved batched, streaming rows to the tables, and judges its claims.
//! - [`fit`]: a gun calibrated to firing-trial records (a fit file turned
//!   into a least-squares problem for [`search`]).
//! - [`optimize`]: the best design under constraints and tolerances (an
//!   optimisation file turned into a constrained problem for [`search`]).
//! - [`boundary`]: where along a grid axis a result changes, refined by
//!   bisection or Brent's method on solves made on demand.
//! - [`merge`]: a study's shards joined into the tables of an unsharded run.
//! - [`slurm`]: the job-array and merge scripts for a Slurm cluster.
//! - [`plot`], [`report`]: figures and `REPORT.md` drawn from the tables.
//! - [`reproduce`]: the paper's Figures 2-6.
//! - [`cli`]: the `backlash` command line.

// `!(x > 0.0)` is how this crate rejects NaN along with the non-positive.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod ballistics;
pub mod boundary;
pub mod budget;
pub mod cli;
pub mod decimal;
pub mod design;
pub mod error;
pub mod expect;
pub mod fit;
pub mod gun;
pub mod integrator;
pub mod merge;
pub mod model;
pub mod optimize;
pub mod output;
pub mod plot;
pub mod rank;
pub mod reductions;
pub mod report;
pub mod reproduce;
pub mod results;
pub mod runner;
pub mod search;
pub mod sensitivity;
pub mod series;
pub mod slurm;
pub mod solve;
pub mod statistics;
pub mod study;
pub mod table;
