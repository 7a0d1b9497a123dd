//! The documents hold together: every relative link and anchor in the
//! Markdown files resolves, the front pages stay short, and the repository
//! speaks of the product, not of how it was built (no issue numbers or
//! numbered work passes anywhere in the tree).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Folders never scanned: build output, version control, local virtual
/// environments and fuzzing corpora (inputs, not documents).
const SKIP_DIRS: &[&str] = &["target", ".git", ".venv", "venv", "node_modules", "corpus", "artifacts", "__pycache__"];

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if p.is_dir() {
            if !SKIP_DIRS.contains(&name.as_str()) && !name.ends_with(".egg-info") {
                walk(&p, out);
            }
        } else {
            out.push(p);
        }
    }
}

fn files() -> Vec<PathBuf> {
    let mut out = Vec::new();
    walk(&root(), &mut out);
    out.sort();
    out
}

fn markdown() -> BTreeMap<PathBuf, String> {
    files()
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).expect("a Markdown file is text");
            (p, text)
        })
        .collect()
}

/// Markdown without fenced code blocks and inline code spans, line by line
/// (line numbers kept).
fn prose_lines(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut fenced = false;
    for (n, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut prose = String::new();
        let mut in_code = false;
        for c in line.chars() {
            if c == '`' {
                in_code = !in_code;
            } else if !in_code {
                prose.push(c);
            }
        }
        out.push((n + 1, prose));
    }
    out
}

/// The targets of `[text](target)` and `![alt](target)` links.
fn links(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        if let Some(end) = rest.find(')') {
            let target = rest[..end].split_whitespace().next().unwrap_or("").to_string();
            out.push(target);
            rest = &rest[end..];
        }
    }
    out
}

/// GitHub's anchor of a heading: lower case, punctuation other than `-`
/// and `_` dropped, spaces as `-`.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// Every anchor a Markdown text offers (duplicates numbered as GitHub does).
fn anchors(text: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        }
        if fenced || !line.starts_with('#') {
            continue;
        }
        let s = slug(line.trim_start_matches('#'));
        let n = out.iter().filter(|a| **a == s || a.strip_prefix(&s).is_some_and(|r| r.starts_with('-'))).count();
        out.push(if n == 0 { s } else { format!("{s}-{n}") });
    }
    out
}

/// Each broken relative link of the Markdown files given, as
/// `file:line: target (why)`.
fn broken_links(docs: &BTreeMap<PathBuf, String>) -> Vec<String> {
    let mut bad = Vec::new();
    for (file, text) in docs {
        let dir = file.parent().expect("a file has a folder");
        for (n, line) in prose_lines(text) {
            for target in links(&line) {
                if target.is_empty()
                    || target.starts_with("http://")
                    || target.starts_with("https://")
                    || target.starts_with("mailto:")
                {
                    continue;
                }
                let (path, anchor) = match target.split_once('#') {
                    Some((p, a)) => (p, Some(a)),
                    None => (target.as_str(), None),
                };
                let dest = if path.is_empty() { file.clone() } else { dir.join(path) };
                let shown = format!("{}:{n}: {target}", file.strip_prefix(root()).unwrap_or(file).display());
                if !dest.exists() {
                    bad.push(format!("{shown} (no such file)"));
                    continue;
                }
                if let Some(a) = anchor {
                    let dest_text = docs.get(&dest).cloned().or_else(|| std::fs::read_to_string(&dest).ok());
                    match dest_text {
                        Some(t) if dest.extension().is_some_and(|e| e == "md") => {
                            if !anchors(&t).iter().any(|x| x == a) {
                                bad.push(format!("{shown} (no heading with that anchor)"));
                            }
                        }
                        _ => bad.push(format!("{shown} (an anchor into a file that is not Markdown)")),
                    }
                }
            }
        }
    }
    bad
}

#[test]
fn every_relative_link_and_anchor_in_the_markdown_files_resolves() {
    let docs = markdown();
    assert!(docs.keys().any(|p| p.ends_with("docs/architecture.md")), "the docs are found");
    let bad = broken_links(&docs);
    assert!(bad.is_empty(), "broken links:\n{}", bad.join("\n"));
}

