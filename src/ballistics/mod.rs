//! Interior ballistics (`docs/model.md`, section 11): the mean bore pressure
//! of a charge by the lumped-parameter thermodynamic model (Résal's energy
//! equation with the covolume, an igniter gas, powders burning by the
//! two-stage form function and the law ż = p^ν/I), and the projectile's
//! travel to the muzzle under it.
//!
//! This module owns the thermodynamics and knows no elevating part, no
//! recoil and no gun file: it takes a validated [`Charge`] and solves it
//! once, to a [`Trajectory`] that answers p(t), s(t), v(t), ψ(t) from the
//! integrator's dense output, with the exit time and the form-function
//! kinks. The gun makes it a pressure source; the model only reads it.

use nalgebra::SVector;
use thiserror::Error;

use crate::integrator::{roots, Dense, IntegratorError, Rk, Settings, Stats, DOP853};

pub mod ensemble;
pub mod powders;

/// Most powders in one charge.
pub const MAX_POWDERS: usize = 3;
/// The state `[s, v, z_1, …, z_MAX]` (unused powders stay 0).
const N: usize = 2 + MAX_POWDERS;
type BState = SVector<f64, N>;
const S: usize = 0;
const V: usize = 1;
const Z: usize = 2;

/// The temperature the impetus and the burning-rate impulse are given at, K.
pub const REFERENCE_TEMPERATURE: f64 = 293.15;

/// The charge is solved to this relative tolerance whatever a study's own
/// (the trajectory is shared by every case of the charge, so its cost is
/// once per charge); the dense output then carries p(t) to about 1e-12.
pub const RTOL: f64 = 1e-12;
const ATOL: f64 = 1e-14;
/// The longest preliminary period plus bore time that is searched, s.
pub const T_MAX: f64 = 10.0;
/// Absolute tolerance of located events and of the pressure maximum, s.
const ROOT_TOL: f64 = 1e-15;
/// Samples per step bracketing a turn of dp/dt.
const SAMPLES: usize = 8;

/// One powder of a charge, SI units (impetus and impulse at 293.15 K).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Powder {
    /// Mass ω_i, kg.
    pub omega: f64,
    /// Impetus f_i at 293.15 K, J/kg.
    pub f: f64,
    /// Covolume b_i, m³/kg.
    pub b: f64,
    /// Density δ_i, kg/m³.
    pub delta: f64,
    /// Adiabatic index k_i.
    pub k: f64,
    /// Flame temperature T_p,i, K.
    pub t_p: f64,
    /// Pressure impulse of burning I_e,i at 293.15 K, Pa·s.
    pub i_e: f64,
    /// Burning-law exponent ν_i.
    pub nu: f64,
    /// Relative thickness at complete burning z_e,i (≥ 1).
    pub z_e: f64,
    pub kappa_1: f64,
    pub lambda_1: f64,
    pub mu_1: f64,
    pub kappa_2: f64,
    pub lambda_2: f64,
    pub mu_2: f64,
    /// Temperature coefficient of I_e, 1/K.
    pub k_i: f64,
    /// Temperature coefficient of f, 1/K.
    pub k_f: f64,
}

/// The igniter gas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Igniter {
    /// Its pressure p_ig in the chamber's free volume, Pa.
    pub pressure: f64,
    /// Impetus f_ig, J/kg.
    pub f: f64,
    /// Covolume b_ig, m³/kg.
    pub b: f64,
    /// Adiabatic index k_ig.
    pub k: f64,
    /// Temperature T_ig, K.
    pub t: f64,
}

/// A validated charge in its gun (every value finite, the chamber larger
/// than the powders' own volume, k > 1, z_e ≥ 1, masses positive).
#[derive(Debug, Clone, PartialEq)]
pub struct Charge {
    /// Chamber volume W0, m³.
    pub chamber_volume: f64,
    /// Travel L to the muzzle, m.
    pub travel: f64,
    /// Shot-start pressure p0, Pa.
    pub shot_start_pressure: f64,
    /// Charge temperature T0, K.
    pub charge_temperature: f64,
    pub igniter: Igniter,
    pub powders: Vec<Powder>,
    /// The gun's bore area A (m²), projectile mass m (kg) and
    /// secondary-work coefficient φ1.
    pub area: f64,
    pub m: f64,
    pub phi1: f64,
}

impl Charge {
    /// W0 − Σ ω_i/δ_i: the chamber's volume free of powder, m³.
    pub fn free_volume(&self) -> f64 {
        self.chamber_volume - self.powders.iter().map(|p| p.omega / p.delta).sum::<f64>()
    }

    /// Every input's bits, in a fixed order: the identity of the charge
    /// (−0 as 0), for keys and caches.
    pub fn key(&self) -> Vec<u64> {
        let bits = |x: f64| if x == 0.0 { 0 } else { x.to_bits() };
        let ig = &self.igniter;
        let mut k: Vec<u64> = [
            self.chamber_volume,
            self.travel,
            self.shot_start_pressure,
            self.charge_temperature,
            ig.pressure,
            ig.f,
            ig.b,
            ig.k,
            ig.t,
            self.area,
            self.m,
            self.phi1,
        ]
        .iter()
        .map(|&x| bits(x))
        .collect();
        k.push(self.powders.len() as u64);
        for p in &self.powders {
            k.extend(
                [
                    p.omega, p.f, p.b, p.delta, p.k, p.t_p, p.i_e, p.nu, p.z_e, p.kappa_1, p.lambda_1, p.mu_1,
                    p.kappa_2, p.lambda_2, p.mu_2, p.k_i, p.k_f,
                ]
                .iter()
                .map(|&x| bits(x)),
            );
        }
        k
    }
}

