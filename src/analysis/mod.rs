//! Estimators over model outputs: Sobol' indices from Saltelli designs,
//! Morris elementary effects, and the summary statistics of a sample
//! (moments, quantiles, limit-break fractions with Wilson intervals).
//! Knows nothing of guns: inputs are plain arrays of outputs.

pub mod morris;
pub mod sobol_indices;
pub mod stats;

use statrs::distribution::{ContinuousCDF, Normal};

/// The two-sided standard normal quantile for confidence `c`
/// (1.96 for 0.95).
pub fn z_value(confidence: f64) -> f64 {
    Normal::new(0.0, 1.0).expect("the standard normal exists").inverse_cdf(0.5 + confidence / 2.0)
}

/// Sample standard deviation (n − 1); NaN for fewer than two values.
pub fn sd(xs: &[f64]) -> f64 {
    let n = xs.len();
    if n < 2 {
        return f64::NAN;
    }
    let m = mean(xs);
    (xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1) as f64).sqrt()
}

pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}
