//! Interior ballistics (`docs/model.md`, section 11): the specification's
//! sanity values, the closed vessel's closed form, convergence against a
//! tight solve, the charge as a study's field, and every bad charge refused
//! with its field named and nothing written.

use std::path::{Path, PathBuf};
use std::process::Command;

use assert_cmd::cargo::CommandCargoExt;
use backlash::gun::{resolve, Gun, Pressure};
use backlash::model::group::kinematic_key;
use backlash::reductions::{simulate, Reductions};
use backlash::solve::Simulation;

const C14: &str = r#"{"interior_ballistics": {"chamber_volume": 0.0125, "travel": 4.5, "powders": [{"powder": "14/7", "omega": 5.5}]}}"#;

fn gun(pressure: &str, sets: &[(&str, &str)]) -> Gun {
    let mut all = vec![("pressure".to_string(), pressure.to_string())];
    all.extend(sets.iter().map(|(k, v)| (k.to_string(), v.to_string())));
    resolve(None, &all).unwrap().1
}

fn charge(g: &Gun) -> &backlash::ballistics::Trajectory {
    match &g.pressure {
        Pressure::Charge(c) => c,
        _ => panic!("a charge"),
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn solve(g: &Gun, sim: &Simulation) -> Reductions {
    simulate(g, sim, &mut []).unwrap().reductions
}

#[test]
fn the_reference_charge_meets_its_sanity_values() {
    let g = gun(C14, &[]);
    let c = charge(&g);
    let r = solve(&g, &Simulation::default());
    let scale = 2.0917316e-3;
    for (name, got, want) in [
        ("omega_ig", c.omega_ig, 0.034775518),
        ("phi", c.phi, 1.1382644341),
        ("t_ignition", r.t_ignition, 7.2911751e-3),
        ("t_exit", r.t_exit, 1.16303579e-2),
        ("muzzle_velocity", r.muzzle_velocity, 864.04778),
        ("p_max", r.p_max, 3.2637870e8),
        ("t_p_max", r.t_p_max, 6.1958804e-3),
        ("p_exit", r.p_exit, 9.4842844e7),
        ("psi_exit", r.psi_exit, 1.0),
        ("F(t_g)", g.bore_force(g.t_g), 770111.93),
        ("gamma_dot_exit", r.gamma_dot_exit, 0.21379670),
        ("recoil_length", r.recoil_length, 1.0279000),
        ("t_recoil", r.t_recoil, 0.21683942),
        ("frequency_hz", r.frequency_hz, 11.850057),
    ] {
        eprintln!("{name}: {got} against {want}: {:.1e}", rel(got, want));
        assert!(rel(got, want) <= 1e-7, "{name}: {got} against {want}");
    }
    // Angles to 1e-7 of their scale.
    for (name, got, want) in [
        ("gamma_max", r.gamma_max, 2.0917316e-3),
        ("gamma_min", r.gamma_min, -6.6142371e-4),
        ("gamma_exit", r.gamma_exit, 8.7780958e-4),
        ("jump", r.jump, 1.9912725e-3),
    ] {
        assert!((got - want).abs() <= 1e-7 * scale, "{name}: {got} against {want}");
    }
    // t_g and ω come from the charge.
    assert_eq!(g.t_g, r.t_exit);
    assert_eq!(g.omega, c.omega);

    let tr = gun(&C14.replace("14/7", "18/1 tr"), &[]);
    let r = solve(&tr, &Simulation::default());
    for (name, got, want) in [
        ("t_ignition", r.t_ignition, 6.0673455e-3),
        ("t_exit", r.t_exit, 1.10721448e-2),
        ("muzzle_velocity", r.muzzle_velocity, 883.02321),
        ("p_max", r.p_max, 3.6561492e8),
    ] {
        assert!(rel(got, want) <= 1e-7, "18/1 tr {name}: {got} against {want}");
    }

    let beta = gun(&C14.replace(r#""travel": 4.5"#, r#""travel": 4.5, "after_effect_beta": 1.5"#), &[]);
    let r = solve(&beta, &Simulation::default());
    assert!(rel(beta.b, 6.2098901e-3) <= 1e-7, "b {}", beta.b);
    assert!(rel(r.recoil_length, 0.93785802) <= 1e-7, "recoil_length {}", r.recoil_length);
    assert!((r.gamma_max - 2.1641993e-3).abs() <= 1e-7 * 2.1641993e-3, "gamma_max {}", r.gamma_max);
}

#[test]
fn a_closed_vessel_burns_at_the_closed_form_pressure() {
    // One tubular powder, an igniter of its own gas, and a shot-start
    // pressure at 90 % of the closed vessel's final pressure: through the
    // preliminary period T = T_p and p follows the closed form in ψ alone.
    let (f, b, k, tp, delta, omega, w0) = (1.008e6, 1.006e-3, 1.223, 2935.0, 1600.0, 5.5, 0.0125);
    let closed = |omega_ig: f64, psi: f64| {
        f * (omega_ig + omega * psi) / (w0 - omega / delta - omega_ig * b - (b - 1.0 / delta) * omega * psi)
    };
    let powder = format!(
        r#"{{"omega": {omega}, "f": {f}, "b": {b}, "delta": {delta}, "k": {k}, "T_p": {tp}, "I_e": 1.1e6,
            "z_e": 1, "kappa_1": 1, "lambda_1": 0, "k_I": 0, "k_f": 0}}"#
    );
    let igniter = format!(r#"{{"pressure": 1e6, "f": {f}, "b": {b}, "k": {k}, "T": {tp}}}"#);
    let omega_ig = 1e6 / f * (w0 - omega / delta) / (1.0 + b * 1e6 / f);
    let p_final = closed(omega_ig, 1.0);
    let ib = format!(
        r#"{{"interior_ballistics": {{"chamber_volume": {w0}, "travel": 4.5, "shot_start_pressure": {},
            "igniter": {igniter}, "powders": [{powder}]}}}}"#,
        0.9 * p_final
    );
    let g = gun(&ib, &[]);
    let c = &backlash::ballistics::Trajectory::solve_at(&charge(&g).charge, backlash::ballistics::RTOL, true).unwrap();
    assert!(rel(c.omega_ig, omega_ig) <= 1e-14);
    let mut worst: f64 = 0.0;
    let n = 400;
    for i in 0..=n {
        let t = c.t_ignition * i as f64 / n as f64;
        let (p, psi) = c.preliminary(t).unwrap();
        let d = rel(p, closed(omega_ig, psi));
        worst = worst.max(d);
        assert!(d <= 1e-10, "t = {t}: p = {p}, closed form {} at ψ = {psi}", closed(omega_ig, psi));
    }
    let (p_end, psi_end) = c.preliminary(c.t_ignition).unwrap();
    eprintln!("closed vessel: {n} points, largest relative difference {worst:.1e}; shot start at ψ = {psi_end:.6}");
    // Most of the powder burns at constant volume, and the shot starts at p0.
    assert!(psi_end > 0.85, "ψ at shot start {psi_end}");
    // (The shot start is located to 1e-15 s, where p rises at ~1e11 Pa/s.)
    assert!(rel(p_end, 0.9 * p_final) <= 1e-10, "p at the shot start {p_end}");
}

