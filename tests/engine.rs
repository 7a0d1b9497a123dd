//! The default gun against its independently computed sanity values (`docs/model.md` section 7), tolerance convergence of
//! every reduction, and closed-form checks of the projectile and recoil
//! kinematics and of the phase events.

mod common;

use backlash::gun::{spec, Gun};
use backlash::model::{Bore, Model, State, S, V, V_P, X};
use backlash::reductions::{simulate, Reductions};
use backlash::solve::{CaseError, Simulation};
use common::{bisect, rel, Kinematics};

fn gun(sets: &[(&str, &str)]) -> Gun {
    let mut v = spec::paper();
    for (k, val) in sets {
        spec::set_field(&mut v, k, spec::parse_value(k, val).unwrap()).unwrap();
    }
    Gun::from_json(&v).unwrap()
}

fn solve(g: &Gun, sim: &Simulation) -> Reductions {
    simulate(g, sim, &mut []).unwrap().reductions
}

#[test]
fn default_gun_reproduces_the_spec_sanity_values() {
    let r = solve(&Gun::paper(), &Simulation::default());
    let expected = [
        ("c", r.c, 39390.354),
        ("f_n0_hz", r.f_n0_hz, 14.545637),
        ("muzzle_velocity", r.muzzle_velocity, 712.79882),
        ("recoil_length", r.recoil_length, 0.83223643),
        ("t_recoil", r.t_recoil, 0.21632638),
        ("gamma_max", r.gamma_max, 1.5015066e-3),
        ("gamma_min", r.gamma_min, -4.7549404e-4),
        ("gamma_exit", r.gamma_exit, 5.9872255e-4),
        ("gamma_dot_exit", r.gamma_dot_exit, 0.14582160),
        ("frequency_hz", r.frequency_hz, 12.697091),
    ];
    // The values are given to 8 significant digits: 1e-7 relative is
    // their own resolution with a margin (the engine meets them to 2e-8).
    for (name, got, want) in expected {
        eprintln!("{name}: engine {got}, spec {want}, relative {:.1e}", rel(got, want));
        assert!(rel(got, want) <= 1e-7, "{name}: engine {got}, spec {want}");
    }
    assert_eq!(r.initial_direction, 1);
    assert_eq!(r.zeta0, 0.1);
    assert!(rel(r.peak_to_peak, r.gamma_max - r.gamma_min) < 1e-15);
    assert_eq!(r.abs_max, r.gamma_max);
    assert!(rel(r.f_d0_hz, r.f_n0_hz * (1.0f64 - 0.01).sqrt()) < 1e-15);
}

fn assert_tolerance_converged(sets: &[(&str, &str)]) {
    let g = gun(sets);
    let base = Simulation::default();
    let tight = Simulation { rtol: base.rtol / 100.0, atol: base.atol / 100.0, ..base };
    let (a, b) = (solve(&g, &base), solve(&g, &tight));
    for ((name, x), (_, y)) in a.values().iter().zip(b.values().iter()) {
        if x.is_nan() || y.is_nan() {
            assert!(x.is_nan() && y.is_nan(), "{sets:?} {name}: {x} vs {y}");
            continue;
        }
        assert!(rel(*x, *y) <= 1e-7 || x == y, "{sets:?} {name}: default {x}, 100× tighter {y}");
    }
}

#[test]
fn tightening_the_tolerance_100x_changes_no_reduction_by_1e7_default_gun() {
    assert_tolerance_converged(&[]);
}

#[test]
fn tightening_the_tolerance_100x_changes_no_reduction_by_1e7_variants() {
    assert_tolerance_converged(&[("bore_moment", "gas_momentum")]);
    assert_tolerance_converged(&[("projectile_inertia", "rigid_body")]);
    assert_tolerance_converged(&[("bore_moment", "gas_momentum"), ("projectile_inertia", "rigid_body")]);
    assert_tolerance_converged(&[("recoil.model", "locked"), ("zeta", "0.3"), ("d", "-0.3")]);
}

#[test]
fn muzzle_velocity_is_the_closed_form_integral_of_the_pressure() {
    for sets in [&[][..], &[("recoil.model", "locked")][..], &[("omega", "8.0"), ("t_g", "0.008")][..]] {
        let g = gun(sets);
        let r = solve(&g, &Simulation { rtol: 1e-12, atol: 1e-16, ..Simulation::default() });
        let v_g = Kinematics::of(&g).i1(g.t_g) / (g.m + g.omega / 2.0);
        assert!(rel(r.muzzle_velocity, v_g) < 1e-11, "{sets:?}: {} vs {v_g}", r.muzzle_velocity);
    }
}

