//! Many charges solved side by side, each in a lane of an [`Ensemble`] with
//! its own time, step size, phase and events: the one-charge solve's loop
//! ([`Trajectory::solve_at`]) for every lane, its steps taken together.
//!
//! A charge's right-hand side is a chain of dependent divisions (three in
//! each), which one charge alone waits on stage after stage; in lanes it is
//! evaluated for all of them in vector passes (4 096 charges take 0.73×
//! their time one by one: the rest, each lane's events, pressure maximum
//! and dense output, is per lane as alone). Each lane runs the one-charge
//! loop call for call ([`Solve`]): the same steps, events located on its own
//! dense output, steps re-taken to end at them, the same restarts. A lane
//! that finishes takes the next charge at once (refill). A charge's
//! trajectory, or its error, is its own alone, to the bit, whichever lane
//! and neighbours it had.

use crate::integrator::ensemble::{run_lanes, Attempt, Ensemble, EnsembleSystem, LaneDriver, Rows};
use crate::integrator::{Dense, LineVec, DOP853};

use super::{
    clip, first_piece, pressure_of, second_piece, BState, BallisticsError, Charge, Constants, Event, Next, Phase,
    Solve, Stage, Trajectory, MAX_POWDERS, N, RTOL, T_MAX,
};

/// A lane's charge: its index among those given, constants and solve.
struct Lane {
    id: usize,
    c: Constants,
    solve: Solve,
}

/// A powder's constants in every lane (rows over the lanes): [`Constants`]'
/// ω·f/T_p, f·ω/(k − 1), f·ω/(T_p·(k − 1)), ω/δ, ω·(1/δ − b), 1/I, then the
/// form function's κ1, λ1, μ1, κ2, λ2, μ2.
const POWDER_ROWS: usize = 12;
/// The row of 1/I.
const INV_I: usize = 5;

/// The lanes' constants and phases as rows over the lanes: what the
/// vectorised right-hand side reads ([`charge_kernel`]).
struct Consts {
    ig_nf: LineVec,
    e0: LineVec,
    ig_c: LineVec,
    w0: LineVec,
    area: LineVec,
    ig_cov: LineVec,
    phi_m: LineVec,
    powder: [[LineVec; POWDER_ROWS]; MAX_POWDERS],
    moving: Vec<bool>,
    /// Per powder: whether the lane's charge has it, whether it burns in
    /// its form function's first piece, whether it is burnt.
    used: [Vec<bool>; MAX_POWDERS],
    first: [Vec<bool>; MAX_POWDERS],
    burnt: [Vec<bool>; MAX_POWDERS],
    /// A powder burns by ż ∝ p^ν with ν ≠ 1: the lane's derivative is
    /// [`Constants::rhs`]'s own, lane by lane (the power is the library's).
    power: Vec<bool>,
}

impl Consts {
    fn new(cap: usize) -> Consts {
        let row = || LineVec::zeros(cap);
        let flags = || std::array::from_fn(|_| vec![false; cap]);
        Consts {
            ig_nf: row(),
            e0: row(),
            ig_c: row(),
            w0: row(),
            area: row(),
            ig_cov: row(),
            phi_m: row(),
            powder: std::array::from_fn(|_| std::array::from_fn(|_| row())),
            moving: vec![false; cap],
            used: flags(),
            first: flags(),
            burnt: flags(),
            power: vec![false; cap],
        }
    }

    /// Lane `l` holds a charge of constants `c`.
    fn set(&mut self, l: usize, c: &Constants, phase: Phase) {
        self.ig_nf[l] = c.ig_nf;
        self.e0[l] = c.e0;
        self.ig_c[l] = c.ig_c;
        self.w0[l] = c.w0;
        self.area[l] = c.area;
        self.ig_cov[l] = c.ig_cov;
        self.phi_m[l] = c.phi_m;
        for i in 0..MAX_POWDERS {
            let p = &c.powders[i];
            let v = [
                c.nf[i], c.e[i], c.c[i], c.vol[i], c.dvol[i], c.inv_i[i], p.kappa_1, p.lambda_1, p.mu_1, p.kappa_2,
                p.lambda_2, p.mu_2,
            ];
            for (row, x) in self.powder[i].iter_mut().zip(v) {
                row[l] = x;
            }
            self.used[i][l] = i < c.n;
        }
        self.power[l] = c.powders[..c.n].iter().any(|p| p.nu != 1.0);
        self.set_phase(l, phase);
    }

    /// Lane `l` is in `phase`.
    fn set_phase(&mut self, l: usize, phase: Phase) {
        self.moving[l] = phase.moving;
        for i in 0..MAX_POWDERS {
            self.first[i][l] = phase.stages[i] == Stage::First;
            self.burnt[i][l] = phase.stages[i] == Stage::Burnt;
        }
    }

