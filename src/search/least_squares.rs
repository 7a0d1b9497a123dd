//! Weighted least squares: min χ²(x) = Σ rᵢ(x)², rᵢ = (model − data)/σ,
//! over a box, by Levenberg-Marquardt (the `levenberg-marquardt` crate,
//! MINPACK's method) in internal coordinates ([`super::coords`]), from
//! several starts; the covariance of the optimum as SciPy's `curve_fit`
//! computes it; identifiability from the scaled Jacobian; and
//! profile-likelihood intervals.
//!
//! **Jacobians** are central differences, their columns evaluated in
//! parallel. The step is [`Options::step`] (default 1e-4) of each
//! parameter's box on its scale: with model values accurate to ε relative
//! (the ODE solver's tolerance, 1e-10 at a fit's usual settings) a
//! derivative carries about ε/h = 1e-6 of noise and h² = 1e-8 of truncation,
//! both far below what a standard error needs, while a step near ε^(1/3)
//! (the optimum for noise alone) would be dominated by the solver's
//! step-size changes between nearby parameters.

use std::sync::atomic::{AtomicUsize, Ordering};

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use rayon::prelude::*;

use super::coords::Coord;

/// A weighted least-squares problem.
pub trait Residuals: Sync {
    /// The weighted residuals at the physical parameters `x` (one model
    /// evaluation), or why they cannot be computed there.
    fn residuals(&self, x: &[f64]) -> Result<Vec<f64>, String>;
}

impl<F: Fn(&[f64]) -> Result<Vec<f64>, String> + Sync> Residuals for F {
    fn residuals(&self, x: &[f64]) -> Result<Vec<f64>, String> {
        self(x)
    }
}

/// Settings of the minimisation, with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Difference step, relative to each parameter's box on its scale (or
    /// to max(|x|, typical) without both bounds). Default 1e-4.
    pub step: f64,
    /// Relative reduction of χ² below which a start has converged (MINPACK's
    /// ftol). Default 1e-12: with χ² near its m residuals, what is left of a
    /// parameter's error is then below 1e-4 of its standard error.
    pub ftol: f64,
    /// Relative change of the (scaled) parameters below which a start has
    /// converged (MINPACK's xtol). Default 1e-10.
    pub xtol: f64,
    /// Cosine between the residuals and every Jacobian column below which a
    /// start has converged (MINPACK's gtol). Default 1e-10.
    pub gtol: f64,
    /// Most residual evaluations a start makes, as a multiple of (n + 1)
    /// (MINPACK's maxfev; Jacobians not counted). Default 200.
    pub patience: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options { step: 1e-4, ftol: 1e-12, xtol: 1e-10, gtol: 1e-10, patience: 200 }
    }
}

/// How one start ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Where it started and ended, physical units (every parameter, the
    /// fixed ones included).
    pub x0: Vec<f64>,
    pub x: Vec<f64>,
    /// χ² = Σ r² at `x`.
    pub chi2: f64,
    pub converged: bool,
    /// Why it stopped, in words.
    pub termination: String,
    /// Model evaluations it made, Jacobians' included.
    pub evaluations: usize,
}

/// The problem as the crate sees it: the free parameters' internal
/// coordinates, the fixed ones held.
struct Problem<'a> {
    res: &'a dyn Residuals,
    coords: &'a [Coord],
    /// Indices of the free parameters.
    free: Vec<usize>,
    /// Physical values of every parameter (the free ones as at `z`).
    base: Vec<f64>,
    z: DVector<f64>,
    step: f64,
    evaluations: AtomicUsize,
    /// The last failure's reason.
    failure: std::sync::Mutex<Option<String>>,
}

impl Problem<'_> {
    fn physical(&self, z: &DVector<f64>) -> Vec<f64> {
        let mut x = self.base.clone();
        for (k, &i) in self.free.iter().enumerate() {
            x[i] = self.coords[i].physical(z[k]);
        }
        x
    }

    fn eval(&self, z: &DVector<f64>) -> Option<DVector<f64>> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        match self.res.residuals(&self.physical(z)) {
            Ok(r) if r.iter().all(|v| v.is_finite()) => Some(DVector::from_vec(r)),
            Ok(_) => {
                self.fail("the residuals are not finite there".into());
                None
            }
            Err(e) => {
                self.fail(e);
                None
            }
        }
    }

    fn fail(&self, why: String) {
        if let Ok(mut f) = self.failure.lock() {
            f.get_or_insert(why);
        }
    }

    /// The step on z_k: the u step of the parameter's scale mapped through
    /// du/dz at z_k, at most 0.1 (near a bound du/dz vanishes).
    fn z_step(&self, k: usize) -> f64 {
        let i = self.free[k];
        let c = &self.coords[i];
        let x = c.physical(self.z[k]);
        let du = c.u_step(x, self.step);
        let h = 1e-7;
        let (xa, xb) = (c.physical(self.z[k] - h), c.physical(self.z[k] + h));
        let du_dz = (u_of(c, xb) - u_of(c, xa)) / (2.0 * h);
        if du_dz.abs() > 0.0 && du_dz.is_finite() {
            (du / du_dz.abs()).min(0.1)
        } else {
            0.1
        }
    }
}