#[test]
fn recoil_with_a_tabulated_constant_resistance_matches_the_closed_form() {
    // With F_R(t) = F0, M V = ∫F − F0 t and M X = ∫∫F − F0 t²/2 in closed
    // form, so the end of recoil (V = 0) and the recoil length are exact.
    let f0 = 6.0e4;
    let g = gun(&[("recoil", &format!("{{\"model\": \"table\", \"t\": [0, 1], \"F_R\": [{f0}, {f0}]}}"))]);
    let kin = Kinematics::of(&g);
    let vel = |t: f64| (kin.i1(t) - f0 * t) / g.M;
    let t_stop = bisect(vel, 0.02, 2.0);
    let length = (kin.i2(t_stop) - f0 * t_stop * t_stop / 2.0) / g.M;
    let sim = Simulation { t_end: 1.0, rtol: 1e-12, atol: 1e-16, ..Simulation::default() };
    let r = solve(&g, &sim);
    assert!((r.t_recoil - t_stop).abs() < 1e-10, "t_recoil {} vs closed form {t_stop}", r.t_recoil);
    assert!(rel(r.recoil_length, length) < 1e-10, "recoil length {} vs closed form {length}", r.recoil_length);
}

#[test]
fn locked_recoil_reports_no_recoil() {
    let r = solve(&gun(&[("recoil.model", "locked")]), &Simulation::default());
    assert_eq!(r.recoil_length, 0.0);
    assert!(r.t_recoil.is_nan());
}

#[test]
fn inertia_jumps_at_exit_by_the_projectile_term_of_each_variant() {
    let y = State::from([0.0, 0.0, 4.0, 700.0, 0.1, 5.0]);
    for (name, sigma) in [("paper", -1.0), ("rigid_body", 1.0), ("none", 0.0)] {
        let g = gun(&[("projectile_inertia", name), ("x_p0", "0.5"), ("x_R0", "0.2")]);
        let m = Model::new(&g);
        let (j_in, jdot_in) = m.inertia(Bore::In, &y);
        let (j_out, jdot_out) = m.inertia(Bore::Out, &y);
        let xp = 0.5 + y[S];
        let dj_r = g.M * ((0.2 - y[X]).powi(2) - 0.04);
        assert!(rel(j_in, g.J_k0 + dj_r + sigma * g.m * (xp * xp - 0.25)) < 1e-14, "{name}");
        assert!(rel(j_out, g.J_k0 + dj_r - sigma * g.m * (0.25 + 0.06f64.powi(2))) < 1e-14, "{name}");
        let jdot_r = -2.0 * g.M * (0.2 - y[X]) * y[V];
        assert!(rel(jdot_in, jdot_r + sigma * 2.0 * g.m * xp * y[V_P]) < 1e-14, "{name}");
        assert!(rel(jdot_out, jdot_r) < 1e-14, "{name}");
    }
}

#[test]
fn inertia_reaching_zero_fails_the_case_with_t_and_j() {
    // σ = −1 subtracts m·x_p², which exceeds a tiny J_k0 within the bore.
    let g = gun(&[("J_k0", "20")]);
    match simulate(&g, &Simulation::default(), &mut []) {
        Err(CaseError::InertiaNotPositive { t, j }) => {
            assert!(t > 0.0 && t <= g.t_g, "fails inside the bore, t = {t}");
            assert!(j <= 1e-9 * g.J_k0, "J = {j} is zero to working precision");
        }
        // Only the inertia's own error will do: an integrator failure (whose
        // message also names J) would hide the check that J stays positive.
        Err(other) => panic!("J_k0 = 20 must fail with the inertia error, got {other}"),
        Ok(r) => panic!("J_k0 = 20 must fail, got {r:?}"),
    }
}

