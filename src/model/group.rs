//! The model of a *group*: cases whose projectile and recoil motion (s, v,
//! X, V, and so every phase event) is the same, differing only in what the
//! rotation equation alone uses (k, damping, e, d, J_k0, ρ, ΔM, x_R0, x_p0,
//! γ0, γ̇0, `bore_moment`, `projectile_inertia`).
//!
//! The group state is [`Lanes`] with the shared components `[s, v, X, V]`
//! and per case `[γ, γ̇]`. Per right-hand-side call the kinematics (bore
//! force, recoil force, their derivatives) are computed once; per case only
//! J, J̇, Mo and γ̈, with the single-case [`Model::rhs`]'s terms in its
//! order. The kernel is bound by throughput where the single case is bound
//! by latency, so it fuses its per-case multiply-adds and takes 1/J by a
//! seeded reciprocal ([`recip`](crate::integrator::recip)), not a division:
//! a group of one takes the single case's steps and agrees with its numbers
//! to rounding (1e-14 to 1e-13 relative, a test), not to the bit.
//!
//! Like the rest of the model this knows nothing of the integrator beyond the
//! state layout it is handed.

use super::{Bore, Model, Phase, Rotation, State, S, V, V_P, X};
use crate::gun::{Gun, Pressure, Recoil};
use crate::integrator::recip::{fast_ok, recip, recip_fast};
use crate::integrator::{LaneSystem, Lanes, LineVec, System};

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
pub enum KinematicKey {
    /// Hydraulic or locked recoil: every bit in place (no allocation, as
    /// the key is taken once per case).
    Fixed([u64; 20]),
    /// A tabulated F_R or a measured pressure: the tables' values too.
    Table(Vec<u64>),
}

/// −0 and +0 are the same value.
fn bits(x: f64) -> u64 {
    if x == 0.0 {
        0
    } else {
        x.to_bits()
    }
}

/// The gun fields outside the recoil law that s, v, X, V or an event
/// depends on (the pressure polynomial aside): the one list both
/// [`kinematic_key`] and [`same_kinematics`] read.
fn kinematic_fields(g: &Gun) -> [f64; 8] {
    [g.m, g.M, g.omega, g.A, g.t_g, g.b, g.phi, g.g]
}

/// The parameters of a hydraulic recoil law, in the key's order.
fn hydraulic(r: &Recoil) -> Option<[f64; 5]> {
    match r {
        Recoil::Hydraulic { F_f0, k_f, F_T, K_b, K_cb } => Some([*F_f0, *k_f, *F_T, *K_b, *K_cb]),
        _ => None,
    }
}

pub fn kinematic_key(g: &Gun) -> KinematicKey {
    let mut k = [0u64; 20];
    let coefficients = match &g.pressure {
        Pressure::Polynomial(a) => a,
        Pressure::Table { .. } | Pressure::Charge(_) => return table_key(g),
    };
    for (slot, x) in k.iter_mut().zip(kinematic_fields(g).iter().chain(coefficients)) {
        *slot = bits(*x);
    }
    match &g.recoil {
        Recoil::Hydraulic { .. } => {
            k[14] = 1;
            for (slot, x) in k[15..].iter_mut().zip(hydraulic(&g.recoil).into_iter().flatten()) {
                *slot = bits(x);
            }
            KinematicKey::Fixed(k)
        }
        Recoil::Locked => {
            k[14] = 2;
            KinematicKey::Fixed(k)
        }
        Recoil::Table { t, F_R } => {
            let mut v = k[..14].to_vec();
            v.push(t.len() as u64);
            v.extend(t.iter().chain(F_R).map(|&x| bits(x)));
            KinematicKey::Table(v)
        }
    }
}