    /// Lane `from`'s values into lane `to` of the same rows.
    fn move_lane(&mut self, from: usize, to: usize) {
        for row in [
            &mut self.ig_nf,
            &mut self.e0,
            &mut self.ig_c,
            &mut self.w0,
            &mut self.area,
            &mut self.ig_cov,
            &mut self.phi_m,
        ] {
            row[to] = row[from];
        }
        for i in 0..MAX_POWDERS {
            for row in &mut self.powder[i] {
                row[to] = row[from];
            }
            for flags in [&mut self.used[i], &mut self.first[i], &mut self.burnt[i]] {
                flags[to] = flags[from];
            }
        }
        self.moving[to] = self.moving[from];
        self.power[to] = self.power[from];
    }
}

/// The lanes' constants, and scratch: the pressure's sums, and the rows a
/// subset's states are put back in their lanes in (the dense output's
/// extra stages are evaluated in the lanes' own rows, where the constants
/// are: moving a few states costs less than gathering every constant).
struct LaneConsts {
    all: Consts,
    sums: Sums,
    y: Rows<N>,
    dy: Rows<N>,
}

impl LaneConsts {
    fn new(cap: usize) -> LaneConsts {
        LaneConsts { all: Consts::new(cap), sums: Sums::new(cap), y: Rows::new(cap), dy: Rows::new(cap) }
    }

    /// Lane `from`'s values into lane `to`.
    fn move_lane(&mut self, from: usize, to: usize) {
        self.all.move_lane(from, to);
    }
}

/// The charges' right-hand sides: [`Constants::rhs`] for every lane at
/// once, element-wise ([`charge_kernel`], the same operations in the same
/// order, so a lane's derivative has the bits of its charge alone).
struct Lanes<'a> {
    slots: &'a [Option<Lane>],
    k: &'a mut LaneConsts,
}

impl Lanes<'_> {
    /// [`Constants::rhs`] of lane `l` itself.
    #[inline]
    fn rhs_of(&self, l: usize, y: &BState) -> BState {
        let lane = self.slots[l].as_ref().expect("a running lane holds a charge");
        lane.c.rhs(lane.solve.phase, y)
    }
}

impl EnsembleSystem<N> for Lanes<'_> {
    fn rhs(&mut self, n: usize, _t: &[f64], y: &Rows<N>, dy: &mut Rows<N>) {
        kernel(&self.k.all, &mut self.k.sums, n, y, dy);
        for l in (0..n).filter(|&l| self.k.all.power[l]) {
            dy.set_lane(l, &self.rhs_of(l, &y.lane(l)));
        }
    }

    fn rhs_subset(&mut self, ids: &[usize], _t: &[f64], y: &Rows<N>, dy: &mut Rows<N>) {
        let Some(&last) = ids.iter().max() else { return };
        let k = &mut *self.k;
        for c in 0..N {
            let (src, dst) = (y.row(c), k.y.row_mut(c));
            for (i, &l) in ids.iter().enumerate() {
                dst[l] = src[i];
            }
        }
        kernel(&k.all, &mut k.sums, last + 1, &k.y, &mut k.dy);
        for c in 0..N {
            let (src, dst) = (k.dy.row(c), dy.row_mut(c));
            for (i, &l) in ids.iter().enumerate() {
                dst[i] = src[l];
            }
        }
        for (i, &l) in ids.iter().enumerate().filter(|&(_, &l)| self.k.all.power[l]) {
            dy.set_lane(i, &self.rhs_of(l, &y.lane(i)));
        }
    }

    fn rhs_one(&mut self, l: usize, _t: f64, y: &BState) -> BState {
        self.rhs_of(l, y)
    }
}

/// [`Constants::rhs`] (with ν = 1) of rows `0..n` of `y` into `dy`, in
/// passes over the lanes: the pressure's sums without the powders
/// ([`base_kernel`]), each powder's terms ([`powder_kernel`]), the pressure
/// and the rates ([`rate_kernel`]), as [`Constants::sums`] and
/// [`Constants::rhs_of`] make them. Element-wise, never fused: a lane's
/// bits are its charge's alone.
fn kernel(k: &Consts, sums: &mut Sums, n: usize, y: &Rows<N>, dy: &mut Rows<N>) {
    let Sums { nf, energy, cap, vol } = sums;
    let (nf, energy, cap, vol) = (&mut nf[..n], &mut energy[..n], &mut cap[..n], &mut vol[..n]);
    let has = pressure_sums(k, n, y, [&mut *nf, &mut *energy, &mut *cap, &mut *vol]);
    let [ds, dv, dz0, dz1, dz2] = dy.rows_mut();
    let (nf, energy, cap, vol) = (&nf[..], &energy[..], &cap[..], &vol[..]);
    rate_kernel(k, &y.row(1)[..n], [nf, energy, cap, vol], &mut ds[..n], &mut dv[..n], n);
    for (i, dz) in [dz0, dz1, dz2].into_iter().enumerate() {
        if !has[i] {
            dz[..n].fill(0.0);
            continue;
        }
        let inv_i = &k.powder[i][INV_I][..n];
        burn_kernel((&k.used[i][..n], &k.burnt[i][..n]), inv_i, [nf, energy, cap, vol], &mut dz[..n]);
    }
}

