//! Per-case results (`docs/model.md`, section 5), reduced while integrating: extrema are
//! roots of γ̇ located on the dense output, never maxima of a sampled curve.

use serde::{Deserialize, Serialize};

pub mod group;

use crate::gun::{Gun, PressureFigures};
use crate::integrator::roots::{may_vanish, surely_not_vanishing};
use crate::integrator::Poly;
use crate::model::{Event, Gear, Model, Phase, State, GAMMA, GAMMA_DOT, S, V_P, X};
use crate::solve::{self, CaseError, Ends, Observer, Run, Segment, Simulation};

/// The reduction columns of one case, SI units, named as in `docs/model.md` section 5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reductions {
    #[serde(deserialize_with = "f64_or_nan")]
    pub gamma_max: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_gamma_max: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub gamma_min: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_gamma_min: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub peak_to_peak: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub abs_max: f64,
    pub initial_direction: i32,
    /// γ at the first local extremum after t = 0 (whose sign is
    /// `initial_direction`) and when; NaN when there is none.
    #[serde(deserialize_with = "f64_or_nan")]
    pub gamma_first: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_first: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub gamma_exit: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub gamma_dot_exit: f64,
    /// The departure angle γ(t_g) + γ̇(t_g)·x_p(t_g)/v(t_g), rad
    /// (`docs/model.md`, section 10), and its second term alone.
    #[serde(deserialize_with = "f64_or_nan")]
    pub jump: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub jump_rate: f64,
    /// (N − 1)/(t_N − t_1) over the N local maxima of γ above the noise
    /// floor atol + rtol·|γ|max (`docs/model.md`, section 5); NaN for N < 2.
    #[serde(deserialize_with = "f64_or_nan")]
    pub frequency_hz: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub f_n0_hz: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub f_d0_hz: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub zeta0: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub c: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub muzzle_velocity: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub recoil_length: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_recoil: f64,
    /// The bore pressure's figures (`docs/model.md`, section 11): its
    /// largest value on [0, t_g] and when, at exit, the powders' burnt
    /// share at exit, t_g, and the preliminary period (NaN without a
    /// charge).
    #[serde(deserialize_with = "f64_or_nan")]
    pub p_max: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_p_max: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub p_exit: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub psi_exit: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_exit: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_ignition: f64,
    /// Free play → flank transitions on (0, t_end] (0 without clearance).
    pub gear_engagements: u32,
    /// Largest |γ̇| at those transitions, rad/s (0 when none).
    #[serde(deserialize_with = "f64_or_nan")]
    pub engagement_speed_max: f64,
    /// Total time in the free play on [0, t_end], s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_free: f64,
}

