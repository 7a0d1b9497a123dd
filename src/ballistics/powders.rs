//! The bundled powder table (`docs/model.md`, section 11): published data
//! of real propellant grains, by name. Data, not code: a powder in a gun
//! file names one of these and overrides any field.

use super::Powder;

/// A bundled powder: its name and every field but the charge mass ω.
pub struct Bundled {
    pub name: &'static str,
    /// The grain's shape, for messages and the guide.
    pub shape: &'static str,
    pub powder: Powder,
}

/// The bundled powders, in the guide's order.
pub const BUNDLED: [Bundled; 2] = [
    Bundled {
        name: "18/1 tr",
        shape: "tubular",
        powder: Powder {
            omega: f64::NAN,
            f: 1.008e6,
            b: 1.006e-3,
            delta: 1600.0,
            k: 1.223,
            t_p: 2935.0,
            i_e: 1.10e6,
            nu: 1.0,
            z_e: 1.0,
            kappa_1: 1.0,
            lambda_1: 0.0,
            mu_1: 0.0,
            kappa_2: 0.0,
            lambda_2: 0.0,
            mu_2: 0.0,
            k_i: 1.6e-3,
            k_f: 3.0e-4,
        },
    },
    Bundled {
        name: "14/7",
        shape: "7-perforated",
        powder: Powder {
            omega: f64::NAN,
            f: 1.000e6,
            b: 1.015e-3,
            delta: 1600.0,
            k: 1.227,
            t_p: 2865.0,
            i_e: 9.6e5,
            nu: 1.0,
            z_e: 1.535,
            kappa_1: 0.728,
            lambda_1: 0.174,
            mu_1: 0.0,
            kappa_2: 0.54328,
            lambda_2: -0.934,
            mu_2: 0.0,
            k_i: 1.6e-3,
            k_f: 3.0e-4,
        },
    },
];

/// The bundled powder called `name`.
pub fn bundled(name: &str) -> Option<&'static Bundled> {
    BUNDLED.iter().find(|b| b.name == name)
}

/// The bundled names, quoted, for messages.
pub fn names() -> String {
    BUNDLED.iter().map(|b| format!("\"{}\"", b.name)).collect::<Vec<_>>().join(", ")
}