/// The pressure's sums of rows `0..n` of `y` into `sums`: without the
/// powders, then each powder's terms (a powder no lane's charge has adds
/// nothing: skipped). Which powders some lane has.
fn pressure_sums(k: &Consts, n: usize, y: &Rows<N>, sums: [&mut [f64]; 4]) -> [bool; MAX_POWDERS] {
    let [nf, energy, cap, vol] = sums;
    base_kernel(k, &y.row(0)[..n], &y.row(1)[..n], nf, energy, cap, vol);
    let has: [bool; MAX_POWDERS] = std::array::from_fn(|i| k.used[i][..n].contains(&true));
    for i in (0..MAX_POWDERS).filter(|&i| has[i]) {
        let pk = PowderLanes {
            r: std::array::from_fn(|j| &k.powder[i][j][..n]),
            used: &k.used[i][..n],
            first: &k.first[i][..n],
            burnt: &k.burnt[i][..n],
        };
        powder_kernel(&pk, &y.row(2 + i)[..n], nf, energy, cap, vol);
    }
    has
}

/// Scratch rows: the pressure's sums of every lane.
struct Sums {
    nf: LineVec,
    energy: LineVec,
    cap: LineVec,
    vol: LineVec,
}

impl Sums {
    fn new(cap: usize) -> Sums {
        let row = || LineVec::zeros(cap);
        Sums { nf: row(), energy: row(), cap: row(), vol: row() }
    }
}

/// One powder's rows over the lanes.
struct PowderLanes<'a> {
    r: [&'a [f64]; POWDER_ROWS],
    used: &'a [bool],
    first: &'a [bool],
    burnt: &'a [bool],
}

/// The sums' igniter terms, energy and free volume ([`Constants::sums`]'s
/// start).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn base_kernel(k: &Consts, s: &[f64], v: &[f64], nf: &mut [f64], energy: &mut [f64], cap: &mut [f64], vol: &mut [f64]) {
    let n = nf.len();
    let (s, v, energy, cap, vol) = (&s[..n], &v[..n], &mut energy[..n], &mut cap[..n], &mut vol[..n]);
    let (ig_nf, e0, ig_c, w0) = (&k.ig_nf[..n], &k.e0[..n], &k.ig_c[..n], &k.w0[..n]);
    let (area, ig_cov, phi_m) = (&k.area[..n], &k.ig_cov[..n], &k.phi_m[..n]);
    for l in 0..n {
        nf[l] = ig_nf[l];
        energy[l] = e0[l] - 0.5 * phi_m[l] * v[l] * v[l];
        cap[l] = ig_c[l];
        vol[l] = w0[l] + area[l] * s[l] - ig_cov[l];
    }
}

/// A powder's terms of the sums at its burnt share ψ(z), the form
/// function's piece chosen by the lane's stage ([`super::form`]'s).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn powder_kernel(pk: &PowderLanes, z: &[f64], nf: &mut [f64], energy: &mut [f64], cap: &mut [f64], vol: &mut [f64]) {
    let n = nf.len();
    let (z, energy, cap, vol) = (&z[..n], &mut energy[..n], &mut cap[..n], &mut vol[..n]);
    let (used, first, burnt) = (&pk.used[..n], &pk.first[..n], &pk.burnt[..n]);
    let [r_nf, r_e, r_c, r_vol, r_dvol, _, k1, l1, m1, k2, l2, m2] = pk.r;
    let (r_nf, r_e, r_c, r_vol, r_dvol) = (&r_nf[..n], &r_e[..n], &r_c[..n], &r_vol[..n], &r_dvol[..n]);
    let (k1, l1, m1, k2, l2, m2) = (&k1[..n], &l1[..n], &m1[..n], &k2[..n], &l2[..n], &m2[..n]);
    for l in 0..n {
        let a = first_piece(k1[l], l1[l], m1[l], z[l]).0;
        let b = second_piece([k1[l], l1[l], m1[l]], [k2[l], l2[l], m2[l]], z[l]).0;
        let psi = if first[l] {
            a
        } else if burnt[l] {
            1.0
        } else {
            b
        };
        let q = clip(psi, 0.0).0;
        let u = used[l];
        let (nf_u, e_u) = (nf[l] + q * r_nf[l], energy[l] + q * r_e[l]);
        let (c_u, v_u) = (cap[l] + q * r_c[l], vol[l] - (r_vol[l] - r_dvol[l] * q));
        nf[l] = if u { nf_u } else { nf[l] };
        energy[l] = if u { e_u } else { energy[l] };
        cap[l] = if u { c_u } else { cap[l] };
        vol[l] = if u { v_u } else { vol[l] };
    }
}