/// The key of a gun with a measured pressure: every value in order, each
/// table with its length and a tag for its kind, after a first word no
/// other key starts with (the bits of a NaN, which no valid gun has).
fn table_key(g: &Gun) -> KinematicKey {
    let mut v: Vec<u64> = vec![u64::MAX];
    v.extend(kinematic_fields(g).iter().map(|&x| bits(x)));
    match &g.pressure {
        Pressure::Table { t, p } => {
            v.push(3);
            v.push(t.len() as u64);
            v.extend(t.iter().chain(p).map(|&x| bits(x)));
        }
        Pressure::Charge(c) => {
            // The charge's inputs determine its trajectory.
            v.push(5);
            let k = c.charge.key();
            v.push(k.len() as u64);
            v.extend(k);
        }
        Pressure::Polynomial(_) => {}
    }
    match &g.recoil {
        Recoil::Hydraulic { .. } => {
            v.push(1);
            v.extend(hydraulic(&g.recoil).into_iter().flatten().map(bits));
        }
        Recoil::Locked => v.push(2),
        Recoil::Table { t, F_R } => {
            v.push(4);
            v.push(t.len() as u64);
            v.extend(t.iter().chain(F_R).map(|&x| bits(x)));
        }
    }
    KinematicKey::Table(v)
}

/// Where a case goes when the cases of one kinematics are cut into groups:
/// cases that sort close together respond alike, so a group of them needs
/// fewer shared steps (a step is as short as its most demanding case needs)
/// and has its extrema, and so its dense output and root finding, in the
/// same steps. In order of weight: the undamped natural frequency at rest
/// (which sets when the extrema come), the direction of the case's moment
/// coefficients (d, d + e) in Mo = … − M·V̇·d + κ·F·(d + e) (the shape of the
/// forcing: its mix of recoil and bore-force terms), the damping ratio ζ0,
/// and the coefficients' size (their weight against the moment's terms that
/// do not scale with d and e).
///
/// Measured on 8192-case chunks, one thread (BENCHMARKS.md): 10-16 % less
/// solver time than cutting groups in case order.
pub fn lane_order(g: &Gun) -> [f64; 4] {
    let (d, d_plus_e) = (g.d, g.d + g.e);
    [g.f_n0(), d_plus_e.atan2(d), g.zeta0(), d.hypot(d_plus_e)]
}

/// Whether `a` and `b` have the same [`kinematic_key`], field by field and
/// without building either key (−0 and +0 equal, as in the key; a valid
/// gun has no NaN).
pub fn same_kinematics(a: &Gun, b: &Gun) -> bool {
    kinematic_fields(a) == kinematic_fields(b)
        && a.pressure == b.pressure
        && match (&a.recoil, &b.recoil) {
            (Recoil::Hydraulic { .. }, Recoil::Hydraulic { .. }) => hydraulic(&a.recoil) == hydraulic(&b.recoil),
            (Recoil::Locked, Recoil::Locked) => true,
            (Recoil::Table { t, F_R }, Recoil::Table { t: t2, F_R: f2 }) => t == t2 && F_R == f2,
            _ => false,
        }
}

/// Per-case constants of the rotation equation that a typical study gives
/// every case a value of its own: arrays over the lanes (owned, each
/// starting on a cache line as the state's rows do, or sliced to the
/// group's length so loops over them vectorise).
#[derive(Debug, Clone, Default)]
struct Own<T = LineVec> {
    k: T,
    c: T,
    d: T,
    d_plus_e: T,
    j_out_term: T,
}

/// The other per-case constants: the same in every case of a group unless
/// its study sweeps one of them, so a group holds them as one value each
/// when it can (`Rare<f64>`) and as arrays otherwise.
#[derive(Debug, Clone, Copy, Default)]
struct Rare<T> {
    kappa_in: T,
    kappa_out: T,
    j_k0: T,
    x_r0: T,
    x_r0_sq: T,
    x_p0: T,
    x_p0_sq: T,
    /// σ·m and σ·2·m of J and J̇.
    sigma_m: T,
    sigma_2m: T,
    delta_m: T,
    m_over_rho: T,
}

/// Applies `$m!(fields)` to the fields of [`Own`] and of [`Rare`].
macro_rules! own_fields {
    ($m:ident) => {
        $m!(k, c, d, d_plus_e, j_out_term)
    };
}
macro_rules! rare_fields {
    ($m:ident) => {
        $m!(kappa_in, kappa_out, j_k0, x_r0, x_r0_sq, x_p0, x_p0_sq, sigma_m, sigma_2m, delta_m, m_over_rho)
    };
}

