//! Typed access to one gun field by its dotted path (`k`, `recoil.K_b`,
//! `pressure.2`), resolved once so a study can set millions of cases without
//! going through JSON.

use serde::{Deserialize, Serialize};

use super::spec::{
    BoreMoment, GunSpec, PressureSpec, ProjectileInertia, RecoilSpec, TopSlot, CHARGE_FIELDS, IGNITER_FIELDS,
    POWDER_FIELDS,
};

/// A value a study puts into a field: a number, or a name for the option
/// fields (`bore_moment`, `projectile_inertia`, `recoil.model`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FieldValue {
    Num(f64),
    Str(String),
}

impl std::fmt::Display for FieldValue {
    /// Shortest exact form; scientific for very large or small magnitudes
    /// (`1.6e7`, not `16000000`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FieldValue::Num(x) if *x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) => write!(f, "{x:e}"),
            FieldValue::Num(x) => write!(f, "{x}"),
            FieldValue::Str(s) => write!(f, "\"{s}\""),
        }
    }
}

/// An axis's values: at each position one value of each of its fields,
/// held field by field, a field of numbers as bare numbers (8 bytes a
/// value: a sample's million rows are its numbers, not a row of tagged
/// values each).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Values {
    len: usize,
    columns: Vec<Column>,
}

#[derive(Debug, Clone, PartialEq)]
enum Column {
    Num(Vec<f64>),
    Any(Vec<FieldValue>),
}

impl Column {
    fn new(values: Vec<FieldValue>) -> Column {
        let numbers: Option<Vec<f64>> = values
            .iter()
            .map(|v| match v {
                FieldValue::Num(x) => Some(*x),
                FieldValue::Str(_) => None,
            })
            .collect();
        match numbers {
            Some(x) => Column::Num(x),
            None => Column::Any(values),
        }
    }
}

impl Values {
    /// Each field's values, in position order (every list of the same
    /// length, `len`).
    pub fn from_columns(len: usize, columns: Vec<Vec<FieldValue>>) -> Values {
        debug_assert!(columns.iter().all(|c| c.len() == len));
        Values { len, columns: columns.into_iter().map(Column::new).collect() }
    }

    /// No field yet, `len` positions.
    pub fn new(len: usize) -> Values {
        Values { len, columns: Vec::new() }
    }

    /// Adds a field of numbers (one a position).
    pub fn push_numbers(&mut self, column: Vec<f64>) {
        assert_eq!(column.len(), self.len, "a column has a value at every position");
        self.columns.push(Column::Num(column));
    }

    /// Adds a field (one value a position).
    pub fn push_values(&mut self, column: Vec<FieldValue>) {
        assert_eq!(column.len(), self.len, "a column has a value at every position");
        self.columns.push(Column::new(column));
    }

    /// One field's values.
    pub fn single(values: Vec<FieldValue>) -> Values {
        Values::from_columns(values.len(), vec![values])
    }

    /// The number of positions.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Field `f`'s value at position `i`.
    #[inline]
    pub fn get(&self, i: usize, f: usize) -> FieldValue {
        match &self.columns[f] {
            Column::Num(x) => FieldValue::Num(x[i]),
            Column::Any(v) => v[i].clone(),
        }
    }

    /// Field `f`'s values, in position order.
    pub fn column(&self, f: usize) -> impl Iterator<Item = FieldValue> + '_ {
        (0..self.len).map(move |i| self.get(i, f))
    }

    /// Every field's value at position `i`.
    pub fn row(&self, i: usize) -> Vec<FieldValue> {
        (0..self.columns.len()).map(|f| self.get(i, f)).collect()
    }

    /// Replaces field `f`'s values (as many as there are positions).
    pub fn set_column(&mut self, f: usize, values: Vec<FieldValue>) -> Result<(), String> {
        if values.len() != self.len {
            return Err(format!("{} values for {} positions", values.len(), self.len));
        }
        let c = self.columns.get_mut(f).ok_or_else(|| format!("no field {f}"))?;
        *c = Column::new(values);
        Ok(())
    }
}

