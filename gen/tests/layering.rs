//! The layout rule as code: `gen/src` is laid out in folders in the order of the data flow,
//! and a folder uses only folders before it in [`ORDER`]; no two files import each other,
//! directly or around a loop (in `gen` and in `model`).
//!
//! Imports are read from the source text: every `crate::a::...` path and every item of a
//! `crate::{a::..., b}` group, comments left out (doc links are not dependencies). A name
//! re-exported at the crate root (`pub use folder::{...}` in `lib.rs`) counts as its folder.
//! `super::` paths stay inside their folder and are not followed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The folders (and top-level files) of `gen/src`, in the order of the data flow. A module
/// may use the modules before it, never one after it. README's "Layout" section is the map.
const ORDER: &[&str] = &[
    "error",
    "util",
    "math",
    "spec",
    "reference",
    "realize",
    "analyze",
    "cost",
    "arch",
    "optimize",
    "check",
    "flow",
    "emit",
    "tools",
    "report",
    "explore",
    "lab",
];

/// What `emit` may use: it renders the IR (`qforge_model`), never the spec or the optimizer.
const EMIT_MAY_USE: &[&str] = &["error", "util"];

/// A source file: its path relative to `src/` (with `/`) and its text.
struct Source {
    path: String,
    text: String,
}

fn read_tree(root: &Path) -> Vec<Source> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<Source>) {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, root, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let rel = p.strip_prefix(root).unwrap();
                let path = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect::<Vec<_>>()
                    .join("/");
                let text = std::fs::read_to_string(&p).unwrap();
                out.push(Source { path, text });
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out
}

