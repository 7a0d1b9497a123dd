//! The model of an *ensemble*: cases of one structure (hydraulic or locked
//! recoil, a linear gear) that share nothing else, each with its own
//! kinematics, phase and time, side by side in lanes.
//!
//! [`LaneModels`] holds every lane's constants as arrays over the lanes and
//! its phase as flags, and evaluates the single-case [`Model::rhs`] for all
//! lanes in one vectorised loop: term by term, in its order, with its
//! operations (products and sums, a true division for 1/J), so a lane's
//! derivative has exactly the bits of its case's [`Model::rhs`]. The phase
//! enters as selections, not branches; the lanes the driver has put after
//! all those in the bore ([`LaneModels::set_out_from`]) get the after-exit
//! arithmetic alone, their travel and speed frozen for the integrator. The
//! bore force of a charge is looked up for the lanes together
//! ([`ForceLanes`]: each lane's trajectory step, the same bits as its case's
//! look-up), that of a measured pressure lane by lane, before the loop.
//!
//! Like the rest of the model this knows nothing of the integrator beyond
//! the state layout and the lane interface it is handed.

use nalgebra::SVector;

use super::{exp, Bore, Gear, Model, Motion, Phase, S, V_P};
use crate::ballistics::ensemble::ForceLanes;
use crate::gun::{Pressure, Recoil};
use crate::integrator::ensemble::{EnsembleSystem, Rows};
use crate::integrator::LineVec;

/// Whether a case can be solved in an ensemble lane: a linear gear (gear
/// clearance has gear events and a gear moment of its own) and hydraulic or
/// locked recoil (a tabulated F_R is solved alone).
pub fn fits(model: &Model) -> bool {
    fits_gun(&model.gun)
}

/// [`fits`] for a gun.
pub fn fits_gun(g: &crate::gun::Gun) -> bool {
    !(g.clearance_up > 0.0 || g.clearance_down > 0.0) && matches!(g.recoil, Recoil::Hydraulic { .. } | Recoil::Locked)
}

/// Applies `$m!(fields)` to the per-lane constants.
macro_rules! constant_fields {
    ($m:ident) => {
        $m! {
            area, f_exit, t_g, b, f_f0, k_f, f_t, k_b, k_cb, big_m_g_sin, d, delta_m, big_m_g_cos, x_p0, kappa_in,
            kappa_out, d_plus_e, m_over_rho, m_g_cos, x_r0, x_r0_sq, big_m, minus_2m, j_k0, sigma_m, x_p0_sq,
            sigma_2m, j_out_term, c, k, inv_m_eff, inv_big_m, kv, ft
        }
    };
}

macro_rules! declare {
    ($($f:ident),*) => {
        /// Every lane's constants (the [`Model`] fields its right-hand side
        /// reads, and the phase's recoil coefficients `kv`, `ft`).
        #[derive(Default)]
        struct Constants { $($f: LineVec),* }
        impl Constants {
            fn new(cap: usize) -> Constants {
                let z = || LineVec::zeros(cap);
                Constants { $($f: z()),* }
            }
            fn move_lane(&mut self, from: usize, to: usize) {
                $( self.$f[to] = self.$f[from]; )*
            }
            /// Lane `ids[i]` of `all` into lane `i`.
            fn gather(&mut self, all: &Constants, ids: &[usize]) {
                $( for (i, &l) in ids.iter().enumerate() { self.$f[i] = all.$f[l]; } )*
            }
        }
    };
}
constant_fields!(declare);

/// Lanes' constants, pressure polynomials and phase flags as arrays over
/// the lanes: of every lane, or of some gathered to the front.
struct Arrays {
    k: Constants,
    /// The pressure polynomial's coefficients (zero for a look-up lane).
    poly: [LineVec; 6],
    /// Whether the lane's bore force is a look-up (charge, table), and a
    /// charge's.
    lookup: Vec<bool>,
    charge: Vec<bool>,
    bore_in: Vec<bool>,
    moving: Vec<bool>,
    /// Scratch: every lane's bore force at its time.
    force: LineVec,
}

impl Arrays {
    fn new(cap: usize) -> Arrays {
        let z = || LineVec::zeros(cap);
        Arrays {
            k: Constants::new(cap),
            poly: std::array::from_fn(|_| z()),
            lookup: vec![false; cap],
            charge: vec![false; cap],
            bore_in: vec![false; cap],
            moving: vec![false; cap],
            force: z(),
        }
    }

