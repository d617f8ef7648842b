//! Faulty capacitive threshold sensing (issue 16): dropped, doubled and
//! spurious pulses, each at a high rate, on the capacitive calibration scene.
//! With the default event gate every run completes, and its figures are
//! finite numbers; with the gate off a doubled pulse is a clean error
//! (exit 1, the cause named), never a panic (exit 101).

use crate::twin_bin;

const SCENE: &str = "scenes/twin/calibrate.toml";

/// `twin run SCENE --seeds 2` with `--set thresholds.capacitive.KEY` for each
/// of `sets`: its exit code, stderr and (when it succeeded) summary.json.
fn run(sets: &[&str]) -> (i32, String, Option<serde_json::Value>) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut cmd = twin_bin();
    cmd.args(["run", SCENE, "--seeds", "2", "--no-record", "--out"])
        .arg(&out);
    for s in sets {
        cmd.args(["--set", &format!("thresholds.capacitive.{s}")]);
    }
    let o = cmd.output().unwrap();
    let summary = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .map(|t| serde_json::from_str(&t).unwrap());
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        summary,
    )
}

#[test]
fn every_pulse_fault_is_survived_with_the_default_gate() {
    for sets in [
        &["fault_drop_fraction=0.5"][..],
        &["fault_double_fraction=0.2"],
        &["fault_spurious_per_s=200"],
        &[
            "fault_drop_fraction=0.1",
            "fault_double_fraction=0.1",
            "fault_spurious_per_s=20",
        ],
    ] {
        let (code, err, summary) = run(sets);
        assert_eq!(code, 0, "{sets:?}: {err}");
        let rows = summary.unwrap()["rows"].as_array().unwrap().clone();
        assert!(!rows.is_empty(), "{sets:?}");
        for r in rows {
            for key in ["best_ppm", "heldout_best_ppm", "capacitive_events_per_run"] {
                let v = r[key].as_f64();
                assert!(
                    v.is_some_and(f64::is_finite),
                    "{sets:?}: {key} = {}",
                    r[key]
                );
            }
        }
    }
}

#[test]
fn a_doubled_pulse_without_the_gate_is_a_clean_error() {
    let (code, err, summary) = run(&["fault_double_fraction=0.2", "event_gate_nis=0"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("innovation"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(summary.is_none(), "a failed run left a summary");
}
