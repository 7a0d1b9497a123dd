//! The independent reference solution of the full model (see
//! `tests/reference.rs`, which checks the engine against it), written from
//! `docs/model.md` alone: shared by the tests that need the equation's
//! right-hand side without the engine's (`first_extremum.rs`,
//! `clearance.rs`).
#![allow(dead_code, unused_imports)]

use backlash::gun::{spec, Gun};
use backlash::reductions::simulate;
use backlash::solve::Simulation;
use serde_json::Value;

pub const GAMMA: usize = 0;
pub const GAMMA_DOT: usize = 1;
pub const V: usize = 3;
pub const X: usize = 4;
pub const VX: usize = 5;
/// The powders' burnt thickness z_1, z_2 (a charge only).
pub const Z: usize = 6;

pub type Y = [f64; 8];

/// One powder as `docs/model.md` section 11 gives it (I and f already at
/// the charge temperature).
#[derive(Debug, Clone, Copy)]
pub struct Grain {
    pub omega: f64,
    pub f: f64,
    pub b: f64,
    pub delta: f64,
    pub k: f64,
    pub tp: f64,
    pub i: f64,
    pub nu: f64,
    pub ze: f64,
    pub k1: f64,
    pub l1: f64,
    pub m1: f64,
    pub k2: f64,
    pub l2: f64,
    pub m2: f64,
}

/// A charge: the chamber, the igniter gas and the powders, with the
/// derived constants of section 11.
#[derive(Debug, Clone)]
pub struct Ch {
    pub w0: f64,
    pub travel: f64,
    pub p0: f64,
    pub omega_ig: f64,
    pub e0: f64,
    pub f_ig: f64,
    pub b_ig: f64,
    pub k_ig: f64,
    pub t_ig: f64,
    pub phi: f64,
    pub grains: Vec<Grain>,
    pub beta: Option<f64>,
}

/// The bundled powders of section 11's table.
pub fn bundled(name: &str) -> [f64; 13] {
    // I_e, f, k, T_p, δ, b, z_e, κ1, λ1, κ2, λ2, k_I, k_f
    match name {
        "18/1 tr" => [1.10e6, 1.008e6, 1.223, 2935.0, 1600.0, 1.006e-3, 1.0, 1.0, 0.0, 0.0, 0.0, 1.6e-3, 3.0e-4],
        "14/7" => {
            [9.6e5, 1.000e6, 1.227, 2865.0, 1600.0, 1.015e-3, 1.535, 0.728, 0.174, 0.54328, -0.934, 1.6e-3, 3.0e-4]
        }
        other => panic!("no bundled powder {other}"),
    }
}

impl Ch {
    pub fn from_json(v: &Value, m: f64, phi1: f64) -> Ch {
        let f = |o: &Value, k: &str, d: f64| o.get(k).and_then(Value::as_f64).unwrap_or(d);
        let t0 = f(v, "charge_temperature", 293.15);
        let ig = v.get("igniter").cloned().unwrap_or(Value::Null);
        let (p_ig, f_ig, b_ig, k_ig, t_ig) =
            (f(&ig, "pressure", 1e6), f(&ig, "f", 260e3), f(&ig, "b", 6e-4), f(&ig, "k", 1.22), f(&ig, "T", 2427.0));
        let grains: Vec<Grain> = v["powders"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| {
                let t = bundled(g["powder"].as_str().unwrap());
                let dt = t0 - 293.15;
                Grain {
                    omega: g["omega"].as_f64().unwrap(),
                    f: f(g, "f", t[1]) * (1.0 + f(g, "k_f", t[12]) * dt),
                    b: f(g, "b", t[5]),
                    delta: f(g, "delta", t[4]),
                    k: f(g, "k", t[2]),
                    tp: f(g, "T_p", t[3]),
                    i: f(g, "I_e", t[0]) * (1.0 - f(g, "k_I", t[11]) * dt),
                    nu: f(g, "nu", 1.0),
                    ze: f(g, "z_e", t[6]),
                    k1: f(g, "kappa_1", t[7]),
                    l1: f(g, "lambda_1", t[8]),
                    m1: f(g, "mu_1", 0.0),
                    k2: f(g, "kappa_2", t[9]),
                    l2: f(g, "lambda_2", t[10]),
                    m2: f(g, "mu_2", 0.0),
                }
            })
            .collect();
        let w0 = v["chamber_volume"].as_f64().unwrap();
        let free0 = w0 - grains.iter().map(|g| g.omega / g.delta).sum::<f64>();
        let omega_ig = p_ig / f_ig * free0 / (1.0 + b_ig * p_ig / f_ig);
        let e0 = p_ig / (k_ig - 1.0) * (free0 - omega_ig * b_ig);
        let omega = omega_ig + grains.iter().map(|g| g.omega).sum::<f64>();
        Ch {
            w0,
            travel: v["travel"].as_f64().unwrap(),
            p0: f(v, "shot_start_pressure", 30e6),
            omega_ig,
            e0,
            f_ig,
            b_ig,
            k_ig,
            t_ig,
            phi: phi1 + omega / (3.0 * m),
            grains,
            beta: v.get("after_effect_beta").and_then(Value::as_f64),
        }
    }

