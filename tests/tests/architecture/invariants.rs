//! ARCHITECTURE.md's invariants held to their tests: every clause of an *Invariants* paragraph
//! names the test that checks it (`` (test: `name`) ``, `` (tests: `a`, `b`) ``) or says why no
//! test can (`(unchecked: why)`), and every test it names is one the tree has: a Rust
//! `#[test]`/`#[tokio::test]` function, a Python `def test_…` of a test file, or a test file's
//! path. Text only: the paragraphs are read from the file, the tests from the sources.

use std::collections::BTreeSet;
use std::path::Path;

/// What the tree holds that a marker may name.
#[derive(Debug, Default)]
pub struct Tests {
    /// Rust test functions (`#[test]`, `#[tokio::test]`, proptest's `#[test]`), by name.
    pub rust: BTreeSet<String>,
    /// Python test functions (`def test_…` in a `test_*.py`), by name.
    pub python: BTreeSet<String>,
    /// Files, relative to the root, that hold at least one test.
    pub files: BTreeSet<String>,
}

impl Tests {
    /// Whether `name` (a function name or a file path) is a test of the tree.
    pub fn has(&self, name: &str) -> bool {
        if name.contains('/') {
            self.files.contains(name)
        } else {
            self.rust.contains(name) || self.python.contains(name)
        }
    }
}

/// The test functions of one Rust source: a `fn NAME(` whose run of attribute and comment
/// lines just above holds `#[test]` or `#[tokio::test…]`.
pub fn rust_tests(text: &str) -> Vec<String> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let Some(name) = fn_name(line) else { continue };
        let mut attributed = false;
        for above in lines[..i].iter().rev().take(8) {
            let t = above.trim();
            let attribute_or_comment =
                t.starts_with("#[") || t.starts_with("//") || t.ends_with(")]");
            if !attribute_or_comment {
                break;
            }
            if t.starts_with("#[test]") || t.starts_with("#[tokio::test") {
                attributed = true;
            }
        }
        if attributed {
            out.push(name);
        }
    }
    out
}

/// `NAME` of a line that opens a function `fn NAME(` (optionally `pub`, `async`).
fn fn_name(line: &str) -> Option<String> {
    let mut rest = line.trim_start();
    for prefix in ["pub(crate) ", "pub(super) ", "pub ", "async "] {
        rest = rest.strip_prefix(prefix).unwrap_or(rest);
    }
    let rest = rest.strip_prefix("fn ")?;
    let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_'))?;
    (rest[end..].starts_with('(') || rest[end..].starts_with('<')).then(|| rest[..end].to_string())
}

/// The test functions of one Python test file.
pub fn python_tests(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let l = l.strip_prefix("async ").unwrap_or(l);
            let rest = l.strip_prefix("def test_")?;
            let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_'))?;
            Some(format!("test_{}", &rest[..end]))
        })
        .collect()
}

/// Every test of the tree under `root`, from the listed `files` (relative paths).
pub fn tests_in(root: &Path, files: &[String]) -> Tests {
    let mut out = Tests::default();
    for f in files {
        let is_python_test = f.ends_with(".py")
            && Path::new(f)
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("test_"));
        if !f.ends_with(".rs") && !is_python_test {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(root.join(f)) else {
            continue;
        };
        let found = if is_python_test {
            let found = python_tests(&text);
            out.python.extend(found.iter().cloned());
            found
        } else {
            let found = rust_tests(&text);
            out.rust.extend(found.iter().cloned());
            found
        };
        if !found.is_empty() {
            out.files.insert(f.clone());
        }
    }
    out
}

/// The *Invariants* (or *Invariant*) paragraphs of `md`: the text after the label up to the end
/// of its paragraph or bullet (a blank line, the next bullet, a heading or a code fence), as
/// one line.
pub fn paragraphs(md: &str) -> Vec<String> {
    let lines: Vec<&str> = md.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let Some((_, after)) = line
            .split_once("*Invariants*:")
            .or_else(|| line.split_once("*Invariant*:"))
        else {
            continue;
        };
        let mut text = after.trim().to_string();
        for next in &lines[i + 1..] {
            let t = next.trim();
            if t.is_empty() || next.starts_with("- ") || t.starts_with('#') || t.starts_with("```")
            {
                break;
            }
            text.push(' ');
            text.push_str(t);
        }
        out.push(text);
    }
    out
}