/// Why a valid charge cannot fire the projectile (bad input: the user's
/// charge, not the solver, is at fault).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BallisticsError {
    #[error(
        "the charge burns out at p = {p_burnout:.6e} Pa < p0 = {p0:.6e} Pa, so the shot never starts; lower `shot_start_pressure`, or give more powder or a smaller `chamber_volume`"
    )]
    NeverStarts { p_burnout: f64, p0: f64 },
    #[error(
        "the projectile does not reach the muzzle: {why} at s = {s:.6} m of the travel L = {travel} m (t = {t:.6e} s after the shot start); shorten `travel` or give a stronger charge"
    )]
    NoExit { why: String, s: f64, travel: f64, t: f64 },
}

/// The constants of the right-hand side, derived once per charge.
#[derive(Debug, Clone)]
struct Constants {
    n: usize,
    /// The igniter gas mass ω_ig and the whole charge ω = ω_ig + Σ ω_i, kg.
    omega_ig: f64,
    omega: f64,
    /// The bore force per unit mean pressure, (m + ω/2)·A/(φ·m), m².
    force_per_p: f64,
    w0: f64,
    area: f64,
    phi_m: f64,
    p0: f64,
    travel: f64,
    e0: f64,
    /// ω_ig·f_ig/T_ig, ω_ig·f_ig/(T_ig·(k_ig − 1)) and ω_ig·b_ig.
    ig_nf: f64,
    ig_c: f64,
    ig_cov: f64,
    /// Per powder: ω·f/T_p, f·ω/(k − 1), f·ω/(T_p·(k − 1)), ω/δ, ω·(1/δ − b),
    /// 1/I (temperature-corrected f and I).
    nf: [f64; MAX_POWDERS],
    e: [f64; MAX_POWDERS],
    c: [f64; MAX_POWDERS],
    vol: [f64; MAX_POWDERS],
    dvol: [f64; MAX_POWDERS],
    inv_i: [f64; MAX_POWDERS],
    powders: [Powder; MAX_POWDERS],
}

/// A powder's burning stage: the form function's first piece (z < 1), its
/// second (1 ≤ z < z_e), or burnt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    First,
    Second,
    Burnt,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Phase {
    /// Whether the projectile moves (after the shot start).
    moving: bool,
    stages: [Stage; MAX_POWDERS],
}

/// ψ(z) of `p` in `stage` and dψ/dz, clipped to [0, 1] (`docs/model.md`,
/// section 11).
#[inline]
fn form(p: &Powder, stage: Stage, z: f64) -> (f64, f64) {
    let (psi, dpsi) = match stage {
        Stage::First => first_piece(p.kappa_1, p.lambda_1, p.mu_1, z),
        Stage::Second => second_piece([p.kappa_1, p.lambda_1, p.mu_1], [p.kappa_2, p.lambda_2, p.mu_2], z),
        Stage::Burnt => (1.0, 0.0),
    };
    clip(psi, dpsi)
}

/// The form function's first piece (z < 1) and its slope: the one
/// expression the one-charge solve and the lanes' kernel evaluate.
#[inline(always)]
fn first_piece(kappa_1: f64, lambda_1: f64, mu_1: f64, z: f64) -> (f64, f64) {
    (kappa_1 * z * (1.0 + lambda_1 * z + mu_1 * z * z), kappa_1 * (1.0 + 2.0 * lambda_1 * z + 3.0 * mu_1 * z * z))
}

/// The second piece (1 ≤ z < z_e), continuing the first at z = 1.
#[inline(always)]
fn second_piece([kappa_1, lambda_1, mu_1]: [f64; 3], [kappa_2, lambda_2, mu_2]: [f64; 3], z: f64) -> (f64, f64) {
    let x = z - 1.0;
    (
        kappa_1 * (1.0 + lambda_1 + mu_1) + kappa_2 * x * (1.0 + lambda_2 * x + mu_2 * x * x),
        kappa_2 * (1.0 + 2.0 * lambda_2 * x + 3.0 * mu_2 * x * x),
    )
}

/// ψ clipped to [0, 1] (its slope 0 where clipped).
#[inline(always)]
fn clip(psi: f64, dpsi: f64) -> (f64, f64) {
    if psi >= 1.0 {
        (1.0, 0.0)
    } else if psi <= 0.0 {
        (0.0, 0.0)
    } else {
        (psi, dpsi)
    }
}

/// The mean pressure N·(E/C)/V of the gas's numerator terms N, energy E,
/// heat capacity C and free volume V (Résal's equation).
#[inline(always)]
fn pressure_of([nf, energy, cap, vol]: [f64; 4]) -> f64 {
    nf * (energy / cap) / vol
}

/// The mean pressure and what its rate needs, at one state.
#[derive(Debug, Clone, Copy)]
struct Gas {
    p: f64,
    /// Numerator terms Σ ψ·ω·f/T, energy, heat capacity and free volume.
    nf: f64,
    energy: f64,
    cap: f64,
    vol: f64,
    psi: [f64; MAX_POWDERS],
    dpsi: [f64; MAX_POWDERS],
}

