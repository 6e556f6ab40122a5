//! The repository explains itself: every `docs/NOTE.md#anchor` cited in the code, the README
//! and the docs exists, and nothing sends a reader outside the repository (to a SPEC or to
//! `../shared`).

use std::fs;
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Text files under the given top-level directories (and the README).
fn sources() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if matches!(
                p.extension().and_then(|x| x.to_str()),
                Some("rs" | "toml" | "md")
            ) {
                out.push(p);
            }
        }
    }
    let mut files = vec![Path::new(ROOT).join("README.md")];
    for d in ["src", "tests", "benches", "configs", "docs"] {
        walk(&Path::new(ROOT).join(d), &mut files);
    }
    files
}

/// `(note, anchor)` of every `docs/NOTE.md#anchor` in `text` (`anchor` empty without one).
fn citations(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (i, _) in text.match_indices("docs/") {
        let rest = &text[i + 5..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '-' || *c == '.')
            .collect();
        let Some(note) = name
            .strip_suffix(".md")
            .or_else(|| name.split_once(".md").map(|p| p.0))
        else {
            continue;
        };
        let after = &rest[note.len() + 3..];
        let anchor: String = after
            .strip_prefix('#')
            .map(|a| {
                a.chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                    .collect()
            })
            .unwrap_or_default();
        out.push((format!("{note}.md"), anchor));
    }
    out
}

#[test]
fn every_cited_note_and_anchor_exists() {
    let mut checked = 0;
    for file in sources() {
        if file.ends_with("tests/docs.rs") {
            continue; // this file names the pattern itself
        }
        let text = fs::read_to_string(&file).unwrap();
        for (note, anchor) in citations(&text) {
            let path = Path::new(ROOT).join("docs").join(&note);
            let doc = fs::read_to_string(&path).unwrap_or_else(|_| {
                panic!("{} cites docs/{note}, which does not exist", file.display())
            });
            if !anchor.is_empty() {
                assert!(
                    doc.contains(&format!("<a id=\"{anchor}\"></a>")),
                    "{} cites docs/{note}#{anchor}, which has no such anchor",
                    file.display()
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} citations found");
}

#[test]
fn nothing_points_outside_the_repository() {
    for file in sources() {
        if file.ends_with("tests/docs.rs") {
            continue;
        }
        let text = fs::read_to_string(&file).unwrap();
        for needle in ["SPEC §", "../shared"] {
            assert!(
                !text.contains(needle),
                "{} mentions `{needle}`: cite docs/ instead",
                file.display()
            );
        }
    }
}
