//! ARCHITECTURE.md held by the tree (rust-analyzer's tidy tests are the model): every file it
//! names exists, the crate edges it forbids are absent from the manifests, `proto` depends on
//! none of the runtime crates it says it does not, every Rust source file starts with the `//!`
//! line that says what it owns, and none of the server's or the SDK's is past 900 lines. No server, no network: files only.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the workspace")
        .to_path_buf()
}

/// Every file under `dir`, relative to the workspace root, skipping build output and vendored
/// or generated trees.
fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name();
        let name = name.to_string_lossy();
        if p.is_dir() {
            if matches!(
                name.as_ref(),
                "target" | ".git" | "node_modules" | "__pycache__" | ".mypy_cache" | ".ruff_cache"
            ) {
                continue;
            }
            files(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn all_files() -> Vec<String> {
    let root = root();
    let mut out = Vec::new();
    files(&root, &mut out);
    out.iter()
        .filter_map(|p| p.strip_prefix(&root).ok())
        .map(|p| p.to_string_lossy().replace('\\', "/"))
        .collect()
}

/// The backticked words of `text` that name a file: a path or a file name with an extension
/// of the tree's sources and docs, no spaces, no placeholders.
fn named_files(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, chunk) in text.split('`').enumerate() {
        if i % 2 == 0 {
            continue;
        }
        let word = chunk.trim();
        let is_file = !word.contains([' ', '<', '>', '*', '{', '$', '(', ':', '='])
            && !word.starts_with('/')
            && !word.starts_with("http")
            && [
                ".rs", ".js", ".py", ".md", ".json", ".toml", ".css", ".html", ".sh",
            ]
            .iter()
            .any(|ext| word.ends_with(ext));
        if is_file {
            out.insert(word.trim_start_matches("./").to_string());
        }
    }
    out
}

/// Files ARCHITECTURE.md names that a run writes, not the tree.
const WRITTEN_BY_A_RUN: &[&str] = &["replay.json"];

#[test]
fn every_file_architecture_md_names_exists() {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let named = named_files(&text);
    assert!(named.len() > 20, "ARCHITECTURE.md names files: {named:?}");
    let files = all_files();
    // A name is either a path from the root or the tail of one (`api/session.rs` inside the
    // section of `proto/`).
    let missing: Vec<&String> = named
        .iter()
        .filter(|n| !WRITTEN_BY_A_RUN.contains(&n.as_str()))
        .filter(|n| {
            !files
                .iter()
                .any(|f| f == *n || f.ends_with(&format!("/{n}")))
        })
        .collect();
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md names files the tree does not have: {missing:?}"
    );
}

/// The `[dependencies]` (and build-dependencies) of a manifest, by name.
fn dependencies(manifest: &str) -> BTreeSet<String> {
    let text = std::fs::read_to_string(root().join(manifest)).expect("manifest");
    let mut out = BTreeSet::new();
    let mut inside = false;
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            inside = matches!(line, "[dependencies]" | "[build-dependencies]");
            continue;
        }
        if inside && let Some((name, _)) = line.split_once('=') {
            let name = name.trim();
            if !name.is_empty() && !name.starts_with('#') {
                out.insert(name.to_string());
            }
        }
    }
    out
}

#[test]
fn the_crate_layering_has_no_arrow_back_up() {
    let proto = dependencies("proto/Cargo.toml");
    let sdk = dependencies("client-sdk/Cargo.toml");
    for upper in ["swarmstep-sdk", "swarmstep-server", "swarmstep-tests"] {
        assert!(!proto.contains(upper), "proto depends on {upper}");
    }
    for upper in ["swarmstep-server", "swarmstep-tests"] {
        assert!(!sdk.contains(upper), "client-sdk depends on {upper}");
    }
    // "No IO, no dependency on tokio/axum/zenoh/rapier."
    for runtime in ["tokio", "axum", "zenoh", "rapier3d", "hyper", "tower"] {
        assert!(!proto.contains(runtime), "proto depends on {runtime}");
    }
    // The SDK "knows nothing of rapier or axum".
    for runtime in ["rapier3d", "axum"] {
        assert!(!sdk.contains(runtime), "client-sdk depends on {runtime}");
    }
}

