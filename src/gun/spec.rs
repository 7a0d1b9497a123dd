//! The gun description as it is written in JSON: the serde mirror of the
//! input, the built-in `paper` preset and the override rules (`--set`, gun
//! files). Nothing here checks physics; [`super::Gun::from_spec`] does.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use super::GunError;

/// `bore_moment`: how much of the bore force's moment acts on the cradle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BoreMoment {
    /// κ = 1/(1 + ω/2m) in the bore and 0 after exit (the paper's eqs. 8, 15).
    Paper,
    /// κ = 1 at all times: adds the propellant gas's angular momentum.
    GasMomentum,
}

/// `projectile_inertia`: sign σ of the projectile's term in J(t).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ProjectileInertia {
    /// σ = −1, as the paper's eq. (14) subtracts it.
    Paper,
    /// σ = +1: the projectile adds m·x_p² like any rigid mass.
    RigidBody,
    /// σ = 0: ignored (used for the eq. 19 check).
    None,
}

impl BoreMoment {
    pub fn name(self) -> &'static str {
        match self {
            BoreMoment::Paper => "paper",
            BoreMoment::GasMomentum => "gas_momentum",
        }
    }
}

impl ProjectileInertia {
    pub fn name(self) -> &'static str {
        match self {
            ProjectileInertia::Paper => "paper",
            ProjectileInertia::RigidBody => "rigid_body",
            ProjectileInertia::None => "none",
        }
    }
}

/// `recoil`: the recoil-resistance law F_R.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "model", rename_all = "lowercase", deny_unknown_fields)]
pub enum RecoilSpec {
    /// Hydraulic brake + recuperator + friction (`docs/model.md`, section 3).
    Hydraulic { F_f0: f64, k_f: f64, F_T: f64, K_b: f64, K_cb: f64 },
    /// No recoil: X = V = 0 always.
    Locked,
    /// Measured F_R(t), interpolated linearly in time. (In a file it may
    /// also be `{"model": "table", "csv": "FILE", "t": "COLUMN", "F_R":
    /// "COLUMN"}`, FILE relative to the file that names it.)
    Table { t: Vec<f64>, F_R: Vec<f64> },
}

impl RecoilSpec {
    pub fn model_name(&self) -> &'static str {
        match self {
            RecoilSpec::Hydraulic { .. } => "hydraulic",
            RecoilSpec::Locked => "locked",
            RecoilSpec::Table { .. } => "table",
        }
    }
}

/// `pressure`: the bore pressure p(t) up to the projectile's exit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum PressureSpec {
    /// The six coefficients a0..a5 of p(t) = a0 + a1·t + … + a5·t⁵ (Pa,
    /// Pa/s, …).
    Polynomial([f64; 6]),
    /// A measured p(t), linear between its nodes; every node before t_g is
    /// a hard stop of the integrator. (In a file it may also be given as
    /// `{"csv": "FILE", "t": "COLUMN", "p": "COLUMN"}`, FILE relative to the
    /// file that names it; it is read into this form.)
    Table(PressureTableSpec),
    /// The pressure computed from the charge (`docs/model.md`, section 11).
    InteriorBallistics(InteriorBallisticsSpec),
}

/// `{"interior_ballistics": {...}}`: the charge whose gas drives the
/// projectile; t_g and ω follow from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InteriorBallisticsSpec {
    pub interior_ballistics: ChargeSpec,
}

/// The charge and chamber (`docs/model.md`, section 11), SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ChargeSpec {
    /// Chamber volume W0, m³.
    pub chamber_volume: f64,
    /// The projectile's travel to the muzzle L, m.
    pub travel: f64,
    /// Shot-start pressure p0, Pa (default 30e6).
    #[serde(default = "default_shot_start_pressure")]
    pub shot_start_pressure: f64,
    /// Charge temperature T0, K (default 293.15).
    #[serde(default = "default_charge_temperature")]
    pub charge_temperature: f64,
    /// The igniter gas (every field has a default).
    #[serde(default)]
    pub igniter: IgniterSpec,
    /// One to three powders, each a bundled one by name (`{"powder": "14/7",
    /// "omega": 5.5}`, any field overridden) or every field inline.
    pub powders: Vec<PowderSpec>,
    /// β of the after-effect relation b = (β − 0.5)·ω·v(t_g)/F(t_g); when
    /// given it replaces the gun's `b`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after_effect_beta: Option<f64>,
}

