//! Reciprocals without a double-precision division, for the vector kernels.
//!
//! A double division occupies the divider for about two cycles per value
//! even in AVX-512 (one `vdivpd` per 8 values, 16 cycles), and the hot loops
//! of a group solve divide once per lane and stage (γ̈ = …/J) and several
//! times per lane and step (the error norm's scales). A single-precision
//! division is about three times cheaper; one third-order Newton correction
//! then brings its 24 bits to a double's 53:
//!
//! ```text
//! r0 = 1/x in f32 (x rounded to f32)   relative error δ, |δ| ≤ 2⁻²³
//! e  = 1 − x·r0   (one fused multiply-add, so e is exact up to one rounding)
//! r  = r0 + r0·(e + e²)   = (1/x)·(1 + O(2⁻⁵³) + O(δ³)),  δ³ ≤ 2⁻⁶⁹
//! ```
//!
//! so `r` is 1/x within a unit in the last place (the tests bound it).
//! Every step is one IEEE operation with one rounding; `mul_add` is fused in
//! hardware in the kernels compiled for AVX-512 and AVX2+FMA, and libm's
//! correctly rounded `fma` in the baseline build, so every build gives the
//! same bits.
//!
//! It serves throughput, not latency: its chain is about three times a
//! division's, so the single-case model, whose stages wait on each γ̈,
//! keeps the division.
//!
//! The single-precision seed needs x in f32's normal range: [`recip`] takes
//! an exact division outside [`FAST_MIN`, `FAST_MAX`] (and for 0, ∞, NaN),
//! and the vector kernels compute [`recip_fast`] for every lane, note
//! whether any lane was outside the range ([`fast_ok`]), and redo those
//! lanes with [`recip`] afterwards, so every lane gets the value the scalar
//! [`recip`] gives it.

/// Smallest magnitude [`recip_fast`] serves (2⁻¹⁰⁰, well inside f32's range).
pub const FAST_MIN: f64 = 7.888609052210118e-31;
/// Largest magnitude [`recip_fast`] serves (2¹⁰⁰).
pub const FAST_MAX: f64 = 1.2676506002282294e30;

/// Whether [`recip_fast`] is valid for `x`: FAST_MIN ≤ |x| ≤ FAST_MAX (false
/// for NaN).
#[inline(always)]
pub fn fast_ok(x: f64) -> bool {
    let a = x.abs();
    (FAST_MIN..=FAST_MAX).contains(&a)
}

/// 1/x from a single-precision seed and one third-order Newton correction,
/// for `x` with [`fast_ok`] (garbage otherwise).
#[inline(always)]
pub fn recip_fast(x: f64) -> f64 {
    let r0 = (1.0f32 / x as f32) as f64;
    let e = (-x).mul_add(r0, 1.0);
    e.mul_add(e, e).mul_add(r0, r0)
}

/// 1/x within a few units in the last place, for every x: [`recip_fast`]
/// where it is valid, an exact division elsewhere.
#[inline(always)]
pub fn recip(x: f64) -> f64 {
    if fast_ok(x) {
        recip_fast(x)
    } else {
        1.0 / x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};

    /// Distance in units in the last place between two positive finite
    /// doubles of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn the_constants_are_the_powers_of_two_they_name() {
        assert_eq!(FAST_MIN, 2f64.powi(-100));
        assert_eq!(FAST_MAX, 2f64.powi(100));
    }

    #[test]
    fn a_reciprocal_is_within_one_ulp_of_the_division_over_the_whole_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut off = 0;
        let n = 2_000_000;
        for _ in 0..n {
            // Uniform in the exponent over the fast range and past it, both signs.
            let x = 2f64.powf(rng.random_range(-140.0..140.0)) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let (r, q) = (recip(x), 1.0 / x);
            assert!(ulps(r, q) <= 1, "1/{x:e}: {r:e} against {q:e}");
            off += (r != q) as usize;
        }
        // Values next to powers of two, where f32's rounding is worst.
        for k in -100..=100 {
            let p = 2f64.powi(k);
            for x in [p, p * (1.0 + f64::EPSILON), p * (1.0 - f64::EPSILON / 2.0), p * 1.5, p * 1.999_999_9] {
                assert!(ulps(recip(x), 1.0 / x) <= 1, "1/{x:e}");
            }
        }
        println!("{off} of {n} reciprocals one ulp from the division");
        // Nearly always the correctly rounded quotient.
        assert!(off * 100 < n, "{off} of {n} reciprocals off by an ulp");
    }

    #[test]
    fn outside_the_fast_range_the_reciprocal_is_the_division() {
        for x in [0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, 1e-40, -3e-300, 5e-324, 1e35, -1e300, f64::MAX] {
            assert!(!fast_ok(x));
            assert_eq!(recip(x).to_bits(), (1.0 / x).to_bits(), "1/{x:e}");
        }
        assert!(recip(f64::NAN).is_nan() && !fast_ok(f64::NAN));
        assert!(fast_ok(FAST_MIN) && fast_ok(-FAST_MAX) && !fast_ok(FAST_MIN / 2.0) && !fast_ok(FAST_MAX * 2.0));
    }

    #[test]
    fn the_seed_alone_would_not_do() {
        // The correction is what brings the 24 bits to 53.
        let x = 2_155.123_456_789_f64;
        let seed = (1.0f32 / x as f32) as f64;
        assert!(ulps(seed, 1.0 / x) > 1 << 20);
        assert!(ulps(recip_fast(x), 1.0 / x) <= 2);
    }
}