    /// Lane `from`'s values into lane `to`.
    fn move_lane(&mut self, from: usize, to: usize) {
        self.k.move_lane(from, to);
        for p in &mut self.poly {
            p[to] = p[from];
        }
        self.lookup[to] = self.lookup[from];
        self.charge[to] = self.charge[from];
        self.bore_in[to] = self.bore_in[from];
        self.moving[to] = self.moving[from];
    }

    /// Lane `ids[i]` of `all` into lane `i`.
    fn gather(&mut self, all: &Arrays, ids: &[usize]) {
        self.k.gather(&all.k, ids);
        for (dst, src) in self.poly.iter_mut().zip(&all.poly) {
            for (i, &l) in ids.iter().enumerate() {
                dst[i] = src[l];
            }
        }
        for (i, &l) in ids.iter().enumerate() {
            self.lookup[i] = all.lookup[l];
            self.charge[i] = all.charge[l];
            self.bore_in[i] = all.bore_in[l];
            self.moving[i] = all.moving[l];
        }
    }

    /// [`Model::rhs`] of rows `0..n` of `y` at their times `t` into `dy`,
    /// row `i` being lane `lane(i)` of `models` (whose force a look-up row
    /// asks for): with `charges`, the rows' own look-ups of their charges
    /// (the rows are the lanes), else each made alone.
    /// Rows from `out` on (a multiple of 8) are out of the bore: their
    /// force and derivative are taken by the kernels' after-exit forms
    /// (`OUT`: the same expressions, the bore's left out).
    fn rhs(
        &mut self,
        (n, out): (usize, usize),
        (t, y, dy): (&[f64], &Rows<6>, &mut Rows<6>),
        models: &[Option<Box<(Model, Phase)>>],
        lane: impl Fn(usize) -> usize,
        charges: Option<(&mut ForceLanes, &mut Vec<usize>)>,
    ) {
        let m = n.div_ceil(8) * 8;
        let out = out.min(m);
        debug_assert!(out % 8 == 0 && self.bore_in[out..m].iter().all(|&b| !b));
        force_lanes::<false>(&self.k, &self.poly, &self.bore_in, t, &mut self.force, (0, out));
        force_lanes::<true>(&self.k, &self.poly, &self.bore_in, t, &mut self.force, (out, m));
        let model = |i: usize| &models[lane(i)].as_ref().expect("a lane in use holds a case").0;
        let together = charges.is_some();
        for (i, &ti) in t.iter().enumerate().take(n) {
            if self.lookup[i] && self.bore_in[i] && !(together && self.charge[i]) {
                self.force[i] = model(i).force(Bore::In, ti);
            }
        }
        if let Some((lookups, rows)) = charges {
            rows.clear();
            rows.extend((0..n).filter(|&i| self.charge[i] && self.bore_in[i]));
            let trajectory = |i: usize| match &model(i).gun.pressure {
                Pressure::Charge(tr) => &**tr,
                _ => unreachable!("a charge's lane has a charge"),
            };
            lookups.forces(n, rows, trajectory, t, &mut self.force);
        }
        let flags = (&self.bore_in[..], &self.moving[..]);
        rhs_rows::<false>(&self.k, flags, &self.force, y, dy, (0, out));
        rhs_rows::<true>(&self.k, flags, &self.force, y, dy, (out, m));
    }
}

/// The lanes' models, constants and phases.
pub struct LaneModels {
    cap: usize,
    /// Boxed: a lane's case moves when lanes are partitioned or compacted.
    models: Vec<Option<Box<(Model, Phase)>>>,
    lanes: Arrays,
    /// The lanes of the last subset asked for (padding included; empty once
    /// a lane's values changed), and their arrays.
    sub_ids: Vec<usize>,
    sub: Box<Arrays>,
    /// The lanes' look-ups of their charges (made when a lane first holds
    /// one), and scratch: the rows that look one up.
    charges: Option<Box<ForceLanes>>,
    charge_rows: Vec<usize>,
    /// Every lane from here on is out of the bore (the driver's partition,
    /// [`LaneModels::set_out_from`]); `cap` when none is said to be.
    out_from: usize,
}

impl LaneModels {
    pub fn new(cap: usize) -> LaneModels {
        LaneModels {
            cap,
            models: (0..cap).map(|_| None).collect(),
            lanes: Arrays::new(cap),
            sub_ids: Vec::with_capacity(cap),
            sub: Box::new(Arrays::new(cap)),
            charges: None,
            charge_rows: Vec::with_capacity(cap),
            out_from: cap,
        }
    }