impl<T: AsRef<[f64]>> Own<T> {
    fn sliced(&self, n: usize) -> Own<&[f64]> {
        macro_rules! slice {
            ($($f:ident),*) => { Own { $($f: &self.$f.as_ref()[..n]),* } };
        }
        own_fields!(slice)
    }
}

impl Own {
    /// Empty arrays with room for `n` lanes each (pushing into empty ones
    /// reallocated and copied each several times a group).
    fn with_capacity(n: usize) -> Own {
        macro_rules! room {
            ($($f:ident),*) => { Own { $($f: LineVec::with_capacity(n)),* } };
        }
        own_fields!(room)
    }

    /// `self` = the constants of lanes `lanes` of `all`, gathered.
    fn gather_from(&mut self, all: &Own, lanes: &[usize]) {
        macro_rules! gather {
            ($($f:ident),*) => {{ $( gather_into(&mut self.$f, &all.$f, lanes); )* }};
        }
        own_fields!(gather)
    }
}

impl Rare<LineVec> {
    /// Empty arrays with room for `n` lanes each (see [`Own::with_capacity`]).
    fn with_capacity(n: usize) -> Rare<LineVec> {
        macro_rules! room {
            ($($f:ident),*) => { Rare { $($f: LineVec::with_capacity(n)),* } };
        }
        rare_fields!(room)
    }

    fn sliced(&self, n: usize) -> Rare<&[f64]> {
        macro_rules! slice {
            ($($f:ident),*) => { Rare { $($f: &self.$f[..n]),* } };
        }
        rare_fields!(slice)
    }

    fn gather_from(&mut self, all: &Rare<LineVec>, lanes: &[usize]) {
        macro_rules! gather {
            ($($f:ident),*) => {{ $( gather_into(&mut self.$f, &all.$f, lanes); )* }};
        }
        rare_fields!(gather)
    }

    /// The one value of every field, if all lanes share it.
    fn uniform(&self) -> Option<Rare<f64>> {
        let same = |v: &[f64]| v.iter().all(|x| x.to_bits() == v[0].to_bits());
        macro_rules! all_same {
            ($($f:ident),*) => { $( same(&self.$f) )&&* };
        }
        macro_rules! first {
            ($($f:ident),*) => { Rare { $($f: self.$f[0]),* } };
        }
        (!self.j_k0.is_empty() && rare_fields!(all_same)).then(|| rare_fields!(first))
    }
}

/// The rare constants of lane `i`, from arrays or the one value of all.
trait RareAt: Copy {
    /// Sliced to `n` lanes, so a loop over them needs no bounds tests.
    fn sliced(self, n: usize) -> Self;
    fn at(&self, i: usize) -> Rare<f64>;
    /// The one value of every lane, when the constants are held so.
    fn uniform(&self) -> Option<Rare<f64>>;
}

impl RareAt for Rare<&[f64]> {
    #[inline(always)]
    fn sliced(self, n: usize) -> Self {
        macro_rules! slice {
            ($($f:ident),*) => { Rare { $($f: &self.$f[..n]),* } };
        }
        rare_fields!(slice)
    }

    #[inline(always)]
    fn at(&self, i: usize) -> Rare<f64> {
        macro_rules! at {
            ($($f:ident),*) => { Rare { $($f: self.$f[i]),* } };
        }
        rare_fields!(at)
    }

    #[inline(always)]
    fn uniform(&self) -> Option<Rare<f64>> {
        None
    }
}

impl RareAt for Rare<f64> {
    #[inline(always)]
    fn sliced(self, _: usize) -> Self {
        self
    }

    #[inline(always)]
    fn at(&self, _: usize) -> Rare<f64> {
        *self
    }

    #[inline(always)]
    fn uniform(&self) -> Option<Rare<f64>> {
        Some(*self)
    }
}

/// The rare constants a right-hand side is evaluated with.
#[derive(Clone, Copy)]
enum RareOf<'a> {
    Uniform(Rare<f64>),
    Lanes(Rare<&'a [f64]>),
}

