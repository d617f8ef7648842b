//! Generated scene inputs (issue 16): mutated scene files through the parser
//! and validator (`twin::scene::parse`), and generated `--set` overrides on
//! every scene (`load_with_overrides`). No input may panic, and every error
//! must name the file and the key or the line: a parse error carries the
//! TOML parser's "line N, column M", a validation error its dotted key (and
//! the line where the file has the key), an override error the argument.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use twin::scene::{SceneError, load_with_overrides, parse};

use crate::robust::inputs::Gen;

/// Mutated scene texts parsed (a cheap, parser-level target).
pub(crate) const TEXT_CASES: u64 = 40_000;
/// Generated override sets loaded (each reads and parses a scene file).
pub(crate) const OVERRIDE_CASES: u64 = 6_000;

fn scene_files() -> Vec<(PathBuf, String)> {
    let mut out = Vec::new();
    for dir in ["scenes/paper", "scenes/experiment", "scenes/twin"] {
        for f in std::fs::read_dir(dir).unwrap() {
            let p = f.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                out.push((p, text));
            }
        }
    }
    out.sort();
    out
}

/// The dotted keys of a scene's `key = value` lines (tables by their
/// headers; array-of-table entries are skipped: overrides cannot index them).
fn keys(src: &str) -> Vec<String> {
    let mut table = String::new();
    let mut array = false;
    let mut out = Vec::new();
    for line in src.lines().map(str::trim) {
        if line.starts_with("[[") {
            array = true;
        } else if let Some(h) = line.strip_prefix('[') {
            array = false;
            table = h.split(']').next().unwrap_or("").to_owned();
        } else if let Some((k, _)) = line.split_once('=')
            && !line.starts_with('#')
            && !array
        {
            let k = k.trim();
            out.push(if table.is_empty() {
                k.to_owned()
            } else {
                format!("{table}.{k}")
            });
        }
    }
    out
}

const VALUES: &[&str] = &[
    "0",
    "-0.0",
    "1",
    "-1",
    "1e400",
    "-1e-400",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "true",
    "false",
    "\"\"",
    "\"perfect\"",
    "\"timing_aware\"",
    "\"pd\"",
    "\"rapier\"",
    "[]",
    "[0.0]",
    "[nan, 1.0]",
    "[[1.0]]",
    "{}",
    "{a = 1}",
    "[1, \"a\"]",
    "1979-05-27",
    "4294967296",
    "18446744073709551616",
    "0x10",
    "1_000",
    "'x'",
    "\"\"\"",
    "[",
    "]",
    "=",
    "\\",
    "é",
    "\u{0}",
];

/// A TOML-ish value: valid values of every type, edge numbers, and garbage.
fn value(g: &mut Gen) -> String {
    match g.weighted(&[2, 1, 3, 2]) {
        0 => format!("{:?}", g.any_f64()),
        1 => g.i64().to_string(),
        2 => (*g.pick(VALUES)).to_owned(),
        _ => g.ascii(12),
    }
}

/// One edit of a scene text.
#[derive(Debug, Clone)]
enum Edit {
    /// Replace the value of the `n`-th `key = value` line.
    Value(usize, String),
    /// Delete line `n`.
    Delete(usize),
    /// Duplicate line `n`.
    Duplicate(usize),
    /// Insert a text before line `n`.
    Insert(usize, String),
    /// Cut the text at a fraction of its length.
    Truncate(f64),
}

fn edit(g: &mut Gen) -> Edit {
    let n = g.below(usize::MAX);
    match g.weighted(&[4, 1, 1, 1, 1]) {
        0 => Edit::Value(n, value(g)),
        1 => Edit::Delete(n),
        2 => Edit::Duplicate(n),
        3 => {
            let text = match g.below(4) {
                0 => format!(
                    "{} = {}",
                    g.word("abcdefghijklmnopqrstuvwxyz_", 1, 12),
                    g.ascii(8)
                ),
                1 => format!("[{}]", g.word("abcdefghijklmnopqrstuvwxyz_.", 0, 12)),
                2 => "[[case]]".to_owned(),
                _ => g.ascii(16),
            };
            Edit::Insert(n, text)
        }
        _ => Edit::Truncate(g.unit()),
    }
}

