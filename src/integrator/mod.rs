//! Embedded explicit Runge-Kutta integration with step-size control and dense
//! output.
//!
//! This module owns states, stages, tolerances and interpolants, and nothing
//! else: it never sees the gun model, its phases or its events. The caller
//! hands it a right-hand side `f(t, y)` for every call, so a phase change is a
//! [`Rk::restart`] with a different function.

pub mod roots;
pub mod tableau;

use nalgebra::SVector;
use thiserror::Error;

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

/// The continuous extension over one accepted step `[t0, t0 + h]`.
#[derive(Debug, Clone, Copy)]
pub struct Dense<const N: usize> {
    pub t0: f64,
    pub h: f64,
    y0: SVector<f64, N>,
    coef: [SVector<f64, N>; 7],
    n_coef: usize,
}

impl<const N: usize> Dense<N> {
    /// The whole state at `t` (meant for `t` inside the step).
    pub fn eval(&self, t: f64) -> SVector<f64, N> {
        let x = (t - self.t0) / self.h;
        let mut y = SVector::<f64, N>::zeros();
        for (i, f) in self.coef[..self.n_coef].iter().rev().enumerate() {
            y += f;
            y *= if i % 2 == 0 { x } else { 1.0 - x };
        }
        y + self.y0
    }

    /// One component at `t`: what root finders call, a few flops.
    pub fn component(&self, i: usize, t: f64) -> f64 {
        let x = (t - self.t0) / self.h;
        let mut y = 0.0;
        for (j, f) in self.coef[..self.n_coef].iter().rev().enumerate() {
            y += f[i];
            y *= if j % 2 == 0 { x } else { 1.0 - x };
        }
        y + self.y0[i]
    }
}

const MAX_STAGES: usize = 16;

/// An adaptive explicit Runge-Kutta integrator driven one step at a time.
///
/// `k` holds the stages of the last accepted step until the next step starts,
/// because dense output and [`Rk::redo_to`] need them; the FSAL derivative at
/// the new point moves into `k[0]` only when the next step begins.
pub struct Rk<const N: usize> {
    tab: &'static Tableau,
    settings: Settings,
    t: f64,
    y: SVector<f64, N>,
    t_old: f64,
    y_old: SVector<f64, N>,
    h_last: f64,
    /// Step size proposed for the next step (0 until the first start).
    h_next: f64,
    k: [SVector<f64, N>; MAX_STAGES],
    /// `k[s-1]` is `f(t, y)` and must become `k[0]` before the next step.
    fsal_pending: bool,
    dense: Option<Dense<N>>,
    stats: Stats,
}

impl<const N: usize> Rk<N> {
    pub fn new(tab: &'static Tableau, settings: Settings) -> Self {
        assert!(tab.stages() + tab.dense.extra_c.len() <= MAX_STAGES);
        Rk {
            tab,
            settings,
            t: 0.0,
            y: SVector::zeros(),
            t_old: 0.0,
            y_old: SVector::zeros(),
            h_last: 0.0,
            h_next: 0.0,
            k: [SVector::zeros(); MAX_STAGES],
            fsal_pending: false,
            dense: None,
            stats: Stats::default(),
        }
    }

    pub fn t(&self) -> f64 {
        self.t
    }

    pub fn y(&self) -> &SVector<f64, N> {
        &self.y
    }

    /// `f(t, y)` at the current point.
    pub fn f(&self) -> &SVector<f64, N> {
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

    pub fn y_old(&self) -> &SVector<f64, N> {
        &self.y_old
    }

    pub fn f_old(&self) -> &SVector<f64, N> {
        &self.k[0]
    }

    pub fn stats(&self) -> Stats {
        self.stats
    }

    fn eval<F>(&mut self, f: &mut F, t: f64, y: &SVector<f64, N>) -> SVector<f64, N>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        self.stats.evaluations += 1;
        f(t, y)
    }

