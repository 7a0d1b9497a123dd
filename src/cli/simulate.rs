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
    /// Add seeded Gaussian noise of standard deviation SIGMA (SI units) to a
    /// series column (gamma, gamma_dot, s, v, X, V, Mo), as a synthetic
    /// record for `backlash fit`; repeatable.
    #[arg(long, value_name = "COLUMN=SIGMA", value_parser = parse_noise)]
    pub noise: Vec<(String, f64)>,
    /// Add seeded 1/f ("pink") drift of this RMS (SI units) to a series
    /// column, as a sensor's slow drift: 64 sinusoids at log-spaced
    /// frequencies from 1/t_end to the Nyquist frequency 1/(2·dt), of equal
    /// amplitude (equal power per octave) and seeded phases; repeatable.
    #[arg(long, value_name = "COLUMN=RMS", value_parser = parse_noise)]
    pub drift: Vec<(String, f64)>,
    /// Seed of the noise and the drift (default 0).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The series columns noise may be added to, in the CSV's order after t.
const NOISY: [&str; 7] = ["gamma", "gamma_dot", "s", "v", "X", "V", "Mo"];

fn parse_noise(s: &str) -> Result<(String, f64), String> {
    let (c, v) = s.split_once('=').ok_or_else(|| format!("expected COLUMN=SIGMA (e.g. gamma=2e-5), got `{s}`"))?;
    let c = c.trim();
    if !NOISY.contains(&c) {
        return Err(format!("`{c}` is not a series column; noise goes on one of {}", NOISY.join(", ")));
    }
    match v.trim().parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok((c.to_string(), x)),
        _ => Err(format!("the noise's standard deviation must be a number > 0 (SI units), got `{v}`")),
    }
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<Outcome> {
    let (value, gun) = crate::gun::resolve_preset(&args.gun.preset, args.gun.gun.as_deref(), &args.gun.sets)?;
    for w in crate::gun::implausible(&value) {
        eprintln!("warning: {w}");
    }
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
    if (!args.noise.is_empty() || !args.drift.is_empty()) && args.series.is_none() {
        return Err(super::InputError(
            "--noise and --drift need --series FILE.csv: they are added to the written series".into(),
        )
        .into());
    }
    let mut noise = Noise::new(&args.noise, args.seed);
    let drift = Drift::new(&args.drift, args.seed, sim.t_end, args.dt);
    let mut write_error: Option<std::io::Error> = None;
    let result = {
        let mut sampler = file.as_mut().map(|f| {
            Sampler::new(args.dt, |p| {
                if write_error.is_none() {
                    let p = drift.apply(&noise.apply(p));
                    if let Err(e) = csv::write_row(f.writer(), &p) {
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
        outln!("{}", serde_json::to_string(&result.reductions)?);
    } else {
        out!("{}", text::reductions_table(&result.reductions));
    }
    Ok(Outcome::Ok)
}

/// Seeded Gaussian noise on some series columns: each sample's value plus
/// σ·Φ⁻¹(u), u uniform on (0, 1) from a ChaCha8 stream, the columns drawn
/// in CSV order for every row (the same file for the same seed anywhere).
struct Noise {
    sigma: [f64; 7],
    rng: rand::rngs::ChaCha8Rng,
}

impl Noise {
    fn new(columns: &[(String, f64)], seed: u64) -> Noise {
        use rand::SeedableRng;
        let mut sigma = [0.0; 7];
        for (c, s) in columns {
            if let Some(i) = NOISY.iter().position(|n| n == c) {
                sigma[i] = *s;
            }
        }
        Noise { sigma, rng: rand::rngs::ChaCha8Rng::seed_from_u64(seed) }
    }

    fn apply(&mut self, p: &crate::series::Point) -> crate::series::Point {
        use rand::RngExt;
        use statrs::distribution::ContinuousCDF;
        let mut q = *p;
        let normal = statrs::distribution::Normal::standard();
        for (i, &s) in self.sigma.iter().enumerate() {
            if s > 0.0 {
                // (0, 1): never exactly 0, whose quantile is −∞.
                let u =
                    (self.rng.random::<u64>() >> 11) as f64 * (1.0 / (1u64 << 53) as f64) + 0.5 / (1u64 << 53) as f64;
                let z = normal.inverse_cdf(u);
                if i < 6 {
                    q.y[i] += s * z;
                } else {
                    q.moment += s * z;
                }
            }
        }
        q
    }
}

/// Seeded 1/f drift on some series columns: Σ a·sin(2π f_j t + φ_j) over
/// 64 frequencies log-spaced from 1/t_end to 1/(2·dt), all of amplitude
/// a = RMS·√(2/64), so each octave carries the same power (a 1/f spectrum)
/// and the drift's RMS over many phases is the one asked. The phases are
/// drawn from their own seeded stream (seed + 1), before any sample.
struct Drift {
    /// Per column (in CSV order after t): (amplitude, [(2π f, φ)]).
    columns: Vec<(usize, f64, Vec<(f64, f64)>)>,
}

impl Drift {
    const TONES: usize = 64;

    fn new(columns: &[(String, f64)], seed: u64, t_end: f64, dt: f64) -> Drift {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed.wrapping_add(1));
        let (lo, hi) = (1.0 / t_end, 0.5 / dt);
        let mut out = Vec::new();
        for (c, rms) in columns {
            let Some(i) = NOISY.iter().position(|n| n == c) else { continue };
            let tones = (0..Self::TONES)
                .map(|j| {
                    let f = lo * (hi / lo).powf(j as f64 / (Self::TONES - 1) as f64);
                    let phase = 2.0 * std::f64::consts::PI * rng.random::<f64>();
                    (2.0 * std::f64::consts::PI * f, phase)
                })
                .collect();
            out.push((i, rms * (2.0 / Self::TONES as f64).sqrt(), tones));
        }
        Drift { columns: out }
    }

    fn apply(&self, p: &crate::series::Point) -> crate::series::Point {
        let mut q = *p;
        for (i, a, tones) in &self.columns {
            let d: f64 = tones.iter().map(|(w, phi)| a * (w * p.t + phi).sin()).sum();
            if *i < 6 {
                q.y[*i] += d;
            } else {
                q.moment += d;
            }
        }
        q
    }
}