impl Constants {
    fn new(ch: &Charge) -> Constants {
        let n = ch.powders.len();
        let free0 = ch.free_volume();
        let ig = &ch.igniter;
        let omega_ig = ig.pressure / ig.f * free0 / (1.0 + ig.b * ig.pressure / ig.f);
        let e0 = ig.pressure / (ig.k - 1.0) * (free0 - omega_ig * ig.b);
        let omega = omega_ig + ch.powders.iter().map(|p| p.omega).sum::<f64>();
        let phi = ch.phi1 + omega / (3.0 * ch.m);
        let dt = ch.charge_temperature - REFERENCE_TEMPERATURE;
        let unused = Powder { omega: 0.0, z_e: 1.0, ..powders::BUNDLED[0].powder };
        let mut c = Constants {
            n,
            omega_ig,
            omega,
            // φ as the trajectory reports it, φ·m/m (the same bits).
            force_per_p: (ch.m + 0.5 * omega) * ch.area / ((phi * ch.m / ch.m) * ch.m),
            w0: ch.chamber_volume,
            area: ch.area,
            phi_m: phi * ch.m,
            p0: ch.shot_start_pressure,
            travel: ch.travel,
            e0,
            ig_nf: omega_ig * ig.f / ig.t,
            ig_c: omega_ig * ig.f / (ig.t * (ig.k - 1.0)),
            ig_cov: omega_ig * ig.b,
            nf: [0.0; MAX_POWDERS],
            e: [0.0; MAX_POWDERS],
            c: [0.0; MAX_POWDERS],
            vol: [0.0; MAX_POWDERS],
            dvol: [0.0; MAX_POWDERS],
            inv_i: [0.0; MAX_POWDERS],
            powders: [unused; MAX_POWDERS],
        };
        for (i, p) in ch.powders.iter().enumerate() {
            let f = p.f * (1.0 + p.k_f * dt);
            let imp = p.i_e * (1.0 - p.k_i * dt);
            c.nf[i] = p.omega * f / p.t_p;
            c.e[i] = f * p.omega / (p.k - 1.0);
            c.c[i] = f * p.omega / (p.t_p * (p.k - 1.0));
            c.vol[i] = p.omega / p.delta;
            c.dvol[i] = p.omega * (1.0 / p.delta - p.b);
            c.inv_i[i] = 1.0 / imp;
            c.powders[i] = *p;
        }
        c
    }

    /// The mean pressure at state `y` with the powders in `stages`.
    #[inline]
    fn gas(&self, stages: &[Stage; MAX_POWDERS], y: &BState) -> Gas {
        let mut psi = [0.0; MAX_POWDERS];
        let mut dpsi = [0.0; MAX_POWDERS];
        for i in 0..self.n {
            (psi[i], dpsi[i]) = form(&self.powders[i], stages[i], y[Z + i]);
        }
        self.gas_of(psi, dpsi, y[S], y[V])
    }

    /// The mean pressure with the powders' burnt shares `psi` (and their
    /// dψ/dz, `dpsi`), the projectile at travel `s` and velocity `v`.
    #[inline]
    fn gas_of(&self, psi: [f64; MAX_POWDERS], dpsi: [f64; MAX_POWDERS], s: f64, v: f64) -> Gas {
        let (nf, energy, cap, vol) = self.sums(|i| psi[i], s, v);
        Gas { p: pressure_of([nf, energy, cap, vol]), nf, energy, cap, vol, psi, dpsi }
    }

    /// [`Constants::gas`]'s pressure alone, by the same arithmetic (the
    /// right-hand side's and a look-up's, kept in registers).
    #[inline(always)]
    fn pressure(&self, stages: &[Stage; MAX_POWDERS], y: &BState) -> f64 {
        let (nf, energy, cap, vol) = self.sums(|i| form(&self.powders[i], stages[i], y[Z + i]).0, y[S], y[V]);
        pressure_of([nf, energy, cap, vol])
    }

    /// The pressure's numerator terms, energy, heat capacity and free
    /// volume with powder i's burnt share `psi(i)`, the projectile at
    /// travel `s` and velocity `v`.
    #[inline(always)]
    fn sums(&self, psi: impl Fn(usize) -> f64, s: f64, v: f64) -> (f64, f64, f64, f64) {
        let (mut nf, mut energy, mut cap, mut vol) =
            (self.ig_nf, self.e0 - 0.5 * self.phi_m * v * v, self.ig_c, self.w0 + self.area * s - self.ig_cov);
        for i in 0..self.n {
            let q = psi(i);
            nf += q * self.nf[i];
            energy += q * self.e[i];
            cap += q * self.c[i];
            vol -= self.vol[i] - self.dvol[i] * q;
        }
        (nf, energy, cap, vol)
    }

    #[inline]
    fn rhs(&self, phase: Phase, y: &BState) -> BState {
        self.rhs_of(phase, y, self.pressure(&phase.stages, y))
    }

    #[inline]
    fn rhs_of(&self, phase: Phase, y: &BState, p: f64) -> BState {
        let mut dy = BState::zeros();
        if phase.moving {
            dy[S] = y[V];
            dy[V] = self.area * p / self.phi_m;
        }
        let p = p.max(0.0);
        for i in 0..self.n {
            if phase.stages[i] != Stage::Burnt {
                let nu = self.powders[i].nu;
                dy[Z + i] = if nu == 1.0 { p } else { p.powf(nu) } * self.inv_i[i];
            }
        }
        dy
    }

    /// dp/dt at state `y`: p·(Ṅ/N + Ė/E − Ċ/C − V̇/V).
    fn pressure_rate(&self, phase: Phase, y: &BState) -> f64 {
        let gas = self.gas(&phase.stages, y);
        let dy = self.rhs_of(phase, y, gas.p);
        let (mut dn, mut de, mut dc, mut dv) = (0.0, -self.phi_m * y[V] * dy[V], 0.0, self.area * dy[S]);
        for i in 0..self.n {
            let dq = gas.dpsi[i] * dy[Z + i];
            dn += dq * self.nf[i];
            de += dq * self.e[i];
            dc += dq * self.c[i];
            dv += dq * self.dvol[i];
        }
        gas.p * (dn / gas.nf + de / gas.energy - dc / gas.cap - dv / gas.vol)
    }

