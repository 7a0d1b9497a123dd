//! e^x by arithmetic alone, for the after-effect law F = F_g·e^(−(t − t_g)/b):
//! the one function one case and a vectorised lane loop both evaluate, so
//! the two give the same bits (libm's `exp` is a call the lane loop cannot
//! vectorise, and its bits are the platform's).
//!
//! Range reduction x = k·ln2 + r with |r| ≤ ln2/2 (Cody-Waite, ln2 in two
//! parts, k by the round-to-nearest of adding and subtracting 1.5·2⁵²), e^r
//! by its Taylor series to r¹³/13! (truncation below 4e-18 relative) in
//! Horner form, then 2^k from k's bits. Every step is one IEEE operation
//! (no fused multiply-adds, which the baseline build would not have), so
//! the bits are the same on every target. Accuracy: within 2 units in the
//! last place of the correctly rounded value (a test against `f64::exp`);
//! below −708 the result is 0 (where e^x would be subnormal, at most 3e-308).

/// Rounding constant: x + 1.5·2⁵² − 1.5·2⁵² is x rounded to an integer.
const ROUND: f64 = 6755399441055744.0;
const INV_LN2: f64 = std::f64::consts::LOG2_E;
/// ln 2 split so that k·LN2_HI is exact for |k| < 2¹¹ (fdlibm's digits).
#[allow(clippy::excessive_precision)]
const LN2_HI: f64 = 6.93147180369123816490e-01;
#[allow(clippy::excessive_precision)]
const LN2_LO: f64 = 1.90821492927058770002e-10;
/// Where e^x leaves the normal range (0 below, ∞ above).
const LOWEST: f64 = -708.0;
const HIGHEST: f64 = 709.0;

/// 1/n! for n = 13 down to 2.
const INV_FACT: [f64; 12] = [
    1.0 / 6227020800.0,
    1.0 / 479001600.0,
    1.0 / 39916800.0,
    1.0 / 3628800.0,
    1.0 / 362880.0,
    1.0 / 40320.0,
    1.0 / 5040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    1.0 / 2.0,
];

/// e^x (see the module's text); NaN for NaN.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.clamp(LOWEST, HIGHEST);
    let shifted = xc * INV_LN2 + ROUND;
    let k = shifted - ROUND;
    let r = (xc - k * LN2_HI) - k * LN2_LO;
    let mut p = INV_FACT[0];
    for &c in &INV_FACT[1..] {
        p = p * r + c;
    }
    // e^r = 1 + r + r²·p
    let er = 1.0 + (r + (r * r) * p);
    // k's integer value sits in the low bits of `shifted`.
    let ki = (shifted.to_bits() as i64).wrapping_sub(ROUND.to_bits() as i64);
    let scale = f64::from_bits(((ki + 1023) as u64) << 52);
    let y = er * scale;
    if x < LOWEST {
        0.0
    } else if x > HIGHEST {
        f64::INFINITY
    } else if x.is_nan() {
        x
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::exp;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn it_is_within_two_units_in_the_last_place_of_libm_over_the_range() {
        let mut worst = 0;
        let n = 2_000_000;
        for i in 0..=n {
            let x = -708.0 + 1417.0 * i as f64 / n as f64;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        // Near 0, where the after-effect law starts (t just after t_g).
        for i in 0..=100_000 {
            let x = -1e-3 * i as f64 / 100_000.0;
            worst = worst.max(ulps(exp(x), x.exp()));
            worst = worst.max(ulps(exp(-x), (-x).exp()));
        }
        assert!(worst <= 2, "worst {worst} ulp");
    }

    #[test]
    fn its_special_values_and_the_ends_of_its_range() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert!(ulps(exp(1.0), std::f64::consts::E) <= 1);
        assert_eq!(exp(-709.0), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        let low = exp(-708.0);
        assert!(low > 0.0 && low.is_normal() && (low / (-708.0f64).exp() - 1.0).abs() < 1e-15);
    }
}
