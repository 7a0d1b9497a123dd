//! The `--series` CSV: `t, gamma, gamma_dot, s, v, X, V, Mo, p, psi` in SI
//! units (p, ψ empty after exit; ψ empty without a charge).

use std::io::Write;

use crate::series::Point;

pub const HEADER: &str = "t,gamma,gamma_dot,s,v,X,V,Mo,p,psi";

/// Writes one row; floats in shortest round-trip form.
pub fn write_row<W: Write>(w: &mut W, p: &Point) -> std::io::Result<()> {
    let y = &p.y;
    let or_empty = |x: f64| if x.is_nan() { String::new() } else { x.to_string() };
    writeln!(
        w,
        "{},{},{},{},{},{},{},{},{},{}",
        p.t,
        y[0],
        y[1],
        y[2],
        y[3],
        y[4],
        y[5],
        p.moment,
        or_empty(p.pressure),
        or_empty(p.psi)
    )
}