/// ṡ = v and v̇ = A·p/(φ·m) while the projectile moves (0 before).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn rate_kernel(k: &Consts, v: &[f64], sums: [&[f64]; 4], ds: &mut [f64], dv: &mut [f64], n: usize) {
    let (v, ds, dv) = (&v[..n], &mut ds[..n], &mut dv[..n]);
    let [nf, energy, cap, vol] = sums.map(|r| &r[..n]);
    let (area, phi_m, moving) = (&k.area[..n], &k.phi_m[..n], &k.moving[..n]);
    for l in 0..n {
        let p = pressure_of([nf[l], energy[l], cap[l], vol[l]]);
        ds[l] = if moving[l] { v[l] } else { 0.0 };
        dv[l] = if moving[l] { area[l] * p / phi_m[l] } else { 0.0 };
    }
}

/// A powder's ż = max(p, 0)/I while it burns (ν = 1; 0 when burnt or
/// absent).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn burn_kernel((used, burnt): (&[bool], &[bool]), inv_i: &[f64], sums: [&[f64]; 4], dz: &mut [f64]) {
    let n = dz.len();
    let (used, burnt, inv_i) = (&used[..n], &burnt[..n], &inv_i[..n]);
    let [nf, energy, cap, vol] = sums.map(|r| &r[..n]);
    for l in 0..n {
        let p = pressure_of([nf[l], energy[l], cap[l], vol[l]]).max(0.0);
        dz[l] = if used[l] && !burnt[l] { p * inv_i[l] } else { 0.0 };
    }
}

/// A lane's accepted step while its pass is processed.
struct Step {
    l: usize,
    ta: f64,
    tb: f64,
    ya: BState,
    yb: BState,
    hit: Option<(Event, f64)>,
    /// The dense output of the step as it ends (an index into the pass's
    /// batches: the event search's, then the steps' own).
    dense: Option<(bool, usize)>,
}

/// Solves every charge of `charges` at [`RTOL`] in at most `lanes` lanes
/// (the motion's dense output only): each result is
/// [`Trajectory::solve`]'s for that charge, bit for bit.
pub fn solve_many(charges: &[Charge], lanes: usize) -> Vec<Result<Trajectory, BallisticsError>> {
    let n = charges.len();
    let mut out: Vec<Option<Result<Trajectory, BallisticsError>>> = (0..n).map(|_| None).collect();
    if n == 0 {
        return Vec::new();
    }
    let cap = lanes.min(n).max(1);
    let mut ens: Ensemble<N> = Ensemble::new(&DOP853, Solve::settings(RTOL), cap);
    let mut slots: Vec<Option<Lane>> = (0..ens.capacity()).map(|_| None).collect();
    let mut consts = LaneConsts::new(ens.capacity());
    let mut d =
        Driver { charges, ens: &mut ens, slots: &mut slots, consts: &mut consts, out: &mut out, p: Pass::default() };
    run_lanes(&mut d, cap, n);
    out.into_iter().map(|r| r.expect("every charge is solved")).collect()
}

/// Scratch of a pass, kept from one to the next.
#[derive(Default)]
struct Pass {
    outcomes: Vec<Result<Attempt, crate::integrator::IntegratorError>>,
    steps: Vec<Step>,
    ids: Vec<usize>,
    at: Vec<usize>,
    dense_events: Vec<Dense<N>>,
    dense_steps: Vec<Dense<N>>,
}

struct Driver<'a> {
    charges: &'a [Charge],
    ens: &'a mut Ensemble<N>,
    slots: &'a mut Vec<Option<Lane>>,
    consts: &'a mut LaneConsts,
    out: &'a mut Vec<Option<Result<Trajectory, BallisticsError>>>,
    p: Pass,
}