/// A float column read back from JSON, where NaN is written as `null`.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl Reductions {
    /// Every value NaN and no initial direction: a row before any result.
    pub fn nan() -> Reductions {
        let n = f64::NAN;
        Reductions {
            gamma_max: n,
            t_gamma_max: n,
            gamma_min: n,
            t_gamma_min: n,
            peak_to_peak: n,
            abs_max: n,
            initial_direction: 0,
            gamma_first: n,
            t_first: n,
            gamma_exit: n,
            gamma_dot_exit: n,
            jump: n,
            jump_rate: n,
            frequency_hz: n,
            f_n0_hz: n,
            f_d0_hz: n,
            zeta0: n,
            c: n,
            muzzle_velocity: n,
            recoil_length: n,
            t_recoil: n,
            p_max: n,
            t_p_max: n,
            p_exit: n,
            psi_exit: n,
            t_exit: n,
            t_ignition: n,
            gear_engagements: 0,
            engagement_speed_max: n,
            t_free: n,
        }
    }

    /// The column names, in table order.
    pub const COLUMNS: [&'static str; 30] = [
        "gamma_max",
        "t_gamma_max",
        "gamma_min",
        "t_gamma_min",
        "peak_to_peak",
        "abs_max",
        "initial_direction",
        "gamma_first",
        "t_first",
        "gamma_exit",
        "gamma_dot_exit",
        "jump",
        "jump_rate",
        "frequency_hz",
        "f_n0_hz",
        "f_d0_hz",
        "zeta0",
        "c",
        "muzzle_velocity",
        "recoil_length",
        "t_recoil",
        "p_max",
        "t_p_max",
        "p_exit",
        "psi_exit",
        "t_exit",
        "t_ignition",
        "gear_engagements",
        "engagement_speed_max",
        "t_free",
    ];

    /// The floating-point columns as (name, value), for comparisons.
    pub fn values(&self) -> [(&'static str, f64); 30] {
        let v = self.floats();
        std::array::from_fn(|i| (Self::COLUMNS[i], v[i]))
    }

    /// Every column's value as a float, in [`Reductions::COLUMNS`] order
    /// (what the cases table's writer reads, a row at a time).
    #[inline]
    pub fn floats(&self) -> [f64; 30] {
        [
            self.gamma_max,
            self.t_gamma_max,
            self.gamma_min,
            self.t_gamma_min,
            self.peak_to_peak,
            self.abs_max,
            self.initial_direction as f64,
            self.gamma_first,
            self.t_first,
            self.gamma_exit,
            self.gamma_dot_exit,
            self.jump,
            self.jump_rate,
            self.frequency_hz,
            self.f_n0_hz,
            self.f_d0_hz,
            self.zeta0,
            self.c,
            self.muzzle_velocity,
            self.recoil_length,
            self.t_recoil,
            self.p_max,
            self.t_p_max,
            self.p_exit,
            self.psi_exit,
            self.t_exit,
            self.t_ignition,
            self.gear_engagements as f64,
            self.engagement_speed_max,
            self.t_free,
        ]
    }
}

/// The gear's engagements and free-play time so far (`docs/model.md`,
/// section 8): counted at the gear events the solver stops on.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct GearStats {
    engagements: u32,
    speed_max: f64,
    t_free: f64,
    free_since: Option<f64>,
}

impl GearStats {
    fn start(&mut self, gear: Gear, t: f64) {
        if gear == Gear::Free {
            self.free_since = Some(t);
        }
    }

    fn event(&mut self, event: Event, t: f64, gamma_dot: f64) {
        match event {
            Event::EngagesUp | Event::EngagesDown => {
                self.engagements += 1;
                self.speed_max = self.speed_max.max(gamma_dot.abs());
                if let Some(since) = self.free_since.take() {
                    self.t_free += t - since;
                }
            }
            Event::LeavesUp | Event::LeavesDown => self.free_since = Some(t),
            _ => {}
        }
    }

    fn finish(&mut self, t: f64) {
        if let Some(since) = self.free_since.take() {
            self.t_free += t - since;
        }
    }
}

/// The extrema of one case's γ found so far, and how they become the
/// extremum columns: shared by the single-case and the group reducer.
///
/// An extremum counts (for the frequency, the first extremum and the
/// largest and smallest γ) only when its swing to the extremum before it or
/// to the one after it (the start and the end of the interval standing in
/// at the ends) is above the solution's noise floor, atol + rtol·|γ|max:
/// below it the "vibration" is the integrator's own error (a decayed γ of
/// 1e-14 rad wanders by that much). Deciding needs the next extremum, so
/// each waits one extremum, in constant memory.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Extrema {
    max: (f64, f64),
    min: (f64, f64),
    /// (t, γ, is a maximum) of the first local extremum.
    first_extremum: Option<(f64, f64, bool)>,
    maxima: u64,
    t_first_max: f64,
    t_last_max: f64,
    /// The tolerances the floor is made of.
    atol: f64,
    rtol: f64,
    /// The largest |γ| seen so far, every value counted.
    amp: f64,
    /// γ at the last extremum (or the start), whatever it counted for.
    anchor: f64,
    /// The extremum waiting for its next swing, with its swing before it.
    pending: Option<Pending>,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    t: f64,
    gamma: f64,
    is_max: bool,
    swing_before: f64,
}

