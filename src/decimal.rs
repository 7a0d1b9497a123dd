//! Exact decimals for the values a user writes and filters on.
//!
//! A study's `linspace` of 0.01 … 0.06 in 26 steps means the decimals 0.01,
//! 0.012, …, 0.028, …; a series sampled every 1e-4 s means the times 0,
//! 0.0001, 0.0002, 0.0003. Computed in floating point (`a + (b − a)·i/(n−1)`,
//! `k·dt`) they come out as 0.028000000000000004 and 0.00030000000000000003,
//! which print badly and match no filter on 0.028 or 0.0003. Here each value
//! is computed exactly, as a rational number, from the shortest decimal forms
//! of its inputs (the decimals the user wrote), and rounded once to the
//! nearest `f64`: it prints as the decimal that was meant and equals the
//! number parsed from it.
//!
//! Knows nothing of guns.

use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::ToPrimitive;

/// `x` as an exact decimal `m · 10^e`, from its shortest round-trip form
/// (`0.028` → (28, −3)). `None` for a non-finite `x`.
pub fn shortest(x: f64) -> Option<(i64, i32)> {
    if !x.is_finite() {
        return None;
    }
    // `{:e}` is Rust's shortest round-trip form: "2.8e-2", "-1e0", "0e0".
    let text = format!("{x:e}");
    let (mantissa, exp) = text.split_once('e')?;
    let exp: i32 = exp.parse().ok()?;
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    let m: i64 = format!("{int}{frac}").parse().ok()?;
    Some((m, exp - frac.len() as i32))
}

/// The nearest `f64` to `numer / denom · 10^exp` (`denom` > 0), rounded once.
fn nearest(numer: i128, denom: i128, exp: i32) -> f64 {
    // Fast path: both sides exact in f64, so one IEEE division rounds once.
    const EXACT: i128 = 1 << 53;
    if numer.abs() < EXACT && denom < EXACT && exp.abs() <= 22 {
        let p = 10f64.powi(exp.abs()); // exact for |exp| ≤ 22
        if exp >= 0 && (numer.abs() as f64) * p < EXACT as f64 {
            return (numer as f64 * p) / denom as f64;
        }
        if exp < 0 && (denom as f64) * p < EXACT as f64 {
            return numer as f64 / (denom as f64 * p);
        }
    }
    let ten = BigInt::from(10).pow(exp.unsigned_abs());
    let (n, d) = if exp >= 0 {
        (BigInt::from(numer) * ten, BigInt::from(denom))
    } else {
        (BigInt::from(numer), BigInt::from(denom) * ten)
    };
    // num-rational rounds the quotient once, to nearest, ties to even.
    BigRational::new_raw(n, d).to_f64().unwrap_or(f64::NAN)
}

/// `n` values from `start` to `stop` evenly spaced, both ends included:
/// value i is the exact decimal `start + i·(stop − start)/(n − 1)` of the
/// shortest decimal forms of `start` and `stop`, rounded once to the nearest
/// `f64` (so the ends are `start` and `stop` themselves).
pub fn linspace(start: f64, stop: f64, n: u64) -> Vec<f64> {
    let exact = shortest(start).zip(shortest(stop)).and_then(|((ms, es), (mt, et))| {
        // Both ends over one power of ten: S·10^e and T·10^e, S and T whole.
        let e = es.min(et);
        let scale = |m: i64, x: i32| -> Option<i128> {
            10i128.checked_pow((x - e) as u32).and_then(|p| p.checked_mul(m as i128))
        };
        Some((scale(ms, es)?, scale(mt, et)?, e))
    });
    let Some((s, t, e)) = exact.filter(|&(s, t, _)| s.abs() < 1 << 62 && t.abs() < 1 << 62) else {
        // Ends too far apart in magnitude for an exact common scale
        // (1e-300 to 1e300): evenly spaced in floating point.
        return float_linspace(start, stop, n);
    };
    if n == 1 {
        return vec![start];
    }
    let steps = (n - 1) as i128;
    (0..n as i128).map(|i| nearest(s * steps + i * (t - s), steps, e)).collect()
}

fn float_linspace(start: f64, stop: f64, n: u64) -> Vec<f64> {
    (0..n)
        .map(|i| match i {
            0 => start,
            i if i == n - 1 => stop,
            i => start + (stop - start) * (i as f64 / (n - 1) as f64),
        })
        .collect()
}

