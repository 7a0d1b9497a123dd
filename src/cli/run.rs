//! `backlash run`: expand a study, solve its cases in parallel, write the tables.

use std::path::PathBuf;

use clap::Args;

use super::Outcome;
use crate::runner::{self, RunOptions};
use crate::study::Plan;
use crate::study::Shard;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// The study file (JSON).
    pub study: PathBuf,
    /// Parent directory of the results; they go to DIR/<study name>/.
    #[arg(short = 'o', long = "out", value_name = "DIR", default_value = "results")]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print the number of cases, the design of a sample, each table's rows and
    /// estimated bytes, and an estimate of the time; then stop (nothing solved but a
    /// few cases to time, no series sampled).
    #[arg(long)]
    pub dry_run: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Solve only shard I of N (cases ⌊I·n/N⌋ ≤ case_id < ⌊(I+1)·n/N⌋) into
    /// DIR/<name>/shards/<I>-of-<N>/; `backlash merge` joins the shards.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Continue an interrupted run of the same study: solve only the chunks
    /// it did not finish (a finished run is left as it is).
    #[arg(long)]
    pub resume: bool,
    /// Exit 4 when any claim of the study's `expect` does not hold (or
    /// cannot be judged), printing the failing verdicts last: claims as a
    /// CI gate. A failed case still exits 3 first. With --shard, the claims
    /// are judged by `backlash merge --check`.
    #[arg(long)]
    pub check: bool,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s)
}