fn u_of(c: &Coord, x: f64) -> f64 {
    match c.scale {
        super::coords::Scale::Linear => x,
        super::coords::Scale::Log => x.ln(),
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, z: &DVector<f64>) {
        self.z.copy_from(z);
    }

    fn params(&self) -> DVector<f64> {
        self.z.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        self.eval(&self.z)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let n = self.free.len();
        let points: Vec<(usize, f64)> =
            (0..n).flat_map(|k| [(k, -1.0), (k, 1.0)]).map(|(k, s)| (k, s * self.z_step(k))).collect();
        let values: Vec<Option<DVector<f64>>> = points
            .par_iter()
            .map(|&(k, h)| {
                let mut z = self.z.clone();
                z[k] += h;
                self.eval(&z)
            })
            .collect();
        let m = values.iter().flatten().next()?.len();
        let mut jac = DMatrix::zeros(m, n);
        for k in 0..n {
            let (lo, hi) = (values[2 * k].as_ref()?, values[2 * k + 1].as_ref()?);
            let h = points[2 * k + 1].1;
            jac.set_column(k, &((hi - lo) / (2.0 * h)));
        }
        Some(jac)
    }
}

/// Minimises χ² from `x0` (physical units), the parameters whose `fixed`
/// entry is `Some` held at that value.
pub fn minimize(res: &dyn Residuals, coords: &[Coord], x0: &[f64], fixed: &[Option<f64>], opts: &Options) -> Outcome {
    let mut base = x0.to_vec();
    for (i, f) in fixed.iter().enumerate() {
        if let Some(v) = f {
            base[i] = *v;
        }
    }
    let free: Vec<usize> = (0..coords.len()).filter(|&i| fixed.get(i).is_none_or(Option::is_none)).collect();
    let z = DVector::from_iterator(free.len(), free.iter().map(|&i| coords[i].internal(base[i])));
    let problem = Problem {
        res,
        coords,
        free,
        base: base.clone(),
        z,
        step: opts.step,
        evaluations: AtomicUsize::new(0),
        failure: Default::default(),
    };
    let start: Vec<f64> = problem.physical(&problem.z);
    if problem.free.is_empty() {
        let r = problem.eval(&problem.z);
        let evaluations = problem.evaluations.load(Ordering::Relaxed);
        return match r {
            Some(r) => Outcome {
                x0: start.clone(),
                x: start,
                chi2: r.norm_squared(),
                converged: true,
                termination: "nothing to fit".into(),
                evaluations,
            },
            None => Outcome {
                x0: start.clone(),
                x: start,
                chi2: f64::NAN,
                converged: false,
                termination: problem.failure.lock().ok().and_then(|f| f.clone()).unwrap_or_default(),
                evaluations,
            },
        };
    }
    let lm = LevenbergMarquardt::new()
        .with_ftol(opts.ftol)
        .with_xtol(opts.xtol)
        .with_gtol(opts.gtol)
        .with_patience(opts.patience);
    let (problem, report) = lm.minimize(problem);
    let x = problem.physical(&problem.z);
    use levenberg_marquardt::TerminationReason as T;
    let converged = matches!(report.termination, T::ResidualsZero | T::Orthogonal | T::Converged { .. })
        // The tolerances were below what the residuals' own rounding
        // allows: as converged as this arithmetic gets.
        || matches!(report.termination, T::NoImprovementPossible(_));
    let termination = match &report.termination {
        T::User(_) => format!(
            "stopped: the model could not be evaluated ({})",
            problem.failure.lock().ok().and_then(|f| f.clone()).unwrap_or_default()
        ),
        T::LostPatience => format!("stopped after {} evaluations without converging", opts.patience * (x.len() + 1)),
        T::Converged { ftol: true, .. } => "converged (relative reduction of χ² below ftol)".into(),
        T::Converged { .. } => "converged (relative step below xtol)".into(),
        T::Orthogonal => "converged (gradient below gtol)".into(),
        T::ResidualsZero => "converged (residuals zero)".into(),
        T::NoImprovementPossible(what) => format!("converged to rounding ({what} at machine precision)"),
        other => format!("stopped: {other:?}"),
    };
    // χ² at the end, from the crate's ½Σr² (the residuals at `x`).
    let chi2 = 2.0 * report.objective_function;
    Outcome { x0: start, x, chi2, converged, termination, evaluations: problem.evaluations.load(Ordering::Relaxed) }
}

