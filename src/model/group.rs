//! The model of a *group*: cases whose projectile and recoil motion (s, v,
//! X, V, and so every phase event) is the same, differing only in what the
//! rotation equation alone uses (k, damping, e, d, J_k0, ρ, ΔM, x_R0, x_p0,
//! γ0, γ̇0, `bore_moment`, `projectile_inertia`).
//!
//! The group state is [`Lanes`] with the shared components `[s, v, X, V]`
//! and per case `[γ, γ̇]`. Per right-hand-side call the kinematics (bore
//! force, recoil force, their derivatives) are computed once; per case only
//! J, J̇, Mo and γ̈, with the same operations in the same order as the
//! single-case [`Model::rhs`], so a group of one gives the single-case
//! numbers bit for bit.
//!
//! Like the rest of the model this knows nothing of the integrator beyond the
//! state layout it is handed.

use super::{Bore, Model, Phase, State, S, V, V_P, X};
use crate::gun::{Gun, Recoil};
use crate::integrator::{Lanes, System};

/// Shared components of a group state.
pub const SHARED: usize = 4;
pub const G_S: usize = 0;
pub const G_VP: usize = 1;
pub const G_X: usize = 2;
pub const G_V: usize = 3;
/// Where the shared components sit in the single-case state.
pub const SHARED_IN_STATE: [usize; SHARED] = [S, V_P, X, V];
/// Per-case components of a group state.
pub const WIDTH: usize = 2;
pub const L_GAMMA: usize = 0;
pub const L_GAMMA_DOT: usize = 1;

/// The identity of a case's projectile and recoil motion: the bits of every
/// gun field s, v, X, V or a recoil-phase event depends on (m, M, ω, A, the
/// pressure polynomial, t_g, b, φ, g and the recoil law with its
/// parameters). Cases with equal keys can share one kinematics solve.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct KinematicKey(Vec<u64>);

/// −0 and +0 are the same value.
fn bits(x: f64) -> u64 {
    if x == 0.0 {
        0
    } else {
        x.to_bits()
    }
}

pub fn kinematic_key(g: &Gun) -> KinematicKey {
    let mut k = vec![bits(g.m), bits(g.M), bits(g.omega), bits(g.A), bits(g.t_g), bits(g.b), bits(g.phi), bits(g.g)];
    k.extend(g.pressure.iter().map(|&a| bits(a)));
    match &g.recoil {
        Recoil::Hydraulic { F_f0, k_f, F_T, K_b, K_cb } => {
            k.push(0);
            k.extend([*F_f0, *k_f, *F_T, *K_b, *K_cb].map(bits));
        }
        Recoil::Locked => k.push(1),
        Recoil::Table { t, F_R } => {
            k.push(2);
            k.push(t.len() as u64);
            k.extend(t.iter().chain(F_R).map(|&x| bits(x)));
        }
    }
    KinematicKey(k)
}

/// Per-case constants of the rotation equation, as arrays over the lanes.
#[derive(Debug, Clone, Default)]
struct LaneConsts {
    k: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
    d_plus_e: Vec<f64>,
    kappa_in: Vec<f64>,
    kappa_out: Vec<f64>,
    j_k0: Vec<f64>,
    x_r0: Vec<f64>,
    x_r0_sq: Vec<f64>,
    x_p0: Vec<f64>,
    x_p0_sq: Vec<f64>,
    /// σ·m and σ·2·m of J and J̇.
    sigma_m: Vec<f64>,
    sigma_2m: Vec<f64>,
    j_out_term: Vec<f64>,
    delta_m: Vec<f64>,
    m_over_rho: Vec<f64>,
}

/// A group of cases with one kinematics: the lead case's model (which owns
/// the kinematics, phases and events) and every case's own constants.
#[derive(Debug, Clone)]
pub struct Group {
    /// The first case's model: its kinematics are every case's.
    pub lead: Model,
    models: Vec<Model>,
    lanes: LaneConsts,
    /// −2M, as in J̇ of the single-case model.
    minus_2m: f64,
}

impl Group {
    /// The group of `guns`, which must share one [`kinematic_key`].
    pub fn new(guns: &[&Gun]) -> Group {
        assert!(!guns.is_empty(), "a group has at least one case");
        let key = kinematic_key(guns[0]);
        let models: Vec<Model> = guns
            .iter()
            .map(|g| {
                debug_assert!(kinematic_key(g) == key, "a group's cases share their kinematics");
                Model::new(g)
            })
            .collect();
        let mut l = LaneConsts::default();
        for m in &models {
            let g = &m.gun;
            l.k.push(g.k);
            l.c.push(m.c);
            l.d.push(g.d);
            l.d_plus_e.push(m.d_plus_e);
            l.kappa_in.push(m.kappa_in);
            l.kappa_out.push(m.kappa_out);
            l.j_k0.push(g.J_k0);
            l.x_r0.push(g.x_R0);
            l.x_r0_sq.push(g.x_R0 * g.x_R0);
            l.x_p0.push(g.x_p0);
            l.x_p0_sq.push(g.x_p0 * g.x_p0);
            l.sigma_m.push(m.sigma * g.m);
            l.sigma_2m.push(m.sigma * 2.0 * g.m);
            l.j_out_term.push(m.j_out_term);
            l.delta_m.push(g.delta_M);
            l.m_over_rho.push(m.m_over_rho);
        }
        let lead = models[0].clone();
        let minus_2m = -2.0 * lead.gun.M;
        Group { lead, models, lanes: l, minus_2m }
    }

