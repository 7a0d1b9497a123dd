//! The gun: input (`spec`) and its validated form ([`Gun`]).
//!
//! Input is read in two stages: JSON is merged onto a preset and deserialized
//! into [`spec::GunSpec`], which mirrors the file; [`Gun::from_spec`] then
//! checks the physics and resolves the options. Code past a [`Gun`] never
//! re-checks input.

pub mod field;
pub mod spec;

pub mod charge;

use std::path::Path;
use std::sync::Arc;

use serde_json::Value;
use thiserror::Error;

use crate::ballistics::Trajectory;
pub use spec::{BoreMoment, GunSpec, PressureSpec, ProjectileInertia, RecoilSpec};

/// A bad gun description. Every message names the field, the value and the fix.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GunError {
    #[error("gun field `{path}`: {msg}")]
    Field { path: String, msg: String },
    #[error("gun file `{file}`: {msg}")]
    File { file: String, msg: String },
}

/// Damping as given: the initial damping ratio or the friction coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damping {
    Zeta(f64),
    C(f64),
}

/// A validated recoil-resistance law.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq)]
pub enum Recoil {
    Hydraulic { F_f0: f64, k_f: f64, F_T: f64, K_b: f64, K_cb: f64 },
    Locked,
    Table { t: Vec<f64>, F_R: Vec<f64> },
}

/// A validated bore pressure p(t), up to the projectile's exit.
#[derive(Debug, Clone)]
pub enum Pressure {
    /// p(t) = a0 + a1·t + … + a5·t⁵.
    Polynomial([f64; 6]),
    /// Measured: linear between the nodes, t_0 ≤ 0 < t_g ≤ t_n.
    Table { t: Vec<f64>, p: Vec<f64> },
    /// Computed from the charge (interior ballistics), solved once per
    /// charge and shared by every gun that fires it.
    Charge(Arc<Trajectory>),
}

impl PartialEq for Pressure {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (Pressure::Polynomial(a), Pressure::Polynomial(b)) => a == b,
            (Pressure::Table { t, p }, Pressure::Table { t: t2, p: p2 }) => t == t2 && p == p2,
            (Pressure::Charge(a), Pressure::Charge(b)) => Arc::ptr_eq(a, b) || a.charge == b.charge,
            _ => false,
        }
    }
}

/// The figures of a gun's pressure on [0, t_g] (`docs/model.md`, section
/// 10): its largest value and when, the value at exit, the powders' burnt
/// share at exit and the preliminary period (the last two NaN without a
/// charge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureFigures {
    pub p_max: f64,
    pub t_p_max: f64,
    pub p_exit: f64,
    pub psi_exit: f64,
    pub t_exit: f64,
    pub t_ignition: f64,
}

impl Pressure {
    /// p(t), Pa.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match self {
            Pressure::Charge(c) => c.pressure(t),
            Pressure::Polynomial(a) => a.iter().rev().fold(0.0, |acc, a| acc * t + a),
            Pressure::Table { t: tn, p } => {
                let n = tn.len();
                if t <= tn[0] {
                    return p[0];
                }
                if t >= tn[n - 1] {
                    return p[n - 1];
                }
                let i = tn.partition_point(|&x| x <= t) - 1;
                let w = (t - tn[i]) / (tn[i + 1] - tn[i]);
                p[i] + w * (p[i + 1] - p[i])
            }
        }
    }

    /// Where p(t) is not smooth in the bore: the table's nodes, the
    /// charge's form-function kinks (none for the polynomial).
    pub fn nodes(&self) -> &[f64] {
        match self {
            Pressure::Polynomial(_) => &[],
            Pressure::Table { t, .. } => t,
            Pressure::Charge(c) => &c.kinks,
        }
    }

    /// The pressure's figures up to the exit at `t_g`.
    pub fn figures(&self, t_g: f64) -> PressureFigures {
        let (p_max, t_p_max) = match self {
            Pressure::Charge(c) => {
                return PressureFigures {
                    p_max: c.p_max,
                    t_p_max: c.t_p_max,
                    p_exit: c.p_exit,
                    psi_exit: c.psi_exit,
                    t_exit: c.t_exit,
                    t_ignition: c.t_ignition,
                }
            }
            Pressure::Polynomial(a) => polynomial_maximum(a, t_g),
            Pressure::Table { t, p } => {
                let mut best = (self.at(0.0), 0.0);
                for (&ti, &pi) in t.iter().zip(p).filter(|(&ti, _)| ti > 0.0 && ti < t_g) {
                    if pi > best.0 {
                        best = (pi, ti);
                    }
                }
                let at_exit = self.at(t_g);
                if at_exit > best.0 {
                    best = (at_exit, t_g);
                }
                best
            }
        };
        PressureFigures { p_max, t_p_max, p_exit: self.at(t_g), psi_exit: f64::NAN, t_exit: t_g, t_ignition: f64::NAN }
    }
}