impl LaneDriver for Driver<'_> {
    /// Starts charge `id` in the free lane `l` as the one-charge solve
    /// starts; false if it ended at once (its error kept).
    fn start(&mut self, l: usize, id: usize) -> bool {
        let c = Constants::new(&self.charges[id]);
        let solve = Solve::new(&c, false);
        let y = BState::zeros();
        let started = self.ens.start(l, &mut |_t: f64, y: &BState| c.rhs(solve.phase, y), 0.0, y, T_MAX);
        if let Err(e) = started {
            self.out[id] = Some(Err(solve.integ(&c, e, 0.0, &y)));
            return false;
        }
        self.consts.all.set(l, &c, solve.phase);
        self.slots[l] = Some(Lane { id, c, solve });
        match self.begin(l) {
            Ok(()) => true,
            Err(e) => {
                self.slots[l] = None;
                self.out[id] = Some(Err(e));
                false
            }
        }
    }

    fn pass(&mut self, live: usize, free: &mut Vec<usize>) {
        self.ens.attempt_all(live, &mut Lanes { slots: self.slots, k: self.consts });
        let mut p = std::mem::take(&mut self.p);
        self.conclude(live, &mut p, free);
        self.p = p;
    }

    fn move_lane(&mut self, from: usize, to: usize) {
        self.ens.move_lane(from, to);
        self.consts.move_lane(from, to);
        self.slots[to] = self.slots[from].take();
    }
}

impl Driver<'_> {
    /// The charge lane `l` holds.
    fn lane(&self, l: usize) -> &Lane {
        self.slots[l].as_ref().expect("a running lane holds a charge")
    }

    /// Sets up lane `l`'s next step (the top of the one-charge solve's
    /// `step`).
    fn begin(&mut self, l: usize) -> Result<(), BallisticsError> {
        let r = self.ens.begin_step(l, T_MAX);
        r.map_err(|e| self.lane(l).solve.integ(&self.lane(l).c, e, self.ens.t(l), &self.ens.y(l)))
    }

    /// Ends lane `l`'s charge with `r`; the lane is free after.
    fn end(&mut self, l: usize, r: Result<Trajectory, BallisticsError>, free: &mut Vec<usize>) {
        let lane = self.slots[l].take().expect("a running lane holds a charge");
        self.out[lane.id] = Some(r);
        free.push(l);
    }

    /// Every lane after the pass, as the one-charge loop's body after its
    /// step, in stages so that the dense outputs the lanes need are made
    /// together: the attempts concluded; the event search on the dense
    /// output of the lanes where it reads one; the steps re-taken to end at
    /// their events; the steps' dense output; then each lane's step kept,
    /// its phase advanced and its next step set up.
    fn conclude(&mut self, live: usize, p: &mut Pass, free: &mut Vec<usize>) {
        self.ens.conclude_all(live, &mut p.outcomes);
        p.steps.clear();
        for l in 0..live {
            match &p.outcomes[l] {
                Ok(Attempt::Rejected) => {}
                Ok(Attempt::Accepted) => p.steps.push(Step {
                    l,
                    ta: self.ens.t_old(l),
                    tb: self.ens.t(l),
                    ya: self.ens.y_old(l),
                    yb: self.ens.y(l),
                    hit: None,
                    dense: None,
                }),
                Err(e) => {
                    let lane = self.slots[l].as_ref().expect("a running lane holds a charge");
                    let err = lane.solve.integ(&lane.c, e.clone(), self.ens.t(l), &self.ens.y(l));
                    self.end(l, Err(err), free);
                }
            }
        }
        // Events, searched on the dense output where the search reads it.
        p.ids.clear();
        p.at.clear();
        for (i, st) in p.steps.iter().enumerate() {
            let lane = self.slots[st.l].as_ref().expect("a running lane holds a charge");
            if lane.solve.needs_dense(&lane.c, &st.ya, &st.yb) {
                p.ids.push(st.l);
                p.at.push(i);
            }
        }
        self.ens.dense_many(&p.ids, &mut Lanes { slots: self.slots, k: self.consts }, &mut p.dense_events);
        let mut k = 0;
        for (i, st) in p.steps.iter_mut().enumerate() {
            let lane = self.slots[st.l].as_ref().expect("a running lane holds a charge");
            let dense = (p.at.get(k) == Some(&i)).then(|| {
                k += 1;
                k - 1
            });
            let mut read = || p.dense_events[dense.expect("the search reads the dense output it was given")];
            st.hit = lane.solve.hit(&lane.c, (st.ta, &st.ya), (st.tb, &st.yb), &mut read);
            st.dense = dense.map(|k| (true, k));
        }
        // Steps re-taken to end at their events, lane by lane; then the
        // dense output of every step that lacks it.
        p.ids.clear();
        let mut failed = Vec::new();
        for st in p.steps.iter_mut() {
            if let Some(te) = Solve::redo(st.hit, st.ta, st.tb) {
                if let Err(e) = self.ens.redo_to(st.l, &mut Lanes { slots: self.slots, k: self.consts }, te) {
                    let lane = self.slots[st.l].as_ref().expect("a running lane holds a charge");
                    failed.push((st.l, lane.solve.integ(&lane.c, e, st.ta, &st.ya)));
                    continue;
                }
                st.tb = te;
                st.yb = self.ens.y(st.l);
                st.dense = None;
            }
            let keeps = self.lane(st.l).solve.keeps_steps();
            if st.tb > st.ta && keeps && st.dense.is_none() {
                st.dense = Some((false, p.ids.len()));
                p.ids.push(st.l);
            }
        }
        self.ens.dense_many(&p.ids, &mut Lanes { slots: self.slots, k: self.consts }, &mut p.dense_steps);
        for (l, e) in failed {
            self.end(l, Err(e), free);
        }
        for st in &p.steps {
            if self.slots[st.l].is_none() {
                continue;
            }
            let keeps = self.lane(st.l).solve.keeps_steps();
            let dense = st.dense.filter(|_| st.tb > st.ta && keeps);
            let dense = dense.map(|(events, k)| if events { &p.dense_events[k] } else { &p.dense_steps[k] });
            if let Err(e) = self.finish_step(st, dense) {
                self.end(st.l, Err(e), free);
            } else if self.slots[st.l].is_none() {
                free.push(st.l);
            }
        }
    }

    /// The rest of the one-charge loop's body for a lane's step: the step
    /// kept, the phase advanced, the stepper restarted or the next step set
    /// up; at the exit the trajectory kept and the lane emptied.
    fn finish_step(&mut self, st: &Step, dense: Option<&Dense<N>>) -> Result<(), BallisticsError> {
        let l = st.l;
        let stats = self.ens.stats(l);
        let lane = self.slots[l].as_mut().expect("a running lane holds a charge");
        if let Some(dense) = dense {
            lane.solve.record(&lane.c, dense, (st.ta, &st.ya), (st.tb, &st.yb));
        }
        let (mut t, mut y) = (st.tb, st.yb);
        let next = lane.solve.advance(&lane.c, st.hit, &mut t, &mut y, stats)?;
        if matches!(next, Next::Restart | Next::Fresh) {
            self.consts.all.set_phase(l, lane.solve.phase);
        }
        let restarted = match next {
            Next::Step => Ok(()),
            Next::Restart => self.ens.restart(l, &mut Lanes { slots: self.slots, k: self.consts }, t, y),
            Next::Fresh => {
                let lane = self.slots[l].as_ref().expect("a running lane holds a charge");
                self.ens.start(l, &mut |_t: f64, y: &BState| lane.c.rhs(lane.solve.phase, y), t, y, T_MAX)
            }
            Next::Exit => {
                let lane = self.slots[l].take().expect("a running lane holds a charge");
                let traj = lane.solve.finish(&self.charges[lane.id], lane.c, t, &y, stats);
                self.out[lane.id] = Some(Ok(traj));
                return Ok(());
            }
        };
        restarted.map_err(|e| self.lane(l).solve.integ(&self.lane(l).c, e, t, &y))?;
        self.begin(l)
    }
}

