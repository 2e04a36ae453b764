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

/// The code of a Rust source: comments dropped and its trailing `#[cfg(test)] mod …` cut off
/// (a test may use anything), lines numbered from 1.
fn code_of(text: &str) -> Vec<(usize, String)> {
    imports::code(text)
}

/// Whether `line` holds `word` as a whole word (a word ending in `::` may run on).
fn names_word(line: &str, word: &str) -> bool {
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    line.match_indices(word).any(|(at, _)| {
        let before = line[..at].chars().next_back();
        let after = line[at + word.len()..].chars().next();
        !before.is_some_and(|c| ident(c) || c == ':')
            && (word.ends_with("::") || word.ends_with('!') || !after.is_some_and(ident))
    })
}

/// The non-test Rust code lines under `dirs` (but not in `skip`) that name one of `words`, as
/// `file:line: word`.
fn code_naming(dirs: &[&str], skip: &[&str], words: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    for f in all_files() {
        let inside = dirs.iter().any(|d| f.starts_with(d));
        if !f.ends_with(".rs") || !inside || skip.contains(&f.as_str()) || f.ends_with("/tests.rs")
        {
            continue;
        }
        let text = std::fs::read_to_string(root().join(&f)).unwrap_or_default();
        for (n, line) in code_of(&text) {
            for w in words.iter().filter(|w| names_word(&line, w)) {
                out.push(format!("{f}:{n}: {w}"));
            }
        }
    }
    out
}

/// What does input or output, in a Rust source.
const IO: &[&str] = &[
    "std::fs",
    "std::net",
    "std::io",
    "std::process",
    "std::env",
    "std::thread",
    "tokio",
    "TcpStream",
    "UdpSocket",
    "File",
    "println!",
    "eprintln!",
    "print!",
    "eprint!",
];

/// What reads a clock or draws a number nobody seeded, in a Rust source.
const CLOCK_AND_CHANCE: &[&str] = &[
    "std::time",
    "Instant",
    "SystemTime",
    "rand",
    "rand_core",
    "rand_chacha",
    "OsRng",
    "getrandom",
    "thread_rng",
];

#[test]
fn proto_does_no_io() {
    let found = code_naming(&["proto/src/"], &[], IO);
    assert!(found.is_empty(), "proto does IO: {found:#?}");
}

#[test]
fn the_arena_is_sans_io_with_no_clock_socket_or_randomness() {
    let words = [IO, CLOCK_AND_CHANCE].concat();
    let found = code_naming(&["server/src/sim/"], &[], &words);
    assert!(
        found.is_empty(),
        "the arena does IO, reads a clock or draws unseeded numbers: {found:#?}"
    );
}

#[test]
fn the_tidy_reader_sees_what_it_must() {
    // A test that cannot fail is a defect: the reader is checked on known code.
    let text = "use std::fs;\n// std::net in a comment\nlet t = Instant::now(); // rand\n\
                let x = operand; println!(\"{x}\");\n#[cfg(test)]\nmod tests {\n    use std::env;\n}\n";
    let code = code_of(text);
    assert_eq!(code.len(), 3, "{code:?}");
    let hits: Vec<&str> = [IO, CLOCK_AND_CHANCE]
        .concat()
        .into_iter()
        .filter(|w| code.iter().any(|(_, l)| names_word(l, w)))
        .collect();
    assert_eq!(hits, ["std::fs", "println!", "Instant"]);
    // The tree's own code is read: the server's `main.rs` prints.
    assert!(!code_naming(&["server/src/main.rs"], &[], &["println!"]).is_empty());
}

/// Whether the server's manifest (or the workspace's, which it takes rapier3d from) builds
/// rapier3d with `enhanced-determinism`.
fn rapier_is_deterministic(workspace: &str, server: &str) -> bool {
    let line = |text: &str| {
        text.lines()
            .find(|l| l.trim_start().starts_with("rapier3d"))
            .map(str::to_string)
    };
    let Some(server_line) = line(server) else {
        return false;
    };
    let features = if server_line.contains("workspace = true") {
        line(workspace).unwrap_or_default()
    } else {
        server_line
    };
    features.contains("\"enhanced-determinism\"")
}

