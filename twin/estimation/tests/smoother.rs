//! The RTS smoother over stored nodes (eqs. 17–18 corrected), event nodes
//! included, against batch Gaussian conditioning of the whole run (a second
//! method: the smoothed law is the posterior of the joint Gaussian of all node
//! states given all measurements), and statistically against the truth.
#![allow(clippy::unwrap_used)]

mod common;

use common::{LEVELS, M2, Period, R_ANALOG, V2, model, row, scaled_norm};
use nalgebra::{DMatrix, DVector, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use twin_estimation::kalman::{Gaussian, min_eigenvalue};
use twin_estimation::smoother::rts_smooth;
use twin_estimation::threshold::{Node, NodeKind, ThresholdKalman, ThresholdUpdate};

const N: u32 = 20;
const Q: f64 = 1e-4;

fn initial() -> Gaussian<2> {
    Gaussian {
        x: V2::new(8e-3, 0.0),
        p: M2::new(4e-6, 0.0, 0.0, 400.0),
    }
}

fn run_filter(
    periods: &[Period],
    update: ThresholdUpdate,
) -> (ThresholdKalman<2, 1>, Vec<Node<2>>) {
    let cfg = common::config(Q, N, row(1.0, 0.0), update);
    let mut kf = ThresholdKalman::new(cfg, initial(), 0).unwrap();
    let mut nodes = Vec::new();
    for p in periods {
        kf.step(&SVector::<f64, 1>::new(p.u), &p.events, p.y, &mut nodes)
            .unwrap();
    }
    (kf, nodes)
}

/// Batch conditioning: stack `[x_init, x_1 … x_K]` (K nodes), build their
/// joint Gaussian from the node intervals, condition on every node's
/// measurement (analog: `C_p`, `R`; event: `C_t`, 0) in one solve.
fn batch_posterior(
    nodes: &[Node<2>],
    periods: &[Period],
    kf: &ThresholdKalman<2, 1>,
) -> Vec<Gaussian<2>> {
    let cfg = kf.config();
    let k = nodes.len() + 1;
    let mut mean = DVector::<f64>::zeros(2 * k);
    let mut cov = DMatrix::<f64>::zeros(2 * k, 2 * k);
    let init = initial();
    mean.fixed_rows_mut::<2>(0).copy_from(&init.x);
    cov.fixed_view_mut::<2, 2>(0, 0).copy_from(&init.p);
    for (i, node) in nodes.iter().enumerate() {
        let d = kf.cache().get(node.interval_ticks).unwrap();
        let u = periods[((node.tick - 1) / u64::from(N)) as usize].u;
        let (prev, cur) = (2 * i, 2 * (i + 1));
        let m_prev: V2 = mean.fixed_rows::<2>(prev).into_owned();
        mean.fixed_rows_mut::<2>(cur)
            .copy_from(&(d.a * m_prev + d.b * u));
        // cov(x_cur, x_j) = A cov(x_prev, x_j) for j ≤ prev.
        for j in 0..=i {
            let c: M2 = cov.fixed_view::<2, 2>(prev, 2 * j).into_owned();
            let cj = d.a * c;
            cov.fixed_view_mut::<2, 2>(cur, 2 * j).copy_from(&cj);
            cov.fixed_view_mut::<2, 2>(2 * j, cur)
                .copy_from(&cj.transpose());
        }
        let c: M2 = cov.fixed_view::<2, 2>(prev, prev).into_owned();
        let cc = d.a * c * d.a.transpose() + d.q;
        cov.fixed_view_mut::<2, 2>(cur, cur).copy_from(&cc);
    }
    let nm = nodes.len();
    let mut h = DMatrix::<f64>::zeros(nm, 2 * k);
    let mut y = DVector::<f64>::zeros(nm);
    let mut r = DVector::<f64>::zeros(nm);
    for (i, node) in nodes.iter().enumerate() {
        let (c, ri) = match node.kind {
            NodeKind::Sample => (cfg.c_analog, cfg.r_analog),
            NodeKind::Event { .. } => (cfg.c_threshold, 0.0),
        };
        h.view_mut((i, 2 * (i + 1)), (1, 2)).copy_from(&c);
        y[i] = node.y;
        r[i] = ri;
    }
    let sh = &cov * h.transpose();
    let s = &h * &sh + DMatrix::from_diagonal(&r);
    let ch = s.cholesky().unwrap();
    let post_mean = &mean + &sh * ch.solve(&(&y - &h * &mean));
    let post_cov = &cov - &sh * ch.solve(&sh.transpose());
    (0..nm)
        .map(|i| {
            let o = 2 * (i + 1);
            Gaussian {
                x: post_mean.fixed_rows::<2>(o).into_owned(),
                p: post_cov.fixed_view::<2, 2>(o, o).into_owned(),
            }
        })
        .collect()
}

/// Compare smoothed node laws with the batch posterior: means relative to
/// the prior spread of each state, covariances relative to `‖P_prior‖`.
fn assert_matches_batch(
    nodes: &[Node<2>],
    smoothed: &[Gaussian<2>],
    batch: &[Gaussian<2>],
    what: &str,
) {
    let s = common::scaling();
    for (i, ((node, sm), b)) in nodes.iter().zip(smoothed).zip(batch).enumerate() {
        let spread = scaled_norm(&node.prior.p).sqrt();
        let ex = (s * (sm.x - b.x)).norm() / spread;
        let ep = scaled_norm(&(sm.p - b.p)) / scaled_norm(&node.prior.p);
        assert!(
            ex <= 1e-10 && ep <= 1e-10,
            "{what}, node {i} (tick {}, {:?}): RTS must equal batch conditioning \
             (1e-10 relative: both are exact, rounding ~1e-15 is amplified by the \
             conditioning of the innovation covariance of nodes a few ticks apart): mean {ex:e}, cov {ep:e}",
            node.tick,
            node.kind
        );
    }
}

fn assert_smoothed_below_filtered(nodes: &[Node<2>], smoothed: &[Gaussian<2>], what: &str) {
    let s = common::scaling();
    for (i, (node, sm)) in nodes.iter().zip(smoothed).enumerate() {
        let z = s * node.posterior.p * s;
        let d = z - s * sm.p * s;
        let lmin = min_eigenvalue(&d);
        assert!(
            lmin >= -1e-12 * z.norm(),
            "{what}, node {i} (tick {}): Z − P_T must be PSD (min eigenvalue ≥ −1e-12·‖Z‖, \
             rounding of the gain solve and of J (P_T − P) J'): {lmin:e} vs ‖Z‖ = {:e}",
            node.tick,
            z.norm()
        );
    }
}

#[test]
fn rts_equals_batch_conditioning_with_and_without_events() {
    for (seed, update) in [(31, ThresholdUpdate::None), (32, ThresholdUpdate::Perfect)] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x0 = common::gaussian(&mut rng, &initial().x, &initial().p);
        let periods = common::simulate(
            &mut rng,
            &model(Q),
            N,
            &row(1.0, 0.0),
            &LEVELS,
            40,
            x0,
            common::drive_v,
        );
        let (kf, nodes) = run_filter(&periods, update);
        let events = nodes.iter().filter(|n| n.kind != NodeKind::Sample).count();
        if update == ThresholdUpdate::Perfect {
            assert!(
                events >= 4,
                "the run must contain events to test them: {events}"
            );
        }
        let smoothed = rts_smooth(&nodes, kf.cache()).unwrap();
        assert_eq!(smoothed.len(), nodes.len());
        let batch = batch_posterior(&nodes, &periods, &kf);
        let what = format!("{update:?}");
        assert_matches_batch(&nodes, &smoothed, &batch, &what);
        assert_smoothed_below_filtered(&nodes, &smoothed, &what);
        // The last node's smoothed law is its filtered one.
        assert_eq!(smoothed.last(), nodes.last().map(|n| &n.posterior));
    }
}

