//! The integrator on problems with exact solutions: observed orders of the
//! propagated solution and of the dense output, tolerance proportionality of
//! adaptive solves, and bounded work.

#![allow(clippy::excessive_precision)] // dop853.f's printed values and the orbit's constants, as published

use backlash::integrator::{Rk, Settings, Stepper, DOP853};
use nalgebra::SVector;

type S2 = SVector<f64, 2>;

/// y0' = y0 cos t, y1' = −2t y1²: y0 = exp(sin t), y1 = 1/(1 + t²).
fn rhs(t: f64, y: &S2) -> S2 {
    S2::new(y[0] * t.cos(), -2.0 * t * y[1] * y[1])
}

fn exact(t: f64) -> S2 {
    S2::new(t.sin().exp(), 1.0 / (1.0 + t * t))
}

fn max_err(a: &S2, b: &S2) -> f64 {
    (a - b).abs().max()
}

/// Least-squares slope of log(err) against log(h).
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (sx, sy) = points.iter().fold((0.0, 0.0), |(a, b), (h, e)| (a + h.ln(), b + e.ln()));
    let (mx, my) = (sx / n, sy / n);
    let num: f64 = points.iter().map(|(h, e)| (h.ln() - mx) * (e.ln() - my)).sum();
    let den: f64 = points.iter().map(|(h, _)| (h.ln() - mx).powi(2)).sum();
    num / den
}

fn observed_order<F: FnMut(f64, &S2) -> S2>(mut f: F, exact: impl Fn(f64) -> S2, t1: f64, ns: &[usize]) -> f64 {
    let mut pts = Vec::new();
    for &n in ns {
        let mut rk: Rk<2> = Rk::new(&DOP853, Settings::default());
        let y = rk.fixed_steps(&mut f, 0.0, exact(0.0), t1, n);
        pts.push((t1 / n as f64, max_err(&y, &exact(t1))));
    }
    assert!(pts.iter().all(|p| p.1 > 1e-12), "errors stay well above round-off: {pts:?}");
    let p = slope(&pts);
    eprintln!("DOP853 observed order {p:.3} from {pts:?}");
    p
}

#[test]
fn propagated_solution_converges_at_order_8() {
    let nominal = DOP853.order as f64;
    // A linear oscillator over ten periods: the error is the stability
    // function's, so the asymptotic range starts early. (Nonlinear problems
    // show 8.5-8.7 between round-off and the pre-asymptotic range; their
    // accuracy is checked against the tolerance below.)
    let osc = observed_order(
        |_t, y| S2::new(y[1], -y[0]),
        |t| S2::new(t.cos(), -t.sin()),
        20.0 * std::f64::consts::PI,
        &[100, 120, 140, 160, 200],
    );
    assert!((osc - nominal).abs() <= 0.3, "oscillator: observed order {osc} vs nominal {nominal}");
}

#[test]
fn dense_output_converges_at_order_7() {
    // Local error of a q-th order continuous extension is O(h^(q+1)).
    let t0 = 0.4;
    for theta in [0.3, 0.5, 0.8] {
        let mut pts = Vec::new();
        for h in [0.4, 0.3, 0.2, 0.15, 0.1] {
            let mut rk: Rk<2> = Rk::new(&DOP853, Settings::default());
            rk.fixed_steps(&mut rhs, t0, exact(t0), t0 + h, 1);
            let t = t0 + theta * h;
            let d = *rk.dense(&mut rhs);
            pts.push((h, max_err(&d.eval(t), &exact(t))));
        }
        let p = slope(&pts) - 1.0;
        eprintln!("dense output at θ = {theta}: observed order {p:.3} from {pts:?}");
        assert!(
            (p - DOP853.dense.order as f64).abs() <= 0.3,
            "θ = {theta}: observed {p} vs nominal {}",
            DOP853.dense.order
        );
    }
}

#[test]
fn dense_output_matches_the_step_ends() {
    let mut rk: Rk<2> = Rk::new(&DOP853, Settings::default());
    let y1 = rk.fixed_steps(&mut rhs, 0.2, exact(0.2), 0.5, 1);
    let d = *rk.dense(&mut rhs);
    assert!(max_err(&d.eval(0.2), &exact(0.2)) < 1e-15);
    assert!(max_err(&d.eval(0.5), &y1) < 1e-15);
}