/// The largest value of the polynomial with coefficients `a` on [0, t_g]
/// and where: the ends, and every root of p′ (bracketed on 64 pieces and
/// located by Brent's method) where p′ turns from + to −.
fn polynomial_maximum(a: &[f64; 6], t_g: f64) -> (f64, f64) {
    let p = |t: f64| a.iter().rev().fold(0.0, |acc, a| acc * t + a);
    let dp = |t: f64| (1..6).rev().fold(0.0, |acc, i| acc * t + i as f64 * a[i]);
    let mut best = if p(t_g) > p(0.0) { (p(t_g), t_g) } else { (p(0.0), 0.0) };
    const PIECES: usize = 64;
    let (mut ta, mut da) = (0.0, dp(0.0));
    for k in 1..=PIECES {
        let tb = if k == PIECES { t_g } else { t_g * (k as f64 / PIECES as f64) };
        let db = dp(tb);
        if da > 0.0 && db <= 0.0 {
            let r = crate::integrator::roots::brent(dp, ta, da, tb, db, 1e-15 * t_g.max(1e-300));
            if p(r) > best.0 {
                best = (p(r), r);
            }
        }
        (ta, da) = (tb, db);
    }
    best
}

/// A validated gun: every number finite, every positivity requirement met.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq)]
pub struct Gun {
    pub m: f64,
    pub M: f64,
    pub omega: f64,
    pub A: f64,
    pub J_k0: f64,
    pub rho: f64,
    pub phi: f64,
    pub phi1: f64,
    pub b: f64,
    pub k: f64,
    pub e: f64,
    pub d: f64,
    pub pressure: Pressure,
    pub t_g: f64,
    pub damping: Damping,
    pub delta_M: f64,
    pub x_R0: f64,
    pub x_p0: f64,
    pub gamma0: f64,
    pub gamma_dot0: f64,
    pub g: f64,
    /// Gear free play above and below the rest position, rad (both 0: the
    /// linear gear).
    pub clearance_up: f64,
    pub clearance_down: f64,
    pub bore_moment: BoreMoment,
    pub projectile_inertia: ProjectileInertia,
    pub recoil: Recoil,
}

fn field(path: &str, msg: String) -> GunError {
    GunError::Field { path: path.to_string(), msg }
}

// The checks run for every case of a study: the test inline, the message
// built out of line, only for a bad value.
#[inline]
fn finite(path: &str, x: f64) -> Result<f64, GunError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(not_finite(path, x))
    }
}

#[cold]
#[inline(never)]
fn not_finite(path: &str, x: f64) -> GunError {
    field(path, format!("must be a finite number, got {x}"))
}

#[inline]
fn positive(path: &str, x: f64, what: &str) -> Result<f64, GunError> {
    finite(path, x)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(not_positive(path, x, what))
    }
}

#[cold]
#[inline(never)]
fn not_positive(path: &str, x: f64, what: &str) -> GunError {
    field(path, format!("{what} must be > 0, got {x}; give a positive value in SI units"))
}

#[inline]
fn non_negative(path: &str, x: f64, what: &str) -> Result<f64, GunError> {
    finite(path, x)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(negative(path, x, what))
    }
}

#[cold]
#[inline(never)]
fn negative(path: &str, x: f64, what: &str) -> GunError {
    field(path, format!("{what} must be ≥ 0, got {x}"))
}

impl Gun {
    /// The `paper` preset, validated.
    pub fn paper() -> Gun {
        Gun::from_json(&spec::paper()).expect("the paper preset is valid")
    }

