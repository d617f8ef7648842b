//! Speed of the stage plants, as simulated seconds per wall second.
//!
//! `cargo bench -p twin-mechanics --bench stage`
//!
//! Each `stage_tick` benchmark advances one fast-clock tick with a changing
//! drive and reads the pose: the rapier plant at its default step
//! (`RapierConfig::default`, 10 µs), the dense [`LinearPlant`] and the
//! [`ModalLinearPlant`] at 8 µs and 1 µs ticks. `stage_interval` advances
//! the modal plant one 50-tick sample interval with the input held
//! (`advance_ticks`) and probes one state component inside it
//! (`component_after`). The real-time factor is `simulated time /
//! time per iteration`: ≥ 0.2 needs ≤ 50 µs per 10 µs rapier tick, ≥ 1000
//! needs ≤ 1 ns per simulated µs. After criterion, the binary prints the
//! factors from its own `Instant`-timed loops.
#![allow(clippy::print_stdout)]

use std::hint::black_box;
use std::time::Instant;

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, criterion_group};
use twin_mechanics::stage::{
    LinearPlant, Linearisation, ModalLinearPlant, MultiAxisPlant, RapierConfig, RapierPlant,
    StageParams,
};

/// Sample interval of the held-input benchmarks \[ticks\].
const INTERVAL: u64 = 50;

fn drive(k: u64) -> [f64; 4] {
    let v = if k % 100 < 50 { 0.01 } else { -0.01 };
    [v, v, -v, -v]
}

fn linearisation() -> (StageParams, RapierConfig, Linearisation) {
    let params = StageParams::paper_simulation();
    let cfg = RapierConfig::default();
    match Linearisation::new(&params, &cfg) {
        Ok(l) => (params, cfg, l),
        Err(e) => panic!("linearisation failed: {e}"),
    }
}

fn modal(lin: &Linearisation, tick_s: f64) -> ModalLinearPlant {
    match ModalLinearPlant::new(lin, tick_s) {
        Ok(p) => p,
        Err(e) => panic!("modal plant failed: {e}"),
    }
}

fn dense(lin: &Linearisation, tick_s: f64) -> LinearPlant {
    match LinearPlant::new(lin, tick_s) {
        Ok(p) => p,
        Err(e) => panic!("linear plant failed: {e}"),
    }
}

/// One tick per iteration with a changing drive, then `read` (the pose, or
/// one component).
fn bench_ticks<P: MultiAxisPlant, R>(
    group: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    plant: &mut P,
    read: impl Fn(&P) -> R,
) {
    let mut k = 0_u64;
    group.bench_function(name, |b| {
        b.iter(|| {
            plant.advance_tick(black_box(&drive(k)));
            k += 1;
            black_box(read(plant))
        })
    });
}

fn stage(c: &mut Criterion) {
    let (params, cfg, lin) = linearisation();
    let mut group = c.benchmark_group("stage_tick");
    let mut rapier = match RapierPlant::new(&params, &cfg) {
        Ok(p) => p,
        Err(e) => panic!("rapier plant failed: {e}"),
    };
    bench_ticks(&mut group, "rapier_default_step", &mut rapier, |p| p.pose());
    for tick_s in [8.0e-6, 1.0e-6] {
        let us = tick_s * 1e6;
        let name = format!("linear_{us:.0}us");
        bench_ticks(&mut group, &name, &mut dense(&lin, tick_s), |p| p.pose());
        let name = format!("modal_{us:.0}us");
        bench_ticks(&mut group, &name, &mut modal(&lin, tick_s), |p| p.pose());
        let name = format!("modal_{us:.0}us_rx_only");
        bench_ticks(&mut group, &name, &mut modal(&lin, tick_s), |p| {
            p.component(3)
        });
    }
    group.finish();
    let mut group = c.benchmark_group("stage_interval");
    for tick_s in [8.0e-6, 1.0e-6] {
        let us = tick_s * 1e6;
        let mut plant = modal(&lin, tick_s);
        let mut k = 0_u64;
        group.bench_function(format!("modal_{us:.0}us_x{INTERVAL}"), |b| {
            b.iter(|| {
                plant.advance_ticks(INTERVAL, black_box(&drive(k)));
                k += INTERVAL;
                black_box(plant.component(3))
            })
        });
        let plant = modal(&lin, tick_s);
        let mut m = 1_u64;
        group.bench_function(format!("modal_{us:.0}us_probe"), |b| {
            b.iter(|| {
                m = m % (INTERVAL - 1) + 1;
                black_box(plant.component_after(3, black_box(m), &drive(0)))
            })
        });
    }
    group.finish();
}

/// Simulated seconds per wall second of `iters` calls of `f`, each
/// simulating `sim_s`.
fn rate(iters: u64, sim_s: f64, mut f: impl FnMut(u64)) -> f64 {
    for k in 0..iters / 10 {
        f(k);
    }
    let t0 = Instant::now();
    for k in 0..iters {
        f(k);
    }
    iters as f64 * sim_s / t0.elapsed().as_secs_f64()
}

fn real_time_factors() {
    let (params, cfg, lin) = linearisation();
    println!("\n× real time (simulated s per wall s), Instant-timed:");
    let mut rapier = match RapierPlant::new(&params, &cfg) {
        Ok(p) => p,
        Err(e) => panic!("rapier plant failed: {e}"),
    };
    let r = rate(5_000, cfg.tick_s(), |k| {
        rapier.advance_tick(&drive(k));
        black_box(rapier.pose());
    });
    println!(
        "  rapier, default step {:.0} µs: {r:.3}×",
        cfg.tick_s() * 1e6
    );
    for tick_s in [8.0e-6, 1.0e-6] {
        let us = tick_s * 1e6;
        let mut d = dense(&lin, tick_s);
        let r_d = rate(2_000_000, tick_s, |k| {
            d.advance_tick(black_box(&drive(k)));
            black_box(d.pose());
        });
        let mut m = modal(&lin, tick_s);
        let r_m = rate(2_000_000, tick_s, |k| {
            m.advance_tick(black_box(&drive(k)));
            black_box(m.pose());
        });
        let mut m = modal(&lin, tick_s);
        let r_i = rate(2_000_000, tick_s * INTERVAL as f64, |k| {
            m.advance_ticks(INTERVAL, black_box(&drive(k * INTERVAL)));
            black_box(m.component(3));
        });
        println!(
            "  tick {us:.0} µs: dense per tick {r_d:.0}×, modal per tick {r_m:.0}×, \
             modal per {INTERVAL}-tick interval {r_i:.0}×"
        );
    }
}

criterion_group!(benches, stage);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    real_time_factors();
}