/// `dst` = `src[l]` for every `l` of `lanes` (in place, the allocation
/// kept: this runs at every step some lanes need dense output).
fn gather_into(dst: &mut LineVec, src: &[f64], lanes: &[usize]) {
    dst.resize(lanes.len(), 0.0);
    for (d, &l) in dst.iter_mut().zip(lanes) {
        *d = src[l];
    }
}

/// A group of cases with one kinematics: the lead case's model (which owns
/// the kinematics, phases and events) and every case's own constants.
/// What the reductions need of each case besides its solution.
#[derive(Debug, Clone, Copy)]
pub struct LaneInfo {
    pub gamma0: f64,
    pub gamma_dot0: f64,
    pub f_n0: f64,
    pub f_d0: f64,
    pub zeta0: f64,
    pub c: f64,
    pub j_k0: f64,
    pub x_p0: f64,
}

#[derive(Debug, Clone)]
pub struct Group {
    /// The first case's model: its kinematics are every case's.
    pub lead: Model,
    info: Vec<LaneInfo>,
    own: Own,
    rare: Rare<LineVec>,
    /// The rare constants as one value each, when every lane has the same.
    uniform: Option<Rare<f64>>,
    /// −2M, as in J̇ of the single-case model.
    minus_2m: f64,
    /// The smallest and largest per-case term of J after exit (a subset's
    /// lie within), to test every lane's J for the fast reciprocal at once.
    j_out_range: (f64, f64),
}

impl Group {
    /// The group of `guns`, which must share one [`kinematic_key`].
    pub fn new(guns: &[&Gun]) -> Group {
        assert!(!guns.is_empty(), "a group has at least one case");
        let lead = Model::new(guns[0]);
        let key = kinematic_key(guns[0]);
        let mut l = Own::with_capacity(guns.len());
        let mut q = Rare::with_capacity(guns.len());
        let mut info = Vec::with_capacity(guns.len());
        for g in guns {
            debug_assert!(kinematic_key(g) == key, "a group's cases share their kinematics");
            let r = Rotation::of(g);
            l.k.push(g.k);
            l.c.push(r.c);
            l.d.push(g.d);
            l.d_plus_e.push(r.d_plus_e);
            l.j_out_term.push(r.j_out_term);
            q.kappa_in.push(r.kappa_in);
            q.kappa_out.push(r.kappa_out);
            q.j_k0.push(g.J_k0);
            q.x_r0.push(g.x_R0);
            q.x_r0_sq.push(g.x_R0 * g.x_R0);
            q.x_p0.push(g.x_p0);
            q.x_p0_sq.push(g.x_p0 * g.x_p0);
            q.sigma_m.push(r.sigma * g.m);
            q.sigma_2m.push(r.sigma * 2.0 * g.m);
            // A group's gear is linear (clearance is solved alone): the ΔM
            // it holds at rest cancels Mo's exactly (`docs/model.md`,
            // section 12), as in the single-case right-hand side.
            q.delta_m.push(0.0);
            q.m_over_rho.push(r.m_over_rho);
            info.push(LaneInfo {
                gamma0: g.gamma0,
                gamma_dot0: g.gamma_dot0,
                f_n0: g.f_n0(),
                f_d0: g.f_d0(),
                zeta0: g.zeta0(),
                c: r.c,
                j_k0: g.J_k0,
                x_p0: g.x_p0,
            });
        }
        let minus_2m = -2.0 * lead.gun.M;
        let uniform = q.uniform();
        let j_out_range =
            l.j_out_term.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        Group { lead, info, own: l, rare: q, uniform, minus_2m, j_out_range }
    }

    pub fn len(&self) -> usize {
        self.info.len()
    }

    pub fn is_empty(&self) -> bool {
        self.info.is_empty()
    }

    /// Case `l`'s own constants.
    pub fn info(&self, l: usize) -> &LaneInfo {
        &self.info[l]
    }

    /// An empty group state.
    pub fn zeros(&self) -> Lanes {
        Lanes::zeros(SHARED, WIDTH, self.len())
    }