    pub fn len(&self) -> usize {
        self.models.len()
    }

    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }

    /// Case `l`'s own model.
    pub fn model(&self, l: usize) -> &Model {
        &self.models[l]
    }

    /// An empty group state.
    pub fn zeros(&self) -> Lanes {
        Lanes::zeros(SHARED, WIDTH, self.len())
    }

    pub fn initial_state(&self) -> Lanes {
        let mut y = self.zeros();
        for (l, m) in self.models.iter().enumerate() {
            y.comp_mut(L_GAMMA)[l] = m.gun.gamma0;
            y.comp_mut(L_GAMMA_DOT)[l] = m.gun.gamma_dot0;
        }
        y
    }

    /// The single-case state of lane `l` of a group state.
    pub fn lane_state(&self, y: &Lanes, l: usize) -> State {
        let sh = y.shared();
        State::from([y.comp(L_GAMMA)[l], y.comp(L_GAMMA_DOT)[l], sh[G_S], sh[G_VP], sh[G_X], sh[G_V]])
    }

    /// The shared components as a single-case state (γ, γ̇ zero): what the
    /// lead model's kinematic functions and event functions read.
    pub fn shared_state(sh: &[f64]) -> State {
        State::from([0.0, 0.0, sh[G_S], sh[G_VP], sh[G_X], sh[G_V]])
    }

    /// J(t) of lane `l` at a group state, as [`Model::inertia`] gives it.
    pub fn inertia(&self, bore: Bore, y: &Lanes, l: usize) -> f64 {
        self.models[l].inertia(bore, &self.lane_state(y, l)).0
    }

    /// The smallest J(t) over the lanes and where, to catch J ≤ 0.
    pub fn min_inertia(&self, bore: Bore, y: &Lanes) -> (usize, f64) {
        let mut j = Vec::with_capacity(self.len());
        self.inertias(bore, y, &mut j);
        let mut worst = (0, f64::INFINITY);
        for (l, &x) in j.iter().enumerate() {
            if !(x >= worst.1) {
                worst = (l, x);
            }
        }
        worst
    }

    /// The right-hand side of every lane in `phase`, written into `dy`.
    pub fn rhs(&self, phase: Phase, t: f64, y: &Lanes, dy: &mut Lanes) {
        let m = &self.lead;
        let sh = y.shared();
        let (s, v, x, vr) = (sh[G_S], sh[G_VP], sh[G_X], sh[G_V]);
        let f = m.force(phase.bore, t);
        let m_vdot = m.recoil_force_at(phase, f, t, x, vr);
        // Shared terms of Mo and J̇, in the single-case model's order.
        let minus_m_vdot = -m_vdot;
        let weight_x = m.big_m_g_cos * x;
        let big_m = m.gun.M;
        let minus_2m_v = self.minus_2m;
        let (s_dot, v_dot) = match phase.bore {
            Bore::In => (v, f * m.inv_m_eff),
            Bore::Out => (0.0, 0.0),
        };
        let (dsh, mut dl) = dy.split_mut();
        dsh[G_S] = s_dot;
        dsh[G_VP] = v_dot;
        dsh[G_X] = vr;
        dsh[G_V] = m_vdot * m.inv_big_m;
        let (dgamma, dgamma_dot) = match (dl.next(), dl.next()) {
            (Some(a), Some(b)) => (a, b),
            _ => unreachable!("a group state has {WIDTH} components per case"),
        };
        let gamma = y.comp(L_GAMMA);
        let gamma_dot = y.comp(L_GAMMA_DOT);
        dgamma.copy_from_slice(gamma_dot);
        let shared = Shared { f, minus_m_vdot, weight_x, big_m, minus_2m_v, s, v, x, vr, m_g_cos: m.m_g_cos };
        match phase.bore {
            Bore::In => gamma_ddot_in(&self.lanes, &shared, gamma, gamma_dot, dgamma_dot),
            Bore::Out => gamma_ddot_out(&self.lanes, &shared, gamma, gamma_dot, dgamma_dot),
        }
    }

    /// J(t) of every lane, as [`Model::inertia`] gives it, into `out`.
    pub fn inertias(&self, bore: Bore, y: &Lanes, out: &mut Vec<f64>) {
        let sh = y.shared();
        let (s, x) = (sh[G_S], sh[G_X]);
        let c = &self.lanes;
        let big_m = self.lead.gun.M;
        let n = self.len();
        out.clear();
        out.resize(n, 0.0);
        let (jk0, xr0, xr0sq) = (&c.j_k0[..n], &c.x_r0[..n], &c.x_r0_sq[..n]);
        match bore {
            Bore::In => {
                let (xp0, xp0sq, sm) = (&c.x_p0[..n], &c.x_p0_sq[..n], &c.sigma_m[..n]);
                for i in 0..n {
                    let arm = xr0[i] - x;
                    let dj_r = big_m * (arm * arm - xr0sq[i]);
                    let xp = xp0[i] + s;
                    out[i] = jk0[i] + dj_r + sm[i] * (xp * xp - xp0sq[i]);
                }
            }
            Bore::Out => {
                let jout = &c.j_out_term[..n];
                for i in 0..n {
                    let arm = xr0[i] - x;
                    let dj_r = big_m * (arm * arm - xr0sq[i]);
                    out[i] = jk0[i] + dj_r - jout[i];
                }
            }
        }
    }

    /// The group's right-hand side in `phase`, for the stepper.
    pub fn system(&self, phase: Phase) -> GroupSystem<'_> {
        GroupSystem { group: self, phase }
    }
}

