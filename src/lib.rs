//! `backlash`: the elevating-part vibration ("backlash angle") of a gun mount
//! during firing, solved exactly and fast enough for large design studies.
//!
//! Modules, in dependency order (each uses only those above it):
//! - [`integrator`]: embedded Runge-Kutta with dense output and root finding;
//!   knows nothing of guns.
//! - [`gun`]: the gun description: JSON input, presets, validation.
//! - [`model`]: the physics of spec `model.md`; knows nothing of integrators.
//! - [`solve`]: drives the integrator through the model's phases and events.
//! - [`reductions`]: per-case results computed while integrating.
//! - [`series`]: sampled time series from the dense output.
//! - [`cli`]: the `backlash` command line.

pub mod cli;
pub mod expect;
pub mod gun;
pub mod integrator;
pub mod model;
pub mod output;
pub mod plot;
pub mod rank;
pub mod reductions;
pub mod report;
pub mod reproduce;
pub mod runner;
pub mod series;
pub mod solve;
pub mod study;
