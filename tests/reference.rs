//! An independent reference solution of the full model, written from
//! `docs/model.md` alone: it calls nothing of the engine's model, phases,
//! events, integrator or reductions (only the gun JSON preset, to read the
//! same inputs). Classical fixed-step RK4 at 0.2 µs in the bore and 1 µs
//! after, every phase boundary (recoil start and end, return to battery, the
//! gear's flanks) located by bisection on the step length and stepped onto
//! exactly, extrema as roots of γ̇ located the same way. The engine's
//! reductions must agree within 1e-7 relative on the default gun and 15
//! variants covering both formulations, the three `projectile_inertia`
//! readings, the locked gun, a tabulated recoil force, ΔM, offsets of both
//! signs, x_R0 and x_p0, a moving start, other φ, ζ0 and k, and gear
//! clearance; the reference itself
//! meets the specification's sanity values at 1e-7.
//!
//! With a charge (interior ballistics, `docs/model.md` section 11) the same
//! solver carries the powders' burnt thickness z_i in its state and
//! computes the mean pressure from Résal's equation at every stage: the
//! preliminary period at constant volume by RK4 until p reaches p0
//! (located by bisection), then the coupled motion, the form function's
//! kinks z = 1 and z = z_e and the exit s = L located the same way, the
//! after-effect from the bore force at exit. Over six charges (both
//! bundled powders, two powders in one charge, cold and hot, a strong
//! igniter, after_effect_beta) the engine agrees within 1e-7. Sampled
//! guns, each with its own kinematics, agree as well when solved side by
//! side in ensemble lanes.

mod refmodel;

use backlash::gun::{spec, Gun};
use backlash::reductions::simulate;
use backlash::solve::Simulation;
use refmodel::*;
use serde_json::Value;

/// The reference's reductions by the engine's column names.
fn columns(r: &Ref, p: &P) -> Vec<(&'static str, f64)> {
    let mut c = gun_columns(r, p);
    c.push(("jump", r.jump));
    if p.charge.is_some() {
        c.extend([
            ("t_ignition", r.t_ignition),
            ("t_exit", r.t_exit),
            ("p_max", r.p_max.0),
            ("t_p_max", r.p_max.1),
            ("p_exit", r.p_exit),
            ("psi_exit", r.psi_exit),
        ]);
    }
    c
}

fn gun_columns(r: &Ref, p: &P) -> Vec<(&'static str, f64)> {
    let n = r.maxima.len();
    let freq = if n >= 2 { (n - 1) as f64 / (r.maxima[n - 1] - r.maxima[0]) } else { f64::NAN };
    let (t_first, g_first) = r.first.unwrap_or((f64::NAN, f64::NAN));
    // A locked gun reports recoil_length 0 and t_recoil NaN.
    let (t_rec, x_rec) = match p.recoil {
        Recoil::Locked => (f64::NAN, 0.0),
        _ => r.recoil_stop.unwrap_or((f64::NAN, f64::NAN)),
    };
    vec![
        ("gamma_max", r.gamma_max.0),
        ("t_gamma_max", r.gamma_max.1),
        ("gamma_min", r.gamma_min.0),
        ("t_gamma_min", r.gamma_min.1),
        ("gamma_first", g_first),
        ("t_first", t_first),
        ("gamma_exit", r.gamma_exit),
        ("gamma_dot_exit", r.gamma_dot_exit),
        ("frequency_hz", freq),
        ("muzzle_velocity", r.muzzle_velocity),
        ("recoil_length", x_rec),
        ("t_recoil", t_rec),
    ]
}

/// Every reference column in the engine's `values` within `bound` relative
/// (NaN where the reference is NaN), `worst` kept as the largest difference
/// seen; `what` names the case in a failure.
fn agree(reference: &[(&str, f64)], values: &[(&str, f64)], bound: f64, what: &str, worst: &mut (f64, String)) {
    for &(name, want) in reference {
        let got = values.iter().find(|(n, _)| *n == name).unwrap().1;
        if want.is_nan() {
            assert!(got.is_nan(), "{what} {name}: engine {got}, reference NaN");
            continue;
        }
        let d = rel(got, want);
        if d > worst.0 {
            *worst = (d, format!("{what} {name}"));
        }
        assert!(d <= bound, "{what} {name}: engine {got}, reference {want}, relative {d:.2e}");
    }
}