/// `n` values from `start` to `stop` (both > 0) evenly spaced in log, both
/// ends exact; the values between are 10 to an exponent evenly spaced
/// between the ends' decimal logarithms, rounded to 15 significant digits
/// (the accuracy of the logarithms they come from), so a decade is a decade
/// (logspace 1e3 … 1e6 in 4 steps holds 1e4 and 1e5 exactly).
pub fn logspace(start: f64, stop: f64, n: u64) -> Vec<f64> {
    let (a, b) = (start.log10(), stop.log10());
    (0..n)
        .map(|i| match i {
            0 => start,
            i if i == n - 1 => stop,
            i => {
                // (b − a)·i first: a whole exponent stays whole.
                let x = 10f64.powf(a + (b - a) * i as f64 / (n - 1) as f64);
                format!("{x:.14e}").parse().unwrap_or(x)
            }
        })
        .collect()
}

/// The multiples 0, step, 2·step, … of a decimal step: `time(k)` is the
/// `f64` nearest the exact decimal k·step (3 · 1e-4 = 0.0003), not the
/// product of two rounded numbers.
#[derive(Debug, Clone, Copy)]
pub struct Multiples {
    step: f64,
    /// The step as the exact decimal m · 10^e, when it has one that fits.
    exact: Option<(i64, i32)>,
}

impl Multiples {
    pub fn new(step: f64) -> Self {
        Multiples { step, exact: shortest(step) }
    }

    /// The k-th multiple.
    pub fn time(&self, k: u64) -> f64 {
        match self.exact {
            Some((m, e)) => match (k as i128).checked_mul(m as i128) {
                Some(km) => nearest(km, 1, e),
                None => k as f64 * self.step,
            },
            None => k as f64 * self.step,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shortest_forms() {
        assert_eq!(shortest(0.028), Some((28, -3)));
        assert_eq!(shortest(-1.0), Some((-1, 0)));
        assert_eq!(shortest(0.0), Some((0, 0)));
        assert_eq!(shortest(1.6e7), Some((16, 6)));
        assert_eq!(shortest(f64::NAN), None);
    }

    #[test]
    fn the_values_are_the_decimals_meant() {
        let v = linspace(0.01, 0.06, 26);
        assert_eq!(v[9], 0.028);
        assert_eq!(v[9].to_string(), "0.028");
        for (i, x) in v.iter().enumerate() {
            let want: f64 = format!("{}e-3", 10 + 2 * i).parse().unwrap();
            assert_eq!(*x, want, "value {i}");
        }
        assert_eq!(linspace(-0.1, 0.1, 3), vec![-0.1, 0.0, 0.1]);
        assert_eq!(linspace(5.0, 5.0, 1), vec![5.0]);
        // Thirds are not decimals: rounded once from the exact third.
        assert_eq!(linspace(0.0, 1.0, 4)[1], 1.0 / 3.0);
        // Ends far apart in magnitude still give their ends.
        let far = linspace(1e-300, 1e300, 3);
        assert_eq!((far[0], far[2]), (1e-300, 1e300));
    }

    #[test]
    fn the_slow_path_rounds_as_the_fast_one() {
        // A numerator beyond 2^53 goes through num-rational's division;
        // the same value through the fast path must agree.
        assert_eq!(nearest(3 * (1 << 60), 3 << 60, -4), 1e-4);
        assert_eq!(nearest(7, 1, -30), 7e-30);
        assert_eq!(nearest(123456789012345678, 1, -20), "1.23456789012345678e-3".parse::<f64>().unwrap());
    }

    #[test]
    fn multiples_of_a_decimal_step() {
        let m = Multiples::new(1e-4);
        assert_eq!(m.time(3), 0.0003);
        assert_eq!(m.time(1), 1e-4);
        for k in 0..20_000u64 {
            let want: f64 = format!("{k}e-4").parse().unwrap();
            assert_eq!(m.time(k), want, "k = {k}");
        }
    }

    #[test]
    fn decades_are_decades() {
        assert_eq!(logspace(1e3, 1e6, 4), vec![1e3, 1e4, 1e5, 1e6]);
        let v = logspace(1.0, 10.0, 3);
        assert_eq!(v[1].to_string(), "3.16227766016838");
    }
}