/// Adaptive solve to `t1`, returning the end state and the work done.
fn adaptive(rtol: f64, t1: f64) -> (S2, u64) {
    let settings = Settings { rtol, atol: rtol * 1e-3, ..Settings::default() };
    let mut rk: Rk<2> = Rk::new(&DOP853, settings);
    rk.restart(&mut rhs, 0.0, exact(0.0), t1).unwrap();
    while rk.t() < t1 {
        rk.step(&mut rhs, t1).unwrap();
    }
    assert_eq!(rk.t(), t1, "lands exactly on the stop time");
    (*rk.y(), rk.stats().evaluations)
}

#[test]
fn adaptive_error_scales_with_the_tolerance_and_work_is_bounded() {
    let t1 = 6.0;
    let mut last_evals = 0;
    for rtol in [1e-6, 1e-8, 1e-10, 1e-12] {
        let (y, evals) = adaptive(rtol, t1);
        let ex = exact(t1);
        let scaled = ((y - ex).component_div(&ex.map(|v| v.abs()))).abs().max() / rtol;
        eprintln!("rtol {rtol:e}: error/rtol = {scaled:.3}, {evals} evaluations");
        assert!(scaled < 20.0, "rtol {rtol:e}: global error is {scaled} × rtol");
        // An 8th-order method: 100× tighter costs about 100^(1/8) ≈ 1.8× the work.
        assert!(evals < 2000, "rtol {rtol:e}: {evals} evaluations");
        assert!(evals >= last_evals, "tighter tolerance never costs less work");
        last_evals = evals;
    }
}

#[test]
fn step_size_underflow_is_an_error_not_a_panic() {
    // y' = y², y(0) = 1 blows up at t = 1.
    let mut f = |_t: f64, y: &SVector<f64, 1>| SVector::<f64, 1>::new(y[0] * y[0]);
    let mut rk: Rk<1> = Rk::new(&DOP853, Settings::default());
    rk.restart(&mut f, 0.0, SVector::<f64, 1>::new(1.0), 2.0).unwrap();
    let mut err = None;
    while rk.t() < 2.0 {
        if let Err(e) = rk.step(&mut f, 2.0) {
            err = Some(e);
            break;
        }
    }
    let e = err.expect("the blow-up cannot be integrated through");
    assert!(rk.t() < 1.0 + 1e-6 && rk.t() > 0.99, "stops at the singularity, t = {}", rk.t());
    eprintln!("{e}");
}

type S4 = SVector<f64, 4>;

/// What `dop853.f` reports: y(x_end) and NFCN, NSTEP, NACCPT, NREJCT.
struct Dop853Run {
    y: (f64, f64),
    fcn: u64,
    steps: u64,
    accepted: u64,
    rejected: u64,
}

/// Solves with the engine's stepper at `dop853.f`'s settings (ITOL = 0 so
/// RTOL = ATOL = tol, safety 0.9, FAC1 = 0.333, FAC2 = 6, β = 0, HMAX =
/// x_end − x0) and reports what `dop853.f` would count. Two counting
/// rules differ, by construction, not by arithmetic: the engine evaluates
/// the last (FSAL) stage f(x + h, y_new) with the other stages of every
/// attempted step, `dop853.f` only after accepting it (NFCN = 2 + 11·NSTEP +
/// NACCPT), so the engine has one evaluation more per rejected step; and
/// `dop853.f` does not count a rejection before the first accepted step in
/// NREJCT (`IF (NACCPT.GE.1) NREJCT=NREJCT+1`), though it does in NSTEP.
fn like_dop853<const N: usize>(
    mut f: impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    y0: SVector<f64, N>,
    x_end: f64,
    tol: f64,
) -> Dop853Run {
    let settings = Settings { rtol: tol, atol: tol, safety: 0.9, fac_min: 0.333, fac_max: 6.0, ..Settings::default() };
    let mut rk: Rk<N> = Rk::new(&DOP853, settings);
    rk.restart(&mut f, 0.0, y0, x_end).unwrap();
    rk.step(&mut f, x_end).unwrap();
    let before_first = rk.stats().rejected;
    while rk.t() < x_end {
        rk.step(&mut f, x_end).unwrap();
    }
    let s = rk.stats();
    let steps = s.accepted + s.rejected;
    Dop853Run {
        y: (rk.y()[0], rk.y()[1]),
        fcn: s.evaluations - s.rejected,
        steps,
        accepted: s.accepted,
        rejected: s.rejected - before_first,
    }
}

