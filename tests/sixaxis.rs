//! The six-axis estimation study (`[six_axis]`, twin/src/sixaxis.rs): which
//! axes the four legs can drive, the per-axis identification against the
//! linearisation's modal analysis, the symmetric stage (undriven axes still,
//! thresholds beating analog-only, the coupled filter equal to six per-axis
//! ones: a second method), the asymmetric stage (the coupled filter better),
//! determinism across thread counts, and bad keys naming file, key and line.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use twin::model::derived::Derived;
use twin::model::six_axis::drive::drivability;
use twin::scene::{SceneError, UpdateModel, load_with_overrides, parse};
use twin::study::estimator::Estimator;
use twin::study::sixaxis::metrics::SixAxisFilter;
use twin::study::sixaxis::run;
use twin::study::sixaxis::summary::{AxisSummary, SixAxisSummary};
use twin_mechanics::stage::{modal_analysis, rx_pattern};

const SCENE: &str = "scenes/twin/sixaxis.toml";

fn set(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| (*s).to_owned()).collect()
}

fn study(extra: &[&str], seeds: u32, threads: usize) -> (SixAxisSummary, Derived) {
    let s = load_with_overrides(Path::new(SCENE), &set(extra)).unwrap();
    let d = Derived::new(&s).unwrap();
    let m = d.stage.clone().unwrap();
    (run(&s, &m, seeds, threads).unwrap(), d)
}

fn rms(a: &AxisSummary, filter: SixAxisFilter, update: UpdateModel) -> f64 {
    a.results
        .iter()
        .find(|r| r.filter == filter && r.update == update && r.estimator == Estimator::Smoother)
        .unwrap()
        .rms_error_rad_s
}

const ASYM: &str = "stage.leg_stiffness_scale=[1.1, 1.0, 1.0, 1.0]";

#[test]
fn four_legs_drive_z_rx_ry_and_the_rx_pattern_is_the_mechanics_one() {
    let s = load_with_overrides(Path::new(SCENE), &[]).unwrap();
    let d = Derived::new(&s).unwrap();
    let m = d.stage.as_ref().unwrap();
    let e = 2.0 / m.params.platform_x_m;
    let dr = drivability(&m.lin, &[e, e, e, 1.0, 1.0, 1.0]).unwrap();
    assert_eq!(dr.rank, 3, "{dr:?}");
    for (j, r) in dr.reach.iter().enumerate() {
        if [2, 3, 4].contains(&j) {
            assert!((r - 1.0).abs() < 1e-9, "axis {j} reach {r}");
        } else {
            assert!(r.abs() < 1e-9, "axis {j} reach {r}");
            assert_eq!(dr.pattern[j], [0.0; 4]);
        }
    }
    // The pattern the legs cannot use: orthogonal to z, rx and ry, it moves
    // nothing (the singular value is zero).
    let z = dr.pattern[2];
    let (rx, ry) = (dr.pattern[3], dr.pattern[4]);
    let dot = |a: [f64; 4], b: [f64; 4]| (0..4).map(|k| a[k] * b[k]).sum::<f64>();
    assert!(dot(z, rx).abs() < 1e-9 && dot(z, ry).abs() < 1e-9 && dot(rx, ry).abs() < 1e-9);
    let g = m.lin.static_gain().unwrap();
    let null = [1.0, -1.0, 1.0, -1.0];
    for i in 0..6 {
        let moved: f64 = (0..4).map(|k| g[(i, k)] * null[k]).sum();
        let scale: f64 = (0..4).map(|k| g[(i, k)].abs()).sum::<f64>().max(1e-30);
        assert!(
            moved.abs() < 1e-9 * scale.max(g.amax()),
            "axis {i}: {moved}"
        );
    }
    assert!(dr.singular_values_rad_per_v[3] < 1e-9 * dr.singular_values_rad_per_v[0]);
    // On the symmetric stage the least-squares rx pattern is sign(B_rx,k).
    let p = rx_pattern(&m.lin).unwrap();
    for k in 0..4 {
        assert!(
            (dr.pattern[3][k] - p[k]).abs() < 1e-9,
            "{:?} vs {p:?}",
            dr.pattern[3]
        );
    }
}

