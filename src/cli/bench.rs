//! `backlash bench`: solver speed on one core, with the accuracy of the
//! reductions at the tolerance benchmarked (against a 1000× tighter solve).

use std::time::Instant;

use clap::Args;

use super::{Outcome, SimArgs};
use crate::design;
use crate::gun::{spec, Gun};
use crate::integrator::ensemble::{Attempt, Ensemble};
use crate::integrator::DOP853;
use crate::model::ensemble::LaneModels;
use crate::model::group::Group;
use crate::model::{Bore, Gear, Model, Motion, Phase};
use crate::reductions::group::simulate_group;
use crate::reductions::Reducer;
use crate::reductions::{simulate, Reductions};
use crate::solve::Simulation;
use crate::solve::{ensemble, CaseError};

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
    /// Group size of `--batched`, lanes of `--ensemble` (default: the
    /// runner's).
    #[arg(long, value_name = "N")]
    pub lanes: Option<usize>,
    /// Time the ensemble solver instead: 2 048 guns each with its own
    /// kinematics (a Latin hypercube over K_b, F_f0, m, b, k, ζ, e, d: the
    /// ranges of `studies/bench_sampled.json`) in the runner's lanes, with
    /// their reductions; and its arithmetic alone, the vectorised attempts
    /// of as many lanes without events, observers or dense output.
    #[arg(long, conflicts_with = "batched")]
    pub ensemble: bool,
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

/// `--ensemble`'s guns: `n` points of a Latin hypercube (seed 37) over
/// `bench_sampled`'s ranges.
pub fn ensemble_variants(n: u32) -> Vec<Gun> {
    const RANGES: [(&str, f64, f64); 8] = [
        ("recoil.K_b", 1500.0, 3000.0),
        ("recoil.F_f0", 15000.0, 25000.0),
        ("m", 14.5, 16.5),
        ("b", 0.006, 0.014),
        ("k", 1.2e7, 2.4e7),
        ("zeta", 0.02, 0.3),
        ("e", -0.1, 0.1),
        ("d", -0.6, 0.6),
    ];
    let settings = design::Settings { kind: design::Kind::Lhs, n, dims: RANGES.len(), seed: 37, scramble: false };
    let unit = design::generate(&settings).expect("the bench design is valid");
    (0..unit.rows())
        .map(|i| {
            let mut v = spec::paper();
            for (&(key, lo, hi), &u) in RANGES.iter().zip(unit.row(i)) {
                spec::set_field(&mut v, key, serde_json::json!(lo + u * (hi - lo))).expect("bench fields exist");
            }
            Gun::from_json(&v).expect("bench variants are valid")
        })
        .collect()
}

fn run_ensemble(args: &BenchArgs, sim: &Simulation) -> anyhow::Result<Outcome> {
    const CASES: u32 = 2048;
    let guns = ensemble_variants(CASES);
    let lanes = args.lanes.unwrap_or(crate::runner::ENSEMBLE_LANES).max(1);
    outln!(
        "backlash bench --ensemble: {} guns (LHS over K_b, F_f0, m, b, k, ζ, e, d), {lanes} lanes, rtol = {:e}, atol = {:e}, t_end = {} s, one thread",
        guns.len(),
        sim.rtol,
        sim.atol,
        sim.t_end
    );
    for g in &guns {
        sim.validate(g.t_g)?;
    }
    // Each case alone: its attempts, for the arithmetic's share of a case,
    // the share of its steps in the bore, and its state at exit (where the
    // after-exit arithmetic is measured from).
    let mut attempts = 0u64;
    let (mut steps, mut in_bore) = (0u64, 0u64);
    let mut exits = Vec::with_capacity(guns.len());
    for g in &guns {
        let mut at_exit = ExitState::default();
        let r = simulate(g, sim, &mut [&mut at_exit])?;
        attempts += r.run.stats.accepted + r.run.stats.rejected;
        (steps, in_bore) = (steps + at_exit.steps, in_bore + at_exit.in_bore);
        exits.push(at_exit.exit.ok_or_else(|| anyhow::anyhow!("a bench case never left the bore"))?);
    }
    let per_case_attempts = attempts as f64 / guns.len() as f64;
    let bore_share = in_bore as f64 / steps as f64;
    // The solver as the runner uses it: every lane's reductions.
    let solve_all = || -> anyhow::Result<f64> {
        let mut failed: Option<String> = None;
        let mut sink = 0.0;
        let mut case = |i: usize| (Model::new(&guns[i]), Reducer::new(sim));
        let mut ended =
            |i: usize, model: Model, reducer: Reducer, outcome: Result<crate::solve::Run, CaseError>| match outcome {
                Ok(_) => sink += reducer.finish_for(&guns[i], &model).gamma_max,
                Err(e) => failed = Some(format!("case {i}: {e}")),
            };
        ensemble::run_ensemble(sim, lanes, guns.len(), &mut case, &mut ended);
        match failed {
            Some(e) => anyhow::bail!("the ensemble failed a bench case ({e})"),
            None => Ok(sink),
        }
    };
    let mut full_us = Vec::with_capacity(args.repeat);
    let mut lane_ns = Vec::with_capacity(args.repeat);
    let mut out_ns = Vec::with_capacity(args.repeat);
    let probe = lanes.min(guns.len());
    for _ in 0..args.repeat.max(1) {
        let start = Instant::now();
        std::hint::black_box(solve_all()?);
        full_us.push(start.elapsed().as_secs_f64() * 1e6 / guns.len() as f64);
        lane_ns.push(lane_arithmetic(&guns[..probe], None, sim)?);
        out_ns.push(lane_arithmetic(&guns[..probe], Some(&exits[..probe]), sim)?);
    }
    full_us.sort_by(f64::total_cmp);
    lane_ns.sort_by(f64::total_cmp);
    out_ns.sort_by(f64::total_cmp);
    let (full, ns, out) = (full_us[full_us.len() / 2], lane_ns[lane_ns.len() / 2], out_ns[out_ns.len() / 2]);
    let mixed = bore_share * ns + (1.0 - bore_share) * out;
    let limit = mixed * per_case_attempts / 1e3;
    outln!(
        "arithmetic alone, in the bore: median {ns:.1} ns per lane attempt (passes: min {:.1}, max {:.1}); after exit: {out:.1} (min {:.1}, max {:.1})",
        lane_ns[0],
        lane_ns[lane_ns.len() - 1],
        out_ns[0],
        out_ns[out_ns.len() - 1]
    );
    outln!(
        "arithmetic alone: {:.1} % of the steps in the bore, so {mixed:.1} ns per lane attempt × {per_case_attempts:.1} attempts per case alone = {limit:.2} µs per case",
        100.0 * bore_share
    );
    outln!(
        "median {full:.2} µs per case (passes: min {:.2}, max {:.2}); the arithmetic is {:.0} % of it",
        full_us[0],
        full_us[full_us.len() - 1],
        100.0 * limit / full
    );
    Ok(Outcome::Ok)
}

