//! Validated expectations (`expect` in a study file): which result column,
//! which axes, which relation. Evaluated after a run by `crate::expect`.

use serde_json::Value;

use super::locate::KeyPath;
use super::spec::{Agg, AggSpec, ExpectSpec, RelationSpec};
use crate::gun::field::FieldValue;
use crate::reductions::Reductions;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    Eq,
    Ne,
    Gt,
    Ge,
    Lt,
    Le,
}

impl Op {
    pub fn symbol(self) -> &'static str {
        match self {
            Op::Eq => "=",
            Op::Ne => "≠",
            Op::Gt => ">",
            Op::Ge => "≥",
            Op::Lt => "<",
            Op::Le => "≤",
        }
    }
}

/// One condition of a filter.
#[derive(Debug, Clone, PartialEq)]
pub enum Cond {
    Cmp { axis: String, op: Op, value: FieldValue },
    SameSign(String, String),
    OppositeSign(String, String),
}

impl std::fmt::Display for Cond {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Cond::Cmp { axis, op, value } => write!(f, "{axis} {} {value}", op.symbol()),
            Cond::SameSign(a, b) => write!(f, "sign({a}) = sign({b})"),
            Cond::OppositeSign(a, b) => write!(f, "sign({a}) ≠ sign({b})"),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Aggregate {
    pub metric: String,
    pub agg: Agg,
    pub filter: Vec<Cond>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Check {
    /// Strictly monotone along `axis` (along |axis| with `magnitude`).
    Monotone {
        metric: String,
        axis: String,
        increasing: bool,
        magnitude: bool,
    },
    SignEquals {
        metric: String,
        axis: String,
    },
    OppositeAtEnds {
        metric: String,
        axis: String,
    },
    Greater {
        left: Aggregate,
        right: Aggregate,
    },
}

impl Check {
    /// The axes this check refers to.
    pub fn involved(&self) -> Vec<String> {
        match self {
            Check::Monotone { axis, .. } | Check::SignEquals { axis, .. } | Check::OppositeAtEnds { axis, .. } => {
                vec![axis.clone()]
            }
            Check::Greater { left, right } => {
                let mut v = Vec::new();
                for c in left.filter.iter().chain(&right.filter) {
                    match c {
                        Cond::Cmp { axis, .. } => v.push(axis.clone()),
                        Cond::SameSign(a, b) | Cond::OppositeSign(a, b) => {
                            v.push(a.clone());
                            v.push(b.clone());
                        }
                    }
                }
                v
            }
        }
    }
}

/// A validated claim.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    pub id: String,
    pub claim: String,
    pub checks: Vec<Check>,
    /// Axes with a separate verdict each, in study axis order.
    pub per: Vec<String>,
}

type Err = (KeyPath, String);

fn metric(path: &KeyPath, m: &str) -> Result<String, Err> {
    if Reductions::COLUMNS.contains(&m) {
        Ok(m.to_string())
    } else {
        Err((
            path.clone(),
            format!(
                "unknown metric `{m}`{}; the result columns are {}",
                crate::error::did_you_mean(m, Reductions::COLUMNS),
                Reductions::COLUMNS.join(", ")
            ),
        ))
    }
}

fn axis(path: &KeyPath, a: &str, axes: &[String]) -> Result<String, Err> {
    if axes.iter().any(|x| x == a) {
        Ok(a.to_string())
    } else {
        Err((path.clone(), format!("`{a}` is not an axis of this study; its axes are {}", list(axes))))
    }
}

fn list(axes: &[String]) -> String {
    if axes.is_empty() {
        "none".into()
    } else {
        axes.join(", ")
    }
}

fn value(path: &KeyPath, v: &Value) -> Result<FieldValue, Err> {
    match v {
        Value::Number(n) => Ok(FieldValue::Num(n.as_f64().unwrap_or(f64::NAN))),
        Value::String(s) => Ok(FieldValue::Str(s.clone())),
        other => Err((path.clone(), format!("expected a number or a name, got {other}"))),
    }
}

fn aggregate(path: &KeyPath, a: &AggSpec, axes: &[String]) -> Result<Aggregate, Err> {
    let mut filter = Vec::new();
    for (key, v) in &a.filter {
        let p = path.clone().key("where").key(key);
        let pair = |v: &Value| -> Result<(String, String), Err> {
            match v.as_array().map(Vec::as_slice) {
                Some([Value::String(x), Value::String(y)]) => Ok((axis(&p, x, axes)?, axis(&p, y, axes)?)),
                _ => Err((p.clone(), format!("expected two axis names, e.g. [\"e\", \"d\"], got {v}"))),
            }
        };
        match key.as_str() {
            "same_sign" => {
                let (x, y) = pair(v)?;
                filter.push(Cond::SameSign(x, y));
            }
            "opposite_sign" => {
                let (x, y) = pair(v)?;
                filter.push(Cond::OppositeSign(x, y));
            }
            _ => {
                let ax = axis(&p, key, axes)?;
                match v {
                    Value::Object(o) => {
                        for (opname, x) in o {
                            let op = match opname.as_str() {
                                "eq" => Op::Eq,
                                "ne" => Op::Ne,
                                "gt" => Op::Gt,
                                "ge" => Op::Ge,
                                "lt" => Op::Lt,
                                "le" => Op::Le,
                                other => {
                                    return Err((
                                        p.clone().key(other),
                                        format!("unknown comparison `{other}`; use eq, ne, gt, ge, lt, le"),
                                    ))
                                }
                            };
                            filter.push(Cond::Cmp { axis: ax.clone(), op, value: value(&p.clone().key(opname), x)? });
                        }
                    }
                    other => filter.push(Cond::Cmp { axis: ax, op: Op::Eq, value: value(&p, other)? }),
                }
            }
        }
    }
    Ok(Aggregate { metric: metric(&path.clone().key("metric"), &a.metric)?, agg: a.agg, filter })
}

fn check(path: &KeyPath, r: &RelationSpec, axes: &[String], named: &[String]) -> Result<Check, Err> {
    let m = |x: &str| metric(&path.clone().key("metric"), x);
    let a = |x: &str| axis(&path.clone().key("axis"), x, axes);
    Ok(match r {
        RelationSpec::Increasing { metric, axis, magnitude } => {
            Check::Monotone { metric: m(metric)?, axis: a(axis)?, increasing: true, magnitude: *magnitude }
        }
        RelationSpec::Decreasing { metric, axis, magnitude } => {
            Check::Monotone { metric: m(metric)?, axis: a(axis)?, increasing: false, magnitude: *magnitude }
        }
        RelationSpec::SignEquals { metric, axis } => Check::SignEquals { metric: m(metric)?, axis: a(axis)? },
        RelationSpec::OppositeAtEnds { metric, axis } => Check::OppositeAtEnds { metric: m(metric)?, axis: a(axis)? },
        RelationSpec::Greater { left, right } => Check::Greater {
            left: aggregate(&path.clone().key("left"), left, named)?,
            right: aggregate(&path.clone().key("right"), right, named)?,
        },
    })
}

/// Validates the `expect` list against the study's axes (in axis order),
/// its sign columns (`e_sign` for `"signs": ["e"]`), which `per` and
/// `where` may name: a verdict per sign, or the cases of one sign; and with
/// a sample `sample_row`, which `per` and `where` may name too (a verdict
/// per sampled gun) but no relation runs along. A relation along a grid
/// axis always holds the sample row fixed (it compares one gun's cases),
/// and by default one verdict pools every row.
pub fn resolve(specs: &[ExpectSpec], axes: &[String], signs: &[String], sampled: bool) -> Result<Vec<Claim>, Err> {
    let extra: Vec<String> = if sampled { vec!["sample_row".to_string()] } else { Vec::new() };
    let named: Vec<String> = axes.iter().chain(signs).chain(&extra).cloned().collect();
    let mut out: Vec<Claim> = Vec::new();
    for (i, e) in specs.iter().enumerate() {
        let path = KeyPath::default().key("expect").index(i);
        if e.id.trim().is_empty() {
            return Err((path.key("id"), "give each expectation a non-empty id".into()));
        }
        if out.iter().any(|c| c.id == e.id) {
            return Err((path.key("id"), format!("id `{}` is used twice", e.id)));
        }
        let mut checks = Vec::new();
        match &e.check {
            super::spec::OneOrMany::One(r) => checks.push(check(&path.clone().key("check"), r, axes, &named)?),
            super::spec::OneOrMany::Many(rs) => {
                if rs.is_empty() {
                    return Err((
                        path.key("check"),
                        "an empty list of checks proves nothing; give at least one".into(),
                    ));
                }
                for (j, r) in rs.iter().enumerate() {
                    checks.push(check(&path.clone().key("check").index(j), r, axes, &named)?);
                }
            }
        }
        // A sign column and its field are one axis: a check on one uses
        // both, so neither splits its verdicts by default (a check along e
        // may still be split by side, `"per": ["e_sign"]`).
        let direct: Vec<String> = checks.iter().flat_map(Check::involved).collect();
        let mut involved = direct.clone();
        for a in direct.clone() {
            match a.strip_suffix("_sign") {
                Some(field) if signs.contains(&a) => involved.push(field.to_string()),
                _ => involved.push(format!("{a}_sign")),
            }
        }
        let per = match &e.per {
            Some(p) => {
                for (j, a) in p.iter().enumerate() {
                    let ap = path.clone().key("per").index(j);
                    axis(&ap, a, &named)?;
                    if direct.contains(a) {
                        return Err((
                            ap,
                            format!("`{a}` is used by the check itself, so it cannot also split the verdicts"),
                        ));
                    }
                }
                named.iter().filter(|a| p.contains(a)).cloned().collect()
            }
            None => axes.iter().filter(|a| !involved.contains(a)).cloned().collect(),
        };
        out.push(Claim { id: e.id.clone(), claim: e.claim.clone(), checks, per });
    }
    Ok(out)
}