impl Extrema {
    /// No extremum yet, with the floor of the tolerances `atol`, `rtol`.
    pub(crate) fn new(atol: f64, rtol: f64) -> Self {
        Extrema {
            max: (f64::NEG_INFINITY, f64::NAN),
            min: (f64::INFINITY, f64::NAN),
            first_extremum: None,
            maxima: 0,
            t_first_max: f64::NAN,
            t_last_max: f64::NAN,
            atol,
            rtol,
            amp: 0.0,
            anchor: f64::NAN,
            pending: None,
        }
    }

    /// The noise floor of γ now: atol + rtol·|γ|max.
    fn floor(&self) -> f64 {
        self.atol + self.rtol * self.amp
    }
}

/// Where the extremum in one marked bracket of γ̇'s samples is.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Bracketed {
    /// At the root of γ̇ in `[a, b]` (`fa`, `fb` its signed end values).
    Root { a: f64, fa: f64, b: f64, fb: f64 },
    /// Exactly at this sample time (γ̇ was 0 there).
    At(f64),
}

/// The bracket of sign change `k` of γ̇'s `values` at the bracketing
/// `times` after `(ta, g_a)`, and whether the extremum in it is a maximum:
/// the one rule of the single-case and the group reducer.
#[inline]
pub(crate) fn bracket(
    k: usize,
    from_rest: bool,
    (ta, g_a): (f64, f64),
    times: &[f64; solve::BRACKET_SAMPLES],
    values: &[f64; solve::BRACKET_SAMPLES],
) -> (Bracketed, bool) {
    let (t_prev, g_prev) = if k == 0 { (ta, g_a) } else { (times[k - 1], values[k - 1]) };
    let (t, g) = (times[k], values[k]);
    // γ̇ went from −sign(g) to sign(g) in [t_prev, t]: an extremum of γ.
    let before = -sign(g);
    let at = if g_prev != 0.0 {
        Bracketed::Root { a: t_prev, fa: g_prev, b: t, fb: g }
    } else if from_rest && t_prev == ta {
        // γ̇(ta) = 0 only as the start: just after it γ̇ has the sign of
        // γ̈(ta), so the bracket's left end takes that sign.
        Bracketed::Root { a: t_prev, fa: before * f64::MIN_POSITIVE, b: t, fb: g }
    } else {
        Bracketed::At(t_prev)
    };
    (at, before > 0.0)
}

impl Extrema {
    /// A value of γ that may be the largest or smallest (start, end).
    pub(crate) fn candidate(&mut self, t: f64, gamma: f64) {
        if self.anchor.is_nan() {
            self.anchor = gamma;
        }
        self.amp = self.amp.max(gamma.abs());
        self.value(t, gamma);
    }

    fn value(&mut self, t: f64, gamma: f64) {
        if gamma > self.max.0 {
            self.max = (gamma, t);
        }
        if gamma < self.min.0 {
            self.min = (gamma, t);
        }
    }

    /// A local extremum of γ, in time order: it waits for the next one (or
    /// the end) to tell whether it is above the noise floor.
    pub(crate) fn extremum(&mut self, t: f64, gamma: f64, is_max: bool) {
        self.amp = self.amp.max(gamma.abs());
        let anchor = if self.anchor.is_nan() { gamma } else { self.anchor };
        let swing = (gamma - anchor).abs();
        if let Some(p) = self.pending.take() {
            self.decide(p, swing);
        }
        self.pending = Some(Pending { t, gamma, is_max, swing_before: swing });
        self.anchor = gamma;
    }

    /// The end of the interval, γ there: the last extremum's swing after it,
    /// and a candidate for the largest and smallest.
    pub(crate) fn end(&mut self, t: f64, gamma: f64) {
        self.candidate(t, gamma);
        if let Some(p) = self.pending.take() {
            self.decide(p, (gamma - p.gamma).abs());
        }
    }

    fn decide(&mut self, p: Pending, swing_after: f64) {
        if p.swing_before.max(swing_after) > self.floor() {
            self.count(p.t, p.gamma, p.is_max);
        }
    }

    fn count(&mut self, t: f64, gamma: f64, is_max: bool) {
        self.value(t, gamma);
        if self.first_extremum.is_none() {
            self.first_extremum = Some((t, gamma, is_max));
        }
        if is_max {
            if self.maxima == 0 {
                self.t_first_max = t;
            }
            self.maxima += 1;
            self.t_last_max = t;
        }
    }

