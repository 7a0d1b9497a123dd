//! The study file as written: the serde mirror of the JSON, and its JSON
//! Schema (`backlash schema`). Nothing here checks meaning; `plan` does.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// A study: a base gun, fields set for every case, and the axes swept.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    /// Editor hint; ignored.
    #[serde(rename = "$schema", default, skip_serializing_if = "Option::is_none")]
    pub schema: Option<String>,
    /// Name of the study; results go to `DIR/<name>/`. Letters, digits, `_`, `-`, `.`.
    pub name: String,
    /// One-line title (plots and reports use it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub title: Option<String>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The base gun: a preset name (`"paper"`), a gun file path relative to
    /// the study file, or an inline object of fields overriding `paper`.
    #[serde(default = "default_gun")]
    #[schemars(with = "GunRefSchema")]
    pub gun: Value,
    /// Fields set for every case, by dotted path (`"recoil.K_b"`).
    #[serde(default)]
    pub set: Map<String, Value>,
    /// Full-factorial axes, in file order: field path → values.
    #[serde(default)]
    #[schemars(with = "std::collections::BTreeMap<String, AxisSchema>")]
    pub grid: Map<String, Value>,
    /// A sampling design over gun fields: one block of the expansion, after
    /// grid and zip and before signs (every grid/zip combination gets the
    /// same sample rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample: Option<SampleSpec>,
    /// Fields that also take their negative: each adds an axis (+1, −1).
    #[serde(default)]
    pub signs: Vec<String>,
    /// Groups of equally long value lists that advance together.
    #[serde(default)]
    #[schemars(with = "Vec<std::collections::BTreeMap<String, AxisSchema>>")]
    pub zip: Vec<Map<String, Value>>,
    /// Integration settings.
    #[serde(default)]
    pub simulation: SimulationSpec,
    /// Ask for the sampled γ(t), γ̇(t) of every case in `series.parquet`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub series: Option<SeriesSpec>,
    /// Testable statements about the results, checked after every run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub expect: Vec<ExpectSpec>,
}

/// A sampling design and the law of each sampled field.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SampleSpec {
    pub design: DesignName,
    /// Rows (random, lhs, sobol), base rows (saltelli: each gives D + 2
    /// rows, 2D + 2 with second order) or trajectories (morris: D + 1 rows
    /// each). A power of two for sobol and saltelli.
    pub n: u32,
    /// Seed of every random choice of the design (default 0).
    #[serde(default)]
    pub seed: u64,
    /// sobol, saltelli: seeded scrambling (default true). Unscrambled, row i
    /// is point i + 1 of the Joe–Kuo sequence (its origin dropped).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scramble: Option<bool>,
    /// saltelli: add the BA rows and second-order indices (default false).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second_order: Option<bool>,
    /// morris: grid levels, even (default 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<u32>,
    /// Field path → law, in the order of the design's dimensions.
    #[schemars(with = "std::collections::BTreeMap<String, LawSchema>")]
    pub params: Map<String, Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DesignName {
    /// Seeded independent uniforms.
    Random,
    /// Latin hypercube: n strata per parameter, one point in each.
    Lhs,
    /// Sobol' low-discrepancy points (Joe–Kuo direction numbers).
    Sobol,
    /// Saltelli's cross-sampled matrices, for Sobol' indices.
    Saltelli,
    /// Morris trajectories, for elementary effects.
    Morris,
}

impl DesignName {
    pub fn name(self) -> &'static str {
        match self {
            DesignName::Random => "random",
            DesignName::Lhs => "lhs",
            DesignName::Sobol => "sobol",
            DesignName::Saltelli => "saltelli",
            DesignName::Morris => "morris",
        }
    }
}

/// Schema only: the laws of a sampled field, each mapped from a unit
/// coordinate by its inverse CDF.
#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum LawSchema {
    Uniform {
        uniform: (f64, f64),
    },
    /// Uniform in the logarithm; 0 < lo < hi.
    LogUniform {
        loguniform: (f64, f64),
    },
    /// `[mean, sd]`, optionally truncated to `within: [lo, hi]`.
    Normal {
        normal: (f64, f64),
        #[serde(default)]
        within: Option<(f64, f64)>,
    },
    /// `[lo, mode, hi]`.
    Triangular {
        triangular: (f64, f64, f64),
    },
    /// Equally likely values: numbers or names.
    Choice {
        choice: Vec<NumOrName>,
    },
}

/// One claim: an id, the sentence it tests, and the check that judges it.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExpectSpec {
    /// Short identifier, unique in the study (e.g. `F2a`).
    pub id: String,
    /// The statement being checked, in words (e.g. the paper's sentence).
    pub claim: String,
    /// One relation, or a list of relations that must all hold.
    pub check: OneOrMany<RelationSpec>,
    /// Axes to give a separate verdict for; by default every axis the check
    /// does not involve. Axes neither here nor involved are pooled: the
    /// check must hold for all their values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per: Option<Vec<String>>,
}