fn van_der_pol(_x: f64, y: &S2) -> S2 {
    S2::new(y[1], ((1.0 - y[0] * y[0]) * y[1] - y[0]) / 1e-3)
}

fn arenstorf(_x: f64, y: &S4) -> S4 {
    let mu = 0.012277471;
    let mup = 1.0 - mu;
    let d1 = ((y[0] + mu).powi(2) + y[1] * y[1]).powf(1.5);
    let d2 = ((y[0] - mup).powi(2) + y[1] * y[1]).powf(1.5);
    S4::new(
        y[2],
        y[3],
        y[0] + 2.0 * y[3] - mup * (y[0] + mu) / d1 - mu * (y[0] - mup) / d2,
        y[1] - 2.0 * y[2] - mup * y[1] / d1 - mu * y[1] / d2,
    )
}

/// Hairer and Wanner's `dop853.f` (2002), compiled and run on its classic
/// problems at its defaults: the end values and its counters. The engine's
/// stepper at the same settings takes the same steps, with the same counts
/// and end values, to what floating-point arithmetic allows. The engine
/// scales by reciprocal tolerances and fuses multiply-adds where the Fortran
/// divides and rounds each product, so the two differ in the last bits of
/// every step, and these problems amplify last bits: the test measures how
/// much, by solving again from y0 moved by 1 to 4 ulp (the same code, so
/// the spread is the problem's, not the method's). The end values must lie
/// within 1e-12 (relative; for the orbit, relative to its scale 1) or
/// within four times that spread; a count may differ only where moving y0
/// by an ulp moves it to dop853.f's. Measured: Van der Pol at tol 1e-6
/// differs from dop853.f by 2.3e-9 in y2, and 1-3 ulp in y0 move the
/// engine's own y2 by 2e-10 to 5e-9; at tol 1e-12 one ulp turns the
/// engine's 5012 steps into dop853.f's 5013.
#[test]
fn the_stepper_reproduces_dop853_f_on_its_classic_problems() {
    #[allow(clippy::type_complexity)]
    let vdp: [(f64, (f64, f64), [u64; 4]); 3] = [
        (1e-6, (1.7632342484804793, -0.83568902525382927), [9013, 758, 673, 85]),
        (1e-9, (1.7632345401889102, -0.83568868191466206), [17495, 1468, 1345, 122]),
        (1e-12, (1.7632345402034275, -0.83568868167769794), [60129, 5013, 4984, 27]),
    ];
    let period = 17.0652165601579625588917206249;
    #[allow(clippy::type_complexity)]
    let are: [(f64, (f64, f64), [u64; 4]); 3] = [
        (1e-6, (0.99401907787973354, 4.2060513020298999e-5), [1035, 88, 65, 22]),
        (1e-9, (0.99400001330108501, 4.4863478982693807e-8), [2184, 186, 136, 49]),
        (1e-12, (0.99399999999561661, 5.9116322947971867e-12), [4249, 359, 298, 59]),
    ];
    let counts_of = |r: &Dop853Run| [r.fcn, r.steps, r.accepted, r.rejected];
    let mut exact_counts = 0;
    let mut check = |name: &str, tol: f64, run: &dyn Fn(f64) -> Dop853Run, y: (f64, f64), counts: [u64; 4]| {
        let ours = run(0.0);
        let nudged: Vec<Dop853Run> = (1..=4).map(|k| run(k as f64)).collect();
        // y2 at the orbit's return is ~tol itself: compare with the orbit's
        // scale, 1.
        let scale = |x: f64| if name == "Arenstorf" { 1.0 } else { x.abs() };
        let rel = |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).abs() / scale(b.0)).max((a.1 - b.1).abs() / scale(b.1));
        let spread = nudged.iter().map(|n| rel(n.y, ours.y)).fold(0.0, f64::max);
        let diff = rel(ours.y, y);
        eprintln!(
            "{name} tol {tol:e}: y = ({:e}, {:e}), counts {:?} (dop853.f {counts:?}); difference {diff:.2e}, \
             the engine's own spread over 1-4 ulp in y0 {spread:.2e}",
            ours.y.0,
            ours.y.1,
            counts_of(&ours)
        );
        assert!(
            diff <= 1e-12_f64.max(4.0 * spread),
            "{name} at tol {tol:e}: y = {:?}, dop853.f {y:?}: relative difference {diff:e}, 4 × spread {:e}",
            ours.y,
            4.0 * spread
        );
        if counts_of(&ours) == counts {
            exact_counts += 1;
        } else {
            assert!(
                nudged.iter().any(|n| counts_of(n) == counts),
                "{name} at tol {tol:e}: fcn, steps, accepted, rejected {:?}, dop853.f {counts:?}, and no ulp of y0 gives them",
                counts_of(&ours)
            );
        }
    };
    for (tol, y, counts) in vdp {
        let run = |k: f64| like_dop853(van_der_pol, S2::new(2.0 + k * 4.440892098500626e-16, 0.0), 2.0, tol);
        check("Van der Pol", tol, &run, y, counts);
    }
    for (tol, y, counts) in are {
        let run = |k: f64| {
            let y0 = S4::new(0.994 + k * 1.1102230246251565e-16, 0.0, 0.0, -2.00158510637908252240537862224);
            like_dop853(arenstorf, y0, period, tol)
        };
        check("Arenstorf", tol, &run, y, counts);
    }
    assert!(exact_counts >= 5, "the counts of {exact_counts} runs of 6 are dop853.f's exactly");
}

