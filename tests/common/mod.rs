//! Independent reference solutions for the tests: adaptive Gauss-Kronrod
//! quadrature and the closed-form in-bore kinematics of the pressure
//! polynomial. Nothing here calls the engine's model or integrator.
#![allow(dead_code, clippy::excessive_precision)]

use backlash::gun::Gun;

const XGK: [f64; 8] = [
    0.991455371120812639206854697526329,
    0.949107912342758524526189684047851,
    0.864864423359769072789712788640926,
    0.741531185599394439863864773280788,
    0.586087235467691130294144845693013,
    0.405845151377397166906606412076961,
    0.207784955007898467600689403773245,
    0.000000000000000000000000000000000,
];
const WGK: [f64; 8] = [
    0.022935322010529224963732008058970,
    0.063092092629978553290700663189204,
    0.104790010322250183839876322541518,
    0.140653259715525918745189590510238,
    0.169004726639267902826583426598550,
    0.190350578064785409913256402421014,
    0.204432940075298892414161999234649,
    0.209482141084727828012999174891714,
];
const WG: [f64; 4] = [
    0.129484966168869693270611432679082,
    0.279705391489276667901467771423780,
    0.381830050505118944950369775488975,
    0.417959183673469387755102040816327,
];

/// One 15-point Kronrod rule with its embedded 7-point Gauss estimate.
fn gk15(f: &mut impl FnMut(f64) -> f64, a: f64, b: f64) -> (f64, f64) {
    let c = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    let fc = f(c);
    let mut k = fc * WGK[7];
    let mut g = fc * WG[3];
    for j in 0..7 {
        let x = h * XGK[j];
        let s = f(c - x) + f(c + x);
        k += WGK[j] * s;
        if j % 2 == 1 {
            g += WG[j / 2] * s;
        }
    }
    (k * h, ((k - g) * h).abs())
}

/// Adaptive Gauss-Kronrod (G7/K15) integral of `f` over `[a, b]` to an
/// absolute error `tol`, by recursive bisection.
pub fn integrate(f: &mut impl FnMut(f64) -> f64, a: f64, b: f64, tol: f64) -> f64 {
    fn rec(f: &mut impl FnMut(f64) -> f64, a: f64, b: f64, tol: f64, depth: u32) -> f64 {
        let (v, err) = gk15(f, a, b);
        if err <= tol || depth > 40 {
            return v;
        }
        let m = 0.5 * (a + b);
        rec(f, a, m, 0.5 * tol, depth + 1) + rec(f, m, b, 0.5 * tol, depth + 1)
    }
    if b <= a {
        return 0.0;
    }
    rec(f, a, b, tol, 0)
}

/// Closed-form integrals of the bore force F(t) = A p(t) (t ≤ t_g) and
/// F = A p(t_g) e^{-(t - t_g)/b} after: I1 = ∫F, I2 = ∫∫F.
pub struct Kinematics {
    pub a: [f64; 6],
    pub area: f64,
    pub t_g: f64,
    pub b: f64,
}

impl Kinematics {
    pub fn of(g: &Gun) -> Kinematics {
        let a = match &g.pressure {
            backlash::gun::Pressure::Polynomial(a) => *a,
            _ => panic!("the closed forms are of the polynomial"),
        };
        Kinematics { a, area: g.A, t_g: g.t_g, b: g.b }
    }

    pub fn force(&self, t: f64) -> f64 {
        if t <= self.t_g {
            self.area * self.a.iter().rev().fold(0.0, |s, c| s * t + c)
        } else {
            self.force(self.t_g) * (-(t - self.t_g) / self.b).exp()
        }
    }

    fn poly_int(&self, t: f64, times: u32) -> f64 {
        // ∫ a_i t^i, once or twice, from 0.
        self.area
            * self
                .a
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let i = i as i32;
                    match times {
                        1 => c * t.powi(i + 1) / (i + 1) as f64,
                        _ => c * t.powi(i + 2) / ((i + 1) * (i + 2)) as f64,
                    }
                })
                .sum::<f64>()
    }

    pub fn i1(&self, t: f64) -> f64 {
        if t <= self.t_g {
            self.poly_int(t, 1)
        } else {
            let u = t - self.t_g;
            self.poly_int(self.t_g, 1) + self.force(self.t_g) * self.b * (1.0 - (-u / self.b).exp())
        }
    }

    pub fn i2(&self, t: f64) -> f64 {
        if t <= self.t_g {
            self.poly_int(t, 2)
        } else {
            let u = t - self.t_g;
            let fg = self.force(self.t_g);
            self.poly_int(self.t_g, 2)
                + self.poly_int(self.t_g, 1) * u
                + fg * self.b * (u - self.b * (1.0 - (-u / self.b).exp()))
        }
    }
}

/// Bisection for the sign change of `f` on `[a, b]`.
pub fn bisect(mut f: impl FnMut(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let fa = f(a);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m == a || m == b {
            break;
        }
        if (f(m) > 0.0) == (fa > 0.0) {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

pub fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

/// A Float64 column of a table read back.
pub fn col_f64(df: &polars::prelude::DataFrame, name: &str) -> Vec<Option<f64>> {
    df.column(name).unwrap().as_materialized_series().f64().unwrap().iter().collect()
}

/// A String column of a table read back.
pub fn col_str(df: &polars::prelude::DataFrame, name: &str) -> Vec<Option<String>> {
    df.column(name).unwrap().as_materialized_series().str().unwrap().iter().map(|s| s.map(str::to_string)).collect()
}

/// An integer column (any width) of a table read back, as i64.
pub fn col_i64(df: &polars::prelude::DataFrame, name: &str) -> Vec<Option<i64>> {
    let s = df.column(name).unwrap().as_materialized_series().cast(&polars::prelude::DataType::Int64).unwrap();
    s.i64().unwrap().iter().collect()
}