/// The starts of a multistart search: `initial`, then `count − 1` Sobol'
/// points (seeded) in the box of each parameter with both bounds, on its
/// scale; a parameter without both bounds starts at its initial value.
pub fn starts(coords: &[Coord], initial: &[f64], count: usize, seed: u64) -> Vec<Vec<f64>> {
    let bounded: Vec<usize> = (0..coords.len()).filter(|&i| coords[i].is_bounded()).collect();
    let mut out = vec![initial.to_vec()];
    for w in super::sobol_points(bounded.len(), count.saturating_sub(1), seed) {
        let mut x = initial.to_vec();
        for (k, &i) in bounded.iter().enumerate() {
            x[i] = coords[i].from_unit(w[k]);
        }
        out.push(x);
    }
    out.truncate(count.max(1));
    out
}

/// Runs every start to convergence (in parallel; each is a deterministic
/// function of its start, so the results do not depend on the threads).
pub fn multistart(res: &dyn Residuals, coords: &[Coord], starts: &[Vec<f64>], opts: &Options) -> Vec<Outcome> {
    let fixed = vec![None; coords.len()];
    starts.par_iter().map(|x0| minimize(res, coords, x0, &fixed, opts)).collect()
}

/// Whether a χ² reached `best`: within 1e-6 of it relative, or of one unit
/// of χ² when the best is below 1 (noise-free data fit to rounding).
pub fn reaches(chi2: f64, best: f64) -> bool {
    (chi2 - best).abs() <= 1e-6 * best.max(1.0)
}

/// The distinct minima the converged starts found: (χ², the starts that
/// reached it), best first, starts within [`reaches`] of a minimum's
/// lowest χ² counted as one.
pub fn minima(outcomes: &[Outcome]) -> Vec<(f64, Vec<usize>)> {
    let mut order: Vec<usize> = (0..outcomes.len()).filter(|&i| outcomes[i].converged).collect();
    order.sort_by(|&a, &b| outcomes[a].chi2.total_cmp(&outcomes[b].chi2));
    let mut out: Vec<(f64, Vec<usize>)> = Vec::new();
    for i in order {
        match out.last_mut() {
            Some((c, members)) if reaches(outcomes[i].chi2, *c) => members.push(i),
            _ => out.push((outcomes[i].chi2, vec![i])),
        }
    }
    out
}

/// The Jacobian ∂rᵢ/∂x_j at `x` in physical units, by central differences
/// on each parameter's scale (`step` of its box, as the search), columns
/// in parallel; a parameter within a step of a bound is differenced on the
/// inside by the second-order one-sided formula, so no model is evaluated
/// outside the box. `r0` are the residuals at `x`.
pub fn jacobian(
    res: &dyn Residuals,
    coords: &[Coord],
    x: &[f64],
    r0: &[f64],
    step: f64,
) -> Result<DMatrix<f64>, String> {
    let n = x.len();
    let plans: Vec<(f64, f64)> = (0..n)
        .map(|j| {
            let c = &coords[j];
            let h = c.u_step(x[j], step);
            let inside = |d: f64| {
                let v = c.shifted(x[j], d);
                v >= c.lo && v <= c.hi
            };
            // (first offset, second offset) on u; the formula by their signs.
            if inside(-h) && inside(h) {
                (-h, h)
            } else if inside(h) && inside(2.0 * h) {
                (h, 2.0 * h)
            } else {
                (-h, -2.0 * h)
            }
        })
        .collect();
    let points: Vec<(usize, f64)> = plans.iter().enumerate().flat_map(|(j, &(a, b))| [(j, a), (j, b)]).collect();
    let values: Vec<Result<Vec<f64>, String>> = points
        .par_iter()
        .map(|&(j, d)| {
            let mut xs = x.to_vec();
            xs[j] = coords[j].shifted(x[j], d);
            res.residuals(&xs)
        })
        .collect();
    let m = r0.len();
    let mut jac = DMatrix::zeros(m, n);
    for j in 0..n {
        let (a, b) = plans[j];
        let (ra, rb) =
            (values[2 * j].as_ref().map_err(Clone::clone)?, values[2 * j + 1].as_ref().map_err(Clone::clone)?);
        let dx_du = coords[j].dx_du(x[j]);
        for i in 0..m {
            let d_du = if a < 0.0 && b > 0.0 {
                (rb[i] - ra[i]) / (b - a)
            } else {
                // f'(x0) ≈ (−3f0 + 4f(x0 + h) − f(x0 + 2h)) / 2h, h = a.
                (-3.0 * r0[i] + 4.0 * ra[i] - rb[i]) / (2.0 * a)
            };
            jac[(i, j)] = d_du / dx_du;
        }
    }
    Ok(jac)
}