    /// The powders' burnt mass share, ω-weighted.
    fn psi_share(&self, gas: &Gas) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..self.n {
            num += self.powders[i].omega * gas.psi[i];
            den += self.powders[i].omega;
        }
        num / den
    }
}

/// One accepted step of the motion: its dense output and the stages it
/// was integrated in.
#[derive(Debug, Clone)]
struct Piece {
    dense: Dense<N>,
    stages: [Stage; MAX_POWDERS],
}

/// The motion's steps as a trajectory keeps them: per step its start,
/// length and end, its powders' stages, and the charge's own components of
/// its dense output packed ([`Interpolant::pack`](crate::integrator::Interpolant::pack):
/// s, v and the powders' z, not the unused powders' slots), so a look-up
/// reads a few adjacent cache lines and a trajectory holds about 200 bytes
/// a step.
#[derive(Debug, Clone)]
struct Steps {
    meta: Vec<StepMeta>,
    /// Coefficients a component (every step's: the tableau's).
    n_coef: usize,
    /// Components a step.
    comps: usize,
    packed: Vec<f64>,
    /// Where to start looking for the step holding a time: `index[b]` is
    /// the first step whose end lies in bucket b or later, bucket
    /// `⌊t·scale⌋` (so every step before it ends before any t of bucket b);
    /// two buckets a step over [0, t_end] ([`Steps::finish`]).
    index: Vec<u32>,
    scale: f64,
}

/// A kept step's time span and stages.
#[derive(Debug, Clone, Copy)]
struct StepMeta {
    t0: f64,
    h: f64,
    /// t0 + h, as the dense output's own end.
    end: f64,
    stages: [Stage; MAX_POWDERS],
}

/// Room for this many steps at first (the bundled charges take 40-60).
const STEPS_RESERVED: usize = 64;

impl Steps {
    fn new(comps: usize) -> Steps {
        let n_coef = DOP853.dense_coefficients();
        Steps {
            meta: Vec::with_capacity(STEPS_RESERVED),
            n_coef,
            comps,
            packed: Vec::with_capacity(STEPS_RESERVED * comps * (1 + n_coef)),
            index: Vec::new(),
            scale: 0.0,
        }
    }

    /// Keeps the step of `dense`, integrated in `stages`.
    fn push(&mut self, dense: &Dense<N>, stages: [Stage; MAX_POWDERS]) {
        assert_eq!(dense.n_coef(), self.n_coef, "the motion is solved by one tableau");
        self.meta.push(StepMeta { t0: dense.t0, h: dense.h, end: dense.t0 + dense.h, stages });
        dense.pack(0..self.comps, &mut self.packed);
    }

    /// The steps, all kept, to the motion's end `t_end`: trimmed, and
    /// their index built.
    fn finish(&mut self, t_end: f64) {
        // Exact copies, the reserved room freed whole (shrunk in place, it
        // would leave a hole the next trajectory's room does not fit in:
        // charges solved side by side hold many such rooms at once).
        self.meta = self.meta.clone();
        self.packed = self.packed.clone();
        self.scale = if t_end > 0.0 { (2 * self.len()) as f64 / t_end } else { 0.0 };
        let buckets = self.bucket(t_end) + 1;
        // index[b] = the first step whose end's bucket is b or later (the
        // ends' buckets rise with the steps: one walk).
        let mut index = Vec::with_capacity(buckets);
        let mut i = 0;
        for b in 0..buckets {
            while i < self.len() && self.bucket(self.meta[i].end) < b {
                i += 1;
            }
            index.push(i as u32);
        }
        self.index = index;
    }

    /// The bucket of time `t`, 0 ≤ t ≤ t_end: ⌊t·scale⌋, monotone in t.
    #[inline]
    fn bucket(&self, t: f64) -> usize {
        (t * self.scale) as usize
    }

    /// The step holding `t`, 0 ≤ t ≤ t_end (a time on a step's end belongs
    /// to the step that ends there): the first step ending at or after t,
    /// found from its bucket onwards.
    #[inline]
    fn at(&self, t: f64) -> usize {
        let last = self.len() - 1;
        let mut i = self.index.get(self.bucket(t)).map_or(0, |&i| i as usize);
        while i < last && self.meta[i].end < t {
            i += 1;
        }
        i.min(last)
    }

    /// [`Steps::at`] walked to from step `from` (a neighbour's time is one
    /// or two steps away: no index read).
    #[inline]
    fn at_from(&self, from: usize, t: f64) -> usize {
        let last = self.len() - 1;
        let mut i = from.min(last);
        while i > 0 && self.meta[i - 1].end >= t {
            i -= 1;
        }
        while i < last && self.meta[i].end < t {
            i += 1;
        }
        i
    }

    fn len(&self) -> usize {
        self.meta.len()
    }

    /// Step `i`'s components at `t`, into `out` (`comps` of them).
    #[inline]
    fn eval(&self, i: usize, t: f64, out: &mut [f64]) {
        let stride = self.comps * (1 + self.n_coef);
        let packed = &self.packed[i * stride..(i + 1) * stride];
        let m = &self.meta[i];
        crate::integrator::eval_packed(m.t0, m.h, self.n_coef, packed, t, out);
    }
}

