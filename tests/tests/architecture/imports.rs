//! The import graph of the tree's Rust crates and of the web page's ES modules, read from the
//! sources (no compiler): which source file uses which, and the circles in it.
//!
//! Rust: a file's module uses another when it names a path through it (`use crate::a::b`,
//! `crate::a::f()`, `super::b::C`, braces expanded); a name a module re-exports (`pub use`)
//! is followed to the module that defines it. A file naming an item of one of its ancestors
//! (`super::X` in a child of `cli/mod.rs`) is the usual parent/child pair, not an edge. The
//! `#[cfg(test)] mod tests` at the end of a file is left out: a test may use anything.
//! JavaScript: `import … from './x.js'` and `export … from './x.js'`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Where an edge was seen: the file and line of the first reference.
pub type Edges = BTreeMap<String, BTreeMap<String, String>>;

/// A crate's module files: module path (`""` for the root, `cli::sweep`) → file, relative to
/// `src`.
fn modules(src: &Path) -> BTreeMap<String, String> {
    let mut files = Vec::new();
    walk(src, &mut files);
    let mut out = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).expect("under src");
        let rel = rel.to_string_lossy().replace('\\', "/");
        if !rel.ends_with(".rs") || rel.starts_with("bin/") {
            continue;
        }
        let stem = rel.trim_end_matches(".rs");
        let module = match stem {
            "lib" | "main" => String::new(),
            s if s.ends_with("/mod") => s.trim_end_matches("/mod").replace('/', "::"),
            s => s.replace('/', "::"),
        };
        out.insert(module, rel);
    }
    out
}

fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

/// A file's code: comments dropped, the trailing test module cut off; lines kept (numbered from 1).
pub fn code(text: &str) -> Vec<(usize, String)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim();
        if t == "#[cfg(test)]"
            && lines
                .get(i + 1)
                .is_some_and(|n| n.trim().starts_with("mod "))
        {
            break;
        }
        if t.starts_with("//") {
            continue;
        }
        let code = match line.find("//") {
            // `"http://…"` keeps its slashes: only a `//` outside a string ends the code.
            Some(at) if line[..at].matches('"').count() % 2 == 0 => &line[..at],
            _ => line,
        };
        out.push((i + 1, code.to_string()));
    }
    out
}

/// Expand a `use` tree (`a::{b, c::{d, e}}`) into its paths.
fn expand(tree: &str) -> Vec<String> {
    // One space at most, and none around `::`, braces and commas: only ` as ` keeps its spaces.
    let mut tree = tree.split_whitespace().collect::<Vec<_>>().join(" ");
    for (from, to) in [
        (" ::", "::"),
        (":: ", "::"),
        ("{ ", "{"),
        (" }", "}"),
        (" ,", ","),
        (", ", ","),
    ] {
        while tree.contains(from) {
            tree = tree.replace(from, to);
        }
    }
    let Some(open) = tree.find('{') else {
        return vec![tree];
    };
    let prefix = tree[..open].to_string();
    let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
    let mut parts = Vec::new();
    let (mut depth, mut start) = (0, 0);
    for (i, c) in inner.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&inner[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&inner[start..]);
    parts
        .into_iter()
        .filter(|p| !p.is_empty())
        .flat_map(|p| {
            let prefix = prefix.clone();
            expand(p).into_iter().map(move |e| format!("{prefix}{e}"))
        })
        .collect()
}

/// The `use` statements of a file (joined across lines), each with its line and whether it
/// is `pub`.
fn uses(code: &[(usize, String)]) -> Vec<(usize, bool, String)> {
    let mut out = Vec::new();
    let mut open: Option<(usize, bool, String)> = None;
    for (n, line) in code {
        let t = line.trim();
        if let Some((at, public, mut text)) = open.take() {
            text.push_str(t);
            if t.contains(';') {
                out.push((at, public, text));
            } else {
                open = Some((at, public, text));
            }
            continue;
        }
        let (public, rest) = if let Some(r) = t.strip_prefix("pub use ") {
            (true, r)
        } else if let Some(r) = t.strip_prefix("pub(crate) use ") {
            (true, r)
        } else if let Some(r) = t.strip_prefix("use ") {
            (false, r)
        } else {
            continue;
        };
        if rest.contains(';') {
            out.push((*n, public, rest.to_string()));
        } else {
            open = Some((*n, public, rest.to_string()));
        }
    }
    out.into_iter()
        .map(|(n, p, t)| (n, p, t.split(';').next().unwrap_or("").to_string()))
        .collect()
}

