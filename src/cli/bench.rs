//! `backlash bench`: solver speed on one core, with the accuracy of the
//! reductions at the tolerance benchmarked (against a 1000× tighter solve).

use std::time::Instant;

use clap::Args;

use super::{Outcome, SimArgs};
use crate::gun::{spec, Gun};
use crate::model::group::Group;
use crate::reductions::group::simulate_group;
use crate::reductions::{simulate, Reductions};
use crate::solve::Simulation;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Timed passes over the case set; the median pass is reported.
    #[arg(long, default_value_t = 7)]
    pub repeat: usize,
    /// Time the batched solver instead: one group of the default gun's
    /// k × ζ × e × d variants (4 × 4 × 4 × 4 = 256 cases), in groups of at
    /// most `--lanes` cases.
    #[arg(long)]
    pub batched: bool,
    /// Group size of `--batched` (default: the runner's).
    #[arg(long, value_name = "N", requires = "batched")]
    pub lanes: Option<usize>,
    /// Set a field on every case of the set (e.g. `clearance_up=5e-4`);
    /// repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = super::parse_key_value)]
    pub sets: Vec<(String, String)>,
}

/// The benchmark's case set: the default gun and a spread of variants over
/// the options and the paper's swept parameters.
/// With `extra` fields set on every case.
pub fn variants_with(extra: &[(String, String)]) -> Result<Vec<(String, Gun)>, crate::gun::GunError> {
    let mut out = Vec::new();
    let sets: &[&[(&str, &str)]] = &[
        &[],
        &[("bore_moment", "gas_momentum")],
        &[("projectile_inertia", "rigid_body")],
        &[("projectile_inertia", "none")],
        &[("recoil.model", "locked")],
        &[("recoil.model", "locked"), ("projectile_inertia", "none"), ("bore_moment", "gas_momentum")],
        &[("k", "1.2e7")],
        &[("k", "2.4e7")],
        &[("zeta", "0.02")],
        &[("zeta", "0.3")],
        &[("e", "-0.1")],
        &[("e", "0.1"), ("d", "-0.6")],
        &[("d", "0.6")],
        &[("d", "-0.3"), ("e", "-0.06"), ("bore_moment", "gas_momentum")],
        &[("recoil.K_b", "1500")],
        &[("phi", "0.2")],
    ];
    for set in sets {
        let mut v = spec::paper();
        let mut name = String::new();
        for (k, val) in set.iter() {
            let parsed = spec::parse_value(k, val).expect("bench values are valid");
            spec::set_field(&mut v, k, parsed).expect("bench fields exist");
            name.push_str(&format!("{k}={val} "));
        }
        for (k, val) in extra {
            spec::set_field(&mut v, k, spec::parse_value(k, val)?)?;
        }
        let gun = Gun::from_json(&v)?;
        out.push((if name.is_empty() { "paper".into() } else { name.trim_end().into() }, gun));
    }
    Ok(out)
}

/// Largest relative difference between two sets of reductions, and where.
pub fn max_rel_diff(a: &Reductions, b: &Reductions) -> (&'static str, f64) {
    let mut worst = ("", 0.0);
    for ((name, x), (_, y)) in a.values().iter().zip(b.values().iter()) {
        let d = if x.is_nan() && y.is_nan() {
            0.0
        } else if *y == 0.0 {
            (x - y).abs()
        } else {
            ((x - y) / y).abs()
        };
        if !(d <= worst.1) {
            worst = (name, d);
        }
    }
    worst
}

/// The batched benchmark's cases: the default gun over k × ζ × e × d.
pub fn group_variants() -> Vec<Gun> {
    let mut out = Vec::new();
    for k in [1.6e7, 1.8e7, 2.0e7, 2.2e7] {
        for zeta in [0.05, 0.1, 0.2, 0.3] {
            for e in [-0.06, -0.03, 0.03, 0.06] {
                for d in [-0.3, -0.03, 0.03, 0.3] {
                    let mut v = spec::paper();
                    for (key, x) in [("k", k), ("zeta", zeta), ("e", e), ("d", d)] {
                        spec::set_field(&mut v, key, serde_json::json!(x)).expect("bench fields exist");
                    }
                    out.push(Gun::from_json(&v).expect("bench variants are valid"));
                }
            }
        }
    }
    out
}

