//! Every compiled version of the vector kernels gives the same bits.
//!
//! The hot loops are compiled for AVX-512, AVX2+FMA and the x86-64 baseline
//! and chosen at run time by the CPU's features (`multiversion`). This test
//! runs a probe (this test binary again, `kernel_bits_probe`) on this CPU
//! and under `qemu-x86_64` emulating a baseline CPU (Nehalem: no AVX, no
//! FMA) and an AVX2+FMA one (Haswell): each probe solves one case alone and
//! a study in groups with series, a sampled study in ensemble lanes and
//! rounds with their own charges, solved in lanes of charges (every kernel:
//! stage combinations, γ̈, the charge's pressure and burning rates,
//! error sums, interpolation, extremum screening, the tables' statistics)
//! and prints a digest of every bit of the results. The digests must be
//! equal, and each probe must have seen the features its CPU model has (so
//! that the versions compared really differ). QEMU does not emulate
//! AVX-512; the AVX-512 version runs only where the CPU has it (this test
//! says which versions it compared).

use std::hash::{Hash, Hasher};
use std::path::Path;
use std::process::Command;

use backlash::gun::Gun;
use backlash::solve::Simulation;

const STUDY: &str = r#"{
  "name": "kernels",
  "grid": {
    "k": [1.2e7, 2.4e7],
    "zeta": [0.02, 0.3],
    "e": [-0.1, 0.05, 0.1],
    "d": [-0.6, 0.1, 0.6],
    "bore_moment": ["paper", "gas_momentum"]
  },
  "series": { "dt": 1e-3 },
  "simulation": { "accuracy": false }
}"#;

/// Sampled guns, each with its own kinematics: solved in ensemble lanes.
const SAMPLED: &str = r#"{
  "name": "sampled",
  "sample": {
    "design": "lhs",
    "n": 96,
    "seed": 5,
    "params": {
      "recoil.K_b": { "uniform": [1500, 3000] },
      "recoil.F_f0": { "uniform": [1e4, 3e5] },
      "m": { "uniform": [14.5, 16.5] },
      "b": { "uniform": [0.006, 0.014] },
      "k": { "uniform": [1.2e7, 2.4e7] },
      "zeta": { "uniform": [0.02, 0.3] },
      "e": { "uniform": [-0.1, 0.1] },
      "d": { "uniform": [-0.6, 0.6] }
    }
  },
  "simulation": { "accuracy": false }
}"#;

/// Rounds of the charge-driven gun, each with its own charge: their
/// charges solved side by side in lanes (the charge's right-hand side
/// kernels), then the rounds in ensemble lanes. `GUN` is the committed gun.
const CHARGES: &str = r#"{
  "name": "charges",
  "gun": "GUN",
  "sample": {
    "design": "lhs",
    "n": 24,
    "seed": 7,
    "params": {
      "pressure.interior_ballistics.charge_temperature": { "uniform": [233.15, 333.15] },
      "pressure.interior_ballistics.powders.0.omega": { "uniform": [5.0, 6.0] },
      "pressure.interior_ballistics.shot_start_pressure": { "uniform": [2e7, 4e7] },
      "m": { "uniform": [15, 16.5] }
    }
  },
  "simulation": { "accuracy": false }
}"#;

fn digest_file(h: &mut std::collections::hash_map::DefaultHasher, path: &Path) {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).hash(h);
}

