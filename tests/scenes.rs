//! Scene files: bad values are rejected with the file, key and line; the
//! binary reports them without panicking or writing anything; a scene's
//! outputs do not depend on the thread count; the paper scene parses to the
//! paper's parameters.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use twin::scene::{ControlKind, Scene, SceneError, UpdateModel, load, parse};
use twin::study::experiment::run_scene;
use twin::study::runner::RunOptions;

const TABLE1: &str = include_str!("../scenes/paper/table1.toml");

/// Marks an edited line, so the test finds it in the text on its own.
const MARK: &str = "# <edited>";

fn bad() -> &'static Path {
    Path::new("bad.toml")
}

/// The 1-based number of the unique line of `text` containing `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    let hits: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains(needle))
        .map(|(i, _)| i + 1)
        .collect();
    assert_eq!(hits.len(), 1, "{needle:?} is not on exactly one line");
    hits[0]
}

/// The index of the unique line of table1 that starts (after indentation)
/// with `prefix`.
fn find_line(lines: &[&str], prefix: &str) -> usize {
    let hits: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with(prefix))
        .map(|(i, _)| i)
        .collect();
    assert_eq!(
        hits.len(),
        1,
        "{prefix:?} does not start exactly one line of table1.toml"
    );
    hits[0]
}

/// Table1 with the line starting with `prefix` replaced by `new_line`
/// (marked), and the 1-based number of that line, found by searching.
fn replace(prefix: &str, new_line: &str) -> (String, usize) {
    let mut lines: Vec<&str> = TABLE1.lines().collect();
    let i = find_line(&lines, prefix);
    let edited = format!("{new_line}   {MARK}");
    lines[i] = &edited;
    let text = lines.join("\n") + "\n";
    let line = line_of(&text, MARK);
    assert_eq!(line, i + 1);
    (text, line)
}

/// Table1 with `new_line` (marked) inserted after the line starting with
/// `prefix`, and the 1-based number of the new line.
fn insert_after(prefix: &str, new_line: &str) -> (String, usize) {
    insert_after_in(TABLE1, prefix, new_line)
}

fn insert_after_in(src: &str, prefix: &str, new_line: &str) -> (String, usize) {
    let mut lines: Vec<&str> = src.lines().collect();
    let i = find_line(&lines, prefix);
    let edited = format!("{new_line}   {MARK}");
    lines.insert(i + 1, &edited);
    let text = lines.join("\n") + "\n";
    let line = line_of(&text, MARK);
    assert_eq!(line, i + 2);
    (text, line)
}

/// Table1 without its `[[case]]` tables.
fn without_cases() -> String {
    let at = TABLE1.find("[[case]]").expect("table1 has cases");
    TABLE1[..at].to_owned()
}

/// Parse must fail with a range error on `key` at `line`.
fn expect_invalid(text: &str, key: &str, line: usize) -> String {
    let err = parse(bad(), text).expect_err("the bad scene was accepted");
    let shown = err.to_string();
    match &err {
        SceneError::Invalid {
            file,
            key: k,
            line: l,
            ..
        } => {
            assert_eq!(file, bad(), "{shown}");
            assert_eq!(k, key, "{shown}");
            assert_eq!(*l, Some(line), "wrong line in: {shown}");
        }
        other => panic!("expected SceneError::Invalid for {key}, got {other:?}"),
    }
    assert!(
        shown.starts_with(&format!("bad.toml:{line}: ")),
        "file and line missing from: {shown}"
    );
    let leaf = key.rsplit('.').next().unwrap();
    assert!(shown.contains(key) && shown.contains(leaf), "{shown}");
    shown
}

/// Parse must fail with a parse error (syntax, unknown key, wrong type) whose
/// message names the file, `needle` (the key) and the line.
fn expect_parse_error(text: &str, needle: &str, line: Option<usize>) -> String {
    let err = parse(bad(), text).expect_err("the bad scene was accepted");
    let shown = err.to_string();
    assert!(
        matches!(err, SceneError::Parse { .. }),
        "expected SceneError::Parse, got {err:?}"
    );
    assert!(shown.starts_with("bad.toml: "), "{shown}");
    assert!(shown.contains(needle), "{needle:?} missing from: {shown}");
    if let Some(line) = line {
        assert!(
            shown.contains(&format!("line {line}")),
            "line {line} missing from: {shown}"
        );
    }
    shown
}

// ---------------------------------------------------------------- parse errors

