//! The layout of `src/`: every import points down, and there are no circles.
//!
//! Reads every `src/**/*.rs`, collects the `crate::<module>` paths each file names (in `use`
//! items and in code; comments are skipped), and fails on
//! - an import of a top-level module that the table below does not allow, and
//! - inside `algo/`, an import of a sibling that the second table does not allow (no sideways
//!   imports between algorithms);
//! - a cycle in either graph (the tables themselves must be layered).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Top-level modules, bottom (ground) to top, with what each may import.
const LAYERS: &[(&str, &[&str])] = &[
    // Ground: random draws, files, range checks, the network core.
    ("rng", &[]),
    ("io", &[]),
    ("check", &[]),
    ("nn", &["rng", "io"]),
    // The systems and the Env interface, incl. the per-step Command.
    ("env", &["rng", "io", "check"]),
    // Figures, tables and animations from plain data (and the systems' poses).
    ("report", &["env", "io"]),
    // Policy trait, simple policies, LQR, energy swing-up.
    ("control", &["env", "rng", "io", "check"]),
    // The DFKI plant, its controllers (the project's LQR solver and policies through a change
    // of coordinates) and the RealAIGym leaderboards' protocols and scores.
    ("realaigym", &["control", "env", "rng", "io"]),
    // T(s), rollouts, balance map, reward evaluation, eval.json, the energy tuner.
    ("eval", &["control", "env", "report", "rng", "io", "check"]),
    // Learning algorithms and their run machinery.
    (
        "algo",
        &[
            "eval", "control", "env", "report", "nn", "rng", "io", "check",
        ],
    ),
    // The aggregate configuration: every section, presets, --set.
    ("config", &["algo", "eval", "control", "env", "io", "check"]),
    // A trained run's policy as C99 source or an ONNX model.
    ("export", &["config", "algo", "control", "env", "nn", "io"]),
    // The command line: commands, reproduce, the algorithm registry.
    (
        "cli",
        &[
            "export",
            "config",
            "algo",
            "eval",
            "control",
            "realaigym",
            "env",
            "report",
            "nn",
            "rng",
            "io",
            "check",
        ],
    ),
];