/// The charge's figures (t_exit, v(t_g), p_max, t_p_max, p_exit, t_ignition)
/// at its working tolerance against a 100× tighter solve, as BENCHMARKS.md states.
const CHARGE_CONVERGENCE: f64 = 8.0e-12;

/// The figures of the charge at the default tolerance against rtol 1e-12
/// (BENCHMARKS.md states the measured differences; each is asserted at 3×).
#[test]
fn the_charge_s_figures_converge_to_a_tight_solve() {
    let tight = Simulation { rtol: 1e-12, atol: 1e-16, ..Simulation::default() };
    // The charge itself is solved at rtol 1e-12 whatever the study's
    // tolerance (its figures are then the same bits at both); these are the
    // columns the model's own integration moves.
    let bounds = [
        // column, measured here (relative; angles to γ's scale)
        ("muzzle_velocity", 7.0e-9),
        ("recoil_length", 2.7e-9),
        ("gamma_max", 2.0e-8),
        ("gamma_exit", 3.4e-9),
        ("jump", 9.8e-9),
    ];
    let mut worst = vec![0.0f64; bounds.len()];
    for pressure in
        [C14.to_string(), C14.replace("14/7", "18/1 tr"), C14.replace("4.5", "4.5, \"charge_temperature\": 233.15")]
    {
        let g = gun(&pressure, &[]);
        let (a, b) = (solve(&g, &Simulation::default()), solve(&g, &tight));
        let (va, vb) = (a.values(), b.values());
        for (i, (name, _)) in bounds.iter().enumerate() {
            let x = va.iter().find(|(n, _)| n == name).unwrap().1;
            let y = vb.iter().find(|(n, _)| n == name).unwrap().1;
            let d = if name.starts_with("gamma") || *name == "jump" { (x - y).abs() / b.abs_max } else { rel(x, y) };
            worst[i] = worst[i].max(d);
        }
    }
    // The charge's own solve (rtol 1e-12) against rtol 1e-14.
    let mut own: f64 = 0.0;
    for pressure in [C14.to_string(), C14.replace("14/7", "18/1 tr")] {
        let g = gun(&pressure, &[]);
        let c = charge(&g);
        let t = backlash::ballistics::Trajectory::solve_at(&c.charge, 1e-14, false).unwrap();
        for (a, b) in [
            (c.t_exit, t.t_exit),
            (c.v_exit, t.v_exit),
            (c.p_max, t.p_max),
            (c.t_p_max, t.t_p_max),
            (c.p_exit, t.p_exit),
            (c.t_ignition, t.t_ignition),
        ] {
            own = own.max(rel(a, b));
        }
    }
    eprintln!("the charge at rtol 1e-12 against 1e-14: {own:.2e} (stated {CHARGE_CONVERGENCE:.1e})");
    assert!(own <= 3.0 * CHARGE_CONVERGENCE || std::env::var_os("MEASURE").is_some());
    for ((name, measured), w) in bounds.iter().zip(&worst) {
        eprintln!("{name}: default against rtol 1e-12: {w:.2e} (stated {measured:.1e})");
        if std::env::var_os("MEASURE").is_none() {
            assert!(*w <= 3.0 * measured, "{name}: {w:.2e}, more than 3× the stated {measured:.1e}");
        }
    }
}

