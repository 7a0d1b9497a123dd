//! The Rust side of the Python binding's overhead benchmark
//! (`python/bench/overhead.py`): N single-case solves of the paper's gun in
//! a loop, as `backlash simulate --json` makes one (resolve the gun, check
//! the settings, solve, write the reductions as JSON), and the solve alone.
//!
//!     cargo run --release --example solve_loop -- [N]
//!
//! Prints microseconds per case for each, one per line.

use std::time::Instant;

use backlash::solve::Simulation;

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(10_000);
    let sim = Simulation::default();
    let mut sink = 0usize;
    let t = Instant::now();
    for _ in 0..n {
        let (_, gun) = backlash::gun::resolve(None, &[])?;
        sim.validate(gun.t_g)?;
        let r = backlash::reductions::simulate(&gun, &sim, &mut [])?;
        sink += serde_json::to_string(&r.reductions)?.len();
    }
    let whole = t.elapsed().as_secs_f64() / n as f64 * 1e6;
    let (_, gun) = backlash::gun::resolve(None, &[])?;
    let t = Instant::now();
    for _ in 0..n {
        let r = backlash::reductions::simulate(&gun, &sim, &mut [])?;
        sink += r.reductions.initial_direction as usize;
    }
    let solve = t.elapsed().as_secs_f64() / n as f64 * 1e6;
    println!("resolve+solve+json {whole:.2} us per case");
    println!("solve alone {solve:.2} us per case");
    eprintln!("({sink})");
    Ok(())
}