/// A solved charge: p(t), s(t), v(t) and ψ(t) from the shot start (t = 0)
/// to the exit, from the integrator's dense output, and the figures of
/// `docs/model.md` section 11.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub charge: Charge,
    c: Constants,
    steps: Steps,
    /// The preliminary period's steps, on the clock from ignition.
    preliminary: Vec<Piece>,
    /// The length of the preliminary period (ignition to shot start), s.
    pub t_ignition: f64,
    /// Exit time t_g (s = L), s after the shot start.
    pub t_exit: f64,
    /// Projectile velocity at exit, m/s.
    pub v_exit: f64,
    /// Mean pressure at exit, Pa.
    pub p_exit: f64,
    /// Burnt share of the powders at exit, ω-weighted.
    pub psi_exit: f64,
    /// Largest mean pressure from the shot start, Pa, and when, s.
    pub p_max: f64,
    pub t_p_max: f64,
    /// Igniter gas mass ω_ig and the whole charge ω = ω_ig + Σ ω_i, kg.
    pub omega_ig: f64,
    pub omega: f64,
    /// Secondary-work coefficient φ = φ1 + ω/(3m).
    pub phi: f64,
    /// Times in (0, t_exit) where a powder reaches z = 1 or z_e: kinks of
    /// p(t), where the model's integrator must stop.
    pub kinks: Vec<f64>,
    /// Steps of the solve (preliminary period and motion).
    pub stats: Stats,
}

/// The event ending a phase of the charge's solve.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Event {
    /// Powder i reaches z = 1 (first stage) or z_e (second).
    Kink(usize),
    ShotStart,
    Exit,
}

/// What a charge's solve does after a step ([`Solve::advance`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Next {
    /// The next step, in the same phase.
    Step,
    /// A powder changed its stage: the stepper restarts, keeping its step.
    Restart,
    /// The shot started: a fresh stepper on the clock from the shot start.
    Fresh,
    /// The projectile is at the muzzle.
    Exit,
}

/// A charge's solve under way, everything but its stepper: the phase, the
/// steps kept, the kinks, the pressure's maximum so far. The one-charge
/// solve ([`Trajectory::solve_at`]) and the lanes ([`ensemble`]) drive it
/// call for call, so a charge solved in a lane has its bits alone.
#[derive(Debug, Clone)]
struct Solve {
    phase: Phase,
    keep_preliminary: bool,
    steps: Steps,
    preliminary: Vec<Piece>,
    kinks: Vec<f64>,
    best: (f64, f64),
    /// Steps of the preliminary period's stepper (once the shot starts).
    stats: Stats,
    t_ignition: f64,
}

impl Solve {
    /// The integrator's settings at relative tolerance `rtol` (the absolute
    /// one scales with it).
    fn settings(rtol: f64) -> Settings {
        Settings { rtol, atol: ATOL * rtol / RTOL, max_steps: 1_000_000, ..Settings::default() }
    }

    /// At ignition (t = 0, nothing burnt), moving already when the igniter
    /// alone starts the shot.
    fn new(c: &Constants, keep_preliminary: bool) -> Solve {
        let mut stages = [Stage::Burnt; MAX_POWDERS];
        for s in stages.iter_mut().take(c.n) {
            *s = Stage::First;
        }
        let mut phase = Phase { moving: false, stages };
        let mut t_ignition = f64::NAN;
        if c.pressure(&phase.stages, &BState::zeros()) >= c.p0 {
            phase.moving = true;
            t_ignition = 0.0;
        }
        Solve {
            phase,
            keep_preliminary,
            steps: Steps::new(Z + c.n),
            preliminary: Vec::new(),
            kinks: Vec::new(),
            best: (c.p0, 0.0),
            stats: Stats::default(),
            t_ignition,
        }
    }

    fn no_exit(c: &Constants, why: String, t: f64, y: &BState) -> BallisticsError {
        BallisticsError::NoExit { why, s: y[S], travel: c.travel, t }
    }

    /// The integrator's failure at `(t, y)` in the present phase.
    fn integ(&self, c: &Constants, e: IntegratorError, t: f64, y: &BState) -> BallisticsError {
        if self.phase.moving {
            Self::no_exit(c, format!("the solve stopped ({e})"), t, y)
        } else {
            BallisticsError::NoExit {
                why: format!("the preliminary period's solve stopped ({e})"),
                s: 0.0,
                travel: c.travel,
                t,
            }
        }
    }

    /// Whether finding the event that ends the step from `ya` to `yb` reads
    /// the step's dense output ([`Solve::hit`]): an event's function > 0 at
    /// its start and ≤ 0 at its end.
    fn needs_dense(&self, c: &Constants, ya: &BState, yb: &BState) -> bool {
        let ph = self.phase;
        Trajectory::events(c, ph)
            .into_iter()
            .flatten()
            .any(|ev| Trajectory::event_value(c, ph, ev, yb) <= 0.0 && Trajectory::event_value(c, ph, ev, ya) > 0.0)
    }

    /// The earliest event whose function (positive inside the phase,
    /// monotone in it) is ≤ 0 at the step's end, and when: located by
    /// Brent's method on the step's dense output `dense()`.
    fn hit(
        &self,
        c: &Constants,
        (ta, ya): (f64, &BState),
        (tb, yb): (f64, &BState),
        dense: &mut dyn FnMut() -> Dense<N>,
    ) -> Option<(Event, f64)> {
        let ph = self.phase;
        let mut hit: Option<(Event, f64)> = None;
        for ev in Trajectory::events(c, ph).into_iter().flatten() {
            let g_b = Trajectory::event_value(c, ph, ev, yb);
            if g_b > 0.0 {
                continue;
            }
            let g_a = Trajectory::event_value(c, ph, ev, ya);
            let te = if g_a <= 0.0 {
                ta
            } else {
                let dense = dense();
                roots::brent(
                    |t| if t == tb { g_b } else { Trajectory::event_value(c, ph, ev, &dense.eval(t)) },
                    ta,
                    g_a,
                    tb,
                    g_b,
                    ROOT_TOL,
                )
            };
            if hit.is_none_or(|(_, t)| te < t) {
                hit = Some((ev, te));
            }
        }
        hit
    }

