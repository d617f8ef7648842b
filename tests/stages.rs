//! The six-axis stage behind the run loop: the linearised and rapier plants
//! run a scene, the rx model identified from the twin matches the
//! linearisation, the coupling sweep separates the symmetric stage from an
//! asymmetric one, `twin modes` writes its documented JSON, and bad `[stage]`
//! values are errors naming the key. (The modal path is covered by the other
//! test files, which check its outputs value for value.)

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

use twin::model::derived::Derived;
use twin::scene::{SceneError, load_with_overrides, parse};
use twin::study::experiment::run_scene_with;
use twin::study::runner::RunOptions;
use twin_mechanics::stage::modal_analysis;

const STAGE: &str = "scenes/twin/stage.toml";

fn opts() -> RunOptions {
    RunOptions {
        threads: 2,
        seeds: Some(1),
        record_seed: None,
    }
}

fn set(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| (*s).to_owned()).collect()
}

#[test]
fn linearised_run_identifies_rx_within_one_percent() {
    let s = load_with_overrides(
        Path::new(STAGE),
        &set(&[
            "metrics.cycles=20",
            "metrics.averaged_cycles=5",
            "control.ilc.gain_v_per_rad=1000.0",
        ]),
    )
    .unwrap();
    let d = Derived::new(&s).unwrap();
    let id = d.identified.clone().expect("a stage plant is identified");
    let m = d.stage.as_ref().expect("stage model");
    let rx = modal_analysis(&m.lin).unwrap()[3];
    assert!(
        (id.natural_freq_hz / rx.freq_hz - 1.0).abs() < 0.01,
        "identified {} Hz vs linearisation {} Hz",
        id.natural_freq_hz,
        rx.freq_hz
    );
    assert!((id.damping_ratio / rx.damping_ratio - 1.0).abs() < 0.01);
    assert!((id.gain_rad_per_v / m.static_gain[3] - 1.0).abs() < 1e-4);
    let r = run_scene_with(&s, &d, &opts()).unwrap();
    assert!(r.summary.identified.is_some());
    let json = serde_json::to_value(&r.summary).unwrap();
    assert!(json["identified"]["natural_freq_hz"].is_f64());
    // Independent of the estimator: the driven rx axis moves through the
    // reference's range (0 to 0.1 degree, within the tracking error: up to
    // 7.5 % measured for one seed, bound 10 %), and the symmetric
    // linearised stage driven on rx moves no other axis (measured below
    // 4e-17 of rx).
    let range = s.reference.max_rad - s.reference.min_rad;
    for row in &r.summary.rows {
        let a = row.cross_axis_amplitude_rad.expect("a stage row");
        assert!(
            (a[3] / range - 1.0).abs() < 0.10,
            "rx {} vs {range}: {row:?}",
            a[3]
        );
        for (j, aj) in a.iter().enumerate().filter(|(j, _)| *j != 3) {
            assert!(*aj < 1e-12 * a[3], "axis {j} moves {aj} rad: {row:?}");
        }
        // Every estimate's best phase error is a fraction of the rate (the
        // largest is 9231 ppm for one seed).
        assert!(row.best_ppm > 0.0 && row.best_ppm < 2e4, "{row:?}");
    }
}

#[test]
fn rapier_plant_runs_a_few_cycles() {
    // T_t = 10 us = one rapier step; ~0.1 s of simulated time in all.
    let s = load_with_overrides(
        Path::new("scenes/twin/prototype.toml"),
        &set(&[
            "stage.plant=\"rapier\"",
            "metrics.cycles=3",
            "metrics.averaged_cycles=1",
            "thresholds.updates=[\"timing_aware\"]",
        ]),
    )
    .unwrap();
    let d = Derived::new(&s).unwrap();
    let id = d.identified.clone().unwrap();
    assert!(
        (id.natural_freq_hz / id.linear_rx_hz - 1.0).abs() < 0.01,
        "{id:?}"
    );
    let r = run_scene_with(&s, &d, &opts()).unwrap();
    // The rapier stage follows the reference's range (measured 1.9 % off,
    // bound 5 %) with an RMS tracking error of 2.5 % of the half range
    // (bound 5 %), and the symmetric stage driven on rx leaves the other
    // axes at rest up to the solver's noise (measured 6e-7 of rx, bound 1e-4).
    let half = 0.5 * (s.reference.max_rad - s.reference.min_rad);
    assert!(!r.summary.rows.is_empty());
    for row in &r.summary.rows {
        let a = row.cross_axis_amplitude_rad.expect("a stage row");
        assert!(
            (a[3] / (2.0 * half) - 1.0).abs() < 0.05,
            "rx {}: {row:?}",
            a[3]
        );
        for (j, aj) in a.iter().enumerate().filter(|(j, _)| *j != 3) {
            assert!(*aj < 1e-4 * a[3], "axis {j} moves {aj} rad: {row:?}");
        }
        assert!(row.tracking_rms_rad < 0.05 * half, "{row:?}");
    }
}