#[test]
fn a_grid_over_the_elevating_part_shares_the_charge_and_the_charge_is_part_of_the_key() {
    let a = gun(C14, &[("k", "2e7")]);
    let b = gun(C14, &[("e", "-0.01"), ("zeta", "0.2")]);
    assert_eq!(kinematic_key(&a), kinematic_key(&b), "a k × ζ × e × d grid shares one kinematics");
    let cold = gun(C14, &[("pressure.interior_ballistics.charge_temperature", "233.15")]);
    let heavy = gun(C14, &[("pressure.interior_ballistics.powders.0.omega", "5.6")]);
    let quintic = Gun::paper();
    for other in [&cold, &heavy, &quintic] {
        assert_ne!(kinematic_key(&a), kinematic_key(other));
    }
    // A colder charge burns slower: later, at lower speed and pressure.
    let (ra, rc) = (solve(&a, &Simulation::default()), solve(&cold, &Simulation::default()));
    assert!(rc.t_exit > ra.t_exit && rc.muzzle_velocity < ra.muzzle_velocity && rc.p_max < ra.p_max);
}

fn backlash() -> Command {
    Command::cargo_bin("backlash").unwrap()
}

/// Runs `simulate` on a gun file holding `pressure` (and `extra` fields),
/// expecting exit 2 with every one of `needles` in the message.
fn refused(pressure: &str, extra: &str, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("gun.json");
    std::fs::write(&file, format!(r#"{{"pressure": {pressure}{extra}}}"#)).unwrap();
    let o = backlash().args(["simulate", "--gun"]).arg(&file).current_dir(dir.path()).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{pressure}{extra}: {err}");
    for n in needles {
        assert!(err.contains(n), "{pressure}{extra}: `{n}` not in {err}");
    }
    // Nothing written beside the gun file.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn every_bad_charge_exits_2_naming_the_field_and_the_fix() {
    let with = |from: &str, to: &str| C14.replace(from, to);
    refused(&with("\"travel\": 4.5", "\"travel\": 0"), "", &["pressure.interior_ballistics.travel", "> 0, got 0"]);
    refused(&with("\"travel\": 4.5", "\"travel\": -1"), "", &["pressure.interior_ballistics.travel"]);
    refused(
        &with("0.0125", "0.003"),
        "",
        &["pressure.interior_ballistics.chamber_volume", "not larger than the powders' own volume", "3.437500e-3"],
    );
    refused(
        &with("\"travel\": 4.5", "\"travel\": 4.5, \"shot_start_pressure\": 5e9"),
        "",
        &["pressure.interior_ballistics", "the charge burns out at p = ", "< p0 = 5.000000e9"],
    );
    refused(
        &with("\"travel\": 4.5", "\"travel\": 1e7"),
        "",
        &["pressure.interior_ballistics", "does not reach the muzzle", "shorten `travel`"],
    );
    refused(&with("\"omega\": 5.5", "\"omega\": -5.5"), "", &["pressure.interior_ballistics.powders.0.omega", "> 0"]);
    refused(
        &with("\"omega\": 5.5", "\"omega\": 5.5, \"k\": 1"),
        "",
        &["pressure.interior_ballistics.powders.0.k", "> 1"],
    );
    refused(
        &with("\"travel\": 4.5", "\"travel\": 4.5, \"igniter\": {\"k\": 0.9}"),
        "",
        &["pressure.interior_ballistics.igniter.k", "> 1"],
    );
    refused(
        &with("\"omega\": 5.5", "\"omega\": 5.5, \"z_e\": 0.9"),
        "",
        &["pressure.interior_ballistics.powders.0.z_e", "≥ 1"],
    );
    refused(&with("14/7", "14/8"), "", &["pressure.interior_ballistics.powders.0.powder", "\"18/1 tr\", \"14/7\""]);
    refused(C14, r#", "t_g": 0.009"#, &["`t_g` and `pressure.interior_ballistics` are both given", "remove `t_g`"]);
    refused(C14, r#", "omega": 5.5"#, &["`omega`", "remove `omega`"]);
    refused(
        &with("\"powder\": \"14/7\", ", ""),
        "",
        &["pressure.interior_ballistics.powders.0.f", "missing", "name a bundled powder"],
    );
    refused(
        &with("\"travel\": 4.5", "\"travel\": 4.5, \"charge_temperature\": 15"),
        "",
        &["charge_temperature", "15 °C is 288.15 K"],
    );
    refused(&with("\"travel\"", "\"travle\""), "", &["pressure.interior_ballistics", "travle"]);
}

#[test]
fn t_g_set_on_a_charged_gun_is_refused_and_a_charge_field_on_the_quintic_too() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("gun.json");
    std::fs::write(&file, format!(r#"{{"pressure": {C14}}}"#)).unwrap();
    let o = backlash().args(["simulate", "--gun"]).arg(&file).args(["--set", "t_g=0.01"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("`t_g` and `pressure.interior_ballistics` are both given"));
    // t_g given in a gun file, the charge by --set: still both.
    std::fs::write(&file, r#"{"t_g": 0.0095}"#).unwrap();
    let o =
        backlash().args(["simulate", "--gun"]).arg(&file).arg("--set").arg(format!("pressure={C14}")).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("`t_g` and `pressure.interior_ballistics` are both given"));
    let o = backlash().args(["simulate", "--set", "pressure.interior_ballistics.travel=4"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not interior ballistics"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_study_sweeps_and_samples_the_charge_by_its_dotted_paths() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(
        &study,
        format!(
            r#"{{"name": "s", "gun": {{"pressure": {C14}}},
               "grid": {{"pressure.interior_ballistics.charge_temperature": [233.15, 293.15, 323.15],
                         "pressure.interior_ballistics.powders.0.omega": [5.4, 5.5], "k": [1.6e7, 2e7]}}}}"#
        ),
    )
    .unwrap();
    let o = backlash().args(["run", "--quiet", "-o"]).arg(dir.path().join("out")).arg(&study).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = backlash::output::parquet::read(&dir.path().join("out/s/cases.parquet")).unwrap();
    let col = |n: &str| t.column(n).unwrap().f64().unwrap().into_no_null_iter().collect::<Vec<f64>>();
    let (temp, omega, v0, tex) = (
        col("pressure.interior_ballistics.charge_temperature"),
        col("pressure.interior_ballistics.powders.0.omega"),
        col("muzzle_velocity"),
        col("t_exit"),
    );
    assert_eq!(temp.len(), 12);
    // Each row is its own charge solved alone.
    for i in 0..12 {
        let g = gun(
            C14,
            &[
                ("pressure.interior_ballistics.charge_temperature", &temp[i].to_string()),
                ("pressure.interior_ballistics.powders.0.omega", &omega[i].to_string()),
                ("k", &col("k")[i].to_string()),
            ],
        );
        let r = solve(&g, &Simulation::default());
        // The group's arithmetic agrees with one case's to rounding.
        // The group's shared steps are not the single case's: v(t_g) agrees
        // to the integrator's tolerance (rtol 1e-8), t_g exactly.
        assert!(rel(v0[i], r.muzzle_velocity) <= 1e-7, "row {i}: {} against {}", v0[i], r.muzzle_velocity);
        assert_eq!(tex[i], r.t_exit, "row {i}");
    }
    // Warmer and heavier charges are faster.
    assert!(v0[0] < v0[4] && v0[4] < v0[8], "{v0:?}");
    assert!(v0[0] < v0[2], "{v0:?}");
}

/// A study of `n` rounds of the reference charge with `params` sampled
/// (an LHS of `seed`) and `extra` keys, written as DIR/NAME.json.
fn sampled_charge(dir: &Path, name: &str, n: u32, seed: u64, params: &str, extra: &str) -> PathBuf {
    let study = dir.join(format!("{name}.json"));
    let text = format!(
        r#"{{"name": "{name}", "gun": {{"pressure": {C14}}},
           "sample": {{"design": "lhs", "n": {n}, "seed": {seed}, "params": {{{params}}}}}{extra}}}"#
    );
    std::fs::write(&study, text).unwrap();
    study
}

/// `backlash run ARGS -o OUT STUDY` exits 2 with exactly `error: ERROR`
/// and writes no table.
fn run_refused(study: &Path, out: &Path, args: &[&str], error: &str) {
    let o = backlash().arg("run").args(args).arg("-o").arg(out).arg(study).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim(), format!("error: {error}"), "{args:?}");
    let name = study.file_stem().unwrap();
    assert!(!out.join(name).join("cases.parquet").exists() && !out.join(name).join("study.json").exists());
}

#[test]
fn a_run_checks_a_sampled_charge_s_rounds_as_it_solves_them_with_the_error_resolving_gives() {
    // 30 000 rounds whose shot-start pressure is sampled: a few lie above
    // the pressure the charge burns out at, the first (case 8997) in the
    // fifth chunk. A run checks these cases itself, each charge solved
    // once; it must refuse the study as resolving it does, name the same
    // first invalid case whatever the threads, and write no table.
    let dir = tempfile::tempdir().unwrap();
    let params = r#""pressure.interior_ballistics.shot_start_pressure": {"normal": [5.1e8, 0.75e8]}"#;
    let study = sampled_charge(dir.path(), "rounds", 30000, 1, params, "");
    let resolved = backlash::study::Plan::from_file(&study).unwrap_err().to_string();
    assert!(resolved.contains("case 8997 ") && resolved.contains("never starts"), "{resolved}");
    for jobs in ["1", "2"] {
        run_refused(&study, &dir.path().join(format!("out{jobs}")), &["--quiet", "--jobs", jobs], &resolved);
    }
    // A dry run checks every case first, as resolving does.
    run_refused(&study, &dir.path().join("dry"), &["--dry-run"], &resolved);
}

#[test]
fn a_run_that_checks_its_rounds_names_simulation_t_end_where_resolving_does() {
    // Cold rounds take longer in the bore than the horizon: the error is
    // the study's `simulation.t_end`, located in its text, as resolving it
    // gives.
    let dir = tempfile::tempdir().unwrap();
    let params = r#""pressure.interior_ballistics.charge_temperature": {"uniform": [233.15, 323.15]}"#;
    let study = sampled_charge(dir.path(), "cold", 3000, 4, params, ",\n \"simulation\": {\"t_end\": 0.0122}");
    let resolved = backlash::study::Plan::from_file(&study).unwrap_err().to_string();
    assert!(
        resolved.contains("`simulation.t_end` (line 3, column") && resolved.contains("the bore time of case"),
        "{resolved}"
    );
    run_refused(&study, &dir.path().join("out"), &["--quiet"], &resolved);
}

#[test]
fn charges_solved_together_give_every_case_the_gun_it_has_alone() {
    // 1 500 rounds, each with its own charge (temperature, powder mass,
    // shot-start pressure, projectile mass), a few of which never start:
    // the plan builds them in tasks whose charges are solved side by side
    // in lanes. Each case must be the case built alone, to the bit, and
    // each invalid one must fail as it does alone.
    let dir = tempfile::tempdir().unwrap();
    let params = r#""pressure.interior_ballistics.charge_temperature": {"uniform": [223.15, 343.15]},
        "pressure.interior_ballistics.powders.0.omega": {"uniform": [4.5, 6.5]},
        "pressure.interior_ballistics.shot_start_pressure": {"normal": [5.2e8, 1.0e8]},
        "m": {"uniform": [14, 17]}"#;
    let study = sampled_charge(dir.path(), "together", 1500, 3, params, "");
    let plan = backlash::study::Plan::from_file_checking(&study, backlash::study::Cases::None).unwrap();
    let together = plan.cases(0..plan.n_cases);
    let (mut ok, mut failed) = (0, 0);
    for (i, case) in together.iter().enumerate() {
        let alone = plan.case(i as u64);
        assert_eq!(case.id, alone.id);
        match (&case.gun, &alone.gun) {
            (Ok(a), Ok(b)) => {
                ok += 1;
                let (fa, fb) = (a.pressure_figures(), b.pressure_figures());
                let bits = |f: &backlash::gun::PressureFigures, g: &Gun| {
                    let mut v =
                        vec![f.p_max, f.t_p_max, f.p_exit, f.psi_exit, f.t_exit, f.t_ignition, g.t_g, g.omega, g.b];
                    v.extend((0..=500).map(|k| g.bore_force(g.t_g * (k as f64 / 500.0))));
                    v.into_iter().map(f64::to_bits).collect::<Vec<_>>()
                };
                assert!(bits(&fa, a) == bits(&fb, b), "case {i}: its gun differs from the gun built alone");
            }
            (Err(a), Err(b)) => {
                failed += 1;
                assert_eq!(a.to_string(), b.to_string(), "case {i}");
            }
            (a, b) => panic!("case {i}: {:?} against {:?}", a.as_ref().err(), b.as_ref().err()),
        }
    }
    assert!(ok > 700 && failed > 20, "{ok} valid, {failed} invalid: the sample covers both");
}

#[test]
fn a_study_whose_charges_differ_is_cut_in_smaller_chunks_and_solved_in_memory_as_it_runs() {
    // Two charges × 1 100 values of k: 2 200 cases in two groups that share
    // their charge's kinematics. Their chunks are 2 048 cases (a chunk's
    // guns hold a trajectory each), so the second group is cut by the first
    // chunk's end; solving the plan in memory (reproduce's variants,
    // what-if claims) must cut it the same way and give the run's bits.
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("two.json");
    let text = format!(
        r#"{{"name": "two", "gun": {{"pressure": {C14}}},
           "grid": {{"pressure.interior_ballistics.charge_temperature": [253.15, 313.15],
                     "k": {{"linspace": [1.2e7, 2.4e7, 1100]}}}}}}"#
    );
    std::fs::write(&study, text).unwrap();
    let plan = backlash::study::Plan::from_file(&study).unwrap();
    assert_eq!(backlash::runner::chunk_size(&plan), 2048);
    let o = backlash()
        .args(["run", "--quiet", "--jobs", "2", "-o"])
        .arg(dir.path().join("out"))
        .arg(&study)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = backlash::output::parquet::read(&dir.path().join("out/two/cases.parquet")).unwrap();
    let col = |n: &str| t.column(n).unwrap().f64().unwrap().into_no_null_iter().collect::<Vec<f64>>();
    let (gamma_max, gamma_exit) = (col("gamma_max"), col("gamma_exit"));
    let reductions = |rows: Vec<backlash::output::parquet::CaseRow>| -> Vec<(f64, f64)> {
        rows.into_iter().map(|r| r.outcome.map(|x| (x.gamma_max, x.gamma_exit)).unwrap()).collect()
    };
    let in_memory = reductions(backlash::runner::run_in_memory(&plan, 2).unwrap());
    assert_eq!(in_memory.len(), 2200);
    for (i, &(g, e)) in in_memory.iter().enumerate() {
        assert_eq!((g.to_bits(), e.to_bits()), (gamma_max[i].to_bits(), gamma_exit[i].to_bits()), "case {i}");
    }
    // The cut matters: the cases solved as one chunk have other group
    // steps, so some bits differ (the check above could fail).
    let whole: Vec<(f64, f64)> = backlash::runner::solve_cases(&plan, 0..2200, None, &|_| {})
        .into_iter()
        .map(|(r, _)| r)
        .map(|r| {
            let x = r.outcome.unwrap();
            (x.gamma_max, x.gamma_exit)
        })
        .collect();
    assert!(whole
        .iter()
        .zip(&in_memory)
        .any(|(a, b)| a.0.to_bits() != b.0.to_bits() || a.1.to_bits() != b.1.to_bits()));
    // A grid over the mount alone on the same gun keeps the long chunks
    // (its cases share one charge).
    let mount = dir.path().join("mount.json");
    std::fs::write(
        &mount,
        format!(r#"{{"name": "mount", "gun": {{"pressure": {C14}}}, "grid": {{"k": [1.6e7, 2e7]}}}}"#),
    )
    .unwrap();
    assert_eq!(backlash::runner::chunk_size(&backlash::study::Plan::from_file(&mount).unwrap()), 8192);
}