/// The uncertainty of a least-squares optimum from its weighted Jacobian
/// in physical units (m residuals × n parameters).
#[derive(Debug, Clone, PartialEq)]
pub struct Uncertainty {
    /// Covariance: V·diag(1/s²)·Vᵀ over the singular values kept, times
    /// χ²/(m − n) unless `absolute_sigma`.
    pub cov: DMatrix<f64>,
    /// Standard errors √diag(cov).
    pub se: Vec<f64>,
    /// Correlation cov_ij/(se_i·se_j) (NaN where an SE is 0).
    pub corr: DMatrix<f64>,
    /// Singular values of the Jacobian, descending, and how many fell below
    /// eps·max(m, n)·s_max and were dropped.
    pub singular: Vec<f64>,
    pub dropped: usize,
    /// Condition number of the Jacobian with every column scaled to unit
    /// length (s_max/s_min; infinite when a column or direction is null).
    pub condition: f64,
    /// Near-null directions of the scaled Jacobian (singular values below
    /// 1e-8 of the largest, or dropped): each a list of (parameter, weight)
    /// with |weight| ≥ 0.1, largest first.
    pub null_directions: Vec<Vec<(usize, f64)>>,
    /// Degrees of freedom m − n, the reduced χ² and the factor the
    /// covariance was scaled by.
    pub dof: usize,
    pub reduced_chi2: f64,
}

/// Condition numbers above this flag the parameters of the near-null
/// directions as not identified by the data.
pub const CONDITION_LIMIT: f64 = 1e8;

/// The uncertainty at an optimum with χ² `chi2` (SciPy's `curve_fit`,
/// then the identifiability of the scaled Jacobian).
pub fn uncertainty(jac: &DMatrix<f64>, chi2: f64, absolute_sigma: bool) -> Uncertainty {
    let (m, n) = jac.shape();
    let svd = jac.clone().svd(false, true);
    let s: Vec<f64> = svd.singular_values.iter().copied().collect();
    let vt = svd.v_t.expect("V was asked for");
    let s_max = s.first().copied().unwrap_or(0.0);
    let threshold = f64::EPSILON * m.max(n) as f64 * s_max;
    let kept = s.iter().take_while(|&&x| x > threshold).count();
    let mut cov = DMatrix::zeros(n, n);
    for (k, sk) in s.iter().enumerate().take(kept) {
        let v = vt.row(k).transpose();
        cov += &v * v.transpose() / (sk * sk);
    }
    let dof = m.saturating_sub(n);
    let reduced_chi2 = if dof > 0 { chi2 / dof as f64 } else { f64::NAN };
    if !absolute_sigma {
        cov *= if dof > 0 { reduced_chi2 } else { f64::INFINITY };
    }
    let se: Vec<f64> = (0..n).map(|i| cov[(i, i)].max(0.0).sqrt()).collect();
    let corr = DMatrix::from_fn(n, n, |i, j| cov[(i, j)] / (se[i] * se[j]));

    // Identifiability: the Jacobian with unit columns.
    let norms: Vec<f64> = (0..n).map(|j| jac.column(j).norm()).collect();
    let mut null_directions: Vec<Vec<(usize, f64)>> = Vec::new();
    let mut scaled = jac.clone();
    for (j, &norm) in norms.iter().enumerate() {
        if norm > 0.0 {
            scaled.column_mut(j).scale_mut(1.0 / norm);
        } else {
            null_directions.push(vec![(j, 1.0)]);
        }
    }
    let live: Vec<usize> = (0..n).filter(|&j| norms[j] > 0.0).collect();
    let mut condition = if live.len() < n { f64::INFINITY } else { 1.0 };
    if !live.is_empty() {
        let sub = DMatrix::from_fn(m, live.len(), |i, k| scaled[(i, live[k])]);
        let ssvd = sub.svd(false, true);
        let ss: Vec<f64> = ssvd.singular_values.iter().copied().collect();
        let svt = ssvd.v_t.expect("V was asked for");
        let (top, bottom) = (ss[0], ss[ss.len() - 1]);
        if live.len() == n {
            condition = if bottom > 0.0 { top / bottom } else { f64::INFINITY };
        }
        let weak = ss.iter().filter(|&&x| !(x > top / CONDITION_LIMIT)).count().max(dropped_in(&s, kept, &norms));
        for k in (ss.len() - weak.min(ss.len()))..ss.len() {
            let v = svt.row(k);
            let big = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
            let mut dir: Vec<(usize, f64)> =
                (0..live.len()).filter(|&q| v[q].abs() >= 0.1 * big.max(1e-300)).map(|q| (live[q], v[q])).collect();
            dir.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
            null_directions.push(dir);
        }
    }
    Uncertainty { cov, se, corr, singular: s, dropped: n - kept, condition, null_directions, dof, reduced_chi2 }
}

