//! Embedded explicit Runge-Kutta integration with step-size control and dense
//! output.
//!
//! This module owns states, stages, tolerances and interpolants, and nothing
//! else: it never sees the gun model, its phases or its events. The caller
//! hands it a right-hand side ([`System`]) for every call, so a phase change
//! is a [`Stepper::restart`] with a different function.
//!
//! The stepping loop is written once, over any [`StateVec`]: a fixed-size
//! vector for one case ([`Rk`]), or [`Lanes`] for a group of cases that share
//! some components and step together. A state holds one or more *cases*;
//! the error test is made per case, over that case's own components, and a
//! step is accepted only when every case passes it, so no case of a group is
//! solved less accurately than it would be alone.

pub mod ensemble;
pub mod lanes;
pub mod recip;
pub mod roots;
pub mod tableau;

use nalgebra::SVector;
use thiserror::Error;

pub use lanes::{LaneSystem, Lanes, LineVec, SubsetDense};
pub use roots::PolyBatch;
pub use tableau::{Tableau, DOP853};

/// Tolerances and step limits. Every field has a documented default
/// ([`Settings::default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Relative tolerance per component (default 1e-9).
    pub rtol: f64,
    /// Absolute tolerance per component (default 1e-12).
    pub atol: f64,
    /// Largest step the controller may take (default: unbounded).
    pub h_max: f64,
    /// Give up after this many attempted steps in one run (default 1e6).
    pub max_steps: u64,
    /// Safety factor of the step-size controller (default 0.9).
    pub safety: f64,
    /// Smallest step-size ratio after a step (default 1/3, as `dop853.f`).
    pub fac_min: f64,
    /// Largest step-size ratio after a step (default 6, as `dop853.f`).
    pub fac_max: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            rtol: 1e-9,
            atol: 1e-12,
            h_max: f64::INFINITY,
            max_steps: 1_000_000,
            safety: 0.9,
            fac_min: 1.0 / 3.0,
            fac_max: 6.0,
        }
    }
}

/// Why a solve could not go on. These end one case; they are not panics.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IntegratorError {
    #[error("step size underflow at t = {t:e} s (h = {h:e} s): the tolerances cannot be met")]
    StepSizeUnderflow { t: f64, h: f64 },
    #[error("non-finite state or derivative at t = {t:e} s")]
    NonFinite { t: f64 },
    #[error("more than {max_steps} steps before t = {t:e} s")]
    TooManySteps { t: f64, max_steps: u64 },
}

/// Counters of work done, for benchmarks and evaluation-count bounds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    pub accepted: u64,
    pub rejected: u64,
    pub evaluations: u64,
}

/// A state the stepper can advance: a flat array of components grouped into
/// one or more cases, each with its own error test.
pub trait StateVec: Clone {
    fn as_slice(&self) -> &[f64];
    fn as_mut_slice(&mut self) -> &mut [f64];
    /// Component `i` (`as_slice()[i]`; a state type may index faster).
    #[inline]
    fn at(&self, i: usize) -> f64 {
        self.as_slice()[i]
    }
    /// For every case: `f(Σ (a_i·w_i)², Σ (b_i·w_i)², n)` over the case's own
    /// `n` components, summed in the case's canonical component order, where
    /// `w` holds the reciprocal tolerance scales; returns the largest result
    /// (NaN as soon as one is NaN).
    fn max_over_cases(a: &Self, b: &Self, w: &Self, f: impl FnMut(f64, f64, usize) -> f64) -> f64;

    /// `out = base + scale · Σ w_j k_j`, each component summing its terms in
    /// stage order, skipping zero weights; a state type may
    /// supply a faster loop with the same sums.
    #[inline]
    fn combine(out: &mut Self, base: Option<&[f64]>, ks: &[Self], weights: &[f64], scale: f64) {
        combine_slices(out, base, ks, weights, scale)
    }

    /// Several combinations over the same stages (the step's new state and
    /// its two error combinations; the dense output's rows):
    /// `outs[m] = bases[m] + scales[m] · Σ_j weights[m][j] k_j`, each exactly
    /// as [`StateVec::combine`] makes it alone (the same terms in the same
    /// order, so the same bits); a state type may read each stage once for
    /// all of them.
    #[inline]
    fn combine_n<const M: usize>(
        outs: [&mut Self; M],
        bases: [Option<&[f64]>; M],
        ks: &[Self],
        weights: [&[f64]; M],
        scales: [f64; M],
    ) {
        for ((out, base), (w, scale)) in outs.into_iter().zip(bases).zip(weights.into_iter().zip(scales)) {
            Self::combine(out, base, ks, w, scale);
        }
    }

    /// [`StateVec::max_over_cases`] when `rank` orders the cases as `f`
    /// does (a cheaper monotone surrogate, as a quotient `(num, den)` that a
    /// state type may take with [`recip::recip`]): `f` is then evaluated for
    /// the highest-ranked case only.
    fn max_over_cases_ranked(
        a: &Self,
        b: &Self,
        w: &Self,
        _rank: impl Fn(f64, f64) -> (f64, f64),
        f: impl FnMut(f64, f64, usize) -> f64,
    ) -> f64 {
        Self::max_over_cases(a, b, w, f)
    }
}

impl<const N: usize> StateVec for SVector<f64, N> {
    #[inline]
    fn as_slice(&self) -> &[f64] {
        self.as_slice()
    }

    #[inline]
    fn as_mut_slice(&mut self) -> &mut [f64] {
        self.as_mut_slice()
    }

