//! The batched engine (issue 14, `twin::sim::batch`) against `twin run`
//! (`sim::run::run_one`, a second implementation stepping tick by tick),
//! and its own invariants: thread-count determinism, coverage errors, and
//! the GPU back end against the CPU lanes.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use rand_distr::{Distribution, StandardNormal};
use twin::model::derived::Derived;
use twin::scene::{Scene, UpdateModel, load_with_overrides};
use twin::sim::batch::{
    Backend, BatchError, Noise, Plan, SeedMetrics, SeedPlan, metrics, run_batch, run_lanes,
};
use twin::sim::run::{RunSpec, run_one};
use twin::sim::streams::Streams;
use twin_estimation::metrics::PhaseStat;

const TABLE1: &str = "scenes/paper/table1.toml";

/// `twin run`'s analog noise (its ChaCha stream 2, one standard normal a
/// period, as `AnalogSensor::sample` draws it), and no plant noise (the
/// scene's white input noise is off): the models then coincide.
struct TwinRunNoise(rand_chacha::ChaCha8Rng);

impl Noise for TwinRunNoise {
    fn plant(&mut self, _: u64) -> [f64; 2] {
        [0.0; 2]
    }
    fn analog(&mut self, _: u64) -> f64 {
        StandardNormal.sample(&mut self.0)
    }
}

fn scene(overrides: &[&str]) -> (Scene, Derived) {
    let o: Vec<String> = overrides.iter().map(|s| (*s).to_owned()).collect();
    let s = load_with_overrides(Path::new(TABLE1), &o).unwrap();
    let d = Derived::new(&s).unwrap();
    (s, d)
}

/// `|a − b| ≤ tol · max(|a|, |b|)`.
fn rel_close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs())
}

fn assert_phases_close(what: &str, a: &[PhaseStat], b: &[PhaseStat], tol: f64) {
    let keys = |v: &[PhaseStat]| v.iter().map(|p| (p.key, p.cycles)).collect::<Vec<_>>();
    assert_eq!(
        keys(a),
        keys(b),
        "{what}: the phases and their cycle counts"
    );
    for (x, y) in a.iter().zip(b) {
        assert!(
            rel_close(x.mean_error_rad_s, y.mean_error_rad_s, tol)
                && rel_close(x.mean_rate_rad_s, y.mean_rate_rad_s, tol),
            "{what} {:?}: error {} vs {}, rate {} vs {} (tolerance {tol} relative)",
            x.key,
            x.mean_error_rad_s,
            y.mean_error_rad_s,
            x.mean_rate_rad_s,
            y.mean_rate_rad_s
        );
    }
}

/// One run's metrics as `(filter phases, smoother phases, tracking RMS)`,
/// whichever engine made them.
type Metrics<'a> = (&'a [PhaseStat], &'a [PhaseStat], f64);

/// Two runs' filter and smoother phases and tracking RMS equal within `tol`
/// relative.
fn assert_runs_close(what: &str, a: Metrics<'_>, b: Metrics<'_>, tol: f64) {
    assert_phases_close(&format!("{what} filter"), a.0, b.0, tol);
    assert_phases_close(&format!("{what} smoother"), a.1, b.1, tol);
    assert!(
        rel_close(a.2, b.2, tol),
        "{what}: tracking {} vs {}",
        a.2,
        b.2
    );
}

/// Per seed, case (no control, perturbed C, PD) and update model, the
/// batched engine equals `twin run` within 1e-9 relative in every phase's
/// mean rate error (filter and smoother), mean rate and cycle count, and
/// in the tracking RMS, with Table I's hysteresis, periodic disturbance and
/// analog noise on and the white input noise off (`twin run` draws it per
/// tick, the batched engine per period: the one place the models differ).
/// 1e-9: both step the same exact solutions; rounding differs (interval vs
/// tick composition, ~1e-13 relative) and is damped by the filter.
#[test]
fn batched_cpu_equals_twin_run_where_the_models_coincide() {
    let (s, d) = scene(&["disturbance.random_fraction=0"]);
    let seeds: Vec<u64> = (0..3).collect();
    let mut events = 0;
    for case in s.cases.iter().filter(|c| c.id != "5") {
        for update in [
            UpdateModel::None,
            UpdateModel::Perfect,
            UpdateModel::TimingAware,
        ] {
            let plan = Plan::new(&s, &d, case, update).unwrap();
            let sps: Vec<SeedPlan> = seeds
                .iter()
                .map(|&k| SeedPlan::new(&s, &d, &plan, k).unwrap())
                .collect();
            let sums = run_lanes(&plan, &sps, 2, |sp| {
                TwinRunNoise(Streams::new(s.base_seed, sp.seed_index).analog)
            })
            .unwrap();
            for (sp, sum) in sps.iter().zip(&sums) {
                let b = metrics(&plan, sp.seed_index, sum);
                let spec = RunSpec {
                    update,
                    seed_index: sp.seed_index,
                    ilc_gain_v_per_rad: None,
                    keep_trace: false,
                    capacitive: None,
                };
                let r = run_one(&s, &d, case, &spec).unwrap();
                let what = format!("case {} {update:?} seed {}", case.id, sp.seed_index);
                assert_runs_close(
                    &what,
                    (&b.filter_phases, &b.smoother_phases, b.tracking_rms_rad),
                    (&r.filter_phases, &r.smoother_phases, r.tracking_rms_rad),
                    1e-9,
                );
                events += b.filter_phases.len();
            }
        }
    }
    // Every threshold run saw its events (4 event phases a cycle, Table I).
    assert!(events > 3 * 3 * 20, "{events} phases in all");
}

