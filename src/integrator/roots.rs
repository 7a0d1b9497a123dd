//! Root location on a bracket, for events and extrema on dense output.

use super::lanes::gather_kernel;
use super::{eval, eval_dx, newton_step, root_end, root_start, Interpolant, Lanes, Poly, StateVec, ROOT_ITERATIONS};

/// Brent's method on `[a, b]` with `fa = g(a)`, `fb = g(b)` of opposite signs
/// (or one of them zero). Returns `t` with a sign change of `g` within
/// `[t - tol, t + tol]`; `tol` is absolute, in the units of `t`.
pub fn brent(mut g: impl FnMut(f64) -> f64, a: f64, fa: f64, b: f64, fb: f64, tol: f64) -> f64 {
    match brent_bracket(|t| Ok::<f64, std::convert::Infallible>(g(t)), a, fa, b, fb, tol) {
        Ok(r) => r.best,
        Err(never) => match never {},
    }
}

/// Where [`brent_bracket`] stopped: the best estimate and the other end of
/// the final bracket, with `g` at both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bracket {
    pub best: f64,
    pub f_best: f64,
    pub other: f64,
    pub f_other: f64,
}

/// [`brent`] for a function that may fail (an error ends the search and is
/// returned), giving the final bracket as well as the root estimate.
pub fn brent_bracket<E>(
    mut g: impl FnMut(f64) -> Result<f64, E>,
    a: f64,
    fa: f64,
    b: f64,
    fb: f64,
    tol: f64,
) -> Result<Bracket, E> {
    if fa == 0.0 {
        return Ok(Bracket { best: a, f_best: fa, other: a, f_other: fa });
    }
    if fb == 0.0 {
        return Ok(Bracket { best: b, f_best: fb, other: b, f_other: fb });
    }
    debug_assert!(fa.signum() != fb.signum(), "brent needs a bracket");
    let (mut a, mut fa, mut b, mut fb) = (a, fa, b, fb);
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if fb.signum() == fc.signum() {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return Ok(Bracket { best: b, f_best: fb, other: c, f_other: fc });
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            // Inverse quadratic (or secant) interpolation.
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qa = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * xm * qa * (qa - r) - (b - a) * (r - 1.0));
                q = (qa - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            }
            p = p.abs();
            let min1 = 3.0 * xm * q - (tol1 * q).abs();
            let min2 = (e * q).abs();
            if 2.0 * p < min1.min(min2) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = g(b)?;
    }
    Ok(Bracket { best: b, f_best: fb, other: c, f_other: fc })
}

/// Whether a function may vanish inside a step of length `h` with end
/// values `a`, `b` and end slopes `fa`, `fb`: a sign change between the
/// ends, or a cubic Hermite model of it coming within a quarter of the end
/// magnitudes of zero (a pair of roots inside one step).
#[inline(always)]
pub fn may_vanish(a: f64, b: f64, fa: f64, fb: f64, h: f64) -> bool {
    // Branch-free, so the loop over a group's lanes vectorises.
    let s = sign(a);
    let mut m = s != sign(b) || a == 0.0;
    let (da, db) = (h * fa, h * fb);
    let margin = 0.25 * a.abs().min(b.abs());
    for i in 0..7 {
        m |= s * hermite(i, a, da, b, db) < margin;
    }
    m
}

/// Whether [`may_vanish`] is false for certain, by a bound that costs a
/// few operations where `may_vanish` evaluates its model seven times; a
/// `false` here says nothing.
///
/// With `a` and `b` of one sign, `s·p(x) ≥ min(|a|, |b|) − (4/27)(|da| +
/// |db|)` for the exact Hermite model `p` on [0, 1] (its end weights are
/// in [0, 1] and sum to 1, its slope weights are at most 4/27 in size), and
/// each model value `may_vanish` computes is within `5u(|a| + |b| + |da| +
/// |db|)` of the exact one (four products, three sums; u = 2⁻⁵³). So when
/// `0.75·min(|a|, |b|)` exceeds `0.15(|da| + |db|)` plus `1e-15` times the
/// four magnitudes' sum (both factors above the bounds, with room for this
/// test's own rounding), every computed value lies above the margin
/// `0.25·min(|a|, |b|)` and `may_vanish` is false. Values below 1e-290
/// (where products could lose precision to underflow), infinities and NaN
/// are left to `may_vanish` itself.
#[inline(always)]
pub fn surely_not_vanishing(a: f64, b: f64, fa: f64, fb: f64, h: f64) -> bool {
    let (da, db) = (h * fa, h * fb);
    let (aa, ab) = (a.abs(), b.abs());
    let same_sign = (a > 0.0 && b > 0.0) || (a < 0.0 && b < 0.0);
    let slopes = da.abs() + db.abs();
    let smaller = aa.min(ab);
    same_sign && smaller > 1e-290 && 0.75 * smaller > 0.15 * slopes + 1e-15 * (aa + ab + slopes)
}