    pub fn initial_state(&self) -> Lanes {
        let mut y = self.zeros();
        for (l, i) in self.info.iter().enumerate() {
            y.comp_mut(L_GAMMA)[l] = i.gamma0;
            y.comp_mut(L_GAMMA_DOT)[l] = i.gamma_dot0;
        }
        y
    }

    /// The shared components as a single-case state (γ, γ̇ zero): what the
    /// lead model's kinematic functions and event functions read.
    pub fn shared_state(sh: &[f64]) -> State {
        State::from([0.0, 0.0, sh[G_S], sh[G_VP], sh[G_X], sh[G_V]])
    }

    /// J(t) of lane `l` at a group state, as [`Model::inertia`] gives it.
    pub fn inertia(&self, bore: Bore, y: &Lanes, l: usize) -> f64 {
        let mut j = Vec::with_capacity(self.len());
        self.inertias(bore, y, &mut j);
        j[l]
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

    /// Whether J(t) > 0 in every lane (the check after every step; without
    /// allocating, unlike [`Group::min_inertia`]).
    pub fn inertia_positive(&self, bore: Bore, y: &Lanes) -> bool {
        let sh = y.shared();
        let n = self.len();
        let own = self.own.sliced(n);
        match self.uniform {
            Some(u) => inertia_positive_lanes(bore, &own, u, self.lead.gun.M, sh[G_S], sh[G_X]),
            None => inertia_positive_lanes(bore, &own, self.rare.sliced(n), self.lead.gun.M, sh[G_S], sh[G_X]),
        }
    }

    /// The right-hand side of every lane in `phase`, written into `dy`.
    pub fn rhs(&self, phase: Phase, t: f64, y: &Lanes, dy: &mut Lanes) {
        let n = self.len();
        self.rhs_with(phase, t, y, &self.own.sliced(n), self.rare_of(n), dy)
    }

    /// The rare constants of the whole group.
    fn rare_of(&self, n: usize) -> RareOf<'_> {
        match self.uniform {
            Some(u) => RareOf::Uniform(u),
            None => RareOf::Lanes(self.rare.sliced(n)),
        }
    }

    /// The right-hand side in `phase` of the lanes whose constants `c` are
    /// (lane `i` of `y` and `dy` having constants `c[i]`).
    fn rhs_with(&self, phase: Phase, t: f64, y: &Lanes, c: &Own<&[f64]>, r: RareOf, dy: &mut Lanes) {
        let m = &self.lead;
        let sh = y.shared();
        let (s, v, x, vr) = (sh[G_S], sh[G_VP], sh[G_X], sh[G_V]);
        let f = m.force(phase.bore, t);
        let m_vdot = m.recoil_force_at(phase, f, t, x, vr);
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
        // Shared terms of Mo and J̇, in the single-case model's order.
        let shared = Shared {
            f,
            minus_m_vdot: -m_vdot,
            weight_x: m.big_m_g_cos * x,
            big_m: m.gun.M,
            minus_2m_v: self.minus_2m,
            s,
            v,
            x,
            vr,
            m_g_cos: m.m_g_cos,
            j_out_range: self.j_out_range,
        };
        let bore = phase.bore;
        match r {
            RareOf::Uniform(u) => gamma_ddot_lanes(bore, c, u, &shared, gamma, gamma_dot, dgamma, dgamma_dot),
            RareOf::Lanes(q) => gamma_ddot_lanes(bore, c, q, &shared, gamma, gamma_dot, dgamma, dgamma_dot),
        }
    }

    /// J(t) of every lane, as [`Model::inertia`] gives it, into `out`.
    pub fn inertias(&self, bore: Bore, y: &Lanes, out: &mut Vec<f64>) {
        let sh = y.shared();
        let (s, x) = (sh[G_S], sh[G_X]);
        let big_m = self.lead.gun.M;
        let n = self.len();
        let (q, jout) = (self.rare.sliced(n), &self.own.j_out_term[..n]);
        out.clear();
        out.extend((0..n).map(|i| inertia(bore, q.at(i), jout[i], big_m, s, x)));
    }