/// Not a test of its own: what each CPU model's run prints.
#[test]
#[ignore = "run by every_kernel_version_gives_the_same_bits"]
fn kernel_bits_probe() {
    let features = format!(
        "avx2={} fma={} avx512f={} avx512vl={}",
        is_x86_feature_detected!("avx2"),
        is_x86_feature_detected!("fma"),
        is_x86_feature_detected!("avx512f"),
        is_x86_feature_detected!("avx512vl"),
    );
    let mut h = std::collections::hash_map::DefaultHasher::new();
    // One case alone.
    let r = backlash::reductions::simulate(&Gun::paper(), &Simulation::default(), &mut []).expect("the paper's gun");
    for (_, v) in r.reductions.values() {
        v.to_bits().hash(&mut h);
    }
    // A study, in groups, with series.
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("kernels.json");
    std::fs::write(&study, STUDY).unwrap();
    let plan = backlash::study::Plan::from_file(&study).unwrap();
    let out = dir.path().join("out");
    backlash::runner::run(&plan, &backlash::runner::RunOptions::new(out.clone(), 1, false)).unwrap();
    digest_file(&mut h, &out.join("kernels/cases.parquet"));
    digest_file(&mut h, &out.join("kernels/series.parquet"));
    // A study in ensemble lanes (every kernel of the lanes: stages, error
    // sums and controller, the lanes' right-hand side with its exponential,
    // the gathered dense outputs).
    let sampled = dir.path().join("sampled.json");
    std::fs::write(&sampled, SAMPLED).unwrap();
    let plan = backlash::study::Plan::from_file(&sampled).unwrap();
    backlash::runner::run(&plan, &backlash::runner::RunOptions::new(out.clone(), 1, false)).unwrap();
    digest_file(&mut h, &out.join("sampled/cases.parquet"));
    // Rounds with their own charges (the charges' lanes and kernels).
    let gun = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/guns/charge_14_7.json");
    let charges = dir.path().join("charges.json");
    std::fs::write(&charges, CHARGES.replace("GUN", &gun.display().to_string())).unwrap();
    let plan = backlash::study::Plan::from_file(&charges).unwrap();
    backlash::runner::run(&plan, &backlash::runner::RunOptions::new(out.clone(), 1, false)).unwrap();
    digest_file(&mut h, &out.join("charges/cases.parquet"));
    println!("\nPROBE {features} bits={:016x}", h.finish());
}

/// The probe's line, run as `runner` (empty: natively).
fn probe(runner: &[&str]) -> (String, String) {
    let exe = std::env::current_exe().unwrap();
    let mut cmd = match runner.split_first() {
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(&exe);
            c
        }
        None => Command::new(&exe),
    };
    let out = cmd
        .args(["--exact", "kernel_bits_probe", "--ignored", "--nocapture", "--test-threads=1"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run the probe {runner:?}: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "the probe under {runner:?} failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = text.lines().find(|l| l.starts_with("PROBE ")).unwrap_or_else(|| panic!("no probe line:\n{text}"));
    let (features, bits) = line["PROBE ".len()..].rsplit_once(" bits=").unwrap();
    (features.to_string(), bits.to_string())
}

fn qemu() -> Option<&'static str> {
    let found = Command::new("qemu-x86_64").arg("-version").output().is_ok_and(|o| o.status.success());
    found.then_some("qemu-x86_64")
}

#[test]
fn every_kernel_version_gives_the_same_bits() {
    let (native_features, native) = probe(&[]);
    let mut compared = vec![format!("this CPU ({native_features})")];
    match qemu() {
        Some(q) => {
            let (f, bits) = probe(&[q, "-cpu", "Nehalem"]);
            assert!(f.contains("avx2=false") && f.contains("fma=false"), "Nehalem is the baseline: {f}");
            assert_eq!(bits, native, "the baseline version (emulated Nehalem) differs from this CPU's");
            compared.push("the x86-64 baseline (emulated Nehalem)".into());
            let (f, bits) = probe(&[q, "-cpu", "Haswell"]);
            assert!(f.contains("avx2=true") && f.contains("fma=true") && f.contains("avx512f=false"), "Haswell: {f}");
            assert_eq!(bits, native, "the AVX2+FMA version (emulated Haswell) differs from this CPU's");
            compared.push("AVX2+FMA (emulated Haswell)".into());
        }
        None => {
            // CI installs QEMU (.ci/run); elsewhere the test says what it
            // could not compare.
            assert!(std::env::var_os("CI").is_none(), "qemu-x86_64 is needed in CI to compare the kernel versions");
            eprintln!("qemu-x86_64 not installed: only this CPU's kernel version was run (apt-get install qemu-user)");
        }
    }
    if !native_features.contains("avx512f=true") {
        eprintln!("this CPU has no AVX-512 and QEMU does not emulate it: the AVX-512 version was not run");
    }
    eprintln!("compared: {}", compared.join(", "));
}