    /// Fixed-size loops, each component summing its terms in stage order.
    #[inline]
    fn combine(out: &mut Self, base: Option<&[f64]>, ks: &[Self], weights: &[f64], scale: f64) {
        let mut acc = [0.0; N];
        if let Some(b) = base {
            acc.copy_from_slice(b);
        }
        for (kj, &w) in ks.iter().zip(weights) {
            if w != 0.0 {
                let ws = w * scale;
                for c in 0..N {
                    acc[c] += ws * kj[c];
                }
            }
        }
        out.as_mut_slice().copy_from_slice(&acc);
    }

    /// One case: every component, in index order.
    #[inline]
    fn max_over_cases(a: &Self, b: &Self, w: &Self, mut f: impl FnMut(f64, f64, usize) -> f64) -> f64 {
        let (mut sa, mut sb) = (0.0, 0.0);
        for i in 0..N {
            let x = a[i] * w[i];
            let y = b[i] * w[i];
            sa += x * x;
            sb += y * y;
        }
        f(sa, sb, N)
    }
}

/// A right-hand side `dy/dt = f(t, y)`, written into `dy`.
pub trait System<V> {
    fn rhs(&mut self, t: f64, y: &V, dy: &mut V);
}

/// Any closure returning the derivative of a fixed-size state is a system.
impl<const N: usize, F> System<SVector<f64, N>> for F
where
    F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    #[inline]
    fn rhs(&mut self, t: f64, y: &SVector<f64, N>, dy: &mut SVector<f64, N>) {
        *dy = self(t, y);
    }
}

/// The continuous extension over one accepted step `[t0, t0 + h]`.
#[derive(Debug, Clone, Copy)]
pub struct Interpolant<V> {
    pub t0: f64,
    pub h: f64,
    y0: V,
    coef: [V; 7],
    n_coef: usize,
}

impl Interpolant<Lanes> {
    /// Changes the number of lanes of a group interpolant (values unset).
    pub(crate) fn reshape(&mut self, lanes: usize) {
        self.y0.reshape(lanes);
        for c in &mut self.coef {
            c.reshape(lanes);
        }
    }
}

/// The interpolant of a fixed-size state.
pub type Dense<const N: usize> = Interpolant<SVector<f64, N>>;

impl<V: StateVec> Interpolant<V> {
    pub(crate) fn new(template: &V) -> Self {
        Interpolant {
            t0: 0.0,
            h: 0.0,
            y0: template.clone(),
            coef: std::array::from_fn(|_| template.clone()),
            n_coef: 0,
        }
    }

    /// The whole state at `t` (meant for `t` inside the step).
    pub fn eval(&self, t: f64) -> V {
        let mut out = self.y0.clone();
        self.eval_into(t, 0..out.as_slice().len(), out.as_mut_slice());
        out
    }

    /// Components `range` at `t`, into `out` (of the range's length), with
    /// exactly [`Interpolant::component`]'s arithmetic.
    #[inline]
    pub fn eval_into(&self, t: f64, range: std::ops::Range<usize>, out: &mut [f64]) {
        let x = (t - self.t0) / self.h;
        if range.len() <= SMALL {
            // A case's few components: the kernel's arithmetic inline, where
            // its dispatch and slices would cost more than the sums.
            // Component by component, each sum in registers.
            let coef = &self.coef[..self.n_coef];
            for (o, i) in out.iter_mut().zip(range) {
                *o = horner(x, coef.iter().rev().map(|f| f.at(i)), self.y0.at(i));
            }
            return;
        }
        let mut coefs: [&[f64]; 7] = [&[]; 7];
        for (j, f) in self.coef[..self.n_coef].iter().rev().enumerate() {
            coefs[j] = &f.as_slice()[range.clone()];
        }
        eval_kernel(x, &coefs[..self.n_coef], &self.y0.as_slice()[range], out);
    }

    /// Components `range` packed for [`eval_packed`]: per component its
    /// value at the step's start, then its coefficients in evaluation order
    /// (appended to `out`; `1 + n_coef` values a component).
    pub fn pack(&self, range: std::ops::Range<usize>, out: &mut Vec<f64>) {
        for i in range {
            out.push(self.y0.at(i));
            out.extend(self.coef[..self.n_coef].iter().rev().map(|f| f.at(i)));
        }
    }

    /// The number of coefficients a component has.
    pub fn n_coef(&self) -> usize {
        self.n_coef
    }

    /// A state of the interpolant's shape (its value at the step's start).
    pub fn start(&self) -> &V {
        &self.y0
    }

    /// Component `i` as a polynomial of its own, for repeated evaluation
    /// (root finding); gives exactly [`Interpolant::component`]'s values.
    #[inline]
    pub fn poly(&self, i: usize) -> Poly {
        let mut c = [0.0; 7];
        let n = self.n_coef;
        for (c, f) in c.iter_mut().zip(self.coef[..n].iter().rev()) {
            *c = f.at(i);
        }
        Poly { t0: self.t0, h: self.h, y0: self.y0.at(i), c, n }
    }

    /// One component at `t` (the same arithmetic as [`Interpolant::poly`]'s
    /// evaluation and [`Interpolant::eval_into`]).
    #[inline]
    pub fn component(&self, i: usize, t: f64) -> f64 {
        self.poly(i).eval(t)
    }
}

/// One component of an [`Interpolant`] (see [`Interpolant::poly`]).
#[derive(Debug, Clone, Copy)]
pub struct Poly {
    t0: f64,
    h: f64,
    y0: f64,
    /// Coefficients from the highest down.
    c: [f64; 7],
    n: usize,
}