fn default_shot_start_pressure() -> f64 {
    30e6
}

fn default_charge_temperature() -> f64 {
    293.15
}

/// The igniter gas, SI units.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IgniterSpec {
    /// Igniter pressure p_ig in the chamber's free volume, Pa (default 1e6).
    #[serde(default = "ig_pressure")]
    pub pressure: f64,
    /// Impetus f_ig, J/kg (default 260e3).
    #[serde(default = "ig_f")]
    pub f: f64,
    /// Covolume b_ig, m³/kg (default 6e-4).
    #[serde(default = "ig_b")]
    pub b: f64,
    /// Adiabatic index k_ig (default 1.22).
    #[serde(default = "ig_k")]
    pub k: f64,
    /// Gas temperature T_ig, K (default 2427).
    #[serde(default = "ig_t")]
    pub T: f64,
}

fn ig_pressure() -> f64 {
    1e6
}
fn ig_f() -> f64 {
    260e3
}
fn ig_b() -> f64 {
    6e-4
}
fn ig_k() -> f64 {
    1.22
}
fn ig_t() -> f64 {
    2427.0
}

impl Default for IgniterSpec {
    fn default() -> Self {
        IgniterSpec { pressure: ig_pressure(), f: ig_f(), b: ig_b(), k: ig_k(), T: ig_t() }
    }
}

/// One powder: a bundled one by `powder` name with any field overridden,
/// or every field given (ν defaults to 1; μ1, μ2, κ2, λ2, k_I, k_f to 0).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PowderSpec {
    /// A bundled powder's name (`"14/7"`, `"18/1 tr"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub powder: Option<String>,
    /// Mass ω_i, kg (always required).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega: Option<f64>,
    /// Impetus at 293.15 K, J/kg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f: Option<f64>,
    /// Covolume, m³/kg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<f64>,
    /// Density δ, kg/m³.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta: Option<f64>,
    /// Adiabatic index (> 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k: Option<f64>,
    /// Flame temperature, K.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub T_p: Option<f64>,
    /// Pressure impulse of burning at 293.15 K, Pa·s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub I_e: Option<f64>,
    /// Burning-law exponent ν.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nu: Option<f64>,
    /// Relative thickness at complete burning (≥ 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z_e: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kappa_1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu_1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kappa_2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu_2: Option<f64>,
    /// Temperature coefficient of I_e, 1/K.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_I: Option<f64>,
    /// Temperature coefficient of f, 1/K.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_f: Option<f64>,
}

/// The numeric fields of a powder, in [`PowderSpec`]'s order.
pub const POWDER_FIELDS: [&str; 17] = [
    "omega", "f", "b", "delta", "k", "T_p", "I_e", "nu", "z_e", "kappa_1", "lambda_1", "mu_1", "kappa_2", "lambda_2",
    "mu_2", "k_I", "k_f",
];

/// The numeric fields of the charge itself and of its igniter.
pub const CHARGE_FIELDS: [&str; 5] =
    ["chamber_volume", "travel", "shot_start_pressure", "charge_temperature", "after_effect_beta"];
pub const IGNITER_FIELDS: [&str; 5] = ["pressure", "f", "b", "k", "T"];

impl PowderSpec {
    /// The field [`POWDER_FIELDS`]`[i]`.
    pub fn slot(&mut self, i: usize) -> &mut Option<f64> {
        match i {
            0 => &mut self.omega,
            1 => &mut self.f,
            2 => &mut self.b,
            3 => &mut self.delta,
            4 => &mut self.k,
            5 => &mut self.T_p,
            6 => &mut self.I_e,
            7 => &mut self.nu,
            8 => &mut self.z_e,
            9 => &mut self.kappa_1,
            10 => &mut self.lambda_1,
            11 => &mut self.mu_1,
            12 => &mut self.kappa_2,
            13 => &mut self.lambda_2,
            14 => &mut self.mu_2,
            15 => &mut self.k_I,
            _ => &mut self.k_f,
        }
    }

    /// The value of [`POWDER_FIELDS`]`[i]` as given.
    pub fn given(&self, i: usize) -> Option<f64> {
        [
            self.omega,
            self.f,
            self.b,
            self.delta,
            self.k,
            self.T_p,
            self.I_e,
            self.nu,
            self.z_e,
            self.kappa_1,
            self.lambda_1,
            self.mu_1,
            self.kappa_2,
            self.lambda_2,
            self.mu_2,
            self.k_I,
            self.k_f,
        ][i]
    }
}