#[test]
fn the_reference_meets_the_specification_s_sanity_values() {
    let p = P::from_json(&spec::paper());
    let got = columns(&solve(&p, 0.5), &p);
    let get = |name: &str| got.iter().find(|(n, _)| *n == name).unwrap().1;
    for (name, want) in [
        ("muzzle_velocity", 712.79882),
        ("recoil_length", 0.83223643),
        ("t_recoil", 0.21632638),
        ("gamma_max", 1.5015066e-3),
        ("gamma_min", -4.7549404e-4),
        ("gamma_exit", 5.9872255e-4),
        ("gamma_dot_exit", 0.14582160),
        ("frequency_hz", 12.697091),
    ] {
        eprintln!("{name}: reference {}, spec {want}, relative {:.1e}", get(name), rel(get(name), want));
        assert!(rel(get(name), want) <= 1e-7, "{name}: reference {}, spec {want}", get(name));
    }
}

#[test]
fn the_engine_agrees_with_the_independent_reference_on_every_option() {
    let cases: [&[(&str, &str)]; 18] = [
        &[],
        &[("bore_moment", "\"gas_momentum\"")],
        &[("projectile_inertia", "\"rigid_body\"")],
        &[("projectile_inertia", "\"none\""), ("bore_moment", "\"gas_momentum\"")],
        &[("recoil.model", "\"locked\"")],
        &[
            ("recoil.model", "\"locked\""),
            ("bore_moment", "\"gas_momentum\""),
            ("projectile_inertia", "\"rigid_body\""),
        ],
        &[("delta_M", "2000")],
        &[("e", "-0.03")],
        &[("d", "0.3")],
        &[("e", "0.06"), ("d", "-0.03"), ("bore_moment", "\"gas_momentum\"")],
        &[("x_R0", "0.5"), ("x_p0", "1.2")],
        &[("gamma0", "1e-4"), ("gamma_dot0", "0.01")],
        &[("phi", "0.3"), ("zeta", "0.3"), ("k", "1.2e7"), ("recoil.K_b", "3000")],
        &[("clearance_up", "5e-4"), ("bore_moment", "\"gas_momentum\"")],
        &[("recoil", TABLE)],
        &[("recoil", TABLE), ("bore_moment", "\"gas_momentum\""), ("projectile_inertia", "\"none\"")],
        &[("delta_M", "-2000"), ("x_p0", "0.5")],
        &[("clearance_up", "5e-4"), ("delta_M", "-2000")],
    ];
    // At the default tolerance (rtol 1e-8) within 1e-7; 1000× tighter the
    // two agree to 1e-9, so the reference is converged past the engine's
    // default and the agreement is not a shared error.
    let tight = Simulation { rtol: 1e-11, atol: 1e-15, ..Simulation::default() };
    for (sim, bound) in [(Simulation::default(), 1e-7), (tight, 1e-9)] {
        let mut worst: (f64, String) = (0.0, String::new());
        for sets in cases {
            let v = gun_json(sets);
            let p = P::from_json(&v);
            let reference = columns(&solve(&p, sim.t_end), &p);
            let ref_first = reference[4].1;
            let engine = simulate(&Gun::from_json(&v).unwrap(), &sim, &mut []).unwrap().reductions;
            let values = engine.values();
            agree(&reference, &values, bound, &format!("rtol {:e}: {sets:?}", sim.rtol), &mut worst);
            let sign = |x: f64| {
                if x > 0.0 {
                    1
                } else if x < 0.0 {
                    -1
                } else {
                    0
                }
            };
            assert_eq!(engine.initial_direction, sign(ref_first), "{sets:?} initial_direction");
        }
        eprintln!("rtol {:e}: largest relative difference {:.2e} ({})", sim.rtol, worst.0, worst.1);
    }
}