impl Poly {
    /// The value and the derivative in the step coordinate x = (t − t0)/h.
    #[inline]
    fn eval_dx(&self, x: f64) -> (f64, f64) {
        eval_dx(self.n, |j| self.c[j], self.y0, x)
    }

    /// A root in the bracket `[a, b]` (`fa = p(a)`, `fb = p(b)` of opposite
    /// signs, or one of them zero), located to `tol` (in t) by Newton's
    /// method on the polynomial in the step coordinate, safeguarded by
    /// bisection of the shrinking bracket: a few steps where Brent's method
    /// takes ten or more.
    pub fn root(&self, a: f64, fa: f64, b: f64, fb: f64, tol: f64) -> f64 {
        if fa == 0.0 {
            return a;
        }
        if fb == 0.0 {
            return b;
        }
        let xtol = tol / self.h.abs();
        let (mut x, mut neg, mut pos) = root_start(self.t0, self.h, (a, fa), (b, fb));
        for _ in 0..ROOT_ITERATIONS {
            let (f, df) = self.eval_dx(x);
            if f == 0.0 {
                break;
            }
            let done;
            (x, neg, pos, done) = newton_step(x, (f, df), (neg, pos), xtol);
            if done {
                break;
            }
        }
        root_end(self.t0, self.h, x, a, b)
    }

    /// The polynomial minus a constant: its roots are where the component
    /// equals `by`.
    pub fn shifted(&self, by: f64) -> Poly {
        Poly { y0: self.y0 - by, ..*self }
    }

    #[inline]
    pub fn eval(&self, t: f64) -> f64 {
        eval(self.n, |j| self.c[j], self.y0, (t - self.t0) / self.h)
    }
}

/// The value at step coordinate `x` of the interpolant with constant `y0`
/// and coefficients `c(0) … c(n − 1)`, from the highest down: the one
/// arithmetic of every evaluation, of one polynomial ([`Poly`]) or of many
/// at once ([`PolyBatch`]), so both give the same bits.
#[inline(always)]
pub(crate) fn eval(n: usize, c: impl Fn(usize) -> f64, y0: f64, x: f64) -> f64 {
    let mut y = 0.0;
    for j in 0..n {
        y += c(j);
        y *= if j % 2 == 0 { x } else { 1.0 - x };
    }
    y + y0
}

/// [`eval`] and the derivative in `x`, by the same nesting.
#[inline(always)]
pub(crate) fn eval_dx(n: usize, c: impl Fn(usize) -> f64, y0: f64, x: f64) -> (f64, f64) {
    let (mut y, mut dy) = (0.0, 0.0);
    for j in 0..n {
        let (w, dw) = if j % 2 == 0 { (x, 1.0) } else { (1.0 - x, -1.0) };
        let u = y + c(j);
        dy = dy * w + u * dw;
        y = u * w;
    }
    (y + y0, dy)
}

/// Most iterations of [`Poly::root`].
pub(crate) const ROOT_ITERATIONS: usize = 200;

/// Where [`Poly::root`] starts on the bracket `(a, fa)`, `(b, fb)` of the
/// step `[t0, t0 + h]`: the secant point (the midpoint if it falls outside),
/// and the bracket's ends in the step coordinate as `(neg, pos)`, where the
/// polynomial is below and above 0.
#[inline(always)]
pub(crate) fn root_start(t0: f64, h: f64, (a, fa): (f64, f64), (b, fb): (f64, f64)) -> (f64, f64, f64) {
    let (xa, xb) = ((a - t0) / h, (b - t0) / h);
    let (neg, pos) = if fa < 0.0 { (xa, xb) } else { (xb, xa) };
    let mut x = xa - fa * (xb - xa) / (fb - fa);
    if !(x > xa.min(xb) && x < xa.max(xb)) {
        x = 0.5 * (xa + xb);
    }
    (x, neg, pos)
}

/// One iteration of [`Poly::root`] at `x`, where the polynomial and its
/// derivative are `(f, df)` with `f ≠ 0`: the bracket `(neg, pos)` shrunk to
/// `x`, then Newton's step if it stays inside, else bisection. Returns the
/// next iterate, the bracket and whether the search is done (Newton's step
/// or the bracket within `xtol`).
#[inline(always)]
pub(crate) fn newton_step(x: f64, (f, df): (f64, f64), (neg, pos): (f64, f64), xtol: f64) -> (f64, f64, f64, bool) {
    let (neg, pos) = if f < 0.0 { (x, pos) } else { (neg, x) };
    let (lo, hi) = (neg.min(pos), neg.max(pos));
    let step = f / df;
    let newton = x - step;
    let inside = newton >= lo && newton <= hi;
    // Newton left the bracket: bisect it.
    let next = if inside { newton } else { 0.5 * (lo + hi) };
    let done = if inside { step.abs() <= xtol } else { hi - lo <= xtol };
    (next, neg, pos, done)
}

/// The root at step coordinate `x`, as a time within the bracket `[a, b]`
/// whatever the rounding of `t0 + x h`.
#[inline(always)]
pub(crate) fn root_end(t0: f64, h: f64, x: f64, a: f64, b: f64) -> f64 {
    (t0 + x * h).clamp(a.min(b), a.max(b))
}

/// Components evaluated inline by [`Interpolant::eval_into`] (a case's
/// state); more go through [`eval_kernel`].
const SMALL: usize = 8;