#[test]
fn gas_momentum_adds_the_after_effect_moment() {
    // With κ = 1 after exit the after-effect force keeps pushing about the
    // trunnion, so for e, d > 0 the first swing grows.
    let paper = solve(&Gun::paper(), &Simulation::default());
    let gas = solve(&gun(&[("bore_moment", "gas_momentum")]), &Simulation::default());
    assert_eq!(paper.gamma_exit.signum(), gas.gamma_exit.signum());
    assert!(gas.gamma_max > paper.gamma_max, "{} vs {}", gas.gamma_max, paper.gamma_max);
    // The moment itself: the gas momentum adds (1 − κ)·F·(d + e) in the bore,
    // κ = 1/(1 + ω/2m), and the whole F·(d + e) after it, F from the
    // pressure polynomial and the after-effect law written out here; every
    // other term is the same in any state.
    let (mp, mg) = (Model::new(&Gun::paper()), Model::new(&gun(&[("bore_moment", "gas_momentum")])));
    let g = Gun::paper();
    let a = [5.55e7, -8.56e10, 1.68e14, -5.54e16, 6.79e18, -2.88e20];
    let p = |t: f64| a.iter().rev().fold(0.0, |acc, c| acc * t + c);
    let (m, omega, de) = (15.6, 5.5, 0.06);
    let phase = mp.initial_phase();
    let mut y = mp.initial_state();
    for (i, t) in [0.0, 0.002, 0.0071, 0.0125, 0.05, 0.2].into_iter().enumerate() {
        // Any state will do: the difference does not depend on it.
        y[S] = 0.3 * i as f64;
        y[V] = 1.7 * i as f64;
        y[X] = 0.05 * i as f64;
        let (bore, extra) = if t < g.t_g {
            (Bore::In, (1.0 - 1.0 / (1.0 + omega / (2.0 * m))) * 0.00785 * p(t) * de)
        } else {
            (Bore::Out, 0.00785 * p(0.009) * (-(t - 0.009) / 0.01f64).exp() * de)
        };
        let phase = backlash::model::Phase { bore, ..phase };
        let (with, without) = (mg.moment(phase, t, &y), mp.moment(phase, t, &y));
        let diff = with - without;
        // To rounding of the moments themselves (late, the addition is 1e-8
        // of them).
        let tol = 1e-9 * extra.abs() + 4.0 * f64::EPSILON * with.abs().max(without.abs());
        assert!((diff - extra).abs() <= tol, "t = {t}: the gas adds {diff}, expected {extra}");
    }
}

#[test]
fn counter_recoil_returns_to_battery_and_stays() {
    use backlash::model::{Motion, Phase};
    use backlash::solve::{Ends, Observer, Segment};
    struct Phases(Vec<Phase>);
    impl Observer for Phases {
        fn wants_dense(&mut self, _e: &Ends) -> bool {
            false
        }
        fn segment(&mut self, seg: &Segment) {
            if self.0.last() != Some(&seg.phase) {
                self.0.push(seg.phase);
            }
        }
    }
    let mut p = Phases(Vec::new());
    simulate(&Gun::paper(), &Simulation { t_end: 2.0, ..Simulation::default() }, &mut [&mut p]).unwrap();
    let motions: Vec<Motion> = p.0.iter().map(|p| p.motion).collect();
    assert_eq!(motions, [Motion::Recoil, Motion::Recoil, Motion::CounterRecoil, Motion::Battery]);
    assert_eq!(p.0[0].bore, Bore::In);
    assert_eq!(p.0[1].bore, Bore::Out);
}

#[test]
fn recoil_held_in_battery_starts_when_the_bore_force_exceeds_a_tabulated_resistance() {
    // F_R(t) = 2 MN until 2 ms, falling linearly to 60 kN at 3 ms: the
    // recoiling part stays in battery until F(t) = F_R(t), inside (2, 3) ms.
    // After that M V = ∫(F − F_R) from the start, in closed form.
    let g = gun(&[("recoil", r#"{"model": "table", "t": [0, 0.002, 0.003, 1.0], "F_R": [2e6, 2e6, 6e4, 6e4]}"#)]);
    let kin = Kinematics::of(&g);
    let fr = |t: f64| {
        if t <= 0.002 {
            2e6
        } else if t <= 0.003 {
            2e6 + (6e4 - 2e6) * (t - 0.002) / 0.001
        } else {
            6e4
        }
    };
    // ∫0^t F_R, piecewise.
    let gfr = |t: f64| {
        if t <= 0.002 {
            2e6 * t
        } else if t <= 0.003 {
            let u = t - 0.002;
            2e6 * 0.002 + 2e6 * u + (6e4 - 2e6) * u * u / (2.0 * 0.001)
        } else {
            2e6 * 0.002 + (2e6 + 6e4) / 2.0 * 0.001 + 6e4 * (t - 0.003)
        }
    };
    let t0 = bisect(|t| kin.force(t) - fr(t), 0.002, 0.003);
    let vel = |t: f64| (kin.i1(t) - kin.i1(t0) - (gfr(t) - gfr(t0))) / g.M;
    let t_stop = bisect(vel, 0.01, 2.0);
    let length = common::integrate(&mut |t| vel(t), t0, 0.003, 1e-15)
        + common::integrate(&mut |t| vel(t), 0.003, g.t_g, 1e-15)
        + common::integrate(&mut |t| vel(t), g.t_g, t_stop, 1e-15);
    let sim = Simulation { t_end: 1.0, rtol: 1e-12, atol: 1e-16, ..Simulation::default() };
    let r = solve(&g, &sim);
    assert!(t0 > 0.002 && t0 < 0.003);
    assert!((r.t_recoil - t_stop).abs() < 1e-10, "t_recoil {} vs closed form {t_stop}", r.t_recoil);
    assert!(rel(r.recoil_length, length) < 1e-9, "recoil length {} vs {length}", r.recoil_length);
}