/// The text without `//` comments and without the contents of string literals.
fn code_only(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let b = s.as_bytes();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'"' && (i == 0 || b[i - 1] != b'\'') {
            // Skip to the closing quote (escapes honoured); raw strings have no `crate::`.
            out.push('"');
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            out.push('"');
            i += 1;
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Every module path a file uses through `crate::`, as its segments (`["math", "lti"]`).
fn crate_paths(text: &str) -> Vec<Vec<String>> {
    let code = code_only(text);
    let mut out = Vec::new();
    let mut rest = code.as_str();
    while let Some(k) = rest.find("crate::") {
        let before = rest[..k].chars().next_back();
        rest = &rest[k + "crate::".len()..];
        if before.is_some_and(|c| is_ident(c) || c == ':') {
            continue; // `qforge_crate::` or `$crate::`-like: not this crate's root
        }
        collect_path(rest, &mut Vec::new(), &mut out);
    }
    out
}

/// Reads one path (or a `{...}` group of paths) at the start of `s`, after `prefix`.
fn collect_path(s: &str, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    let s = s.trim_start();
    if let Some(inner) = s.strip_prefix('{') {
        let mut depth = 1;
        let mut start = 0;
        for (i, c) in inner.char_indices() {
            match c {
                '{' => depth += 1,
                '}' | ',' if depth == 1 => {
                    collect_path(&inner[start..i], &mut prefix.clone(), out);
                    start = i + 1;
                    if c == '}' {
                        return;
                    }
                }
                '}' => depth -= 1,
                _ => {}
            }
        }
        return;
    }
    let seg: String = s.chars().take_while(|&c| is_ident(c)).collect();
    if seg.is_empty() || seg == "self" {
        if !prefix.is_empty() {
            out.push(prefix.clone());
        }
        return;
    }
    prefix.push(seg.clone());
    let after = &s[seg.len()..];
    match after.strip_prefix("::") {
        Some(next) => collect_path(next, prefix, out),
        None => out.push(prefix.clone()),
    }
}

/// `name -> folder` for the crate-root re-exports in `lib.rs` (`pub use error::{Error, ..}`).
fn root_reexports(lib: &str) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    for line in code_only(lib).lines() {
        let Some(rest) = line.trim().strip_prefix("pub use ") else {
            continue;
        };
        let rest = rest.trim_end_matches(';');
        let mut paths = Vec::new();
        collect_path(rest, &mut Vec::new(), &mut paths);
        for p in paths {
            let folder = p[0].clone();
            map.insert(p.last().unwrap().clone(), folder);
        }
    }
    map
}

/// The folder a file belongs to: its first directory, or its stem at the top level.
fn folder_of(path: &str) -> String {
    match path.split_once('/') {
        Some((dir, _)) => dir.to_string(),
        None => path.trim_end_matches(".rs").to_string(),
    }
}

/// The file a module path names: the longest prefix that is a file of the tree.
fn file_of(segs: &[String], files: &BTreeSet<String>) -> Option<String> {
    (1..=segs.len()).rev().find_map(|n| {
        let p = segs[..n].join("/");
        [format!("{p}.rs"), format!("{p}/mod.rs")]
            .into_iter()
            .find(|f| files.contains(f))
    })
}

/// Every circle of `graph` (each found once, from its smallest member), as `a -> b -> a`.
fn circles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<String> {
    let mut found = BTreeSet::new();
    for start in graph.keys() {
        // Depth-first search for a way back to `start` through larger nodes only.
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        let mut seen = BTreeSet::new();
        while let Some((node, path)) = stack.pop() {
            for next in graph.get(&node).into_iter().flatten() {
                if next == start {
                    let mut c = path.clone();
                    c.push(start.clone());
                    found.insert(c.join(" -> "));
                } else if next > start && seen.insert(next.clone()) {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    found.into_iter().collect()
}

/// The violations of the layout rule in a tree of sources (empty when it holds).
fn violations(sources: &[Source], order: &[&str]) -> Vec<String> {
    let rank = |f: &str| order.iter().position(|&o| o == f);
    let lib = sources.iter().find(|s| s.path == "lib.rs");
    let reexports = lib.map(|l| root_reexports(&l.text)).unwrap_or_default();
    let files: BTreeSet<String> = sources.iter().map(|s| s.path.clone()).collect();
    let mut bad = Vec::new();
    let mut file_graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut folder_graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for s in sources.iter().filter(|s| s.path != "lib.rs") {
        let from = folder_of(&s.path);
        let Some(from_rank) = rank(&from) else {
            bad.push(format!("{}: folder `{from}` is not in ORDER", s.path));
            continue;
        };
        for segs in crate_paths(&s.text) {
            let (to, target) = match reexports.get(&segs[0]) {
                Some(folder) if !files.iter().any(|f| folder_of(f) == segs[0]) => (
                    folder.clone(),
                    file_of(std::slice::from_ref(folder), &files),
                ),
                _ => (segs[0].clone(), file_of(&segs, &files)),
            };
            if let Some(t) = target.filter(|t| *t != s.path) {
                file_graph.entry(s.path.clone()).or_default().insert(t);
            }
            if to == from {
                continue;
            }
            folder_graph
                .entry(from.clone())
                .or_default()
                .insert(to.clone());
            match rank(&to) {
                None => bad.push(format!(
                    "{}: uses `crate::{}`, not a folder in ORDER",
                    s.path,
                    segs.join("::")
                )),
                Some(r) if r > from_rank => bad.push(format!(
                    "{}: uses `crate::{}`: `{from}` may not use `{to}` (after it in the data flow)",
                    s.path,
                    segs.join("::")
                )),
                Some(_) if from == "emit" && !EMIT_MAY_USE.contains(&to.as_str()) => {
                    bad.push(format!(
                        "{}: uses `crate::{}`: emit renders the IR and uses only {EMIT_MAY_USE:?}",
                        s.path,
                        segs.join("::")
                    ))
                }
                Some(_) => {}
            }
        }
    }
    bad.extend(
        circles(&folder_graph)
            .into_iter()
            .map(|c| format!("folders import each other: {c}")),
    );
    bad.extend(
        circles(&file_graph)
            .into_iter()
            .map(|c| format!("files import each other: {c}")),
    );
    bad
}

#[test]
fn gen_folders_follow_the_data_flow_without_circles() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let sources = read_tree(&root);
    assert!(sources.len() > 40, "read {} files", sources.len());
    let bad = violations(&sources, ORDER);
    assert!(bad.is_empty(), "layout rule broken:\n{}", bad.join("\n"));
}

#[test]
fn model_files_have_no_circles() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/src");
    let sources = read_tree(&root);
    assert!(sources.len() > 3, "read {} files", sources.len());
    // model is flat: every file is its own folder, in any order, but no circle.
    let names: Vec<String> = sources.iter().map(|s| folder_of(&s.path)).collect();
    let order: Vec<&str> = names.iter().map(String::as_str).collect();
    let bad: Vec<String> = violations(&sources, &order)
        .into_iter()
        .filter(|v| v.contains("import each other"))
        .collect();
    assert!(
        bad.is_empty(),
        "import circles in model:\n{}",
        bad.join("\n")
    );
}

fn src(path: &str, text: &str) -> Source {
    Source {
        path: path.into(),
        text: text.into(),
    }
}

#[test]
fn the_check_finds_an_upward_import_a_circle_and_emit_using_the_spec() {
    let tree = [
        src("lib.rs", "pub mod math;\npub use error::{Error, Result};"),
        src("error.rs", ""),
        src("math/mod.rs", "pub mod a;\npub mod b;"),
        // a <-> b inside math: a file circle.
        src("math/a.rs", "use crate::math::b::X;\nuse crate::Result;"),
        src(
            "math/b.rs",
            "use crate::{error::Error, math::a::{self, Y}};",
        ),
        // spec after math uses math: fine; math uses spec: an arrow up.
        src("spec/mod.rs", "use crate::math::a;"),
        src("math/c.rs", "fn f() { crate::spec::load(); }"),
        // emit may not see the spec, even though spec comes before it.
        src(
            "emit/mod.rs",
            "use crate::spec::Spec; // crate::flow in a comment is no import",
        ),
        src("nowhere/mod.rs", ""),
    ];
    let order = ["error", "math", "spec", "emit"];
    let bad = violations(&tree, &order);
    let has = |s: &str| bad.iter().any(|b| b.contains(s));
    assert!(has("math/c.rs: uses `crate::spec::load`"), "{bad:#?}");
    assert!(
        has("folders import each other: math -> spec -> math"),
        "{bad:#?}"
    );
    assert!(
        has("files import each other: math/a.rs -> math/b.rs -> math/a.rs"),
        "{bad:#?}"
    );
    assert!(
        has("emit/mod.rs: uses `crate::spec::Spec`: emit renders"),
        "{bad:#?}"
    );
    assert!(has("folder `nowhere` is not in ORDER"), "{bad:#?}");
    assert!(
        !has("crate::flow"),
        "a comment was read as an import: {bad:#?}"
    );
    assert_eq!(bad.len(), 5, "{bad:#?}");
}