/// The cubic Hermite basis at x = 1/8 … 7/8 (exact in binary).
const HERMITE: [[f64; 4]; 7] = {
    let mut h = [[0.0; 4]; 7];
    let mut i = 0;
    while i < 7 {
        let x = (i + 1) as f64 / 8.0;
        let (x2, x3) = (x * x, x * x * x);
        h[i] = [2.0 * x3 - 3.0 * x2 + 1.0, x3 - 2.0 * x2 + x, -2.0 * x3 + 3.0 * x2, x3 - x2];
        i += 1;
    }
    h
};

/// The Hermite model at x = (i + 1)/8 of a step.
#[inline(always)]
fn hermite(i: usize, a: f64, da: f64, b: f64, db: f64) -> f64 {
    let [h00, h10, h01, h11] = HERMITE[i];
    h00 * a + h10 * da + h01 * b + h11 * db
}

/// −1, 0 or +1 (unlike `f64::signum`, zero has sign 0).
#[inline(always)]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Many components of one step's dense output (same `t0`, `h` and degree),
/// stored as arrays over the components, for roots and values of them all
/// at once: [`Poly::root`] and [`Poly::eval`] with the same operations in
/// the same order for every component, so each gives the same bits as its
/// own [`Poly`] would, but vectorised across components (one Newton
/// iteration of a degree-7 polynomial is a chain of 14 dependent
/// operations: alone it waits on their latency).
#[derive(Debug, Clone, Default)]
pub struct PolyBatch {
    t0: f64,
    h: f64,
    n: usize,
    y0: Vec<f64>,
    /// `c[j][i]`: coefficient `j` (from the highest down) of component `i`.
    c: [Vec<f64>; 7],
    /// Scratch of [`PolyBatch::roots`]: each iterate and its bracket.
    x: Vec<f64>,
    neg: Vec<f64>,
    pos: Vec<f64>,
    live: Vec<bool>,
}

/// Coefficients of the dense output of DOP853, the one degree the batch
/// runs vectorised (others take [`Poly`]'s own loop, one by one).
const BATCH_DEGREE: usize = 7;

impl PolyBatch {
    pub fn len(&self) -> usize {
        self.y0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y0.is_empty()
    }

    /// Adds `p`, which must belong to the step of the batch's first (for
    /// tests: the solver fills a batch by [`PolyBatch::gather`]).
    #[cfg(test)]
    fn push(&mut self, p: &Poly) {
        if self.is_empty() {
            (self.t0, self.h, self.n) = (p.t0, p.h, p.n);
        }
        debug_assert!(p.t0 == self.t0 && p.h == self.h && p.n == self.n, "a batch holds one step's polynomials");
        self.y0.push(p.y0);
        for (c, &x) in self.c.iter_mut().zip(&p.c) {
            c.push(x);
        }
    }

    /// The batch of component `comp` of interpolant lanes `lanes`: polynomial
    /// `i` is `interp.poly(interp.start().index(comp, lanes[i]))`.
    pub fn gather(&mut self, interp: &Interpolant<Lanes>, comp: usize, lanes: &[usize]) {
        let r = interp.y0.range(comp);
        assert!(lanes.iter().all(|&l| l < r.len()), "lanes of the interpolant");
        (self.t0, self.h, self.n) = (interp.t0, interp.h, interp.n_coef);
        let m = lanes.len();
        self.y0.resize(m, 0.0);
        // SAFETY: every lane is below the length of the component's row
        // (checked above), which each source slice has.
        unsafe { gather_kernel(&mut self.y0, &interp.y0.as_slice()[r.clone()], lanes) };
        let n = self.n;
        for (k, c) in self.c.iter_mut().enumerate() {
            c.resize(m, 0.0);
            if k < n {
                // SAFETY: as above. Coefficients are stored from the highest down.
                unsafe { gather_kernel(c, &interp.coef[n - 1 - k].as_slice()[r.clone()], lanes) };
            } else {
                c.fill(0.0);
            }
        }
    }

    /// Polynomial `i` on its own.
    pub fn poly(&self, i: usize) -> Poly {
        Poly { t0: self.t0, h: self.h, y0: self.y0[i], c: std::array::from_fn(|j| self.c[j][i]), n: self.n }
    }