/// Kepler's two-body problem, q'' = −q/|q|³, from pericentre of an orbit of
/// eccentricity `e` (period 2π): the exact state at t by Kepler's equation.
fn kepler(_t: f64, y: &S4) -> S4 {
    let r3 = (y[0] * y[0] + y[1] * y[1]).powf(1.5);
    S4::new(y[2], y[3], -y[0] / r3, -y[1] / r3)
}

fn kepler_exact(e: f64, t: f64) -> S4 {
    let mut ea = t;
    for _ in 0..50 {
        ea -= (ea - e * ea.sin() - t) / (1.0 - e * ea.cos());
    }
    let (b, d) = ((1.0 - e * e).sqrt(), 1.0 - e * ea.cos());
    S4::new(ea.cos() - e, b * ea.sin(), -ea.sin() / d, b * ea.cos() / d)
}

/// y = (sin t², cos t²): y1' = 2t·y2, y2' = −2t·y1, a non-autonomous system
/// whose stages see a time-varying field (the order conditions with the
/// nodes c).
fn sin_t2(t: f64, y: &S2) -> S2 {
    S2::new(2.0 * t * y[1], -2.0 * t * y[0])
}

/// The observed order of the global error over fixed steps n = 10·1.25^k
/// (Euclidean norm against `exact`), fitted over the asymptotic range: from
/// where the error has fallen below 1e-6 (the pre-asymptotic terms, h^9 and
/// beyond, then under a tenth of the h^8 term on these problems: the local
/// slopes settle) down to 1000 times the round-off floor, the smallest
/// error the sweep reaches, where the slopes turn erratic. Returns the
/// order and the points fitted.
fn global_order<const N: usize>(
    tab: &'static backlash::integrator::Tableau,
    mut f: impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    exact: impl Fn(f64) -> SVector<f64, N>,
    t1: f64,
) -> (f64, Vec<(f64, f64)>) {
    let mut all = Vec::new();
    for k in 0..34 {
        let n = (10.0 * 1.25f64.powi(k)).round() as usize;
        let mut rk: Stepper<SVector<f64, N>> = Stepper::new(tab, Settings::default());
        let y = rk.fixed_steps(&mut f, 0.0, exact(0.0), t1, n);
        all.push((t1 / n as f64, (y - exact(t1)).norm()));
    }
    let floor = all.iter().map(|p| p.1).fold(f64::INFINITY, f64::min).max(1e-16);
    // The first point inside the range and every later point until the
    // errors reach 1000 × the floor.
    let fitted: Vec<(f64, f64)> =
        all.iter().copied().skip_while(|p| p.1 > 1e-6).take_while(|p| p.1 > 1e3 * floor).collect();
    // Too few points in the range: no order to observe.
    let p = if fitted.len() >= 4 { slope(&fitted) } else { f64::NAN };
    (p, fitted)
}

