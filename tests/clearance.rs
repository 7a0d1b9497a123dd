//! The elevating gear's clearance (`docs/model.md`, section 8): no clearance
//! is the linear gear exactly; a vanishing one changes nothing measurable;
//! the starting phase on a flank and inside the gap; the event-located
//! solution against a brute-force solve of the non-smooth equation; and the
//! reductions converging as the tolerance tightens.

mod refmodel;

use backlash::gun::{spec, Gun};
use backlash::model::{Gear, Model, GAMMA_DOT};
use backlash::reductions::{simulate, Reductions};
use backlash::solve::Simulation;

fn gun_value(sets: &[(&str, serde_json::Value)]) -> serde_json::Value {
    let mut v = spec::paper();
    for (k, x) in sets {
        spec::set_field(&mut v, k, x.clone()).unwrap();
    }
    v
}

fn gun(sets: &[(&str, serde_json::Value)]) -> Gun {
    Gun::from_json(&gun_value(sets)).unwrap()
}

fn solve(g: &Gun, sim: &Simulation) -> Reductions {
    simulate(g, sim, &mut []).unwrap().reductions
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn no_clearance_is_the_linear_gear_bit_for_bit() {
    let sim = Simulation::default();
    let linear = simulate(&Gun::paper(), &sim, &mut []).unwrap();
    let zero = simulate(&gun(&[("clearance_up", 0.0.into()), ("clearance_down", 0.0.into())]), &sim, &mut []).unwrap();
    assert_eq!(format!("{:?}", linear.reductions), format!("{:?}", zero.reductions));
    assert_eq!(linear.run.events, zero.run.events, "no gear event");
    assert_eq!(Model::new(&Gun::paper()).initial_phase().gear, Gear::Linear);
    let r = linear.reductions;
    assert_eq!((r.gear_engagements, r.engagement_speed_max, r.t_free), (0, 0.0, 0.0));
}

#[test]
fn a_vanishing_clearance_changes_the_angles_by_less_than_1e_7() {
    let sim = Simulation::default();
    let linear = solve(&Gun::paper(), &sim);
    let tiny = solve(&gun(&[("clearance_up", 1e-11.into()), ("clearance_down", 1e-11.into())]), &sim);
    for (name, a, b) in [
        ("gamma_max", tiny.gamma_max, linear.gamma_max),
        ("gamma_min", tiny.gamma_min, linear.gamma_min),
        ("gamma_exit", tiny.gamma_exit, linear.gamma_exit),
        ("abs_max", tiny.abs_max, linear.abs_max),
        ("peak_to_peak", tiny.peak_to_peak, linear.peak_to_peak),
    ] {
        assert!(rel(a, b) < 1e-7, "{name}: {a} vs {b} ({:e})", rel(a, b));
    }
    assert!(tiny.gear_engagements >= 1 && tiny.t_free > 0.0 && tiny.t_free < 1e-4);
}

#[test]
fn the_starting_phase_is_the_one_the_motion_enters() {
    // Lower flank preloaded (δ_down = 0): from rest γ̈(0) > 0 here (the
    // default gun starts muzzle up), so the motion enters the free play.
    let flank = gun(&[("clearance_up", 5e-4.into())]);
    let m = Model::new(&flank);
    assert_eq!(m.initial_phase().gear, Gear::Free);
    let r = solve(&flank, &Simulation::default());
    assert!(r.gear_engagements >= 1 && r.t_free > 0.0);
    assert!(r.engagement_speed_max > 0.0);
    // Pushed down at the start, the same gun starts on the lower flank.
    let down = gun(&[("clearance_up", 5e-4.into()), ("gamma_dot0", (-1e-3).into())]);
    assert_eq!(Model::new(&down).initial_phase().gear, Gear::Down);
    // Centred: the gun starts inside the gap, and the teeth first meet on
    // the upper flank, at γ = δ_up, after a free flight.
    let centred = gun(&[("clearance_up", 2.5e-4.into()), ("clearance_down", 2.5e-4.into())]);
    assert_eq!(Model::new(&centred).initial_phase().gear, Gear::Free);
    let r = solve(&centred, &Simulation::default());
    assert!(r.gear_engagements >= 1 && r.t_free > 0.0);
    assert!(r.gamma_max > 2.5e-4);
    // Offset inside a flank: engaged from the start.
    let engaged = gun(&[("clearance_up", 2.5e-4.into()), ("gamma0", 1e-3.into())]);
    assert_eq!(Model::new(&engaged).initial_phase().gear, Gear::Up);
}

/// Where γ is, without any event logic: on a flank (+1 up, −1 down) or in
/// the free play (0).
fn flank_of(p: &refmodel::P, gamma: f64) -> i8 {
    if gamma > p.up {
        1
    } else if gamma < -p.down {
        -1
    } else {
        0
    }
}

/// Brute force: classic RK4 with a small fixed step on the non-smooth
/// right-hand side of the independent reference (`tests/refmodel`, written
/// from `docs/model.md`, not the engine's `rhs`), whose gear moment is taken
/// pointwise from γ (no events), the muzzle exit on the step grid, the
/// recoil locked. Returns (γ at exit, largest and smallest γ on the grid,
/// engagements counted on the grid, time in the free play).
fn brute_force(v: &serde_json::Value, t_end: f64, steps_to_exit: usize) -> (f64, f64, f64, u32, f64) {
    let p = refmodel::P::from_json(v);
    assert!(matches!(p.recoil, refmodel::Recoil::Locked));
    let h = p.tg / steps_to_exit as f64;
    let mut y: refmodel::Y = [p.gamma0, p.gamma_dot0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut t = 0.0;
    let (mut gmax, mut gmin, mut exit, mut engagements, mut t_free) = (y[0], y[0], f64::NAN, 0u32, 0.0);
    let mut flank = flank_of(&p, y[0]);
    let n = (t_end / h).round() as usize;
    for k in 0..n {
        let bore = k < steps_to_exit;
        let before = flank;
        y = refmodel::rk4(&p, t, &y, h, bore, refmodel::Phase::Home);
        t = (k + 1) as f64 * h;
        if before == 0 {
            t_free += h;
        }
        flank = flank_of(&p, y[0]);
        if before == 0 && flank != 0 {
            engagements += 1;
        }
        if k + 1 == steps_to_exit {
            exit = y[0];
        }
        gmax = gmax.max(y[0]);
        gmin = gmin.min(y[0]);
    }
    (exit, gmax, gmin, engagements, t_free)
}

#[test]
fn events_agree_with_a_brute_force_solve_of_the_non_smooth_equation() {
    // Recoil locked, so the only discontinuities are the exit (on the grid)
    // and the gear's kinks. Across a kink RK4's local error drops to about
    // h²·k·|Δγ|/J per step, so with h = 1 µs over 0.1 s (a handful of
    // crossings) the brute force could be off by 1e-7 relative on the
    // angles; measured it agrees to 7e-10 (the kinks' errors partly cancel)
    // and to about a step on the free-play time. Asserted at 3e-9.
    let t_end = 0.1;
    for (up, down) in [(5e-4, 0.0), (2.5e-4, 2.5e-4)] {
        let sets = [("recoil.model", "locked".into()), ("clearance_up", up.into()), ("clearance_down", down.into())];
        let g = gun(&sets);
        let sim = Simulation { t_end, rtol: 1e-11, atol: 1e-15, ..Simulation::default() };
        let r = solve(&g, &sim);
        let (exit, gmax, gmin, engagements, t_free) = brute_force(&gun_value(&sets), t_end, 9000);
        eprintln!(
            "δ = ({up}, {down}): exit {:.1e}, max {:.1e}, min {:.1e} relative; t_free {:.1e} s; {engagements} engagements",
            rel(r.gamma_exit, exit),
            rel(r.gamma_max, gmax),
            rel(r.gamma_min, gmin),
            (r.t_free - t_free).abs()
        );
        assert!(rel(r.gamma_exit, exit) < 3e-9, "exit {} vs {exit}", r.gamma_exit);
        assert!(rel(r.gamma_max, gmax) < 3e-9, "max {} vs {gmax}", r.gamma_max);
        assert!(rel(r.gamma_min, gmin) < 3e-9, "min {} vs {gmin}", r.gamma_min);
        assert_eq!(r.gear_engagements, engagements);
        assert!((r.t_free - t_free).abs() < 2e-6 * (engagements as f64 + 2.0), "t_free {} vs {t_free}", r.t_free);
        assert!(engagements >= 1);
    }
}

#[test]
fn the_reductions_converge_as_the_tolerance_tightens() {
    let g = gun(&[("clearance_up", 5e-4.into())]);
    let at = |rtol: f64| solve(&g, &Simulation { rtol, atol: rtol * 1e-4, ..Simulation::default() });
    let reference = at(1e-12);
    let err = |r: &Reductions| {
        [
            rel(r.gamma_exit, reference.gamma_exit),
            rel(r.abs_max, reference.abs_max),
            rel(r.t_free, reference.t_free),
            rel(r.engagement_speed_max, reference.engagement_speed_max),
        ]
        .into_iter()
        .fold(0.0, f64::max)
    };
    let errors: Vec<f64> = [1e-6, 1e-8, 1e-10].iter().map(|&t| err(&at(t))).collect();
    eprintln!("largest relative difference from rtol 1e-12 at rtol 1e-6, 1e-8, 1e-10: {errors:?}");
    // The figures the model's documentation states (6e-7, 1.2e-8, 3.7e-10),
    // each asserted with a margin of 3, and falling.
    for (e, stated) in errors.iter().zip([5.9e-7, 1.24e-8, 3.7e-10]) {
        assert!(*e <= 3.0 * stated, "{errors:?} against {stated:e}");
    }
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    for rtol in [1e-6, 1e-8, 1e-10] {
        assert_eq!(at(rtol).gear_engagements, reference.gear_engagements);
    }
}

#[test]
fn negative_or_non_finite_clearances_are_bad_input() {
    for (k, v) in [("clearance_up", serde_json::json!(-1e-4)), ("clearance_down", serde_json::json!(-0.1))] {
        let mut j = spec::paper();
        spec::set_field(&mut j, k, v).unwrap();
        let e = Gun::from_json(&j).unwrap_err().to_string();
        assert!(e.contains(k) && e.contains("≥ 0"), "{e}");
    }
    // JSON has no NaN or infinity: they come from `--set`, and are refused
    // there with the field named, before any solve.
    for k in ["clearance_up", "clearance_down"] {
        for v in ["inf", "-inf", "nan", "1e400"] {
            let e = spec::parse_value(k, v).map(|_| ()).unwrap_err().to_string();
            assert!(e.contains(k) && e.contains("non-finite") && e.contains(v), "{k}={v}: {e}");
        }
    }
    let _ = GAMMA_DOT;
}
