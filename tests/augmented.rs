//! The gain-augmented filter in scenes (`filter.estimate_analog_gain`):
//! with two thresholds and a 1 % analog gain error, the online gain estimate
//! converges to the true gain within its stated uncertainty, that
//! uncertainty is the closed-form least-squares bound of the analog samples,
//! it shrinks as 1/√(run length), and with the option off nothing changes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use twin::scene::{Scene, UpdateModel, parse};
use twin::study::estimator::Estimator;
use twin::study::experiment::run_scene;
use twin::study::runner::RunOptions;
use twin::study::summary::Summary;

const TABLE1: &str = include_str!("../scenes/paper/table1.toml");

/// Table I restricted to its case 2 (no control, +1 % analog gain).
fn case2(cycles: u32, augmented: bool) -> Scene {
    let mut s = parse(Path::new("scenes/paper/table1.toml"), TABLE1).unwrap();
    s.cases.retain(|c| c.id == "2");
    assert_eq!(s.cases.len(), 1);
    assert_eq!(s.cases[0].analog_gain_error, 0.01);
    assert_eq!(s.thresholds.levels_rad.len(), 2);
    s.metrics.cycles = cycles;
    s.filter.estimate_analog_gain = augmented;
    s
}

fn run(s: &Scene, seeds: u32) -> Summary {
    run_scene(
        s,
        &RunOptions {
            threads: 2,
            seeds: Some(seeds),
            record_seed: None,
        },
    )
    .unwrap()
    .summary
}

/// `σ_γ` of the least-squares fit of `y = γ θ + β + v` to `n` samples with
/// `θ` known: `σ_v / (std(θ) √n)`; over the raised-cosine reference of
/// amplitude `a` sampled uniformly in phase, `std(θ) = a / √2`.
fn ls_gain_std(s: &Scene, samples: f64) -> f64 {
    let a = 0.5 * (s.reference.max_rad - s.reference.min_rad);
    let sigma_v = s.analog.noise_fraction * a;
    sigma_v / (a / 2f64.sqrt() * samples.sqrt())
}

#[test]
fn gain_converges_to_the_true_gain_within_its_uncertainty() {
    let seeds = 8;
    let s = case2(100, true);
    let sum = run(&s, seeds);
    let samples = f64::from(s.metrics.cycles * s.reference.samples_per_cycle);
    let bound = ls_gain_std(&s, samples);
    for update in [UpdateModel::Perfect, UpdateModel::TimingAware] {
        let row = sum
            .rows
            .iter()
            .find(|r| r.update == update && r.estimator == Estimator::AugmentedFilter)
            .expect("augmented row");
        let g = row.analog_gain.as_ref().expect("gain estimate");
        assert_eq!(g.runs, 2 * seeds);
        assert_eq!(g.true_gain, 1.01);
        let n = f64::from(g.runs);
        let sigma = 1e-6 * g.mean_gain_std_ppm;
        // Most seeds within 3σ, and a NEES near 1 (mean of 16 χ²(1): ±0.35).
        assert!(
            f64::from(g.gain_within_3sigma) >= 0.85 * n,
            "{update:?}: only {}/{} runs within 3σ",
            g.gain_within_3sigma,
            g.runs
        );
        assert!(
            g.gain_nees > 0.3 && g.gain_nees < 2.5,
            "{update:?}: gain NEES {} (consistent: 1)",
            g.gain_nees
        );
        // The mean over runs is unbiased to 3σ/√n, and rejects the nominal
        // gain 1 that the 2-state filter assumes at more than 3σ/√n.
        assert!(
            (g.mean_gain - g.true_gain).abs() < 3.0 * sigma / n.sqrt(),
            "{update:?}: mean γ̂ {} vs true {} (σ_γ {sigma})",
            g.mean_gain,
            g.true_gain
        );
        assert!(
            g.mean_gain - 1.0 > 3.0 * sigma / n.sqrt(),
            "{update:?}: mean γ̂ {} is not distinguishable from the nominal 1 (σ_γ {sigma})",
            g.mean_gain
        );
        // seeds.json holds the per-run values the row summarises.
        let key = format!(
            "analog_gain/{}/{}/augmented_filter",
            row.case,
            update.name()
        );
        let per = sum.seeds(s.base_seed);
        let series = &per
            .rows
            .iter()
            .find(|r| r.row == key)
            .expect("analog_gain row in seeds.json")
            .series;
        let errs: Vec<f64> = series[0].values.iter().flatten().copied().collect();
        assert_eq!(series[0].metric, "gain_error_ppm");
        assert_eq!(errs.len(), g.runs as usize);
        let mean_err = errs.iter().sum::<f64>() / n;
        assert!((mean_err - g.mean_gain_error_ppm).abs() < 1e-9 * g.mean_gain_error_ppm.abs());
        eprintln!(
            "{update:?}: mean γ̂ {} (true {}), σ_γ {sigma:.3e} (bound {bound:.3e}), NEES {}, {}/{} within 3σ",
            g.mean_gain, g.true_gain, g.gain_nees, g.gain_within_3sigma, g.runs
        );
        // The stated uncertainty is the information the analog samples
        // carry (the thresholds pin θ, so γ is a regression on known θ).
        assert!(
            (sigma / bound - 1.0).abs() < 0.15,
            "{update:?}: σ_γ {sigma} vs least-squares bound {bound}"
        );
    }
}