/// One component of an interpolant at step coordinate `x`: its
/// coefficients `c` in evaluation order, then its start value, by
/// [`eval_kernel`]'s arithmetic.
#[inline(always)]
fn horner(x: f64, c: impl Iterator<Item = f64>, y0: f64) -> f64 {
    let xm = 1.0 - x;
    let mut acc = 0.0;
    for (j, c) in c.enumerate() {
        acc = (acc + c) * if j % 2 == 0 { x } else { xm };
    }
    acc + y0
}

/// The components of a step `[t0, t0 + h]` packed by [`Interpolant::pack`]
/// (`n_coef` coefficients each) at `t`, into `out` (one a component), with
/// [`Interpolant::eval_into`]'s arithmetic: the same bits.
#[inline]
pub fn eval_packed(t0: f64, h: f64, n_coef: usize, packed: &[f64], t: f64, out: &mut [f64]) {
    let x = (t - t0) / h;
    for (o, c) in out.iter_mut().zip(packed.chunks_exact(1 + n_coef)) {
        *o = horner(x, c[1..].iter().copied(), c[0]);
    }
}

/// The vector kernel of [`Interpolant::eval_into`] (see [`combine_kernel`]).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn eval_kernel(x: f64, coefs: &[&[f64]], y0: &[f64], out: &mut [f64]) {
    let n = out.len();
    let xm = 1.0 - x;
    let y0 = &y0[..n];
    out.fill(0.0);
    for (j, c) in coefs.iter().enumerate() {
        let w = if j % 2 == 0 { x } else { xm };
        let c = &c[..n];
        for i in 0..n {
            out[i] = (out[i] + c[i]) * w;
        }
    }
    for i in 0..n {
        out[i] += y0[i];
    }
}

pub(crate) const MAX_STAGES: usize = 16;

/// An adaptive explicit Runge-Kutta integrator driven one step at a time.
///
/// `k` holds the stages of the last accepted step until the next step starts,
/// because dense output and [`Stepper::redo_to`] need them; the FSAL
/// derivative at the new point moves into `k[0]` only when the next step
/// begins.
pub struct Stepper<V: StateVec> {
    tab: &'static Tableau,
    settings: Settings,
    t: f64,
    y: V,
    t_old: f64,
    y_old: V,
    h_last: f64,
    /// Step size proposed for the next step (0 until the first start).
    h_next: f64,
    k: [V; MAX_STAGES],
    /// Scratch: stage arguments, then the new state of a step.
    yi: V,
    /// Scratch: reciprocal tolerance scales and the two error combinations.
    wk: V,
    r5: V,
    r3: V,
    /// `k[s-1]` is `f(t, y)` and must become `k[0]` before the next step.
    fsal_pending: bool,
    dense: Interpolant<V>,
    dense_valid: bool,
    stats: Stats,
}

/// The stepper of one case with an `N`-component state.
pub type Rk<const N: usize> = Stepper<SVector<f64, N>>;

impl<const N: usize> Stepper<SVector<f64, N>> {
    pub fn new(tab: &'static Tableau, settings: Settings) -> Self {
        Stepper::with_template(tab, settings, &SVector::zeros())
    }
}

/// `out = base + scale · Σ w_j k_j`, skipping zero weights: the inner loop of
/// every stage, error estimate and interpolant. Each component sums its
/// terms in stage order, whatever the state's layout; blocks of components
/// are accumulated in registers, one pass over each stage.
#[inline]
fn combine<V: StateVec>(out: &mut V, base: Option<&[f64]>, ks: &[V], weights: &[f64], scale: f64) {
    V::combine(out, base, ks, weights, scale)
}

/// [`combine`] over the flat arrays of any state.
#[inline]
fn combine_slices<V: StateVec>(out: &mut V, base: Option<&[f64]>, ks: &[V], weights: &[f64], scale: f64) {
    let o = out.as_mut_slice();
    // Only the slots written are read: no need to fill the others first
    // (this runs for every stage of every step).
    let mut terms = [const { std::mem::MaybeUninit::<(f64, &[f64])>::uninit() }; MAX_STAGES];
    let mut n = 0;
    for (kj, &w) in ks.iter().zip(weights) {
        if w != 0.0 {
            terms[n].write((w * scale, kj.as_slice()));
            n += 1;
        }
    }
    // SAFETY: slots 0 .. n were written just above.
    let terms = unsafe { std::slice::from_raw_parts(terms.as_ptr().cast::<(f64, &[f64])>(), n) };
    combine_kernel(o, base, terms);
}

/// The vector kernel of [`combine`] (a group's states), compiled for
/// AVX-512 and AVX2+FMA besides the baseline and chosen at run time. Each
/// term is one fused multiply-add (`mul_add`: in hardware where the target
/// has FMA, libm's correctly rounded `fma` in the baseline) and no other
/// contraction is allowed in Rust, so every version gives the same bits.
/// (The single case's fixed-size loop multiplies and adds: its combinations
/// agree with a group of one's to rounding, not to the bit.)
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn combine_kernel(o: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])]) {
    // Wide blocks for the bulk, narrow ones for the rest (small subsets of a
    // group are mostly rest), then single components.
    let mut i = combine_blocks::<32>(o, base, terms, 0);
    i = combine_blocks::<8>(o, base, terms, i);
    for c in i..o.len() {
        let mut acc = base.map_or(0.0, |b| b[c]);
        for &(w, k) in terms {
            acc = w.mul_add(k[c], acc);
        }
        o[c] = acc;
    }
}

