//! The `twin` binary end to end (issue 13): `estimate`, `identify`,
//! `lab-recording` and `run --export-recording`, their exit codes, and bad
//! input reported on stderr with the file and line.

use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_twin");

fn twin(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the twin binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// Data rows of a CSV file (header excluded).
fn rows(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).expect("readable");
    text.lines().filter(|l| !l.starts_with('#')).count() - 1
}

#[test]
fn lab_recording_then_estimate_exit_zero_and_write_their_files() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rec = dir.path().join("rec");
    let o = twin(&["lab-recording", "--rows", "4000", "--out", s(&rec)]);
    assert!(o.status.success(), "lab-recording: {}", stderr(&o));
    assert_eq!(rows(&rec.join("analog.csv")), 4000);
    let events = rows(&rec.join("events.csv"));
    // "about 6 % as many events" as analog rows.
    assert!((100..=400).contains(&events), "{events} events");
    let out = dir.path().join("est");
    let o = twin(&[
        "estimate",
        "--analog",
        s(&rec.join("analog.csv")),
        "--events",
        s(&rec.join("events.csv")),
        "--model",
        s(&rec.join("model.toml")),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "estimate: {}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.starts_with(&format!("4000 analog rows, {events} events, ")),
        "{stdout}"
    );
    // One node per event and per analog sample after the first (which sets
    // the initial state), one trace row per node.
    assert!(
        stdout.contains(&format!("{} nodes", 3999 + events)),
        "{stdout}"
    );
    assert_eq!(rows(&out.join("trace.csv")), 3999 + events);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("written"))
            .expect("JSON");
    assert!(summary.is_object());
}

