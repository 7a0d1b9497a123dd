//! The laws a sampled parameter follows, each mapped from a unit coordinate
//! u ∈ [0, 1] by its inverse CDF, so that every design (random, Latin
//! hypercube, Sobol', Saltelli, Morris) works with every law.

use statrs::distribution::{ContinuousCDF, Normal, Triangular};

/// A parameter's law. Validated on construction.
#[derive(Debug, Clone, PartialEq)]
pub enum Law {
    Uniform {
        lo: f64,
        hi: f64,
    },
    /// Uniform in ln x.
    LogUniform {
        lo: f64,
        hi: f64,
    },
    /// Normal, optionally truncated to `within`.
    Normal {
        mean: f64,
        sd: f64,
        within: Option<(f64, f64)>,
    },
    Triangular {
        lo: f64,
        mode: f64,
        hi: f64,
    },
    /// One of `n` values, each with probability 1/n.
    Choice {
        n: usize,
    },
}

/// What a law gives for one unit coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drawn {
    Num(f64),
    /// Index into a `Choice`'s values.
    Index(usize),
}

/// Smallest distance of u from 0 and 1 for an unbounded law: the normal
/// quantile there is ±8.2 sd, instead of an infinite value.
const U_EDGE: f64 = 1.0 / (1u64 << 53) as f64;

fn finite(name: &str, x: f64) -> Result<f64, String> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("{name} must be a finite number, got {x}"))
    }
}

fn std_normal() -> Normal {
    Normal::new(0.0, 1.0).expect("the standard normal exists")
}

impl Law {
    pub fn uniform(lo: f64, hi: f64) -> Result<Law, String> {
        let (lo, hi) = (finite("lo", lo)?, finite("hi", hi)?);
        if lo >= hi {
            return Err(format!("uniform needs lo < hi, got [{lo}, {hi}]"));
        }
        Ok(Law::Uniform { lo, hi })
    }

    pub fn log_uniform(lo: f64, hi: f64) -> Result<Law, String> {
        let (lo, hi) = (finite("lo", lo)?, finite("hi", hi)?);
        if !(lo > 0.0 && lo < hi) {
            return Err(format!("loguniform needs 0 < lo < hi, got [{lo}, {hi}]; for a range through 0 use uniform"));
        }
        Ok(Law::LogUniform { lo, hi })
    }

    pub fn normal(mean: f64, sd: f64, within: Option<(f64, f64)>) -> Result<Law, String> {
        let (mean, sd) = (finite("mean", mean)?, finite("sd", sd)?);
        if sd <= 0.0 {
            return Err(format!("normal needs sd > 0, got {sd}"));
        }
        if let Some((lo, hi)) = within {
            let (lo, hi) = (finite("within lo", lo)?, finite("within hi", hi)?);
            if lo >= hi {
                return Err(format!("within needs lo < hi, got [{lo}, {hi}]"));
            }
            let (a, b) = ((lo - mean) / sd, (hi - mean) / sd);
            let mass = if a + b > 0.0 {
                std_normal().sf(a) - std_normal().sf(b)
            } else {
                std_normal().cdf(b) - std_normal().cdf(a)
            };
            if !(mass > 1e-12) {
                return Err(format!(
                    "within [{lo}, {hi}] holds a probability of {mass:e} of normal [{mean}, {sd}] ({a:.1} to {b:.1} sd from the mean); put the range near the mean"
                ));
            }
        }
        Ok(Law::Normal { mean, sd, within })
    }

    pub fn triangular(lo: f64, mode: f64, hi: f64) -> Result<Law, String> {
        let (lo, mode, hi) = (finite("lo", lo)?, finite("mode", mode)?, finite("hi", hi)?);
        if !(lo < hi && lo <= mode && mode <= hi) {
            return Err(format!("triangular needs lo ≤ mode ≤ hi and lo < hi, got [{lo}, {mode}, {hi}]"));
        }
        Ok(Law::Triangular { lo, mode, hi })
    }

    pub fn choice(n: usize) -> Result<Law, String> {
        if n == 0 {
            return Err("choice needs at least one value".into());
        }
        Ok(Law::Choice { n })
    }

    /// Whether every value lies in a finite range (what Morris needs).
    pub fn bounded(&self) -> bool {
        !matches!(self, Law::Normal { within: None, .. })
    }