    /// (Re)starts at `(t, y)` with right-hand side `f`, as after a phase
    /// change. The last step size is kept as the first guess; on the first
    /// start the initial step is chosen by Hairer's `hinit`, bounded by the
    /// distance to `t_bound`.
    pub fn restart<F>(&mut self, f: &mut F, t: f64, y: SVector<f64, N>, t_bound: f64) -> Result<(), IntegratorError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        self.t = t;
        self.y = y;
        self.t_old = t;
        self.y_old = y;
        self.dense = None;
        self.fsal_pending = false;
        self.k[0] = self.eval(f, t, &y);
        if !finite(&self.k[0]) || !finite(&y) {
            return Err(IntegratorError::NonFinite { t });
        }
        if self.h_next <= 0.0 {
            self.h_next = self.initial_step(f, t_bound);
        }
        Ok(())
    }

    fn scale(&self, a: &SVector<f64, N>, b: &SVector<f64, N>) -> SVector<f64, N> {
        let (atol, rtol) = (self.settings.atol, self.settings.rtol);
        a.zip_map(b, |p, q| atol + rtol * p.abs().max(q.abs()))
    }

    /// Hairer's starting-step heuristic (`hinit` in `dop853.f`).
    fn initial_step<F>(&mut self, f: &mut F, t_bound: f64) -> f64
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        let span = (t_bound - self.t).abs();
        let sk = self.scale(&self.y, &self.y);
        let f0 = self.k[0];
        let n = N as f64;
        let dnf = (f0.component_div(&sk).norm_squared() / n).sqrt();
        let dny = (self.y.component_div(&sk).norm_squared() / n).sqrt();
        let mut h = if dnf <= 1e-10 || dny <= 1e-10 { 1e-6 } else { 0.01 * dny / dnf };
        h = h.min(self.settings.h_max).min(span);
        let y1 = self.y + f0 * h;
        let f1 = self.eval(f, self.t + h, &y1);
        let der2 = ((f1 - f0).component_div(&sk).norm_squared() / n).sqrt() / h;
        let der12 = der2.abs().max(dnf);
        let h1 = if der12 <= 1e-15 { (h * 1e-3).max(1e-6) } else { (0.01 / der12).powf(1.0 / self.tab.order as f64) };
        (100.0 * h).min(h1).min(self.settings.h_max).min(span)
    }

    /// Computes the stages of a step of size `h` from `(t, y)` into `k` and
    /// returns the new state. `k[0]` must hold `f(t, y)`. The last (FSAL)
    /// stage is evaluated at the new state, so `k[s-1] = f(t + h, y_new)`.
    fn stages<F>(&mut self, f: &mut F, h: f64) -> SVector<f64, N>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        let tab = self.tab;
        let (t, y) = (self.t, self.y);
        let mut yi = y;
        for i in 1..tab.stages() {
            yi = self.combine(&y, tab.a[i], h);
            self.k[i] = self.eval(f, t + tab.c[i] * h, &yi);
        }
        yi
    }

    /// `base + scale · Σ w_j k_j`, skipping zero weights: the inner loop of
    /// every stage, error estimate and interpolant.
    #[inline]
    fn combine(&self, base: &SVector<f64, N>, weights: &[f64], scale: f64) -> SVector<f64, N> {
        let mut out = *base;
        for (kj, &w) in self.k.iter().zip(weights) {
            if w != 0.0 {
                let ws = w * scale;
                for c in 0..N {
                    out[c] += ws * kj[c];
                }
            }
        }
        out
    }

    fn error_norm(&self, h: f64, y_new: &SVector<f64, N>) -> f64 {
        let sk = self.scale(&self.y, y_new);
        match self.tab.error {
            tableau::ErrorEstimate::Dop853 { e5, e3 } => {
                let zero = SVector::<f64, N>::zeros();
                let r5 = self.combine(&zero, e5, 1.0);
                let r3 = self.combine(&zero, e3, 1.0);
                let err5 = r5.component_div(&sk).norm_squared();
                let err3 = r3.component_div(&sk).norm_squared();
                let mut deno = err5 + 0.01 * err3;
                if deno <= 0.0 {
                    deno = 1.0;
                }
                h.abs() * err5 * (1.0 / (N as f64 * deno)).sqrt()
            }
        }
    }

    fn take_fsal(&mut self) {
        if self.fsal_pending {
            self.k[0] = self.k[self.tab.stages() - 1];
            self.fsal_pending = false;
        }
    }

    /// Takes one accepted step, never past `t_stop` (landing on it exactly
    /// when it is within reach). Returns the new time.
    pub fn step<F>(&mut self, f: &mut F, t_stop: f64) -> Result<f64, IntegratorError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        self.take_fsal();
        let st = self.settings;
        let expo_inv = self.tab.error_order + 1;
        let mut h = self.h_next.min(st.h_max);
        let mut rejected_before = false;
        let mut nonfinite = false;
        loop {
            if self.stats.accepted + self.stats.rejected >= st.max_steps {
                return Err(IntegratorError::TooManySteps { t: self.t, max_steps: st.max_steps });
            }
            let remaining = t_stop - self.t;
            // Land on t_stop rather than leave a sliver of a step before it.
            let landing = h * 1.01 >= remaining;
            if landing {
                h = remaining;
            }
            if !(h > 0.0) || self.t + h == self.t {
                return Err(if nonfinite {
                    IntegratorError::NonFinite { t: self.t }
                } else {
                    IntegratorError::StepSizeUnderflow { t: self.t, h }
                });
            }
            let y_new = self.stages(f, h);
            let err = self.error_norm(h, &y_new);
            if !err.is_finite() || !finite(&y_new) {
                self.stats.rejected += 1;
                rejected_before = true;
                nonfinite = true;
                h *= 0.25;
                continue;
            }
            let fac =
                if err == 0.0 { st.fac_max } else { (st.safety / root(err, expo_inv)).clamp(st.fac_min, st.fac_max) };
            if err <= 1.0 {
                self.stats.accepted += 1;
                self.t_old = self.t;
                self.y_old = self.y;
                self.t = if landing { t_stop } else { self.t + h };
                self.y = y_new;
                self.h_last = h;
                // Never plan a step that grows right after a rejection.
                self.h_next = if rejected_before { h * fac.min(1.0) } else { h * fac };
                self.fsal_pending = true;
                self.dense = None;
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
    pub fn redo_to<F>(&mut self, f: &mut F, t_new: f64) -> Result<(), IntegratorError>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        debug_assert!(self.fsal_pending, "redo_to must follow an accepted step");
        let h = t_new - self.t_old;
        self.t = self.t_old;
        self.y = self.y_old;
        let y_new = self.stages(f, h);
        if !finite(&y_new) {
            return Err(IntegratorError::NonFinite { t: self.t });
        }
        self.t = t_new;
        self.y = y_new;
        self.h_last = h;
        self.dense = None;
        Ok(())
    }

    /// Dense output over the last accepted step, computing the extra stages on
    /// first use.
    pub fn dense<F>(&mut self, f: &mut F) -> &Dense<N>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        if self.dense.is_none() {
            let tab = self.tab;
            let s = tab.stages();
            let h = self.h_last;
            for (e, (&c, row)) in tab.dense.extra_c.iter().zip(tab.dense.extra_a).enumerate() {
                let yi = self.combine(&self.y_old, row, h);
                self.k[s + e] = self.eval(f, self.t_old + c * h, &yi);
            }
            let dy = self.y - self.y_old;
            let mut coef = [SVector::<f64, N>::zeros(); 7];
            coef[0] = dy;
            coef[1] = self.k[0] * h - dy;
            coef[2] = dy * 2.0 - (self.k[0] + self.k[s - 1]) * h;
            let zero = SVector::<f64, N>::zeros();
            for (i, row) in tab.dense.d.iter().enumerate() {
                coef[3 + i] = self.combine(&zero, row, h);
            }
            let n_coef = 3 + tab.dense.d.len();
            self.dense = Some(Dense { t0: self.t_old, h, y0: self.y_old, coef, n_coef });
        }
        self.dense.as_ref().expect("dense output was just computed")
    }

    /// Integrates with a fixed step `h` from `(t0, y0)` to `t1`, without error
    /// control: for convergence-order studies of the tableau itself.
    pub fn fixed_steps<F>(&mut self, f: &mut F, t0: f64, y0: SVector<f64, N>, t1: f64, n: usize) -> SVector<f64, N>
    where
        F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        let h = (t1 - t0) / n as f64;
        self.t = t0;
        self.y = y0;
        self.fsal_pending = false;
        self.k[0] = self.eval(f, t0, &y0);
        for i in 0..n {
            self.take_fsal();
            let y_new = self.stages(f, h);
            self.t_old = self.t;
            self.y_old = self.y;
            self.t = t0 + (i + 1) as f64 * h;
            self.y = y_new;
            self.h_last = h;
            self.fsal_pending = true;
            self.dense = None;
        }
        self.y
    }
}

/// `x^(1/n)`; by square roots when n is a power of two (8 for DOP853),
/// which is several times cheaper than `powf` on every step.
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

fn finite<const N: usize>(v: &SVector<f64, N>) -> bool {
    v.iter().all(|x| x.is_finite())
}
