//! Speed of the stage plants, as simulated seconds per wall second.
//!
//! `cargo bench -p twin-mechanics --bench stage`
//!
//! Each benchmark advances one fast-clock tick (the default rapier step,
//! 8 µs, or a 1 µs tick for the linear plant) with a changing drive; the
//! real-time factor is `tick_s / time_per_iteration`: ≥ 0.2 needs ≤ 40 µs
//! per 8 µs rapier tick, ≥ 1000 needs ≤ 8 ns per 8 µs linear tick (1 ns at
//! a 1 µs tick).
#![allow(clippy::print_stdout)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use twin_mechanics::stage::{
    LinearPlant, Linearisation, MultiAxisPlant, RapierConfig, RapierPlant, StageParams,
};

fn drive(k: u64) -> [f64; 4] {
    let v = if k % 100 < 50 { 0.01 } else { -0.01 };
    [v, v, -v, -v]
}

fn stage(c: &mut Criterion) {
    let params = StageParams::paper_simulation();
    let cfg = RapierConfig::default();
    let lin = match Linearisation::new(&params, &cfg) {
        Ok(l) => l,
        Err(e) => panic!("linearisation failed: {e}"),
    };
    let mut group = c.benchmark_group("stage_tick");
    let mut rapier = match RapierPlant::new(&params, &cfg) {
        Ok(p) => p,
        Err(e) => panic!("rapier plant failed: {e}"),
    };
    let mut k = 0_u64;
    group.bench_function("rapier_default_step", |b| {
        b.iter(|| {
            rapier.advance_tick(&drive(k));
            k += 1;
            black_box(rapier.pose())
        })
    });
    for tick_s in [8.0e-6, 1.0e-6] {
        let mut plant = match LinearPlant::new(&lin, tick_s) {
            Ok(p) => p,
            Err(e) => panic!("linear plant failed: {e}"),
        };
        let mut k = 0_u64;
        group.bench_function(format!("linear_{:.0}us", tick_s * 1e6), |b| {
            b.iter(|| {
                plant.advance_tick(black_box(&drive(k)));
                k += 1;
                black_box(plant.pose())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, stage);
criterion_main!(benches);