    /// Validates a full gun JSON object (preset already merged).
    pub fn from_json(value: &Value) -> Result<Gun, GunError> {
        Gun::from_spec(&spec::parse(value)?)
    }

    /// Checks the physics of a deserialized gun and resolves its options.
    /// The charge a gun built from `s` solves, when its pressure comes
    /// from one and the charge and the fields it reads (m, A, φ1) check
    /// (otherwise building the gun reports what is wrong).
    pub fn charge_of(s: &GunSpec) -> Option<crate::ballistics::Charge> {
        let PressureSpec::InteriorBallistics(ib) = &s.pressure else { return None };
        let (m, area, phi1) = Self::projectile(s).ok()?;
        charge::charge(&ib.interior_ballistics, m, area, phi1).ok()
    }

    /// The projectile mass m, bore area A and φ1, checked.
    fn projectile(s: &GunSpec) -> Result<(f64, f64, f64), GunError> {
        Ok((
            positive("m", s.m, "the projectile mass (kg)")?,
            positive("A", s.A, "the bore area (m²)")?,
            positive("phi1", s.phi1, "the secondary-work coefficient")?,
        ))
    }

    pub fn from_spec(s: &GunSpec) -> Result<Gun, GunError> {
        let damping = match (s.zeta, s.c) {
            (Some(_), Some(_)) => {
                return Err(field(
                    "zeta",
                    "both `zeta` and `c` are given; give exactly one (the initial damping ratio ζ0 or the friction coefficient c in N·m·s/rad)".into(),
                ))
            }
            (None, None) => {
                return Err(field(
                    "zeta",
                    "neither `zeta` nor `c` is given; give exactly one (the initial damping ratio ζ0 or the friction coefficient c in N·m·s/rad)".into(),
                ))
            }
            (Some(z), None) => Damping::Zeta(non_negative("zeta", z, "the damping ratio")?),
            (None, Some(c)) => Damping::C(non_negative("c", c, "the friction coefficient (N·m·s/rad)")?),
        };
        let (m, area, phi1) = Self::projectile(s)?;
        let (pressure, omega, t_g, b) = match &s.pressure {
            PressureSpec::InteriorBallistics(ib) => {
                let given: Vec<&str> = spec::COMPUTED_BY_CHARGE
                    .iter()
                    .zip([s.t_g, s.omega])
                    .filter(|(_, v)| v.is_some())
                    .map(|(k, _)| *k)
                    .collect();
                if let Some(first) = given.first() {
                    return Err(field(
                        first,
                        format!(
                            "`{}` and `pressure.interior_ballistics` are both given; with interior ballistics the exit time t_g and the charge mass ω are computed from the charge: remove `{}`",
                            given.join("` and `"),
                            given.join("` and `")
                        ),
                    ));
                }
                let tr = charge::resolve(&ib.interior_ballistics, m, area, phi1)?;
                let b = match ib.interior_ballistics.after_effect_beta {
                    Some(beta) => (beta - 0.5) * tr.omega * tr.v_exit / (tr.force_per_pressure() * tr.p_exit),
                    None => s.b,
                };
                let (omega, t_g) = (tr.omega, tr.t_exit);
                (Pressure::Charge(tr), omega, t_g, b)
            }
            _ => {
                let missing = |k: &str, what: &str| {
                    field(
                        k,
                        format!("missing: give {what}, or a charge as `pressure` = {{\"interior_ballistics\": …}}"),
                    )
                };
                let t_g = s.t_g.ok_or_else(|| missing("t_g", "the projectile exit time t_g (s)"))?;
                let omega = s.omega.ok_or_else(|| missing("omega", "the propellant charge mass ω (kg)"))?;
                (pressure(&s.pressure, t_g)?, omega, t_g, s.b)
            }
        };
        let recoil = match &s.recoil {
            RecoilSpec::Hydraulic { F_f0, k_f, F_T, K_b, K_cb } => Recoil::Hydraulic {
                F_f0: non_negative("recoil.F_f0", *F_f0, "the recuperator preload (N)")?,
                k_f: non_negative("recoil.k_f", *k_f, "the recuperator stiffness (N/m)")?,
                F_T: non_negative("recoil.F_T", *F_T, "the friction force (N)")?,
                K_b: non_negative("recoil.K_b", *K_b, "the brake coefficient (N·s²/m²)")?,
                K_cb: non_negative("recoil.K_cb", *K_cb, "the counter-recoil buffer coefficient (N·s²/m²)")?,
            },
            RecoilSpec::Locked => Recoil::Locked,
            RecoilSpec::Table { t, F_R } => {
                if t.len() < 2 {
                    return Err(field("recoil.t", format!("needs at least 2 times, got {}", t.len())));
                }
                if t.len() != F_R.len() {
                    return Err(field(
                        "recoil.F_R",
                        format!("has {} values but recoil.t has {}; give one F_R (N) per time", F_R.len(), t.len()),
                    ));
                }
                for (i, x) in t.iter().enumerate() {
                    if !x.is_finite() {
                        finite(&format!("recoil.t.{i}"), *x)?;
                    }
                    if i > 0 && *x <= t[i - 1] {
                        return Err(field(
                            &format!("recoil.t.{i}"),
                            format!("times must increase strictly, got {} after {}", x, t[i - 1]),
                        ));
                    }
                }
                if let Some(i) = F_R.iter().position(|x| !x.is_finite()) {
                    finite(&format!("recoil.F_R.{i}"), F_R[i])?;
                }
                Recoil::Table { t: t.clone(), F_R: F_R.clone() }
            }
        };
        let gun = Gun {
            m,
            M: positive("M", s.M, "the recoiling mass (kg)")?,
            omega: positive("omega", omega, "the charge mass (kg)")?,
            A: area,
            J_k0: positive("J_k0", s.J_k0, "the inertia about the trunnion (kg·m²)")?,
            rho: positive("rho", s.rho, "the bore curvature radius (m)")?,
            phi: finite("phi", s.phi)?,
            phi1,
            b: positive("b", b, "the after-effect time constant (s)")?,
            k: positive("k", s.k, "the elevating-gear stiffness (N·m/rad)")?,
            e: finite("e", s.e)?,
            d: finite("d", s.d)?,
            pressure,
            t_g: positive("t_g", t_g, "the projectile exit time (s)")?,
            damping,
            delta_M: finite("delta_M", s.delta_M)?,
            x_R0: finite("x_R0", s.x_R0)?,
            x_p0: finite("x_p0", s.x_p0)?,
            gamma0: finite("gamma0", s.gamma0)?,
            gamma_dot0: finite("gamma_dot0", s.gamma_dot0)?,
            clearance_up: non_negative("clearance_up", s.clearance_up, "the gear's free play above the rest position")?,
            clearance_down: non_negative(
                "clearance_down",
                s.clearance_down,
                "the gear's free play below the rest position",
            )?,
            g: non_negative("g", s.g, "the gravitational acceleration (m/s²)")?,
            bore_moment: s.bore_moment,
            projectile_inertia: s.projectile_inertia,
            recoil,
        };
        if gun.phi.abs() > std::f64::consts::FRAC_PI_2 {
            let degrees = if gun.phi.abs() <= 90.0 {
                format!(" (angles are in radians: {}° is {:.6} rad)", gun.phi, gun.phi.to_radians())
            } else {
                String::new()
            };
            return Err(field("phi", format!("the elevation must lie in [−π/2, π/2] rad, got {}{degrees}", gun.phi)));
        }
        let p_g = gun.pressure_at(gun.t_g);
        if !(p_g > 0.0) {
            // An exit time far past any bore (9 typed for 9 ms) is the
            // likely cause: say so before the pressure it gives.
            if gun.t_g > 0.1 && !matches!(gun.pressure, Pressure::Charge(_)) {
                return Err(field(
                    "t_g",
                    format!(
                        "t_g = {} s is far outside what a gun has (1e-4 to 0.1 s): times are read in seconds, 9 ms is 0.009 (the pressure there, p(t_g) = {p_g:.3e} Pa, is no bore pressure)",
                        gun.t_g
                    ),
                ));
            }
            return Err(field(
                "pressure",
                format!(
                    "p(t_g) = {p_g:e} Pa at t_g = {} s; the after-effect law needs a positive pressure at exit: check the coefficients or t_g",
                    gun.t_g
                ),
            ));
        }
        Ok(gun)
    }