#[test]
fn unknown_top_level_key() {
    let (text, line) = insert_after("base_seed =", "sedes = 3");
    let shown = expect_parse_error(&text, "sedes", Some(line));
    assert!(shown.contains("unknown field"), "{shown}");
}

#[test]
fn unknown_key_in_plant() {
    let (text, line) = replace("damping_ratio =", "dampnig_ratio = 0.05");
    let shown = expect_parse_error(&text, "dampnig_ratio", Some(line));
    assert!(shown.contains("unknown field"), "{shown}");
}

#[test]
fn string_for_a_float() {
    let (text, line) = replace("damping_ratio =", "damping_ratio = \"0.05\"");
    let shown = expect_parse_error(&text, "damping_ratio", Some(line));
    assert!(shown.contains("invalid type"), "{shown}");
}

#[test]
fn negative_ticks_per_sample() {
    let (text, line) = replace("ticks_per_sample =", "ticks_per_sample = -5");
    expect_parse_error(&text, "ticks_per_sample", Some(line));
}

#[test]
fn unknown_control_kind() {
    let (text, line) = replace("control = \"pd\"", "control = \"lqr\"");
    let shown = expect_parse_error(&text, "control", Some(line));
    assert!(shown.contains("lqr"), "{shown}");
}

#[test]
fn unknown_update_model() {
    let (text, line) = replace("updates =", "updates = [\"perfect\", \"psychic\"]");
    let shown = expect_parse_error(&text, "updates", Some(line));
    assert!(shown.contains("psychic"), "{shown}");
}

#[test]
fn toml_syntax_error() {
    let (text, line) = replace("damping_ratio =", "damping_ratio = = 0.05");
    expect_parse_error(&text, "damping_ratio", Some(line));
}

#[test]
fn no_case_tables() {
    let shown = expect_parse_error(&without_cases(), "case", None);
    assert!(shown.contains("missing field"), "{shown}");
}

// ---------------------------------------------------------------- range errors

#[test]
fn negative_damping() {
    let (text, line) = replace("damping_ratio =", "damping_ratio = -0.05");
    expect_invalid(&text, "plant.damping_ratio", line);
}

#[test]
fn damping_at_or_above_one() {
    for v in ["1.0", "1.5"] {
        let (text, line) = replace("damping_ratio =", &format!("damping_ratio = {v}"));
        expect_invalid(&text, "plant.damping_ratio", line);
    }
}

#[test]
fn non_finite_damping() {
    for v in ["nan", "inf"] {
        let (text, line) = replace("damping_ratio =", &format!("damping_ratio = {v}"));
        expect_invalid(&text, "plant.damping_ratio", line);
    }
}

#[test]
fn zero_ticks_per_sample() {
    let (text, line) = replace("ticks_per_sample =", "ticks_per_sample = 0");
    expect_invalid(&text, "timing.ticks_per_sample", line);
}

#[test]
fn negative_sample_period() {
    let (text, line) = replace("sample_period_s =", "sample_period_s = -50.0e-6");
    expect_invalid(&text, "timing.sample_period_s", line);
}

#[test]
fn natural_frequency_above_nyquist() {
    // T_s = 50 µs: the slow Nyquist frequency is 10 kHz.
    let (text, line) = replace("natural_freq_hz =", "natural_freq_hz = 15000.0");
    let shown = expect_invalid(&text, "plant.natural_freq_hz", line);
    assert!(shown.contains("Nyquist"), "{shown}");
}

#[test]
fn threshold_outside_motion_range() {
    for levels in ["[0.003490658503988659, 0.02]", "[-0.001]", "[0.0]"] {
        let (text, line) = replace("levels_rad =", &format!("levels_rad = {levels}"));
        let shown = expect_invalid(&text, "thresholds.levels_rad", line);
        assert!(shown.contains("outside the motion range"), "{shown}");
    }
}

#[test]
fn repeated_threshold_level() {
    let (text, line) = replace(
        "levels_rad =",
        "levels_rad = [0.003490658503988659, 0.003490658503988659]",
    );
    let shown = expect_invalid(&text, "thresholds.levels_rad", line);
    assert!(shown.contains("repeated"), "{shown}");
}

#[test]
fn no_threshold_update_listed() {
    for updates in ["[]", "[\"none\"]", "[\"none\", \"perfect\"]"] {
        let (text, line) = replace("updates =", &format!("updates = {updates}"));
        expect_invalid(&text, "thresholds.updates", line);
    }
}