fn apply(src: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = src.lines().map(str::to_owned).collect();
    for e in edits {
        let n = lines.len().max(1);
        match e {
            Edit::Value(i, v) => {
                let assigns: Vec<usize> = (0..lines.len())
                    .filter(|&j| lines[j].contains('=') && !lines[j].trim().starts_with('#'))
                    .collect();
                if let Some(&j) = assigns.get(i % assigns.len().max(1)) {
                    let key = lines[j].split('=').next().unwrap_or("").to_owned();
                    lines[j] = format!("{key}= {v}");
                }
            }
            Edit::Delete(i) if !lines.is_empty() => {
                lines.remove(i % n);
            }
            Edit::Duplicate(i) if !lines.is_empty() => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            Edit::Insert(i, t) => lines.insert(i % (lines.len() + 1), t.clone()),
            Edit::Truncate(f) => {
                let text = lines.join("\n");
                let mut cut = (text.len() as f64 * f) as usize;
                while !text.is_char_boundary(cut) {
                    cut -= 1;
                }
                lines = text[..cut].lines().map(str::to_owned).collect();
            }
            _ => {}
        }
    }
    lines.join("\n")
}

/// The error names the file, and the key or the line.
fn check_error(e: &SceneError, file: &Path, overrides: &[String]) {
    let text = e.to_string();
    assert!(
        text.starts_with(&file.display().to_string()),
        "error does not start with the file: {text}"
    );
    match e {
        SceneError::Parse { message, .. } => assert!(
            message.contains("line ") && message.contains("column "),
            "parse error without a line: {text}"
        ),
        SceneError::Invalid { key, .. } => assert!(!key.is_empty(), "no key: {text}"),
        SceneError::Override { arg, message, .. } => {
            assert!(overrides.contains(arg), "{arg} is not an override: {text}");
            assert!(!message.is_empty() && !message.contains("line "), "{text}");
        }
        SceneError::Io { .. } | SceneError::Rebuild { .. } => panic!("unexpected: {text}"),
    }
}

/// Run `f`, turning a panic into a test failure that shows the input.
fn no_panic<T>(what: &str, input: &dyn std::fmt::Debug, f: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(_) => panic!("{what} panicked on {input:?}"),
    }
}

#[test]
fn mutated_scene_texts_never_panic_and_every_error_names_file_and_key_or_line() {
    let files = scene_files();
    let (mut ok, mut err) = (0u64, 0u64);
    for case in 0..TEXT_CASES {
        let mut g = Gen::case(case);
        let (path, src) = &files[g.below(files.len())];
        let edits: Vec<Edit> = (0..1 + g.below(3)).map(|_| edit(&mut g)).collect();
        let text = apply(src, &edits);
        match no_panic("parse", &(case, &text), || parse(path, &text)) {
            Ok(_) => ok += 1,
            Err(e) => {
                check_error(&e, path, &[]);
                err += 1;
            }
        }
    }
    eprintln!(
        "scene texts: {} generated, {ok} accepted, {err} rejected",
        ok + err
    );
    assert_eq!(ok + err, TEXT_CASES);
    assert!(
        err > TEXT_CASES / 4 && ok > 0,
        "{ok} accepted, {err} rejected"
    );
}

#[test]
fn generated_overrides_never_panic_and_every_error_names_file_and_argument_or_key() {
    let files = scene_files();
    let keys: Vec<Vec<String>> = files.iter().map(|(_, s)| keys(s)).collect();
    let (mut ok, mut err) = (0u64, 0u64);
    for case in 0..OVERRIDE_CASES {
        let mut g = Gen::case(1 << 40 | case);
        let f = g.below(files.len());
        let path = &files[f].0;
        let overrides: Vec<String> = (0..1 + g.below(3))
            .map(|_| {
                let mut k = g.pick(&keys[f]).clone();
                if g.chance(0.25) {
                    k = format!("{k}.{}", g.word("abcdefghijklmnopqrstuvwxyz_", 1, 10));
                }
                let sep = *g.pick(&["=", "=", "=", " = ", "", "==", "."]);
                format!("{k}{sep}{}", value(&mut g))
            })
            .collect();
        match no_panic("load_with_overrides", &(case, &overrides), || {
            load_with_overrides(path, &overrides)
        }) {
            Ok(_) => ok += 1,
            Err(e) => {
                check_error(&e, path, &overrides);
                err += 1;
            }
        }
    }
    eprintln!(
        "override sets: {} generated, {ok} accepted, {err} rejected",
        ok + err
    );
    assert_eq!(ok + err, OVERRIDE_CASES);
    assert!(
        err > OVERRIDE_CASES / 4 && ok > 0,
        "{ok} accepted, {err} rejected"
    );
}