#[test]
fn coupling_symmetric_stage_is_uncoupled_asymmetric_is_not() {
    let s = load_with_overrides(
        Path::new("scenes/twin/coupling.toml"),
        &set(&[
            "coupling.values=[1.0, 1.03]",
            "metrics.cycles=30",
            "metrics.averaged_cycles=10",
        ]),
    )
    .unwrap();
    let d = Derived::new(&s).unwrap();
    let r = run_scene_with(&s, &d, &opts()).unwrap();
    let c = &r.summary.coupling;
    assert_eq!(c.len(), 2);
    let driven = |i: usize| c[i].cross_axis_amplitude_rad[3];
    let cross = |i: usize| {
        (0..6)
            .filter(|j| *j != 3)
            .map(|j| c[i].cross_axis_amplitude_rad[j])
            .fold(0.0_f64, f64::max)
    };
    assert!(driven(0) > 0.0 && driven(1) > 0.0);
    assert!(cross(0) <= 1e-6 * driven(0), "symmetric: {:?}", c[0]);
    assert!(cross(1) > 1e-4 * driven(1), "asymmetric: {:?}", c[1]);
    let json = serde_json::to_value(&r.summary).unwrap();
    let e = &json["coupling"][1];
    for k in ["knob", "value", "best_ppm", "heldout_best_ppm"] {
        assert!(!e[k].is_null(), "{k}");
    }
    assert_eq!(e["cross_axis_amplitude_rad"].as_array().unwrap().len(), 6);
}

#[test]
fn modes_writes_documented_json() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("modes.json");
    let out = Command::new(env!("CARGO_BIN_EXE_twin"))
        .args(["modes", STAGE, "--json"])
        .arg(&f)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("participation"), "{text}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
    let modes = v["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 6);
    let axes: Vec<&str> = modes.iter().map(|m| m["axis"].as_str().unwrap()).collect();
    assert_eq!(axes, ["x", "y", "z", "rx", "ry", "rz"]);
    for m in modes {
        for k in [
            "linear_hz",
            "linear_zeta",
            "sim_hz",
            "sim_zeta",
            "numerical_zeta",
            "residual_numerical_zeta",
        ] {
            assert!(m[k].as_f64().unwrap().is_finite(), "{k}: {m}");
        }
        let (l, s) = (
            m["linear_hz"].as_f64().unwrap(),
            m["sim_hz"].as_f64().unwrap(),
        );
        assert!((s / l - 1.0).abs() < 0.1, "{m}");
    }
    let rx = &modes[3];
    assert!(
        (rx["sim_hz"].as_f64().unwrap() / rx["linear_hz"].as_f64().unwrap() - 1.0).abs() < 0.005
    );
    let p = v["participation"].as_array().unwrap();
    assert_eq!(p.len(), 6);
    for (n, row) in p.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 6);
        let sum: f64 = row.iter().map(|x| x.as_f64().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-9);
        assert!(row[n].as_f64().unwrap() > 0.99);
    }
}

fn invalid_key(src: &str) -> (String, Option<usize>) {
    match parse(Path::new("bad.toml"), src) {
        Err(SceneError::Invalid { key, line, .. }) => (key, line),
        other => panic!("expected an invalid value, got {other:?}"),
    }
}

#[test]
fn bad_stage_values_name_the_key() {
    let base = std::fs::read_to_string(STAGE).unwrap();
    let with = |table: &str, line: &str| base.replacen(table, &format!("{table}\n{line}"), 1);
    let src = with("[stage]", "leg_stiffness_scale = [0.0, 1.0, 1.0, 1.0]");
    let (key, line) = invalid_key(&src);
    assert_eq!(key, "stage.leg_stiffness_scale");
    assert!(line.is_some());
    let (key, _) = invalid_key(&with(
        "[stage]",
        "leg_misalignment_rad = [0.7, 0.0, 0.0, 0.0]",
    ));
    assert_eq!(key, "stage.leg_misalignment_rad");
    let (key, _) = invalid_key(&with("[stage]", "damping_ratio_rx = 1.5"));
    assert_eq!(key, "stage.damping_ratio_rx");
    let (key, _) = invalid_key(&with("[stage]", "segments_per_beam = 1"));
    assert_eq!(key, "stage.segments_per_beam");
    let (key, _) = invalid_key(&with("[stage.rapier]", "substeps = 0"));
    assert_eq!(key, "stage.rapier.substeps");
    // Rapier needs T_t to be a whole number of steps: 1 us ticks are not.
    let src = base.replacen("plant = \"linearised\"", "plant = \"rapier\"", 1);
    let (key, line) = invalid_key(&src);
    assert_eq!(key, "stage.rapier.step_s");
    assert!(line.is_some());
    // Unknown keys and values are parse errors naming them.
    for (bad, needle) in [
        ("stiffness = 2.0", "stiffness"),
        ("preset = \"unknown\"", "unknown"),
    ] {
        let src = with("[stage]", bad).replacen("preset = \"paper_simulation\"\n", "", 1);
        match parse(Path::new("bad.toml"), &src) {
            Err(SceneError::Parse { message, .. }) => {
                assert!(message.contains(needle), "{message}")
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    // A coupling sweep needs a stage plant.
    let src = base.replacen(
        "[timing]",
        "[coupling]\nknob = \"leg_stiffness_scale\"\nvalues = [-1.0]\n\n[timing]",
        1,
    );
    let (key, _) = invalid_key(&src);
    assert_eq!(key, "coupling.values");
}