#[test]
fn symmetric_stage_undriven_axes_still_thresholds_help_coupled_equals_per_axis() {
    let (x, d) = study(&[], 2, 2);
    let modes = modal_analysis(&d.stage.as_ref().unwrap().lin).unwrap();
    let driven_pp = x
        .axes
        .iter()
        .filter(|a| a.driven)
        .map(|a| a.motion_pp_rad)
        .fold(f64::INFINITY, f64::min);
    assert!(driven_pp > 1e-3, "{driven_pp}");
    for (j, a) in x.axes.iter().enumerate() {
        // Identification from the twin vs the linearisation's modes.
        let id = &a.identified;
        let tol = (3.0 * id.natural_freq_std_hz).max(1e-3 * modes[j].freq_hz);
        assert!(
            (id.natural_freq_hz - modes[j].freq_hz).abs() <= tol,
            "{}: {} vs {} Hz",
            a.axis,
            id.natural_freq_hz,
            modes[j].freq_hz
        );
        assert!((id.damping_ratio / modes[j].damping_ratio - 1.0).abs() < 1e-2);
        assert_eq!(a.driven, [2, 3, 4].contains(&j), "{}", a.axis);
        if !a.driven {
            assert!(
                a.motion_pp_rad < 1e-12 * driven_pp,
                "{} moves {}",
                a.axis,
                a.motion_pp_rad
            );
            continue;
        }
        let none = rms(a, SixAxisFilter::PerAxis, UpdateModel::None);
        let ta = rms(a, SixAxisFilter::PerAxis, UpdateModel::TimingAware);
        // Measured (these 2 seeds): z 0.52, rx 0.22, ry 0.66.
        assert!(
            ta < 0.75 * none,
            "{}: thresholds {ta} vs analog only {none}",
            a.axis
        );
        // The decoupled stage: the 12-state filter is six 2-state ones.
        let c = rms(a, SixAxisFilter::Coupled, UpdateModel::TimingAware);
        assert!(
            (c / ta - 1.0).abs() < 1e-3,
            "{}: coupled {c} vs per-axis {ta}",
            a.axis
        );
    }
}

#[test]
fn asymmetric_stage_coupled_filter_beats_per_axis_filters() {
    let (x, _) = study(&[ASYM], 2, 2);
    for a in x.axes.iter().filter(|a| a.driven) {
        for u in [UpdateModel::None, UpdateModel::TimingAware] {
            let per = rms(a, SixAxisFilter::PerAxis, u);
            let c = rms(a, SixAxisFilter::Coupled, u);
            // Measured (these 2 seeds): analog only z 0.64, rx 0.34, ry 0.16;
            // timing-aware z 0.38, rx 0.59, ry 0.32.
            assert!(
                c < 0.8 * per,
                "{} {u:?}: coupled {c} vs per-axis {per}",
                a.axis
            );
        }
    }
}