#[test]
fn smoother_beats_the_filter_over_many_seeds() {
    const SEEDS: u64 = 30;
    const PERIODS: usize = 60;
    for update in [ThresholdUpdate::None, ThresholdUpdate::Perfect] {
        let (mut mse_f, mut mse_s) = ([0.0; 2], [0.0; 2]);
        let (mut nees_sum, mut count) = (0.0, 0usize);
        for seed in 0..SEEDS {
            let mut rng = ChaCha8Rng::seed_from_u64(500 + seed);
            let x0 = common::gaussian(&mut rng, &initial().x, &initial().p);
            let periods = common::simulate(
                &mut rng,
                &model(Q),
                N,
                &row(1.0, 0.0),
                &LEVELS,
                PERIODS,
                x0,
                common::drive_v,
            );
            let (kf, nodes) = run_filter(&periods, update);
            let smoothed = rts_smooth(&nodes, kf.cache()).unwrap();
            assert_smoothed_below_filtered(&nodes, &smoothed, &format!("{update:?} seed {seed}"));
            let truth: Vec<V2> = periods
                .iter()
                .flat_map(|p| {
                    let evs: Vec<V2> = if update == ThresholdUpdate::None {
                        Vec::new()
                    } else {
                        p.truth_events.clone()
                    };
                    evs.into_iter().chain(std::iter::once(p.truth_sample))
                })
                .collect();
            assert_eq!(truth.len(), nodes.len(), "one truth per node");
            for ((node, sm), x) in nodes.iter().zip(&smoothed).zip(&truth) {
                let (ef, es) = (x - node.posterior.x, x - sm.x);
                for i in 0..2 {
                    mse_f[i] += ef[i] * ef[i];
                    mse_s[i] += es[i] * es[i];
                }
                if update == ThresholdUpdate::None {
                    nees_sum += (es.transpose() * sm.p.cholesky().unwrap().solve(&es))[(0, 0)];
                    count += 1;
                }
            }
        }
        for (i, name) in ["angle", "rate"].iter().enumerate() {
            assert!(
                mse_s[i] < 0.95 * mse_f[i],
                "{update:?}: smoothed {name} MSE {:e} must be below the filtered one {:e} \
                 (by ≥ 5 %: the smoother uses the future samples, whose information about \
                 the past is far above the sampling noise of {SEEDS} seeds)",
                mse_s[i],
                mse_f[i]
            );
        }
        if update == ThresholdUpdate::None {
            // Consistency of P_T on a linear-Gaussian model: mean NEES = 2.
            // Errors are correlated along a run; with ≥ 300 effectively
            // independent samples the sampling sd of the mean is < 0.17.
            let nees = nees_sum / count as f64;
            assert!(
                (nees - 2.0).abs() <= 0.3,
                "smoothed NEES averaged over {count} node-seeds must be 2 ± 0.3 (χ²(2) mean, \
                 correlated samples): got {nees:.3}"
            );
        }
    }
}