    /// The bore pressure p(t), Pa (the polynomial, the measured table or
    /// the charge's mean pressure).
    #[inline]
    pub fn pressure_at(&self, t: f64) -> f64 {
        self.pressure.at(t)
    }

    /// The bore force on the recoiling part in the bore, F(t), N: A·p(t),
    /// or with a charge (m + ω/2)·v̇ = (m + ω/2)·A·p/(φ·m).
    #[inline]
    pub fn bore_force(&self, t: f64) -> f64 {
        match &self.pressure {
            Pressure::Charge(c) => c.force_per_pressure() * c.pressure(t),
            p => self.A * p.at(t),
        }
    }

    /// The pressure's figures up to the exit (`p_max`, `t_p_max`, …).
    pub fn pressure_figures(&self) -> PressureFigures {
        self.pressure.figures(self.t_g)
    }

    /// Trunnion friction coefficient c, N·m·s/rad (derived from ζ0 if given).
    pub fn c(&self) -> f64 {
        match self.damping {
            Damping::C(c) => c,
            Damping::Zeta(z) => 2.0 * z * (self.k * self.J_k0).sqrt(),
        }
    }

    /// Initial damping ratio ζ0 = c / (2√(k J_k0)).
    pub fn zeta0(&self) -> f64 {
        match self.damping {
            Damping::Zeta(z) => z,
            Damping::C(c) => c / (2.0 * (self.k * self.J_k0).sqrt()),
        }
    }