/// A hashable identity of a value: numbers by their bits (−0 as 0), so rows
/// can be grouped in one pass.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum FieldKey {
    Num(u64),
    Str(String),
}

impl FieldValue {
    pub fn key(&self) -> FieldKey {
        match self {
            FieldValue::Num(x) => FieldKey::Num(if *x == 0.0 { 0 } else { x.to_bits() }),
            FieldValue::Str(s) => FieldKey::Str(s.clone()),
        }
    }
}

/// The SI unit of a field by its dotted path, for labels (`e = +0.015 m`);
/// empty for dimensionless fields (`zeta`, `phi1`) and options.
pub fn unit(path: &str) -> &'static str {
    match path {
        "m" | "M" | "omega" => "kg",
        "A" => "m²",
        "J_k0" => "kg·m²",
        "rho" | "e" | "d" | "x_R0" | "x_p0" => "m",
        "phi" | "gamma0" | "clearance_up" | "clearance_down" => "rad",
        "gamma_dot0" => "rad/s",
        "b" | "t_g" => "s",
        "k" => "N·m/rad",
        "c" => "N·m·s/rad",
        "delta_M" => "N·m",
        "g" => "m/s²",
        "recoil.F_f0" | "recoil.F_T" => "N",
        "recoil.k_f" => "N/m",
        "recoil.K_b" | "recoil.K_cb" => "N·s²/m²",
        "pressure.0" => "Pa",
        "pressure.1" => "Pa/s",
        "pressure.2" => "Pa/s²",
        "pressure.3" => "Pa/s³",
        "pressure.4" => "Pa/s⁴",
        "pressure.5" => "Pa/s⁵",
        _ => charge_unit(path),
    }
}

/// The unit of a charge field (`pressure.interior_ballistics.…`).
fn charge_unit(path: &str) -> &'static str {
    let Some(rest) = path.strip_prefix("pressure.interior_ballistics.") else { return "" };
    let leaf = rest.rsplit('.').next().unwrap_or("");
    let igniter = rest.starts_with("igniter.");
    match leaf {
        "chamber_volume" => "m³",
        "travel" => "m",
        "shot_start_pressure" => "Pa",
        "charge_temperature" | "T" | "T_p" => "K",
        "pressure" if igniter => "Pa",
        "f" => "J/kg",
        "b" => "m³/kg",
        "omega" => "kg",
        "delta" => "kg/m³",
        "I_e" => "Pa·s",
        "k_I" | "k_f" => "1/K",
        _ => "",
    }
}

/// A top-level numeric field: read and write access.
type Top = (fn(&GunSpec) -> f64, fn(&mut GunSpec) -> &mut f64);

#[derive(Debug, Clone, Copy)]
enum Access {
    Top(Top),
    Zeta,
    C,
    Pressure(usize),
    Hydraulic(usize),
    BoreMoment,
    ProjectileInertia,
    RecoilModel,
    /// `t_g` and `omega`: given with a polynomial or a table, computed
    /// from a charge.
    Optional(usize),
    Charge(ChargeAccess),
}

/// A field of the charge: of the charge itself ([`CHARGE_FIELDS`]), its
/// igniter ([`IGNITER_FIELDS`]), or powder i ([`POWDER_FIELDS`], or its
/// bundled name).
#[derive(Debug, Clone, Copy)]
enum ChargeAccess {
    Top(usize),
    Igniter(usize),
    Powder(usize, usize),
    PowderName(usize),
}

/// A resolved gun field (equal when the paths are).
#[derive(Debug, Clone)]
pub struct Field {
    pub path: String,
    access: Access,
}

impl PartialEq for Field {
    fn eq(&self, other: &Self) -> bool {
        self.path == other.path
    }
}

const HYDRAULIC: [&str; 5] = ["F_f0", "k_f", "F_T", "K_b", "K_cb"];