impl ChargeSpec {
    /// The field [`CHARGE_FIELDS`]`[i]` (the optional β as an option).
    pub fn top(&mut self, i: usize) -> TopSlot<'_> {
        match i {
            0 => TopSlot::Value(&mut self.chamber_volume),
            1 => TopSlot::Value(&mut self.travel),
            2 => TopSlot::Value(&mut self.shot_start_pressure),
            3 => TopSlot::Value(&mut self.charge_temperature),
            _ => TopSlot::Optional(&mut self.after_effect_beta),
        }
    }
}

/// A charge field's place: always set, or optional.
pub enum TopSlot<'a> {
    Value(&'a mut f64),
    Optional(&'a mut Option<f64>),
}

impl IgniterSpec {
    /// The field [`IGNITER_FIELDS`]`[i]`.
    pub fn slot(&mut self, i: usize) -> &mut f64 {
        match i {
            0 => &mut self.pressure,
            1 => &mut self.f,
            2 => &mut self.b,
            3 => &mut self.k,
            _ => &mut self.T,
        }
    }
}

/// `{"table": {"t": [...], "p": [...]}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PressureTableSpec {
    pub table: PressureTable,
}

/// Times (s, strictly increasing, the first ≤ 0, the last ≥ t_g) and
/// pressures (Pa) of a measured p(t).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PressureTable {
    pub t: Vec<f64>,
    pub p: Vec<f64>,
}

/// Schema only: the forms `pressure` takes in a file.
#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum PressureSchema {
    /// The six coefficients a0..a5 of p(t) = a0 + a1·t + … + a5·t⁵ (Pa, Pa/s, …).
    Polynomial([f64; 6]),
    /// A measured p(t), linear between its nodes (t strictly increasing, the
    /// first ≤ 0, the last ≥ t_g).
    Table(PressureTableSpec),
    /// A measured p(t) read from a CSV file (relative to the file naming it).
    Csv(PressureCsvSchema),
    /// The pressure computed from the charge (interior ballistics).
    InteriorBallistics(InteriorBallisticsSpec),
}

#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(deny_unknown_fields)]
struct PressureCsvSchema {
    /// The CSV file, relative to the file that names it.
    csv: String,
    /// The column of times, s.
    t: String,
    /// The column of pressures, Pa.
    p: String,
}

/// Schema only: the forms `recoil` takes in a file.
#[allow(dead_code, non_snake_case)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum RecoilSchema {
    Law(RecoilSpec),
    /// A measured F_R(t) read from a CSV file (relative to the file naming it).
    Csv {
        model: RecoilTableName,
        /// The CSV file, relative to the file that names it.
        csv: String,
        /// The column of times, s.
        t: String,
        /// The column of recoil forces, N.
        F_R: String,
    },
}

#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(rename_all = "lowercase")]
enum RecoilTableName {
    Table,
}