fn run_batched(args: &BenchArgs, sim: &Simulation) -> anyhow::Result<Outcome> {
    let guns = group_variants();
    let lanes = args.lanes.unwrap_or(crate::runner::GROUP_LANES).max(1);
    let refs: Vec<&Gun> = guns.iter().collect();
    let groups: Vec<Group> = refs.chunks(lanes).map(Group::new).collect();
    outln!(
        "backlash bench --batched: {} cases (k × ζ × e × d) in groups of ≤ {lanes}, rtol = {:e}, atol = {:e}, t_end = {} s, one thread",
        guns.len(),
        sim.rtol,
        sim.atol,
        sim.t_end
    );
    // Accuracy against the single-case path, and the work per group.
    let mut worst = ("", 0.0, 0usize);
    let (mut steps, mut evals) = (0u64, 0u64);
    let mut single_steps: Vec<u64> = Vec::with_capacity(guns.len());
    let mut i = 0;
    for g in &groups {
        let (red, run) = simulate_group(g, sim, &mut []).map_err(|e| anyhow::anyhow!("{}", e.error))?;
        steps += run.stats.accepted;
        evals += run.stats.evaluations;
        for r in &red {
            let alone = simulate(&guns[i], sim, &mut [])?;
            single_steps.push(alone.run.stats.accepted);
            let single = alone.reductions;
            let (col, err) = max_rel_diff(r, &single);
            if err > worst.1 {
                worst = (col, err, i);
            }
            i += 1;
        }
    }
    single_steps.sort_unstable();
    outln!(
        "steps of each case alone: median {}, max {} (a group takes at every step the smallest step any of its cases needs)",
        single_steps[single_steps.len() / 2],
        single_steps[single_steps.len() - 1]
    );
    let mut per_case_us = Vec::with_capacity(args.repeat);
    for _ in 0..args.repeat.max(1) {
        let start = Instant::now();
        let mut sink = 0.0;
        for g in &groups {
            let (red, _) = simulate_group(g, sim, &mut []).map_err(|e| anyhow::anyhow!("{}", e.error))?;
            sink += red[0].gamma_max;
        }
        std::hint::black_box(sink);
        per_case_us.push(start.elapsed().as_secs_f64() * 1e6 / guns.len() as f64);
    }
    per_case_us.sort_by(f64::total_cmp);
    let median = per_case_us[per_case_us.len() / 2];
    outln!(
        "median {:.2} µs per case (passes: min {:.2}, max {:.2}); {:.1} steps and {:.0} f evals per group of {}; largest difference from the single-case path {:.1e} ({} of case {})",
        median,
        per_case_us[0],
        per_case_us[per_case_us.len() - 1],
        steps as f64 / groups.len() as f64,
        evals as f64 / groups.len() as f64,
        lanes.min(guns.len()),
        worst.1,
        worst.0,
        worst.2
    );
    Ok(Outcome::Ok)
}

pub fn run(args: &BenchArgs) -> anyhow::Result<Outcome> {
    let sim = args.sim.simulation();
    if args.batched {
        return run_batched(args, &sim);
    }
    let cases = variants_with(&args.sets)?;
    if !args.sets.is_empty() {
        outln!("every case with {}", args.sets.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(", "));
    }
    for (_, g) in &cases {
        sim.validate(g.t_g)?;
    }
    let reference_sim = Simulation { rtol: sim.rtol * 1e-3, atol: sim.atol * 1e-3, ..sim };
    outln!(
        "backlash bench: {} cases, rtol = {:e}, atol = {:e}, t_end = {} s, one thread",
        cases.len(),
        sim.rtol,
        sim.atol,
        sim.t_end
    );
    outln!("{:<58} {:>8} {:>8} {:>10} {:>12}", "case", "steps", "rejects", "f evals", "max rel err");
    let mut worst = ("", 0.0, String::new());
    let mut total_steps = 0u64;
    let mut total_evals = 0u64;
    for (name, gun) in &cases {
        let r = simulate(gun, &sim, &mut [])?;
        let reference = simulate(gun, &reference_sim, &mut [])?;
        let (col, err) = max_rel_diff(&r.reductions, &reference.reductions);
        if err > worst.1 {
            worst = (col, err, name.clone());
        }
        total_steps += r.run.stats.accepted;
        total_evals += r.run.stats.evaluations;
        outln!(
            "{:<58} {:>8} {:>8} {:>10} {:>9.1e} {}",
            name,
            r.run.stats.accepted,
            r.run.stats.rejected,
            r.run.stats.evaluations,
            err,
            col
        );
    }
    let mut per_case_us = Vec::with_capacity(args.repeat);
    for _ in 0..args.repeat.max(1) {
        let start = Instant::now();
        let mut sink = 0.0;
        for (_, gun) in &cases {
            sink += simulate(gun, &sim, &mut [])?.reductions.gamma_max;
        }
        std::hint::black_box(sink);
        per_case_us.push(start.elapsed().as_secs_f64() * 1e6 / cases.len() as f64);
    }
    per_case_us.sort_by(f64::total_cmp);
    let median = per_case_us[per_case_us.len() / 2];
    let n = cases.len() as f64;
    outln!(
        "median {:.1} µs per case (passes: min {:.1}, max {:.1}); {:.1} steps and {:.0} f evals per case; worst reduction error {:.1e} ({} in `{}`)",
        median,
        per_case_us[0],
        per_case_us[per_case_us.len() - 1],
        total_steps as f64 / n,
        total_evals as f64 / n,
        worst.1,
        worst.0,
        worst.2
    );
    Ok(Outcome::Ok)
}