/// Inside `algo/`: the shared machinery, then the algorithms. `mod` is `algo/mod.rs` (the
/// `Actor` trait). SSAC is built on SAC (its swing-up learner) by design.
const ALGO: &[(&str, &[&str])] = &[
    ("mod", &[]),
    ("run", &[]),
    ("task", &[]),
    ("offpolicy", &["mod", "run", "task"]),
    ("onpolicy", &["mod", "run", "task"]),
    ("sac", &["mod", "offpolicy"]),
    ("td3", &["mod", "offpolicy"]),
    ("ssac", &["mod", "offpolicy", "run", "sac", "task"]),
    ("ppo", &["onpolicy", "run", "task"]),
    ("a2c", &["onpolicy", "run", "task"]),
    ("trpo", &["onpolicy", "run", "task"]),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("reads src/") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a file without its comments (line comments and doc comments; block comments
/// are not used in this crate).
fn code(text: &str) -> String {
    text.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The modules named as `<prefix><name>` in `code`.
fn named(code: &str, prefix: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find(prefix) {
        let before = rest[..i].chars().last();
        rest = &rest[i + prefix.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            out.insert(name);
        }
    }
    out
}

/// `from -> {to}` for every file under `src/`, keyed by the file's module at `depth` below
/// `base` (`base = src`, depth 0: the top-level module).
fn graph(
    base: &Path,
    files: &[PathBuf],
    prefix: &str,
) -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let mut g: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for f in files {
        let Ok(rel) = f.strip_prefix(base) else {
            continue;
        };
        let first = rel
            .components()
            .next()
            .and_then(|c| c.as_os_str().to_str())
            .expect("a UTF-8 path");
        let module = first.trim_end_matches(".rs").to_string();
        let text = std::fs::read_to_string(f).expect("reads a source file");
        for to in named(&code(&text), prefix) {
            if to != module {
                g.entry(module.clone())
                    .or_default()
                    .entry(to)
                    .or_default()
                    .insert(f.display().to_string());
            }
        }
    }
    g
}

fn check(
    g: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>,
    table: &[(&str, &[&str])],
    what: &str,
) -> Vec<String> {
    let allowed: BTreeMap<&str, &[&str]> = table.iter().copied().collect();
    let mut errors = Vec::new();
    for (from, tos) in g {
        let Some(ok) = allowed.get(from.as_str()) else {
            errors.push(format!("{what}: `{from}` is not in the layer table"));
            continue;
        };
        for (to, files) in tos {
            if !allowed.contains_key(to.as_str()) {
                continue; // not a module of this level (e.g. `crate::algo::Actor` items)
            }
            if !ok.contains(&to.as_str()) {
                errors.push(format!(
                    "{what}: `{from}` imports `{to}` (not allowed) in {files:?}"
                ));
            }
        }
    }
    errors
}

/// A cycle of the graph, if any (depth-first search).
fn cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(n) {
            Some(1) => {
                let start = path.iter().position(|p| p == n).unwrap_or(0);
                let mut c = path[start..].to_vec();
                c.push(n.to_string());
                return Some(c);
            }
            Some(2) => return None,
            _ => {}
        }
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for m in edges.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, edges, state, path) {
                return Some(c);
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in edges.keys() {
        if let Some(c) = visit(n, edges, &mut state, &mut Vec::new()) {
            return Some(c);
        }
    }
    None
}

fn edges_of(
    g: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>,
    table: &[(&str, &[&str])],
) -> BTreeMap<String, BTreeSet<String>> {
    let known: BTreeSet<&str> = table.iter().map(|(n, _)| *n).collect();
    g.iter()
        .map(|(from, tos)| {
            let to = tos
                .keys()
                .filter(|t| known.contains(t.as_str()))
                .cloned()
                .collect();
            (from.clone(), to)
        })
        .collect()
}

fn table_edges(table: &[(&str, &[&str])]) -> BTreeMap<String, BTreeSet<String>> {
    table
        .iter()
        .map(|(n, tos)| (n.to_string(), tos.iter().map(|t| t.to_string()).collect()))
        .collect()
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn the_layer_tables_are_layered() {
    assert_eq!(cycle(&table_edges(LAYERS)), None);
    assert_eq!(cycle(&table_edges(ALGO)), None);
}

#[test]
fn top_level_modules_import_only_lower_layers() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    files.retain(|f| {
        let name = f.file_name().and_then(|n| n.to_str());
        name != Some("lib.rs") && name != Some("main.rs")
    });
    assert!(files.len() > 40, "found only {} source files", files.len());
    let g = graph(&src(), &files, "crate::");
    let errors = check(&g, LAYERS, "src");
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    assert_eq!(cycle(&edges_of(&g, LAYERS)), None);
    // Each top-level module is in the table, and the table names no module that is gone.
    let known: BTreeSet<&str> = LAYERS.iter().map(|(n, _)| *n).collect();
    let on_disk: BTreeSet<String> = std::fs::read_dir(src())
        .expect("reads src/")
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .map(|s| s.trim_end_matches(".rs").to_string())
        })
        .filter(|n| n != "lib" && n != "main")
        .collect();
    let on_disk: BTreeSet<&str> = on_disk.iter().map(String::as_str).collect();
    assert_eq!(known, on_disk, "the layer table and src/ disagree");
}

#[test]
fn algorithms_do_not_import_each_other_sideways() {
    let algo = src().join("algo");
    let mut files = Vec::new();
    rust_files(&algo, &mut files);
    // `super::x` in algo/<x>.rs and algo/mod.rs means algo::x; `crate::algo::x` anywhere.
    let mut g = graph(&algo, &files, "crate::algo::");
    let top: Vec<PathBuf> = files
        .iter()
        .filter(|f| f.parent() == Some(algo.as_path()))
        .cloned()
        .collect();
    for (from, tos) in graph(&algo, &top, "super::") {
        for (to, fs) in tos {
            g.entry(from.clone())
                .or_default()
                .entry(to)
                .or_default()
                .extend(fs);
        }
    }
    // Items of algo/mod.rs (`crate::algo::Actor`, `super::Actor`) are imports of `mod`.
    for tos in g.values_mut() {
        let root: BTreeSet<String> = tos
            .iter()
            .filter(|(t, _)| t.chars().next().is_some_and(char::is_uppercase))
            .flat_map(|(_, fs)| fs.iter().cloned())
            .collect();
        if !root.is_empty() {
            tos.entry("mod".into()).or_default().extend(root);
        }
    }
    let errors = check(&g, ALGO, "algo");
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    assert_eq!(cycle(&edges_of(&g, ALGO)), None);
}

#[test]
fn the_scanner_sees_imports() {
    let text = "use crate::env::{Command, LinearFeedback};\n// crate::cli in a comment\nlet x = crate::io::write_json(p, v);";
    let got = named(&code(text), "crate::");
    assert_eq!(
        got,
        ["env", "io"]
            .iter()
            .map(|s| s.to_string())
            .collect::<BTreeSet<_>>()
    );
}
