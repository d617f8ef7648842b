//! The common bias of each threshold update (issue 12, question 4): the
//! per-phase cycle-averaged rate error averaged over many seeds, i.e. the
//! part of the error that is the same for every seed and that no amount of
//! averaging removes, on the batched engine (docs/sweep.md).
//!
//! For every modal case × update × estimator it prints the RMS over the
//! eligible phases (mean speed ≥ `metrics.min_speed_fraction` of the
//! fastest) of `common_k / |rate_k|` [ppm], with `common_k` the mean over
//! seeds of phase `k`'s error, next to the RMS of the per-seed errors
//! (common + per-seed), and the largest |z| = |common_k| / SE_k, which says
//! whether the common part is resolved from the seed noise.
//!
//! `cargo run --release --example common_bias -- SCENE SEEDS [KEY=VALUE ...]`
//! e.g. `... scenes/paper/table1.toml 2000`, or a quiet stage with
//! `disturbance.random_fraction=0 disturbance.periodic_fraction=0
//! plant.hysteresis_fraction=0`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::path::Path;

use twin::model::derived::Derived;
use twin::scene::load_with_overrides;
use twin::sim::batch::{Backend, coverage, run_batch};
use twin_estimation::metrics::PhaseStat;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (scene, seeds) = match args.as_slice() {
        [scene, seeds, ..] => (scene.clone(), seeds.parse::<u64>().expect("SEEDS: a count")),
        _ => {
            eprintln!("usage: common_bias SCENE SEEDS [KEY=VALUE ...]");
            std::process::exit(2);
        }
    };
    let mut overrides: Vec<String> = args[2..].to_vec();
    overrides.push("filter.estimate_input_bias=false".to_owned());
    let s = load_with_overrides(Path::new(&scene), &overrides).expect("scene");
    let d = Derived::new(&s).expect("model");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let idx: Vec<u64> = (0..seeds).collect();
    println!(
        "{scene} {overrides:?}, {seeds} seeds (batched engine): RMS over eligible phases, ppm of the phase's rate"
    );
    println!(
        "{:<5} {:<13} {:<9} {:>12} {:>12} {:>8} {:>7}",
        "case", "update", "estimator", "common", "per-seed", "max|z|", "phases"
    );
    for case in &s.cases {
        if coverage(&s, &d, case).is_err() {
            continue;
        }
        for update in s.update_models() {
            let runs = run_batch(&s, &d, case, update, &idx, Backend::Cpu, threads).expect("batch");
            for (name, pick) in [
                (
                    "filter",
                    (|r: &twin::sim::batch::SeedMetrics| &r.filter_phases)
                        as fn(&_) -> &Vec<PhaseStat>,
                ),
                ("smoother", |r| &r.smoother_phases),
            ] {
                let phases = pick(&runs[0]);
                let n = runs.len() as f64;
                let mut rows = Vec::new();
                for (k, p0) in phases.iter().enumerate() {
                    let at: Vec<&PhaseStat> = runs.iter().map(|r| &pick(r)[k]).collect();
                    if at.iter().any(|p| p.key != p0.key) {
                        continue;
                    }
                    let rate = at.iter().map(|p| p.mean_rate_rad_s).sum::<f64>() / n;
                    let mean = at.iter().map(|p| p.mean_error_rad_s).sum::<f64>() / n;
                    let var = at
                        .iter()
                        .map(|p| (p.mean_error_rad_s - mean).powi(2))
                        .sum::<f64>()
                        / (n - 1.0);
                    let ms = at.iter().map(|p| p.mean_error_rad_s.powi(2)).sum::<f64>() / n;
                    rows.push((rate.abs(), mean, (var / n).sqrt(), ms));
                }
                let fastest = rows.iter().map(|r| r.0).fold(0.0, f64::max);
                let ok: Vec<_> = rows
                    .iter()
                    .filter(|r| r.0 >= s.metrics.min_speed_fraction * fastest)
                    .collect();
                let m = ok.len() as f64;
                let common = (ok.iter().map(|r| (r.1 / r.0).powi(2)).sum::<f64>() / m).sqrt() * 1e6;
                let per_seed = (ok.iter().map(|r| r.3 / (r.0 * r.0)).sum::<f64>() / m).sqrt() * 1e6;
                let z = ok.iter().map(|r| (r.1 / r.2).abs()).fold(0.0, f64::max);
                println!(
                    "{:<5} {:<13} {:<9} {common:>12.0} {per_seed:>12.0} {z:>8.1} {:>7}",
                    case.id,
                    update.name(),
                    name,
                    ok.len()
                );
            }
        }
    }
}
