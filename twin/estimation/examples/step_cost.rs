//! Instruction-count harness for the 2-state filter step: run under
//! `valgrind --tool=callgrind` to compare implementations without timing
//! noise (`cargo build --release -p twin-estimation --example step_cost`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use nalgebra::{SVector, Vector2};
use twin_estimation::ContinuousModel;
use twin_estimation::discretise::discretise;
use twin_estimation::kalman::{Gaussian, Row, predict, update};

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let model = ContinuousModel::second_order(1200.0, 0.05, 1.3788e-3, 1e-6).unwrap();
    let d = discretise(&model, 50e-6).unwrap();
    let c = Row::<2>::new(1.0, 0.0);
    let mut g = Gaussian {
        x: Vector2::new(0.0, 0.0),
        p: nalgebra::Matrix2::identity() * 1e-6,
    };
    let us: Vec<f64> = (0..1000).map(|k| (k as f64 * 0.3).sin()).collect();
    let ys: Vec<f64> = (0..1000).map(|k| 1e-3 * (k as f64 * 0.31).sin()).collect();
    let mut acc = 0.0;
    for k in 0..steps {
        let u = SVector::<f64, 1>::new(us[k % 1000]);
        let y = ys[k % 1000];
        let prior = predict(&g, &d, &u);
        let (post, inn) = update(&prior, &c, y, 2e-6, "bench").unwrap();
        acc += inn.residual;
        g = post;
    }
    println!("{acc} {}", g.x[0]);
}