/// [`Group::rhs`] in one phase.
pub struct GroupSystem<'a> {
    group: &'a Group,
    phase: Phase,
}

impl System<Lanes> for GroupSystem<'_> {
    #[inline]
    fn rhs(&mut self, t: f64, y: &Lanes, dy: &mut Lanes) {
        self.group.rhs(self.phase, t, y, dy);
    }
}

/// The shared quantities of one right-hand-side call.
struct Shared {
    f: f64,
    minus_m_vdot: f64,
    weight_x: f64,
    big_m: f64,
    minus_2m_v: f64,
    s: f64,
    v: f64,
    x: f64,
    vr: f64,
    m_g_cos: f64,
}

/// γ̈ of every lane while the projectile is in the bore: the single-case
/// [`Model::rhs`] term by term, over arrays (vectorised; compiled for AVX-512
/// and AVX2 besides the baseline, all giving the same bits).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn gamma_ddot_in(c: &LaneConsts, sh: &Shared, gamma: &[f64], gamma_dot: &[f64], out: &mut [f64]) {
    let n = out.len();
    let (k, cc, d, de, kap) = (&c.k[..n], &c.c[..n], &c.d[..n], &c.d_plus_e[..n], &c.kappa_in[..n]);
    let (jk0, xr0, xr0sq, xp0, xp0sq) = (&c.j_k0[..n], &c.x_r0[..n], &c.x_r0_sq[..n], &c.x_p0[..n], &c.x_p0_sq[..n]);
    let (sm, s2m, dm, mor) = (&c.sigma_m[..n], &c.sigma_2m[..n], &c.delta_m[..n], &c.m_over_rho[..n]);
    let (gamma, gamma_dot) = (&gamma[..n], &gamma_dot[..n]);
    let Shared { f, minus_m_vdot, weight_x, big_m, minus_2m_v, s, v, x, vr, m_g_cos } = *sh;
    for i in 0..n {
        let common = minus_m_vdot * d[i] + dm[i] + weight_x;
        let xp = xp0[i] + s;
        let mo = common + kap[i] * f * de[i] + mor[i] * v * v * xp - m_g_cos * xp;
        let arm = xr0[i] - x;
        let dj_r = big_m * (arm * arm - xr0sq[i]);
        let jdot_r = minus_2m_v * arm * vr;
        let j = jk0[i] + dj_r + sm[i] * (xp * xp - xp0sq[i]);
        let jdot = jdot_r + s2m[i] * xp * v;
        out[i] = (mo - (jdot + cc[i]) * gamma_dot[i] - k[i] * gamma[i]) / j;
    }
}

/// γ̈ of every lane after projectile exit (see [`gamma_ddot_in`]).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn gamma_ddot_out(c: &LaneConsts, sh: &Shared, gamma: &[f64], gamma_dot: &[f64], out: &mut [f64]) {
    let n = out.len();
    let (k, cc, d, de, kap) = (&c.k[..n], &c.c[..n], &c.d[..n], &c.d_plus_e[..n], &c.kappa_out[..n]);
    let (jk0, xr0, xr0sq, jout, dm) = (&c.j_k0[..n], &c.x_r0[..n], &c.x_r0_sq[..n], &c.j_out_term[..n], &c.delta_m[..n]);
    let (gamma, gamma_dot) = (&gamma[..n], &gamma_dot[..n]);
    let Shared { f, minus_m_vdot, weight_x, big_m, minus_2m_v, x, vr, .. } = *sh;
    for i in 0..n {
        let common = minus_m_vdot * d[i] + dm[i] + weight_x;
        let mo = common + kap[i] * f * de[i];
        let arm = xr0[i] - x;
        let dj_r = big_m * (arm * arm - xr0sq[i]);
        let jdot = minus_2m_v * arm * vr;
        let j = jk0[i] + dj_r - jout[i];
        out[i] = (mo - (jdot + cc[i]) * gamma_dot[i] - k[i] * gamma[i]) / j;
    }
}