/// [`combine_kernel`] over whole blocks of `B` components from `i`, each
/// accumulated in registers; returns where the blocks end.
#[inline(always)]
fn combine_blocks<const B: usize>(o: &mut [f64], base: Option<&[f64]>, terms: &[(f64, &[f64])], mut i: usize) -> usize {
    let len = o.len();
    while i + B <= len {
        let mut acc = [0.0; B];
        if let Some(b) = base {
            acc.copy_from_slice(&b[i..i + B]);
        }
        for &(w, k) in terms {
            let k = &k[i..i + B];
            for j in 0..B {
                acc[j] = w.mul_add(k[j], acc[j]);
            }
        }
        o[i..i + B].copy_from_slice(&acc);
        i += B;
    }
    i
}

/// [`StateVec::combine_n`] over the flat arrays of any state, reading each
/// stage once: what [`combine_slices`] gives each output alone, to the bit
/// (each output's nonzero terms, scaled as there, fused in stage order).
pub(crate) fn combine_n_slices<V: StateVec, const M: usize>(
    outs: [&mut V; M],
    bases: [Option<&[f64]>; M],
    ks: &[V],
    weights: [&[f64]; M],
    scales: [f64; M],
) {
    let mut terms = [const { std::mem::MaybeUninit::<(&[f64], [f64; M])>::uninit() }; MAX_STAGES];
    let mut n = 0;
    for (j, kj) in ks.iter().enumerate() {
        let w: [f64; M] = std::array::from_fn(|m| weights[m].get(j).map_or(0.0, |&w| w));
        if w.iter().any(|&w| w != 0.0) {
            terms[n].write((kj.as_slice(), std::array::from_fn(|m| if w[m] != 0.0 { w[m] * scales[m] } else { 0.0 })));
            n += 1;
        }
    }
    // SAFETY: slots 0 .. n were written just above.
    let terms = unsafe { std::slice::from_raw_parts(terms.as_ptr().cast::<(&[f64], [f64; M])>(), n) };
    combine_n_kernel(outs.map(|o| o.as_mut_slice()), bases, terms);
}

/// The vector kernel of [`combine_n_slices`] (as [`combine_kernel`], `M`
/// sums per value; a zero weight is a term skipped, as there: fusing it
/// would turn a −0 sum into +0 and a 0·∞ into NaN). [`combine_kernel`]
/// stays apart for one output: without this kernel's test of each weight
/// it takes 4 % fewer instructions in all (`cg20k`).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn combine_n_kernel<const M: usize>(mut o: [&mut [f64]; M], base: [Option<&[f64]>; M], terms: &[(&[f64], [f64; M])]) {
    let len = o[0].len();
    assert!(o.iter().all(|x| x.len() == len), "the outputs have one length");
    // Blocks as in `combine_kernel`.
    let mut i = combine_n_blocks::<32, M>(&mut o, base, terms, 0);
    i = combine_n_blocks::<8, M>(&mut o, base, terms, i);
    for c in i..len {
        for m in 0..M {
            let mut acc = base[m].map_or(0.0, |b| b[c]);
            for &(k, w) in terms {
                if w[m] != 0.0 {
                    acc = w[m].mul_add(k[c], acc);
                }
            }
            o[m][c] = acc;
        }
    }
}

/// [`combine_n_kernel`] over whole blocks of `B` values from `i`; returns
/// where the blocks end. Block by block, one output after the other: the
/// block's stage values come from the cache the first output read them
/// into.
#[inline(always)]
fn combine_n_blocks<const B: usize, const M: usize>(
    o: &mut [&mut [f64]; M],
    base: [Option<&[f64]>; M],
    terms: &[(&[f64], [f64; M])],
    mut i: usize,
) -> usize {
    let len = o[0].len();
    while i + B <= len {
        for m in 0..M {
            let mut acc = [0.0; B];
            if let Some(b) = base[m] {
                acc.copy_from_slice(&b[i..i + B]);
            }
            for &(k, w) in terms {
                let w = w[m];
                if w != 0.0 {
                    let k = &k[i..i + B];
                    for j in 0..B {
                        acc[j] = w.mul_add(k[j], acc[j]);
                    }
                }
            }
            o[m][i..i + B].copy_from_slice(&acc);
        }
        i += B;
    }
    i
}

/// Like [`combine`] from a zero base.
#[inline]
fn combine0<V: StateVec>(out: &mut V, ks: &[V], weights: &[f64], scale: f64) {
    combine(out, None, ks, weights, scale)
}

impl<V: StateVec> Stepper<V> {
    /// A stepper for states shaped like `template` (its values are unused).
    pub fn with_template(tab: &'static Tableau, settings: Settings, template: &V) -> Self {
        assert!(tab.stages() + tab.dense.extra_c.len() <= MAX_STAGES);
        Stepper {
            tab,
            settings,
            t: 0.0,
            y: template.clone(),
            t_old: 0.0,
            y_old: template.clone(),
            h_last: 0.0,
            h_next: 0.0,
            k: std::array::from_fn(|_| template.clone()),
            yi: template.clone(),
            wk: template.clone(),
            r5: template.clone(),
            r3: template.clone(),
            fsal_pending: false,
            dense: Interpolant::new(template),
            dense_valid: false,
            stats: Stats::default(),
        }
    }

    pub fn t(&self) -> f64 {
        self.t
    }

    pub fn y(&self) -> &V {
        &self.y
    }

    /// `f(t, y)` at the current point.
    pub fn f(&self) -> &V {
        if self.fsal_pending {
            &self.k[self.tab.stages() - 1]
        } else {
            &self.k[0]
        }
    }

    /// Start of the last accepted step, its state and its derivative there.
    pub fn t_old(&self) -> f64 {
        self.t_old
    }

    pub fn y_old(&self) -> &V {
        &self.y_old
    }

