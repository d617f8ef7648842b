//! Throughput of the batched engine (issue 14) against `twin run`, side by
//! side in one process on the same threads, on Table I's modal cases
//! (1, 2 and 3; case 5 is ILC, outside the engine) with every update
//! model: seed-runs per second (one seed-run = one case × update × seed),
//! and the wall time of `BATCH_SEEDS` seeds of all of them. With the `gpu`
//! feature also the GPU back end (on whatever adapter it finds; lavapipe
//! is a CPU). Beside the speed it prints Table I's smoother figures from
//! the batched seeds: the best phase per seed (selection-biased) and the
//! held-out figure (phases chosen on the first half of the seeds, evaluated
//! on the second), with standard errors.
//!
//! `cargo bench --bench batch` (env: `THREADS` = 2, `RUN_SEEDS` = 8,
//! `BATCH_SEEDS` = 10000, `GPU_SEEDS` = 256).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::path::Path;
use std::time::Instant;

use twin::model::derived::Derived;
use twin::scene::{Case, Scene, UpdateModel, load_with_overrides};
use twin::sim::batch::{Backend, SeedMetrics, run_batch};
use twin::sim::run::{RunSpec, run_one};
use twin_estimation::metrics::{Selection, best_two, evaluate, select_phases};

const UPDATES: [UpdateModel; 3] = [
    UpdateModel::None,
    UpdateModel::Perfect,
    UpdateModel::TimingAware,
];

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn modal_cases(s: &Scene) -> Vec<&Case> {
    s.cases.iter().filter(|c| c.id != "5").collect()
}

/// `twin run` over `seeds` seeds of every modal case and update, seeds
/// split over `threads` threads; seed-runs done.
fn twin_run(s: &Scene, d: &Derived, seeds: u64, threads: usize) -> usize {
    let mut n = 0;
    for case in modal_cases(s) {
        for update in UPDATES {
            std::thread::scope(|scope| {
                for t in 0..threads as u64 {
                    scope.spawn(move || {
                        for k in (t..seeds).step_by(threads) {
                            let spec = RunSpec {
                                update,
                                seed_index: k,
                                ilc_gain_v_per_rad: None,
                                keep_trace: false,
                                capacitive: None,
                            };
                            std::hint::black_box(run_one(s, d, case, &spec).unwrap());
                        }
                    });
                }
            });
            n += seeds as usize;
        }
    }
    n
}

/// Mean and standard error.
fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

/// Best (per seed) and held-out relative rate error of the smoother.
fn figures(runs: &[SeedMetrics], sel: &Selection) -> ((f64, f64), Option<(f64, f64)>) {
    let best: Vec<f64> = runs
        .iter()
        .filter_map(|r| best_two(&r.smoother_phases, sel).map(|b| b.best.relative_error()))
        .collect();
    let (a, b) = runs.split_at(runs.len() / 2);
    let phases: Vec<_> = a.iter().map(|r| r.smoother_phases.clone()).collect();
    let held = select_phases(&phases, sel).map(|(k1, k2)| {
        let v: Vec<f64> = b
            .iter()
            .filter_map(|r| evaluate(&r.smoother_phases, k1, k2).map(|e| e.best.relative_error()))
            .collect();
        mean_se(&v)
    });
    (mean_se(&best), held)
}

fn batched(
    s: &Scene,
    d: &Derived,
    seeds: &[u64],
    backend: Backend,
    threads: usize,
    show: bool,
    updates: &[UpdateModel],
) -> usize {
    let sel = Selection {
        min_speed_fraction: s.metrics.min_speed_fraction,
        min_separation_fraction: s.metrics.min_separation_fraction,
    };
    let mut n = 0;
    for case in modal_cases(s) {
        for &update in updates {
            let runs = run_batch(s, d, case, update, seeds, backend, threads).unwrap();
            n += runs.len();
            if show {
                let ((b, bse), held) = figures(&runs, &sel);
                let held = held.map_or("none".to_owned(), |(h, hse)| {
                    format!("{:.3} ± {:.3} %", 100.0 * h, 100.0 * hse)
                });
                println!(
                    "  case {} {:<13} smoother best {:.3} ± {:.3} %, held-out {held} ({} seeds)",
                    case.id,
                    update.name(),
                    100.0 * b,
                    100.0 * bse,
                    runs.len()
                );
            }
        }
    }
    n
}

fn main() {
    let threads = env("THREADS", 2);
    let run_seeds = env("RUN_SEEDS", 8) as u64;
    let batch_seeds = env("BATCH_SEEDS", 10_000) as u64;
    let s = load_with_overrides(Path::new("scenes/paper/table1.toml"), &[]).unwrap();
    let d = Derived::new(&s).unwrap();
    println!(
        "Table I modal cases 1, 2, 3 x updates none, perfect, timing_aware; {threads} threads"
    );
    let t = Instant::now();
    let n_run = twin_run(&s, &d, run_seeds, threads);
    let run_rate = n_run as f64 / t.elapsed().as_secs_f64();
    println!(
        "twin run:     {n_run} seed-runs in {:.3} s: {run_rate:.1} seed-runs/s",
        t.elapsed().as_secs_f64()
    );
    let seeds: Vec<u64> = (0..run_seeds * 8).collect();
    let t = Instant::now();
    let n_b = batched(&s, &d, &seeds, Backend::Cpu, threads, false, &UPDATES);
    let b_rate = n_b as f64 / t.elapsed().as_secs_f64();
    println!(
        "batched CPU:  {n_b} seed-runs in {:.3} s: {b_rate:.1} seed-runs/s ({:.1}x twin run)",
        t.elapsed().as_secs_f64(),
        b_rate / run_rate
    );
    let seeds: Vec<u64> = (0..batch_seeds).collect();
    let t = Instant::now();
    let n_b = batched(&s, &d, &seeds, Backend::Cpu, threads, true, &UPDATES);
    println!(
        "batched CPU:  {batch_seeds} seeds of Table I ({n_b} seed-runs) in {:.2} s",
        t.elapsed().as_secs_f64()
    );
    #[cfg(feature = "gpu")]
    {
        // The GPU back end refuses thresholds (docs/sweep.md, "Known
        // problem"): it is timed on Table I without them, the analog-only
        // rows, beside the CPU engine on the same seeds.
        let gpu_seeds: Vec<u64> = (0..env("GPU_SEEDS", 256) as u64).collect();
        let no_thresholds = ["thresholds.levels_rad=[]", "thresholds.updates=[]"].map(String::from);
        let s0 =
            load_with_overrides(Path::new("scenes/paper/table1.toml"), &no_thresholds).unwrap();
        let d0 = Derived::new(&s0).unwrap();
        let none = [UpdateModel::None];
        match twin::sim::batch::gpu::adapter_name() {
            Ok(name) => {
                let t = Instant::now();
                let n_c = batched(&s0, &d0, &gpu_seeds, Backend::Cpu, threads, false, &none);
                let cpu_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let n_g = batched(&s0, &d0, &gpu_seeds, Backend::Gpu, threads, false, &none);
                let gpu_s = t.elapsed().as_secs_f64();
                println!(
                    "without thresholds: batched CPU {n_c} seed-runs in {cpu_s:.3} s ({:.1}/s), \
                     GPU on {name} {n_g} in {gpu_s:.3} s ({:.1}/s)",
                    n_c as f64 / cpu_s,
                    n_g as f64 / gpu_s
                );
            }
            Err(e) => println!("GPU: {e}"),
        }
    }
}