#[test]
fn estimate_on_a_bad_file_exits_non_zero_naming_file_and_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rec = dir.path().join("rec");
    assert!(
        twin(&["lab-recording", "--rows", "200", "--out", s(&rec)])
            .status
            .success()
    );
    let analog = rec.join("analog.csv");
    let text = std::fs::read_to_string(&analog).expect("readable");
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    // Line 6 of the file (1-based) loses its last column.
    let cut = lines[5].rfind(',').expect("a CSV row");
    lines[5].truncate(cut);
    std::fs::write(&analog, lines.join("\n") + "\n").expect("writable");
    let out = dir.path().join("est");
    let o = twin(&[
        "estimate",
        "--analog",
        s(&analog),
        "--events",
        s(&rec.join("events.csv")),
        "--model",
        s(&rec.join("model.toml")),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains(&format!("{}:6:", analog.display())), "{e}");
    assert!(e.contains("expected 3"), "{e}");
    assert!(!out.join("summary.json").exists(), "nothing written");
    // A model key out of range: the model file, the key and its line.
    let model = rec.join("model.toml");
    let m = std::fs::read_to_string(&model).expect("readable");
    let m = m.replace("damping_ratio = ", "damping_ratio = -");
    std::fs::write(&model, &m).expect("writable");
    let line = m
        .lines()
        .position(|l| l.starts_with("damping_ratio"))
        .expect("key")
        + 1;
    let o = twin(&[
        "estimate",
        "--analog",
        s(&rec.join("analog.csv")),
        "--events",
        s(&rec.join("events.csv")),
        "--model",
        s(&model),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains(&model.display().to_string()), "{e}");
    assert!(e.contains("damping_ratio"), "{e}");
    assert!(
        e.contains(&format!("line {line}")) || e.contains(&format!(":{line}")),
        "{e}"
    );
}

#[test]
fn identify_recovers_a_sweep_and_reports_a_bad_line() {
    let (f_n, zeta, gain) = (1500.0_f64, 0.04_f64, 0.02_f64);
    let wn = std::f64::consts::TAU * f_n;
    let mut csv = String::from("freq_hz,h_re_rad_per_v,h_im_rad_per_v\n");
    for i in 0..=200 {
        let f = 1200.0 + 3.0 * f64::from(i);
        let h = twin_estimation::identify::receptance(wn, zeta, gain, std::f64::consts::TAU * f);
        csv.push_str(&format!("{f},{},{}\n", h.re, h.im));
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = dir.path().join("sweep.csv");
    std::fs::write(&sweep, &csv).expect("writable");
    let json = dir.path().join("id.json");
    let o = twin(&["identify", "--sweep", s(&sweep), "--json", s(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("written")).expect("JSON");
    let results = v["results"].as_array().expect("results");
    assert!(!results.is_empty());
    for r in results {
        let f = r["natural_freq_hz"]["value"].as_f64().expect("f_n");
        let z = r["damping_ratio"]["value"].as_f64().expect("zeta");
        // Noise-free data: every method recovers the model closely.
        assert!((f / f_n - 1.0).abs() < 1e-3, "{r}");
        assert!((z / zeta - 1.0).abs() < 1e-2, "{r}");
    }
    // Line 4 is not a number: exit 1, stderr names the file and line 4.
    let mut lines: Vec<&str> = csv.lines().collect();
    lines[3] = "1206,oops,0.1";
    std::fs::write(&sweep, lines.join("\n") + "\n").expect("writable");
    let o = twin(&["identify", "--sweep", s(&sweep)]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains(&sweep.display().to_string()), "{e}");
    assert!(e.contains(":4") || e.contains("line 4"), "{e}");
    let o = twin(&["identify", "--sweep", s(&dir.path().join("absent.csv"))]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("absent.csv"), "{}", stderr(&o));
}

#[test]
fn run_export_recording_writes_a_recording_estimate_accepts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let exp = dir.path().join("exp");
    let o = twin(&[
        "run",
        "scenes/paper/table1.toml",
        "--seeds",
        "2",
        "--no-record",
        "--set",
        "metrics.cycles=30",
        "--set",
        "metrics.averaged_cycles=10",
        "--out",
        s(&out),
        "--export-recording",
        s(&exp),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("summary.json").exists() && out.join("seeds.json").exists());
    // One recording per case and update model: table1 has cases 1, 2, 3, 5
    // and updates none, perfect, timing_aware.
    for case in ["1", "2", "3", "5"] {
        for update in ["none", "perfect", "timing_aware"] {
            let d = exp.join(case).join(update);
            for f in ["analog.csv", "events.csv", "model.toml"] {
                assert!(d.join(f).exists(), "{}", d.join(f).display());
            }
        }
    }
    let d = exp.join("3").join("timing_aware");
    let est = dir.path().join("est");
    let o = twin(&[
        "estimate",
        "--analog",
        s(&d.join("analog.csv")),
        "--events",
        s(&d.join("events.csv")),
        "--model",
        s(&d.join("model.toml")),
        "--out",
        s(&est),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // One node per event and per analog sample after the first.
    let events = rows(&d.join("events.csv"));
    assert!(events > 0);
    assert_eq!(
        rows(&est.join("trace.csv")),
        rows(&d.join("analog.csv")) - 1 + events
    );
}

#[test]
fn bad_scene_and_bad_arguments_exit_non_zero() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper/table1.toml"),
    )
    .expect("readable");
    let text = text.replace("damping_ratio = 0.05 ", "damping_ratio = -0.05 ");
    std::fs::write(&scene, &text).expect("writable");
    let line = text
        .lines()
        .position(|l| l.starts_with("damping_ratio = -0.05"))
        .expect("edited")
        + 1;
    let o = twin(&[
        "run",
        s(&scene),
        "--no-record",
        "--out",
        s(&dir.path().join("o")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("bad.toml") && e.contains("plant.damping_ratio"),
        "{e}"
    );
    assert!(
        e.contains(&format!("line {line}")) || e.contains(&format!(":{line}")),
        "{e}"
    );
    // clap's usage errors exit 2.
    assert_eq!(twin(&["run"]).status.code(), Some(2));
    assert_eq!(
        twin(&["lab-recording", "--rows", "1", "--out", "x"])
            .status
            .code(),
        Some(2)
    );
}