    /// Scans one piece of the solution for extrema: γ̇'s `values` at the
    /// bracketing `times` after `(ta, g_a)`, each sign change located as a
    /// root of the interpolant `dot` of γ̇ and valued on `gamma`'s. `last`
    /// is the sign of γ̇ where it was last non-zero; `slope_a` is γ̈ at `ta`.
    ///
    /// At the start of the motion γ̇ may be 0 (a start from rest): γ̇ then
    /// leaves 0 the way γ̈(0+) points, so that sign is taken as γ̇'s just
    /// after `ta`, and a reversal before the first sample (the first
    /// extremum near a direction reversal, a dip of 1e-13 rad or less a few
    /// microseconds in) is located like any other, not missed.
    #[inline]
    pub(crate) fn scan(
        &mut self,
        last: &mut f64,
        (ta, g_a, slope_a): (f64, f64, f64),
        times: &[f64; solve::BRACKET_SAMPLES],
        values: &[f64; solve::BRACKET_SAMPLES],
        dot: impl Fn() -> Poly,
        gamma: impl Fn() -> Poly,
    ) {
        let (changes, from_rest) = sign_changes(last, g_a, slope_a, values);
        if changes != 0 {
            self.locate(changes, from_rest, (ta, g_a), times, values, dot, gamma);
        }
    }

    /// The extrema in the brackets `changes` marks ([`sign_changes`]), in
    /// time order.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn locate(
        &mut self,
        mut changes: u32,
        from_rest: bool,
        start: (f64, f64),
        times: &[f64; solve::BRACKET_SAMPLES],
        values: &[f64; solve::BRACKET_SAMPLES],
        dot: impl Fn() -> Poly,
        gamma: impl Fn() -> Poly,
    ) {
        while changes != 0 {
            let k = changes.trailing_zeros() as usize;
            changes &= changes - 1;
            let (at, is_max) = bracket(k, from_rest, start, times, values);
            let root = match at {
                Bracketed::Root { a, fa, b, fb } => dot().root(a, fa, b, fb, solve::ROOT_TOL),
                Bracketed::At(t) => t,
            };
            self.extremum(root, gamma().eval(root), is_max);
        }
    }

    /// The reductions, given the values at exit `(γ, γ̇, v, x_p)`, the
    /// recoil stop `(t, X)` if there was one, whether the recoil was
    /// locked, the case's constants `(f_n0, f_d0, ζ0, c)` and its
    /// pressure's figures.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn reductions(
        &self,
        (gamma_exit, gamma_dot_exit, muzzle_velocity, x_p_exit): (f64, f64, f64, f64),
        recoil_stop: Option<(f64, f64)>,
        locked: bool,
        (f_n0_hz, f_d0_hz, zeta0, c): (f64, f64, f64, f64),
        gear: GearStats,
        pf: PressureFigures,
    ) -> Reductions {
        let jump_rate = gamma_dot_exit * x_p_exit / muzzle_velocity;
        let (t_recoil, recoil_length) = match (recoil_stop, locked) {
            (Some((t, x)), _) => (t, x),
            (None, true) => (f64::NAN, 0.0),
            (None, false) => (f64::NAN, f64::NAN),
        };
        let frequency_hz =
            if self.maxima >= 2 { (self.maxima - 1) as f64 / (self.t_last_max - self.t_first_max) } else { f64::NAN };
        // Next to a reversal the first extremum from rest can be too small
        // for γ to hold (1e-34 rad a picosecond in, evaluated as 0): its sign
        // is then the way γ moved to reach it, up to a maximum, down to a
        // minimum.
        let initial_direction = match self.first_extremum {
            Some((_, g, _)) if g > 0.0 => 1,
            Some((_, g, _)) if g < 0.0 => -1,
            Some((_, _, is_max)) => {
                if is_max {
                    1
                } else {
                    -1
                }
            }
            None => 0,
        };
        let (t_first, gamma_first) = self.first_extremum.map(|(t, g, _)| (t, g)).unwrap_or((f64::NAN, f64::NAN));
        Reductions {
            gamma_max: self.max.0,
            t_gamma_max: self.max.1,
            gamma_min: self.min.0,
            t_gamma_min: self.min.1,
            peak_to_peak: self.max.0 - self.min.0,
            abs_max: self.max.0.abs().max(self.min.0.abs()),
            initial_direction,
            gamma_first,
            t_first,
            gamma_exit,
            gamma_dot_exit,
            jump: gamma_exit + jump_rate,
            jump_rate,
            frequency_hz,
            f_n0_hz,
            f_d0_hz,
            zeta0,
            c,
            muzzle_velocity,
            recoil_length,
            t_recoil,
            p_max: pf.p_max,
            t_p_max: pf.t_p_max,
            p_exit: pf.p_exit,
            psi_exit: pf.psi_exit,
            t_exit: pf.t_exit,
            t_ignition: pf.t_ignition,
            gear_engagements: gear.engagements,
            engagement_speed_max: gear.speed_max,
            t_free: gear.t_free,
        }
    }
}