#[test]
fn a_missing_file_or_anchor_is_caught() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let a = dir.path().join("a.md");
    let b = dir.path().join("b.md");
    let mut docs = BTreeMap::new();
    docs.insert(
        a.clone(),
        "# Top\n\nSee [b](b.md), [its part](b.md#a-part-two), [here](#top) and `[code](nowhere.md)`.\n\n```\n[x](gone.md)\n```\n"
            .to_string(),
    );
    docs.insert(b.clone(), "# B\n\n## A part: two\n".to_string());
    std::fs::write(&b, &docs[&b]).expect("write b");
    std::fs::write(&a, &docs[&a]).expect("write a");
    assert!(broken_links(&docs).is_empty(), "{:?}", broken_links(&docs));
    docs.insert(a.clone(), "[gone](gone.md) and [no part](b.md#no-such-part) and [self](#nowhere)".to_string());
    let bad = broken_links(&docs);
    assert_eq!(bad.len(), 3, "{bad:?}");
    assert!(bad[0].contains("gone.md (no such file)"), "{bad:?}");
    assert!(bad[1].contains("#no-such-part (no heading"), "{bad:?}");
}

#[test]
fn anchors_follow_github_s_rule() {
    assert_eq!(slug(" Design studies: `backlash run`"), "design-studies-backlash-run");
    assert_eq!(slug(" What the paper's claims come to"), "what-the-papers-claims-come-to");
    assert_eq!(anchors("# A\n## A\n```\n# not\n```\n## b c"), vec!["a", "a-1", "b-c"]);
}

/// Where a text speaks of development history: an issue number (the
/// word, a space, an optional `#` and a digit) or a numbered work pass: a
/// word, then the word pass and an opening parenthesis, as
/// `grep -niE 'issue #?[0-9]|[a-z]+ pass \('` would find them.
fn history(text: &str) -> Vec<usize> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let l = line.to_lowercase();
        let b = l.as_bytes();
        let issue = l.match_indices("issue ").any(|(i, m)| {
            let mut j = i + m.len();
            if b.get(j) == Some(&b'#') {
                j += 1;
            }
            b.get(j).is_some_and(u8::is_ascii_digit)
        });
        let pass = l.match_indices(" pass (").any(|(i, _)| i > 0 && b[i - 1].is_ascii_lowercase());
        if issue || pass {
            out.push(n + 1);
        }
    }
    out
}

#[test]
fn the_tree_speaks_of_the_product_not_of_its_history() {
    let mut bad = Vec::new();
    for p in files() {
        let Ok(text) = std::fs::read_to_string(&p) else { continue };
        for n in history(&text) {
            bad.push(format!("{}:{n}", p.strip_prefix(root()).unwrap_or(&p).display()));
        }
    }
    assert!(bad.is_empty(), "development history in the tree:\n{}", bad.join("\n"));
    // The rule finds what it must (built here, so this file stays clean).
    let found = history(&format!("a\nas in ISSUE #{}\nthe {} pass (2026)\nissue tracker\ncompass (north)", 8, "third"));
    assert_eq!(found, vec![2, 3]);
}

#[test]
fn the_front_pages_stay_short() {
    let lines = |f: &str| std::fs::read_to_string(root().join(f)).expect("the file exists").lines().count();
    assert!(lines("README.md") <= 250, "README.md has {} lines; it is the front door (≤ 250)", lines("README.md"));
    assert!(lines("BENCHMARKS.md") <= 300, "BENCHMARKS.md has {} lines (≤ 300)", lines("BENCHMARKS.md"));
}

#[test]
fn the_readme_keeps_both_set_up_commands() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    assert!(readme.contains("cargo run --release -- reproduce"));
    assert!(readme.contains("cargo test --release"));
}