    /// The group's right-hand side in `phase`, for the stepper.
    pub fn system(&self, phase: Phase) -> GroupSystem<'_> {
        GroupSystem {
            group: self,
            phase,
            all: self.own.sliced(self.len()),
            all_rare: self.rare_of(self.len()),
            subset: Own::default(),
            subset_rare: Rare::default(),
            subset_ids: Vec::new(),
        }
    }
}

/// [`Group::rhs`] in one phase, also for subsets of the lanes.
pub struct GroupSystem<'a> {
    group: &'a Group,
    phase: Phase,
    /// Every lane's constants, sliced once (not at every call).
    all: Own<&'a [f64]>,
    all_rare: RareOf<'a>,
    /// Scratch: the constants of the last subset of lanes asked for (the
    /// rare ones only when they are not uniform).
    subset: Own,
    subset_rare: Rare<LineVec>,
    subset_ids: Vec<usize>,
}

impl GroupSystem<'_> {
    fn subset_lanes_differ(&self, lanes: &[usize]) -> bool {
        self.subset_ids != lanes
    }

    /// Switches to another phase (after an event or at exit).
    pub fn set_phase(&mut self, phase: Phase) {
        self.phase = phase;
    }
}

impl System<Lanes> for GroupSystem<'_> {
    #[inline]
    fn rhs(&mut self, t: f64, y: &Lanes, dy: &mut Lanes) {
        self.group.rhs_with(self.phase, t, y, &self.all, self.all_rare, dy);
    }
}

impl LaneSystem for GroupSystem<'_> {
    fn rhs_lanes(&mut self, t: f64, y: &Lanes, lanes: &[usize], dy: &mut Lanes) {
        // The dense output's extra stages ask three times for one subset.
        let g = self.group;
        if self.subset.k.len() != lanes.len() || self.subset_lanes_differ(lanes) {
            self.subset.gather_from(&g.own, lanes);
            if g.uniform.is_none() {
                self.subset_rare.gather_from(&g.rare, lanes);
            }
            self.subset_ids.clear();
            self.subset_ids.extend_from_slice(lanes);
        }
        let n = lanes.len();
        let rare = match g.uniform {
            Some(u) => RareOf::Uniform(u),
            None => RareOf::Lanes(self.subset_rare.sliced(n)),
        };
        g.rhs_with(self.phase, t, y, &self.subset.sliced(n), rare, dy);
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
    j_out_range: (f64, f64),
}

/// J(t) of one lane (the single-case [`Model::inertia`], term by term).
#[inline(always)]
fn inertia(bore: Bore, q: Rare<f64>, j_out_term: f64, big_m: f64, s: f64, x: f64) -> f64 {
    let arm = q.x_r0 - x;
    let dj_r = big_m * (arm * arm - q.x_r0_sq);
    match bore {
        Bore::In => {
            let xp = q.x_p0 + s;
            q.j_k0 + dj_r + q.sigma_m * (xp * xp - q.x_p0_sq)
        }
        Bore::Out => q.j_k0 + dj_r - j_out_term,
    }
}

/// [`Group::inertia_positive`] over the lanes' constants (vectorised).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn inertia_positive_lanes<R: RareAt>(bore: Bore, c: &Own<&[f64]>, r: R, big_m: f64, s: f64, x: f64) -> bool {
    let n = c.k.len();
    let (r, jout) = (r.sliced(n), &c.j_out_term[..n]);
    let mut ok = true;
    for (i, &jout) in jout.iter().enumerate() {
        ok &= inertia(bore, r.at(i), jout, big_m, s, x) > 0.0;
    }
    ok
}

/// dγ/dt = γ̇ into `dgamma` and γ̈ into `out` for every lane in the bore
/// phase `bore`: γ̈ has the single-case [`Model::rhs`]'s terms, over arrays
/// (vectorised; compiled for AVX-512 and AVX2+FMA besides the baseline, all
/// giving the same bits). Throughput, not latency, bounds it, so the
/// per-lane products are fused multiply-adds and 1/J is [`recip`]'s, not a
/// division: it agrees with the single case's γ̈ to a few units in the last
/// place, not to the bit. With the rare constants uniform, what depends on
/// them alone is computed once.
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn gamma_ddot_lanes<R: RareAt>(
    bore: Bore,
    c: &Own<&[f64]>,
    r: R,
    sh: &Shared,
    gamma: &[f64],
    gamma_dot: &[f64],
    dgamma: &mut [f64],
    out: &mut [f64],
) {
    match bore {
        Bore::In => gamma_ddot::<true, R>(c, r, sh, gamma, gamma_dot, dgamma, out),
        Bore::Out => gamma_ddot::<false, R>(c, r, sh, gamma, gamma_dot, dgamma, out),
    }
}