/// The observed order of one step from the exact state, the local error
/// taken as the largest over the `starts` (one start can sit where the
/// leading error term changes sign): O(h^(p+1)), over h = 0.4·0.8^k from
/// where it falls below 1e-8 to where it reaches 1e-14, 100 times above the
/// round-off of one step.
fn local_order<const N: usize>(
    tab: &'static backlash::integrator::Tableau,
    mut f: impl FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    exact: impl Fn(f64) -> SVector<f64, N>,
    starts: &[f64],
) -> (f64, Vec<(f64, f64)>) {
    let mut pts = Vec::new();
    for k in 0..60 {
        let h = 0.4 * 0.8f64.powi(k);
        let err = starts
            .iter()
            .map(|&t0| {
                let mut rk: Stepper<SVector<f64, N>> = Stepper::new(tab, Settings::default());
                let y = rk.fixed_steps(&mut f, t0, exact(t0), t0 + h, 1);
                (y - exact(t0 + h)).norm()
            })
            .fold(0.0, f64::max);
        if err < 1e-14 {
            break;
        }
        if err < 1e-8 {
            pts.push((h, err));
        }
    }
    let p = if pts.len() >= 4 { slope(&pts) - 1.0 } else { f64::NAN };
    (p, pts)
}

/// DOP853 with one digit of one coefficient wrong: a65 in its ninth
/// significant digit (6.021653898e-2 → 6.021653908e-2), a defect that would
/// pass a glance at loose tolerances.
fn wrong_digit() -> &'static backlash::integrator::Tableau {
    use backlash::integrator::Tableau;
    let mut rows: Vec<&'static [f64]> = DOP853.a.to_vec();
    let mut row6 = DOP853.a[6].to_vec();
    row6[4] += 1e-10;
    rows[6] = Box::leak(row6.into_boxed_slice());
    let a: &'static [&'static [f64]] = Box::leak(rows.into_boxed_slice());
    let tab = Tableau {
        name: "DOP853 with a wrong digit",
        order: DOP853.order,
        error_order: DOP853.error_order,
        c: DOP853.c,
        a,
        b: DOP853.b,
        error: match DOP853.error {
            backlash::integrator::tableau::ErrorEstimate::Dop853 { e5, e3 } => {
                backlash::integrator::tableau::ErrorEstimate::Dop853 { e5, e3 }
            }
        },
        dense: backlash::integrator::tableau::DenseSpec {
            order: DOP853.dense.order,
            extra_c: DOP853.dense.extra_c,
            extra_a: DOP853.dense.extra_a,
            d: DOP853.dense.d,
        },
    };
    Box::leak(Box::new(tab))
}