#[test]
fn coincident_event_and_sample_nodes_are_smoothed() {
    // An event exactly at the slow-sample tick: the sample node has interval
    // 0, A = I, Q = 0, and its prior P(k+1) = Z(event) is singular along C_t'.
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let x0 = common::gaussian(&mut rng, &initial().x, &initial().p);
    let mut periods = common::simulate(
        &mut rng,
        &model(Q),
        N,
        &row(1.0, 0.0),
        &[],
        12,
        x0,
        common::drive_v,
    );
    for (p, idx) in periods.iter_mut().zip(0u64..).filter(|(_, i)| i % 3 == 1) {
        let end = (idx + 1) * u64::from(N);
        p.events = vec![twin_estimation::ThresholdEvent {
            tick: end,
            sensor: 0,
            level: p.truth_sample[0],
            direction: if p.truth_sample[1] > 0.0 { 1 } else { -1 },
        }];
        p.truth_events = vec![p.truth_sample];
    }
    let (kf, nodes) = run_filter(&periods, ThresholdUpdate::Perfect);
    let zero = nodes
        .iter()
        .filter(|n| n.kind == NodeKind::Sample && n.interval_ticks == 0)
        .collect::<Vec<_>>();
    assert_eq!(
        zero.len(),
        4,
        "four sample nodes must coincide with an event"
    );
    for n in &zero {
        let ps = common::scaling() * n.prior.p * common::scaling();
        assert!(
            min_eigenvalue(&ps).abs() <= 1e-12 * ps.norm(),
            "the coincident sample's prior must be singular (the case under test)"
        );
    }
    let smoothed = rts_smooth(&nodes, kf.cache()).expect("coincident nodes must not error");
    assert!(
        smoothed
            .iter()
            .all(|g| g.x.iter().chain(g.p.iter()).all(|v| v.is_finite())),
        "smoothed output must be finite"
    );
    let batch = batch_posterior(&nodes, &periods, &kf);
    assert_matches_batch(&nodes, &smoothed, &batch, "coincident nodes");
    assert_smoothed_below_filtered(&nodes, &smoothed, "coincident nodes");
    let _ = R_ANALOG;
}

/// The diagnostic the covariance checks above rely on, against closed forms:
/// `[[2, 1], [1, 2]]` has eigenvalues 1 and 3; a diagonal matrix its entries.
#[test]
fn min_eigenvalue_is_the_closed_form() {
    let a = nalgebra::Matrix2::new(2.0, 1.0, 1.0, 2.0);
    assert!((min_eigenvalue(&a) - 1.0).abs() < 1e-14);
    let d = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(5.0, -3.0, 4.0));
    assert!((min_eigenvalue(&d) + 3.0).abs() < 1e-14);
    let tiny = nalgebra::Matrix2::new(1e-9, 0.0, 0.0, 7.0);
    assert!((min_eigenvalue(&tiny) - 1e-9).abs() < 1e-20);
}