/// Every field of the gun JSON, SI units, symbol names as in the paper.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GunSpec {
    /// Projectile mass m, kg.
    pub m: f64,
    /// Recoiling-part mass M, kg.
    pub M: f64,
    /// Propellant charge mass ω, kg (computed from the charge, and not
    /// given, with interior ballistics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega: Option<f64>,
    /// Bore cross-section A, m².
    pub A: f64,
    /// Inertia of the elevating part about the trunnion at t = 0, kg·m².
    pub J_k0: f64,
    /// Radius of curvature of the bore ρ, m.
    pub rho: f64,
    /// Elevation (firing) angle φ, rad.
    pub phi: f64,
    /// Secondary-work coefficient φ1 (cancels in the paper's relation).
    pub phi1: f64,
    /// After-effect time constant b, s.
    pub b: f64,
    /// Elevating-gear stiffness k, N·m/rad.
    pub k: f64,
    /// Bore axis above the recoiling part's CG, m.
    pub e: f64,
    /// Recoiling part's CG above the trunnion axis, m.
    pub d: f64,
    /// Bore pressure: the polynomial's coefficients a0..a5 (Pa, Pa/s, …,
    /// Pa/s⁵), or a measured table.
    #[schemars(with = "PressureSchema")]
    pub pressure: PressureSpec,
    /// Projectile exit time t_g, s (computed from the charge, and not
    /// given, with interior ballistics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_g: Option<f64>,
    /// Initial damping ratio ζ0 (exclusive with `c`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zeta: Option<f64>,
    /// Trunnion friction coefficient c, N·m·s/rad (exclusive with `zeta`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<f64>,
    /// Balancer moment ΔM, N·m.
    pub delta_M: f64,
    /// Axial position of the recoiling part's CG at t = 0, m.
    pub x_R0: f64,
    /// Axial position of the projectile at t = 0, m.
    pub x_p0: f64,
    /// Initial backlash angle γ0, rad.
    pub gamma0: f64,
    /// Initial angular velocity γ̇0, rad/s.
    pub gamma_dot0: f64,
    /// Gravitational acceleration g, m/s².
    pub g: f64,
    /// Free play of the elevating gear above the rest position before the
    /// muzzle-up flank engages, rad (≥ 0; 0 with `clearance_down` = 0 is the
    /// linear gear).
    #[serde(default)]
    pub clearance_up: f64,
    /// Free play below the rest position before the muzzle-down flank
    /// engages, rad (≥ 0; 0 when the unbalanced weight holds the teeth on it).
    #[serde(default)]
    pub clearance_down: f64,
    pub bore_moment: BoreMoment,
    pub projectile_inertia: ProjectileInertia,
    #[schemars(with = "RecoilSchema")]
    pub recoil: RecoilSpec,
}

/// Names of the built-in presets.
pub const PRESETS: &[&str] = &["paper", "physical"];

/// The `paper` preset: Table 1 of the paper plus the stated assumptions
/// (`docs/model.md`, section 4).
pub fn paper() -> Value {
    json!({
        "m": 15.6,
        "M": 1550.0,
        "omega": 5.5,
        "A": 0.00785,
        "J_k0": 2155.0,
        "rho": 1000.0,
        "phi": std::f64::consts::FRAC_PI_4,
        "phi1": 1.02,
        "b": 0.01,
        "k": 1.8e7,
        "e": 0.03,
        "d": 0.03,
        "pressure": [5.55e7, -8.56e10, 1.68e14, -5.54e16, 6.79e18, -2.88e20],
        "t_g": 9.0e-3,
        "zeta": 0.1,
        "delta_M": 0.0,
        "x_R0": 0.0,
        "x_p0": 0.0,
        "gamma0": 0.0,
        "gamma_dot0": 0.0,
        "g": 9.80665,
        "clearance_up": 0.0,
        "clearance_down": 0.0,
        "bore_moment": "paper",
        "projectile_inertia": "paper",
        "recoil": paper_hydraulic(),
    })
}

fn paper_hydraulic() -> Value {
    json!({"model": "hydraulic", "F_f0": 20000.0, "k_f": 40000.0, "F_T": 3000.0, "K_b": 2000.0, "K_cb": 20000.0})
}

/// The `physical` preset: the paper's numbers with the two readings a
/// rigid-body model of the mount makes instead of the paper's
/// (`docs/model.md`, section 2): the propellant gas's angular momentum
/// included (`bore_moment = gas_momentum`, κ = 1: the classical couple
/// F·e + F_R·d) and the projectile counted in the inertia like any rigid
/// mass (`projectile_inertia = rigid_body`, σ = +1, where the paper's eq. 14
/// subtracts it).
pub fn physical() -> Value {
    let mut v = paper();
    v["bore_moment"] = json!("gas_momentum");
    v["projectile_inertia"] = json!("rigid_body");
    v
}

/// A preset by name, as a JSON object.
pub fn preset(name: &str) -> Option<Value> {
    match name {
        "paper" => Some(paper()),
        "physical" => Some(physical()),
        _ => None,
    }
}