#[test]
fn rapier_runs_with_enhanced_determinism() {
    let workspace = std::fs::read_to_string(root().join("Cargo.toml")).expect("Cargo.toml");
    let server = std::fs::read_to_string(root().join("server/Cargo.toml")).expect("manifest");
    assert!(
        rapier_is_deterministic(&workspace, &server),
        "rapier3d without `enhanced-determinism`"
    );
    let plain = workspace.replace("\"enhanced-determinism\"", "\"simd-stable\"");
    assert!(!rapier_is_deterministic(&plain, &server));
    assert!(!rapier_is_deterministic(&workspace, "[dependencies]\n"));
}

#[test]
fn the_brain_takes_its_transcendental_functions_from_libm() {
    // Method calls of `std`'s float maths, whose results depend on the platform's library.
    let platform = [
        ".exp()",
        ".exp2()",
        ".exp_m1()",
        ".ln()",
        ".ln_1p()",
        ".log(",
        ".log2()",
        ".log10()",
        ".sin()",
        ".cos()",
        ".tan()",
        ".sin_cos()",
        ".asin()",
        ".acos()",
        ".atan()",
        ".atan2(",
        ".sinh()",
        ".cosh()",
        ".tanh()",
        ".powf(",
        ".cbrt()",
        ".hypot(",
    ];
    let mut found = Vec::new();
    let mut libm = 0;
    for f in all_files() {
        if !(f.starts_with("client-sdk/src/") && f.ends_with(".rs")) {
            continue;
        }
        let text = std::fs::read_to_string(root().join(&f)).unwrap_or_default();
        for (n, line) in code_of(&text) {
            libm += line.matches("libm::").count();
            for p in platform.iter().filter(|p| line.contains(**p)) {
                found.push(format!("{f}:{n}: {p}"));
            }
        }
    }
    assert!(libm > 0, "the brain calls no libm function");
    assert!(
        found.is_empty(),
        "the platform's maths in the brain (use libm): {found:#?}"
    );
}

/// Calls that advance a session's `Experiment` (build it, or run a tick or half of one).
const ADVANCES_AN_EXPERIMENT: &[&str] = &[
    ".begin_tick(",
    ".finish_tick(",
    "Experiment::new(",
    "Experiment::with_remote(",
    "exp.step()",
];

/// Where an experiment may be advanced: its own module, a session's thread, and the commands
/// that run experiments without a server.
const ADVANCE_AN_EXPERIMENT: &[&str] = &[
    "server/src/session/",
    "server/src/hosting/driver/",
    "server/src/cli/",
    "server/src/bench/",
];

/// The non-test code lines of `server/src` outside `allowed` holding one of `calls`.
fn calls_outside(calls: &[&str], allowed: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    for f in all_files() {
        if !(f.starts_with("server/src/") && f.ends_with(".rs"))
            || f.ends_with("/tests.rs")
            || allowed.iter().any(|a| f.starts_with(a))
        {
            continue;
        }
        let text = std::fs::read_to_string(root().join(&f)).unwrap_or_default();
        for (n, line) in code_of(&text) {
            for c in calls.iter().filter(|c| line.contains(**c)) {
                out.push(format!("{f}:{n}: {c}"));
            }
        }
    }
    out
}

#[test]
fn only_a_session_thread_advances_an_experiment() {
    // The API, the registry and the connection loop run on tokio's workers: none of them
    // builds or steps an experiment.
    let found = calls_outside(ADVANCES_AN_EXPERIMENT, ADVANCE_AN_EXPERIMENT);
    assert!(
        found.is_empty(),
        "an experiment advanced outside a session's thread: {found:#?}"
    );
    // And the session's thread is a thread of its own, not a task.
    let driver =
        std::fs::read_to_string(root().join("server/src/hosting/driver/mod.rs")).expect("driver");
    assert!(driver.contains("std::thread::Builder::new()"));
    // The check sees calls where they are.
    assert!(!calls_outside(ADVANCES_AN_EXPERIMENT, &[]).is_empty());
}