    /// Where the step from `ta` to `tb` is re-taken to end, at its event.
    fn redo(hit: Option<(Event, f64)>, ta: f64, tb: f64) -> Option<f64> {
        hit.map(|(_, te)| te).filter(|&te| te < tb && te > ta)
    }

    /// Whether the phase's steps are kept (so their dense output is made):
    /// the motion's, and the preliminary period's when asked for.
    fn keeps_steps(&self) -> bool {
        self.phase.moving || self.keep_preliminary
    }

    /// Keeps the step from `(ta, ya)` to `(tb, yb)`, tb > ta, with its
    /// dense output: the motion's (and its pressure maximum), or the
    /// preliminary period's when it is kept.
    fn record(&mut self, c: &Constants, dense: &Dense<N>, a: (f64, &BState), b: (f64, &BState)) {
        let ph = self.phase;
        if ph.moving {
            Trajectory::scan_maximum(c, ph, dense, a, b, &mut self.best);
            self.steps.push(dense, ph.stages);
        } else if self.keep_preliminary {
            self.preliminary.push(Piece { dense: *dense, stages: ph.stages });
        }
    }

    /// After a step to `(t, y)` that ended at `hit`: the pressure checked,
    /// the phase changed at the event (a powder's next stage, the shot
    /// start, with the clock set to 0 and the stepper's `stepper` steps
    /// counted, or the exit), and what the stepper does next.
    fn advance(
        &mut self,
        c: &Constants,
        hit: Option<(Event, f64)>,
        t: &mut f64,
        y: &mut BState,
        stepper: Stats,
    ) -> Result<Next, BallisticsError> {
        let p_now = c.pressure(&self.phase.stages, y);
        if self.phase.moving && !(p_now > 0.0 && p_now.is_finite()) {
            return Err(Self::no_exit(c, format!("the mean pressure fell to {p_now:e} Pa"), *t, y));
        }
        let mut next = Next::Step;
        match hit {
            None => {}
            Some((Event::Kink(i), _)) => {
                let pw = &c.powders[i];
                let (stage, z) = match self.phase.stages[i] {
                    Stage::First if pw.z_e > 1.0 => (Stage::Second, 1.0),
                    Stage::First => (Stage::Burnt, 1.0),
                    _ => (Stage::Burnt, pw.z_e),
                };
                self.phase.stages[i] = stage;
                y[Z + i] = z;
                if self.phase.moving {
                    self.kinks.push(*t);
                }
                next = Next::Restart;
            }
            Some((Event::ShotStart, _)) => {
                // The clock starts again at the shot start.
                self.t_ignition = *t;
                self.phase.moving = true;
                self.stats = Trajectory::add(self.stats, stepper);
                *t = 0.0;
                next = Next::Fresh;
            }
            Some((Event::Exit, _)) => {
                y[S] = c.travel;
                return Ok(Next::Exit);
            }
        }
        if !self.phase.moving && self.phase.stages.iter().all(|s| *s == Stage::Burnt) {
            return Err(BallisticsError::NeverStarts { p_burnout: c.gas(&self.phase.stages, y).p, p0: c.p0 });
        }
        if *t >= T_MAX {
            return Err(Self::no_exit(c, format!("no exit within {T_MAX} s"), *t, y));
        }
        Ok(next)
    }

    /// The trajectory of `charge` (constants `c`) at its exit `(t, y)`, the
    /// motion's stepper having taken `stepper`.
    fn finish(mut self, charge: &Charge, c: Constants, t: f64, y: &BState, stepper: Stats) -> Trajectory {
        let stats = Trajectory::add(self.stats, stepper);
        self.steps.finish(t);
        let last = self.steps.meta.last().map_or(self.phase.stages, |m| m.stages);
        let gas = c.gas(&last, y);
        Trajectory {
            charge: charge.clone(),
            omega_ig: c.omega_ig,
            omega: c.omega,
            phi: c.phi_m / charge.m,
            t_ignition: self.t_ignition,
            t_exit: t,
            v_exit: y[V],
            p_exit: gas.p,
            psi_exit: c.psi_share(&gas),
            p_max: self.best.0,
            t_p_max: self.best.1,
            kinks: self.kinks,
            stats,
            steps: self.steps,
            c,
            preliminary: self.preliminary,
        }
    }
}

impl Trajectory {
    /// Solves `charge` from ignition to the projectile's exit (at [`RTOL`]).
    pub fn solve(charge: &Charge) -> Result<Trajectory, BallisticsError> {
        Self::solve_at(charge, RTOL, false)
    }

