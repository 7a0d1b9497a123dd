//! Summary statistics of a sample: moments, quantiles by linear
//! interpolation between order statistics (Hyndman and Fan's type 7,
//! NumPy's default), the probable error and the chi-square interval of the
//! standard deviation, and the fraction breaking a limit with its Wilson
//! score interval.

use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::{mean, sd};

/// Φ⁻¹(0.75): a normal law's probable error (half its central 50 %) in
/// standard deviations.
pub const PE_PER_SD: f64 = 0.674_489_750_196_081_7;

/// The two-sided `confidence` interval of a normal law's σ from a sample's
/// standard deviation `s` (n − 1) over `n` values:
/// [s·√((n − 1)/χ²₁₋α/₂), s·√((n − 1)/χ²α/₂)], χ² with n − 1 degrees of
/// freedom (NaN for n < 2).
pub fn sd_interval(s: f64, n: usize, confidence: f64) -> (f64, f64) {
    if n < 2 || !s.is_finite() || !(confidence > 0.0 && confidence < 1.0) {
        return (f64::NAN, f64::NAN);
    }
    let df = (n - 1) as f64;
    let chi = ChiSquared::new(df).expect("n − 1 ≥ 1 degrees of freedom");
    let alpha = 1.0 - confidence;
    let (upper, lower) = (chi.inverse_cdf(1.0 - alpha / 2.0), chi.inverse_cdf(alpha / 2.0));
    (s * (df / upper).sqrt(), s * (df / lower).sqrt())
}

/// Moments and extremes of a sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    /// n − 1 in the denominator.
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

pub fn summary(xs: &[f64]) -> Summary {
    Summary {
        n: xs.len(),
        mean: if xs.is_empty() { f64::NAN } else { mean(xs) },
        sd: sd(xs),
        min: xs.iter().copied().fold(f64::NAN, f64::min),
        max: xs.iter().copied().fold(f64::NAN, f64::max),
    }
}

/// The q-quantile (q ∈ [0, 1]) of an ascending sample: h = (n − 1)q,
/// x⌊h⌋ + (h − ⌊h⌋)(x⌊h⌋+1 − x⌊h⌋).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The Wilson score interval of a proportion k/n at normal quantile z.
pub fn wilson(k: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let (all, none) = (k == n, k == 0);
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At k = 0 (k = n) the bound is 0 (1) exactly; rounding must not move it.
    (if none { 0.0 } else { (centre - half).max(0.0) }, if all { 1.0 } else { (centre + half).min(1.0) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_numpy() {
        // numpy.quantile([1, 2, 4, 8, 16], [0, .1, .5, .95, 1]) =
        // [1, 1.4, 4, 14.4, 16].
        let xs = [1.0, 2.0, 4.0, 8.0, 16.0];
        let got: Vec<f64> = [0.0, 0.1, 0.5, 0.95, 1.0].iter().map(|&q| quantile_sorted(&xs, q)).collect();
        for (g, w) in got.iter().zip([1.0, 1.4, 4.0, 14.4, 16.0]) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        assert_eq!(quantile_sorted(&[3.0], 0.7), 3.0);
    }

    #[test]
    fn summary_uses_n_minus_one() {
        let s = summary(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!((s.n, s.mean, s.min, s.max), (4, 2.5, 1.0, 4.0));
        assert!((s.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }

    #[test]
    fn the_sd_interval_uses_the_chi_square_quantiles() {
        // scipy.stats.chi2.ppf([0.025, 0.975], 9) = 2.7003895, 19.0227678;
        // ppf([0.005, 0.995], 29) = 13.1211430, 52.3356177.
        for (n, c, lo_q, hi_q) in [(10usize, 0.95, 2.700389522, 19.022767798), (30, 0.99, 13.121143, 52.335617)] {
            let (lo, hi) = sd_interval(2.0, n, c);
            let df = (n - 1) as f64;
            assert!((lo - 2.0 * (df / hi_q).sqrt()).abs() < 1e-6 * lo, "{lo}");
            assert!((hi - 2.0 * (df / lo_q).sqrt()).abs() < 1e-6 * hi, "{hi}");
        }
        assert!(sd_interval(1.0, 1, 0.95).0.is_nan());
        // Φ(PE_PER_SD) = 0.75.
        let phi = statrs::distribution::Normal::new(0.0, 1.0).unwrap().cdf(PE_PER_SD);
        assert!((phi - 0.75).abs() < 1e-15, "{phi}");
    }

    #[test]
    fn wilson_interval() {
        // statsmodels proportion_confint(3, 20, method="wilson"):
        // (0.05236, 0.36041).
        let (lo, hi) = wilson(3, 20, 1.959963984540054);
        assert!((lo - 0.05236).abs() < 1e-4 && (hi - 0.36041).abs() < 1e-4, "{lo} {hi}");
        // The bounds are the two π with (p − π)² = z²·π(1 − π)/n: solved
        // here as that quadratic, a second way to the same numbers.
        for (k, n, z) in [(3usize, 20usize, 1.959963984540054), (1, 7, 1.0), (17, 400, 2.5758293035489), (9, 10, 1.96)]
        {
            let (p, nf, z2) = (k as f64 / n as f64, n as f64, z * z);
            // (1 + z²/n)·π² − (2p + z²/n)·π + p² = 0
            let (a, b, c) = (1.0 + z2 / nf, -(2.0 * p + z2 / nf), p * p);
            let root = (b * b - 4.0 * a * c).sqrt();
            let (want_lo, want_hi) = ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a));
            let (lo, hi) = wilson(k, n, z);
            assert!(
                (lo - want_lo).abs() < 1e-14 && (hi - want_hi).abs() < 1e-14,
                "{k}/{n}: ({lo}, {hi}) vs ({want_lo}, {want_hi})"
            );
        }
        // No success: 0 and z²/(n + z²) exactly; all: 1.
        let (lo, hi) = wilson(0, 50, 1.96);
        assert_eq!(lo, 0.0);
        assert!((hi - 1.96f64.powi(2) / (50.0 + 1.96f64.powi(2))).abs() < 1e-15, "{hi}");
        assert_eq!(wilson(300, 300, 1.96).1, 1.0);
    }
}