/// The ```json blocks of a Markdown text, each as the JSON values it holds
/// (a fragment of keys, such as `"grid": …, "sample": …`, wrapped in braces).
fn json_blocks(text: &str) -> Vec<Vec<serde_json::Value>> {
    let mut out = Vec::new();
    let mut block: Option<String> = None;
    for line in text.lines() {
        match (&mut block, line.trim_start()) {
            (None, l) if l.starts_with("```json") => block = Some(String::new()),
            (Some(b), l) if l.starts_with("```") => {
                let values: Result<Vec<serde_json::Value>, _> =
                    serde_json::Deserializer::from_str(b).into_iter::<serde_json::Value>().collect();
                let values = values.or_else(|_| serde_json::from_str(&format!("{{{b}}}")).map(|v| vec![v]));
                out.push(values.unwrap_or_else(|e| panic!("a ```json block is not JSON ({e}):\n{b}")));
                block = None;
            }
            (Some(b), _) => {
                b.push_str(line);
                b.push('\n');
            }
            _ => {}
        }
    }
    out
}

#[test]
fn every_json_block_in_the_docs_is_a_valid_file_of_its_kind() {
    // Study, fit, optimisation and gun blocks of README.md and docs/ are
    // read as the engine reads those files (relative CSVs from
    // studies/fits, where the fitting guide's trial lives).
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(root().join("studies/fits/trial3.csv"), dir.path().join("trial3.csv")).unwrap();
    let mut kinds = BTreeMap::new();
    for (path, text) in markdown() {
        for values in json_blocks(&text) {
            for v in values {
                let mut v = v;
                let o = v.as_object_mut().expect("a block holds JSON objects");
                o.remove("$schema");
                let kind = if o.contains_key("variables") {
                    "optimize"
                } else if o.contains_key("params") && o.contains_key("data") {
                    "fit"
                } else if ["grid", "sample", "zip", "signs", "expect"].iter().any(|k| o.contains_key(*k)) {
                    o.entry("name").or_insert("doc".into());
                    "study"
                } else {
                    "gun"
                };
                let text = v.to_string();
                let shown = path.strip_prefix(root()).unwrap_or(&path).display().to_string();
                let file = format!("{shown} ({kind} block)");
                let ok = match kind {
                    "optimize" => backlash::optimize::plan::OptimizePlan::from_text(&text, &file, dir.path())
                        .map(|_| ())
                        .map_err(|e| e.to_string()),
                    "fit" => backlash::fit::plan::FitPlan::from_text(&text, &file, dir.path())
                        .map(|_| ())
                        .map_err(|e| e.to_string()),
                    "study" => backlash::study::Plan::from_text(&text, &file, dir.path())
                        .map(|_| ())
                        .map_err(|e| e.to_string()),
                    _ if text.contains("\"csv\"") => Ok(()), // reads a CSV of the reader's own
                    _ => {
                        let gun = dir.path().join("gun.json");
                        std::fs::write(&gun, &text).unwrap();
                        backlash::gun::resolve(Some(&gun), &[]).map(|_| ()).map_err(|e| e.to_string())
                    }
                };
                if let Err(e) = ok {
                    panic!("{file} does not read:\n{e}\n{text}");
                }
                *kinds.entry(kind).or_insert(0) += 1;
            }
        }
    }
    for kind in ["study", "fit", "optimize", "gun"] {
        assert!(kinds.get(kind).copied().unwrap_or(0) > 0, "no {kind} block found: {kinds:?}");
    }
}

#[test]
fn the_study_guides_example_runs_with_every_claim_holding() {
    let text = std::fs::read_to_string(root().join("docs/guide/studies.md")).unwrap();
    let example = json_blocks(&text).into_iter().next().expect("the guide's example study").remove(0);
    assert!(example.get("signs").is_some() && example.get("expect").is_some(), "the example is the full study");
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("example.json");
    std::fs::write(&study, example.to_string()).unwrap();
    let o = assert_cmd::Command::cargo_bin("backlash")
        .unwrap()
        .arg("run")
        .arg(&study)
        .arg("-o")
        .arg(dir.path())
        .args(["--quiet", "--check"])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{said}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        said.contains("HOLDS") && !said.contains("FAILS") && said.contains("check: all 2 verdict(s) hold"),
        "{said}"
    );
}