/// How many of the physical Jacobian's dropped singular values the scaled
/// one does not already show (a dropped value is a near-null direction).
fn dropped_in(s: &[f64], kept: usize, norms: &[f64]) -> usize {
    let zero_columns = norms.iter().filter(|&&x| !(x > 0.0)).count();
    (s.len() - kept).saturating_sub(zero_columns)
}

/// Why a profile's side ended without an interval end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Open {
    /// The parameter's bound was reached below the threshold.
    Bound,
    /// The threshold was reached only where another parameter (its index)
    /// was at its bound: the rise is the bound's, not the data's.
    OtherAtBound(usize),
    /// The points allowed ran out below the threshold.
    Points,
    /// A re-fit could not be evaluated.
    Failed,
}

/// A profile of χ² along one parameter, the others re-fitted at each point.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub param: usize,
    /// (value, χ² with the others re-fitted), ascending in value, the
    /// optimum among them.
    pub points: Vec<(f64, f64)>,
    /// Δχ² that bounds the interval.
    pub threshold: f64,
    /// Where the profile's Δχ² first reaches the threshold below and above
    /// the optimum (`None`: the side is open, `lo_open`/`hi_open` say why).
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    pub lo_open: Option<Open>,
    pub hi_open: Option<Open>,
    /// Model evaluations the re-fits made.
    pub evaluations: usize,
}

impl Profile {
    /// Neither side reaches the threshold: the data do not determine the
    /// parameter (its χ² is flat, or rises only at bounds).
    pub fn flat(&self) -> bool {
        self.lo.is_none() && self.hi.is_none()
    }
}

/// Largest rise of Δχ² from one profile point to the next, as a share of
/// the threshold, before the step is shortened and the point taken again.
const MAX_RISE: f64 = 0.25;
/// Below this rise (share of the threshold) the next step doubles.
const SMALL_RISE: f64 = 0.05;
/// Re-fits allowed per side to locate the crossing once it is bracketed.
const CROSSING_FITS: usize = 12;