    /// The law's name in study files.
    pub fn name(&self) -> &'static str {
        match self {
            Law::Uniform { .. } => "uniform",
            Law::LogUniform { .. } => "loguniform",
            Law::Normal { .. } => "normal",
            Law::Triangular { .. } => "triangular",
            Law::Choice { .. } => "choice",
        }
    }

    /// The value at unit coordinate `u` (inverse CDF). `u` outside [0, 1]
    /// is clamped; an unbounded normal keeps u within 2⁻⁵³ of the ends.
    pub fn quantile(&self, u: f64) -> Drawn {
        let u = if u.is_nan() { 0.5 } else { u.clamp(0.0, 1.0) };
        match *self {
            Law::Uniform { lo, hi } => Drawn::Num(if u == 1.0 { hi } else { lo + u * (hi - lo) }),
            Law::LogUniform { lo, hi } => Drawn::Num(if u == 0.0 {
                lo
            } else if u == 1.0 {
                hi
            } else {
                (lo.ln() + u * (hi.ln() - lo.ln())).exp().clamp(lo, hi)
            }),
            Law::Normal { mean, sd, within: None } => {
                let u = u.clamp(U_EDGE, 1.0 - U_EDGE);
                Drawn::Num(mean + sd * std_normal().inverse_cdf(u))
            }
            Law::Normal { mean, sd, within: Some((lo, hi)) } => {
                let n = std_normal();
                let (a, b) = ((lo - mean) / sd, (hi - mean) / sd);
                // Work in the lower tail, where Φ keeps its digits: mirror a
                // range that lies mostly above the mean.
                let z = if a + b > 0.0 {
                    let (pa, pb) = (n.cdf(-b), n.cdf(-a));
                    -n.inverse_cdf((pb - u * (pb - pa)).clamp(0.0, 1.0))
                } else {
                    let (pa, pb) = (n.cdf(a), n.cdf(b));
                    n.inverse_cdf((pa + u * (pb - pa)).clamp(0.0, 1.0))
                };
                Drawn::Num((mean + sd * z).clamp(lo, hi))
            }
            Law::Triangular { lo, mode, hi } => {
                let t = Triangular::new(lo, hi, mode).expect("validated on construction");
                Drawn::Num(t.inverse_cdf(u).clamp(lo, hi))
            }
            Law::Choice { n } => Drawn::Index(((u * n as f64) as usize).min(n - 1)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn num(d: Drawn) -> f64 {
        match d {
            Drawn::Num(x) => x,
            Drawn::Index(i) => i as f64,
        }
    }

    #[test]
    fn quantiles_invert_the_cdfs() {
        let u = Law::uniform(2.0, 6.0).unwrap();
        assert_eq!(num(u.quantile(0.25)), 3.0);
        assert_eq!(num(u.quantile(1.0)), 6.0);
        let l = Law::log_uniform(0.01, 1.0).unwrap();
        assert!((num(l.quantile(0.5)) - 0.1).abs() < 1e-15);
        let n = Law::normal(1.0, 2.0, None).unwrap();
        assert!((num(n.quantile(0.975)) - (1.0 + 2.0 * 1.959963984540054)).abs() < 1e-9);
        assert!(num(n.quantile(0.0)).is_finite());
        let t = Law::triangular(0.0, 1.0, 4.0).unwrap();
        // F(1) = (1 - 0)² / ((4 - 0)(1 - 0)) = 1/4.
        assert!((num(t.quantile(0.25)) - 1.0).abs() < 1e-12);
        let c = Law::choice(3).unwrap();
        assert_eq!([0.0, 0.34, 0.99, 1.0].map(|x| num(c.quantile(x))), [0.0, 1.0, 2.0, 2.0]);
    }

    #[test]
    fn truncated_normal_is_the_conditional_law() {
        // Φ⁻¹ of the truncated law at u is the point x with
        // (Φ(x) − Φ(a)) / (Φ(b) − Φ(a)) = u, on either side of the mean.
        let phi = |x: f64| std_normal().cdf(x);
        for (lo, hi) in [(-1.0, 0.5), (0.5, 3.0), (-4.0, -2.0)] {
            let law = Law::normal(0.0, 1.0, Some((lo, hi))).unwrap();
            for u in [0.0, 0.1, 0.5, 0.9, 1.0] {
                let x = num(law.quantile(u));
                assert!((lo..=hi).contains(&x));
                let back = (phi(x) - phi(lo)) / (phi(hi) - phi(lo));
                assert!((back - u).abs() < 1e-9, "[{lo}, {hi}] u = {u}: x = {x}, back {back}");
            }
        }
        assert!(Law::normal(0.0, 1.0, Some((40.0, 41.0))).is_err());
    }

    #[test]
    fn bad_laws_are_refused() {
        assert!(Law::uniform(1.0, 1.0).is_err());
        assert!(Law::log_uniform(0.0, 1.0).is_err());
        assert!(Law::normal(0.0, 0.0, None).is_err());
        assert!(Law::triangular(0.0, 2.0, 1.0).is_err());
        assert!(Law::choice(0).is_err());
        assert!(!Law::normal(0.0, 1.0, None).unwrap().bounded());
        assert!(Law::normal(0.0, 1.0, Some((-1.0, 1.0))).unwrap().bounded());
    }
}
