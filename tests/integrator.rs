//! The integrator on problems with exact solutions: observed orders of the
//! propagated solution and of the dense output, tolerance proportionality of
//! adaptive solves, and bounded work.

use backlash::integrator::{Rk, Settings, DOP853};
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