/// Sampled guns, each with its own kinematics (K_b, F_f0, m, b beside k,
/// ζ, e, d), solved together in ensemble lanes as `run` solves a sampled
/// study: every lane agrees with the independent reference as a single
/// case does (and is that single case's solve to the bit, `ensemble.rs`).
#[test]
fn the_engine_agrees_with_the_independent_reference_in_ensemble_lanes() {
    use backlash::model::Model;
    use backlash::reductions::Reducer;
    use backlash::solve::ensemble::run_ensemble;
    let variants: [&[(&str, &str)]; 6] = [
        &[("recoil.K_b", "1500"), ("m", "14.8"), ("k", "1.3e7"), ("e", "-0.05"), ("d", "0.4")],
        // A preload above the early bore force: held in battery at first.
        &[("recoil.F_f0", "6e5"), ("b", "0.006"), ("zeta", "0.25"), ("bore_moment", "\"gas_momentum\"")],
        &[("recoil.K_b", "3000"), ("recoil.F_f0", "1.5e4"), ("m", "16.3"), ("d", "-0.5")],
        &[("b", "0.014"), ("k", "2.3e7"), ("zeta", "0.03"), ("projectile_inertia", "\"rigid_body\"")],
        &[("recoil.model", "\"locked\""), ("m", "15.1"), ("e", "0.08")],
        &[("recoil.K_cb", "1e6"), ("recoil.F_f0", "3e4"), ("x_R0", "0.3"), ("delta_M", "150")],
    ];
    let sim = Simulation::default();
    let guns: Vec<Gun> = variants.iter().map(|sets| Gun::from_json(&gun_json(sets)).unwrap()).collect();
    let mut lanes: Vec<Option<backlash::reductions::Reductions>> = vec![None; guns.len()];
    let mut case = |i: usize| (Model::new(&guns[i]), Reducer::new(&sim));
    let mut ended =
        |i: usize, model: Model, r: Reducer, outcome: Result<backlash::solve::Run, backlash::solve::CaseError>| {
            outcome.unwrap_or_else(|e| panic!("lane {i}: {e}"));
            lanes[i] = Some(r.finish_for(&guns[i], &model));
        };
    run_ensemble(&sim, 256, guns.len(), &mut case, &mut ended);
    let mut worst: (f64, String) = (0.0, String::new());
    for (sets, lane) in variants.iter().zip(&lanes) {
        let p = P::from_json(&gun_json(sets));
        let reference = columns(&solve(&p, sim.t_end), &p);
        let values = lane.as_ref().expect("every lane ends").values();
        agree(&reference, &values, 1e-7, &format!("lane {sets:?}"), &mut worst);
    }
    eprintln!("ensemble lanes: largest relative difference {:.2e} ({})", worst.0, worst.1);
}

/// The frequency from the maxima above the noise floor alone, as
/// `docs/model.md` section 5 defines it: an extremum counts when its swing
/// to the extremum before or after it (the start and the end standing in)
/// exceeds atol + rtol·|γ|max.
fn significant_frequency(r: &Ref, gamma0: f64, gamma_end: f64, atol: f64, rtol: f64) -> (f64, usize) {
    let amp = r.extrema.iter().map(|e| e.1.abs()).fold(gamma0.abs().max(gamma_end.abs()), f64::max);
    let floor = atol + rtol * amp;
    let values: Vec<f64> =
        std::iter::once(gamma0).chain(r.extrema.iter().map(|e| e.1)).chain(std::iter::once(gamma_end)).collect();
    let maxima: Vec<f64> = r
        .extrema
        .iter()
        .enumerate()
        .filter(|(i, e)| {
            e.2 && (values[*i + 1] - values[*i]).abs().max((values[*i + 2] - values[*i + 1]).abs()) > floor
        })
        .map(|(_, e)| e.0)
        .collect();
    let n = maxima.len();
    ((n - 1) as f64 / (maxima[n - 1] - maxima[0]), n)
}

#[test]
fn the_frequency_counts_only_maxima_above_the_noise_floor() {
    // By t ≈ 3 s γ has decayed below atol; the extrema after that are the
    // integrator's noise and must not change the frequency.
    let sim = |t_end: f64| Simulation { t_end, ..Simulation::default() };
    let at = |t_end: f64| simulate(&Gun::paper(), &sim(t_end), &mut []).unwrap().reductions.frequency_hz;
    let (f5, f10, f20) = (at(5.0), at(10.0), at(20.0));
    eprintln!("frequency_hz at t_end 5, 10, 20 s: {f5}, {f10}, {f20}; at 0.5 s {}", at(0.5));
    assert_eq!((f5, f10), (f10, f20), "the noise's maxima count");
    // The reference's maxima above the engine's floor give the same value.
    let p = P::from_json(&spec::paper());
    let r = solve(&p, 5.0);
    let s = Simulation::default();
    let (f_ref, n) = significant_frequency(&r, 0.0, 0.0, s.atol, s.rtol);
    eprintln!("reference: {n} significant maxima of {}, {f_ref} Hz", r.maxima.len());
    assert!(r.maxima.len() > n + 10, "the reference resolves maxima far below the floor");
    // The last maxima counted stand barely above the floor, where γ is good
    // to atol only, so their times are known to about 1e-5 s: 1e-5
    // relative. One maximum more or fewer would move the value by about
    // 5e-3 (the late periods are shorter, J having returned to J_k0).
    assert!(rel(f5, f_ref) <= 1e-5, "engine {f5}, reference from its significant maxima {f_ref}");
}