#[test]
fn repeated_threshold_update() {
    let (text, line) = replace("updates =", "updates = [\"perfect\", \"perfect\"]");
    let shown = expect_invalid(&text, "thresholds.updates", line);
    assert!(shown.contains("repeated"), "{shown}");
}

#[test]
fn averaged_cycles_above_cycles() {
    let (text, line) = replace("averaged_cycles =", "averaged_cycles = 200");
    expect_invalid(&text, "metrics.averaged_cycles", line);
}

#[test]
fn zero_averaged_cycles() {
    let (text, line) = replace("averaged_cycles =", "averaged_cycles = 0");
    expect_invalid(&text, "metrics.averaged_cycles", line);
}

#[test]
fn zero_seeds() {
    let (text, line) = replace("seeds =", "seeds = 0");
    expect_invalid(&text, "seeds", line);
}

#[test]
fn max_rad_not_above_min_rad() {
    for v in ["0.0", "-0.01"] {
        let (text, line) = replace("max_rad =", &format!("max_rad = {v}"));
        expect_invalid(&text, "reference.max_rad", line);
    }
}

#[test]
fn duplicate_case_id() {
    let (text, line) = replace("id = \"5\"", "id = \"3\"");
    let shown = expect_invalid(&text, "case[3].id", line);
    assert!(shown.contains("repeated"), "{shown}");
}

#[test]
fn empty_case_list() {
    let (text, line) = insert_after_in(&without_cases(), "base_seed =", "case = []");
    let shown = expect_invalid(&text, "case", line);
    assert!(shown.contains("[[case]]"), "{shown}");
}

#[test]
fn zero_noise_fraction() {
    let (text, line) = replace("noise_fraction =", "noise_fraction = 0.0");
    expect_invalid(&text, "analog.noise_fraction", line);
}

#[test]
fn non_positive_ilc_gain() {
    let (text, line) = insert_after("[control.ilc]", "gain_v_per_rad = 0.0");
    expect_invalid(&text, "control.ilc.gain_v_per_rad", line);
}

#[test]
fn learned_harmonics_beyond_nyquist() {
    // N_s = 20: harmonics 0..=10 exist.
    let (text, line) = insert_after("[control.ilc]", "learned_harmonics = 11");
    let shown = expect_invalid(&text, "control.ilc.learned_harmonics", line);
    assert!(
        shown.contains("at most reference.samples_per_cycle / 2 = 10"),
        "{shown}"
    );
    let (text, _) = insert_after("[control.ilc]", "learned_harmonics = 10");
    assert!(parse(bad(), &text).is_ok());
}

#[test]
fn filter_start_and_noise_mismatch_keys() {
    let (text, line) = insert_after("[filter]", "analog_noise_scale = 0.0");
    expect_invalid(&text, "filter.analog_noise_scale", line);
    let (text, line) = insert_after("[filter]", "initial_angle_error_fraction = inf");
    expect_invalid(&text, "filter.initial_angle_error_fraction", line);
    let (text, line) = insert_after("[disturbance]", "fraction_of = \"ac\"");
    expect_parse_error(&text, "fraction_of", Some(line));
}

#[test]
fn missing_file_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no_such_scene.toml");
    let err = load(&path).expect_err("a missing file was loaded");
    assert!(matches!(err, SceneError::Io { .. }), "{err:?}");
    let shown = err.to_string();
    assert!(
        shown.contains(&path.display().to_string()),
        "path missing from: {shown}"
    );
}

// ---------------------------------------------------------------- the binary

fn twin_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_twin"))
}