macro_rules! top_fields {
    ($($name:ident),*) => {
        fn top(name: &str) -> Option<Top> {
            Some(match name {
                $(stringify!($name) => (|g| g.$name, |g| &mut g.$name),)*
                _ => return None,
            })
        }
    };
}

top_fields!(
    m,
    M,
    A,
    J_k0,
    rho,
    phi,
    phi1,
    b,
    k,
    e,
    d,
    delta_M,
    x_R0,
    x_p0,
    gamma0,
    gamma_dot0,
    g,
    clearance_up,
    clearance_down
);

impl Field {
    /// Resolves a dotted path; `None` if the gun has no such field.
    pub fn resolve(path: &str) -> Option<Field> {
        let access = match path.split('.').collect::<Vec<_>>().as_slice() {
            ["zeta"] => Access::Zeta,
            ["c"] => Access::C,
            ["bore_moment"] => Access::BoreMoment,
            ["projectile_inertia"] => Access::ProjectileInertia,
            ["recoil", "model"] => Access::RecoilModel,
            ["recoil", f] => Access::Hydraulic(HYDRAULIC.iter().position(|h| h == f)?),
            ["pressure", i] => Access::Pressure(i.parse().ok().filter(|i: &usize| *i < 6)?),
            ["t_g"] => Access::Optional(0),
            ["omega"] => Access::Optional(1),
            ["pressure", "interior_ballistics", f] => {
                Access::Charge(ChargeAccess::Top(CHARGE_FIELDS.iter().position(|c| c == f)?))
            }
            ["pressure", "interior_ballistics", "igniter", f] => {
                Access::Charge(ChargeAccess::Igniter(IGNITER_FIELDS.iter().position(|c| c == f)?))
            }
            ["pressure", "interior_ballistics", "powders", i, f] => {
                let i: usize = i.parse().ok().filter(|i| *i < crate::ballistics::MAX_POWDERS)?;
                if *f == "powder" {
                    Access::Charge(ChargeAccess::PowderName(i))
                } else {
                    Access::Charge(ChargeAccess::Powder(i, POWDER_FIELDS.iter().position(|c| c == f)?))
                }
            }
            [name] => Access::Top(top(name)?),
            _ => return None,
        };
        Some(Field { path: path.to_string(), access })
    }

    /// Whether the field holds a number (and so can take a sign).
    pub fn is_numeric(&self) -> bool {
        !matches!(
            self.access,
            Access::BoreMoment
                | Access::ProjectileInertia
                | Access::RecoilModel
                | Access::Charge(ChargeAccess::PowderName(_))
        )
    }

    /// Whether the field belongs to the charge (`pressure.interior_ballistics.…`).
    pub fn is_charge_field(&self) -> bool {
        matches!(self.access, Access::Charge(_))
    }