/// Applies an object of overrides onto a full gun JSON object.
///
/// Rules: setting `zeta` drops `c` and vice versa (both in one override is
/// kept, so validation can say so); a `recoil` object with a different
/// `model` replaces the recoil law, keeping only fields the new model has
/// (switching to `hydraulic` fills its parameters from the `paper` preset);
/// everything else replaces the value of the same key.
pub fn apply_overrides(gun: &mut Value, over: &Value, origin: &str) -> Result<(), GunError> {
    let over = over.as_object().ok_or_else(|| GunError::Field {
        path: origin.to_string(),
        msg: format!("expected a JSON object of gun fields, got {over}"),
    })?;
    let obj = gun.as_object_mut().expect("a gun is a JSON object");
    for (key, value) in over {
        match key.as_str() {
            "zeta" if !over.contains_key("c") => {
                obj.remove("c");
            }
            "c" if !over.contains_key("zeta") => {
                obj.remove("zeta");
            }
            _ => {}
        }
        if key == "recoil" {
            merge_recoil(obj, value)?;
        } else if value.is_null() {
            obj.remove(key);
        } else {
            obj.insert(key.clone(), value.clone());
        }
    }
    // A charge computes t_g and ω: the preset's values go; ones given
    // explicitly (by this override, or by a lower layer with another value
    // than the preset's) stay, and are refused with the charge, naming both.
    if over.get("pressure").is_some_and(is_interior_ballistics) {
        let preset = paper();
        for k in COMPUTED_BY_CHARGE {
            if !over.contains_key(k) && obj.get(k) == preset.get(k) {
                obj.remove(k);
            }
        }
    }
    Ok(())
}

/// The gun fields a charge computes.
pub const COMPUTED_BY_CHARGE: [&str; 2] = ["t_g", "omega"];

/// Whether a `pressure` value is the interior-ballistics form.
pub fn is_interior_ballistics(p: &Value) -> bool {
    p.get("interior_ballistics").is_some()
}

fn merge_recoil(obj: &mut Map<String, Value>, over: &Value) -> Result<(), GunError> {
    let over = over.as_object().ok_or_else(|| GunError::Field {
        path: "recoil".into(),
        msg: format!(
            "expected an object such as {{\"model\": \"locked\"}}, got {over}; the models are hydraulic, locked, table"
        ),
    })?;
    let current = obj.get("recoil").and_then(Value::as_object).cloned().unwrap_or_default();
    let current_model = current.get("model").cloned().unwrap_or(Value::Null);
    let new_model = over.get("model").cloned().unwrap_or_else(|| current_model.clone());
    let mut merged = if new_model == current_model {
        current
    } else {
        let mut base = Map::new();
        if new_model == json!("hydraulic") {
            base = paper_hydraulic().as_object().cloned().unwrap_or_default();
        }
        base
    };
    for (k, v) in over {
        merged.insert(k.clone(), v.clone());
    }
    merged.insert("model".into(), new_model);
    obj.insert("recoil".into(), Value::Object(merged));
    Ok(())
}

/// Parses the VALUE of `--set KEY=VALUE`: a JSON value, or else a bare string.
pub fn parse_value(path: &str, raw: &str) -> Result<Value, GunError> {
    if let Ok(v) = serde_json::from_str::<Value>(raw) {
        return Ok(v);
    }
    if let Ok(x) = raw.trim().parse::<f64>() {
        if !x.is_finite() {
            return Err(GunError::Field {
                path: path.to_string(),
                msg: format!("non-finite number `{raw}`; give a finite value in SI units"),
            });
        }
    }
    Ok(Value::String(raw.to_string()))
}