/// The loop of [`gamma_ddot_lanes`] in the bore (`IN`) or after exit: Mo and J̇
/// with the projectile's terms in the bore only, J as [`inertia`] gives it.
/// Inlined into each arm, so the phase is known when it is compiled.
#[inline(always)]
fn gamma_ddot<const IN: bool, R: RareAt>(
    c: &Own<&[f64]>,
    r: R,
    sh: &Shared,
    gamma: &[f64],
    gamma_dot: &[f64],
    dgamma: &mut [f64],
    out: &mut [f64],
) {
    let n = out.len();
    let dgamma = &mut dgamma[..n];
    let r = r.sliced(n);
    let (k, cc, d, de, jout) = (&c.k[..n], &c.c[..n], &c.d[..n], &c.d_plus_e[..n], &c.j_out_term[..n]);
    let (gamma, gamma_dot) = (&gamma[..n], &gamma_dot[..n]);
    let Shared { f, minus_m_vdot, weight_x, big_m, minus_2m_v, s, v, x, vr, m_g_cos, j_out_range } = *sh;
    let bore = if IN { Bore::In } else { Bore::Out };
    // The lane's γ̈ times J, and J (a macro, so both loops below have it
    // inline: as a closure it was called, not vectorised).
    macro_rules! lane {
        ($i:expr) => {{
            let i = $i;
            let q = r.at(i);
            let common = minus_m_vdot.mul_add(d[i], q.delta_m) + weight_x;
            let arm = q.x_r0 - x;
            let jdot_r = minus_2m_v * arm * vr;
            let (mo, jdot) = if IN {
                let xp = q.x_p0 + s;
                let mo = (q.kappa_in * f).mul_add(de[i], common) + q.m_over_rho * v * v * xp - m_g_cos * xp;
                (mo, jdot_r + q.sigma_2m * xp * v)
            } else {
                ((q.kappa_out * f).mul_add(de[i], common), jdot_r)
            };
            let j = inertia(bore, q, jout[i], big_m, s, x);
            let num = (-(jdot + cc[i])).mul_add(gamma_dot[i], mo);
            ((-k[i]).mul_add(gamma[i], num), j)
        }};
    }
    // With the constants uniform, whether every lane's J is in the fast
    // reciprocal's range is known from the extremes: J is one value in the
    // bore, and after exit J_i = (J_k0 + ΔJ_R) − term_i, monotone in the
    // term (so is its rounding), between the values at the group's extreme
    // terms. Then no lane needs testing.
    let all_fast = r.uniform().is_some_and(|q| {
        let (lo, hi) = (inertia(bore, q, j_out_range.1, big_m, s, x), inertia(bore, q, j_out_range.0, big_m, s, x));
        fast_ok(lo) && fast_ok(hi) && (lo > 0.0) == (hi > 0.0)
    });
    if all_fast {
        for i in 0..n {
            let (num, j) = lane!(i);
            dgamma[i] = gamma_dot[i];
            out[i] = num * recip_fast(j);
        }
        return;
    }
    // Otherwise 1/J by the fast reciprocal in every lane, then (in the rare
    // group with a J outside its range) every lane again by `recip`, which
    // gives the others the same bits: a lane's γ̈ never depends on its group.
    let mut ok = true;
    for i in 0..n {
        let (num, j) = lane!(i);
        ok &= fast_ok(j);
        dgamma[i] = gamma_dot[i];
        out[i] = num * recip_fast(j);
    }
    if !ok {
        for (i, o) in out.iter_mut().enumerate() {
            let (num, j) = lane!(i);
            *o = num * recip(j);
        }
    }
}