#[test]
fn only_the_experiment_steps_a_world() {
    let found = calls_outside(&[".advance(&"], &["server/src/session/experiment.rs"]);
    assert!(
        found.is_empty(),
        "a world stepped outside `Experiment::finish_tick`: {found:#?}"
    );
    assert!(!calls_outside(&[".advance(&"], &[]).is_empty());
}

/// The type arguments of every `Mutex<…>`, `RwLock<…>`, `Arc<…>` and `Rc<…>` of `line`.
fn shared_types(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    for wrapper in ["Mutex<", "RwLock<", "Arc<", "Rc<"] {
        for (at, _) in line.match_indices(wrapper) {
            if line[..at]
                .chars()
                .next_back()
                .is_some_and(|c| c.is_alphanumeric() || c == '_')
            {
                continue;
            }
            out.push(inside(&line[at + wrapper.len()..], '<', '>').to_string());
        }
    }
    out
}

/// What `rest` holds before the `close` that matches an `open` just before it (nested pairs
/// included), or all of `rest` if it never closes.
fn inside(rest: &str, open: char, close: char) -> &str {
    let mut depth = 1;
    let end = rest
        .char_indices()
        .find(|&(_, c)| {
            if c == open {
                depth += 1;
            } else if c == close {
                depth -= 1;
            }
            depth == 0
        })
        .map_or(rest.len(), |(i, _)| i);
    &rest[..end]
}