#[test]
fn every_rust_source_file_says_what_it_owns() {
    let missing: Vec<String> = all_files()
        .into_iter()
        .filter(|f| {
            f.ends_with(".rs")
                && ["proto/src/", "client-sdk/src/", "server/src/", "tests/src/"]
                    .iter()
                    .any(|d| f.starts_with(d))
        })
        .filter(|f| {
            let text = std::fs::read_to_string(root().join(f)).unwrap_or_default();
            !text.trim_start().starts_with("//!")
        })
        .collect();
    assert!(
        missing.is_empty(),
        "these files do not start with a `//!` line: {missing:?}"
    );
}

/// Past this many lines a source file of `server/src` or `client-sdk/src` is split by concern.
const MAX_LINES: usize = 900;

#[test]
fn no_source_file_of_the_server_or_the_sdk_is_past_900_lines() {
    let long: Vec<(String, usize)> = all_files()
        .into_iter()
        .filter(|f| {
            f.ends_with(".rs") && (f.starts_with("server/src/") || f.starts_with("client-sdk/src/"))
        })
        .map(|f| {
            let n = std::fs::read_to_string(root().join(&f))
                .unwrap_or_default()
                .lines()
                .count();
            (f, n)
        })
        .filter(|(_, n)| *n > MAX_LINES)
        .collect();
    assert!(
        long.is_empty(),
        "split these by concern (at most {MAX_LINES} lines): {long:?}"
    );
}

#[test]
fn the_file_finder_sees_what_it_must() {
    // A test that cannot fail is a defect: the finder is checked on known names and non-names.
    let named = named_files(
        "see `server/src/main.rs`, `a b/c.rs`, `<s>/x.rs`, `docs/API.md`, `x.rs`, `x.jsonl`",
    );
    assert_eq!(
        named.into_iter().collect::<Vec<_>>(),
        ["docs/API.md", "server/src/main.rs", "x.rs"]
    );
    let files = all_files();
    assert!(files.iter().any(|f| f == "ARCHITECTURE.md"));
    assert!(!files.iter().any(|f| f.starts_with("target/")));
}

#[path = "architecture/imports.rs"]
mod imports;

/// The circles of each crate's module graph and of the page's modules, one line per edge.
fn all_circles() -> Vec<String> {
    let root = root();
    let mut out = Vec::new();
    for src in ["proto/src", "client-sdk/src", "server/src", "tests/src"] {
        for c in imports::circles(&imports::rust_edges(&root, src)) {
            out.push(c.join("\n  "));
        }
    }
    for c in imports::circles(&imports::js_edges(&root, "web-ui-static")) {
        out.push(c.join("\n  "));
    }
    out
}

#[test]
fn no_import_circle_in_the_crates_or_the_page() {
    let circles = all_circles();
    assert!(
        circles.is_empty(),
        "import circles (move the shared part down to a module both use):\n  {}",
        circles.join("\n\n  ")
    );
}

#[test]
fn the_import_reader_sees_what_it_must() {
    // A test that cannot fail is a defect: the reader is checked on edges it must find.
    let root = root();
    let proto = imports::rust_edges(&root, "proto/src");
    let uses = |from: &str, to: &str| proto.get(from).is_some_and(|t| t.contains_key(to));
    // `use crate::remote::{…}` in decode.rs, and `crate::validate(&config)` through lib.rs's
    // re-export.
    assert!(
        uses("proto/src/decode.rs", "proto/src/remote.rs"),
        "{proto:#?}"
    );
    assert!(
        uses("proto/src/decode.rs", "proto/src/validate.rs"),
        "{proto:#?}"
    );
    let server = imports::rust_edges(&root, "server/src");
    assert!(
        server
            .get("server/src/hosting/driver/remote_host.rs")
            .is_some_and(|t| t.keys().any(|k| k.starts_with("server/src/remote/"))),
        "{server:#?}"
    );
    let js = imports::js_edges(&root, "web-ui-static");
    assert!(
        js.get("web-ui-static/app.js")
            .is_some_and(|t| !t.is_empty()),
        "{js:#?}"
    );
    let mut circle = imports::Edges::new();
    for (a, b) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")] {
        circle
            .entry(a.into())
            .or_default()
            .insert(b.into(), "here".into());
    }
    let found = imports::circles(&circle);
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].len(), 3, "{found:?}");
}