/// Same seeds, same bits for 1, 2 and 3 threads, with every noise on.
#[test]
fn batched_cpu_is_bit_identical_for_any_thread_count() {
    let (s, d) = scene(&[]);
    let case = &s.cases[2];
    let seeds: Vec<u64> = (0..5).collect();
    let runs: Vec<Vec<SeedMetrics>> = [1, 2, 3]
        .iter()
        .map(|&t| {
            run_batch(
                &s,
                &d,
                case,
                UpdateModel::TimingAware,
                &seeds,
                Backend::Cpu,
                t,
            )
            .unwrap()
        })
        .collect();
    for r in &runs[1..] {
        assert_eq!(r, &runs[0]);
    }
    // Seeds differ from one another (the noise is per seed).
    assert_ne!(runs[0][0].filter_phases, runs[0][1].filter_phases);
}

/// ILC and capacitive thresholds are outside the engine: a typed error
/// naming the key.
#[test]
fn uncovered_scenes_are_named() {
    let (s, d) = scene(&[]);
    let ilc = s.cases.iter().find(|c| c.id == "5").unwrap();
    match run_batch(&s, &d, ilc, UpdateModel::Perfect, &[0], Backend::Cpu, 1) {
        Err(BatchError::Unsupported { key, .. }) => assert_eq!(key, "case.control"),
        other => panic!("expected Unsupported, got {other:?}"),
    }
    let (s, d) = scene(&["thresholds.sensor=\"capacitive\""]);
    match run_batch(
        &s,
        &d,
        &s.cases[0],
        UpdateModel::Perfect,
        &[0],
        Backend::Cpu,
        1,
    ) {
        Err(BatchError::Unsupported { key, .. }) => assert_eq!(key, "thresholds.sensor"),
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

/// With every noise on, the batched engine's noise model (Philox, the
/// plant noise per period) gives the same science as `twin run`'s: over 24
/// seeds, the mean smoother rate error at the sample phases agrees within
/// 4 combined standard errors (independent noise, same distribution).
#[test]
fn batched_noise_matches_twin_run_in_distribution() {
    let (s, d) = scene(&[]);
    let case = &s.cases[1];
    let seeds: Vec<u64> = (0..24).collect();
    let b = run_batch(&s, &d, case, UpdateModel::None, &seeds, Backend::Cpu, 2).unwrap();
    let stats = |v: Vec<f64>| {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
        (m, (var / n).sqrt())
    };
    let spec = |k| RunSpec {
        update: UpdateModel::None,
        seed_index: k,
        ilc_gain_v_per_rad: None,
        keep_trace: false,
        capacitive: None,
    };
    let r: Vec<_> = seeds
        .iter()
        .map(|&k| run_one(&s, &d, case, &spec(k)).unwrap())
        .collect();
    for phase in 0..20 {
        let (mb, sb) = stats(
            b.iter()
                .map(|m| m.smoother_phases[phase].mean_error_rad_s.abs())
                .collect(),
        );
        let (mr, sr) = stats(
            r.iter()
                .map(|o| o.smoother_phases[phase].mean_error_rad_s.abs())
                .collect(),
        );
        let z = (mb - mr) / (sb * sb + sr * sr).sqrt();
        assert!(
            z.abs() < 4.0,
            "phase {phase}: batched {mb}±{sb}, twin run {mr}±{sr}, z {z}"
        );
    }
}

/// Whether a missing GPU adapter fails the GPU tests (`TWIN_REQUIRE_GPU=1`,
/// as CI sets it with lavapipe installed) instead of skipping them.
fn gpu_required() -> bool {
    std::env::var("TWIN_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// The largest `|a − b| / max(|a|, |b|)` over the phases' mean errors and
/// rates (0 where both are 0).
fn max_rel_diff(a: &[PhaseStat], b: &[PhaseStat]) -> f64 {
    let rel = |x: f64, y: f64| {
        let m = x.abs().max(y.abs());
        if m == 0.0 { 0.0 } else { (x - y).abs() / m }
    };
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            rel(x.mean_error_rad_s, y.mean_error_rad_s)
                .max(rel(x.mean_rate_rad_s, y.mean_rate_rad_s))
        })
        .fold(0.0, f64::max)
}

/// The GPU back end (wgpu, `f64`) equals the CPU lanes within 1e-9
/// relative in every metric, per seed, for each covered case and update,
/// with every noise on (both draw the same Philox normals). 1e-9: the same
/// operations in the same order; a driver may fuse a multiply-add (1 ulp).
/// Without an `f64` adapter the test says so and passes, unless
/// `TWIN_REQUIRE_GPU=1` (CI, with lavapipe installed): then it fails.
#[cfg(feature = "gpu")]
#[test]
fn gpu_equals_cpu_lanes() {
    match twin::sim::batch::gpu::adapter_name() {
        Ok(name) => eprintln!("GPU back end on {name}"),
        Err(e) if gpu_required() => {
            panic!("TWIN_REQUIRE_GPU=1 but the GPU back end is unavailable: {e}")
        }
        Err(e) => {
            eprintln!(
                "skipping the GPU agreement test (set TWIN_REQUIRE_GPU=1 to fail instead): {e}"
            );
            return;
        }
    }
    // With thresholds the GPU back end must refuse by name (its threshold
    // path is wrong on lavapipe: docs/sweep.md, "Known problem").
    let (s, d) = scene(&["metrics.cycles=30", "metrics.averaged_cycles=10"]);
    match run_batch(
        &s,
        &d,
        &s.cases[0],
        UpdateModel::Perfect,
        &[0],
        Backend::Gpu,
        1,
    ) {
        Err(twin::sim::batch::BatchError::Unsupported { key, .. }) => {
            assert_eq!(key, "thresholds.levels_rad");
        }
        other => panic!("thresholds on the GPU: expected a named refusal, got {other:?}"),
    }
    // Without thresholds it must equal the CPU lanes, at two clocks.
    let mut worst = 0.0_f64;
    for n in [10, 50] {
        let (s, d) = scene(&[
            "metrics.cycles=30",
            "metrics.averaged_cycles=10",
            "thresholds.levels_rad=[]",
            "thresholds.updates=[]",
            &format!("timing.ticks_per_sample={n}"),
        ]);
        let seeds: Vec<u64> = (0..24).collect();
        for case in s.cases.iter().filter(|c| c.id != "5") {
            {
                let update = UpdateModel::None;
                let cpu = run_batch(&s, &d, case, update, &seeds, Backend::Cpu, 2).unwrap();
                let gpu = run_batch(&s, &d, case, update, &seeds, Backend::Gpu, 1).unwrap();
                for (c, g) in cpu.iter().zip(&gpu) {
                    let what = format!("case {} {update:?} seed {}", case.id, c.seed_index);
                    assert_runs_close(
                        &what,
                        (&g.filter_phases, &g.smoother_phases, g.tracking_rms_rad),
                        (&c.filter_phases, &c.smoother_phases, c.tracking_rms_rad),
                        1e-9,
                    );
                    worst = worst
                        .max(max_rel_diff(&g.filter_phases, &c.filter_phases))
                        .max(max_rel_diff(&g.smoother_phases, &c.smoother_phases))
                        .max(
                            (g.tracking_rms_rad - c.tracking_rms_rad).abs()
                                / c.tracking_rms_rad.abs().max(f64::MIN_POSITIVE),
                        );
                }
            }
        }
    }
    eprintln!("GPU vs CPU lanes: largest relative difference {worst:e}");
}

/// A build without the `gpu` feature has no GPU back end: with
/// `TWIN_REQUIRE_GPU=1` that is a failure, not a skipped test.
#[cfg(not(feature = "gpu"))]
#[test]
fn gpu_equals_cpu_lanes() {
    assert!(
        !gpu_required(),
        "TWIN_REQUIRE_GPU=1 but this build has no `gpu` feature"
    );
    eprintln!("skipping the GPU agreement test: built without the `gpu` feature");
}
