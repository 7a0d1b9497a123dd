//! The fit file as written: the serde mirror of the JSON, and its JSON
//! Schema (`backlash schema --fit`). Nothing here checks meaning; `plan` does.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::study::spec::SimulationSpec;

/// A calibration: a base gun, the fields fitted, and the measured records.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitSpec {
    /// Editor hint; ignored.
    #[serde(rename = "$schema", default, skip_serializing_if = "Option::is_none")]
    pub schema: Option<String>,
    /// Name of the fit; results go to `DIR/<name>/`. Letters, digits, `_`, `-`, `.`.
    pub name: String,
    /// One-line title (the figure uses it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub title: Option<String>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The base gun: a preset name (`"paper"`), a gun file path relative to
    /// the fit file, or an inline object of fields overriding `paper`.
    #[serde(default = "default_gun")]
    pub gun: Value,
    /// Fields set before fitting, by dotted path (`"bore_moment"`).
    #[serde(default)]
    pub set: Map<String, Value>,
    /// The fitted gun fields, by dotted path, in the order reported.
    #[schemars(with = "std::collections::BTreeMap<String, ParamSpec>")]
    pub params: Map<String, Value>,
    /// The measured records: time series (`csv`) and scalar targets (`value`).
    pub data: Vec<DataSpec>,
    /// σ is the data's true standard deviation: the covariance is not
    /// scaled by the reduced χ² (default false, as SciPy's `curve_fit`).
    #[serde(default)]
    pub absolute_sigma: bool,
    /// Starts of the search: `initial`, then Sobol' points in the bounds
    /// (default 8).
    #[serde(default = "default_multistart")]
    pub multistart: u32,
    /// Seed of the Sobol' starts (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Integration settings (defaults: rtol 1e-10, atol 1e-14, t_end 0.5 s:
    /// a fit's model values must be far more accurate than its data).
    #[serde(default)]
    pub simulation: SimulationSpec,
}

fn default_gun() -> Value {
    Value::String("paper".into())
}

fn default_multistart() -> u32 {
    8
}

/// One fitted field.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ParamSpec {
    /// The first start's value, inside the bounds.
    pub initial: f64,
    /// `[lower, upper]`, lower < upper.
    pub bounds: (f64, f64),
    /// `"linear"` (default) or `"log"` (bounds > 0): searched in the logarithm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<ScaleSpec>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ScaleSpec {
    Linear,
    Log,
}

/// A measured record: a time series read from CSV (`csv`, `t`, `column`) or
/// a scalar target (`value`).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// How the dataset is named in the outputs (default: its index in `data`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// A time series: gamma, gamma_dot, s, v, X, V, Mo, F (bore force), F_R
    /// (recoil resistance). A scalar target: any reduction column.
    pub quantity: String,
    /// The CSV file of a time series, relative to the fit file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub csv: Option<String>,
    /// The column of times, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<String>,
    /// The column of measured values, SI units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub column: Option<String>,
    /// The measurement's standard deviation: a number (SI units) or, for a
    /// time series, the name of a column holding one a row.
    #[schemars(with = "SigmaSchema")]
    pub sigma: Value,
    /// `[t0, t1]`: only the rows with t0 ≤ t ≤ t1 are fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<(f64, f64)>,
    /// Fit an additive sensor bias to this series (reported as parameter
    /// `offset:<name or index>`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<bool>,
    /// A scalar target's measured value, SI units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
}

/// Schema only: σ as a number or a column name.
#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum SigmaSchema {
    Value(f64),
    Column(String),
}

/// The JSON Schema of fit files. Gun fields are all optional there, since a
/// fit file gives only what it changes.
pub fn json_schema() -> Value {
    let schema = schemars::schema_for!(FitSpec);
    serde_json::to_value(&schema).expect("a schema is JSON")
}
