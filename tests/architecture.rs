//! The module order of `docs/architecture.md` holds in the code: every
//! top-level module of `src/` uses only modules listed before it there, so
//! the dependencies run one way. The order is read from the document itself,
//! so the document and the check cannot drift apart.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The modules in their one-way order: the numbered list under the heading
/// "The order of the modules" in `docs/architecture.md` (lines such as
/// ``3. `design`: …``).
fn documented_order(doc: &str) -> Vec<String> {
    let mut in_section = false;
    let mut order = Vec::new();
    for line in doc.lines() {
        if line.starts_with("## ") {
            in_section = line.trim_start_matches("## ").trim() == "The order of the modules";
            continue;
        }
        if !in_section {
            continue;
        }
        let t = line.trim_start();
        let Some((num, rest)) = t.split_once(". `") else { continue };
        if num.is_empty() || !num.chars().all(|c| c.is_ascii_digit()) {
            continue;
        }
        if let Some((name, _)) = rest.split_once('`') {
            order.push(name.trim_end_matches('/').trim_end_matches(".rs").to_string());
        }
    }
    order
}

/// The top-level modules `src/lib.rs` declares.
fn declared_modules(lib: &str) -> Vec<String> {
    lib.lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod ").or_else(|| l.trim().strip_prefix("mod ")))
        .map(|m| m.trim_end_matches(';').trim().to_string())
        .collect()
}

/// Source text without comments (line, block and doc comments) and without
/// the contents of string literals, so a path named in prose or a message
/// is not an import.
fn code_only(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == b'r' && (b.get(i + 1) == Some(&b'#') || b.get(i + 1) == Some(&b'"')) && !ident_before(b, i) {
            // A raw string r"…" or r#"…"#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                out.push(c as char);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == b'"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&b'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            out.push_str("\"\"");
            i = j;
        } else if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == b'\'' && b.get(i + 2) == Some(&b'\'') {
            // A character literal such as '"'.
            out.push_str("' '");
            i += 3;
        } else {
            out.push(c as char);
            i += 1;
        }
    }
    out
}

fn ident_before(b: &[u8], i: usize) -> bool {
    i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_')
}

/// The crate's top-level modules a source file names: `crate::m`, and each
/// `m` of `crate::{m, …}`.
fn used_modules(code: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, line) in code.lines().enumerate() {
        let mut rest = line;
        while let Some(at) = rest.find("crate::") {
            let before = &rest[..at];
            rest = &rest[at + "crate::".len()..];
            if before.ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_') {
                continue;
            }
            if let Some(inner) = rest.strip_prefix('{') {
                let list = inner.split('}').next().unwrap_or("");
                for item in list.split(',') {
                    let name: String =
                        item.trim().chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
                    if !name.is_empty() {
                        out.push((n + 1, name));
                    }
                }
            } else {
                let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
                if !name.is_empty() {
                    out.push((n + 1, name));
                }
            }
        }
    }
    out
}

/// Every `.rs` file under `dir`, with its top-level module.
fn sources(dir: &Path) -> BTreeMap<PathBuf, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("src is readable") {
            let p = entry.expect("an entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.insert(p.clone(), std::fs::read_to_string(&p).expect("a source file is text"));
            }
        }
    }
    out
}

/// The top-level module a file under `src/` belongs to (`None` for the
/// crate root and the binary).
fn module_of(src_dir: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src_dir).ok()?;
    let first = rel.components().next()?.as_os_str().to_string_lossy().into_owned();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "main").then_some(name)
}

/// Each use of a module at or below the user's place in `order`: the file,
/// line, user and used module.
fn upward_imports(order: &[String], src_dir: &Path, files: &BTreeMap<PathBuf, String>) -> Vec<String> {
    let rank = |m: &str| order.iter().position(|o| o == m);
    let mut out = Vec::new();
    for (path, text) in files {
        let Some(user) = module_of(src_dir, path) else { continue };
        let Some(r_user) = rank(&user) else {
            out.push(format!("{}: module `{user}` is not in the documented order", path.display()));
            continue;
        };
        for (line, used) in used_modules(&code_only(text)) {
            if used == user {
                continue;
            }
            match rank(&used) {
                Some(r) if r < r_user => {}
                Some(_) => out.push(format!(
                    "{}:{line}: `{user}` uses `{used}`, which comes after it in docs/architecture.md's order",
                    path.display()
                )),
                None => {
                    out.push(format!("{}:{line}: `{user}` uses `crate::{used}`, not a listed module", path.display()))
                }
            }
        }
    }
    out
}

fn architecture_doc() -> String {
    std::fs::read_to_string(root().join("docs/architecture.md")).expect("docs/architecture.md exists")
}

#[test]
fn every_module_of_the_crate_is_in_the_documented_order_once() {
    let order = documented_order(&architecture_doc());
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).expect("src/lib.rs");
    let mut declared = declared_modules(&lib);
    let mut listed = order.clone();
    declared.sort();
    listed.sort();
    assert_eq!(listed, declared, "docs/architecture.md's order lists exactly the modules of src/lib.rs");
    let mut unique = order.clone();
    unique.dedup();
    assert_eq!(unique.len(), order.len(), "a module is listed twice");
}

#[test]
fn modules_use_only_modules_before_them_in_the_documented_order() {
    let order = documented_order(&architecture_doc());
    let src = root().join("src");
    let files = sources(&src);
    assert!(files.len() > 50, "found {} source files", files.len());
    let bad = upward_imports(&order, &src, &files);
    assert!(bad.is_empty(), "imports against the one-way order:\n{}", bad.join("\n"));
}

#[test]
fn an_upward_import_is_caught_and_prose_is_not() {
    let order = documented_order(&architecture_doc());
    let src = root().join("src");
    let mut files = sources(&src);
    let gun = src.join("gun/mod.rs");
    let text = files.get_mut(&gun).expect("src/gun/mod.rs");
    // Prose and strings naming a higher module are not imports.
    text.push_str("\n/// See `crate::cli` for the commands.\nconst _S: &str = \"crate::runner\";\n");
    assert!(upward_imports(&order, &src, &files).is_empty());
    // A real one, in both forms, is.
    files.get_mut(&gun).expect("gun").push_str("\nuse crate::runner::RunOptions;\nuse crate::{error, plot};\n");
    let bad = upward_imports(&order, &src, &files);
    assert_eq!(bad.len(), 2, "{bad:?}");
    assert!(bad[0].contains("`gun` uses `runner`") && bad[1].contains("`gun` uses `plot`"), "{bad:?}");
}

#[test]
fn the_order_is_read_from_the_document() {
    let doc =
        "# A\n\n## The order of the modules\n\n1. `error`: x\n2. `gun/`: y\n\ntext 3. `no`\n\n## Next\n4. `other`\n";
    assert_eq!(documented_order(doc), vec!["error", "gun"]);
    assert!(documented_order(&architecture_doc()).len() > 20);
}
