//! `backlash rank`: the layouts of a study's results, best first.

use std::path::PathBuf;

use clap::Args;

use super::{InputError, Outcome};
use crate::rank::{rank_dir, study_axes, to_json, to_table, Agg, Objective, Ranked, Spec};

#[derive(Args, Debug)]
pub struct RankArgs {
    /// A study's results folder (holding cases.parquet and study.json).
    pub results_dir: PathBuf,
    /// One or two metrics, comma-separated. Angles rank by magnitude;
    /// `|m|` takes the magnitude of any metric, `-m` maximises it.
    #[arg(long, alias = "metric", value_name = "METRIC[,METRIC2]", default_value = "abs_max")]
    pub by: String,
    /// The layout axes; every other axis is aggregated over.
    #[arg(long, value_name = "AXES", default_value = "e,d")]
    pub group: String,
    /// Axes ranked separately (e.g. bore_moment), comma-separated.
    #[arg(long, value_name = "AXES")]
    pub per: Option<String>,
    /// How a layout's cases combine: worst (default), mean or best.
    #[arg(long, default_value = "worst")]
    pub agg: String,
    /// Show only the best N layouts (ranking.parquet holds all).
    #[arg(long, value_name = "N")]
    pub top: Option<usize>,
    /// Print a JSON array, best first, instead of the table.
    #[arg(long)]
    pub json: bool,
}

fn split(s: &str) -> Vec<String> {
    s.split(',').map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect()
}

/// Parses and checks the options against the study's axes.
pub fn spec(args: &RankArgs, axes: &[String]) -> anyhow::Result<Spec> {
    let by: Vec<Objective> = split(&args.by)
        .iter()
        .map(|m| Objective::parse(m).map_err(|e| InputError(format!("--by: {e}")).into()))
        .collect::<anyhow::Result<_>>()?;
    if by.is_empty() || by.len() > 2 {
        return Err(InputError(format!("--by takes one or two metrics, got {}", by.len())).into());
    }
    let group = split(&args.group);
    let per = args.per.as_deref().map(split).unwrap_or_default();
    for (flag, list) in [("--group", &group), ("--per", &per)] {
        for a in list {
            if !axes.contains(a) {
                return Err(InputError(format!(
                    "{flag}: `{a}` is not an axis of this study; its axes are {}",
                    axes.join(", ")
                ))
                .into());
            }
        }
    }
    if group.is_empty() {
        return Err(InputError("--group needs at least one layout axis".into()).into());
    }
    if let Some(a) = group.iter().find(|a| per.contains(a)) {
        return Err(InputError(format!("`{a}` is both a layout axis (--group) and ranked separately (--per)")).into());
    }
    let agg = Agg::parse(&args.agg).map_err(|e| InputError(e.to_string()))?;
    Ok(Spec { group, per, by, agg })
}

pub fn run(args: &RankArgs) -> anyhow::Result<Outcome> {
    let _lock = super::lock_results(&args.results_dir, "rank")?;
    let axes = study_axes(&args.results_dir).map_err(|e| InputError(format!("{e:#}")))?;
    let spec = spec(args, &axes)?;
    let ranked = rank_dir(&args.results_dir, &spec)?;
    // With --per, --top applies within each group.
    let shown: Vec<Ranked> = ranked.iter().filter(|r| args.top.is_none_or(|n| r.rank <= n)).cloned().collect();
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&to_json(&shown, &spec))?);
    } else {
        out!("{}", to_table(&shown, &spec));
        let failed: usize = ranked.iter().map(|r| r.n_failed).sum();
        if failed > 0 {
            outln!("{failed} failed case(s): their layouts have no aggregate and rank last");
        }
    }
    Ok(Outcome::Ok)
}