    /// The allowed names of an option field, for messages.
    pub fn choices(&self) -> &'static [&'static str] {
        match self.access {
            Access::BoreMoment => &["paper", "gas_momentum"],
            Access::ProjectileInertia => &["paper", "rigid_body", "none"],
            Access::RecoilModel => &["hydraulic", "locked"],
            Access::Charge(ChargeAccess::PowderName(_)) => &["18/1 tr", "14/7"],
            _ => &[],
        }
    }

    pub fn is_recoil_parameter(&self) -> bool {
        matches!(self.access, Access::Hydraulic(_))
    }

    /// The field's current value in `gun`, if it has one.
    pub fn get(&self, gun: &GunSpec) -> Option<FieldValue> {
        Some(match self.access {
            Access::Top((read, _)) => FieldValue::Num(read(gun)),
            Access::Zeta => FieldValue::Num(gun.zeta?),
            Access::C => FieldValue::Num(gun.c?),
            Access::Pressure(i) => match &gun.pressure {
                PressureSpec::Polynomial(a) => FieldValue::Num(a[i]),
                _ => return None,
            },
            Access::Optional(0) => FieldValue::Num(gun.t_g?),
            Access::Optional(_) => FieldValue::Num(gun.omega?),
            Access::Charge(c) => {
                let PressureSpec::InteriorBallistics(ib) = &gun.pressure else { return None };
                let mut ch = ib.interior_ballistics.clone();
                match c {
                    ChargeAccess::Top(i) => match ch.top(i) {
                        TopSlot::Value(x) => FieldValue::Num(*x),
                        TopSlot::Optional(x) => FieldValue::Num((*x)?),
                    },
                    ChargeAccess::Igniter(i) => FieldValue::Num(*ch.igniter.slot(i)),
                    ChargeAccess::Powder(i, j) => FieldValue::Num(super::charge::powder_field(ch.powders.get(i)?, j)?),
                    ChargeAccess::PowderName(i) => FieldValue::Str(ch.powders.get(i)?.powder.clone()?),
                }
            }
            Access::Hydraulic(i) => match &gun.recoil {
                RecoilSpec::Hydraulic { F_f0, k_f, F_T, K_b, K_cb } => {
                    FieldValue::Num([*F_f0, *k_f, *F_T, *K_b, *K_cb][i])
                }
                _ => return None,
            },
            Access::BoreMoment => FieldValue::Str(gun.bore_moment.name().into()),
            Access::ProjectileInertia => FieldValue::Str(gun.projectile_inertia.name().into()),
            Access::RecoilModel => FieldValue::Str(gun.recoil.model_name().into()),
        })
    }

    /// Checks that `value` has the right kind for this field; the message
    /// says what the field takes.
    pub fn check(&self, value: &FieldValue) -> Result<(), String> {
        match (value, self.is_numeric()) {
            (FieldValue::Num(x), true) if x.is_finite() => Ok(()),
            (FieldValue::Num(x), true) => Err(format!("non-finite value {x}")),
            (FieldValue::Str(s), true) => Err(format!("`{}` takes a number in SI units, got \"{s}\"", self.path)),
            (FieldValue::Str(s), false) if self.choices().contains(&s.as_str()) => Ok(()),
            (v, false) => Err(format!(
                "`{}` takes one of {}, got {v}",
                self.path,
                self.choices().iter().map(|c| format!("\"{c}\"")).collect::<Vec<_>>().join(", ")
            )),
        }
    }

    /// Sets the field; `value` must have passed [`Field::check`]. Setting
    /// `zeta` clears `c` and vice versa; a hydraulic parameter on a gun
    /// whose recoil is not hydraulic is an error.
    pub fn set(&self, gun: &mut GunSpec, value: &FieldValue) -> Result<(), String> {
        match (self.access, value) {
            (Access::Top((_, write)), FieldValue::Num(x)) => *write(gun) = *x,
            (Access::Zeta, FieldValue::Num(x)) => {
                gun.zeta = Some(*x);
                gun.c = None;
            }
            (Access::C, FieldValue::Num(x)) => {
                gun.c = Some(*x);
                gun.zeta = None;
            }
            (Access::Pressure(i), FieldValue::Num(x)) => match &mut gun.pressure {
                PressureSpec::Polynomial(a) => a[i] = *x,
                other => {
                    let kind = if matches!(other, PressureSpec::Table(_)) {
                        "a measured table"
                    } else {
                        "computed from a charge"
                    };
                    return Err(format!(
                        "`{}` is a coefficient of the pressure polynomial, but the gun's pressure is {kind}",
                        self.path
                    ));
                }
            },
            (Access::Optional(i), FieldValue::Num(x)) => *[&mut gun.t_g, &mut gun.omega][i] = Some(*x),
            (Access::Charge(c), value) => {
                let PressureSpec::InteriorBallistics(ib) = &mut gun.pressure else {
                    return Err(format!(
                        "`{}` is a field of the charge, but the gun's pressure is not interior ballistics; give `pressure` as {{\"interior_ballistics\": …}}",
                        self.path
                    ));
                };
                let ch = &mut ib.interior_ballistics;
                let n = ch.powders.len();
                let missing = || format!("`{}`: the charge has {n} powder(s), numbered from 0", self.path);
                match (c, value) {
                    (ChargeAccess::Top(i), FieldValue::Num(x)) => match ch.top(i) {
                        TopSlot::Value(v) => *v = *x,
                        TopSlot::Optional(v) => *v = Some(*x),
                    },
                    (ChargeAccess::Igniter(i), FieldValue::Num(x)) => *ch.igniter.slot(i) = *x,
                    (ChargeAccess::Powder(i, j), FieldValue::Num(x)) => {
                        *ch.powders.get_mut(i).ok_or_else(missing)?.slot(j) = Some(*x)
                    }
                    (ChargeAccess::PowderName(i), FieldValue::Str(s)) => {
                        ch.powders.get_mut(i).ok_or_else(missing)?.powder = Some(s.clone())
                    }
                    (_, v) => return self.check(v),
                }
            }
            (Access::Hydraulic(i), FieldValue::Num(x)) => match &mut gun.recoil {
                RecoilSpec::Hydraulic { F_f0, k_f, F_T, K_b, K_cb } => *[F_f0, k_f, F_T, K_b, K_cb][i] = *x,
                other => {
                    return Err(format!(
                        "`{}` is a parameter of the hydraulic recoil model, but the gun's recoil model is {}",
                        self.path,
                        other.model_name()
                    ))
                }
            },
            (Access::BoreMoment, FieldValue::Str(s)) => {
                gun.bore_moment = if s == "gas_momentum" { BoreMoment::GasMomentum } else { BoreMoment::Paper }
            }
            (Access::ProjectileInertia, FieldValue::Str(s)) => {
                gun.projectile_inertia = match s.as_str() {
                    "rigid_body" => ProjectileInertia::RigidBody,
                    "none" => ProjectileInertia::None,
                    _ => ProjectileInertia::Paper,
                }
            }
            (Access::RecoilModel, FieldValue::Str(s)) => {
                if s != gun.recoil.model_name() {
                    gun.recoil = if s == "locked" {
                        RecoilSpec::Locked
                    } else {
                        serde_json::from_value(super::spec::paper()["recoil"].clone())
                            .expect("the preset's recoil is valid")
                    };
                }
            }
            (_, v) => return self.check(v),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{FieldValue, Values};

    #[test]
    fn values_keep_each_field_s_values_by_position_numbers_as_numbers() {
        let num = |x: f64| FieldValue::Num(x);
        let name = |s: &str| FieldValue::Str(s.into());
        let mut v =
            Values::from_columns(3, vec![vec![num(1.0), num(2.0), num(-0.0)], vec![name("a"), num(5.0), name("c")]]);
        assert_eq!((v.len(), v.is_empty()), (3, false));
        assert_eq!(v.row(1), vec![num(2.0), num(5.0)]);
        assert_eq!(v.get(2, 0).key(), num(0.0).key());
        assert_eq!(v.column(1).collect::<Vec<_>>(), vec![name("a"), num(5.0), name("c")]);
        // A numeric field given a name, and a field of names made numeric.
        v.set_column(0, vec![name("x"), num(7.0), num(8.0)]).unwrap();
        v.set_column(1, vec![num(4.0), num(5.0), num(6.0)]).unwrap();
        assert_eq!(v.row(0), vec![name("x"), num(4.0)]);
        assert!(v.set_column(1, vec![num(1.0)]).is_err() && v.set_column(2, vec![num(1.0); 3]).is_err());
        let mut w = Values::new(2);
        w.push_numbers(vec![0.5, 1.5]);
        w.push_values(vec![name("p"), name("q")]);
        assert_eq!(w.row(1), vec![num(1.5), name("q")]);
        assert_eq!(Values::single(vec![num(1.0), num(-1.0)]).column(0).count(), 2);
    }
}