    /// Says that every lane from `l` on (of those the next passes step) is
    /// out of the bore, until said otherwise: their travel and speed are
    /// frozen ([`EnsembleSystem::frozen`]) and their right-hand side is the
    /// after-exit one alone. The caller keeps it true (lanes never return
    /// to the bore; a lane started or moved there makes it false).
    pub fn set_out_from(&mut self, l: usize) {
        debug_assert!(
            self.models[l.min(self.cap)..].iter().flatten().all(|m| m.1.bore == Bore::Out),
            "the lanes from {l} on are out of the bore"
        );
        self.out_from = l;
    }

    /// Puts `model` into lane `l`, in `phase`.
    pub fn set(&mut self, l: usize, model: Model, phase: Phase) {
        debug_assert!(fits(&model), "an ensemble lane's case fits its structure");
        let g = &model.gun;
        let r = &model.rot;
        let k = &mut self.lanes.k;
        k.area[l] = g.A;
        k.f_exit[l] = model.f_exit;
        k.t_g[l] = g.t_g;
        k.b[l] = g.b;
        let (f_f0, k_f, f_t, k_b, k_cb) = match g.recoil {
            Recoil::Hydraulic { F_f0, k_f, F_T, K_b, K_cb } => (F_f0, k_f, F_T, K_b, K_cb),
            _ => (0.0, 0.0, 0.0, 0.0, 0.0),
        };
        k.f_f0[l] = f_f0;
        k.k_f[l] = k_f;
        k.f_t[l] = f_t;
        k.k_b[l] = k_b;
        k.k_cb[l] = k_cb;
        k.big_m_g_sin[l] = model.big_m_g_sin;
        k.d[l] = g.d;
        k.delta_m[l] = model.rhs_delta_m;
        k.big_m_g_cos[l] = model.big_m_g_cos;
        k.x_p0[l] = g.x_p0;
        k.kappa_in[l] = r.kappa_in;
        k.kappa_out[l] = r.kappa_out;
        k.d_plus_e[l] = r.d_plus_e;
        k.m_over_rho[l] = r.m_over_rho;
        k.m_g_cos[l] = model.m_g_cos;
        k.x_r0[l] = g.x_R0;
        k.x_r0_sq[l] = g.x_R0 * g.x_R0;
        k.big_m[l] = g.M;
        k.minus_2m[l] = -2.0 * g.M;
        k.j_k0[l] = g.J_k0;
        k.sigma_m[l] = r.sigma * g.m;
        k.x_p0_sq[l] = g.x_p0 * g.x_p0;
        k.sigma_2m[l] = r.sigma * 2.0 * g.m;
        k.j_out_term[l] = r.j_out_term;
        k.c[l] = r.c;
        k.k[l] = g.k;
        k.inv_m_eff[l] = model.inv_m_eff;
        k.inv_big_m[l] = model.inv_big_m;
        let a = &mut self.lanes;
        match &g.pressure {
            Pressure::Polynomial(coefficients) => {
                for (p, &c) in a.poly.iter_mut().zip(coefficients) {
                    p[l] = c;
                }
                a.lookup[l] = false;
            }
            _ => {
                a.poly.iter_mut().for_each(|p| p[l] = 0.0);
                a.lookup[l] = true;
            }
        }
        a.charge[l] = matches!(g.pressure, Pressure::Charge(_));
        if a.charge[l] && self.charges.is_none() {
            self.charges = Some(Box::new(ForceLanes::new(self.cap)));
        }
        if let Some(c) = self.charges.as_mut() {
            c.forget(l);
        }
        self.models[l] = Some(Box::new((model, phase)));
        self.set_phase(l, phase);
    }

    /// Forgets the gathered subset (a lane's constants changed).
    fn changed(&mut self) {
        self.sub_ids.clear();
    }

    /// Lane `l`'s model and phase.
    pub fn model(&self, l: usize) -> &Model {
        &self.lane(l).0
    }

    pub fn phase(&self, l: usize) -> Phase {
        self.lane(l).1
    }

    fn lane(&self, l: usize) -> &(Model, Phase) {
        self.models[l].as_deref().expect("a lane in use holds a case")
    }

    /// Takes lane `l`'s model out (the lane is free after).
    pub fn take(&mut self, l: usize) -> Model {
        self.models[l].take().expect("a lane in use holds a case").0
    }

    /// Whether lane `l` is in the bore.
    pub fn in_bore(&self, l: usize) -> bool {
        self.lanes.bore_in[l]
    }