/// Sets one field by dotted path (`k`, `recoil.K_b`, `pressure.2`).
pub fn set_field(gun: &mut Value, path: &str, value: Value) -> Result<(), GunError> {
    let parts: Vec<&str> = path.split('.').collect();
    match parts.as_slice() {
        [key] if !key.is_empty() => {
            check_known(gun, key, path)?;
            apply_overrides(gun, &json!({ *key: value }), path)
        }
        ["recoil", field] if !field.is_empty() => apply_overrides(gun, &json!({ "recoil": { *field: value } }), path),
        ["pressure", "interior_ballistics", rest @ ..] if !rest.is_empty() => {
            if super::field::Field::resolve(path).is_none() {
                return Err(GunError::Field {
                    path: path.to_string(),
                    msg: format!(
                        "no such charge field; the charge has {}, igniter.<{}> and powders.<i>.<powder, {}>",
                        CHARGE_FIELDS.join(", "),
                        IGNITER_FIELDS.join(", "),
                        POWDER_FIELDS.join(", ")
                    ),
                });
            }
            let Some(mut at) = gun.get_mut("pressure").and_then(|p| p.get_mut("interior_ballistics")) else {
                return Err(GunError::Field {
                    path: path.to_string(),
                    msg: "is a field of the charge, but the gun's pressure is not interior ballistics; set `pressure` to {\"interior_ballistics\": {...}} first".into(),
                });
            };
            for (j, part) in rest.iter().enumerate() {
                let last = j + 1 == rest.len();
                let next = match at {
                    Value::Array(a) => {
                        let n = a.len();
                        let i: usize = part.parse().ok().filter(|i| *i < n).ok_or_else(|| GunError::Field {
                            path: path.to_string(),
                            msg: format!(
                                "the charge has {n} powder(s): use powders.0 .. powders.{}",
                                n.saturating_sub(1)
                            ),
                        })?;
                        &mut a[i]
                    }
                    Value::Object(o) => {
                        if last {
                            o.insert(part.to_string(), value);
                            return Ok(());
                        }
                        o.entry(part.to_string()).or_insert_with(|| json!({}))
                    }
                    _ => {
                        return Err(GunError::Field {
                            path: path.to_string(),
                            msg: "the charge is not an object here".into(),
                        })
                    }
                };
                at = next;
            }
            Ok(())
        }
        ["pressure", index] => {
            let i: usize = index.parse().ok().filter(|i| *i < 6).ok_or_else(|| GunError::Field {
                path: path.to_string(),
                msg: format!("`pressure` has the six coefficients a0..a5; use pressure.0 .. pressure.5, not `{index}`"),
            })?;
            if !gun["pressure"].is_array() {
                return Err(GunError::Field {
                    path: path.to_string(),
                    msg: "`pressure` is a measured table, which has no coefficients; set `pressure` as a whole (a list of six coefficients or a table)".into(),
                });
            }
            gun["pressure"][i] = value;
            Ok(())
        }
        _ => Err(GunError::Field {
            path: path.to_string(),
            msg: format!(
                "no such gun field; the nested fields are recoil.<field> and pressure.<0-5>; known fields: {}",
                known_fields()
            ),
        }),
    }
}

fn check_known(gun: &Value, key: &str, path: &str) -> Result<(), GunError> {
    let known = gun.get(key).is_some() || key == "zeta" || key == "c" || COMPUTED_BY_CHARGE.contains(&key);
    if known {
        Ok(())
    } else {
        Err(GunError::Field {
            path: path.to_string(),
            msg: format!("no such gun field{}; known fields: {}", did_you_mean(key), known_fields()),
        })
    }
}

/// ` (did you mean `zeta`?)` for a key a letter or two off a known field
/// (`zeat`), else nothing.
fn did_you_mean(key: &str) -> String {
    let mut names: Vec<String> = paper().as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
    names.push("c".into());
    crate::error::did_you_mean(key, names.iter().map(String::as_str))
}

/// The message for a field path a study, fit or optimisation file names
/// that no gun has: the nearest spelling and the fields there are
/// (`recoil.model` among them only where a non-numeric field is allowed).
pub fn unknown_field(name: &str, with_model: bool) -> String {
    format!(
        "unknown gun field `{name}`{}; fields are {} and the nested recoil.<F_f0|k_f|F_T|K_b|K_cb{}>, pressure.<0-5>",
        crate::error::did_you_mean(name, field_paths().iter().map(String::as_str)),
        known_fields(),
        if with_model { "|model" } else { "" }
    )
}

/// Every gun field path a sweep, `set` or fit may name, for a suggestion:
/// the top-level fields, `recoil.<field>` and `pressure.<0-5>`.
fn field_paths() -> Vec<String> {
    let mut names: Vec<String> = paper().as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
    names.push("c".into());
    names.extend(["F_f0", "k_f", "F_T", "K_b", "K_cb", "model"].iter().map(|f| format!("recoil.{f}")));
    names.extend((0..6).map(|i| format!("pressure.{i}")));
    names
}

/// The top-level gun fields, in documentation order.
pub fn known_fields() -> String {
    let mut names: Vec<String> = paper().as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
    names.push("c".into());
    names.join(", ")
}