/// Words after which a full stop ends no sentence.
const ABBREVIATIONS: &[&str] = &["e.g", "i.e", "cf", "etc", "vs"];

/// The clauses of a paragraph: split at a `;`, and at a full stop that ends a sentence (the
/// next word starts with a capital or a backtick), but never inside backticks or parentheses.
/// Each clause is trimmed of spaces and of its closing full stop.
pub fn clauses(paragraph: &str) -> Vec<String> {
    let chars: Vec<char> = paragraph.chars().collect();
    let mut out = Vec::new();
    let mut current = String::new();
    let (mut quoted, mut depth) = (false, 0usize);
    for (i, &c) in chars.iter().enumerate() {
        current.push(c);
        match c {
            '`' => quoted = !quoted,
            '(' if !quoted => depth += 1,
            ')' if !quoted => depth = depth.saturating_sub(1),
            ';' if !quoted && depth == 0 => {
                current.pop();
                out.push(std::mem::take(&mut current));
            }
            '.' if !quoted && depth == 0 => {
                let next = chars[i + 1..].iter().find(|c| !c.is_whitespace());
                let spaced = chars.get(i + 1).is_some_and(|c| c.is_whitespace());
                let starts_sentence = next.is_some_and(|c| c.is_uppercase() || *c == '`');
                let abbreviation = ABBREVIATIONS
                    .iter()
                    .any(|a| current[..current.len() - 1].ends_with(a));
                if spaced && starts_sentence && !abbreviation {
                    out.push(std::mem::take(&mut current));
                }
            }
            _ => {}
        }
    }
    out.push(current);
    out.into_iter()
        .map(|c| {
            let c = c.split_whitespace().collect::<Vec<_>>().join(" ");
            c.trim_end_matches('.').trim().to_string()
        })
        .filter(|c| !c.is_empty())
        .collect()
}

/// What a clause's marker says.
#[derive(Debug, PartialEq, Eq)]
pub enum Marker {
    /// `(test: `a`)` or `(tests: `a`, `b`)`: the names between backticks.
    Tests(Vec<String>),
    /// `(unchecked: why)`.
    Unchecked(String),
}

/// The marker a clause ends with, if it ends with one: its last parenthesised group, when that
/// opens with `test:`, `tests:` or `unchecked:`.
pub fn marker(clause: &str) -> Option<Marker> {
    let clause = clause.trim_end();
    if !clause.ends_with(')') {
        return None;
    }
    // The `(` that the final `)` closes (backticks inside are names, not text to balance).
    let mut depth = 0usize;
    let mut quoted = false;
    let mut open = None;
    for (i, c) in clause.char_indices().rev() {
        match c {
            '`' => quoted = !quoted,
            ')' if !quoted => depth += 1,
            '(' if !quoted => {
                depth -= 1;
                if depth == 0 {
                    open = Some(i);
                    break;
                }
            }
            _ => {}
        }
    }
    let inner = &clause[open? + 1..clause.len() - 1];
    if let Some(why) = inner.strip_prefix("unchecked:") {
        let why = why.trim();
        return (!why.is_empty()).then(|| Marker::Unchecked(why.to_string()));
    }
    let names = inner
        .strip_prefix("tests:")
        .or_else(|| inner.strip_prefix("test:"))?;
    let names: Vec<String> = names
        .split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, n)| n.trim().to_string())
        .collect();
    (!names.is_empty() && names.iter().all(|n| !n.is_empty())).then_some(Marker::Tests(names))
}

/// What is wrong with the invariants of `md` given the tree's `tests`: one line per clause
/// without a marker and per named test the tree does not have.
pub fn problems(md: &str, tests: &Tests) -> Vec<String> {
    let mut out = Vec::new();
    for paragraph in paragraphs(md) {
        for clause in clauses(&paragraph) {
            match marker(&clause) {
                None => out.push(format!(
                    "no (test: `…`) or (unchecked: …) marker: {clause:?}"
                )),
                Some(Marker::Unchecked(_)) => {}
                Some(Marker::Tests(names)) => {
                    for name in names.iter().filter(|n| !tests.has(n)) {
                        out.push(format!(
                            "names `{name}`, which is no test of the tree: {clause:?}"
                        ));
                    }
                }
            }
        }
    }
    out
}