#[test]
fn one_and_two_threads_give_identical_summaries() {
    let extra = [ASYM, "metrics.cycles=30", "metrics.averaged_cycles=10"];
    let (a, _) = study(&extra, 2, 1);
    let (b, _) = study(&extra, 2, 2);
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn bad_six_axis_keys_name_file_key_and_line() {
    let src = std::fs::read_to_string(SCENE).unwrap();
    let path = Path::new("bad.toml");
    let e = parse(
        path,
        &src.replacen("amplitude_rad = 8.7266e-4", "amplitude_rad = -1.0", 1),
    )
    .unwrap_err();
    match &e {
        SceneError::Invalid { key, line, .. } => {
            assert_eq!(key, "six_axis.drive[0].amplitude_rad");
            let want = src
                .lines()
                .position(|l| l.starts_with("amplitude_rad = 8.7266e-4"))
                .unwrap()
                + 1;
            assert_eq!(*line, Some(want));
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().starts_with("bad.toml:"), "{e}");
    let e = parse(path, &src.replacen("axis = \"ry\"", "axis = \"rx\"", 1)).unwrap_err();
    assert!(e.to_string().contains("six_axis.drive[1].axis"), "{e}");
    let e = parse(
        path,
        &src.replacen("coupled = true", "coupled = true\ncouple = 1", 1),
    )
    .unwrap_err();
    assert!(e.to_string().contains("couple"), "{e}");
    // An axis the legs cannot drive is refused when the stage is known.
    let s = parse(path, &src.replacen("axis = \"ry\"", "axis = \"rz\"", 1)).unwrap();
    let d = Derived::new(&s).unwrap();
    let err = run(&s, d.stage.as_ref().unwrap(), 1, 1)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("six_axis.drive[1].axis") && err.contains("z, rx, ry"),
        "{err}"
    );
    let twin::scene::Invalid { key, message } =
        twin::model::six_axis::drive::check_drivable(&s, d.stage.as_ref().unwrap()).unwrap_err();
    assert_eq!(key, "six_axis.drive[1].axis");
    assert!(message.contains("axis rz cannot be driven"), "{message}");
}

#[test]
fn linearised_stage_starts_at_rest_at_r0_in_static_equilibrium() {
    // prototype.toml: r(0) = min_rad = -0.0049386 rad.
    let s = load_with_overrides(Path::new("scenes/twin/prototype.toml"), &[]).unwrap();
    let d = Derived::new(&s).unwrap();
    let m = d.stage.as_ref().unwrap();
    let r0 = d.reference_rad[0];
    assert!(r0 < -4e-3, "{r0}");
    let quiet = twin_mechanics::PeriodicDisturbance::none();
    let mut p = m.drive(0.0, 0.0, quiet, r0).unwrap();
    assert_eq!(p.pose()[3], r0);
    assert!(p.velocity().iter().all(|v| *v == 0.0));
    // Equilibrium: the input that holds rx at r0 statically, u = r0 / g,
    // leaves every axis where it is (second check: the dynamics).
    let u0 = r0 / m.static_gain[3];
    let start = p.pose();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    for _ in 0..2000 {
        p.advance(u0, &mut rng);
    }
    for (a, b) in p.pose().iter().zip(&start) {
        assert!((a - b).abs() <= 1e-9 * r0.abs(), "{a} vs {b}");
    }
}

#[test]
fn stage_model_json_shows_the_identified_model_the_filter_used() {
    let s = load_with_overrides(
        Path::new("scenes/twin/stage.toml"),
        &set(&[
            "metrics.cycles=4",
            "metrics.averaged_cycles=2",
            "control.ilc.gain_v_per_rad=1000.0",
            "filter.model_freq_error_fraction=0.01",
        ]),
    )
    .unwrap();
    let d = Derived::new(&s).unwrap();
    let id = d.identified.clone().unwrap();
    let r = twin::study::experiment::run_scene_with(
        &s,
        &d,
        &twin::study::runner::RunOptions {
            threads: 1,
            seeds: Some(1),
            record_seed: None,
        },
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    twin::io::output::write_all(dir.path(), &s, &d, &r).unwrap();
    let text = std::fs::read_to_string(dir.path().join("1").join("model.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let c = &json["continuous"];
    let f = c["natural_freq_hz"].as_f64().unwrap();
    assert_eq!(f, id.natural_freq_hz * 1.01);
    assert_ne!(f, s.plant.natural_freq_hz * 1.01);
    assert_eq!(c["gain_rad_per_v"].as_f64().unwrap(), id.gain_rad_per_v);
    // ... and agrees with the continuous A the filter ran: a21 = -ω².
    let a21 = c["a"][1][0].as_f64().unwrap();
    let w = std::f64::consts::TAU * f;
    assert!((a21 / (-w * w) - 1.0).abs() < 1e-12, "{a21}");
}

#[test]
fn undriven_axes_moved_by_coupling_need_the_coupled_filter() {
    // A centre of mass 50 um above the platform breaks z -> -z: ry drags x
    // and rx drags y. x and y have no drive; to their per-axis filters the
    // coupling is process noise, to the 12-state filter it is the model.
    let (x, _) = study(&["stage.com_offset_m=[0.0, 0.0, 50.0e-6]"], 2, 2);
    for name in ["x", "y"] {
        let a = x.axes.iter().find(|a| a.axis == name).unwrap();
        assert!(!a.driven);
        assert!(a.motion_pp_rad > 1e-6, "{name} moves {}", a.motion_pp_rad);
        for u in [UpdateModel::None, UpdateModel::TimingAware] {
            let per = rms(a, SixAxisFilter::PerAxis, u);
            let c = rms(a, SixAxisFilter::Coupled, u);
            // Measured (these 2 seeds): x 0.030 / 0.013, y 0.076 / 0.017.
            assert!(c < 0.2 * per, "{name} {u:?}: coupled {c} vs per-axis {per}");
        }
    }
}

/// Tracking RMS of a driven axis with the per-axis filter of `update` in
/// the loop.
fn tracking(a: &AxisSummary, update: UpdateModel) -> f64 {
    a.tracking
        .as_ref()
        .unwrap()
        .iter()
        .find(|t| t.update == update)
        .unwrap()
        .rms_rad
}

/// Closed loop on the asymmetric stage: the per-axis filters do not model
/// the coupling and the periodic input tones (5 % of the peak input) are
/// modelled by no filter. A PD per driven axis on its timing-aware per-axis
/// filter (default gains: the one-axis PD's loop gain) must track better
/// than the feedforward alone on every driven axis, rx by at least 40 %
/// (measured: z 2.62e-5 -> 1.58e-5, rx 4.74e-5 -> 1.93e-5, ry 3.57e-5 ->
/// 3.19e-5 rad; a wrong sign or a stale estimate makes it worse).
#[test]
fn pd_on_per_axis_filters_tracks_better_than_open_loop_on_asymmetric_stage() {
    let base = [
        ASYM,
        "metrics.cycles=30",
        "metrics.averaged_cycles=10",
        "six_axis.coupled=false",
        "thresholds.updates=[\"timing_aware\"]",
    ];
    let with = |c: &str| {
        let mut v = base.to_vec();
        v.push(c);
        study(&v, 2, 2).0
    };
    let open = with("six_axis.control=\"none\"");
    let pd = with("six_axis.control=\"pd\"");
    let mut driven = 0;
    for (o, p) in open.axes.iter().zip(&pd.axes) {
        assert_eq!(o.tracking.is_some(), o.driven, "{}", o.axis);
        if !o.driven {
            continue;
        }
        driven += 1;
        let (to, tp) = (
            tracking(o, UpdateModel::TimingAware),
            tracking(p, UpdateModel::TimingAware),
        );
        // Open loop: one recording for every update model.
        assert_eq!(to, tracking(o, UpdateModel::None), "{}", o.axis);
        assert!(tp < to, "{}: pd {tp:e} vs open {to:e}", o.axis);
        if o.axis == "rx" {
            assert!(tp < 0.6 * to, "rx: pd {tp:e} vs open {to:e}");
        }
    }
    assert_eq!(driven, 3);
    // Without the key the summary has no tracking fields (old outputs).
    let (plain, _) = study(&base, 1, 1);
    assert!(plain.control.is_none() && plain.axes.iter().all(|a| a.tracking.is_none()));
}

#[test]
fn closed_loop_is_identical_for_one_and_two_threads() {
    let extra = [
        ASYM,
        "metrics.cycles=20",
        "metrics.averaged_cycles=5",
        "six_axis.control=\"pd\"",
    ];
    let (a, _) = study(&extra, 2, 1);
    let (b, _) = study(&extra, 2, 2);
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn bad_six_axis_control_keys_name_file_key_and_line() {
    let src = std::fs::read_to_string(SCENE).unwrap();
    let path = Path::new("bad.toml");
    let gain = |key: &str, value: &str| {
        src.replacen(
            "samples_per_cycle = 16",
            &format!("samples_per_cycle = 16\n{key} = {value}"),
            1,
        )
    };
    for (key, value) in [
        ("kp_v_per_rad", "-1.0"),
        ("kd_v_s_per_rad", "nan"),
        ("kp_v_per_rad", "inf"),
    ] {
        let bad = gain(key, value);
        let e = parse(path, &bad).unwrap_err();
        match &e {
            SceneError::Invalid { key: k, line, .. } => {
                assert_eq!(k, &format!("six_axis.drive[1].{key}"));
                let want = bad
                    .lines()
                    .position(|l| l.starts_with(&format!("{key} = {value}")))
                    .unwrap()
                    + 1;
                assert_eq!(*line, Some(want), "{e}");
            }
            other => panic!("{other}"),
        }
        assert!(e.to_string().contains(">= 0"), "{e}");
    }
    // A misspelt gain key is refused, naming it.
    let e = parse(path, &gain("kp", "1.0")).unwrap_err();
    assert!(
        e.to_string().contains("kp") && e.to_string().contains("kp_v_per_rad"),
        "{e}"
    );
    // ILC is not implemented for the six-axis study: refused, not ignored.
    let e = parse(
        path,
        &src.replacen("coupled = true", "coupled = true\ncontrol = \"ilc\"", 1),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("six_axis.control") && e.to_string().contains("\"pd\""),
        "{e}"
    );
    // A good gain is accepted.
    parse(path, &gain("kp_v_per_rad", "100.0")).unwrap();
}