/// Profiles parameter `j` about the optimum `best` on each side, outwards
/// from it, each point re-fitting the others from the point before
/// (continuation). The step adapts to the curvature met: it starts at
/// `step` (in the parameter's units), is shortened and the point taken again
/// while Δχ² rises by more than a quarter of `threshold` in one step, and
/// doubles while it rises by less than 5 %; so a flat direction is crossed
/// in a few points and a steep one is resolved. A side ends when Δχ² passes
/// twice `threshold` (for the figure), at the bound, after `max_points`, or
/// when a re-fit fails. Where Δχ² first reaches the threshold, the end is
/// located on the re-fitted profile itself (regula falsi, Illinois, to
/// 0.1 % of the threshold); if another parameter sits at its bound there,
/// the rise is that bound's and the side is reported open.
#[allow(clippy::too_many_arguments)]
pub fn profile(
    res: &dyn Residuals,
    coords: &[Coord],
    best: &Outcome,
    j: usize,
    step: f64,
    threshold: f64,
    max_points: usize,
    opts: &Options,
) -> Profile {
    let c = coords[j];
    let x_best = best.x[j];
    let span = if c.is_bounded() { c.hi - c.lo } else { f64::INFINITY };
    let h_min = 1e-9 * x_best.abs().max(c.typical).max(f64::MIN_POSITIVE);
    let refit = |v: f64, from: &[f64], evaluations: &mut usize| -> Option<(f64, Vec<f64>)> {
        let mut fixed = vec![None; coords.len()];
        fixed[j] = Some(v);
        let o = minimize(res, coords, from, &fixed, opts);
        *evaluations += o.evaluations;
        o.chi2.is_finite().then(|| ((o.chi2 - best.chi2).max(0.0), o.x))
    };
    let others_at_bound = |x: &[f64]| (0..coords.len()).find(|&i| i != j && coords[i].at_bound(x[i]));
    // One side's points, its end (or why it is open) and the evaluations.
    struct Side {
        points: Vec<(f64, f64)>,
        end: Option<f64>,
        open: Option<Open>,
        evaluations: usize,
    }
    let side = |dir: f64| -> Side {
        let mut pts = Vec::new();
        let mut evaluations = 0;
        let mut x = best.x.clone();
        let (mut v0, mut d0) = (x_best, 0.0);
        let mut h = step.abs().min(0.05 * span).max(h_min);
        let mut open = Some(Open::Points);
        let mut crossing = None;
        let mut fits = 0;
        while pts.len() < max_points && fits < 4 * max_points {
            let v = (v0 + dir * h).clamp(c.lo, c.hi);
            if v == v0 {
                open = Some(Open::Bound);
                break;
            }
            fits += 1;
            let Some((d, xv)) = refit(v, &x, &mut evaluations) else {
                open = Some(Open::Failed);
                break;
            };
            let rise = d - d0;
            if crossing.is_none() && rise > MAX_RISE * threshold && (v - v0).abs() > h_min {
                h = (v - v0).abs() * (MAX_RISE * threshold / rise).sqrt().clamp(0.1, 0.7);
                continue;
            }
            pts.push((v, best.chi2 + d));
            if crossing.is_none() && d >= threshold {
                // Bracketed in (v0, v]: locate Δχ² = threshold on the profile.
                let (mut a, mut fa, mut xa) = (v0, d0 - threshold, x.clone());
                let (mut b, mut fb, mut xb) = (v, d - threshold, xv.clone());
                let mut side_kept = 0i8;
                for _ in 0..CROSSING_FITS {
                    if fb.abs() <= 1e-3 * threshold || (b - a).abs() <= h_min {
                        break;
                    }
                    let m = b - fb * (b - a) / (fb - fa);
                    let Some((dm, xm)) = refit(m, &xa, &mut evaluations) else { break };
                    pts.push((m, best.chi2 + dm));
                    let fm = dm - threshold;
                    if fm >= 0.0 {
                        (b, fb, xb) = (m, fm, xm);
                        if side_kept == -1 {
                            fa *= 0.5;
                        }
                        side_kept = -1;
                    } else {
                        (a, fa, xa) = (m, fm, xm);
                        if side_kept == 1 {
                            fb *= 0.5;
                        }
                        side_kept = 1;
                    }
                }
                let (end, x_end) = if fa.abs() < fb.abs() { (a, &xa) } else { (b, &xb) };
                match others_at_bound(x_end) {
                    Some(i) => {
                        open = Some(Open::OtherAtBound(i));
                        break;
                    }
                    None => {
                        crossing = Some(end);
                        open = None;
                    }
                }
            }
            // On to twice the threshold, for the figure.
            if d >= 2.0 * threshold {
                break;
            }
            if rise < SMALL_RISE * threshold {
                h *= 2.0;
            }
            x = xv;
            v0 = v;
            d0 = d;
        }
        Side { points: pts, end: crossing, open, evaluations }
    };
    let (below, above) = rayon::join(|| side(-1.0), || side(1.0));
    let mut points = below.points;
    points.push((x_best, best.chi2));
    points.extend(above.points);
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    Profile {
        param: j,
        points,
        threshold,
        lo: below.end,
        hi: above.end,
        lo_open: below.open,
        hi_open: above.open,
        evaluations: below.evaluations + above.evaluations,
    }
}

#[cfg(test)]
mod tests {
    use super::super::coords::{Coord, Scale};
    use super::*;