/// The bore force of many lanes at once, each from its own trajectory at
/// its own time: [`Trajectory::pressure`] and
/// [`Trajectory::force_per_pressure`] as a lane's case alone computes them.
///
/// A lane keeps the trajectory step its last time lay in (its packed dense
/// output as rows, its powders' stages); a time in the same step (the one
/// [`Trajectory::pressure`]'s search would find) is evaluated from there
/// for every lane together (the dense output's Horner form, the pressure's
/// sums); a time in another step loads that step first. The caller says
/// when a lane's trajectory changes ([`ForceLanes::forget`]).
pub struct ForceLanes {
    /// The step each lane holds (`NONE`: none) and the times it answers for
    /// (lo < t ≤ hi), its start and length.
    step: Vec<usize>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    t0: LineVec,
    h: LineVec,
    /// The time each lane is asked at, clamped to its bore time, and where
    /// it lies in the lane's step, (t − t0)/h.
    t: LineVec,
    x: LineVec,
    /// Component c's coefficient j in row c·(1 + n_coef) + j (0: the value
    /// at the step's start), the components a lane's charge lacks 0.
    coef: Vec<LineVec>,
    n_coef: usize,
    /// The lane's force per unit pressure and bore time.
    fpp: LineVec,
    t_exit: Vec<f64>,
    k: Consts,
    sums: Sums,
    y: Rows<N>,
    force: LineVec,
}

const NONE: usize = usize::MAX;

impl ForceLanes {
    pub fn new(cap: usize) -> ForceLanes {
        let row = || LineVec::zeros(cap);
        let n_coef = DOP853.dense_coefficients();
        ForceLanes {
            step: vec![NONE; cap],
            lo: vec![0.0; cap],
            hi: vec![0.0; cap],
            t0: row(),
            h: row(),
            t: row(),
            x: row(),
            coef: (0..N * (1 + n_coef)).map(|_| row()).collect(),
            n_coef,
            fpp: row(),
            t_exit: vec![0.0; cap],
            k: Consts::new(cap),
            sums: Sums::new(cap),
            y: Rows::new(cap),
            force: row(),
        }
    }