    /// [`Trajectory::solve`] at another relative tolerance (for convergence
    /// checks; the absolute tolerance scales with it), keeping the
    /// preliminary period's dense output for [`Trajectory::preliminary`]
    /// when `keep_preliminary` (a model needs only the motion's: a sampled
    /// study holds a chunk's trajectories at once).
    pub fn solve_at(charge: &Charge, rtol: f64, keep_preliminary: bool) -> Result<Trajectory, BallisticsError> {
        let c = Constants::new(charge);
        let mut s = Solve::new(&c, keep_preliminary);
        let mut rk: Rk<N> = Rk::new(&DOP853, Solve::settings(rtol));
        let (mut t, mut y) = (0.0, BState::zeros());
        rk.restart(&mut |_t: f64, y: &BState| c.rhs(s.phase, y), t, y, T_MAX).map_err(|e| s.integ(&c, e, t, &y))?;
        loop {
            let ph = s.phase;
            let mut f = |_t: f64, y: &BState| c.rhs(ph, y);
            rk.step(&mut f, T_MAX).map_err(|e| s.integ(&c, e, rk.t(), rk.y()))?;
            let (ta, ya) = (rk.t_old(), *rk.y_old());
            let (mut tb, mut yb) = (rk.t(), *rk.y());
            let hit = s.hit(&c, (ta, &ya), (tb, &yb), &mut || *rk.dense(&mut f));
            if let Some(te) = Solve::redo(hit, ta, tb) {
                rk.redo_to(&mut f, te).map_err(|e| s.integ(&c, e, ta, &ya))?;
                tb = te;
                yb = *rk.y();
            }
            if tb > ta && s.keeps_steps() {
                let dense = *rk.dense(&mut f);
                s.record(&c, &dense, (ta, &ya), (tb, &yb));
            }
            (t, y) = (tb, yb);
            match s.advance(&c, hit, &mut t, &mut y, rk.stats())? {
                Next::Step => {}
                Next::Restart => rk
                    .restart(&mut |_t: f64, y: &BState| c.rhs(s.phase, y), t, y, T_MAX)
                    .map_err(|e| s.integ(&c, e, t, &y))?,
                Next::Fresh => {
                    rk = Rk::new(&DOP853, Solve::settings(rtol));
                    rk.restart(&mut |_t: f64, y: &BState| c.rhs(s.phase, y), t, y, T_MAX)
                        .map_err(|e| s.integ(&c, e, t, &y))?;
                }
                Next::Exit => return Ok(s.finish(charge, c, t, &y, rk.stats())),
            }
        }
    }

    fn add(a: Stats, b: Stats) -> Stats {
        Stats {
            accepted: a.accepted + b.accepted,
            rejected: a.rejected + b.rejected,
            evaluations: a.evaluations + b.evaluations,
        }
    }

    /// The events that can end `phase`.
    fn events(c: &Constants, phase: Phase) -> [Option<Event>; MAX_POWDERS + 1] {
        let mut ev = [None; MAX_POWDERS + 1];
        for (i, e) in ev.iter_mut().take(c.n).enumerate() {
            if phase.stages[i] != Stage::Burnt {
                *e = Some(Event::Kink(i));
            }
        }
        ev[MAX_POWDERS] = Some(if phase.moving { Event::Exit } else { Event::ShotStart });
        ev
    }

    /// An event's function: positive inside the phase it ends.
    fn event_value(c: &Constants, phase: Phase, ev: Event, y: &BState) -> f64 {
        match ev {
            Event::Kink(i) => match phase.stages[i] {
                Stage::First => 1.0 - y[Z + i],
                _ => c.powders[i].z_e - y[Z + i],
            },
            Event::ShotStart => c.p0 - c.pressure(&phase.stages, y),
            Event::Exit => c.travel - y[S],
        }
    }

    /// The largest pressure over one step: its ends, and every turn of
    /// dp/dt from + to − on the dense output, located by Brent's method.
    fn scan_maximum(
        c: &Constants,
        ph: Phase,
        dense: &Dense<N>,
        (ta, ya): (f64, &BState),
        (tb, yb): (f64, &BState),
        best: &mut (f64, f64),
    ) {
        let mut consider = |t: f64, y: &BState| {
            let p = c.pressure(&ph.stages, y);
            if p > best.0 {
                *best = (p, t);
            }
        };
        consider(ta, ya);
        consider(tb, yb);
        let rate = |t: f64| {
            let y = if t == tb { *yb } else { dense.eval(t) };
            c.pressure_rate(ph, &y)
        };
        let (mut t_prev, mut r_prev) = (ta, c.pressure_rate(ph, ya));
        // A step rising at both ends and at its middle, or falling there,
        // holds no maximum of p inside unless p turns twice within it,
        // which the pressure of a burning charge, rising to one peak (or to
        // a kink, a step's end) and falling after, does not.
        let r_b = c.pressure_rate(ph, yb);
        if (r_prev > 0.0) == (r_b > 0.0) && (rate(0.5 * (ta + tb)) > 0.0) == (r_b > 0.0) {
            return;
        }
        for k in 1..=SAMPLES {
            let t = if k == SAMPLES { tb } else { ta + (tb - ta) * (k as f64 / SAMPLES as f64) };
            let r = rate(t);
            if r_prev > 0.0 && r <= 0.0 {
                let root = roots::brent(rate, t_prev, r_prev, t, r, ROOT_TOL);
                let y = if root == tb { *yb } else { dense.eval(root) };
                let p = c.pressure(&ph.stages, &y);
                if p > best.0 {
                    *best = (p, root);
                }
            }
            (t_prev, r_prev) = (t, r);
        }
    }

    /// The state at `t` (the charge's own components only: s, v and its
    /// powders' z, the unused ones left 0).
    #[inline]
    fn state(&self, t: f64) -> (BState, [Stage; MAX_POWDERS]) {
        let t = t.clamp(0.0, self.t_exit);
        let i = self.steps.at(t);
        let mut y = BState::zeros();
        self.steps.eval(i, t, &mut y.as_mut_slice()[..Z + self.c.n]);
        (y, self.steps.meta[i].stages)
    }

    /// The mean pressure p(t), Pa, for 0 ≤ t ≤ t_exit (the end values
    /// outside).
    #[inline]
    pub fn pressure(&self, t: f64) -> f64 {
        let (y, stages) = self.state(t);
        self.c.pressure(&stages, &y)
    }

    /// The mean pressure p(t) (Pa) and the powders' burnt share ψ(t),
    /// ω-weighted, from one evaluation of the state.
    pub fn pressure_and_burnt(&self, t: f64) -> (f64, f64) {
        let (y, stages) = self.state(t);
        let gas = self.c.gas(&stages, &y);
        (gas.p, self.c.psi_share(&gas))
    }

