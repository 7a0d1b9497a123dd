//! The one tick formatter of every figure: numbers in engineering notation,
//! the power of ten (a multiple of 3) written once in the axis label beside
//! the unit, each tick with as many decimals as the axis's span needs and
//! no float noise (`0.6500000000000001`) or negative zero (`-0.0`).

pub use crate::results::number;

/// How the ticks of one axis over `[lo, hi]` are written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// The power of ten the ticks are in (a multiple of 3; 0 for values
    /// between 0.01 and 1e4).
    pub exponent: i32,
    /// Decimals of a tick's mantissa (trailing zeros then dropped).
    decimals: usize,
}

impl Axis {
    pub fn new(lo: f64, hi: f64) -> Axis {
        let (lo, hi) = if lo.is_finite() && hi.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let big = lo.abs().max(hi.abs());
        let exponent =
            if big == 0.0 || (1e-2..1e4).contains(&big) { 0 } else { 3 * (big.log10() / 3.0).floor() as i32 };
        let span = (hi - lo).abs() / 10f64.powi(exponent);
        // Plotters' steps are 1, 2 or 5 times a power of ten, about a tenth
        // of the span at the finest: a fiftieth of it needs no more digits.
        let decimals = if span > 0.0 { (-(span / 50.0).log10()).ceil().clamp(0.0, 12.0) as usize } else { 3 };
        Axis { exponent, decimals }
    }

    /// One tick.
    pub fn fmt(&self, v: f64) -> String {
        let m = v / 10f64.powi(self.exponent);
        let mut s = format!("{m:.*}", self.decimals);
        if s.contains('.') {
            s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        }
        if s == "-0" {
            s = "0".into();
        }
        s
    }

    /// The axis label with the power of ten: `k (N·m/rad)` becomes
    /// `k (×10⁶ N·m/rad)`, a label without a unit gains ` (×10⁶)`.
    pub fn label(&self, label: &str) -> String {
        if self.exponent == 0 {
            return label.to_string();
        }
        let power = format!("×10{}", superscript(self.exponent));
        match label.rfind(" (") {
            Some(i) if label.ends_with(')') => format!("{} ({power} {}", &label[..i], &label[i + 2..]),
            _ => format!("{label} ({power})"),
        }
    }
}

fn superscript(n: i32) -> String {
    n.to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            '0' => '⁰',
            '1' => '¹',
            '2' => '²',
            '3' => '³',
            '4' => '⁴',
            '5' => '⁵',
            '6' => '⁶',
            '7' => '⁷',
            '8' => '⁸',
            _ => '⁹',
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_carry_no_noise_no_negative_zero_and_one_power_per_axis() {
        let k = Axis::new(1.2e7, 3e7);
        assert_eq!(k.exponent, 6);
        assert_eq!([k.fmt(1.4e7), k.fmt(1.6e7), k.fmt(2.25e7)], ["14", "16", "22.5"]);
        assert_eq!(k.label("k (N·m/rad)"), "k (×10⁶ N·m/rad)");
        let d = Axis::new(-0.3, 0.5);
        assert_eq!(
            (d.exponent, d.fmt(-0.0), d.fmt(0.1 + 0.2), d.fmt(-0.2)),
            (0, "0".into(), "0.3".into(), "-0.2".into())
        );
        assert_eq!(d.label("d (m)"), "d (m)");
        let small = Axis::new(0.0, 4e-5);
        assert_eq!((small.exponent, small.fmt(2.5e-5)), (-6, "25".into()));
        assert_eq!(small.label("offset"), "offset (×10⁻⁶)");
        assert_eq!(number(0.6500000000000001), "0.65");
        assert_eq!(number(-0.0), "0");
        assert_eq!(number(2.5e-7), "2.5e-7");
        assert_eq!(number(1.8e7), "1.8e7");
    }
}