/// Deserializes a full gun JSON object, naming the path of any bad field.
pub fn parse(gun: &Value) -> Result<GunSpec, GunError> {
    if let Some(p) = gun.get("pressure") {
        check_pressure_form(p)?;
    }
    if let Some(r) = gun.get("recoil") {
        check_recoil_fields(r)?;
    }
    serde_path_to_error::deserialize(gun).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string().replace("expected f64", "expected a number in SI units");
        let hint = if path.starts_with("recoil") {
            "the recoil models are {\"model\": \"hydraulic\", \"F_f0\", \"k_f\", \"F_T\", \"K_b\", \"K_cb\"}, {\"model\": \"locked\"} and {\"model\": \"table\", \"t\": [s], \"F_R\": [N]}"
        } else {
            "`backlash gun` prints every field with its current value"
        };
        GunError::Field { path: if path == "." { "gun".into() } else { path }, msg: format!("{inner}; {hint}") }
    })
}

/// The fields of each recoil model (besides `model`).
const RECOIL_FIELDS: [(&str, &[&str]); 3] =
    [("hydraulic", &["F_f0", "k_f", "F_T", "K_b", "K_cb"]), ("locked", &[]), ("table", &["t", "F_R"])];

/// A recoil field the model does not have is refused, with the message a
/// study gives for it (serde would drop it silently for `locked`, whose
/// variant has no fields): the gun file, `--set` and a study's `set` are
/// checked alike.
fn check_recoil_fields(r: &Value) -> Result<(), GunError> {
    let (Some(obj), Some(model)) = (r.as_object(), r.get("model").and_then(Value::as_str)) else {
        return Ok(()); // serde names what is missing or malformed
    };
    let Some((_, fields)) = RECOIL_FIELDS.iter().find(|(m, _)| *m == model) else {
        return Ok(());
    };
    let hydraulic = RECOIL_FIELDS[0].1;
    if let Some(key) = obj.keys().find(|k| k.as_str() != "model" && !fields.contains(&k.as_str())) {
        let msg = if hydraulic.contains(&key.as_str()) {
            format!(
                "`recoil.{key}` is a hydraulic recoil parameter, but the gun's recoil model is {model}; remove it, or \
                 set recoil.model=hydraulic"
            )
        } else {
            let has = if fields.is_empty() { "no fields".to_string() } else { fields.join(", ") };
            let hint = crate::error::did_you_mean(key, fields.iter().copied());
            format!("`recoil.{key}` is not a field of the {model} recoil model{hint} (it has {has})")
        };
        return Err(GunError::Field { path: format!("recoil.{key}"), msg });
    }
    Ok(())
}

const PRESSURE_FORMS: &str = "`pressure` is the six polynomial coefficients [a0, …, a5] (Pa, Pa/s, …), {\"table\": {\"t\": [s], \"p\": [Pa]}}, {\"csv\": \"FILE\", \"t\": \"COLUMN\", \"p\": \"COLUMN\"} or {\"interior_ballistics\": {\"chamber_volume\": m³, \"travel\": m, \"powders\": [{\"powder\": \"14/7\", \"omega\": kg}]}}";

/// The pressure's form, checked before serde (whose message for an
/// untagged enum names neither the path nor the fix).
fn check_pressure_form(p: &Value) -> Result<(), GunError> {
    let bad = |path: &str, msg: String| Err(GunError::Field { path: path.to_string(), msg });
    let numbers = |path: &str, v: &Value| -> Result<(), GunError> {
        match v.as_array() {
            None => bad(path, format!("expected a list of numbers, got {v}")),
            Some(a) => match a.iter().position(|x| !x.is_number()) {
                Some(i) => bad(&format!("{path}.{i}"), format!("expected a number in SI units, got {}", a[i])),
                None => Ok(()),
            },
        }
    };
    match p {
        Value::Array(a) if a.len() == 6 => numbers("pressure", p),
        Value::Array(a) => bad(
            "pressure",
            format!("the polynomial has the six coefficients a0..a5, got {} values; {PRESSURE_FORMS}", a.len()),
        ),
        Value::Object(o) if o.contains_key("csv") => bad(
            "pressure.csv",
            "a CSV table is read where the file naming it is read, relative to that file; give it in a gun, study or fit file, or with --set".into(),
        ),
        Value::Object(o) if o.len() == 1 && o.contains_key("interior_ballistics") => {
            serde_path_to_error::deserialize::<_, InteriorBallisticsSpec>(p).map(|_| ()).map_err(|e| {
                let path = e.path().to_string();
                let inner = e.into_inner().to_string().replace("expected f64", "expected a number in SI units");
                GunError::Field {
                    path: format!("pressure.{path}"),
                    msg: format!("{inner}; the charge is described in docs/guide/guns.md, *Interior ballistics*"),
                }
            })
        }
        Value::Object(o) if o.len() == 1 && o.contains_key("table") => match o["table"].as_object() {
            Some(t) => {
                if let Some(k) = t.keys().find(|k| *k != "t" && *k != "p") {
                    return bad(&format!("pressure.table.{k}"), "unknown key; a pressure table has `t` (s) and `p` (Pa)".into());
                }
                for k in ["t", "p"] {
                    match t.get(k) {
                        None => return bad(&format!("pressure.table.{k}"), "missing; a pressure table has `t` (s) and `p` (Pa)".to_string()),
                        Some(v) => numbers(&format!("pressure.table.{k}"), v)?,
                    }
                }
                Ok(())
            }
            None => bad("pressure.table", format!("expected {{\"t\": [s], \"p\": [Pa]}}, got {}", o["table"])),
        },
        other => bad("pressure", format!("got {other}; {PRESSURE_FORMS}")),
    }
}

