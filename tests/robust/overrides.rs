//! `--set KEY=VALUE` errors name the argument and its key, never a line of
//! the scene file: the file has no line for an override, and the parser's
//! line would be one of the rebuilt text (issue 16: `--set
//! plant.natural_freq=5` on table1.toml reported "line 60" of a file that
//! has fewer lines).

use std::path::Path;

use twin::scene::{SceneError, load_with_overrides};

const TABLE1: &str = "scenes/paper/table1.toml";

fn set(o: &str) -> SceneError {
    load_with_overrides(Path::new(TABLE1), &[o.to_owned()])
        .expect_err(&format!("--set {o} accepted"))
}

#[test]
fn an_override_error_names_the_argument_and_its_key_not_a_line() {
    let lines = std::fs::read_to_string(TABLE1).unwrap().lines().count();
    for (o, key, needle) in [
        // Unknown key (the example): the parser's message, no line.
        (
            "plant.natural_freq=5",
            "plant.natural_freq",
            "unknown field `natural_freq`",
        ),
        // Wrong type.
        (
            "plant.damping_ratio=abc",
            "plant.damping_ratio",
            "expected f64",
        ),
        (
            "timing.ticks_per_sample=-3",
            "timing.ticks_per_sample",
            "expected u32",
        ),
        // Out of range: the validator's message.
        (
            "plant.damping_ratio=2",
            "plant.damping_ratio",
            "must be in (0, 1)",
        ),
        ("plant.damping_ratio=nan", "plant.damping_ratio", "must be"),
        // Malformed overrides.
        ("plant.damping_ratio", "plant.damping_ratio", "KEY=VALUE"),
        ("plant..damping_ratio=0.1", "plant..damping_ratio", "empty"),
        ("=0.1", "", "empty"),
        (
            "plant.damping_ratio.x=1",
            "plant.damping_ratio.x",
            "not a table",
        ),
    ] {
        let e = set(o);
        match &e {
            SceneError::Override {
                file,
                arg,
                key: k,
                message,
            } => {
                assert_eq!(file, Path::new(TABLE1), "{e}");
                assert_eq!(arg, o, "{e}");
                assert_eq!(k, key, "{e}");
                assert!(message.contains(needle), "{o}: `{needle}` not in: {e}");
                assert!(!message.contains("line"), "{o}: a line in: {e}");
            }
            other => panic!("{o}: expected SceneError::Override, got {other:?}"),
        }
        let text = e.to_string();
        assert!(
            text.starts_with(TABLE1) && text.contains(&format!("--set `{o}`")),
            "{text}"
        );
        assert!(!text.contains("parse error at line"), "{text}");
        for n in lines..lines + 200 {
            assert!(!text.contains(&format!("line {n}")), "{text}");
        }
    }
}

#[test]
fn the_second_of_two_overrides_is_blamed_when_it_is_the_bad_one() {
    let o = [
        "timing.ticks_per_sample=100".to_owned(),
        "plant.natural_freq=5".to_owned(),
    ];
    match load_with_overrides(Path::new(TABLE1), &o) {
        Err(SceneError::Override { arg, .. }) => assert_eq!(arg, o[1]),
        other => panic!("{other:?}"),
    }
}

#[test]
fn an_error_the_file_has_on_its_own_keeps_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let src = std::fs::read_to_string(TABLE1).unwrap();
    let (before, after) = src.split_at(src.find("damping_ratio =").unwrap());
    let line = before.lines().count() + 1;
    let bad = format!(
        "{before}damping_ratio = 1.5\n{}",
        after.split_once('\n').unwrap().1
    );
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, bad).unwrap();
    // An override of another key: the file's own error, at its own line.
    match load_with_overrides(&path, &["seeds=2".to_owned()]) {
        Err(SceneError::Invalid { key, line: l, .. }) => {
            assert_eq!(key, "plant.damping_ratio");
            assert_eq!(l, Some(line));
        }
        other => panic!("{other:?}"),
    }
    // An override that fixes it: accepted.
    assert!(load_with_overrides(&path, &["plant.damping_ratio=0.05".to_owned()]).is_ok());
}

#[test]
fn the_binary_reports_the_argument() {
    let dir = tempfile::tempdir().unwrap();
    let out = crate::twin_bin()
        .args([
            "run",
            TABLE1,
            "--no-record",
            "--set",
            "plant.natural_freq=5",
            "--out",
        ])
        .arg(dir.path().join("out"))
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("table1.toml: --set `plant.natural_freq=5`: key `plant.natural_freq`: unknown field `natural_freq`"),
        "{stderr}"
    );
    assert!(!stderr.contains("line"), "{stderr}");
    assert!(!dir.path().join("out").exists());
}