#[test]
fn no_lock_around_a_world() {
    let mut found = Vec::new();
    for f in all_files() {
        if !(f.starts_with("server/src/") && f.ends_with(".rs")) || f.ends_with("/tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(root().join(&f)).unwrap_or_default();
        for (n, line) in code_of(&text) {
            for ty in shared_types(&line) {
                if ["World", "Experiment", "Driver"]
                    .iter()
                    .any(|w| names_word(&ty, w))
                {
                    found.push(format!("{f}:{n}: {ty}"));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "a world or an experiment shared between threads: {found:#?}"
    );
    assert_eq!(
        shared_types("a: Mutex<Option<World>>, b: Arc<WorldSnapshot>"),
        ["Option<World>", "WorldSnapshot"]
    );
}

/// The argument of every `.callback(…)` in `text`'s code.
fn callbacks(text: &str) -> Vec<String> {
    let code: String = code_of(text)
        .into_iter()
        .map(|(_, l)| l)
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = Vec::new();
    for (at, _) in code.match_indices(".callback(") {
        out.push(
            inside(&code[at + ".callback(".len()..], '(', ')')
                .trim()
                .to_string(),
        );
    }
    out
}

/// Whether a zenoh callback only pushes what it got into a channel: a named sender-side
/// closure (`replies()`'s), or a closure whose one effect is a `send`.
fn only_pushes(callback: &str) -> bool {
    let named = callback.chars().all(|c| c.is_alphanumeric() || c == '_');
    let blocking = [
        ".wait()", ".reply", "lock(", ".get(", ".put(", "sleep", ".recv",
    ];
    named || (callback.contains(".send(") && !blocking.iter().any(|b| callback.contains(b)))
}

#[test]
fn the_servers_zenoh_callbacks_only_push_into_channels() {
    let mut found = Vec::new();
    let mut seen = 0;
    for f in all_files() {
        if !(f.starts_with("server/src/remote/") && f.ends_with(".rs")) {
            continue;
        }
        let text = std::fs::read_to_string(root().join(&f)).unwrap_or_default();
        for cb in callbacks(&text) {
            seen += 1;
            // The documented exception: the queryable of the keys of protocol 3 and before
            // answers each query at once with the same notice (nothing to wait for).
            if !only_pushes(&cb) && !cb.contains("upgrade the brain") {
                found.push(format!("{f}: {cb}"));
            }
        }
    }
    assert!(seen >= 3, "the remote side declares its callbacks");
    assert!(
        found.is_empty(),
        "zenoh callbacks that do more than push into a channel: {found:#?}"
    );
    assert!(only_pushes("callback"));
    assert!(only_pushes("move |q| { let _ = tx.send(Event::Q(q)); }"));
    assert!(!only_pushes("move |q| { q.reply_err(\"no\").wait(); }"));
    assert!(!only_pushes(
        "move |q| { let _ = tx.send(q); state.lock().unwrap().n += 1; }"
    ));
}

/// The `async` lines of a remote-side file but the snapshot's answer the HTTP side awaits (and
/// the peer's opening at the server's start).
fn async_lines(file: &str, text: &str) -> Vec<String> {
    let allowed = [
        ("server/src/remote/state.rs", "pub async fn snapshot("),
        ("server/src/remote/peer.rs", "pub async fn open("),
    ];
    code_of(text)
        .into_iter()
        .filter(|(_, line)| {
            names_word(line, "async")
                && !allowed.iter().any(|(a, l)| file == *a && line.contains(l))
        })
        .map(|(n, line)| format!("{file}:{n}: {}", line.trim()))
        .collect()
}

/// The files outside a session's thread (hosting's driver), the remote side itself and the
/// bench that use the remote side's link.
fn link_users(edges: &imports::Edges) -> Vec<String> {
    edges
        .iter()
        .filter(|(_, to)| to.contains_key("server/src/remote/link.rs"))
        .map(|(from, _)| from.clone())
        .filter(|from| {
            ![
                "server/src/remote/",
                "server/src/hosting/driver/",
                "server/src/bench/",
            ]
            .iter()
            .any(|d| from.starts_with(d))
        })
        .collect()
}

#[test]
fn the_remote_side_blocks_and_only_a_snapshot_is_awaited() {
    // Called from a session's thread with zenoh's blocking API: no `async`, no `.await`.
    let mut found = Vec::new();
    for f in all_files() {
        if f.starts_with("server/src/remote/") && f.ends_with(".rs") {
            let text = std::fs::read_to_string(root().join(&f)).unwrap_or_default();
            found.extend(async_lines(&f, &text));
        }
    }
    assert!(
        found.is_empty(),
        "async code in the remote side: {found:#?}"
    );
    // Who uses the link: the session's thread (hosting's driver), and the bench.
    let users = link_users(&imports::rust_edges(&root(), "server/src"));
    assert!(
        users.is_empty(),
        "the link is used outside a session's thread: {users:?}"
    );
    // The checks see what they must.
    let link = "server/src/remote/link.rs";
    assert_eq!(
        async_lines(link, "fn a() {}\npub async fn b() {}\n").len(),
        1
    );
    assert!(
        async_lines(
            "server/src/remote/state.rs",
            "    pub async fn snapshot(self) {"
        )
        .is_empty()
    );
    let mut edges = imports::Edges::new();
    for from in [
        "server/src/api/inspect.rs",
        "server/src/hosting/driver/mod.rs",
    ] {
        edges
            .entry(from.into())
            .or_default()
            .insert(link.into(), "here".into());
    }
    assert_eq!(link_users(&edges), ["server/src/api/inspect.rs"]);
}

/// The edges from the remote side to what applies commands: the session's experiment, the
/// arena, the hosting layer that drives them.
fn reaches_what_applies(edges: &imports::Edges) -> Vec<(String, String)> {
    edges
        .iter()
        .filter(|(from, _)| from.starts_with("server/src/remote/"))
        .flat_map(|(from, to)| to.keys().map(move |t| (from.clone(), t.clone())))
        .filter(|(_, to)| {
            [
                "server/src/sim/",
                "server/src/session/",
                "server/src/hosting/",
            ]
            .iter()
            .any(|d| to.starts_with(d))
        })
        .collect()
}

#[test]
fn nothing_in_the_remote_side_applies_a_command() {
    // The remote side judges and reports; only the session's experiment applies commands, and
    // the remote side reaches neither it nor the arena.
    let server = imports::rust_edges(&root(), "server/src");
    assert!(
        server.keys().any(|f| f.starts_with("server/src/remote/")),
        "{server:#?}"
    );
    let reached = reaches_what_applies(&server);
    assert!(
        reached.is_empty(),
        "the remote side reaches what applies commands: {reached:?}"
    );
    let mut made_up = imports::Edges::new();
    made_up
        .entry("server/src/remote/judge.rs".into())
        .or_default()
        .insert("server/src/session/experiment.rs".into(), "here".into());
    assert_eq!(reaches_what_applies(&made_up).len(), 1);
}

#[path = "architecture/invariants.rs"]
mod invariants;

#[test]
fn every_invariant_points_at_its_test() {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let paragraphs = invariants::paragraphs(&text);
    assert!(
        paragraphs.len() >= 10,
        "ARCHITECTURE.md states invariants: {paragraphs:#?}"
    );
    let tests = invariants::tests_in(&root(), &all_files());
    let problems = invariants::problems(&text, &tests);
    assert!(
        problems.is_empty(),
        "every invariant of ARCHITECTURE.md ends with the test that checks it, `(test: `name`)` \
         or `(tests: `a`, `b`)` (a test function or a test file's path), or with \
         `(unchecked: why)`:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn the_invariant_checker_refuses_what_it_must() {
    // A test that cannot fail is a defect: the checker is checked on a made-up text.
    let source = "#[test]\nfn a_real_test() {}\nfn a_helper() {}\n\
                  #[tokio::test(flavor = \"multi_thread\")]\n/// Doc.\nasync fn an_async_test() {}\n";
    assert_eq!(
        invariants::rust_tests(source),
        ["a_real_test", "an_async_test"]
    );
    assert_eq!(
        invariants::python_tests("def helper():\n    pass\ndef test_it() -> None:\n"),
        ["test_it"]
    );
    let mut tests = invariants::Tests::default();
    tests.rust.insert("a_real_test".into());
    tests.python.insert("test_it".into());
    tests.files.insert("x/tests.rs".into());

    let md = "## A\n*Invariants*: one (test: `a_real_test`); two, with `a; b` and (c; d) \
              (tests: `test_it`, `x/tests.rs`). Three\n  goes on (unchecked: a reason).\n- next\n\n\
              *Invariant*: four, e.g. `this` (test: `a_real_test`).\n";
    let paragraphs = invariants::paragraphs(md);
    assert_eq!(paragraphs.len(), 2, "{paragraphs:?}");
    assert_eq!(
        invariants::clauses(&paragraphs[0]),
        [
            "one (test: `a_real_test`)",
            "two, with `a; b` and (c; d) (tests: `test_it`, `x/tests.rs`)",
            "Three goes on (unchecked: a reason)",
        ]
    );
    assert_eq!(invariants::problems(md, &tests), Vec::<String>::new());

    // A clause without a marker is refused, naming it.
    let bare = md.replace(" (unchecked: a reason)", "");
    let p = invariants::problems(&bare, &tests);
    assert!(
        p.len() == 1 && p[0].contains("no (test") && p[0].contains("Three goes on"),
        "{p:?}"
    );
    // So is a marker that names a test the tree does not have, or names nothing.
    let ghost = md.replace("`test_it`", "`test_that_is_not`");
    let p = invariants::problems(&ghost, &tests);
    assert!(p.len() == 1 && p[0].contains("test_that_is_not"), "{p:?}");
    let empty = md.replace("(test: `a_real_test`);", "(test: a_real_test);");
    assert_eq!(invariants::problems(&empty, &tests).len(), 1);
    let helper = md.replace("`a_real_test`);", "`a_helper`);");
    assert_eq!(invariants::problems(&helper, &tests).len(), 1);
    // A marker must close its clause: one in the middle leaves the clause unmarked.
    let middle = md.replace(
        "one (test: `a_real_test`);",
        "one (test: `a_real_test`) more;",
    );
    assert_eq!(invariants::problems(&middle, &tests).len(), 1);
}