/// The paths written inline in a line of code: `crate::a::b`, `super::a`, `self::a`.
fn inline_paths(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    for start in ["crate::", "super::"] {
        let mut from = 0;
        while let Some(at) = line[from..].find(start) {
            let at = from + at;
            from = at + start.len();
            let before = line[..at].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let path: String = line[at..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            out.push(path.trim_end_matches(':').to_string());
        }
    }
    out
}

fn parent(module: &str) -> String {
    module
        .rsplit_once("::")
        .map(|(p, _)| p.to_string())
        .unwrap_or_default()
}

fn join(base: &str, name: &str) -> String {
    if base.is_empty() {
        name.to_string()
    } else {
        format!("{base}::{name}")
    }
}

/// The crate-relative segments of `path` as written in `module`, or `None` for a path that
/// leaves the crate (`std::…`, another crate).
fn absolute(module: &str, path: &str, mods: &BTreeMap<String, String>) -> Option<Vec<String>> {
    let mut segs = path.split("::").filter(|s| !s.is_empty());
    let first = segs.next()?;
    let mut base = match first {
        "crate" => String::new(),
        "super" => parent(module),
        "self" => module.to_string(),
        // A child module named bare (`use sweep::Plan` inside `cli`).
        name if mods.contains_key(&join(module, name)) => join(module, name),
        _ => return None,
    };
    let mut rest: Vec<String> = Vec::new();
    for s in segs {
        if s == "super" && rest.is_empty() {
            base = parent(&base);
        } else {
            rest.push(s.to_string());
        }
    }
    let mut out: Vec<String> = base
        .split("::")
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect();
    out.extend(rest);
    Some(out)
}

/// The module that defines what `segs` names: the longest module prefix, then through the
/// re-exports of the module it ends in.
fn resolve(
    segs: &[String],
    mods: &BTreeMap<String, String>,
    reexports: &BTreeMap<(String, String), Vec<String>>,
    depth: usize,
) -> String {
    let mut module = String::new();
    let mut i = 0;
    while i < segs.len() && mods.contains_key(&join(&module, &segs[i])) {
        module = join(&module, &segs[i]);
        i += 1;
    }
    if i < segs.len()
        && depth < 8
        && let Some(target) = reexports.get(&(module.clone(), segs[i].clone()))
    {
        let mut next = target.clone();
        next.extend(segs[i + 1..].iter().cloned());
        return resolve(&next, mods, reexports, depth + 1);
    }
    module
}

fn is_ancestor(a: &str, of: &str) -> bool {
    a.is_empty() || of.starts_with(&format!("{a}::"))
}

/// The module graph of the crate whose sources are in `src` (relative to `root`): file →
/// file it uses → where.
pub fn rust_edges(root: &Path, src: &str) -> Edges {
    let dir = root.join(src);
    let mods = modules(&dir);
    let code_of: BTreeMap<String, Vec<(usize, String)>> = mods
        .iter()
        .map(|(m, f)| {
            let text = std::fs::read_to_string(dir.join(f)).unwrap_or_default();
            (m.clone(), code(&text))
        })
        .collect();
    // Re-exports: (module, name) → the absolute path it stands for.
    let mut reexports = BTreeMap::new();
    for (m, code) in &code_of {
        for (_, public, tree) in uses(code) {
            if !public {
                continue;
            }
            for path in expand(&tree) {
                let (path, alias) = match path.split_once(" as ") {
                    Some((p, a)) => (p.to_string(), Some(a.to_string())),
                    None => (path.clone(), None),
                };
                if let Some(segs) = absolute(m, &path, &mods) {
                    let name = alias.unwrap_or_else(|| segs.last().cloned().unwrap_or_default());
                    if name != "*" && name != "self" {
                        reexports.insert((m.clone(), name), segs);
                    }
                }
            }
        }
    }
    let mut edges = Edges::new();
    for (m, code) in &code_of {
        let file = format!("{src}/{}", mods[m]);
        let mut refs: Vec<(usize, String)> = Vec::new();
        for (n, _, tree) in uses(code) {
            for p in expand(&tree) {
                refs.push((n, p.split(" as ").next().unwrap_or("").to_string()));
            }
        }
        for (n, line) in code {
            if line.trim_start().starts_with("use ") || line.contains(" use ") {
                continue;
            }
            for p in inline_paths(line) {
                refs.push((*n, p));
            }
        }
        for (n, path) in refs {
            let Some(segs) = absolute(m, &path, &mods) else {
                continue;
            };
            let target = resolve(&segs, &mods, &reexports, 0);
            if target == *m || is_ancestor(&target, m) || is_ancestor(m, &target) {
                continue;
            }
            let to = format!("{src}/{}", mods[&target]);
            edges
                .entry(file.clone())
                .or_default()
                .entry(to)
                .or_insert_with(|| format!("{file}:{n}"));
        }
    }
    edges
}

/// The import graph of the ES modules in `dir` (relative to `root`).
pub fn js_edges(root: &Path, dir: &str) -> Edges {
    let mut edges = Edges::new();
    let Ok(entries) = std::fs::read_dir(root.join(dir)) else {
        return edges;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if !name.ends_with(".js") {
            continue;
        }
        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
        let file = format!("{dir}/{name}");
        for (i, line) in text.lines().enumerate() {
            let t = line.trim();
            if !(t.starts_with("import ") || t.starts_with("export ") || t.starts_with("} from"))
                || !t.contains("from")
            {
                continue;
            }
            let Some(spec) = t.split(['\'', '"']).nth(1) else {
                continue;
            };
            if let Some(target) = spec.strip_prefix("./") {
                edges
                    .entry(file.clone())
                    .or_default()
                    .entry(format!("{dir}/{target}"))
                    .or_insert_with(|| format!("{file}:{}", i + 1));
            }
        }
    }
    edges
}

/// The circles of a graph: each strongly connected set of more than one file, with the edges
/// inside it and where each is seen.
pub fn circles(edges: &Edges) -> Vec<Vec<String>> {
    // Tarjan's algorithm, recursive: these graphs have tens of nodes.
    struct State<'a> {
        edges: &'a Edges,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a str) {
        let i = s.index.len();
        s.index.insert(v, i);
        s.low.insert(v, i);
        s.stack.push(v);
        s.on.insert(v);
        if let Some(next) = s.edges.get(v) {
            for w in next.keys() {
                let w = w.as_str();
                if !s.index.contains_key(w) {
                    visit(s, w);
                    let l = s.low[w].min(s.low[v]);
                    s.low.insert(v, l);
                } else if s.on.contains(w) {
                    let l = s.index[w].min(s.low[v]);
                    s.low.insert(v, l);
                }
            }
        }
        if s.low[v] == s.index[v] {
            let mut set = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on.remove(w);
                set.push(w);
                if w == v {
                    break;
                }
            }
            if set.len() > 1 {
                let members: BTreeSet<&str> = set.iter().copied().collect();
                let mut lines = Vec::new();
                for a in &members {
                    for (b, at) in s.edges.get(*a).into_iter().flatten() {
                        if members.contains(b.as_str()) {
                            lines.push(format!("{a} -> {b} ({at})"));
                        }
                    }
                }
                s.out.push(lines);
            }
        }
    }
    let mut s = State {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in edges.keys() {
        if !s.index.contains_key(v.as_str()) {
            visit(&mut s, v.as_str());
        }
    }
    s.out
}