    /// Lane `l` has another trajectory (or none).
    pub fn forget(&mut self, l: usize) {
        self.step[l] = NONE;
    }

    /// Lane `from`'s step into lane `to` (the lane's case moved).
    pub fn move_lane(&mut self, from: usize, to: usize) {
        self.step[to] = self.step[from];
        self.lo[to] = self.lo[from];
        self.hi[to] = self.hi[from];
        self.t0[to] = self.t0[from];
        self.h[to] = self.h[from];
        self.fpp[to] = self.fpp[from];
        self.t_exit[to] = self.t_exit[from];
        for row in &mut self.coef {
            row[to] = row[from];
        }
        self.k.move_lane(from, to);
        self.step[from] = NONE;
    }

    /// Lane `l` holds step `i` of `tr` (and, when it held none, `tr`'s
    /// constants).
    fn load(&mut self, l: usize, tr: &Trajectory, i: usize) {
        let steps = &tr.steps;
        let last = steps.len() - 1;
        let m = &steps.meta[i];
        let phase = Phase { moving: true, stages: m.stages };
        if self.step[l] == NONE {
            self.fpp[l] = tr.c.force_per_p;
            self.t_exit[l] = tr.t_exit;
            self.k.set(l, &tr.c, phase);
        } else {
            self.k.set_phase(l, phase);
        }
        self.step[l] = i;
        self.lo[l] = if i == 0 { f64::NEG_INFINITY } else { steps.meta[i - 1].end };
        self.hi[l] = if i == last { f64::INFINITY } else { m.end };
        self.t0[l] = m.t0;
        self.h[l] = m.h;
        let stride = 1 + self.n_coef;
        let packed = &steps.packed[i * steps.comps * stride..(i + 1) * steps.comps * stride];
        for (row, &x) in self.coef.iter_mut().zip(packed) {
            row[l] = x;
        }
    }

    /// The bore force of lane `l` at `t[l]` from `traj(l)`, for every lane
    /// `l` of `lanes`, into `out[l]` (each [`Trajectory::force_per_pressure`]
    /// times [`Trajectory::pressure`], the same bits); rows `0..n` are
    /// evaluated (`n` above every lane of `lanes`).
    pub fn forces<'a>(
        &mut self,
        n: usize,
        lanes: &[usize],
        traj: impl Fn(usize) -> &'a Trajectory,
        t: &[f64],
        out: &mut [f64],
    ) {
        if lanes.is_empty() {
            return;
        }
        for &l in lanes {
            if self.step[l] == NONE {
                // Its constants and bore time first (the components its
                // charge lacks stay 0 from here on).
                for row in &mut self.coef {
                    row[l] = 0.0;
                }
                let tr = traj(l);
                self.load(l, tr, tr.steps.at(t[l].clamp(0.0, tr.t_exit)));
            }
            let tc = t[l].clamp(0.0, self.t_exit[l]);
            self.t[l] = tc;
            if !(self.lo[l] < tc && tc <= self.hi[l]) {
                let tr = traj(l);
                self.load(l, tr, tr.steps.at_from(self.step[l], tc));
            }
        }
        let stride = 1 + self.n_coef;
        for l in 0..n {
            self.x[l] = (self.t[l] - self.t0[l]) / self.h[l];
        }
        for c in 0..N {
            horner_kernel(&self.x[..n], &self.coef[c * stride..(c + 1) * stride], &mut self.y.row_mut(c)[..n]);
        }
        let Sums { nf, energy, cap, vol } = &mut self.sums;
        let (nf, energy, cap, vol) = (&mut nf[..n], &mut energy[..n], &mut cap[..n], &mut vol[..n]);
        pressure_sums(&self.k, n, &self.y, [nf, energy, cap, vol]);
        force_kernel(&self.fpp[..n], [&nf[..], &energy[..], &cap[..], &vol[..]], &mut self.force[..n]);
        for &l in lanes {
            out[l] = self.force[l];
        }
    }
}

/// The dense output's value at `t` of one component of every lane: its
/// step's Horner form (`integrator::eval_packed`'s arithmetic).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn horner_kernel(x: &[f64], coef: &[LineVec], out: &mut [f64]) {
    let n = out.len();
    let (x, y0) = (&x[..n], &coef[0][..n]);
    out.fill(0.0);
    for (j, c) in coef[1..].iter().enumerate() {
        let c = &c[..n];
        for l in 0..n {
            let w = if j % 2 == 0 { x[l] } else { 1.0 - x[l] };
            out[l] = (out[l] + c[l]) * w;
        }
    }
    for l in 0..n {
        out[l] += y0[l];
    }
}