/// The observer that computes [`Reductions`] in constant memory.
#[derive(Debug, Clone)]
pub struct Reducer {
    extrema: Extrema,
    /// Sign of γ̇ at the last point where it was non-zero (0 before any).
    last_sign: f64,
    /// γ, γ̇, v and s at exit.
    exit: Option<(f64, f64, f64, f64)>,
    recoil_stop: Option<(f64, f64)>,
    locked: bool,
    /// Whether the current piece may hold an extremum (see `wants_dense`).
    search: bool,
    gear: GearStats,
}

impl Reducer {
    /// A reducer for a solve at `sim`'s tolerances (the extrema's noise
    /// floor).
    pub fn new(sim: &Simulation) -> Reducer {
        Reducer {
            extrema: Extrema::new(sim.atol, sim.rtol),
            last_sign: 0.0,
            exit: None,
            recoil_stop: None,
            locked: false,
            search: false,
            gear: GearStats::default(),
        }
    }

    /// The reductions, given the gun they were computed for.
    pub fn finish_for(&self, gun: &Gun, model: &Model) -> Reductions {
        let (g, gd, v, s) = self.exit.unwrap_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN));
        self.extrema.reductions(
            (g, gd, v, gun.x_p0 + s),
            self.recoil_stop,
            self.locked,
            (gun.f_n0(), gun.f_d0(), gun.zeta0(), model.c()),
            self.gear,
            gun.pressure_figures(),
        )
    }
}

impl Observer for Reducer {
    fn start(&mut self, _model: &Model, phase: Phase, t: f64, y: &State) {
        self.locked = phase.motion == crate::model::Motion::Locked;
        self.gear.start(phase.gear, t);
        self.extrema.candidate(t, y[GAMMA]);
        self.last_sign = sign(y[GAMMA_DOT]);
    }

    /// Dense output is needed where γ̇ may vanish inside the step: a sign
    /// change between the ends, or a cubic Hermite model of γ̇ from the end
    /// values and slopes coming within a quarter of the end magnitudes of
    /// zero (an extremum pair inside one step).
    fn wants_dense(&mut self, e: &Ends) -> bool {
        self.search = self.may_have_extremum(e);
        self.search
    }

    fn segment(&mut self, seg: &Segment) {
        let e = &seg.ends;
        let dense = match seg.dense {
            // Search only where this observer asked, so results do not depend
            // on which other observers are attached.
            Some(d) if self.search => d,
            _ => {
                let s = sign(e.yb[GAMMA_DOT]);
                if s != 0.0 {
                    self.last_sign = s;
                }
                return;
            }
        };
        let mut times = [0.0; solve::BRACKET_SAMPLES];
        let mut values = [0.0; solve::BRACKET_SAMPLES];
        for ((x, v), t) in times.iter_mut().zip(values.iter_mut()).zip(solve::sample_times(e.ta, e.tb).skip(1)) {
            *x = t;
            *v = if t == e.tb { e.yb[GAMMA_DOT] } else { dense.component(GAMMA_DOT, t) };
        }
        self.extrema.scan(
            &mut self.last_sign,
            (e.ta, e.ya[GAMMA_DOT], e.fa[GAMMA_DOT]),
            &times,
            &values,
            || dense.poly(GAMMA_DOT),
            || dense.poly(GAMMA),
        );
    }