    pub fn omega(&self) -> f64 {
        self.omega_ig + self.grains.iter().map(|g| g.omega).sum::<f64>()
    }

    /// ψ(z) of grain g in its form-function stage (0: z ≤ 1, 1: to z_e,
    /// 2: burnt), clipped to [0, 1].
    pub fn psi(g: &Grain, stage: u8, z: f64) -> f64 {
        let v = match stage {
            0 => g.k1 * z * (1.0 + g.l1 * z + g.m1 * z * z),
            1 => g.k1 * (1.0 + g.l1 + g.m1) + g.k2 * (z - 1.0) * (1.0 + g.l2 * (z - 1.0) + g.m2 * (z - 1.0).powi(2)),
            _ => 1.0,
        };
        v.clamp(0.0, 1.0)
    }

    /// The mean pressure of section 11 at travel s, velocity v and the
    /// grains' z.
    pub fn pressure(&self, stages: &[u8; 2], s: f64, v: f64, z: &[f64], area: f64, m: f64) -> f64 {
        let mut num_t = self.e0 - self.phi * m * v * v / 2.0;
        let mut den_t = self.omega_ig * self.f_ig / (self.t_ig * (self.k_ig - 1.0));
        let mut num_p = self.omega_ig * self.f_ig / self.t_ig;
        let mut vol = self.w0 + area * s - self.omega_ig * self.b_ig;
        for (i, g) in self.grains.iter().enumerate() {
            let psi = Self::psi(g, stages[i], z[i]);
            num_t += g.f * g.omega * psi / (g.k - 1.0);
            den_t += g.f * g.omega * psi / (g.tp * (g.k - 1.0));
            num_p += psi * g.omega * g.f / g.tp;
            vol -= g.omega * (1.0 / g.delta - (1.0 / g.delta - g.b) * psi);
        }
        num_p * (num_t / den_t) / vol
    }

    /// The powders' burnt share, ω-weighted.
    pub fn psi_share(&self, stages: &[u8; 2], z: &[f64]) -> f64 {
        let w: f64 = self.grains.iter().map(|g| g.omega).sum();
        self.grains.iter().enumerate().map(|(i, g)| g.omega * Self::psi(g, stages[i], z[i])).sum::<f64>() / w
    }
}

#[derive(Debug, Clone, Copy)]
pub enum Recoil {
    Locked,
    Hydraulic {
        f0: f64,
        kf: f64,
        ft: f64,
        kb: f64,
        kcb: f64,
    },
    /// F_R(t) at the nodes (t_i, F_i), linear between, constant beyond.
    Table {
        t: &'static [f64],
        f: &'static [f64],
    },
}

/// F_R(t) of a table.
pub fn table_at(t: &[f64], f: &[f64], x: f64) -> f64 {
    if x <= t[0] {
        return f[0];
    }
    for i in 0..t.len() - 1 {
        if x <= t[i + 1] {
            return f[i] + (f[i + 1] - f[i]) * (x - t[i]) / (t[i + 1] - t[i]);
        }
    }
    f[f.len() - 1]
}

