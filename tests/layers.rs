//! The application crate's layering, checked from its source text.
//!
//! `twin/src` is a stack of layers (`scene` → `model` → `sim` → `study` →
//! `io` → `lab` → `cli`, see `twin/src/lib.rs`; `cli` is the binary's own
//! module tree, declared by `main.rs`). This test reads every module file,
//! resolves each `crate::…` and `super::…` path it uses to the file that
//! *defines* the item (following `pub use` re-exports), and fails on
//! * an import from a higher layer into a lower one, and
//! * any import circle between module files, within a layer too.
//!
//! It also fails on a function longer than [`MAX_FN_LINES`] lines outside
//! test code. The parser is deliberately small (comments and string
//! literals stripped, `use` groups expanded); it reads this crate's own
//! style, not arbitrary Rust.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first: a module may import from its own layer or a
/// lower one.
const LAYERS: [&str; 7] = ["scene", "model", "sim", "study", "io", "lab", "cli"];

/// The longest function allowed outside test code [lines, signature to
/// closing brace].
const MAX_FN_LINES: usize = 150;

/// A module path below the crate root, e.g. `["scene", "validate"]`.
type ModPath = Vec<String>;

#[derive(Debug, Default)]
struct Module {
    file: PathBuf,
    /// Code with comments and string literals removed.
    code: String,
    /// Top-level items defined here (not re-exports).
    items: BTreeSet<String>,
    /// `pub use` re-exports: exported name → full path.
    reexports: BTreeMap<String, Vec<String>>,
    /// `pub use path::*` re-exports.
    globs: Vec<Vec<String>>,
}

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("twin/src")
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a source file (`None` for the binary's `main.rs`).
fn mod_path(root: &Path, file: &Path) -> Option<ModPath> {
    let rel = file.strip_prefix(root).unwrap();
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    match last.as_str() {
        "main.rs" if parts.is_empty() => None,
        "lib.rs" if parts.is_empty() => Some(parts),
        "mod.rs" => Some(parts),
        name => {
            parts.push(name.trim_end_matches(".rs").to_owned());
            Some(parts)
        }
    }
}

/// Source without comments, string and char literals (their contents
/// replaced by nothing), line structure kept.
fn strip(src: &str) -> String {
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
            i += 2;
            while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                if b[i] == b'\n' {
                    out.push('\n');
                }
                i += 1;
            }
            i += 2;
        } else if c == b'r' && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#')) {
            // Raw string r"…" or r#"…"#.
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
                if b[j] == b'\n' {
                    out.push('\n');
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
                if i < b.len() && b[i] == b'\n' {
                    out.push('\n');
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == b'\''
            && (b.get(i + 2) == Some(&b'\'')
                || (b.get(i + 1) == Some(&b'\\')
                    && b[i + 2..].iter().take(10).any(|&x| x == b'\'')))
        {
            // A char literal ('a', '\n', '\u{..}'); lifetimes have no closing quote.
            i += 1;
            while i < b.len() && b[i] != b'\'' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("' '");
        } else {
            out.push(c as char);
            i += 1;
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Expand a `use` tree (`a::{b, c::{d, e}}`) into full paths.
fn expand(tree: &str) -> Vec<Vec<String>> {
    let tree: String = tree.split_whitespace().collect::<Vec<_>>().join(" ");
    fn go(prefix: &[String], t: &str, out: &mut Vec<Vec<String>>) {
        if let Some(open) = t.find('{') {
            let head: String = t[..open].chars().filter(|c| !c.is_whitespace()).collect();
            let inner = &t[open + 1..t.rfind('}').unwrap()];
            let mut p: Vec<String> = prefix.to_vec();
            p.extend(
                head.split("::")
                    .filter(|s| !s.is_empty())
                    .map(str::to_owned),
            );
            let mut depth = 0;
            let mut start = 0;
            for (i, ch) in inner.char_indices() {
                match ch {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        go(&p, &inner[start..i], out);
                        start = i + 1;
                    }
                    _ => {}
                }
            }
            go(&p, &inner[start..], out);
        } else if !t.trim().is_empty() {
            let mut p = prefix.to_vec();
            // `a::b as c` names `a::b`.
            let t: String = t
                .split(" as ")
                .next()
                .unwrap_or("")
                .chars()
                .filter(|c| !c.is_whitespace())
                .collect();
            p.extend(t.split("::").filter(|s| !s.is_empty()).map(str::to_owned));
            if p.last().is_some_and(|l| l == "self") {
                p.pop();
            }
            out.push(p);
        }
    }
    let mut out = Vec::new();
    go(&[], &tree, &mut out);
    out
}

/// Make a path absolute (from the crate root) as seen from module `at`.
fn absolute(at: &ModPath, is_dir_module: bool, path: &[String]) -> Option<Vec<String>> {
    match path.first().map(String::as_str) {
        Some("crate") => Some(path[1..].to_vec()),
        Some("super") => {
            // `super` of a file module `a/b.rs` is `a`; of `a/mod.rs` it is
            // the parent of `a`.
            let mut base = at.clone();
            let _ = is_dir_module;
            let mut rest = path;
            while rest.first().is_some_and(|s| s == "super") {
                base.pop()?;
                rest = &rest[1..];
            }
            base.extend(rest.iter().cloned());
            Some(base)
        }
        Some("self") => {
            let mut base = at.clone();
            base.extend(path[1..].iter().cloned());
            Some(base)
        }
        _ => None,
    }
}

/// Every `use` statement of `code` (joined over lines), with its `pub`ness.
fn use_statements(code: &str) -> Vec<(bool, String)> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find("use ") {
        let before = &rest[..i];
        let line_start = before.rfind('\n').map_or(0, |n| n + 1);
        let lead = before[line_start..].trim();
        let ok_prefix = lead.is_empty() || lead == "pub" || lead == "pub(crate)";
        let prev_ok = before.chars().last().is_none_or(|c| !is_ident(c));
        let after = &rest[i + 4..];
        if ok_prefix
            && prev_ok
            && let Some(end) = after.find(';')
        {
            out.push((lead.starts_with("pub"), after[..end].to_owned()));
            rest = &after[end..];
            continue;
        }
        rest = after;
    }
    out
}

/// Every inline `crate::a::b` / `super::a` path in code (outside `use`).
fn inline_paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let chars: Vec<char> = code.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let starts = |w: &str| {
            chars[i..].iter().take(w.len()).copied().eq(w.chars())
                && (i == 0 || !is_ident(chars[i - 1]))
        };
        if starts("crate::") || starts("super::") {
            let mut j = i;
            let mut s = String::new();
            while j < chars.len() && (is_ident(chars[j]) || chars[j] == ':') {
                s.push(chars[j]);
                j += 1;
            }
            out.push(
                s.split("::")
                    .filter(|p| !p.is_empty())
                    .map(str::to_owned)
                    .collect(),
            );
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn top_level_items(code: &str) -> BTreeSet<String> {
    let mut items = BTreeSet::new();
    for line in code.lines() {
        if line.starts_with(' ') || line.starts_with('\t') {
            continue;
        }
        let mut words = line
            .split(|c: char| c.is_whitespace() || c == '(' || c == '<' || c == ':' || c == '{')
            .filter(|w| !w.is_empty());
        let mut w = words.next();
        if w.is_some_and(|x| x == "pub") {
            w = words.next();
            if w.is_some_and(|x| x == "crate)") {
                w = words.next();
            }
        }
        if w.is_some_and(|x| x == "crate)") {
            w = words.next();
        }
        if let Some(kind) = w
            && [
                "fn", "struct", "enum", "type", "const", "static", "trait", "mod", "union",
            ]
            .contains(&kind)
            && let Some(name) = words.next()
        {
            items.insert(name.trim_end_matches(';').to_owned());
        }
    }
    items
}

struct Crate {
    modules: BTreeMap<ModPath, Module>,
}

impl Crate {
    fn load() -> Self {
        let root = src_dir();
        let mut files = Vec::new();
        walk(&root, &mut files);
        let mut modules = BTreeMap::new();
        for f in files {
            let Some(path) = mod_path(&root, &f) else {
                continue;
            };
            let code = strip(&std::fs::read_to_string(&f).unwrap());
            let items = top_level_items(&code);
            let mut m = Module {
                file: f.strip_prefix(&root).unwrap().to_owned(),
                items,
                ..Module::default()
            };
            for (is_pub, tree) in use_statements(&code) {
                if !is_pub {
                    continue;
                }
                for p in expand(&tree) {
                    // `pub use x::y` inside a module: relative paths are
                    // children of this module.
                    let abs = absolute(&path, false, &p).unwrap_or_else(|| {
                        let mut b = path.clone();
                        b.extend(p.iter().cloned());
                        b
                    });
                    if abs.last().is_some_and(|l| l == "*") {
                        m.globs.push(abs[..abs.len() - 1].to_vec());
                    } else if let Some(name) = abs.last() {
                        m.reexports.insert(name.clone(), abs.clone());
                    }
                }
            }
            m.code = code;
            modules.insert(path, m);
        }
        Self { modules }
    }

    /// The module file defining the item a path names (depth-limited).
    fn resolve(&self, path: &[String], depth: usize) -> Option<ModPath> {
        if depth > 16 {
            return None;
        }
        let mut m: ModPath = Vec::new();
        for (i, seg) in path.iter().enumerate() {
            let mut child = m.clone();
            child.push(seg.clone());
            if self.modules.contains_key(&child) {
                m = child;
                continue;
            }
            let module = self.modules.get(&m)?;
            if module.items.contains(seg) {
                return Some(m);
            }
            if let Some(target) = module.reexports.get(seg)
                && target.as_slice() != path
            {
                let mut t = target.clone();
                t.extend(path[i + 1..].iter().cloned());
                return self.resolve(&t, depth + 1);
            }
            for g in &module.globs {
                let mut t = g.clone();
                t.extend(path[i..].iter().cloned());
                if let Some(r) = self.resolve(&t, depth + 1)
                    && r != m
                {
                    return Some(r);
                }
            }
            return Some(m);
        }
        Some(m)
    }

    /// Edges `from → to` between module files, with one example path each.
    fn edges(&self) -> BTreeMap<(ModPath, ModPath), String> {
        let mut edges = BTreeMap::new();
        for (at, m) in &self.modules {
            let is_dir = m.file.ends_with("mod.rs");
            let mut paths: Vec<Vec<String>> = Vec::new();
            for (_, tree) in use_statements(&m.code) {
                paths.extend(expand(&tree));
            }
            paths.extend(inline_paths(&m.code));
            for p in paths {
                let Some(abs) = absolute(at, is_dir, &p) else {
                    continue;
                };
                let abs: Vec<String> = abs.into_iter().filter(|s| s != "*").collect();
                if let Some(to) = self.resolve(&abs, 0)
                    && &to != at
                    && !to.is_empty()
                {
                    edges
                        .entry((at.clone(), to))
                        .or_insert_with(|| p.join("::"));
                }
            }
        }
        edges
    }
}

fn show(m: &ModPath) -> String {
    if m.is_empty() {
        "crate".into()
    } else {
        m.join("::")
    }
}

fn layer(m: &ModPath) -> Option<usize> {
    m.first().and_then(|f| LAYERS.iter().position(|l| l == f))
}

#[test]
fn every_module_belongs_to_a_layer() {
    let c = Crate::load();
    let stray: Vec<String> = c
        .modules
        .keys()
        .filter(|m| !m.is_empty() && layer(m).is_none())
        .map(show)
        .collect();
    assert!(
        stray.is_empty(),
        "modules outside the layers {LAYERS:?}: {stray:?}"
    );
    assert!(
        c.modules.len() > 20,
        "the parser found only {} modules: is twin/src where this test looks?",
        c.modules.len()
    );
}

#[test]
fn imports_point_down_the_layers() {
    let c = Crate::load();
    let edges = c.edges();
    assert!(
        edges.len() > 40,
        "only {} edges found: the path parser is broken",
        edges.len()
    );
    let upward: Vec<String> = edges
        .iter()
        .filter_map(|((from, to), example)| {
            let (lf, lt) = (layer(from)?, layer(to)?);
            (lt > lf).then(|| {
                format!(
                    "{} ({}) uses {} ({}) via `{example}`",
                    show(from),
                    LAYERS[lf],
                    show(to),
                    LAYERS[lt]
                )
            })
        })
        .collect();
    assert!(
        upward.is_empty(),
        "imports from a higher layer:\n{}",
        upward.join("\n")
    );
}

/// Tarjan's strongly connected components.
fn cycles(nodes: &[ModPath], edges: &BTreeMap<(ModPath, ModPath), String>) -> Vec<Vec<ModPath>> {
    let index_of: BTreeMap<&ModPath, usize> =
        nodes.iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut adj = vec![Vec::new(); nodes.len()];
    for (from, to) in edges.keys() {
        if let (Some(&a), Some(&b)) = (index_of.get(from), index_of.get(to)) {
            adj[a].push(b);
        }
    }
    struct T<'a> {
        adj: &'a [Vec<usize>],
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(t: &mut T<'_>, v: usize) {
        t.index[v] = Some(t.next);
        t.low[v] = t.next;
        t.next += 1;
        t.stack.push(v);
        t.on[v] = true;
        for &w in &t.adj[v] {
            match t.index[w] {
                None => {
                    visit(t, w);
                    t.low[v] = t.low[v].min(t.low[w]);
                }
                Some(iw) if t.on[w] => t.low[v] = t.low[v].min(iw),
                _ => {}
            }
        }
        if Some(t.low[v]) == t.index[v] {
            let mut scc = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on[w] = false;
                scc.push(w);
                if w == v {
                    break;
                }
            }
            if scc.len() > 1 {
                t.out.push(scc);
            }
        }
    }
    let n = nodes.len();
    let mut t = T {
        adj: &adj,
        index: vec![None; n],
        low: vec![0; n],
        on: vec![false; n],
        stack: Vec::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in 0..n {
        if t.index[v].is_none() {
            visit(&mut t, v);
        }
    }
    t.out
        .into_iter()
        .map(|scc| scc.into_iter().map(|i| nodes[i].clone()).collect())
        .collect()
}

#[test]
fn no_import_circle_between_modules() {
    let c = Crate::load();
    let edges = c.edges();
    let nodes: Vec<ModPath> = c.modules.keys().cloned().collect();
    let found = cycles(&nodes, &edges);
    let text: Vec<String> = found
        .iter()
        .map(|scc| {
            let set: BTreeSet<&ModPath> = scc.iter().collect();
            let inner: Vec<String> = edges
                .iter()
                .filter(|((a, b), _)| set.contains(a) && set.contains(b))
                .map(|((a, b), ex)| format!("  {} -> {} (`{ex}`)", show(a), show(b)))
                .collect();
            format!(
                "circle through {:?}:\n{}",
                scc.iter().map(show).collect::<Vec<_>>(),
                inner.join("\n")
            )
        })
        .collect();
    assert!(text.is_empty(), "{}", text.join("\n"));
}

#[test]
fn the_checker_sees_a_planted_circle() {
    // The cycle finder on a known graph: a → b → c → a, d → a.
    let p = |s: &str| vec![s.to_owned()];
    let nodes = vec![p("a"), p("b"), p("c"), p("d")];
    let mut edges = BTreeMap::new();
    for (a, b) in [("a", "b"), ("b", "c"), ("c", "a"), ("d", "a")] {
        edges.insert((p(a), p(b)), String::new());
    }
    let found = cycles(&nodes, &edges);
    assert_eq!(found.len(), 1, "one circle: {found:?}");
    assert_eq!(found[0].len(), 3, "of three modules: {found:?}");
}

#[test]
fn use_trees_expand() {
    let got = expand("crate::scene::{Scene, six_axis::{AxisName, SixAxisSection}, self}");
    let want: Vec<Vec<String>> = [
        "crate::scene::Scene",
        "crate::scene::six_axis::AxisName",
        "crate::scene::six_axis::SixAxisSection",
        "crate::scene",
    ]
    .iter()
    .map(|s| s.split("::").map(str::to_owned).collect())
    .collect();
    assert_eq!(got, want);
}

/// Lines of every function outside test code: `(file, line, name, length)`.
fn function_lengths(file: &Path, code: &str) -> Vec<(PathBuf, usize, String, usize)> {
    let lines: Vec<&str> = code.lines().collect();
    let mut out = Vec::new();
    let mut in_tests_from: Option<usize> = None;
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        if t.starts_with("#[cfg(test)]") {
            in_tests_from = Some(line.len() - t.len());
        }
        if in_tests_from.is_some() {
            continue;
        }
        let is_fn = t.starts_with("fn ")
            || t.starts_with("pub fn ")
            || t.starts_with("pub(crate) fn ")
            || t.starts_with("const fn ")
            || t.starts_with("pub const fn ");
        if !is_fn {
            continue;
        }
        let name: String = t
            .split("fn ")
            .nth(1)
            .unwrap_or("")
            .chars()
            .take_while(|c| is_ident(*c))
            .collect();
        // The body ends where the brace depth returns to zero.
        let mut depth = 0i64;
        let mut opened = false;
        for (j, l) in lines.iter().enumerate().skip(i) {
            for ch in l.chars() {
                match ch {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if !opened && l.trim_end().ends_with(';') {
                break;
            }
            if opened && depth == 0 {
                out.push((file.to_owned(), i + 1, name.clone(), j - i + 1));
                break;
            }
        }
    }
    out
}

#[test]
fn no_function_is_longer_than_the_limit() {
    let root = src_dir();
    let mut files = Vec::new();
    walk(&root, &mut files);
    let mut long = Vec::new();
    for f in files {
        let code = strip(&std::fs::read_to_string(&f).unwrap());
        for (file, line, name, n) in function_lengths(f.strip_prefix(&root).unwrap(), &code) {
            if n > MAX_FN_LINES {
                long.push(format!("{}:{line} fn {name}: {n} lines", file.display()));
            }
        }
    }
    assert!(
        long.is_empty(),
        "functions over {MAX_FN_LINES} lines (split them into named steps):\n{}",
        long.join("\n")
    );
}