/// The reference charge gun (`docs/model.md` section 11) with the charge `charge` (JSON of
/// `interior_ballistics`) and further `sets`.
fn charged(charge: &str, sets: &[(&str, &str)]) -> Value {
    let ib = format!(r#"{{"interior_ballistics": {charge}}}"#);
    let mut all: Vec<(&str, &str)> = vec![("pressure", ib.as_str())];
    all.extend_from_slice(sets);
    gun_json(&all)
}

const C14: &str = r#"{"chamber_volume": 0.0125, "travel": 4.5, "powders": [{"powder": "14/7", "omega": 5.5}]}"#;

#[test]
fn the_reference_meets_the_interior_ballistics_sanity_values() {
    let p = P::from_json(&charged(C14, &[]));
    let got = columns(&solve(&p, 0.5), &p);
    let get = |name: &str| got.iter().find(|(n, _)| *n == name).unwrap().1;
    let c = p.charge.as_ref().unwrap();
    assert!(rel(c.omega_ig, 0.034775518) <= 1e-7, "ω_ig {}", c.omega_ig);
    assert!(rel(c.phi, 1.1382644341) <= 1e-9, "φ {}", c.phi);
    for (name, want) in [
        ("t_ignition", 7.2911751e-3),
        ("t_exit", 1.16303579e-2),
        ("muzzle_velocity", 864.04778),
        ("p_max", 3.2637870e8),
        ("t_p_max", 6.1958804e-3),
        ("p_exit", 9.4842844e7),
        ("psi_exit", 1.0),
        ("gamma_max", 2.0917316e-3),
        ("gamma_exit", 8.7780958e-4),
        ("gamma_dot_exit", 0.21379670),
        ("jump", 1.9912725e-3),
        ("recoil_length", 1.0279000),
        ("t_recoil", 0.21683942),
        ("frequency_hz", 11.850057),
    ] {
        eprintln!("{name}: reference {}, spec {want}, relative {:.1e}", get(name), rel(get(name), want));
        assert!(rel(get(name), want) <= 1e-7, "{name}: reference {}, spec {want}", get(name));
    }
    // γ_min to 1e-7 of the angles' scale, γ_max.
    assert!((get("gamma_min") + 6.6142371e-4).abs() <= 1e-7 * 2.0917316e-3, "gamma_min {}", get("gamma_min"));
}

#[test]
fn the_engine_agrees_with_the_independent_reference_on_charges() {
    let two = r#"{"chamber_volume": 0.0125, "travel": 4.5,
        "powders": [{"powder": "14/7", "omega": 3.5}, {"powder": "18/1 tr", "omega": 2.0}]}"#;
    let c18 = r#"{"chamber_volume": 0.0125, "travel": 4.5, "powders": [{"powder": "18/1 tr", "omega": 5.5}]}"#;
    let cold = r#"{"chamber_volume": 0.0125, "travel": 4.5, "charge_temperature": 233.15,
        "powders": [{"powder": "14/7", "omega": 5.5}]}"#;
    let hot = r#"{"chamber_volume": 0.0125, "travel": 4.5, "charge_temperature": 323.15,
        "powders": [{"powder": "14/7", "omega": 5.5}]}"#;
    let igniter = r#"{"chamber_volume": 0.0125, "travel": 4.5, "igniter": {"pressure": 5e6},
        "powders": [{"powder": "14/7", "omega": 5.5}]}"#;
    let beta = r#"{"chamber_volume": 0.0125, "travel": 4.5, "after_effect_beta": 1.5,
        "powders": [{"powder": "14/7", "omega": 5.5}]}"#;
    let cases: [(&str, &[(&str, &str)]); 7] = [
        (C14, &[]),
        (c18, &[("bore_moment", "\"gas_momentum\"")]),
        (two, &[]),
        (cold, &[("x_p0", "1.2"), ("projectile_inertia", "\"rigid_body\"")]),
        (hot, &[("bore_moment", "\"gas_momentum\""), ("e", "-0.02")]),
        (igniter, &[("recoil.K_b", "3000")]),
        (beta, &[]),
    ];
    let tight = Simulation { rtol: 1e-11, atol: 1e-15, ..Simulation::default() };
    for (sim, bound) in [(Simulation::default(), 1e-7), (tight, 1e-9)] {
        let mut worst: (f64, String) = (0.0, String::new());
        for (charge, sets) in cases {
            let v = charged(charge, sets);
            let p = P::from_json(&v);
            let reference = columns(&solve(&p, sim.t_end), &p);
            let engine = simulate(&Gun::from_json(&v).unwrap(), &sim, &mut []).unwrap().reductions;
            let values = engine.values();
            let scale = engine.abs_max;
            for (name, want) in reference.iter().copied() {
                let got = values.iter().find(|(n, _)| *n == name).unwrap().1;
                // Angles to the case's own scale (γ_min, γ_first pass near 0
                // in some cases); the rest relative.
                let d = if name.starts_with("gamma") && name != "gamma_dot_exit" || name == "jump" {
                    (got - want).abs() / scale
                } else {
                    rel(got, want)
                };
                if d > worst.0 {
                    worst = (d, format!("{} {sets:?} {name}", &charge[..60.min(charge.len())]));
                }
                assert!(
                    d <= bound,
                    "rtol {:e}: {charge} {sets:?} {name}: engine {got}, reference {want}, {d:.2e}",
                    sim.rtol
                );
            }
        }
        eprintln!("charges, rtol {:e}: largest difference {:.2e} ({})", sim.rtol, worst.0, worst.1);
    }
}