/// The inputs, read from the resolved gun JSON.
#[derive(Debug, Clone)]
pub struct P {
    pub m: f64,
    pub mr: f64,
    pub omega: f64,
    pub a: f64,
    pub j0: f64,
    pub rho: f64,
    pub phi: f64,
    pub b: f64,
    pub k: f64,
    pub e: f64,
    pub d: f64,
    pub p: [f64; 6],
    pub tg: f64,
    pub c: f64,
    pub dm: f64,
    pub xr0: f64,
    pub xp0: f64,
    pub gamma0: f64,
    pub gamma_dot0: f64,
    pub g: f64,
    pub up: f64,
    pub down: f64,
    pub gas: bool,
    pub sigma: f64,
    pub recoil: Recoil,
    /// The charge, its grains' stages and (once known) the bore force at
    /// exit.
    pub charge: Option<Ch>,
    pub stages: [u8; 2],
    pub f_exit: f64,
}

impl P {
    pub fn from_json(v: &Value) -> P {
        let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}"));
        let charge = v["pressure"].get("interior_ballistics").map(|c| Ch::from_json(c, f("m"), f("phi1")));
        let p: Vec<f64> = match &charge {
            Some(_) => vec![0.0; 6],
            None => v["pressure"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect(),
        };
        let (k, j0) = (f("k"), f("J_k0"));
        // ζ0 = c/(2√(k·J_k0)).
        let c = if v["zeta"].is_number() { 2.0 * f("zeta") * (k * j0).sqrt() } else { f("c") };
        let r = &v["recoil"];
        let recoil = match r["model"].as_str().unwrap() {
            "locked" => Recoil::Locked,
            "hydraulic" => {
                let g = |k: &str| r[k].as_f64().unwrap();
                Recoil::Hydraulic { f0: g("F_f0"), kf: g("k_f"), ft: g("F_T"), kb: g("K_b"), kcb: g("K_cb") }
            }
            "table" => {
                let nums = |k: &str| -> &'static [f64] {
                    Box::leak(r[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>().into())
                };
                Recoil::Table { t: nums("t"), f: nums("F_R") }
            }
            other => panic!("the reference has no {other} recoil"),
        };
        P {
            m: f("m"),
            mr: f("M"),
            omega: charge.as_ref().map_or_else(|| f("omega"), Ch::omega),
            a: f("A"),
            j0,
            rho: f("rho"),
            phi: f("phi"),
            b: f("b"),
            k,
            e: f("e"),
            d: f("d"),
            p: [p[0], p[1], p[2], p[3], p[4], p[5]],
            tg: if charge.is_some() { f64::NAN } else { f("t_g") },
            c,
            dm: f("delta_M"),
            xr0: f("x_R0"),
            xp0: f("x_p0"),
            gamma0: f("gamma0"),
            gamma_dot0: f("gamma_dot0"),
            g: f("g"),
            up: f("clearance_up"),
            down: f("clearance_down"),
            gas: v["bore_moment"] == "gas_momentum",
            sigma: match v["projectile_inertia"].as_str().unwrap() {
                "paper" => -1.0,
                "rigid_body" => 1.0,
                _ => 0.0,
            },
            recoil,
            stages: [0, if charge.as_ref().is_some_and(|c| c.grains.len() > 1) { 0 } else { 2 }],
            charge,
            f_exit: f64::NAN,
        }
    }

    /// The static deflection at which the gear holds ΔM at rest.
    pub fn gamma_s(&self) -> f64 {
        if self.dm > 0.0 {
            self.up + self.dm / self.k
        } else if self.dm < 0.0 {
            -self.down + self.dm / self.k
        } else {
            0.0
        }
    }

    /// The charge's mean pressure at state y.
    pub fn gas_pressure(&self, y: &Y) -> f64 {
        let c = self.charge.as_ref().expect("a charge");
        c.pressure(&self.stages, y[2], y[V], &y[Z..], self.a, self.m)
    }