#[test]
fn binary_rejects_a_bad_scene() {
    let dir = tempfile::tempdir().unwrap();
    let (text, line) = replace("damping_ratio =", "damping_ratio = 1.5");
    std::fs::write(dir.path().join("bad.toml"), &text).unwrap();
    let out = twin_bin()
        .current_dir(dir.path())
        .args(["run", "bad.toml", "--threads", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(
        stderr.contains(&format!("bad.toml:{line}")),
        "file and line missing from: {stderr}"
    );
    assert!(stderr.contains("plant.damping_ratio"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // Nothing but the scene file: no default `out/` folder.
    let entries: Vec<PathBuf> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(entries, vec![dir.path().join("bad.toml")]);
}

#[test]
fn binary_rejects_a_bad_scene_with_out_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (text, _) = replace("ticks_per_sample =", "ticks_per_sample = 0");
    let scene = dir.path().join("bad.toml");
    std::fs::write(&scene, &text).unwrap();
    let out_dir = dir.path().join("results");
    let out = twin_bin()
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(stderr.contains("bad.toml"), "{stderr}");
    assert!(stderr.contains("ticks_per_sample"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out_dir.exists(), "an output folder was created");
}

#[test]
fn binary_rejects_a_syntax_error() {
    let dir = tempfile::tempdir().unwrap();
    let (text, _) = replace("levels_rad =", "levels_rad = [0.0035,");
    std::fs::write(dir.path().join("bad.toml"), &text).unwrap();
    let out = twin_bin()
        .current_dir(dir.path())
        .args(["run", "bad.toml"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(stderr.contains("bad.toml"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!dir.path().join("out").exists());
}

#[test]
fn binary_rejects_a_missing_scene() {
    let dir = tempfile::tempdir().unwrap();
    let out = twin_bin()
        .current_dir(dir.path())
        .args(["run", "nowhere.toml"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(stderr.contains("nowhere.toml"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!dir.path().join("out").exists());
}

#[test]
fn binary_rejects_zero_seeds_and_threads() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper/table1.toml");
    for flag in ["--seeds", "--threads"] {
        let out = twin_bin()
            .current_dir(dir.path())
            .arg("run")
            .arg(&scene)
            .args([flag, "0"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        // clap's usage error exit code.
        assert_eq!(out.status.code(), Some(2), "{flag} 0: {stderr}");
        assert!(
            stderr.contains("invalid value '0'") && stderr.contains(flag),
            "{flag} 0: {stderr}"
        );
        assert!(stderr.contains("is not in 1..="), "{flag} 0: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!dir.path().join("out").exists());
    }
}

// ---------------------------------------------------------------- determinism

/// Table1 cut down: 2 seeds, 30 cycles (10 averaged), a fixed ILC gain.
fn reduced_table1() -> Scene {
    let mut text = String::new();
    for line in TABLE1.lines() {
        let t = line.trim_start();
        let line = if t.starts_with("seeds =") {
            "seeds = 2"
        } else if t.starts_with("cycles =") {
            "cycles = 30"
        } else if t.starts_with("averaged_cycles =") {
            "averaged_cycles = 10"
        } else {
            line
        };
        text.push_str(line);
        text.push('\n');
        if t.starts_with("[control.ilc]") {
            text.push_str("gain_v_per_rad = 40.0\n");
        }
    }
    let s = parse(Path::new("reduced.toml"), &text).unwrap();
    assert_eq!(s.seeds, 2);
    assert_eq!((s.metrics.cycles, s.metrics.averaged_cycles), (30, 10));
    assert_eq!(s.control.ilc.gain_v_per_rad, Some(40.0));
    s
}

/// Every file under `dir`, by relative path.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[test]
fn outputs_do_not_depend_on_threads() {
    let s = reduced_table1();
    let d = twin::model::derived::Derived::new(&s).unwrap();
    let mut runs = Vec::new();
    for threads in [1, 2, 3] {
        let r = run_scene(
            &s,
            &RunOptions {
                threads,
                seeds: None,
                record_seed: None,
            },
        )
        .unwrap();
        assert_eq!(r.summary.seeds, 2);
        assert!(r.summary.ilc_search.is_empty(), "the ILC gain was searched");
        let dir = tempfile::tempdir().unwrap();
        twin::io::output::write_all(dir.path(), &s, &d, &r).unwrap();
        runs.push((threads, files(dir.path()), dir));
    }
    let (_, first, _) = &runs[0];
    let summary = &first[Path::new("summary.json")];
    let json: serde_json::Value = serde_json::from_slice(summary).unwrap();
    // 4 cases × (none, perfect, timing_aware) × (filter, smoother), for the
    // 2-state, the input-bias (`filter.estimate_input_bias`) and the
    // hysteresis filter (`filter.estimate_hysteresis`).
    assert_eq!(json["rows"].as_array().unwrap().len(), 72);
    for case in ["1", "2", "3", "5"] {
        for name in ["trace.csv", "trace_none.csv", "model.json"] {
            let p = Path::new(case).join(name);
            assert!(first.contains_key(&p), "{} missing", p.display());
        }
    }
    for (threads, other, _) in &runs[1..] {
        assert_eq!(
            other[Path::new("summary.json")],
            *summary,
            "summary.json differs with {threads} threads"
        );
        assert_eq!(
            first.keys().collect::<Vec<_>>(),
            other.keys().collect::<Vec<_>>(),
            "{threads} threads wrote other files"
        );
        for (path, bytes) in first {
            assert!(
                other[path] == *bytes,
                "{} differs with {threads} threads",
                path.display()
            );
        }
    }
}

// ---------------------------------------------------------------- good scene

#[test]
fn table1_has_the_papers_parameters() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper/table1.toml");
    let s = load(&path).unwrap();
    assert_eq!(s, parse(Path::new("table1.toml"), TABLE1).unwrap());
    assert_eq!(s.name, "table1");
    assert_eq!(s.seeds, 15);
    assert_eq!(s.plant.natural_freq_hz, 1200.0);
    assert_eq!(s.plant.damping_ratio, 0.05);
    assert_eq!(s.analog.noise_fraction, 0.17);
    let levels = &s.thresholds.levels_rad;
    assert_eq!(levels.len(), 2);
    assert!(
        (levels[0] - 0.2_f64.to_radians()).abs() < 1e-15,
        "{levels:?}"
    );
    assert!(
        (levels[1] - 0.65_f64.to_radians()).abs() < 1e-15,
        "{levels:?}"
    );
    assert_eq!(
        s.thresholds.updates,
        vec![UpdateModel::Perfect, UpdateModel::TimingAware]
    );
    assert_eq!(s.reference.min_rad, 0.0);
    assert!((s.reference.max_rad - 1.0_f64.to_radians()).abs() < 1e-15);
    assert_eq!(s.metrics.cycles, 100);
    assert_eq!(s.metrics.averaged_cycles, 20);
    assert_eq!(s.control.pd.kp_v_per_rad, 1200.0);
    assert_eq!(s.control.pd.kd_v_s_per_rad, 0.15);
    assert!(s.control.pd.feedforward);
    assert_eq!(s.control.ilc.gain_v_per_rad, None);
    assert_eq!(
        s.control.ilc.search_fine,
        (1..=20).map(|i| 10.0 * f64::from(i)).collect::<Vec<_>>()
    );
    let cases: Vec<(&str, ControlKind, f64)> = s
        .cases
        .iter()
        .map(|c| (c.id.as_str(), c.control, c.analog_gain_error))
        .collect();
    assert_eq!(
        cases,
        vec![
            ("1", ControlKind::None, 0.0),
            ("2", ControlKind::None, 0.01),
            ("3", ControlKind::Pd, 0.01),
            ("5", ControlKind::Ilc, 0.01),
        ]
    );
}

#[test]
fn table1_round_trips_through_toml() {
    let s = parse(Path::new("table1.toml"), TABLE1).unwrap();
    let text = toml::to_string(&s).unwrap();
    let back = parse(Path::new("round_trip.toml"), &text).unwrap();
    assert_eq!(back, s);
}

/// A reduced table1 file for runs of the binary.
fn reduced_scene_file(dir: &Path) -> std::path::PathBuf {
    let text = TABLE1
        .replace("seeds = 15", "seeds = 2")
        .replace("cycles = 100 ", "cycles = 20 ")
        .replace("averaged_cycles = 20 ", "averaged_cycles = 5 ")
        .replace("[control.ilc]\n", "[control.ilc]\ngain_v_per_rad = 40.0\n");
    let p = dir.join("small.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn twin_run(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_twin"))
        .args(args)
        .output()
        .unwrap()
}

/// Off-screen recording is the default: `OUT/run.rrd` exists, is non-empty,
/// and no temporary file is left; `--no-record` writes no recording at all
/// and changes no result.
#[test]
fn recording_is_default_and_no_record_writes_none() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = reduced_scene_file(tmp.path());
    let scene = scene.to_str().unwrap();
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let out = twin_run(&["run", scene, "--out", a.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rrd = std::fs::metadata(a.join("run.rrd")).expect("run.rrd written by default");
    assert!(rrd.len() > 10_000, "run.rrd is only {} bytes", rrd.len());
    let leftovers: Vec<_> = std::fs::read_dir(&a)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    let out = twin_run(&["run", scene, "--out", b.to_str().unwrap(), "--no-record"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!b.join("run.rrd").exists(), "--no-record wrote run.rrd");
    let rrds: Vec<_> = std::fs::read_dir(&b)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("rrd"))
        .collect();
    assert!(rrds.is_empty(), "--no-record wrote {rrds:?}");
    assert_eq!(
        std::fs::read(a.join("summary.json")).unwrap(),
        std::fs::read(b.join("summary.json")).unwrap(),
        "recording changed the results"
    );
    let out = twin_run(&[
        "run",
        scene,
        "--out",
        b.to_str().unwrap(),
        "--record-seed",
        "5",
    ]);
    assert!(
        !out.status.success(),
        "--record-seed outside the seeds was accepted"
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("recorded seed 5"));
}

/// The keys of capacitive sensing and the gyro are range-checked too, with
/// the line of the offending key.
#[test]
fn capacitive_and_gyro_keys_are_checked() {
    let base = without_cases();
    let cases = &TABLE1[TABLE1.find("[[case]]").unwrap()..];
    for (table, key, value, dotted) in [
        (
            "[thresholds.capacitive]",
            "readout_snr",
            "0.0",
            "thresholds.capacitive.readout_snr",
        ),
        (
            "[thresholds.capacitive]",
            "outer_radius_m",
            "1.0e-4",
            "thresholds.capacitive.outer_radius_m",
        ),
        (
            "[thresholds.capacitive]",
            "late_horizon_periods",
            "0",
            "thresholds.capacitive.late_horizon_periods",
        ),
        ("[gyro]", "sample_rate_hz", "-1.0", "gyro.sample_rate_hz"),
        ("[gyro]", "bandwidth_hz", "0.0", "gyro.bandwidth_hz"),
        (
            "[gyro]",
            "scale_v_per_rad_s",
            "0.0",
            "gyro.scale_v_per_rad_s",
        ),
    ] {
        let text = format!("{base}{table}\n{key} = {value}\n\n{cases}");
        let line = base.lines().count() + 2;
        expect_invalid(&text, dotted, line);
    }
    let text = format!("{base}[gyro]\nenabled = \"yes\"\n\n{cases}");
    expect_parse_error(&text, "enabled", Some(base.lines().count() + 2));
}

/// `[record] motion_scale` (display exaggeration of the 3D stage) must be a
/// finite number > 0, reported with its line; unknown `[record]` keys are
/// refused; the default is 100.
#[test]
fn record_motion_scale_is_checked() {
    let base = without_cases();
    let cases = &TABLE1[TABLE1.find("[[case]]").unwrap()..];
    for value in ["0.0", "-5.0", "nan", "inf"] {
        let text = format!("{base}[record]\nmotion_scale = {value}\n\n{cases}");
        expect_invalid(&text, "record.motion_scale", base.lines().count() + 2);
    }
    let text = format!("{base}[record]\nmotion_sclae = 10.0\n\n{cases}");
    expect_parse_error(&text, "motion_sclae", Some(base.lines().count() + 2));
    let ok = parse(bad(), &format!("{base}{cases}")).unwrap();
    assert_eq!(ok.record.motion_scale, 100.0);
    let text = format!("{base}[record]\nmotion_scale = 1.0\n\n{cases}");
    assert_eq!(parse(bad(), &text).unwrap().record.motion_scale, 1.0);
}

/// `twin electrodes`: the JSON names the documented keys, each array's peak
/// sits at its threshold level, and the peak moves by less than 1 µrad for a
/// 10 % gap change and for a 0.1° tilt (the property that makes a symmetric
/// electrode array a threshold sensor, paper Fig. 2).
#[test]
fn electrodes_command_reports_peak_invariance() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("e.json");
    let out = twin_run(&[
        "electrodes",
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/paper/table1.toml"),
        "--json",
        json.to_str().unwrap(),
        "--points",
        "201",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        stdout.lines().filter(|l| !l.starts_with('#')).count(),
        202,
        "header + 201 CSV rows"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let peaks = v["peak_angles_rad"].as_array().unwrap();
    let levels = [0.2_f64.to_radians(), 0.65_f64.to_radians()];
    assert_eq!(peaks.len(), 2);
    for (p, l) in peaks.iter().zip(levels) {
        let p = p.as_f64().unwrap();
        assert!(
            (p - l).abs() < 1e-6,
            "peak {p} rad should sit at the level {l} rad"
        );
    }
    let gap = v["peak_shift_rad_per_gap_fraction"].as_f64().unwrap()
        * v["gap_fraction"].as_f64().unwrap();
    let tilt = v["peak_shift_rad_per_tilt_rad"].as_f64().unwrap() * v["tilt_rad"].as_f64().unwrap();
    assert!((v["gap_fraction"].as_f64().unwrap() - 0.1).abs() < 1e-12);
    assert!((v["tilt_rad"].as_f64().unwrap() - 0.1_f64.to_radians()).abs() < 1e-15);
    assert!(
        gap.abs() < 1e-6,
        "peak moves {gap} rad for a 10 % gap change"
    );
    assert!(
        tilt.abs() < 1e-6,
        "peak moves {tilt} rad for a 0.1 deg tilt"
    );
}