    /// y = a + b·t + noise-free data with σ: a linear model, whose
    /// covariance is (AᵀA)⁻¹ exactly.
    fn linear() -> (Vec<f64>, Vec<f64>, f64) {
        let t: Vec<f64> = (0..50).map(|i| i as f64 / 10.0).collect();
        // Data off the line by a fixed pattern, so χ² > 0.
        let y: Vec<f64> =
            t.iter().enumerate().map(|(i, t)| 1.5 + 0.7 * t + 0.05 * ((i * 7 % 11) as f64 - 5.0)).collect();
        (t, y, 0.1)
    }

    #[test]
    fn a_linear_model_gets_its_closed_form_estimate_and_covariance() {
        let (t, y, sigma) = linear();
        let res = |x: &[f64]| -> Result<Vec<f64>, String> {
            Ok(t.iter().zip(&y).map(|(t, y)| (x[0] + x[1] * t - y) / sigma).collect())
        };
        let coords = [Coord::bounded(-10.0, 10.0, Scale::Linear), Coord::bounded(-5.0, 5.0, Scale::Linear)];
        let o = minimize(&res, &coords, &[0.0, 0.0], &[None, None], &Options::default());
        assert!(o.converged, "{}", o.termination);
        // Normal equations.
        let a = DMatrix::from_fn(t.len(), 2, |i, j| if j == 0 { 1.0 / sigma } else { t[i] / sigma });
        let b = DVector::from_iterator(t.len(), y.iter().map(|y| y / sigma));
        let ata = a.transpose() * &a;
        let inv = ata.clone().try_inverse().unwrap();
        let xhat = &inv * a.transpose() * &b;
        for k in 0..2 {
            assert!((o.x[k] - xhat[k]).abs() < 1e-9, "{k}: {} against {}", o.x[k], xhat[k]);
        }
        let r0 = res(&o.x).unwrap();
        let jac = jacobian(&res, &coords, &o.x, &r0, 1e-4).unwrap();
        for absolute in [true, false] {
            let u = uncertainty(&jac, o.chi2, absolute);
            let scale = if absolute { 1.0 } else { o.chi2 / (t.len() - 2) as f64 };
            for i in 0..2 {
                for j in 0..2 {
                    let want = inv[(i, j)] * scale;
                    assert!(
                        (u.cov[(i, j)] - want).abs() < 1e-9 * want.abs().max(1e-12),
                        "{i},{j}: {} vs {want}",
                        u.cov[(i, j)]
                    );
                }
            }
            assert_eq!(u.dof, 48);
            assert!(u.null_directions.is_empty() && u.condition < 10.0);
        }
    }