#[test]
fn gain_uncertainty_shrinks_as_one_over_root_run_length() {
    let seeds = 3;
    let short = run(&case2(100, true), seeds);
    let long = run(&case2(400, true), seeds);
    let std_of = |s: &Summary| {
        s.rows
            .iter()
            .find(|r| {
                r.update == UpdateModel::TimingAware && r.estimator == Estimator::AugmentedFilter
            })
            .and_then(|r| r.analog_gain.as_ref())
            .expect("gain")
            .clone()
    };
    let (a, b) = (std_of(&short), std_of(&long));
    let ratio = b.mean_gain_std_ppm / a.mean_gain_std_ppm;
    assert!(
        (ratio - 0.5).abs() < 0.05,
        "σ_γ over 400 cycles / over 100 = {ratio} (1/√4 = 0.5)"
    );
    assert!(
        b.gain_within_3sigma >= b.runs - 1,
        "{}/{} long runs within 3σ",
        b.gain_within_3sigma,
        b.runs
    );
}

#[test]
fn option_off_changes_nothing_and_on_only_adds_rows() {
    let off = run(&case2(30, false), 2);
    let on = run(&case2(30, true), 2);
    assert!(
        off.rows
            .iter()
            .all(|r| r.analog_gain.is_none() && !r.estimator.is_augmented())
    );
    let text = serde_json::to_string(&off).unwrap();
    assert!(!text.contains("augmented") && !text.contains("analog_gain"));
    let two_state: Vec<String> = on
        .rows
        .iter()
        .filter(|r| !r.estimator.is_augmented())
        .map(|r| serde_json::to_string(r).unwrap())
        .collect();
    let plain: Vec<String> = off
        .rows
        .iter()
        .map(|r| serde_json::to_string(r).unwrap())
        .collect();
    assert_eq!(two_state, plain, "the 2-state rows must not change");
    // One augmented filter and smoother row per threshold update.
    assert_eq!(on.rows.len(), off.rows.len() + 4);
}

#[test]
fn estimate_analog_gain_needs_two_threshold_levels() {
    let text = TABLE1
        .replace(
            "levels_rad = [0.003490658503988659, 0.011344640137963142]",
            "levels_rad = [0.003490658503988659]",
        )
        .replace(
            "input_noise_fraction = 0.02",
            "input_noise_fraction = 0.02\nestimate_analog_gain = true",
        );
    let err = parse(Path::new("bad.toml"), &text).expect_err("one level accepted");
    let shown = err.to_string();
    let line = text
        .lines()
        .position(|l| l.starts_with("estimate_analog_gain"))
        .unwrap()
        + 1;
    assert!(
        shown.starts_with(&format!(
            "bad.toml:{line}: key `filter.estimate_analog_gain`"
        )) && shown.contains("two threshold levels"),
        "{shown}"
    );
    for (key, value) in [
        ("initial_gain_std", "0.0"),
        ("initial_offset_std_fraction", "-1.0"),
        ("gain_walk_psd_per_s", "-1e-9"),
        ("offset_walk_psd_rad2_per_s", "nan"),
    ] {
        let text = TABLE1.replace(
            "input_noise_fraction = 0.02",
            &format!("input_noise_fraction = 0.02\n{key} = {value}"),
        );
        let err = parse(Path::new("bad.toml"), &text).expect_err("bad value accepted");
        assert!(
            err.to_string().contains(&format!("filter.{key}")),
            "{key}: {err}"
        );
    }
}