    /// `out[i]` = [`Poly::root`] of polynomial `i` on its bracket
    /// `(a[i], fa[i], b[i], fb[i])`, located to `tol`.
    pub fn roots(&mut self, a: &[f64], fa: &[f64], b: &[f64], fb: &[f64], tol: f64, out: &mut Vec<f64>) {
        let m = self.len();
        assert!(a.len() == m && fa.len() == m && b.len() == m && fb.len() == m, "one bracket per polynomial");
        out.clear();
        if self.n != BATCH_DEGREE {
            out.extend((0..m).map(|i| self.poly(i).root(a[i], fa[i], b[i], fb[i], tol)));
            return;
        }
        let (t0, h) = (self.t0, self.h);
        let xtol = tol / h.abs();
        // The start of Poly::root for every bracket; an end that is a root
        // is the answer, taken after the iterations.
        for v in [&mut self.x, &mut self.neg, &mut self.pos] {
            v.resize(m, 0.0);
        }
        self.live.resize(m, false);
        let (x, neg, pos, live) = (&mut self.x[..m], &mut self.neg[..m], &mut self.pos[..m], &mut self.live[..m]);
        for i in 0..m {
            (x[i], neg[i], pos[i]) = root_start(t0, h, (a[i], fa[i]), (b[i], fb[i]));
            live[i] = fa[i] != 0.0 && fb[i] != 0.0;
        }
        let c: [&[f64]; BATCH_DEGREE] = std::array::from_fn(|j| &self.c[j][..m]);
        for _ in 0..ROOT_ITERATIONS {
            if !newton_lanes(&c, &self.y0[..m], xtol, x, neg, pos, live) {
                break;
            }
        }
        out.extend((0..m).map(|i| {
            if fa[i] == 0.0 {
                a[i]
            } else if fb[i] == 0.0 {
                b[i]
            } else {
                root_end(t0, h, x[i], a[i], b[i])
            }
        }));
    }

    /// `out[i]` = [`Poly::eval`] of polynomial `i` at `t[i]`.
    pub fn eval(&self, t: &[f64], out: &mut Vec<f64>) {
        let m = self.len();
        assert_eq!(t.len(), m, "one time per polynomial");
        out.clear();
        if self.n != BATCH_DEGREE {
            out.extend((0..m).map(|i| self.poly(i).eval(t[i])));
            return;
        }
        out.resize(m, 0.0);
        let c: [&[f64]; BATCH_DEGREE] = std::array::from_fn(|j| &self.c[j][..m]);
        eval_lanes(&c, &self.y0[..m], self.t0, self.h, t, out);
    }
}

/// One iteration of [`Poly::root`]'s loop ([`newton_step`]) for every live
/// component, branch-free so it vectorises (a finished component keeps its
/// values); whether any is still live.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn newton_lanes(
    c: &[&[f64]; BATCH_DEGREE],
    y0: &[f64],
    xtol: f64,
    x: &mut [f64],
    neg: &mut [f64],
    pos: &mut [f64],
    live: &mut [bool],
) -> bool {
    let m = y0.len();
    let (x, neg, pos, live) = (&mut x[..m], &mut neg[..m], &mut pos[..m], &mut live[..m]);
    let c: [&[f64]; BATCH_DEGREE] = std::array::from_fn(|j| &c[j][..m]);
    let mut any = false;
    for i in 0..m {
        let (f, df) = eval_dx(BATCH_DEGREE, |j| c[j][i], y0[i], x[i]);
        // Poly::root stops at an exact root before the step.
        let at_root = f == 0.0;
        let (n_x, n_neg, n_pos, done) = newton_step(x[i], (f, df), (neg[i], pos[i]), xtol);
        let go = live[i] & !at_root;
        x[i] = if go { n_x } else { x[i] };
        neg[i] = if go { n_neg } else { neg[i] };
        pos[i] = if go { n_pos } else { pos[i] };
        live[i] &= !(at_root | done);
        any |= live[i];
    }
    any
}