    /// The bore force: A·p(t) in the bore, A·p(t_g)·e^{−(t−t_g)/b} after;
    /// with a charge (m + ω/2)·v̇, φ·m·v̇ = A·p, in the bore and F(t_g)·
    /// e^{−(t−t_g)/b} after.
    pub fn force(&self, t: f64, y: &Y, bore: bool) -> f64 {
        let poly = |t: f64| self.p.iter().rev().fold(0.0, |acc, c| acc * t + c);
        if let Some(c) = &self.charge {
            return if bore {
                (self.m + self.omega / 2.0) * self.a * self.gas_pressure(y) / (c.phi * self.m)
            } else {
                self.f_exit * (-(t - self.tg) / self.b).exp()
            };
        }
        if bore {
            self.a * poly(t)
        } else {
            self.a * poly(self.tg) * (-(t - self.tg) / self.b).exp()
        }
    }

    /// What the recoiling part must overcome to leave battery at t.
    pub fn threshold(&self, t: f64) -> f64 {
        match self.recoil {
            Recoil::Hydraulic { f0, ft, .. } => f0 + ft - self.mr * self.g * self.phi.sin(),
            Recoil::Table { t: tn, f } => table_at(tn, f, t),
            Recoil::Locked => f64::INFINITY,
        }
    }
}

/// The recoil phases of `docs/model.md` section 3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// In battery before the recoil starts.
    Waiting,
    Recoil,
    Counter,
    /// Back in battery for good (or locked).
    Home,
}

pub fn rhs(p: &P, t: f64, y: &Y, bore: bool, phase: Phase) -> Y {
    let f = p.force(t, y, bore);
    let (ds, dv) = if bore { (y[V], f / (p.m + p.omega / 2.0)) } else { (0.0, 0.0) };
    // The burning law ż = p^ν/I while a grain burns (in the bore).
    let mut dz = [0.0; 2];
    if let (Some(c), true) = (&p.charge, bore) {
        let pr = p.gas_pressure(y);
        for (i, g) in c.grains.iter().enumerate() {
            if p.stages[i] < 2 {
                dz[i] = pr.max(0.0).powf(g.nu) / g.i;
            }
        }
    }
    let sin = p.phi.sin();
    let (dx, dvx) = match (phase, p.recoil) {
        (Phase::Recoil, Recoil::Hydraulic { f0, kf, ft, kb, .. }) => {
            let fr = f0 + kf * y[X] + kb * y[VX] * y[VX] + ft - p.mr * p.g * sin;
            (y[VX], (f - fr) / p.mr)
        }
        (Phase::Counter, Recoil::Hydraulic { f0, kf, ft, kcb, .. }) => {
            let fr = f0 + kf * y[X] - kcb * y[VX] * y[VX] - ft - p.mr * p.g * sin;
            (y[VX], (f - fr) / p.mr)
        }
        (Phase::Recoil | Phase::Counter, Recoil::Table { t: tn, f: fr }) => (y[VX], (f - table_at(tn, fr, t)) / p.mr),
        _ => (0.0, 0.0),
    };
    let xp = p.xp0 + y[2];
    let arm = p.xr0 - y[X];
    let dj_r = p.mr * (arm * arm - p.xr0 * p.xr0);
    let (j, jdot) = if bore {
        (
            p.j0 + dj_r + p.sigma * p.m * (xp * xp - p.xp0 * p.xp0),
            -2.0 * p.mr * arm * y[VX] + p.sigma * 2.0 * p.m * xp * y[V],
        )
    } else {
        let de = p.d + p.e;
        (p.j0 + dj_r - p.sigma * p.m * (p.xp0 * p.xp0 + de * de), -2.0 * p.mr * arm * y[VX])
    };
    let kappa = if p.gas {
        1.0
    } else if bore {
        1.0 / (1.0 + p.omega / (2.0 * p.m))
    } else {
        0.0
    };
    let cos = p.phi.cos();
    let mut mo = -p.mr * dvx * p.d + kappa * f * (p.d + p.e) + p.dm + p.mr * p.g * y[X] * cos;
    if bore {
        mo += p.m * y[V] * y[V] * xp / p.rho - p.m * p.g * xp * cos;
    }
    // The gear's moment at γ + γ_s: at rest it already holds ΔM on the flank
    // ΔM presses (model.md section 12); the linear gear's k·(γ + γ_s).
    let gamma = y[GAMMA] + p.gamma_s();
    let gear = if p.up == 0.0 && p.down == 0.0 {
        p.k * gamma
    } else if gamma > p.up {
        p.k * (gamma - p.up)
    } else if gamma < -p.down {
        p.k * (gamma + p.down)
    } else {
        0.0
    };
    assert!(j > 0.0, "J = {j} at t = {t}");
    [y[GAMMA_DOT], (mo - (jdot + p.c) * y[GAMMA_DOT] - gear) / j, ds, dv, dx, dvx, dz[0], dz[1]]
}