/// A one-line description of the axes, e.g. `grid e × 4, sign e × 2`.
pub fn describe_axes(plan: &Plan) -> String {
    if plan.axes.is_empty() {
        return "no axes".into();
    }
    plan.axes
        .iter()
        .map(|a| {
            let names: Vec<&str> = a.fields.iter().map(|f| f.path.as_str()).collect();
            format!("{} {} × {}", a.kind.name(), names.join(","), a.len())
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The sample design and its first rows, for `--dry-run`.
pub fn describe_sample(plan: &Plan) -> String {
    const SHOWN: usize = 6;
    let Some((s, axis)) = &plan.sample else {
        return String::new();
    };
    let values = &plan.axes[*axis].values;
    let mut rows = vec![{
        let mut h = vec!["row".to_string(), "sample_row".into()];
        if s.has_roles() {
            h.push("sample_role".into());
        }
        h.extend(s.params.iter().map(|p| p.field.path.clone()));
        h
    }];
    for (i, row) in (0..values.len()).map(|i| (i, values.row(i))).take(SHOWN) {
        let mut r = vec![i.to_string(), s.base[i].to_string()];
        if s.has_roles() {
            r.push(s.role(i));
        }
        r.extend(row.iter().map(|v| v.to_string().trim_matches('"').to_string()));
        rows.push(r);
    }
    let more = s.base.len().saturating_sub(SHOWN);
    let mut out =
        format!("sample: {}\n{} rows per combination of the other axes; the first:\n", s.describe(), s.base.len());
    out.push_str(&crate::table::aligned(&rows));
    if more > 0 {
        out.push_str(&format!("… and {more} more\n"));
    }
    out
}

/// The verdicts as printed by `run`: one line each.
pub fn verdict_lines(verdicts: &[crate::expect::Verdict]) -> String {
    let mut out = String::new();
    for v in verdicts {
        let per = v.per.iter().map(|(a, x)| format!("{a} = {x}")).collect::<Vec<_>>().join(", ");
        let per = if per.is_empty() { String::new() } else { format!(" [{per}]") };
        let margin = if v.margin.is_nan() {
            String::new()
        } else {
            format!("\n    margin {} at {}", crate::report::margin_text(v.margin), v.margin_at)
        };
        out.push_str(&format!(
            "{} {}{}: {}\n    {}{margin}\n",
            if v.holds { "HOLDS   " } else { "FAILS   " },
            v.id,
            per,
            v.claim,
            v.detail
        ));
    }
    out
}

/// The worker threads `--jobs` asks for (default: every core).
pub fn jobs(asked: Option<usize>) -> anyhow::Result<usize> {
    match asked {
        Some(0) => Err(super::InputError("--jobs must be ≥ 1".into()).into()),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)),
    }
}

/// Warnings for values of a study's gun or axes far outside anything a gun
/// has (a unit slip: `"e": [30]`), one per field.
fn implausible_values(plan: &Plan) -> Vec<String> {
    let mut out = crate::gun::implausible(&plan.resolved["gun"]);
    for axis in &plan.resolved["axes"].as_array().cloned().unwrap_or_default() {
        for (name, values) in axis["values"].as_object().cloned().unwrap_or_default() {
            let worst = values.as_array().and_then(|v| {
                v.iter()
                    .filter_map(|x| x.as_f64())
                    .find(|x| !crate::gun::implausible(&serde_json::json!({ name.as_str(): x })).is_empty())
            });
            if let Some(x) = worst {
                out.extend(
                    crate::gun::implausible(&serde_json::json!({ name.as_str(): x }))
                        .into_iter()
                        .map(|w| format!("on an axis: {w}")),
                );
            }
        }
    }
    out
}

/// What `--check` concludes from a run's verdicts: the failing ones printed
/// last, and exit 4 if there are any. A failed case (exit 3) comes first.
pub fn check_claims(verdicts: &[crate::expect::Verdict], outcome: Outcome) -> Outcome {
    let failing: Vec<crate::expect::Verdict> = verdicts.iter().filter(|v| !v.holds).cloned().collect();
    if failing.is_empty() {
        if !verdicts.is_empty() {
            outln!("check: all {} verdict(s) hold", verdicts.len());
        }
        return outcome;
    }
    eprintln!("check: {} of {} verdict(s) do not hold:", failing.len(), verdicts.len());
    eprint!("{}", verdict_lines(&failing));
    match outcome {
        Outcome::Ok => Outcome::ClaimFailed,
        other => other,
    }
}

pub fn run(args: &RunArgs) -> anyhow::Result<Outcome> {
    if args.check && args.shard.is_some() {
        return Err(super::InputError(
            "--check judges the study's claims, which a shard does not: run the shards without it and give \
             --check to `backlash merge`"
                .into(),
        )
        .into());
    }
    // A shard checks its own cases; the other shards check theirs. A run
    // checks the cases of a sampled charge-driven gun as it solves them
    // (each charge solved once); a dry run checks them all first.
    let which = match (args.dry_run, args.shard) {
        (true, Some(s)) => crate::study::Cases::Shard(s),
        (true, None) => crate::study::Cases::All,
        (false, s) => crate::study::Cases::Run(s),
    };
    let plan = Plan::from_file_checking(&args.study, which)?;
    let jobs = jobs(args.jobs)?;
    for w in implausible_values(&plan) {
        eprintln!("warning: {w}");
    }
    if !args.dry_run {
        // A folder another process is writing is refused before anything
        // is announced.
        runner::ensure_free(&plan, &args.out, args.shard)?;
    }
    outln!("study {}: {} cases ({})", plan.name, plan.n_cases, describe_axes(&plan));
    let cases = match args.shard {
        Some(s) => {
            let r = s.range(plan.n_cases);
            outln!("shard {}: cases {} to {} ({} cases)", s.name(), r.start, r.end.saturating_sub(1), r.end - r.start);
            r.end - r.start
        }
        None => plan.n_cases,
    };
    if args.dry_run {
        if plan.sample.is_some() {
            out!("{}", describe_sample(&plan));
        }
        out!("{}", crate::budget::Output::of(&plan, cases).describe());
        match &plan.accuracy {
            Some(a) => {
                let range = args.shard.map(|s| s.range(plan.n_cases)).unwrap_or(0..plan.n_cases);
                let here = a.ids.iter().filter(|id| range.contains(id)).count();
                outln!(
                    "accuracy check: {here} sampled case(s) re-solved alone at rtol {:e}, atol {:e} (100× tighter), deviations above {:e} flagged",
                    a.reference.rtol, a.reference.atol, a.bound
                );
            }
            None => outln!("accuracy check: off (\"accuracy\": false)"),
        }
        let (seconds, sample) = runner::estimate(&plan, jobs);
        let seconds = seconds * cases as f64 / plan.n_cases.max(1) as f64;
        outln!("estimated {seconds:.2} s on {jobs} thread(s), from {sample} sampled cases; nothing written (dry run)");
        return Ok(Outcome::Ok);
    }
    let opts = RunOptions {
        shard: args.shard,
        resume: args.resume,
        control: super::control(),
        ..RunOptions::new(args.out.clone(), jobs, !args.quiet)
    };
    let s = runner::run(&plan, &opts)?;
    let resumed = s.ok + s.failed - s.solved;
    if s.solved == 0 && resumed > 0 {
        outln!("already complete: ok {}, failed {} -> {}", s.ok, s.failed, s.dir.display());
    } else {
        outln!(
            "ok {}, failed {}{}, wall {:.3} s, {:.0} cases/s on {jobs} thread(s) -> {}",
            s.ok,
            s.failed,
            if resumed > 0 { format!(" ({resumed} from the interrupted run)") } else { String::new() },
            s.wall_seconds,
            s.cases_per_second(),
            s.dir.display()
        );
    }
    out!("{}", verdict_lines(&s.verdicts));
    if let Some(a) = &s.accuracy {
        let worst = &a["worst"];
        outln!(
            "accuracy: {} case(s) re-solved at 100× tighter tolerances: worst deviation {} (`{}`, case {}){}",
            a["cases"],
            match &worst["deviation"] {
                serde_json::Value::Number(n) => format!("{:.2e}", n.as_f64().unwrap_or(f64::NAN)),
                other => other.to_string(),
            },
            worst["column"].as_str().unwrap_or("—"),
            worst["case_id"],
            if a["accurate"] == serde_json::Value::Bool(true) {
                String::new()
            } else {
                format!(", above the bound {}", a["bound"])
            }
        );
    }
    for w in &s.accuracy_warnings {
        eprintln!("warning: {w}");
    }
    let outcome = if s.failed > 0 {
        eprintln!("{} case(s) failed; their reasons are in the `error` column of cases.parquet", s.failed);
        Outcome::CaseFailed
    } else {
        Outcome::Ok
    };
    Ok(if args.check { check_claims(&s.verdicts, outcome) } else { outcome })
}
