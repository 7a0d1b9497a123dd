//! `docs/model.md` section 7: with the recoil locked and the projectile's inertia
//! ignored, J and c are constant and eq. (18) is linear with constant
//! coefficients, so eq. (19), the Duhamel integral of Mo(t), is exact. It is
//! evaluated here by adaptive quadrature of an independently written Mo(t)
//! and compared with the integrator's dense output.

mod common;

use backlash::gun::{spec, Gun};
use backlash::model::{Model, Phase, State, GAMMA};
use backlash::reductions::simulate;
use backlash::solve::{Ends, Observer, Segment, Simulation};
use common::{integrate, Kinematics};

/// Records γ at requested times from the dense output.
struct Probe {
    times: Vec<f64>,
    values: Vec<(f64, f64)>,
}

impl Observer for Probe {
    fn start(&mut self, _m: &Model, _p: Phase, t: f64, y: &State) {
        if self.times.first() == Some(&t) {
            self.values.push((t, y[GAMMA]));
        }
    }
    fn wants_dense(&mut self, e: &Ends) -> bool {
        self.times.iter().any(|&t| t > e.ta && t <= e.tb)
    }
    fn segment(&mut self, seg: &Segment) {
        for &t in &self.times {
            if t > seg.ends.ta && t <= seg.ends.tb {
                let g = if t == seg.ends.tb { seg.ends.yb[GAMMA] } else { seg.dense.unwrap().component(GAMMA, t) };
                self.values.push((t, g));
            }
        }
    }
}

/// γ(t) from eq. (19): free response to (γ0, γ̇0) plus the Duhamel integral.
fn duhamel(g: &Gun, t: f64) -> f64 {
    let kin = Kinematics::of(g);
    let m_eff = g.m + g.omega / 2.0;
    let (kappa_in, kappa_out) = match g.bore_moment {
        spec::BoreMoment::Paper => (1.0 / (1.0 + g.omega / (2.0 * g.m)), 0.0),
        spec::BoreMoment::GasMomentum => (1.0, 1.0),
    };
    let de = g.d + g.e;
    let mo = |tau: f64| {
        let f = kin.force(tau);
        if tau <= g.t_g {
            let v = kin.i1(tau) / m_eff;
            let xp = g.x_p0 + kin.i2(tau) / m_eff;
            // ΔM is held by the gear at rest (model.md section 12): the
            // linear gear's k·(γ + γ_s) = k·γ + ΔM cancels Mo's ΔM.
            kappa_in * f * de + g.m * v * v * xp / g.rho - g.m * g.g * xp * g.phi.cos()
        } else {
            kappa_out * f * de
        }
    };
    let j = g.J_k0;
    let wn = (g.k / j).sqrt();
    let zeta = g.c() / (2.0 * (g.k * j).sqrt());
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    let free = (-zeta * wn * t).exp()
        * (g.gamma0 * (wd * t).cos() + (g.gamma_dot0 + zeta * wn * g.gamma0) / wd * (wd * t).sin());
    let mut kernel = |tau: f64| mo(tau) * (-zeta * wn * (t - tau)).exp() * (wd * (t - tau)).sin();
    // Mo jumps at t_g (κ and the projectile terms), so integrate each side.
    let scale = 1e-16 * (kin.force(0.0) * de.abs().max(0.01) + g.delta_M.abs() + 1.0);
    let forced = integrate(&mut kernel, 0.0, t.min(g.t_g), scale) + integrate(&mut kernel, g.t_g.min(t), t, scale);
    free + forced / (j * wd)
}

fn check(sets: &[(&str, &str)]) {
    let mut v = spec::paper();
    for (k, val) in [("recoil.model", "locked"), ("projectile_inertia", "none")].iter().chain(sets) {
        spec::set_field(&mut v, k, spec::parse_value(k, val).unwrap()).unwrap();
    }
    let gun = Gun::from_json(&v).unwrap();
    let sim = Simulation { rtol: 1e-13, atol: 1e-17, ..Simulation::default() };
    // Times spanning the in-bore phase, exit, and the free vibration.
    let times: Vec<f64> = (1..=50).map(|i| i as f64 * 0.01).chain([0.001, 0.003, 0.006, 0.009]).collect();
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let mut probe = Probe { times: sorted, values: Vec::new() };
    simulate(&gun, &sim, &mut [&mut probe]).unwrap();
    assert_eq!(probe.values.len(), times.len(), "every probe time was visited");
    let exact: Vec<(f64, f64, f64)> = probe.values.iter().map(|&(t, g)| (t, g, duhamel(&gun, t))).collect();
    let peak = exact.iter().map(|e| e.2.abs()).fold(0.0, f64::max);
    let mut pointwise = 0;
    for &(t, got, want) in &exact {
        // Against the amplitude everywhere, pointwise wherever γ is not near
        // one of its zero crossings.
        assert!((got - want).abs() <= 2e-11 * peak, "{sets:?} t = {t}: engine {got:e}, eq. 19 {want:e}, peak {peak:e}");
        if want.abs() >= 1e-3 * peak {
            pointwise += 1;
            assert!(((got - want) / want).abs() <= 2e-11, "{sets:?} t = {t}: engine {got:e}, eq. 19 {want:e}");
        }
    }
    assert!(pointwise >= 40, "{sets:?}: only {pointwise} probe times away from zero crossings");
    let worst =
        exact.iter().filter(|e| e.2.abs() >= 1e-3 * peak).map(|e| ((e.1 - e.2) / e.2).abs()).fold(0.0, f64::max);
    eprintln!("{sets:?}: worst pointwise relative error {worst:.2e} over {pointwise} times, peak {peak:.4e} rad");
}

#[test]
fn eq19_paper_moment() {
    check(&[]);
}

#[test]
fn eq19_gas_momentum() {
    check(&[("bore_moment", "gas_momentum")]);
}

#[test]
fn eq19_with_initial_conditions_balancer_and_offsets() {
    check(&[
        ("gamma0", "2e-4"),
        ("gamma_dot0", "-0.05"),
        ("delta_M", "150"),
        ("x_p0", "0.4"),
        ("phi", "0.3"),
        ("e", "-0.05"),
        ("d", "0.2"),
        ("c", "60000"),
    ]);
}
