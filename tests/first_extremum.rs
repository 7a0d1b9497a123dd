//! The first local extremum near a direction reversal (`docs/model.md` section 5):
//! starting from rest, γ first moves the way γ̈(0+) points, so on cases a
//! hair's breadth either side of the d where γ̈(0+) changes sign,
//! `initial_direction` must be that sign, even when the first extremum is a
//! dip of 1e-15 rad a few microseconds after t = 0 (or, 1e-8 m from the
//! reversal, of 1e-27 rad within a nanosecond): far below the noise floor,
//! yet counted, its swing to the next extremum being the vibration's.

mod refmodel;

use backlash::gun::{BoreMoment, Gun};
use backlash::reductions::simulate;
use backlash::solve::Simulation;

fn gun(e: f64, d: f64, bore: BoreMoment) -> Gun {
    let mut g = Gun::paper();
    g.e = e;
    g.d = d;
    g.bore_moment = bore;
    g
}

/// γ̈(0+) of the equation as stated: the right-hand side at the start, by
/// the independent reference's equation (`tests/refmodel`), not the
/// engine's.
fn gamma_ddot0(g: &Gun) -> f64 {
    let bore = match g.bore_moment {
        BoreMoment::Paper => "\"paper\"",
        BoreMoment::GasMomentum => "\"gas_momentum\"",
    };
    let v = refmodel::gun_json(&[("e", &format!("{:e}", g.e)), ("d", &format!("{:e}", g.d)), ("bore_moment", bore)]);
    let p = refmodel::P::from_json(&v);
    assert_eq!((p.e, p.d), (g.e, g.d), "the reference reads the same offsets");
    let y: refmodel::Y = [p.gamma0, p.gamma_dot0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let phase =
        if p.force(0.0, &y, true) > p.threshold(0.0) { refmodel::Phase::Recoil } else { refmodel::Phase::Waiting };
    refmodel::rhs(&p, 0.0, &y, true, phase)[refmodel::GAMMA_DOT]
}

/// The d in [lo, hi] where γ̈(0+) changes sign, by bisection to 1e-15 m.
fn reversal(e: f64, bore: BoreMoment, mut lo: f64, mut hi: f64) -> f64 {
    let s_lo = gamma_ddot0(&gun(e, lo, bore)).signum();
    assert_ne!(s_lo, gamma_ddot0(&gun(e, hi, bore)).signum(), "no reversal in [{lo}, {hi}]");
    while hi - lo > 1e-15 {
        let mid = 0.5 * (lo + hi);
        if gamma_ddot0(&gun(e, mid, bore)).signum() == s_lo {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn initial_direction_is_the_sign_of_the_initial_acceleration_next_to_a_reversal() {
    let sim = Simulation::default();
    let mut checked = 0;
    let mut dips = 0;
    let mut formulations = Vec::new();
    for bore in [BoreMoment::Paper, BoreMoment::GasMomentum] {
        for e in [0.015, 0.03, 0.06] {
            // Figure 5's reversal lies between d = 0.03 and 0.6 m.
            let Some(d0) = [(0.03, 0.6), (-0.6, -0.03)]
                .iter()
                .find(|(a, b)| gamma_ddot0(&gun(e, *a, bore)).signum() != gamma_ddot0(&gun(e, *b, bore)).signum())
                .map(|&(a, b)| reversal(e, bore, a, b))
            else {
                continue;
            };
            if !formulations.contains(&bore) {
                formulations.push(bore);
            }
            for k in 1..=10 {
                for side in [-1.0, 1.0] {
                    let d = d0 + side * k as f64 * 1e-5;
                    let g = gun(e, d, bore);
                    let want = gamma_ddot0(&g).signum() as i32;
                    let r = simulate(&g, &sim, &mut []).unwrap().reductions;
                    assert_eq!(
                        r.initial_direction, want,
                        "{bore:?}, e = {e}, d = {d} ({:+e} m from the reversal): γ̈(0+) = {:e}, first extremum {:e} at {:e} s",
                        d - d0,
                        gamma_ddot0(&g),
                        r.gamma_first,
                        r.t_first
                    );
                    // The first extremum has the direction's sign and comes
                    // after the start, before the muzzle exit.
                    assert_eq!(r.gamma_first.signum() as i32, want);
                    assert!(r.t_first > 0.0 && r.t_first < g.t_g, "t_first = {}", r.t_first);
                    checked += 1;
                }
            }
            // Next to the reversal the first motion is tiny and early.
            let g = gun(e, d0 + 1e-5, bore);
            let r = simulate(&g, &sim, &mut []).unwrap().reductions;
            assert!(r.gamma_first.abs() < 1e-9 && r.t_first < 1e-3, "{:e} at {:e} s", r.gamma_first, r.t_first);
            // Closer still, on the side where γ̈(0+) points against the
            // motion that follows, the first extremum is a dip far below the
            // noise floor (atol 1e-12) within microseconds; it still counts,
            // because its swing to the next extremum is the vibration's.
            let mut here = 0;
            for off in [1e-7, -1e-7, 1e-8, -1e-8] {
                let g = gun(e, d0 + off, bore);
                let want = gamma_ddot0(&g).signum() as i32;
                let r = simulate(&g, &sim, &mut []).unwrap().reductions;
                eprintln!("{bore:?} e = {e}, {off:+e} m: first extremum {:e} rad at {:e} s", r.gamma_first, r.t_first);
                assert_eq!(r.initial_direction, want, "{bore:?} e = {e}, {off:+e} m from the reversal");
                if r.gamma_first.abs() < 1e-12 && r.t_first < 1e-5 {
                    here += 1;
                }
            }
            assert!(here >= 2, "{bore:?} e = {e}: no microsecond dip next to the reversal");
            dips += here;
        }
    }
    assert!(checked >= 60, "only {checked} cases next to a reversal");
    assert!(dips >= 8, "only {dips} dips");
    assert_eq!(formulations.len(), 2, "a reversal under both formulations");
}

#[test]
fn a_start_with_motion_takes_its_direction_from_the_initial_rate() {
    // γ̇0 ≠ 0 decides the first motion whatever γ̈(0+) says.
    for (rate, want) in [(1e-3, 1), (-1e-3, -1)] {
        let mut g = Gun::paper();
        g.gamma_dot0 = rate;
        let r = simulate(&g, &Simulation::default(), &mut []).unwrap().reductions;
        assert_eq!(r.initial_direction, want);
        assert_eq!(r.gamma_first.signum() as i32, want);
    }
}