    fn event(&mut self, event: Event, t: f64, y: &State) {
        if event == Event::RecoilStops && self.recoil_stop.is_none() {
            self.recoil_stop = Some((t, y[X]));
        }
        self.gear.event(event, t, y[GAMMA_DOT]);
    }

    fn exit(&mut self, _t: f64, y: &State) {
        self.exit = Some((y[GAMMA], y[GAMMA_DOT], y[V_P], y[S]));
    }

    fn finish(&mut self, t: f64, y: &State) {
        self.extrema.end(t, y[GAMMA]);
        self.gear.finish(t);
    }
}

impl Reducer {
    fn may_have_extremum(&self, e: &Ends) -> bool {
        may_have_extremum(e.ya[GAMMA_DOT], e.yb[GAMMA_DOT], e.fa[GAMMA_DOT], e.fb[GAMMA_DOT], e.tb - e.ta)
    }
}

/// Where γ̇ changes sign among a piece's bracketing samples `values` after
/// its start value `g_a`: bit k set when it changes sign between sample k
/// and the one before (the start for k = 0), by the sign it had where it
/// was last non-zero (`last`, updated; from rest, the sign of γ̈ at the
/// start, `slope_a`). Returns the bits and whether the piece starts from
/// rest. One rule for one case and every lane of a group.
#[inline(always)]
pub(crate) fn sign_changes(
    last: &mut f64,
    g_a: f64,
    slope_a: f64,
    values: &[f64; solve::BRACKET_SAMPLES],
) -> (u32, bool) {
    let (from_rest, start) = rest_start(*last, g_a, slope_a);
    *last = start;
    let mut changes = 0u32;
    for (k, &g) in values.iter().enumerate() {
        let (change, next) = sign_step(*last, g);
        changes |= (change as u32) << k;
        *last = next;
    }
    (changes, from_rest)
}

/// The start of [`sign_changes`]: whether the piece starts from rest (γ̇ = 0
/// where it had no sign yet, with γ̈ ≠ 0), and the sign γ̇ takes just after.
#[inline(always)]
pub(crate) fn rest_start(last: f64, g_a: f64, slope_a: f64) -> (bool, f64) {
    let from_rest = last == 0.0 && g_a == 0.0 && slope_a != 0.0;
    (from_rest, if from_rest { sign(slope_a) } else { last })
}

/// One sample of [`sign_changes`]: whether γ̇'s value `g` has the other
/// sign than `last`, where it was last non-zero, and the sign it leaves.
#[inline(always)]
pub(crate) fn sign_step(last: f64, g: f64) -> (bool, f64) {
    let s = sign(g);
    (s != 0.0 && s != last && last != 0.0, if s != 0.0 { s } else { last })
}

/// Whether γ̇ may vanish inside a step of length `h` with end values `a`,
/// `b` and end slopes `fa`, `fb` ([`may_vanish`]: a sign change between the
/// ends, or a cubic Hermite model coming within a quarter of the end
/// magnitudes of zero). One rule for one case and a group.
#[inline(always)]
pub(crate) fn may_have_extremum(a: f64, b: f64, fa: f64, fb: f64, h: f64) -> bool {
    may_vanish(a, b, fa, fb, h)
}