#[test]
fn propagated_solution_converges_at_order_8_on_nonlinear_problems() {
    let nominal = DOP853.order as f64;
    // Global errors: the circular orbit and sin t². (An eccentric orbit's
    // global error keeps an h^9 term of the opposite sign down to round-off:
    // at e = 0.1 the local slopes climb 7.1, 7.4, 7.6, 7.7 from 1e-8 to
    // 1e-11 and the floor, 1e-13, comes first. Eccentric orbits are checked
    // one step at a time below, where round-off is 1e-16.)
    let cases: [(&str, f64); 2] = [("Kepler, e = 0", 0.0), ("sin t²", f64::NAN)];
    // Which problems see the wrong digit (a plateau of its error, or an
    // order outside the band).
    let mut caught = Vec::new();
    for (name, e) in cases {
        let run = |tab| {
            if e.is_nan() {
                global_order(tab, sin_t2, |t| S2::new((t * t).sin(), (t * t).cos()), 3.0)
            } else {
                global_order(tab, kepler, |t| kepler_exact(e, t), 4.0 * std::f64::consts::PI)
            }
        };
        let (p, pts) = run(&DOP853);
        eprintln!(
            "{name}: global order {p:.3} over {} step sizes, errors {:.1e} to {:.1e}",
            pts.len(),
            pts.first().map_or(f64::NAN, |p| p.1),
            pts.last().map_or(f64::NAN, |p| p.1)
        );
        assert!((p - nominal).abs() <= 0.3, "{name}: observed order {p} vs nominal {nominal}: {pts:?}");
        let (bad, _) = run(wrong_digit());
        eprintln!("{name}: with a wrong digit {bad:.3}");
        caught.push((name, bad.is_nan() || (bad - nominal).abs() > 0.3));
    }
    // One step from the exact state, around an eccentric orbit (e = 0.5,
    // pericentre at t = 0): the local error's order less one.
    let starts = [0.0, 0.8, 2.0, 3.1, 4.5, 5.9];
    let (p, pts) = local_order(&DOP853, kepler, |t| kepler_exact(0.5, t), &starts);
    eprintln!("Kepler e = 0.5, one step: order {p:.3} from {pts:?}");
    assert!((p - nominal).abs() <= 0.3, "Kepler e = 0.5, one step: observed order {p} vs nominal {nominal}: {pts:?}");
    let (bad, _) = local_order(wrong_digit(), kepler, |t| kepler_exact(0.5, t), &starts);
    eprintln!("Kepler e = 0.5, one step, with a wrong digit: {bad:.3}");
    caught.push(("Kepler e = 0.5, one step", bad.is_nan() || (bad - nominal).abs() > 0.3));
    // The digit is wrong by 1.7e-9 relative: the Kepler problems see it (its
    // error term, h² and up, dominates theirs); sin t² hardly does.
    eprintln!("the wrong digit is seen by {caught:?}");
    assert!(caught[0].1 && caught[2].1, "a wrong tableau digit passes: {caught:?}");
}

/// `HINIT` of `dop853.f`, written out for a linear problem y' = a·y: the
/// first step the stepper takes.
#[test]
fn the_first_step_is_dop853_f_s_initial_step() {
    let a = -1.3;
    let y0 = S4::new(1.0, -0.5, 0.25, 2.0);
    let (tol, x_end) = (1e-6, 10.0);
    let f = |y: &S4| y * a;
    // Its sums over the components (the norms are not divided by n).
    let sk = y0.map(|v| tol + tol * v.abs());
    let f0 = f(&y0);
    let dnf: f64 = (0..4).map(|i| (f0[i] / sk[i]).powi(2)).sum();
    let dny: f64 = (0..4).map(|i| (y0[i] / sk[i]).powi(2)).sum();
    let h = if dnf <= 1e-10 || dny <= 1e-10 { 1e-6 } else { (dny / dnf).sqrt() * 0.01 }.min(x_end);
    let f1 = f(&(y0 + f0 * h));
    let der2 = (0..4).map(|i| ((f1[i] - f0[i]) / sk[i]).powi(2)).sum::<f64>().sqrt() / h;
    let der12 = der2.abs().max(dnf.sqrt());
    let h1 = if der12 <= 1e-15 { (h * 1e-3).max(1e-6) } else { (0.01 / der12).powf(1.0 / 8.0) };
    let want = (100.0 * h).min(h1).min(x_end);
    assert!(h1 < 100.0 * h, "the test must reach the h1 branch, where sums and means differ");
    let mut sys = |_t: f64, y: &S4| f(y);
    let settings = Settings { rtol: tol, atol: tol, ..Settings::default() };
    let mut rk: Rk<4> = Rk::new(&DOP853, settings);
    rk.restart(&mut sys, 0.0, y0, x_end).unwrap();
    rk.step(&mut sys, x_end).unwrap();
    assert_eq!(rk.stats().rejected, 0);
    assert!((rk.t() - want).abs() <= 1e-15 * want, "first step {}, dop853.f's HINIT {want}", rk.t());
}