    /// Undamped natural frequency at t = 0, Hz.
    pub fn f_n0(&self) -> f64 {
        (self.k / self.J_k0).sqrt() / (2.0 * std::f64::consts::PI)
    }

    /// Damped natural frequency at t = 0, Hz (NaN when ζ0 > 1).
    pub fn f_d0(&self) -> f64 {
        let z = self.zeta0();
        if z > 1.0 {
            f64::NAN
        } else {
            self.f_n0() * (1.0 - z * z).sqrt()
        }
    }
}

/// The validated pressure: finite coefficients, or a table with at least
/// two nodes, strictly increasing finite times from t_0 ≤ 0 to t_n ≥ t_g,
/// one finite pressure a time. (p(t_g) > 0 is checked with the whole gun.)
fn pressure(s: &PressureSpec, t_g: f64) -> Result<Pressure, GunError> {
    match s {
        PressureSpec::Polynomial(a) => {
            // Paths are formatted only for an error: this runs once per case.
            if let Some(i) = a.iter().position(|x| !x.is_finite()) {
                finite(&format!("pressure.{i}"), a[i])?;
            }
            Ok(Pressure::Polynomial(*a))
        }
        PressureSpec::InteriorBallistics(_) => unreachable!("a charge is resolved in Gun::from_spec"),
        PressureSpec::Table(spec::PressureTableSpec { table }) => {
            let (t, p) = (&table.t, &table.p);
            if t.len() < 2 {
                return Err(field("pressure.table.t", format!("needs at least 2 times, got {}", t.len())));
            }
            if t.len() != p.len() {
                return Err(field(
                    "pressure.table.p",
                    format!("has {} values but pressure.table.t has {}; give one p (Pa) per time", p.len(), t.len()),
                ));
            }
            for (i, x) in t.iter().enumerate() {
                if !x.is_finite() {
                    finite(&format!("pressure.table.t.{i}"), *x)?;
                }
                if i > 0 && *x <= t[i - 1] {
                    return Err(field(
                        &format!("pressure.table.t.{i}"),
                        format!("times must increase strictly, got {} after {}", x, t[i - 1]),
                    ));
                }
            }
            if let Some(i) = p.iter().position(|x| !x.is_finite()) {
                finite(&format!("pressure.table.p.{i}"), p[i])?;
            }
            if t[0] > 0.0 {
                return Err(field(
                    "pressure.table.t.0",
                    format!("the table starts at t = {} s; it must start at or before the shot, t ≤ 0", t[0]),
                ));
            }
            let last = t[t.len() - 1];
            if t_g.is_finite() && last < t_g {
                return Err(field(
                    &format!("pressure.table.t.{}", t.len() - 1),
                    format!(
                        "the table ends at t = {last} s, before the projectile's exit t_g = {t_g} s; it must reach t_g"
                    ),
                ));
            }
            Ok(Pressure::Table { t: t.clone(), p: p.clone() })
        }
    }
}