    pub fn f_old(&self) -> &V {
        &self.k[0]
    }

    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// (Re)starts at `(t, y)` with right-hand side `f`, as after a phase
    /// change. The last step size is kept as the first guess; on the first
    /// start the initial step is chosen by Hairer's `hinit`, bounded by the
    /// distance to `t_bound`.
    pub fn restart<F: System<V>>(&mut self, f: &mut F, t: f64, y: V, t_bound: f64) -> Result<(), IntegratorError> {
        self.t = t;
        self.y = y;
        self.t_old = t;
        self.y_old.clone_from(&self.y);
        self.dense_valid = false;
        self.fsal_pending = false;
        f.rhs(t, &self.y, &mut self.k[0]);
        self.stats.evaluations += 1;
        if !finite(self.k[0].as_slice()) || !finite(self.y.as_slice()) {
            return Err(IntegratorError::NonFinite { t });
        }
        if self.h_next <= 0.0 {
            self.h_next = self.initial_step(f, t_bound);
        }
        Ok(())
    }

    /// `wk = 1 / (atol + rtol · max(|a|, |b|))`, componentwise: the error
    /// test's reciprocal scales, so the norms multiply where they divided.
    fn weights_into(wk: &mut V, a: &[f64], b: &[f64], atol: f64, rtol: f64) {
        weight_kernel(wk.as_mut_slice(), a, b, atol, rtol)
    }

    /// Hairer's starting-step heuristic, exactly as `HINIT` in `dop853.f`
    /// (sums of squares over the case's components, not means; the scales
    /// from |y0| alone), per case; a state of several cases starts with the
    /// smallest.
    fn initial_step<F: System<V>>(&mut self, f: &mut F, t_bound: f64) -> f64 {
        let st = self.settings;
        let span = (t_bound - self.t).abs();
        Self::weights_into(&mut self.wk, self.y.as_slice(), self.y.as_slice(), st.atol, st.rtol);
        let first = |dnf: f64, dny: f64, _n: usize| {
            let h = if dnf <= 1e-10 || dny <= 1e-10 { 1e-6 } else { (dny / dnf).sqrt() * 0.01 };
            -h.min(st.h_max).min(span)
        };
        let h = -V::max_over_cases(&self.k[0], &self.y, &self.wk, first);
        let (k0, rest) = self.k.split_at_mut(1);
        combine(&mut self.yi, Some(self.y.as_slice()), k0, &[1.0], h);
        f.rhs(self.t + h, &self.yi, &mut rest[0]);
        self.stats.evaluations += 1;
        for ((d, a), b) in self.r5.as_mut_slice().iter_mut().zip(rest[0].as_slice()).zip(k0[0].as_slice()) {
            *d = a - b;
        }
        let order = self.tab.order as f64;
        let second = |der2: f64, dnf: f64, _n: usize| {
            let der2 = der2.sqrt() / h;
            let der12 = der2.abs().max(dnf.sqrt());
            let h1 = if der12 <= 1e-15 { (h * 1e-3).max(1e-6) } else { (0.01 / der12).powf(1.0 / order) };
            -(100.0 * h).min(h1).min(st.h_max).min(span)
        };
        -V::max_over_cases(&self.r5, &self.k[0], &self.wk, second)
    }

    /// Computes the stages of a step of size `h` from `(t, y)` into `k`,
    /// leaving the new state in `yi`. `k[0]` must hold `f(t, y)`. The last
    /// (FSAL) stage is evaluated at the new state, so `k[s-1] = f(t + h, y_new)`.
    /// The error test's two combinations (`r5`, `r3`) are made with the new
    /// state, in one pass over the stages they share with it.
    fn stages<F: System<V>>(&mut self, f: &mut F, h: f64) {
        let tab = self.tab;
        let last = tab.stages() - 1;
        for i in 1..tab.stages() {
            let (done, rest) = self.k.split_at_mut(i);
            match tab.error {
                tableau::ErrorEstimate::Dop853 { e5, e3 } if i == last => V::combine_n(
                    [&mut self.yi, &mut self.r5, &mut self.r3],
                    [Some(self.y.as_slice()), None, None],
                    done,
                    [tab.a[i], e5, e3],
                    [h, 1.0, 1.0],
                ),
                _ => combine(&mut self.yi, Some(self.y.as_slice()), done, tab.a[i], h),
            }
            f.rhs(self.t + tab.c[i] * h, &self.yi, &mut rest[0]);
        }
        self.stats.evaluations += tab.stages() as u64 - 1;
    }

    /// The error norm of the step just computed (new state in `yi`, the
    /// error combinations in `r5`, `r3`, as [`Stepper::stages`] leaves them):
    /// the largest over the cases of the state.
    fn error_norm(&mut self, h: f64) -> f64 {
        let st = self.settings;
        Self::weights_into(&mut self.wk, self.y.as_slice(), self.yi.as_slice(), st.atol, st.rtol);
        match self.tab.error {
            tableau::ErrorEstimate::Dop853 { .. } => {
                // err² ∝ err5² / deno: the same order without a root.
                let rank = |err5: f64, err3: f64| (err5 * err5, dop853_denominator(err5, err3));
                V::max_over_cases_ranked(&self.r5, &self.r3, &self.wk, rank, |err5, err3, n| {
                    dop853_norm(h, err5, err3, n)
                })
            }
        }
    }

    fn take_fsal(&mut self) {
        if self.fsal_pending {
            // k[s-1] is overwritten by the next step before it is read.
            self.k.swap(0, self.tab.stages() - 1);
            self.fsal_pending = false;
        }
    }

