//! Internal coordinates of a searched parameter. A parameter x is worked
//! with as u = x (linear scale) or u = ln x (log scale); bounds on u are
//! removed by MINUIT's transforms (Lamport's, as lmfit uses them):
//!
//! ```text
//! both bounds:  u = lo + (hi − lo)·(sin z + 1)/2,   z = asin(2(u − lo)/(hi − lo) − 1)
//! lower only:   u = lo − 1 + √(z² + 1),              z = √((u − lo + 1)² − 1)
//! upper only:   u = hi + 1 − √(z² + 1),              z = √((hi − u + 1)² − 1)
//! none:         u = z
//! ```
//!
//! so an unconstrained method moving z never leaves the box, and results
//! are reported in physical units.

/// How a parameter is searched: linearly or in its logarithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    Linear,
    Log,
}

/// One searched parameter: its bounds (in physical units, either may be
/// infinite) and scale. A log-scaled parameter has a lower bound > 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coord {
    pub lo: f64,
    pub hi: f64,
    pub scale: Scale,
    /// A typical magnitude of x, for the difference step of a parameter
    /// without both bounds (the step is relative to max(|x|, typical)).
    pub typical: f64,
}

impl Coord {
    /// A parameter within `[lo, hi]`.
    pub fn bounded(lo: f64, hi: f64, scale: Scale) -> Coord {
        Coord { lo, hi, scale, typical: lo.abs().max(hi.abs()) }
    }

    /// A parameter without bounds (an additive offset, say), of typical size
    /// `typical`.
    pub fn free(typical: f64) -> Coord {
        Coord { lo: f64::NEG_INFINITY, hi: f64::INFINITY, scale: Scale::Linear, typical }
    }

    fn u(&self, x: f64) -> f64 {
        match self.scale {
            Scale::Linear => x,
            Scale::Log => x.ln(),
        }
    }

    fn x(&self, u: f64) -> f64 {
        match self.scale {
            Scale::Linear => u,
            Scale::Log => u.exp(),
        }
    }

    /// The bounds on u.
    pub fn u_bounds(&self) -> (f64, f64) {
        (self.u(self.lo), self.u(self.hi))
    }

    /// Whether both bounds are finite.
    pub fn is_bounded(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// The internal coordinate z of x (x clamped into the bounds).
    pub fn internal(&self, x: f64) -> f64 {
        let (lo, hi) = self.u_bounds();
        let u = self.u(x.clamp(self.lo, self.hi));
        match (lo.is_finite(), hi.is_finite()) {
            (true, true) => (2.0 * (u - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0).asin(),
            (true, false) => ((u - lo + 1.0).powi(2) - 1.0).max(0.0).sqrt(),
            (false, true) => ((hi - u + 1.0).powi(2) - 1.0).max(0.0).sqrt(),
            (false, false) => u,
        }
    }

    /// The physical value x of an internal coordinate z (always within the bounds).
    pub fn physical(&self, z: f64) -> f64 {
        let (lo, hi) = self.u_bounds();
        let u = match (lo.is_finite(), hi.is_finite()) {
            (true, true) => lo + (hi - lo) * (z.sin() + 1.0) / 2.0,
            (true, false) => lo - 1.0 + (z * z + 1.0).sqrt(),
            (false, true) => hi + 1.0 - (z * z + 1.0).sqrt(),
            (false, false) => z,
        };
        self.x(u).clamp(self.lo, self.hi)
    }

    /// Where x lies in its box, 0 at the lower bound and 1 at the upper, on
    /// the parameter's scale (NaN without both bounds).
    pub fn unit(&self, x: f64) -> f64 {
        let (lo, hi) = self.u_bounds();
        (self.u(x) - lo) / (hi - lo)
    }

    /// The x at position `w` of the box on the parameter's scale.
    pub fn from_unit(&self, w: f64) -> f64 {
        let (lo, hi) = self.u_bounds();
        self.x(lo + w * (hi - lo)).clamp(self.lo, self.hi)
    }

    /// Whether x ends at a bound: within 1e-4 of the box (on its scale) of
    /// one, or within 1e-10 relative of a single finite bound.
    pub fn at_bound(&self, x: f64) -> bool {
        if self.is_bounded() {
            let w = self.unit(x);
            return !(1e-4..=1.0 - 1e-4).contains(&w);
        }
        let near = |b: f64| b.is_finite() && (x - b).abs() <= 1e-10 * b.abs().max(self.typical);
        near(self.lo) || near(self.hi)
    }

    /// The difference step on u for a parameter at x: `rel` of the box's
    /// width on the parameter's scale when it has both bounds, else `rel`
    /// of max(|u|, typical on u).
    pub fn u_step(&self, x: f64, rel: f64) -> f64 {
        if self.is_bounded() {
            let (lo, hi) = self.u_bounds();
            rel * (hi - lo)
        } else {
            let typical = match self.scale {
                Scale::Linear => self.typical,
                Scale::Log => 1.0,
            };
            rel * self.u(x).abs().max(typical).max(f64::MIN_POSITIVE)
        }
    }

    /// x moved by `du` on its scale.
    pub fn shifted(&self, x: f64, du: f64) -> f64 {
        self.x(self.u(x) + du)
    }

    /// dx/du at x: 1, or x on a log scale.
    pub fn dx_du(&self, x: f64) -> f64 {
        match self.scale {
            Scale::Linear => 1.0,
            Scale::Log => x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_transforms_invert_each_other_and_stay_in_the_box() {
        let coords = [
            Coord::bounded(0.01, 0.5, Scale::Linear),
            Coord::bounded(1e7, 4e7, Scale::Log),
            Coord { lo: 2.0, hi: f64::INFINITY, scale: Scale::Linear, typical: 1.0 },
            Coord { lo: f64::NEG_INFINITY, hi: -1.0, scale: Scale::Linear, typical: 1.0 },
            Coord::free(1e-3),
        ];
        for c in coords {
            for &w in &[0.0, 1e-6, 0.1, 0.5, 0.9, 1.0 - 1e-6, 1.0] {
                let x = if c.is_bounded() { c.from_unit(w) } else { c.lo.max(-5.0).min(c.hi) + w };
                let back = c.physical(c.internal(x));
                assert!((back - x).abs() <= 1e-12 * x.abs().max(1.0), "{c:?}: {x} -> {back}");
            }
            for z in [-1e3, -3.0, -1.0, 0.0, 0.5, 2.0, 1e3] {
                let x = c.physical(z);
                assert!(x >= c.lo && x <= c.hi, "{c:?}: z = {z} gives {x}");
            }
        }
    }

    #[test]
    fn a_log_scale_works_in_the_logarithm() {
        let c = Coord::bounded(1e7, 4e7, Scale::Log);
        assert!((c.from_unit(0.5) / 2e7 - 1.0).abs() < 1e-14);
        assert!((c.unit(2e7) - 0.5).abs() < 1e-14);
        assert!(c.at_bound(1e7 * (1.0 + 1e-6)) && !c.at_bound(1.1e7));
    }
}