    /// Switches lane `l` to `phase` (after an event or at exit).
    pub fn set_phase(&mut self, l: usize, phase: Phase) {
        debug_assert!(phase.gear == Gear::Linear, "an ensemble lane's gear is linear");
        if let Some(m) = self.models[l].as_mut() {
            m.1 = phase;
        }
        let a = &mut self.lanes;
        a.bore_in[l] = phase.bore == Bore::In;
        // M·V̇ = F − F_R while moving, F_R = F_f0 + k_f·X ± K·V² ± F_T − M·g·sin φ:
        // K_b and +F_T rearward, −K_cb and −F_T returning (a sum with a
        // negated term has the difference's bits).
        let (moving, kv, ft) = match phase.motion {
            Motion::Recoil => (true, a.k.k_b[l], a.k.f_t[l]),
            Motion::CounterRecoil => (true, -a.k.k_cb[l], -a.k.f_t[l]),
            Motion::Held | Motion::Battery | Motion::Locked => (false, 0.0, 0.0),
        };
        a.moving[l] = moving;
        a.k.kv[l] = kv;
        a.k.ft[l] = ft;
        self.changed();
    }

    /// Moves lane `from` into the free lane `to`.
    pub fn move_lane(&mut self, from: usize, to: usize) {
        self.models[to] = self.models[from].take();
        self.lanes.move_lane(from, to);
        if let Some(c) = self.charges.as_mut() {
            c.move_lane(from, to);
        }
        self.changed();
    }
}

impl EnsembleSystem<6> for LaneModels {
    fn rhs(&mut self, n: usize, t: &[f64], y: &Rows<6>, dy: &mut Rows<6>) {
        debug_assert!(n.div_ceil(8) * 8 <= self.cap);
        let charges = self.charges.as_deref_mut().map(|c| (c, &mut self.charge_rows));
        let out = self.out_from.div_ceil(8) * 8;
        self.lanes.rhs((n, out), (t, y, dy), &self.models, |i| i, charges);
    }

    fn frozen(&self) -> Option<(usize, std::ops::Range<usize>)> {
        (self.out_from < self.cap).then_some((self.out_from, S..V_P + 1))
    }

    fn rhs_subset(&mut self, ids: &[usize], t: &[f64], y: &Rows<6>, dy: &mut Rows<6>) {
        let n = ids.len();
        let m = n.div_ceil(8) * 8;
        // Padding rows take the first lane's values.
        let pick = |i: usize| ids[i.min(n - 1)];
        // The dense output asks three times for one subset: gathered once
        // (a lane's values that change since forget it, `changed`).
        if self.sub_ids.len() != m || (0..m).any(|i| self.sub_ids[i] != pick(i)) {
            self.sub_ids.clear();
            self.sub_ids.extend((0..m).map(pick));
            self.sub.gather(&self.lanes, &self.sub_ids);
        }
        let sub_ids = &self.sub_ids;
        self.sub.rhs((n, usize::MAX), (t, y, dy), &self.models, |i| sub_ids[i], None);
    }

    fn rhs_one(&mut self, l: usize, t: f64, y: &SVector<f64, 6>) -> SVector<f64, 6> {
        let (model, phase) = self.lane(l);
        model.rhs(*phase, t, y)
    }
}

/// The bore force of lanes `lo..hi` at their times: A·p(t) by the polynomial's Horner
/// form in the bore ([`Pressure::at`]'s), the after-effect law
/// F_g·e^(−(t − t_g)/b) after exit ([`Model::force`]'s).
/// With `OUT` the lanes are all out of the bore: the after-effect law
/// alone.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn force_lanes<const OUT: bool>(
    k: &Constants,
    poly: &[LineVec; 6],
    bore_in: &[bool],
    t: &[f64],
    out: &mut [f64],
    (lo, hi): (usize, usize),
) {
    let n = hi - lo;
    let (t, bore_in, out) = (&t[lo..][..n], &bore_in[lo..][..n], &mut out[lo..][..n]);
    let (area, f_exit, t_g, b) = (&k.area[lo..][..n], &k.f_exit[lo..][..n], &k.t_g[lo..][..n], &k.b[lo..][..n]);
    let [p0, p1, p2, p3, p4, p5] = poly;
    let p = [&p0[lo..][..n], &p1[lo..][..n], &p2[lo..][..n], &p3[lo..][..n], &p4[lo..][..n], &p5[lo..][..n]];
    for i in 0..n {
        let ti = t[i];
        let f_out = f_exit[i] * exp::exp(-(ti - t_g[i]) / b[i]);
        if OUT {
            out[i] = f_out;
            continue;
        }
        let mut acc = 0.0;
        for j in (0..6).rev() {
            acc = acc * ti + p[j][i];
        }
        let f_in = area[i] * acc;
        out[i] = if bore_in[i] { f_in } else { f_out };
    }
}

