//! `backlash simulate`: one case, reductions as a table or JSON, optional series.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::{GunArgs, Outcome, SimArgs};
use crate::output::{csv, text, AtomicFile};
use crate::reductions::simulate;
use crate::series::Sampler;
use crate::solve::Observer;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub gun: GunArgs,
    #[command(flatten)]
    pub sim: SimArgs,
    /// Print the reductions as one JSON object (SI units).
    #[arg(long)]
    pub json: bool,
    /// Write t, gamma, gamma_dot, s, v, X, V, Mo to this CSV file.
    #[arg(long, value_name = "FILE.csv")]
    pub series: Option<PathBuf>,
    /// Sampling interval of the series, s.
    #[arg(long, value_name = "SECONDS", default_value_t = 1e-4)]
    pub dt: f64,
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<Outcome> {
    let (_, gun) = crate::gun::resolve(args.gun.gun.as_deref(), &args.gun.sets)?;
    let sim = args.sim.simulation();
    sim.validate(gun.t_g)?;
    if !(args.dt > 0.0 && args.dt.is_finite()) {
        return Err(crate::solve::SimulationError { name: "dt", msg: format!("must be > 0 s, got {}", args.dt) }.into());
    }
    if let Some(path) = &args.series {
        let rows = crate::series::check_samples(sim.t_end, args.dt, 1, crate::series::CSV_BYTES_PER_ROW, "CSV")
            .map_err(|msg| crate::solve::SimulationError { name: "dt", msg })?;
        crate::budget::check_free(rows as f64 * crate::series::CSV_BYTES_PER_ROW, path, "the series file")?;
    }

    let mut file = match &args.series {
        Some(path) => {
            let mut f = AtomicFile::create(path)?;
            writeln!(f, "{}", csv::HEADER)?;
            Some(f)
        }
        None => None,
    };
    let mut write_error: Option<std::io::Error> = None;
    let result = {
        let mut sampler = file.as_mut().map(|f| {
            Sampler::new(args.dt, |p| {
                if write_error.is_none() {
                    if let Err(e) = csv::write_row(f.writer(), p) {
                        write_error = Some(e);
                    }
                }
            })
        });
        let mut extra: Vec<&mut dyn Observer> = Vec::new();
        if let Some(s) = sampler.as_mut() {
            extra.push(s);
        }
        simulate(&gun, &sim, &mut extra)
    };
    let result = match result {
        Ok(r) => r,
        Err(e) => {
            // The partial series file is removed when `file` drops.
            eprintln!("case failed: {e}");
            return Ok(Outcome::CaseFailed);
        }
    };
    if let Some(e) = write_error {
        return Err(e).context("cannot write the series file");
    }
    if let Some(f) = file {
        f.commit()?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&result.reductions)?);
    } else {
        print!("{}", text::reductions_table(&result.reductions));
    }
    Ok(Outcome::Ok)
}