    /// The bore force on the recoiling part per unit mean pressure,
    /// (m + ω/2)·A/(φ·m), m²: F = (m + ω/2)·v̇ with φ·m·v̇ = A·p.
    #[inline]
    pub fn force_per_pressure(&self) -> f64 {
        self.c.force_per_p
    }

    /// The mean pressure and the powders' burnt share at time `t` of the
    /// preliminary period, on its own clock from ignition (0 ≤ t ≤
    /// `t_ignition`), from its dense output (None unless solved with
    /// `keep_preliminary`).
    pub fn preliminary(&self, t: f64) -> Option<(f64, f64)> {
        let i = self.preliminary.partition_point(|p| p.dense.t0 + p.dense.h < t);
        let p = self.preliminary.get(i)?;
        let gas = self.c.gas(&p.stages, &p.dense.eval(t));
        Some((gas.p, self.c.psi_share(&gas)))
    }
}

/// The pressure at a constant-volume state (the projectile at rest) with
/// the powders' burnt shares `psi`: the closed vessel's law, for checks.
pub fn closed_vessel_pressure(ch: &Charge, psi: &[f64]) -> f64 {
    let mut shares = [0.0; MAX_POWDERS];
    shares[..psi.len()].copy_from_slice(psi);
    Constants::new(ch).gas_of(shares, [0.0; MAX_POWDERS], 0.0, 0.0).p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn charge(powder: &str) -> Charge {
        let mut p = powders::bundled(powder).unwrap().powder;
        p.omega = 5.5;
        Charge {
            chamber_volume: 0.0125,
            travel: 4.5,
            shot_start_pressure: 30e6,
            charge_temperature: 293.15,
            igniter: Igniter { pressure: 1e6, f: 260e3, b: 6e-4, k: 1.22, t: 2427.0 },
            powders: vec![p],
            area: 0.00785,
            m: 15.6,
            phi1: 1.02,
        }
    }

    #[test]
    fn the_igniter_alone_gives_its_own_pressure() {
        let ch = charge("14/7");
        let p = closed_vessel_pressure(&ch, &[0.0]);
        assert!((p - 1e6).abs() < 1e-6, "{p}");
    }

    #[test]
    fn the_form_function_is_continuous_at_its_kinks() {
        let p = powders::bundled("14/7").unwrap().powder;
        let (a, _) = form(&p, Stage::First, 1.0);
        let (b, _) = form(&p, Stage::Second, 1.0);
        assert_eq!(a, b);
        assert_eq!(form(&p, Stage::Burnt, 2.0).0, 1.0);
    }

    #[test]
    fn the_step_index_finds_the_step_a_search_finds() {
        for powder in ["14/7", "18/1 tr"] {
            let t = Trajectory::solve(&charge(powder)).unwrap();
            let s = &t.steps;
            let mut times: Vec<f64> = s.meta.iter().flat_map(|m| [m.t0, m.end]).collect();
            for m in &s.meta {
                times.extend([f64::from_bits(m.end.to_bits() - 1), f64::from_bits(m.end.to_bits() + 1)]);
            }
            times.extend((0..=10_000).map(|k| t.t_exit * (k as f64 / 10_000.0)));
            for &x in times.iter().filter(|&&x| (0.0..=t.t_exit).contains(&x)) {
                let i = s.meta.partition_point(|m| m.end < x).min(s.len() - 1);
                assert_eq!(s.at(x), i, "{powder}: t = {x:e}");
                for from in [0, i.saturating_sub(1), i + 1, s.len() - 1] {
                    assert_eq!(s.at_from(from, x), i, "{powder}: t = {x:e} from step {from}");
                }
            }
        }
    }

    #[test]
    fn a_packed_step_gives_its_dense_output_s_bits() {
        let ch = charge("14/7");
        let c = Constants::new(&ch);
        let y0 = BState::from_column_slice(&[0.0, 0.0, 0.3, 0.0, 0.0]);
        let ph = Phase { moving: true, stages: [Stage::First, Stage::Burnt, Stage::Burnt] };
        let mut rk: Rk<N> = Rk::new(&DOP853, Settings { rtol: RTOL, atol: ATOL, ..Settings::default() });
        let mut f = |_t: f64, y: &BState| c.rhs(ph, y);
        rk.restart(&mut f, 0.0, y0, 1.0).unwrap();
        for _ in 0..5 {
            rk.step(&mut f, 1.0).unwrap();
            let dense = *rk.dense(&mut f);
            let mut steps = Steps::new(Z + 1);
            steps.push(&dense, ph.stages);
            for k in 0..=64 {
                let t = dense.t0 + dense.h * (k as f64 / 64.0);
                let (full, mut packed) = (dense.eval(t), [0.0; Z + 1]);
                steps.eval(0, t, &mut packed);
                for i in 0..Z + 1 {
                    assert_eq!(packed[i].to_bits(), full[i].to_bits(), "component {i} at {t:e}");
                }
            }
        }
    }

    #[test]
    fn the_pressure_rate_is_the_derivative_of_the_pressure() {
        let ch = charge("14/7");
        let t = Trajectory::solve(&ch).unwrap();
        for &x in &[0.3e-3, 2e-3, 6e-3, 9e-3] {
            let h = 1e-8;
            let fd = (t.pressure(x + h) - t.pressure(x - h)) / (2.0 * h);
            let (y, st) = t.state(x);
            let r = t.c.pressure_rate(Phase { moving: true, stages: st }, &y);
            assert!((fd - r).abs() < 1e-5 * r.abs().max(1e9), "t = {x}: {fd} vs {r}");
        }
    }
}