/// [`Model::rhs`] for lanes `lo..hi` of `y` into `dy`, given their
/// constants, phase flags and bore force (`OUT`: lanes all out of the bore).
fn rhs_rows<const OUT: bool>(
    k: &Constants,
    (bore_in, moving): (&[bool], &[bool]),
    force: &[f64],
    y: &Rows<6>,
    dy: &mut Rows<6>,
    lanes: (usize, usize),
) {
    let rows = [0, 1, 2, 3, 4, 5].map(|c| y.row(c));
    let [g, gd, s, vp, x, v] = dy.rows_mut();
    rhs_kernel::<OUT>(k, bore_in, moving, force, rows, g, gd, s, vp, x, v, lanes)
}

/// [`rhs_rows`]' loop, each output a parameter of its own, so the compiler
/// knows no two alias and vectorises (see the module's text for why each
/// operation is where it is). With `OUT` no lane is in the bore: the
/// selections fold to their after-exit side and the bore's terms drop out
/// (the same bits for those lanes as in a mixed line).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn rhs_kernel<const OUT: bool>(
    k: &Constants,
    bore_in: &[bool],
    moving: &[bool],
    force: &[f64],
    y: [&[f64]; 6],
    o_g: &mut [f64],
    o_gd: &mut [f64],
    o_s: &mut [f64],
    o_vp: &mut [f64],
    o_x: &mut [f64],
    o_v: &mut [f64],
    (lo, hi): (usize, usize),
) {
    let n = hi - lo;
    let (o_g, o_gd, o_s, o_vp, o_x, o_v) = (
        &mut o_g[lo..][..n],
        &mut o_gd[lo..][..n],
        &mut o_s[lo..][..n],
        &mut o_vp[lo..][..n],
        &mut o_x[lo..][..n],
        &mut o_v[lo..][..n],
    );
    let [g, gd, s, vp, x, v] = y;
    let (g, gd, s, vp, x, v) =
        (&g[lo..][..n], &gd[lo..][..n], &s[lo..][..n], &vp[lo..][..n], &x[lo..][..n], &v[lo..][..n]);
    let (bore_in, moving, force) = (&bore_in[lo..][..n], &moving[lo..][..n], &force[lo..][..n]);
    macro_rules! sl {
        ($($f:ident),*) => { $( let $f = &k.$f[lo..][..n]; )* };
    }
    sl!(
        f_f0,
        k_f,
        big_m_g_sin,
        d,
        delta_m,
        big_m_g_cos,
        x_p0,
        kappa_in,
        kappa_out,
        d_plus_e,
        m_over_rho,
        m_g_cos,
        x_r0,
        x_r0_sq,
        big_m,
        minus_2m,
        j_k0,
        sigma_m,
        x_p0_sq,
        sigma_2m,
        j_out_term,
        c,
        k,
        inv_m_eff,
        inv_big_m,
        kv,
        ft
    );
    for i in 0..n {
        let f = force[i];
        let resist = f_f0[i] + k_f[i] * x[i] + kv[i] * v[i] * v[i] + ft[i] - big_m_g_sin[i];
        let m_vdot = if moving[i] { f - resist } else { 0.0 };
        let common = -m_vdot * d[i] + delta_m[i] + big_m_g_cos[i] * x[i];
        let xp = x_p0[i] + s[i];
        let mo_in = common + kappa_in[i] * f * d_plus_e[i] + m_over_rho[i] * vp[i] * vp[i] * xp - m_g_cos[i] * xp;
        let mo_out = common + kappa_out[i] * f * d_plus_e[i];
        let arm = x_r0[i] - x[i];
        let dj_r = big_m[i] * (arm * arm - x_r0_sq[i]);
        let jdot_r = minus_2m[i] * arm * v[i];
        let j_in = j_k0[i] + dj_r + sigma_m[i] * (xp * xp - x_p0_sq[i]);
        let jdot_in = jdot_r + sigma_2m[i] * xp * vp[i];
        let j_out = j_k0[i] + dj_r - j_out_term[i];
        let inside = !OUT && bore_in[i];
        let (mo, j, jdot) = if inside { (mo_in, j_in, jdot_in) } else { (mo_out, j_out, jdot_r) };
        o_g[i] = gd[i];
        o_gd[i] = (mo - (jdot + c[i]) * gd[i] - k[i] * g[i]) / j;
        o_s[i] = if inside { vp[i] } else { 0.0 };
        o_vp[i] = if inside { f * inv_m_eff[i] } else { 0.0 };
        o_x[i] = v[i];
        o_v[i] = m_vdot * inv_big_m[i];
    }
}