/// A single value or a list of them.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum OneOrMany<T> {
    One(T),
    Many(Vec<T>),
}

impl<T> OneOrMany<T> {
    pub fn as_slice(&self) -> &[T] {
        match self {
            OneOrMany::One(x) => std::slice::from_ref(x),
            OneOrMany::Many(v) => v,
        }
    }
}

/// A relation between a result column and the study's axes.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "relation", rename_all = "snake_case", deny_unknown_fields)]
pub enum RelationSpec {
    /// `metric` strictly increases along `axis`, every other axis fixed;
    /// with `magnitude`, along |axis| (a signed axis: "increasing in |e|").
    Increasing {
        metric: String,
        axis: String,
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        magnitude: bool,
    },
    /// `metric` strictly decreases along `axis`, every other axis fixed;
    /// with `magnitude`, along |axis|.
    Decreasing {
        metric: String,
        axis: String,
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        magnitude: bool,
    },
    /// The sign of `metric` equals the sign of the value of `axis`, in every case.
    SignEquals { metric: String, axis: String },
    /// `metric` has opposite, non-zero signs at the smallest and the largest
    /// value of `axis`, every other axis fixed.
    OppositeAtEnds { metric: String, axis: String },
    /// An aggregate over one subset of cases exceeds one over another.
    Greater { left: AggSpec, right: AggSpec },
}

/// A metric aggregated over the cases that pass a filter.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AggSpec {
    pub metric: String,
    pub agg: Agg,
    /// Filter: axis → a value, or `{"gt"|"ge"|"lt"|"le"|"eq"|"ne": x}`;
    /// also `"same_sign": [a, b]` and `"opposite_sign": [a, b]`.
    #[serde(default, rename = "where", skip_serializing_if = "Map::is_empty")]
    pub filter: Map<String, Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Agg {
    Min,
    Max,
    /// max − min
    Spread,
    Mean,
}

fn default_gun() -> Value {
    Value::String("paper".into())
}

/// Horizon and tolerances; unset fields take the engine defaults.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// End of the simulated interval, s (default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_end: Option<f64>,
    /// Relative tolerance (default 1e-8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// Absolute tolerance (default 1e-12).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub atol: Option<f64>,
    /// The accuracy check (default on): a seeded sample of the cases
    /// re-solved alone at 100× tighter tolerances, their deviations recorded.
    /// `false` turns it off; `{"bound": 1e-6}` sets the deviation above which
    /// a run is marked inaccurate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<AccuracySpec>,
}

/// `simulation.accuracy`: on or off, or its bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum AccuracySpec {
    On(bool),
    Settings {
        /// The largest deviation (relative, or to the case's own scale near 0)
        /// that passes (default 1e-6).
        bound: f64,
    },
}

/// Sampling of the time series.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SeriesSpec {
    /// Sampling interval, s (default 1e-4).
    #[serde(default = "default_dt")]
    pub dt: f64,
}

fn default_dt() -> f64 {
    1e-4
}

/// Schema only: the forms an axis takes.
#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum AxisSchema {
    /// Explicit values: numbers, or names for `bore_moment`,
    /// `projectile_inertia`, `recoil.model`.
    List(Vec<NumOrName>),
    /// `[start, stop, n]`: n values evenly spaced, both ends included.
    Linspace { linspace: (f64, f64, u64) },
    /// `[start, stop, n]`: n values evenly spaced in log, both ends included
    /// (start and stop are the end values, not exponents).
    Logspace { logspace: (f64, f64, u64) },
}

#[allow(dead_code)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum NumOrName {
    Num(f64),
    Name(String),
}

/// Schema only: a preset name, a file path, or inline gun fields.
#[allow(dead_code, clippy::large_enum_variant)]
#[derive(JsonSchema)]
#[serde(untagged)]
enum GunRefSchema {
    /// `"paper"` or a gun file path relative to the study file.
    Name(String),
    /// Gun fields overriding `paper`.
    Inline(crate::gun::GunSpec),
}

/// The JSON Schema of study files. Gun fields are all optional there,
/// since a study gives only what it changes.
pub fn json_schema() -> Value {
    let schema = schemars::schema_for!(StudySpec);
    let mut v = serde_json::to_value(&schema).expect("a schema is JSON");
    if let Some(defs) = v.get_mut("$defs").and_then(Value::as_object_mut) {
        if let Some(gun) = defs.get_mut("GunSpec").and_then(Value::as_object_mut) {
            gun.remove("required");
        }
    }
    v
}
