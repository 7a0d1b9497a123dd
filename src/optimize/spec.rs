//! The optimisation file as written: the serde mirror of the JSON, and its
//! JSON Schema (`backlash schema --optimize`). Nothing here checks meaning;
//! `plan` does.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::fit::spec::ScaleSpec;
use crate::study::spec::SimulationSpec;

/// A robust design optimisation: the design variables, the uncertainty
/// around every design, what to minimise and the limits to keep.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OptimizeSpec {
    /// Editor hint; ignored.
    #[serde(rename = "$schema", default, skip_serializing_if = "Option::is_none")]
    pub schema: Option<String>,
    /// Name; results go to `DIR/<name>/`. Letters, digits, `_`, `-`, `.`.
    pub name: String,
    /// One-line title (the figure uses it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub title: Option<String>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The base gun: a preset name, a gun file path relative to this file,
    /// or an inline object of fields overriding `paper`.
    #[serde(default = "default_gun")]
    pub gun: Value,
    /// Fields set for every design, by dotted path.
    #[serde(default)]
    pub set: Map<String, Value>,
    /// The design variables: numeric gun fields by dotted path.
    #[schemars(with = "std::collections::BTreeMap<String, VariableSpec>")]
    pub variables: Map<String, Value>,
    /// The cases solved around every design (the same for every design):
    /// the study expansion blocks; in `sample.params` a variable may appear
    /// as `{"relative": LAW}`, its value in each case the variable's × (1 + u).
    #[serde(default)]
    pub uncertain: UncertainSpec,
    /// What is minimised: an aggregate of a reduction over the uncertain cases.
    pub objective: AggregateSpec,
    /// Limits on aggregates: `le` and/or `ge`.
    #[serde(default)]
    pub constraints: Vec<AggregateSpec>,
    /// The search.
    #[serde(default)]
    pub method: MethodSpec,
    /// Integration settings (engine defaults).
    #[serde(default)]
    pub simulation: SimulationSpec,
}

fn default_gun() -> Value {
    Value::String("paper".into())
}

/// One design variable.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VariableSpec {
    /// `[lower, upper]`, lower < upper.
    pub bounds: (f64, f64),
    /// `"linear"` (default) or `"log"` (bounds > 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<ScaleSpec>,
    /// The first start (default: the box's centre on the variable's scale).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<f64>,
}

/// The study expansion blocks around every design.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct UncertainSpec {
    /// Full-factorial axes (as in a study).
    #[serde(default, skip_serializing_if = "Map::is_empty")]
    #[schemars(with = "std::collections::BTreeMap<String, Value>")]
    pub grid: Map<String, Value>,
    /// Groups of equally long lists that advance together.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schemars(with = "Vec<std::collections::BTreeMap<String, Value>>")]
    pub zip: Vec<Map<String, Value>>,
    /// A sampling design (as in a study), with relative laws allowed for
    /// the variables.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample: Option<Value>,
    /// Fields that also take their negative.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub signs: Vec<String>,
}

/// An aggregate of a reduction over the uncertain cases, and for a
/// constraint its limits.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AggregateSpec {
    /// A reduction column: angle metrics are taken by magnitude, `|m|` asks
    /// for the magnitude of any other, `-m` maximises (objective).
    pub metric: String,
    /// `worst`, `mean`, `best`, `quantile` (with `q`), `mean_plus_sd` (with
    /// `k_sd`), `sd` (the standard deviation, n − 1, of the signed values; of
    /// the magnitude for `|m|`), and for constraints `exceedance` (with `gt`
    /// or `lt`).
    pub agg: AggName,
    /// The quantile's level, in (0, 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q: Option<f64>,
    /// How many standard deviations `mean_plus_sd` adds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_sd: Option<f64>,
    /// `exceedance`: the share of the cases with the metric above this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt: Option<f64>,
    /// `exceedance`: the share of the cases with the metric below this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lt: Option<f64>,
    /// Constraint: the aggregate must be at most this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub le: Option<f64>,
    /// Constraint: the aggregate must be at least this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ge: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum AggName {
    Worst,
    Mean,
    Best,
    Quantile,
    MeanPlusSd,
    /// The standard deviation (n − 1): the spread over the uncertain cases.
    Sd,
    Exceedance,
}

impl AggName {
    pub fn name(self) -> &'static str {
        match self {
            AggName::Worst => "worst",
            AggName::Mean => "mean",
            AggName::Best => "best",
            AggName::Quantile => "quantile",
            AggName::MeanPlusSd => "mean_plus_sd",
            AggName::Sd => "sd",
            AggName::Exceedance => "exceedance",
        }
    }
}

/// The search's settings.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MethodSpec {
    /// Starts of COBYLA: `initial` (or the box's centre), then Sobol' points
    /// (default 8).
    #[serde(default = "default_starts")]
    pub starts: u32,
    /// Seed of the Sobol' points (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Most evaluations in all, the scan's included (default 3000).
    #[serde(default = "default_max_evaluations")]
    pub max_evaluations: u32,
    /// Evaluate a Sobol' design of this many points of the box first and
    /// start from its best (default 0: no scan).
    #[serde(default)]
    pub scan: u32,
    /// Points a side of the grid drawn under a two-variable figure (default
    /// 41; 0 draws none).
    #[serde(default = "default_landscape")]
    pub landscape: u32,
}

impl Default for MethodSpec {
    fn default() -> Self {
        MethodSpec {
            starts: default_starts(),
            seed: 0,
            max_evaluations: default_max_evaluations(),
            scan: 0,
            landscape: default_landscape(),
        }
    }
}

fn default_starts() -> u32 {
    8
}

fn default_max_evaluations() -> u32 {
    3000
}

fn default_landscape() -> u32 {
    41
}

/// The JSON Schema of optimisation files.
pub fn json_schema() -> Value {
    let schema = schemars::schema_for!(OptimizeSpec);
    serde_json::to_value(&schema).expect("a schema is JSON")
}