pub fn rk4(p: &P, t: f64, y: &Y, h: f64, bore: bool, phase: Phase) -> Y {
    let add = |y: &Y, k: &Y, s: f64| -> Y { std::array::from_fn(|i| y[i] + s * k[i]) };
    let k1 = rhs(p, t, y, bore, phase);
    let k2 = rhs(p, t + h / 2.0, &add(y, &k1, h / 2.0), bore, phase);
    let k3 = rhs(p, t + h / 2.0, &add(y, &k2, h / 2.0), bore, phase);
    let k4 = rhs(p, t + h, &add(y, &k3, h), bore, phase);
    std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// What the reference reports, as `docs/model.md` section 5 defines it.
#[derive(Debug, Default, Clone)]
pub struct Ref {
    pub gamma_max: (f64, f64),
    pub gamma_min: (f64, f64),
    pub first: Option<(f64, f64)>,
    pub maxima: Vec<f64>,
    /// Every local extremum (t, γ, is a maximum), in time order.
    pub extrema: Vec<(f64, f64, bool)>,
    pub gamma_exit: f64,
    pub gamma_dot_exit: f64,
    pub muzzle_velocity: f64,
    /// Travel at exit, the jump γ + γ̇·x_p/v there.
    pub jump: f64,
    pub recoil_stop: Option<(f64, f64)>,
    /// The charge's figures: the preliminary period, the exit time, the
    /// pressure's maximum and when, at exit, the burnt share at exit.
    pub t_ignition: f64,
    pub t_exit: f64,
    pub p_max: (f64, f64),
    pub p_exit: f64,
    pub psi_exit: f64,
}

/// The event functions whose sign change ends a step early: the recoil
/// phase's own, and the gear's two flanks.
pub fn events(p: &P, t: f64, y: &Y, bore: bool, phase: Phase) -> [f64; 6] {
    let recoil = match phase {
        Phase::Waiting => p.force(t, y, bore) - p.threshold(t),
        Phase::Recoil => y[VX],
        Phase::Counter => y[X],
        Phase::Home => 1.0,
    };
    let gs = y[GAMMA] + p.gamma_s();
    let (up, down) = if p.up > 0.0 || p.down > 0.0 { (gs - p.up, gs + p.down) } else { (1.0, 1.0) };
    // A charge: the grains' kinks (positive before them) and the exit.
    let (mut kink, mut exit) = ([1.0; 2], 1.0);
    if let (Some(c), true) = (&p.charge, bore) {
        for (i, g) in c.grains.iter().enumerate() {
            kink[i] = match p.stages[i] {
                0 => 1.0 - y[Z + i],
                1 => g.ze - y[Z + i],
                _ => 1.0,
            };
        }
        exit = c.travel - y[2];
    }
    [recoil, up, down, kink[0], kink[1], exit]
}

/// A grain's kink: into the second stage, or burnt (z_e = 1, or at z_e).
pub fn next_stage(p: &mut P, i: usize, y: &mut Y) {
    let g = p.charge.as_ref().unwrap().grains[i];
    if p.stages[i] == 0 {
        y[Z + i] = 1.0;
        p.stages[i] = if g.ze > 1.0 { 1 } else { 2 };
    } else {
        y[Z + i] = g.ze;
        p.stages[i] = 2;
    }
}

/// The preliminary period at constant volume: z_i from 0 by RK4 at
/// 0.2 µs until the mean pressure reaches p0 (bisection on the step), the
/// kinks on the way located likewise. Returns its length and z at the
/// shot start.
pub fn preliminary(p: &mut P) -> (f64, [f64; 2]) {
    let c = p.charge.clone().unwrap();
    let pr = |p: &P, z: &[f64; 2]| c.pressure(&p.stages, 0.0, 0.0, z, p.a, p.m);
    let dz = |p: &P, z: &[f64; 2]| -> [f64; 2] {
        let q = pr(p, z);
        std::array::from_fn(|i| {
            if i < c.grains.len() && p.stages[i] < 2 {
                q.powf(c.grains[i].nu) / c.grains[i].i
            } else {
                0.0
            }
        })
    };
    let step = |p: &P, z: &[f64; 2], h: f64| -> [f64; 2] {
        let add = |z: &[f64; 2], k: &[f64; 2], s: f64| -> [f64; 2] { std::array::from_fn(|i| z[i] + s * k[i]) };
        let k1 = dz(p, z);
        let k2 = dz(p, &add(z, &k1, h / 2.0));
        let k3 = dz(p, &add(z, &k2, h / 2.0));
        let k4 = dz(p, &add(z, &k3, h));
        std::array::from_fn(|i| z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    };
    // Event functions: p0 − p, then each grain's kink.
    let ev = |p: &P, z: &[f64; 2]| -> [f64; 3] {
        let mut e = [c.p0 - pr(p, z), 1.0, 1.0];
        for (i, g) in c.grains.iter().enumerate() {
            e[1 + i] = match p.stages[i] {
                0 => 1.0 - z[i],
                1 => g.ze - z[i],
                _ => 1.0,
            };
        }
        e
    };
    let (mut t, mut z) = (0.0, [0.0; 2]);
    if ev(p, &z)[0] <= 0.0 {
        return (0.0, z);
    }
    let h = 0.2e-6;
    loop {
        let z1 = step(p, &z, h);
        let e1 = ev(p, &z1);
        // Where in the step event k's function reaches 0 (bisection).
        let at = |p: &P, k: usize| {
            let (mut lo, mut hi) = (0.0, h);
            for _ in 0..80 {
                let mid = 0.5 * (lo + hi);
                if ev(p, &step(p, &z, mid))[k] > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            hi
        };
        let which = (0..3).filter(|&k| e1[k] <= 0.0).min_by(|&a, &b| at(p, a).total_cmp(&at(p, b)));
        let Some(k) = which else {
            t += h;
            z = z1;
            assert!(t < 1.0, "the reference's charge never reaches p0");
            continue;
        };
        let hi = at(p, k);
        t += hi;
        z = step(p, &z, hi);
        if k == 0 {
            return (t, z);
        }
        let mut y = [0.0; 8];
        y[Z] = z[0];
        y[Z + 1] = z[1];
        next_stage(p, k - 1, &mut y);
        z = [y[Z], y[Z + 1]];
    }
}

/// Bisection on the step length: the τ in (0, h] at which `g` of an RK4
/// step of τ from (t, y) changes sign (g(0) and g(h) of opposite sign).
pub fn locate(p: &P, t: f64, y: &Y, h: f64, bore: bool, phase: Phase, g: impl Fn(f64, &Y) -> f64) -> f64 {
    let g0 = g(t, y);
    let (mut lo, mut hi) = (0.0, h);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        let ym = rk4(p, t, y, mid, bore, phase);
        if (g(t + mid, &ym) > 0.0) == (g0 > 0.0) && g(t + mid, &ym) != 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

pub fn solve(p: &P, t_end: f64) -> Ref {
    let mut p = p.clone();
    let p = &mut p;
    let mut r = Ref::default();
    let mut y: Y = [p.gamma0, p.gamma_dot0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    if p.charge.is_some() {
        let (t_ign, z) = preliminary(p);
        r.t_ignition = t_ign;
        y[Z] = z[0];
        y[Z + 1] = z[1];
    }
    let mut phase = match p.recoil {
        Recoil::Locked => Phase::Home,
        _ if p.force(0.0, &y, true) > p.threshold(0.0) => Phase::Recoil,
        _ => Phase::Waiting,
    };
    r.gamma_max = (y[GAMMA], 0.0);
    r.gamma_min = (y[GAMMA], 0.0);
    // From rest γ moves first the way γ̈(0+) points.
    let mut last_sign =
        if p.gamma_dot0 != 0.0 { p.gamma_dot0.signum() } else { rhs(p, 0.0, &y, true, phase)[1].signum() };
    let mut t = 0.0;
    // With a charge the bore's end is the exit event; its steps are 0.2 µs
    // until then. The pressure's maximum: the vertex of the parabola
    // through the three largest consecutive samples.
    // (A maximum at a kink, where dp/dt jumps from + to −, is the sample.)
    let mut pressures: Vec<(f64, f64)> = Vec::new();
    let mut kink_times: Vec<f64> = Vec::new();
    for bore in [true, false] {
        let (t1, n) = match (bore, &p.charge) {
            (true, None) => (p.tg, 45_000usize),
            (true, Some(_)) => (1.0, 5_000_000),
            (false, _) => (t_end, ((t_end - p.tg) / 1e-6).round() as usize),
        };
        let h = (t1 - t) / n as f64;
        let t_start = t;
        let mut i = 0;
        while i < n {
            let t_next = if i + 1 == n { t1 } else { t_start + (i + 1) as f64 * h };
            let step = t_next - t;
            let y1 = rk4(p, t, &y, step, bore, phase);
            // The earliest event in the step, if any, ends it.
            let (e0, e1) = (events(p, t, &y, bore, phase), events(p, t_next, &y1, bore, phase));
            let mut tau = step;
            let mut which = None;
            for k in 0..6 {
                // The recoil's events in their direction (V and X falling to
                // 0, F rising past the threshold); the flanks either way,
                // from strictly one side to strictly the other (a step that
                // starts on a flank does not end on it again).
                let crosses = match (k, phase) {
                    (0, Phase::Waiting) => e0[k] <= 0.0 && e1[k] > 0.0,
                    (0, _) | (3.., _) => e0[k] > 0.0 && e1[k] <= 0.0,
                    _ => (e0[k] > 0.0 && e1[k] < 0.0) || (e0[k] < 0.0 && e1[k] > 0.0),
                };
                if crosses {
                    let tk = locate(p, t, &y, step, bore, phase, |tt, yy| events(p, tt, yy, bore, phase)[k]);
                    if tk < tau || which.is_none() {
                        tau = tau.min(tk);
                        which = Some(k);
                    }
                }
            }
            let t_new = t + tau;
            let mut y_new = if which.is_some() { rk4(p, t, &y, tau, bore, phase) } else { y1 };
            // Extrema: γ̇ changing sign in [t, t_new].
            if y_new[GAMMA_DOT] != 0.0 && y_new[GAMMA_DOT].signum() != last_sign {
                let s0 = last_sign;
                let root =
                    locate(p, t, &y, tau, bore, phase, |_, yy| if yy[GAMMA_DOT] == 0.0 { -s0 } else { yy[GAMMA_DOT] });
                let ye = rk4(p, t, &y, root, bore, phase);
                let te = t + root;
                let g = ye[GAMMA];
                if r.first.is_none() {
                    r.first = Some((te, g));
                }
                if s0 > 0.0 {
                    r.maxima.push(te);
                }
                r.extrema.push((te, g, s0 > 0.0));
                if g > r.gamma_max.0 {
                    r.gamma_max = (g, te);
                }
                if g < r.gamma_min.0 {
                    r.gamma_min = (g, te);
                }
            }
            if y_new[GAMMA_DOT] != 0.0 {
                last_sign = y_new[GAMMA_DOT].signum();
            }
            match which {
                Some(0) => match phase {
                    Phase::Waiting => phase = Phase::Recoil,
                    Phase::Recoil => {
                        y_new[VX] = 0.0;
                        r.recoil_stop.get_or_insert((t_new, y_new[X]));
                        // The recoil force must be able to bring it back.
                        let a = rhs(p, t_new, &y_new, bore, Phase::Counter)[VX];
                        assert!(a < 0.0, "held away from battery: outside the reference");
                        phase = Phase::Counter;
                    }
                    Phase::Counter => {
                        y_new[X] = 0.0;
                        y_new[VX] = 0.0;
                        phase = Phase::Home;
                    }
                    Phase::Home => unreachable!(),
                },
                // A gear flank: the step ends on it, γ onto the boundary.
                Some(1) => y_new[GAMMA] = p.up - p.gamma_s(),
                Some(2) => y_new[GAMMA] = -p.down - p.gamma_s(),
                Some(k @ (3 | 4)) => {
                    next_stage(p, k - 3, &mut y_new);
                    kink_times.push(t_new);
                }
                _ => {}
            }
            t = t_new;
            y = y_new;
            if p.charge.is_some() && bore {
                pressures.push((t, p.gas_pressure(&y)));
            }
            if which == Some(5) {
                break;
            }
            if which.is_none() || t == t_next {
                i += 1;
            }
        }
        if bore {
            r.gamma_exit = y[GAMMA];
            r.gamma_dot_exit = y[GAMMA_DOT];
            r.muzzle_velocity = y[V];
            r.jump = y[GAMMA] + y[GAMMA_DOT] * (p.xp0 + y[2]) / y[V];
            if let Some(c) = p.charge.clone() {
                // The exit ends the bore; the after-effect starts from the
                // bore force there, b from β when given.
                p.tg = t;
                r.t_exit = t;
                let pe = p.gas_pressure(&y);
                r.p_exit = pe;
                r.psi_exit = c.psi_share(&p.stages, &y[Z..]);
                p.f_exit = (p.m + p.omega / 2.0) * p.a * pe / (c.phi * p.m);
                if let Some(beta) = c.beta {
                    p.b = (beta - 0.5) * p.omega * y[V] / p.f_exit;
                }
                let k = (0..pressures.len()).max_by(|&a, &b| pressures[a].1.total_cmp(&pressures[b].1)).unwrap();
                r.p_max = if k == 0 || k + 1 == pressures.len() || kink_times.contains(&pressures[k].0) {
                    (pressures[k].1, pressures[k].0)
                } else {
                    let ((t0, p0), (t1, p1), (t2, p2)) = (pressures[k - 1], pressures[k], pressures[k + 1]);
                    // The parabola through the three samples.
                    let d01 = (p1 - p0) / (t1 - t0);
                    let d12 = (p2 - p1) / (t2 - t1);
                    let a2 = (d12 - d01) / (t2 - t0);
                    let tv = 0.5 * (t0 + t1) - d01 / (2.0 * a2);
                    (p1 + d01 * (tv - t1) + a2 * (tv - t0) * (tv - t1), tv)
                };
            }
        }
        t = if bore { p.tg } else { t1 };
    }
    // The end of the interval is a candidate for the largest and smallest.
    if y[GAMMA] > r.gamma_max.0 {
        r.gamma_max = (y[GAMMA], t_end);
    }
    if y[GAMMA] < r.gamma_min.0 {
        r.gamma_min = (y[GAMMA], t_end);
    }
    r
}

pub fn rel(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / a.abs().max(b.abs())
    }
}

pub fn gun_json(sets: &[(&str, &str)]) -> Value {
    let mut v = spec::paper();
    for (k, val) in sets {
        if *k == "recoil" {
            // A whole recoil law, as a gun file gives it.
            v["recoil"] = serde_json::from_str(val).unwrap();
            continue;
        }
        spec::set_field(&mut v, k, spec::parse_value(k, val).unwrap()).unwrap();
    }
    v
}

/// A measured-looking F_R(t), nodes on the reference's step grid.
pub const TABLE: &str = r#"{"model": "table", "t": [0, 0.005, 0.009, 0.05, 0.1, 0.2, 0.3],
    "F_R": [60000, 80000, 90000, 70000, 50000, 40000, 40000]}"#;
