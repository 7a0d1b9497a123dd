//! The `--series` CSV: `t, gamma, gamma_dot, s, v, X, V, Mo` in SI units.

use std::io::Write;

use crate::series::Point;

pub const HEADER: &str = "t,gamma,gamma_dot,s,v,X,V,Mo";

/// Writes one row; floats in shortest round-trip form.
pub fn write_row<W: Write>(w: &mut W, p: &Point) -> std::io::Result<()> {
    let y = &p.y;
    writeln!(w, "{},{},{},{},{},{},{},{}", p.t, y[0], y[1], y[2], y[3], y[4], y[5], p.moment)
}