/// [`may_have_extremum`] for arrays of lanes;
/// writes each lane's answer and returns whether any lane said yes.
///
/// Lanes go in blocks of 8: a block where a cheap bound rules out every
/// lane ([`surely_not_vanishing`]) skips the seven model values of each,
/// which most blocks away from an extremum do (a group's lanes are cut to
/// respond alike). Every answer is the one `may_have_extremum` gives.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
pub(crate) fn may_have_extremum_lanes(a: &[f64], b: &[f64], fa: &[f64], fb: &[f64], h: f64, out: &mut [bool]) -> bool {
    const BLOCK: usize = 8;
    let n = out.len();
    let (a, b, fa, fb) = (&a[..n], &b[..n], &fa[..n], &fb[..n]);
    let mut any = false;
    let whole = n - n % BLOCK;
    for first in (0..whole).step_by(BLOCK) {
        let at = |v: &[f64]| -> [f64; BLOCK] { v[first..first + BLOCK].try_into().expect("a whole block") };
        let (a, b, fa, fb) = (at(a), at(b), at(fa), at(fb));
        let out: &mut [bool; BLOCK] = (&mut out[first..first + BLOCK]).try_into().expect("a whole block");
        let mut surely_not = true;
        for l in 0..BLOCK {
            surely_not &= surely_not_vanishing(a[l], b[l], fa[l], fb[l], h);
        }
        if surely_not {
            *out = [false; BLOCK];
        } else {
            for l in 0..BLOCK {
                let m = may_have_extremum(a[l], b[l], fa[l], fb[l], h);
                out[l] = m;
                any |= m;
            }
        }
    }
    for l in whole..n {
        let m = may_have_extremum(a[l], b[l], fa[l], fb[l], h);
        out[l] = m;
        any |= m;
    }
    any
}

pub use crate::integrator::roots::sign;

/// The result of one solved case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaseResult {
    pub reductions: Reductions,
    pub run: Run,
}

/// Solves one case and reduces it; `extra` observers (a series sampler, say)
/// see the same solution.
pub fn simulate(gun: &Gun, sim: &Simulation, extra: &mut [&mut dyn Observer]) -> Result<CaseResult, CaseError> {
    let model = Model::new(gun);
    let mut reducer = Reducer::new(sim);
    let run = {
        let mut observers: Vec<&mut dyn Observer> = Vec::with_capacity(1 + extra.len());
        observers.push(&mut reducer);
        for o in extra.iter_mut() {
            observers.push(&mut **o);
        }
        solve::run_case(&model, sim, &mut observers)?
    };
    Ok(CaseResult { reductions: reducer.finish_for(gun, &model), run })
}

#[cfg(test)]
mod tests {
    use crate::integrator::roots::tests::hermite_ends;

    #[test]
    fn lanes_screened_in_blocks_get_each_lane_s_own_answer() {
        let ends = hermite_ends(60_000, 5);
        let mut skipped_blocks = 0;
        // Groups of every length around whole blocks. Every other group
        // holds only lanes the bound rules out, so whole blocks are
        // skipped, and some of those end with one lane it does not rule
        // out. A group's step size is its first lane's.
        let mut rest = &ends[..];
        for (k, n) in (1..=67).cycle().enumerate() {
            if rest.len() < 4 * n {
                break;
            }
            let h = rest[0][4];
            let group: Vec<[f64; 5]> = if k % 2 == 0 {
                let (g, more) = rest.split_at(n);
                rest = more;
                g.to_vec()
            } else {
                let (pool, more) = rest.split_at(4 * n);
                rest = more;
                let mut g: Vec<[f64; 5]> =
                    pool.iter().copied().filter(|v| super::surely_not_vanishing(v[0], v[1], v[2], v[3], h)).collect();
                g.truncate(n);
                if k % 3 == 0 && !g.is_empty() {
                    let last = g.len() - 1;
                    g[last] = pool[0];
                }
                g
            };
            let n = group.len();
            let col = |j: usize| group.iter().map(|v| v[j]).collect::<Vec<f64>>();
            let (a, b, fa, fb) = (col(0), col(1), col(2), col(3));
            let mut out = vec![true; n];
            let any = super::may_have_extremum_lanes(&a, &b, &fa, &fb, h, &mut out);
            let each: Vec<bool> = (0..n).map(|l| super::may_have_extremum(a[l], b[l], fa[l], fb[l], h)).collect();
            assert_eq!(out, each, "a group of {n}");
            assert_eq!(any, each.iter().any(|&m| m));
            skipped_blocks += (0..n / 8)
                .filter(|k| (8 * k..8 * k + 8).all(|l| super::surely_not_vanishing(a[l], b[l], fa[l], fb[l], h)))
                .count();
        }
        assert!(skipped_blocks > 100, "the skipping path ran {skipped_blocks} times");
    }
}