    #[test]
    fn rosenbrock_is_found_from_several_starts() {
        // Rosenbrock as least squares: r = (10(y − x²), 1 − x).
        let res = |x: &[f64]| -> Result<Vec<f64>, String> { Ok(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]) };
        let coords = [Coord::bounded(-2.0, 2.0, Scale::Linear), Coord::bounded(-1.0, 3.0, Scale::Linear)];
        let s = starts(&coords, &[-1.2, 1.0], 8, 3);
        assert_eq!(s.len(), 8);
        assert_eq!(s[0], vec![-1.2, 1.0]);
        let out = multistart(&res, &coords, &s, &Options::default());
        for o in &out {
            assert!(o.converged, "{o:?}");
            assert!((o.x[0] - 1.0).abs() < 1e-6 && (o.x[1] - 1.0).abs() < 1e-6, "{o:?}");
        }
        assert_eq!(minima(&out).len(), 1);
    }

    #[test]
    fn a_bound_holds_and_a_fixed_parameter_stays() {
        // Unconstrained optimum at x = 3, outside the box [0, 2].
        let res = |x: &[f64]| -> Result<Vec<f64>, String> { Ok(vec![x[0] - 3.0, x[1] - 1.0]) };
        let coords = [Coord::bounded(0.0, 2.0, Scale::Linear), Coord::bounded(0.1, 10.0, Scale::Log)];
        let o = minimize(&res, &coords, &[1.0, 5.0], &[None, None], &Options::default());
        assert!(o.x[0] <= 2.0 && coords[0].at_bound(o.x[0]), "{o:?}");
        assert!((o.x[1] - 1.0).abs() < 1e-5, "{o:?}");
        let o = minimize(&res, &coords, &[1.0, 5.0], &[Some(0.5), None], &Options::default());
        assert_eq!(o.x[0], 0.5);
    }

    #[test]
    fn two_parameters_that_enter_only_as_their_sum_are_a_null_direction() {
        let t: Vec<f64> = (0..30).map(|i| i as f64).collect();
        let res = |x: &[f64]| -> Result<Vec<f64>, String> {
            Ok(t.iter().map(|t| (x[0] + x[1]) * t + x[2] - (3.0 * t + 1.0)).collect())
        };
        let coords = [Coord::bounded(0.0, 5.0, Scale::Linear); 3];
        let x = [1.0, 2.0, 1.0];
        let r0 = res(&x).unwrap();
        let jac = jacobian(&res, &coords, &x, &r0, 1e-4).unwrap();
        let u = uncertainty(&jac, 1.0, true);
        assert!(u.condition > CONDITION_LIMIT, "{}", u.condition);
        assert_eq!(u.null_directions.len(), 1);
        let mut params: Vec<usize> = u.null_directions[0].iter().map(|p| p.0).collect();
        params.sort();
        assert_eq!(params, vec![0, 1]);
    }

    #[test]
    fn the_profile_of_a_linear_model_is_its_quadratic() {
        let (t, y, sigma) = linear();
        let res = |x: &[f64]| -> Result<Vec<f64>, String> {
            Ok(t.iter().zip(&y).map(|(t, y)| (x[0] + x[1] * t - y) / sigma).collect())
        };
        let coords = [Coord::bounded(-10.0, 10.0, Scale::Linear), Coord::bounded(-5.0, 5.0, Scale::Linear)];
        let o = minimize(&res, &coords, &[0.0, 0.0], &[None, None], &Options::default());
        let r0 = res(&o.x).unwrap();
        let u = uncertainty(&jacobian(&res, &coords, &o.x, &r0, 1e-4).unwrap(), o.chi2, true);
        let threshold: f64 = 3.841458820694124;
        let half = threshold.sqrt() * u.se[1];
        // From a step 100× too long and 1000× too short alike, the ends are
        // located on the profile, to the crossing's tolerance.
        for step in [u.se[1] / 4.0, 100.0 * u.se[1], 1e-3 * u.se[1]] {
            let p = profile(&res, &coords, &o, 1, step, threshold, 40, &Options::default());
            let (lo, hi) = (p.lo.unwrap(), p.hi.unwrap());
            assert!((lo - (o.x[1] - half)).abs() < 1e-3 * u.se[1], "step {step}: {lo} against {}", o.x[1] - half);
            assert!((hi - (o.x[1] + half)).abs() < 1e-3 * u.se[1], "step {step}: {hi} against {}", o.x[1] + half);
            assert!(p.points.windows(2).all(|w| w[0].0 <= w[1].0));
            assert!(p.points.len() < 60, "step {step}: {} points", p.points.len());
        }
    }

    #[test]
    fn a_parameter_that_enters_only_in_a_sum_has_an_open_profile_on_both_sides() {
        // y = (a + b)·t: a alone is not determined; its profile is flat
        // until b reaches a bound, and that rise is b's bound, not data.
        let (t, y, sigma) = linear();
        let res = |x: &[f64]| -> Result<Vec<f64>, String> {
            Ok(t.iter().zip(&y).map(|(t, y)| (1.5 + (x[0] + x[1]) * t - y) / sigma).collect())
        };
        let coords = [Coord::bounded(-10.0, 10.0, Scale::Linear), Coord::bounded(-2.0, 2.0, Scale::Linear)];
        let o = minimize(&res, &coords, &[0.3, 0.3], &[None, None], &Options::default());
        let p = profile(&res, &coords, &o, 0, 1e-6, 3.84, 40, &Options::default());
        assert!(p.flat(), "{p:?}");
        assert_eq!(p.lo_open, Some(Open::OtherAtBound(1)), "{p:?}");
        assert_eq!(p.hi_open, Some(Open::OtherAtBound(1)), "{p:?}");
        // b's box [-2, 2] holds a + b = 0.7 for a in [-1.3, 2.7]: the profile
        // crossed that flat stretch.
        assert!(p.points.first().unwrap().0 < -1.3 && p.points.last().unwrap().0 > 2.7, "{:?}", p.points);
        // With b fixed, a's profile is determined and closed.
        let coords1 = [coords[0]];
        let res1 = |x: &[f64]| res(&[x[0], 0.2]);
        let o1 = minimize(&res1, &coords1, &[0.0], &[None], &Options::default());
        let p1 = profile(&res1, &coords1, &o1, 0, 1e-6, 3.84, 40, &Options::default());
        assert!(p1.lo.is_some() && p1.hi.is_some(), "{p1:?}");
        assert!(p.points.windows(2).all(|w| w[0].0 < w[1].0));
    }
}