/// F = (m + ω/2)·A/(φ·m) · p of the sums.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn force_kernel(fpp: &[f64], sums: [&[f64]; 4], out: &mut [f64]) {
    let n = out.len();
    let fpp = &fpp[..n];
    let [nf, energy, cap, vol] = sums.map(|r| &r[..n]);
    for l in 0..n {
        out[l] = fpp[l] * pressure_of([nf[l], energy[l], cap[l], vol[l]]);
    }
}

#[cfg(test)]
mod tests {
    use super::super::{powders, Igniter, Stage};
    use super::*;

    /// A charge of one to three bundled powders, its fields spread by
    /// `u` (values in [0, 1)): shot-start pressures from below the
    /// igniter's (the shot starts at ignition) to above any the charge
    /// reaches (it never starts), temperatures from −50 to +50 °C.
    fn charge(u: &[f64; 8]) -> Charge {
        let n = 1 + (u[0] * 3.0) as usize;
        let powders = (0..n)
            .map(|i| {
                let mut p = powders::BUNDLED[(i + (u[1] * 2.0) as usize) % powders::BUNDLED.len()].powder;
                p.omega = (1.5 + 4.0 * u[2]) / n as f64;
                if i == 1 {
                    p.nu = 0.85;
                }
                p
            })
            .collect();
        let p0 = if u[3] < 0.05 {
            0.5e6
        } else if u[3] > 0.97 {
            5e9
        } else {
            10e6 + 40e6 * u[3]
        };
        Charge {
            chamber_volume: 0.0125 + 0.004 * u[4],
            travel: 2.0 + 4.0 * u[5],
            shot_start_pressure: p0,
            charge_temperature: 243.15 + 100.0 * u[6],
            igniter: Igniter { pressure: 1e6, f: 260e3, b: 6e-4, k: 1.22, t: 2427.0 },
            powders,
            area: 0.00785,
            m: 10.0 + 10.0 * u[7],
            phi1: 1.02,
        }
    }

    /// Every figure and the dense output's bits, or the error's text.
    fn same(a: &Result<Trajectory, BallisticsError>, b: &Result<Trajectory, BallisticsError>, i: usize) {
        let (a, b) = match (a, b) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(a), Err(b)) => return assert_eq!(a.to_string(), b.to_string(), "charge {i}"),
            _ => panic!("charge {i}: {:?} against {:?}", a.as_ref().err(), b.as_ref().err()),
        };
        let figures = |t: &Trajectory| {
            let mut v = vec![t.t_ignition, t.t_exit, t.v_exit, t.p_exit, t.psi_exit, t.p_max, t.t_p_max];
            v.extend(&t.kinks);
            v.extend(&t.steps.packed);
            v.extend(t.steps.meta.iter().flat_map(|m| [m.t0, m.h, m.end]));
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        let (fa, fb) = (figures(a), figures(b));
        let first = fa.iter().zip(&fb).position(|(x, y)| x != y);
        assert!(fa.len() == fb.len() && first.is_none(), "charge {i}: figures differ from {first:?} on");
        assert_eq!(format!("{:?}", a.stats), format!("{:?}", b.stats), "charge {i}");
        let stages = |t: &Trajectory| t.steps.meta.iter().map(|m| m.stages).collect::<Vec<[Stage; 3]>>();
        assert_eq!(stages(a), stages(b), "charge {i}");
        for k in 0..=200 {
            let t = a.t_exit * (k as f64 / 200.0);
            assert_eq!(a.pressure(t).to_bits(), b.pressure(t).to_bits(), "charge {i} at {t:e}");
        }
    }

    #[test]
    fn charges_in_lanes_have_their_bits_alone() {
        // A quasi-random spread (the golden-ratio sequence per field).
        let g = [0.618034, 0.414214, 0.732051, 0.236068, 0.645751, 0.316625, 0.872983, 0.123106];
        let charges: Vec<Charge> = (0..300)
            .map(|i| {
                let u = std::array::from_fn(|j| (0.5 + i as f64 * g[j]).fract());
                charge(&u)
            })
            .collect();
        let alone: Vec<_> = charges.iter().map(Trajectory::solve).collect();
        let (ok, never) = (alone.iter().filter(|r| r.is_ok()).count(), alone.iter().filter(|r| r.is_err()).count());
        assert!(ok > 200 && never > 3, "{ok} solved, {never} failed: the spread covers both");
        assert!(alone.iter().flatten().any(|t| t.t_ignition == 0.0), "a shot started by the igniter alone");
        assert!(alone.iter().flatten().any(|t| t.charge.powders.len() == 3 && t.kinks.len() >= 2));
        // Lanes fewer than charges (refill), one lane, and more lanes than
        // charges.
        for lanes in [64, 1, 512] {
            let many = solve_many(&charges, lanes);
            assert_eq!(many.len(), charges.len());
            for (i, (a, b)) in many.iter().zip(&alone).enumerate() {
                same(a, b, i);
            }
        }
    }
}