/// [`Poly::eval`] of every component at its own time.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn eval_lanes(c: &[&[f64]; BATCH_DEGREE], y0: &[f64], t0: f64, h: f64, t: &[f64], out: &mut [f64]) {
    let m = out.len();
    let (y0, t) = (&y0[..m], &t[..m]);
    let c: [&[f64]; BATCH_DEGREE] = std::array::from_fn(|j| &c[j][..m]);
    for i in 0..m {
        out[i] = eval(BATCH_DEGREE, |j| c[j][i], y0[i], (t[i] - t0) / h);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::{brent, Poly, PolyBatch};
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};

    /// Random polynomials of one step, each with a bracket of a sign change
    /// (some with a root at an end), as the extremum search hands them over.
    fn batch(n: usize, seed: u64) -> (PolyBatch, [Vec<f64>; 4]) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (t0, h) = (0.0123, 3.7e-3);
        let mut b = PolyBatch::default();
        let mut br: [Vec<f64>; 4] = Default::default();
        while b.len() < 500 {
            let scale = 10f64.powf(rng.random_range(-9.0..1.0));
            let c: [f64; 7] = std::array::from_fn(|j| if j < n { scale * rng.random_range(-1.0..1.0) } else { 0.0 });
            let p = Poly { t0, h, y0: scale * rng.random_range(-0.5..0.5), c, n };
            let (xa, xb) = (rng.random_range(0.0..1.0f64), rng.random_range(0.0..1.0f64));
            let (ta, tb) = (t0 + xa.min(xb) * h, t0 + xa.max(xb) * h);
            let (mut fa, mut fb) = (p.eval(ta), p.eval(tb));
            match b.len() % 50 {
                0 => fa = 0.0,
                1 => fb = 0.0,
                // A bracket from rest: the left end carries only a sign.
                2 => fa = -fb.signum() * f64::MIN_POSITIVE,
                _ if fa.signum() == fb.signum() => continue,
                _ => {}
            }
            b.push(&p);
            for (v, x) in br.iter_mut().zip([ta, fa, tb, fb]) {
                v.push(x);
            }
        }
        (b, br)
    }

    #[test]
    fn a_batch_finds_each_root_and_value_bit_for_bit_as_its_polynomial_alone() {
        for (n, seed) in [(7, 1), (7, 2), (7, 3), (5, 4)] {
            let (mut b, [a, fa, tb, fb]) = batch(n, seed);
            let mut roots = Vec::new();
            b.roots(&a, &fa, &tb, &fb, 1e-12, &mut roots);
            let mut values = Vec::new();
            b.eval(&roots, &mut values);
            let mut iterated = 0;
            for i in 0..b.len() {
                let p = b.poly(i);
                let r = p.root(a[i], fa[i], tb[i], fb[i], 1e-12);
                assert_eq!(roots[i].to_bits(), r.to_bits(), "root {i} (n = {n}): {} vs {r}", roots[i]);
                assert_eq!(values[i].to_bits(), p.eval(r).to_bits(), "value {i} (n = {n})");
                iterated += usize::from(r != a[i] && r != tb[i]);
            }
            assert!(iterated > 400, "most brackets need iterations: {iterated}");
        }
    }

    #[test]
    fn finds_cosine_root_to_tolerance() {
        let r = brent(f64::cos, 1.0, 1f64.cos(), 2.0, 2f64.cos(), 1e-13);
        assert!((r - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{r}");
    }

    #[test]
    fn handles_a_zero_at_an_end_and_a_flat_polynomial() {
        assert_eq!(brent(|t| t - 1.0, 1.0, 0.0, 2.0, 1.0, 1e-12), 1.0);
        let g = |t: f64| (t - 0.3).powi(3);
        let r = brent(g, 0.0, g(0.0), 1.0, g(1.0), 1e-12);
        assert!((r - 0.3).abs() < 1e-10, "{r}");
    }

    /// End values and slopes of steps, most of them near the bound of
    /// [`super::surely_not_vanishing`] (where a wrong bound would show),
    /// some at zero, tiny, huge or not finite.
    pub(crate) fn hermite_ends(n: usize, seed: u64) -> Vec<[f64; 5]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let special = [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        (0..n)
            .map(|i| {
                let scale = 10f64.powf(rng.random_range(-12.0..3.0));
                let a = scale * rng.random_range(-1.0..1.0);
                let b = a * rng.random_range(-0.3..1.5);
                let h = 10f64.powf(rng.random_range(-6.0..-1.0));
                // Slopes from well inside the bound (0.15 (|h fa| + |h fb|)
                // at 0.75 min(|a|, |b|)) to far outside it.
                let room = 5.0 * a.abs().min(b.abs()) / h * 10f64.powf(rng.random_range(-0.3..1.3));
                let split = rng.random_range(0.0..1.0);
                let (sa, sb) =
                    (if rng.random_bool(0.5) { 1.0 } else { -1.0 }, if rng.random_bool(0.5) { 1.0 } else { -1.0 });
                let mut v = [a, b, sa * room * split, sb * room * (1.0 - split), h];
                if i % 17 == 0 {
                    v[i / 17 % 4] = special[i / 68 % special.len()];
                }
                v
            })
            .collect()
    }

    #[test]
    fn the_cheap_bound_never_rules_out_a_step_the_model_would_search() {
        let (mut ruled_out, mut searched) = (0, 0);
        for [a, b, fa, fb, h] in hermite_ends(200_000, 11) {
            let sure = super::surely_not_vanishing(a, b, fa, fb, h);
            let may = super::may_vanish(a, b, fa, fb, h);
            assert!(
                !(sure && may),
                "ruled out but the model may vanish: a {a:e}, b {b:e}, fa {fa:e}, fb {fb:e}, h {h:e}"
            );
            ruled_out += sure as u32;
            searched += may as u32;
        }
        // Both answers occur often, so the bound is tested where it matters.
        assert!(ruled_out > 20_000 && searched > 20_000, "ruled out {ruled_out}, searched {searched}");
    }
}