    /// Takes one accepted step, never past `t_stop` (landing on it exactly
    /// when it is within reach). Returns the new time.
    pub fn step<F: System<V>>(&mut self, f: &mut F, t_stop: f64) -> Result<f64, IntegratorError> {
        self.take_fsal();
        let st = self.settings;
        let expo_inv = self.tab.error_order + 1;
        let mut h = self.h_next.min(st.h_max);
        let mut rejected_before = false;
        let mut nonfinite = false;
        loop {
            let landing;
            (h, landing) = attempt(&st, self.stats, (self.t, h, t_stop), nonfinite)?;
            self.stages(f, h);
            let err = self.error_norm(h);
            if !err.is_finite() || !finite(self.yi.as_slice()) {
                self.stats.rejected += 1;
                rejected_before = true;
                nonfinite = true;
                h *= 0.25;
                continue;
            }
            let fac = step_factor(&st, err, expo_inv);
            if err <= 1.0 {
                self.stats.accepted += 1;
                self.t_old = self.t;
                std::mem::swap(&mut self.y_old, &mut self.y);
                std::mem::swap(&mut self.y, &mut self.yi);
                self.t = if landing { t_stop } else { self.t + h };
                self.h_last = h;
                self.h_next = next_step(h, fac, rejected_before);
                self.fsal_pending = true;
                self.dense_valid = false;
                return Ok(self.t);
            }
            self.stats.rejected += 1;
            rejected_before = true;
            h *= fac.min(1.0);
        }
    }

    /// Redoes the last accepted step from its start so that it ends exactly at
    /// `t_new` inside it, e.g. at a located event, so the state there has the
    /// full order of the method rather than that of the interpolant.
    pub fn redo_to<F: System<V>>(&mut self, f: &mut F, t_new: f64) -> Result<(), IntegratorError> {
        debug_assert!(self.fsal_pending, "redo_to must follow an accepted step");
        let h = t_new - self.t_old;
        self.t = self.t_old;
        self.y.clone_from(&self.y_old);
        self.stages(f, h);
        if !finite(self.yi.as_slice()) {
            return Err(IntegratorError::NonFinite { t: self.t });
        }
        self.t = t_new;
        std::mem::swap(&mut self.y, &mut self.yi);
        self.h_last = h;
        self.dense_valid = false;
        Ok(())
    }

    /// Dense output over the last accepted step, computing the extra stages on
    /// first use.
    pub fn dense<F: System<V>>(&mut self, f: &mut F) -> &Interpolant<V> {
        self.prepare_dense(f);
        &self.dense
    }

    /// The dense output prepared by [`Stepper::prepare_dense`] (or
    /// [`Stepper::dense`]) for the last accepted step; borrowing it leaves
    /// the step's ends readable at the same time.
    pub fn interpolant(&self) -> &Interpolant<V> {
        debug_assert!(self.dense_valid, "prepare_dense must come first");
        &self.dense
    }

    /// Computes the dense output of the last accepted step, if not done yet.
    pub fn prepare_dense<F: System<V>>(&mut self, f: &mut F) {
        if !self.dense_valid {
            let step = LastStep { tab: self.tab, t_old: self.t_old, h: self.h_last };
            step.build_dense(&mut self.k, &self.y_old, &self.y, &mut self.yi, &mut self.dense, f);
            self.stats.evaluations += self.tab.dense.extra_c.len() as u64;
            self.dense_valid = true;
        }
    }

    /// The last accepted step as the dense output needs it: its stages (the
    /// extra dense-output stages after the main ones), start, end state.
    pub(crate) fn last_step(&self) -> (LastStep, &[V; MAX_STAGES], &V, &V) {
        (LastStep { tab: self.tab, t_old: self.t_old, h: self.h_last }, &self.k, &self.y_old, &self.y)
    }

    /// Integrates with a fixed step `h` from `(t0, y0)` to `t1`, without error
    /// control: for convergence-order studies of the tableau itself.
    pub fn fixed_steps<F: System<V>>(&mut self, f: &mut F, t0: f64, y0: V, t1: f64, n: usize) -> V {
        let h = (t1 - t0) / n as f64;
        self.t = t0;
        self.y = y0;
        self.fsal_pending = false;
        f.rhs(t0, &self.y, &mut self.k[0]);
        self.stats.evaluations += 1;
        for i in 0..n {
            self.take_fsal();
            self.stages(f, h);
            self.t_old = self.t;
            std::mem::swap(&mut self.y_old, &mut self.y);
            std::mem::swap(&mut self.y, &mut self.yi);
            self.t = t0 + (i + 1) as f64 * h;
            self.h_last = h;
            self.fsal_pending = true;
            self.dense_valid = false;
        }
        self.y.clone()
    }
}

/// Where the dense output of a step comes from.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LastStep {
    pub tab: &'static Tableau,
    pub t_old: f64,
    pub h: f64,
}