/// Where a case alone leaves the bore, and how many of its steps lie in it.
#[derive(Default)]
struct ExitState {
    exit: Option<(f64, crate::model::State)>,
    steps: u64,
    in_bore: u64,
}

impl crate::solve::Observer for ExitState {
    fn wants_dense(&mut self, _: &crate::solve::Ends) -> bool {
        false
    }
    fn segment(&mut self, seg: &crate::solve::Segment) {
        self.steps += 1;
        self.in_bore += u64::from(seg.phase.bore == Bore::In);
    }
    fn exit(&mut self, t: f64, y: &crate::model::State) {
        self.exit = Some((t, *y));
    }
}

/// The ensemble's vectorised passes alone: `guns` in lanes from their start
/// (or, with `exits`, from where each leaves the bore, in recoil, the lanes
/// partitioned as the driver partitions them), 60 attempts each (every
/// stage's sums and right-hand side, the error norm, the controller and the
/// commit), each accepted step followed by the next (towards a stop no lane
/// reaches in them) and nothing else: no events, phases, observers or dense
/// output. Nanoseconds per lane attempt.
fn lane_arithmetic(
    guns: &[Gun],
    exits: Option<&[(f64, crate::model::State)]>,
    sim: &Simulation,
) -> anyhow::Result<f64> {
    const ATTEMPTS: usize = 60;
    let t_stop = 1e3 * sim.t_end;
    let n = guns.len();
    let mut ens: Ensemble<6> = Ensemble::new(&DOP853, sim.settings(), n);
    let mut models = LaneModels::new(ens.capacity());
    for (l, g) in guns.iter().enumerate() {
        let model = Model::new(g);
        let (phase, t, y) = match exits {
            None => (model.initial_phase(), 0.0, model.initial_state()),
            Some(e) => (Phase { bore: Bore::Out, motion: Motion::Recoil, gear: Gear::Linear }, e[l].0, e[l].1),
        };
        ens.start(l, &mut |t: f64, y: &crate::model::State| model.rhs(phase, t, y), t, y, sim.t_end)?;
        ens.begin_step(l, t_stop)?;
        models.set(l, model, phase);
    }
    if exits.is_some() {
        models.set_out_from(0);
    }
    let mut out = Vec::with_capacity(n);
    let start = Instant::now();
    for _ in 0..ATTEMPTS {
        ens.attempt_all(n, &mut models);
        ens.conclude_all(n, &mut out);
        for (l, o) in out.iter().enumerate() {
            if matches!(o, Ok(Attempt::Accepted)) {
                ens.begin_step(l, t_stop)?;
            }
        }
    }
    Ok(start.elapsed().as_secs_f64() * 1e9 / (ATTEMPTS * n) as f64)
}

pub fn run(args: &BenchArgs) -> anyhow::Result<Outcome> {
    let sim = args.sim.simulation();
    if args.lanes.is_some() && !(args.batched || args.ensemble) {
        return Err(
            super::InputError("--lanes sets the lanes of --batched or --ensemble; give one of them".into()).into()
        );
    }
    if args.batched {
        return run_batched(args, &sim);
    }
    if args.ensemble {
        return run_ensemble(args, &sim);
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