/// `docs/model.md` section 12: the gear holds ΔM at rest, so with the
/// linear gear ΔM changes nothing, and with free play it is the preload
/// holding the teeth on the flank it presses.
#[test]
fn the_reference_and_the_engine_meet_the_unbalanced_moment_s_sanity_values() {
    let sim = Simulation::default();
    let solve_both = |sets: &[(&str, &str)]| {
        let v = gun_json(sets);
        let p = P::from_json(&v);
        (columns(&solve(&p, sim.t_end), &p), simulate(&Gun::from_json(&v).unwrap(), &sim, &mut []).unwrap().reductions)
    };
    // The linear gear: ΔM = −2000 N·m gives the reductions of ΔM = 0.
    let (r0, e0) = solve_both(&[]);
    let (r1, e1) = solve_both(&[("delta_M", "-2000")]);
    let scale = e0.abs_max;
    for ((name, a), (_, b)) in e0.values().iter().zip(e1.values().iter()) {
        let d = if a.is_nan() && b.is_nan() { 0.0 } else { (a - b).abs() };
        let own = if name.starts_with("t_") {
            0.5
        } else if name.starts_with("gamma") || name.starts_with("jump") || *name == "abs_max" || *name == "peak_to_peak"
        {
            scale
        } else {
            a.abs().max(1e-300)
        };
        assert!(d <= 1e-12 * own, "engine {name}: ΔM = 0 gives {a}, ΔM = −2000 gives {b}");
    }
    for ((name, a), (_, b)) in r0.iter().zip(&r1) {
        assert!((a - b).abs() <= 1e-9 * a.abs().max(scale), "reference {name}: {a} against {b}");
    }
    // Free play above a lower flank held by ΔM = −2000 N·m.
    let (r, e) = solve_both(&[("clearance_up", "5e-4"), ("delta_M", "-2000")]);
    let get = |name: &str| r.iter().find(|(n, _)| *n == name).unwrap().1;
    for (name, want, engine) in [
        ("gamma_max", 1.9197730e-3, e.gamma_max),
        ("gamma_min", -1.1722460e-4, e.gamma_min),
        ("gamma_exit", 6.1067008e-4, e.gamma_exit),
    ] {
        eprintln!("{name}: reference {}, engine {engine}, spec {want}", get(name));
        assert!((get(name) - want).abs() <= 1e-7 * 1.9197730e-3, "reference {name}: {} against {want}", get(name));
        assert!((engine - want).abs() <= 1e-7 * 1.9197730e-3, "engine {name}: {engine} against {want}");
    }
    assert_eq!(e.gear_engagements, 3);
    assert!(rel(e.t_free, 2.4905523e-2) <= 1e-7, "t_free {}", e.t_free);
    // Without ΔM the same gear: the values section 12 states beside them.
    let (_, e) = solve_both(&[("clearance_up", "5e-4")]);
    for (name, want, got) in [
        ("gamma_max", 1.9694638e-3, e.gamma_max),
        ("gamma_min", -8.5416974e-5, e.gamma_min),
        ("gamma_exit", 6.2606715e-4, e.gamma_exit),
    ] {
        assert!((got - want).abs() <= 1e-7 * 1.9694638e-3, "ΔM = 0 {name}: {got} against {want}");
    }
    assert_eq!(e.gear_engagements, 3);
    assert!(rel(e.t_free, 3.1794980e-2) <= 1e-7, "t_free {}", e.t_free);
}