impl LastStep {
    /// Evaluates the extra stages into `k[s..]` (the main stages `k[..s]`
    /// filled) and writes the continuous extension into `dense`: the one
    /// construction of dense output, whatever the state.
    pub(crate) fn build_dense<V: StateVec, F: System<V>>(
        &self,
        k: &mut [V],
        y_old: &V,
        y: &V,
        yi: &mut V,
        dense: &mut Interpolant<V>,
        f: &mut F,
    ) {
        let tab = self.tab;
        let s = tab.stages();
        let h = self.h;
        for (e, (&c, row)) in tab.dense.extra_c.iter().zip(tab.dense.extra_a).enumerate() {
            let (done, rest) = k.split_at_mut(s + e);
            combine(yi, Some(y_old.as_slice()), done, row, h);
            f.rhs(self.t_old + c * h, yi, &mut rest[0]);
        }
        let (ys, yos, k0, ks) = (y.as_slice(), y_old.as_slice(), k[0].as_slice(), k[s - 1].as_slice());
        {
            let [c0, c1, c2, ..] = &mut dense.coef;
            let (c0, c1, c2) = (c0.as_mut_slice(), c1.as_mut_slice(), c2.as_mut_slice());
            for i in 0..ys.len() {
                let dy = ys[i] - yos[i];
                c0[i] = dy;
                c1[i] = k0[i] * h - dy;
                c2[i] = dy * 2.0 - (k0[i] + ks[i]) * h;
            }
        }
        match tab.dense.d {
            // DOP853's four rows over the same stages, in one pass.
            [d0, d1, d2, d3] => {
                let [_, _, _, c3, c4, c5, c6] = &mut dense.coef;
                V::combine_n([c3, c4, c5, c6], [None; 4], k, [d0, d1, d2, d3], [h; 4]);
            }
            rows => {
                for (i, row) in rows.iter().enumerate() {
                    combine0(&mut dense.coef[3 + i], k, row, h);
                }
            }
        }
        dense.n_coef = tab.dense_coefficients();
        dense.t0 = self.t_old;
        dense.h = h;
        dense.y0.clone_from(y_old);
    }
}

/// The step an attempt from `t` towards `t_stop` takes, from the planned
/// `h`, and whether it lands on `t_stop` (rather than leave a sliver of a
/// step before it); an error past the step limit or where the step cannot
/// advance (`nonfinite`: because earlier attempts were not finite). The
/// one rule of every stepper, fixed-size or lanes.
#[inline(always)]
pub(crate) fn attempt(
    st: &Settings,
    stats: Stats,
    (t, h, t_stop): (f64, f64, f64),
    nonfinite: bool,
) -> Result<(f64, bool), IntegratorError> {
    if stats.accepted + stats.rejected >= st.max_steps {
        return Err(IntegratorError::TooManySteps { t, max_steps: st.max_steps });
    }
    let remaining = t_stop - t;
    let landing = h * 1.01 >= remaining;
    let h = if landing { remaining } else { h };
    if !(h > 0.0) || t + h == t {
        return Err(if nonfinite {
            IntegratorError::NonFinite { t }
        } else {
            IntegratorError::StepSizeUnderflow { t, h }
        });
    }
    Ok((h, landing))
}

/// The denominator of Hairer's DOP853 error norm, `err5 + 0.01·err3` (1
/// where it is not positive).
#[inline(always)]
pub(crate) fn dop853_denominator(err5: f64, err3: f64) -> f64 {
    let d = err5 + 0.01 * err3;
    if d <= 0.0 {
        1.0
    } else {
        d
    }
}

/// Hairer's DOP853 error norm of a step `h` from the sums of squares
/// `err5`, `err3` of the scaled error combinations over `n` components.
#[inline(always)]
pub(crate) fn dop853_norm(h: f64, err5: f64, err3: f64, n: usize) -> f64 {
    h.abs() * err5 * (1.0 / (n as f64 * dop853_denominator(err5, err3))).sqrt()
}

/// The step-size factor after an error `err`: `safety / err^(1/expo_inv)`
/// clamped, the largest for a zero error.
#[inline(always)]
pub(crate) fn step_factor(st: &Settings, err: f64, expo_inv: u32) -> f64 {
    if err == 0.0 {
        st.fac_max
    } else {
        (st.safety / root(err, expo_inv)).clamp(st.fac_min, st.fac_max)
    }
}

/// The next step planned after an accepted step `h` with factor `fac`:
/// never one that grows right after a rejection.
#[inline(always)]
pub(crate) fn next_step(h: f64, fac: f64, rejected_before: bool) -> f64 {
    if rejected_before {
        h * fac.min(1.0)
    } else {
        h * fac
    }
}

/// `x^(1/n)`; by square roots when n is a power of two (8 for DOP853),
/// which is several times cheaper than `powf` on every step.
#[inline(always)]
fn root(x: f64, n: u32) -> f64 {
    if n.is_power_of_two() {
        let mut r = x;
        for _ in 0..n.trailing_zeros() {
            r = r.sqrt();
        }
        r
    } else {
        x.powf(1.0 / n as f64)
    }
}

/// `wk = 1 / (atol + rtol · max(|a|, |b|))`, componentwise, the reciprocal
/// by [`recip::recip`] (every step an IEEE operation, so every version gives
/// the same bits): [`recip::recip_fast`] for every component in one
/// vectorised pass, then the rare ones outside its range again.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn weight_kernel(wk: &mut [f64], a: &[f64], b: &[f64], atol: f64, rtol: f64) {
    let mut ok = true;
    for ((w, p), q) in wk.iter_mut().zip(a).zip(b) {
        let s = atol + rtol * p.abs().max(q.abs());
        ok &= recip::fast_ok(s);
        *w = recip::recip_fast(s);
    }
    if !ok {
        for ((w, p), q) in wk.iter_mut().zip(a).zip(b) {
            *w = recip::recip(atol + rtol * p.abs().max(q.abs()));
        }
    }
}

/// Whether every component is finite (a plain fold, so it vectorises; a
/// group's state is checked at every step).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn finite(v: &[f64]) -> bool {
    v.iter().fold(true, |ok, x| ok & x.is_finite())
}
