//! Root location on a bracket, for events and extrema on dense output.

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

#[cfg(test)]
mod tests {
    use super::brent;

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
}