/// Builds a gun the way the command line does: the `paper` preset, then an
/// optional gun file of overrides, then `KEY=VALUE` settings in order.
pub fn resolve(file: Option<&Path>, sets: &[(String, String)]) -> Result<(Value, Gun), GunError> {
    resolve_preset("paper", file, sets)
}

/// The plausible range of some fields, SI units: a value outside it is
/// allowed (the model does not need it) but is most likely a unit slip.
const PLAUSIBLE: [(&str, f64, f64, &str); 9] = [
    ("e", -1.0, 1.0, "offsets are read in metres: 30 mm is 0.03"),
    ("d", -2.0, 2.0, "offsets are read in metres: 30 mm is 0.03"),
    ("k", 1e6, 1e9, "the gear stiffness is read in N·m/rad"),
    ("zeta", 0.0, 1.0, "the damping ratio is a fraction: 10 % is 0.1"),
    ("m", 0.01, 1000.0, "masses are read in kg"),
    ("M", 10.0, 1e6, "masses are read in kg"),
    ("J_k0", 1.0, 1e7, "the inertia is read in kg·m²"),
    ("t_g", 1e-4, 0.1, "times are read in seconds: 9 ms is 0.009"),
    ("b", 1e-4, 1.0, "times are read in seconds"),
];

/// Warnings for fields of a resolved gun far outside anything a gun has,
/// each naming the unit expected (`e = 30 m`).
pub fn implausible(value: &Value) -> Vec<String> {
    let show = |x: f64| if x != 0.0 && !(1e-3..1e4).contains(&x.abs()) { format!("{x:e}") } else { format!("{x}") };
    PLAUSIBLE
        .iter()
        .filter_map(|&(name, lo, hi, hint)| {
            let x = value.get(name)?.as_f64()?;
            let unit = field::unit(name);
            let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
            (x < lo || x > hi).then(|| {
                // A stiffness per degree is 180/π times too small per radian.
                let slip = if name == "k" && x > 0.0 && x * 180.0 / std::f64::consts::PI >= lo && x < lo {
                    format!(": if {} is N·m/deg, it is {:.5e} N·m/rad", show(x), x * 180.0 / std::f64::consts::PI)
                } else {
                    String::new()
                };
                format!(
                    "`{name}` = {}{unit} is far outside what a gun has ({} to {}{unit}); {hint}{slip}",
                    show(x),
                    show(lo),
                    show(hi)
                )
            })
        })
        .collect()
}

/// [`resolve`] from the preset `name` (one of [`spec::PRESETS`]).
pub fn resolve_preset(name: &str, file: Option<&Path>, sets: &[(String, String)]) -> Result<(Value, Gun), GunError> {
    let mut value = spec::preset(name).ok_or_else(|| GunError::Field {
        path: "preset".into(),
        msg: format!("`{name}` is not a preset; the presets are {}", spec::PRESETS.join(", ")),
    })?;
    if let Some(path) = file {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| GunError::File { file: shown.clone(), msg: format!("cannot read it: {e}") })?;
        let mut over: Value = serde_json::from_str(&text)
            .map_err(|e| GunError::File { file: shown.clone(), msg: format!("not valid JSON: {e}") })?;
        spec::read_tables(&mut over, path.parent().unwrap_or(Path::new(".")))
            .map_err(|e| GunError::File { file: shown.clone(), msg: e.to_string() })?;
        spec::apply_overrides(&mut value, &over, &shown)?;
    }
    for (key, raw) in sets {
        let mut v = spec::parse_value(key, raw)?;
        if key == "pressure" || key == "recoil" {
            // A table from CSV, relative to where the command runs.
            let mut wrapped = serde_json::json!({ key.as_str(): v });
            spec::read_tables(&mut wrapped, Path::new("."))?;
            v = wrapped[key.as_str()].take();
        }
        spec::set_field(&mut value, key, v)?;
    }
    let gun = Gun::from_json(&value)?;
    Ok((value, gun))
}