/// Reads the CSV forms of the measured tables in a gun object (a whole gun
/// or an object of overrides) into their inline forms: `pressure`
/// `{"csv", "t", "p"}` becomes `{"table": {"t", "p"}}`, and `recoil`
/// `{"model": "table", "csv", "t", "F_R"}` becomes `{"model": "table", "t",
/// "F_R"}`. FILE is relative to `dir`, the folder of the file that names it.
pub fn read_tables(gun: &mut Value, dir: &std::path::Path) -> Result<(), GunError> {
    let Some(obj) = gun.as_object_mut() else { return Ok(()) };
    if let Some(p) = obj.get_mut("pressure") {
        read_table(p, dir, "pressure", ["t", "p"], |t, v| json!({"table": {"t": t, "p": v}}))?;
    }
    if let Some(r) = obj.get_mut("recoil") {
        read_table(r, dir, "recoil", ["t", "F_R"], |t, v| json!({"model": "table", "t": t, "F_R": v}))?;
    }
    Ok(())
}

fn read_table(
    v: &mut Value,
    dir: &std::path::Path,
    field: &str,
    cols: [&str; 2],
    make: impl Fn(Vec<f64>, Vec<f64>) -> Value,
) -> Result<(), GunError> {
    let Some(o) = v.as_object() else { return Ok(()) };
    let Some(file) = o.get("csv") else { return Ok(()) };
    let err = |key: &str, msg: String| GunError::Field { path: format!("{field}.{key}"), msg };
    let allowed: &[&str] = if field == "recoil" { &["model", "csv", "t", "F_R"] } else { &["csv", "t", "p"] };
    if let Some(k) = o.keys().find(|k| !allowed.contains(&k.as_str())) {
        return Err(err(k, format!("unknown key; a CSV table names the file and its columns: {}", allowed.join(", "))));
    }
    if field == "recoil" && o.get("model").is_some_and(|m| m != "table") {
        return Err(err("csv", "a CSV recoil force is the `table` model: give \"model\": \"table\"".into()));
    }
    let file = file.as_str().ok_or_else(|| err("csv", format!("expected a file name, got {file}")))?;
    let column = |key: &str| -> Result<String, GunError> {
        match o.get(key) {
            Some(Value::String(c)) => Ok(c.clone()),
            Some(other) => Err(err(key, format!("expected the name of a column of `{file}`, got {other}"))),
            None => Err(err(key, format!("missing: name the column of `{file}` that holds it"))),
        }
    };
    let (ct, cv) = (column(cols[0])?, column(cols[1])?);
    let path = dir.join(file);
    let shown = path.display().to_string();
    let table = crate::table::Csv::read(&path, &shown).map_err(|m| err("csv", m))?;
    let t = table.column(&ct).map_err(|m| err(cols[0], m))?;
    let x = table.column(&cv).map_err(|m| err(cols[1], m))?;
    if let Some(i) = (1..t.len()).find(|&i| t[i] <= t[i - 1]) {
        return Err(err(
            cols[0],
            format!(
                "`{shown}` line {}: time {} does not follow {} (line {}); times must increase strictly",
                table.line(i),
                t[i],
                t[i - 1],
                table.line(i - 1)
            ),
        ));
    }
    *v = make(t, x);
    Ok(())
}
