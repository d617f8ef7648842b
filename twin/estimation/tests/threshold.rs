//! Threshold updates (eqs. 13–14 corrected, and the timing-aware variant)
//! checked against their defining constraints and against the statistics of a
//! crossing time known only to the tick.
#![allow(clippy::unwrap_used)]

mod common;

use common::{LEVELS, M2, TS, V2, model, row, scaled_norm};
use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use twin_estimation::discretise::ContinuousModel;
use twin_estimation::kalman::{Gaussian, Row, min_eigenvalue};
use twin_estimation::threshold::{
    AxisFilterConfig, NodeKind, ThresholdEvent, ThresholdKalman, ThresholdUpdate,
};

/// Run a perfect-update filter on simulated truth with `c_t` as threshold row
/// and check every event node against eqs. 13–14 written out in the test.
fn check_perfect_events(c_t: Row<2>, seed: u64) -> usize {
    const N: u32 = 20;
    const Q: f64 = 1e-4;
    let cfg = common::config(Q, N, c_t, ThresholdUpdate::Perfect);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x0 = V2::new(5e-3, 0.0);
    let periods = common::simulate(
        &mut rng,
        &model(Q),
        N,
        &c_t,
        &LEVELS,
        400,
        x0,
        common::drive_v,
    );
    let init = Gaussian {
        x: x0,
        p: M2::new(1e-6, 0.0, 0.0, 100.0),
    };
    let mut kf = ThresholdKalman::new(cfg, init, 0).unwrap();
    let mut nodes = Vec::new();
    for p in &periods {
        kf.step(&SVector::<f64, 1>::new(p.u), &p.events, p.y, &mut nodes)
            .unwrap();
    }
    let mut n_events = 0;
    for node in nodes
        .iter()
        .filter(|n| matches!(n.kind, NodeKind::Event { .. }))
    {
        n_events += 1;
        let (pr, po) = (&node.prior, &node.posterior);
        let level = node.y;
        let ct_x = (c_t * po.x)[(0, 0)];
        assert!(
            (ct_x - level).abs() <= 1e-12 * level.abs(),
            "tick {}: perfect update must put C_t x̂_c on the level exactly (1e-12·|level|, \
             rounding of one scalar division): C_t x̂_c = {ct_x:e}, level {level:e}",
            node.tick
        );
        let ctp = (c_t * pr.p * c_t.transpose())[(0, 0)];
        let ctz = (c_t * po.p * c_t.transpose())[(0, 0)];
        assert!(
            ctz.abs() <= 1e-12 * ctp,
            "tick {}: C_t Z C_t' must vanish (≤ 1e-12 · C_t P C_t' = {ctp:e}, rounding): {ctz:e}",
            node.tick
        );
        // PSD in the units [θ, θ̇/ω_n]; rounding of a 2×2 Joseph form is a few
        // ulps of ‖Z‖, so −1e-14·‖Z‖ is the honest floor.
        let s = common::scaling();
        let zs = s * po.p * s;
        let lmin = min_eigenvalue(&zs);
        assert!(
            lmin >= -1e-14 * zs.norm(),
            "tick {}: posterior covariance must be PSD (min eigenvalue ≥ −1e-14·‖Z‖ = {:e}): {lmin:e}",
            node.tick,
            -1e-14 * zs.norm()
        );
        // Eq. 14 (corrected) in its textbook form, and eq. 13 for the mean.
        let k = pr.p * c_t.transpose() / ctp;
        let z_ref = pr.p - k * c_t * pr.p;
        let x_ref = pr.x + k * (level - (c_t * pr.x)[(0, 0)]);
        let ez = scaled_norm(&(po.p - z_ref)) / scaled_norm(&pr.p);
        let ex = (s * (po.x - x_ref)).norm() / (s * pr.x).norm();
        assert!(
            ez <= 1e-12 && ex <= 1e-12,
            "tick {}: Joseph form must equal Z = P − P C'(C P C')⁻¹ C P and x̂_c = x̂ + \
             K(y₀ − C x̂) to 1e-12 relative to ‖P‖, ‖x̂‖ (rounding): Z {ez:e}, x {ex:e}",
            node.tick
        );
    }
    n_events
}

#[test]
fn perfect_update_puts_the_estimate_on_the_level() {
    let n = check_perfect_events(row(1.0, 0.0), 11);
    assert!(
        n >= 50,
        "the run must cross the levels often enough to test: {n} events"
    );
}

#[test]
fn perfect_update_with_a_mixed_threshold_row() {
    // A threshold row that also sees the rate (a sensor with phase lag):
    // C_t = [1, 2e-5 s]; Z is then singular along an oblique direction.
    let n = check_perfect_events(row(1.0, 2e-5), 12);
    assert!(
        n >= 50,
        "the run must cross the levels often enough to test: {n} events"
    );
}

/// Outcome of timing-aware or perfect updates on crossings of a known linear
/// motion: errors of the posterior angle at the event tick, in units of
/// `rate · T_t` (signed), and the posterior angle variance in the same units.
fn linear_motion_errors(update: ThresholdUpdate, trials: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    const N: u32 = 10;
    const TT: f64 = 1e-6;
    // Double integrator, no process noise: constant-rate motion is exact.
    let dbl = ContinuousModel::<2, 1> {
        a: M2::new(0.0, 1.0, 0.0, 0.0),
        b: SVector::<f64, 2>::new(0.0, 1.0),
        q_psd: M2::zeros(),
    };
    let cfg = AxisFilterConfig {
        model: dbl,
        tick_s: TT,
        ticks_per_sample: N,
        c_analog: row(1.0, 0.0),
        r_analog: 1.0,
        c_threshold: row(1.0, 0.0),
        update,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut errs = Vec::with_capacity(trials);
    let mut vars = Vec::with_capacity(trials);
    for _ in 0..trials {
        let speed: f64 = rng.random_range(50.0..150.0);
        let v = if rng.random_bool(0.5) { speed } else { -speed };
        let level: f64 = rng.random_range(1e-3..1e-2);
        let kt: u64 = rng.random_range(1..=u64::from(N));
        // Crossing at (k_t − τ) T_t, τ ~ U[0, 1): eq. 6 records tick k_t.
        let tau: f64 = rng.random_range(0.0..1.0);
        let truth = |tick: u64| level + v * ((tick as f64 - kt as f64) + tau) * TT;
        // Broad prior on the angle (1e3·|v|T_t), rate known to 1e-9.
        let sp = 1e3 * speed * TT;
        let sv = 1e-9 * speed;
        let init = Gaussian {
            x: V2::new(truth(0) + sp * common::normal(&mut rng), v),
            p: M2::new(sp * sp, 0.0, 0.0, sv * sv),
        };
        let mut kf = ThresholdKalman::new(cfg.clone(), init, 0).unwrap();
        let ev = ThresholdEvent {
            tick: kt,
            sensor: 0,
            level,
            direction: if v > 0.0 { 1 } else { -1 },
        };
        let mut nodes = Vec::new();
        kf.step(
            &SVector::<f64, 1>::zeros(),
            &[ev],
            truth(u64::from(N)),
            &mut nodes,
        )
        .unwrap();
        let node = nodes[0];
        assert!(matches!(node.kind, NodeKind::Event { .. }) && node.tick == kt);
        let unit = v * TT;
        errs.push((node.posterior.x[0] - truth(kt)) / unit);
        vars.push(node.posterior.p[(0, 0)] / (unit * unit));
    }
    (errs, vars)
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt();
    (m, s)
}

#[test]
fn timing_aware_update_matches_the_clock_resolution() {
    const TRIALS: usize = 4000;
    let sd_uniform = 1.0 / 12f64.sqrt();
    let (errs, vars) = linear_motion_errors(ThresholdUpdate::TimingAware, TRIALS, 21);
    let (m, s) = mean_std(&errs);
    // The true angle at the event tick is y₀ + v τ T_t, τ ~ U[0,1): the
    // timing-aware estimate y₀ + v T_t/2 has error v T_t (1/2 − τ):
    // mean 0, std 1/√12 in units of v T_t.
    let mean_tol = 4.0 * sd_uniform / (TRIALS as f64).sqrt();
    assert!(
        m.abs() <= mean_tol,
        "timing-aware error must be unbiased: mean {m:.4} (units of rate·T_t), \
         tolerance 4 standard errors = {mean_tol:.4}"
    );
    // The sample std of a uniform has relative sd ≈ 0.45/√n ≈ 0.7 %; allow 5 %.
    assert!(
        (s / sd_uniform - 1.0).abs() <= 0.05,
        "timing-aware error std must be rate·T_t/√12 = {sd_uniform:.4} within 5 % (sampling ≈ 0.7 %): {s:.4}"
    );
    // The filter's own claim: posterior angle variance = (rate·T_t)²/12, the
    // broad prior and the 1e-9 rate uncertainty change it by < 1e-5.
    for v in &vars {
        assert!(
            (v * 12.0 - 1.0).abs() <= 1e-4,
            "posterior angle variance must be (rate·T_t)²/12 to 1e-4 relative (prior 1e6× broader): \
             got {:.6} × (rate·T_t)²/12",
            v * 12.0
        );
    }

    // Reference: the perfect update leaves the half-tick bias −v T_t/2.
    let (errs_p, _) = linear_motion_errors(ThresholdUpdate::Perfect, TRIALS, 21);
    let (mp, sp) = mean_std(&errs_p);
    assert!(
        (mp + 0.5).abs() <= mean_tol && (sp / sd_uniform - 1.0).abs() <= 0.05,
        "perfect update on the same crossings must show the −rate·T_t/2 bias (mean {mp:.4}, \
         expected −0.5 ± {mean_tol:.4}) with the same spread (std {sp:.4}, expected {sd_uniform:.4} ± 5 %)"
    );
}

#[test]
fn timing_aware_measurement_is_the_angle_half_a_tick_earlier_with_input() {
    // Double integrator under a large constant acceleration a (so that the
    // input's half-tick contribution a T_t²/8 is comparable to v T_t/2): the
    // closed form x(t) = x₀ + v₀ t + a t²/2 gives the true angle at
    // k_t − T_t/2. With an exact prior and that angle as the level, the
    // timing-aware innovation must vanish, and the speed behind its variance
    // is the rate at the event tick, v₀ + a k_t T_t.
    const N: u32 = 10;
    const TT: f64 = 1e-6;
    let dbl = ContinuousModel::<2, 1> {
        a: M2::new(0.0, 1.0, 0.0, 0.0),
        b: SVector::<f64, 2>::new(0.0, 1.0),
        q_psd: M2::zeros(),
    };
    let cfg = AxisFilterConfig {
        model: dbl,
        tick_s: TT,
        ticks_per_sample: N,
        c_analog: row(1.0, 0.0),
        r_analog: 1.0,
        c_threshold: row(1.0, 0.0),
        update: ThresholdUpdate::TimingAware,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    for _ in 0..200 {
        let (x0, v0): (f64, f64) = (
            rng.random_range(-1e-2..1e-2),
            rng.random_range(-150.0..150.0),
        );
        let acc: f64 = rng.random_range(-1e9..1e9);
        let kt: u64 = rng.random_range(1..=u64::from(N));
        let pos = |t: f64| x0 + v0 * t + 0.5 * acc * t * t;
        let level = pos((kt as f64 - 0.5) * TT);
        let init = Gaussian {
            x: V2::new(x0, v0),
            p: M2::new(1e-12, 0.0, 0.0, 1e-2),
        };
        let mut kf = ThresholdKalman::new(cfg.clone(), init, 0).unwrap();
        let ev = ThresholdEvent {
            tick: kt,
            sensor: 0,
            level,
            direction: 1,
        };
        let mut nodes = Vec::new();
        let u = SVector::<f64, 1>::new(acc);
        kf.step(&u, &[ev], pos(f64::from(N) * TT), &mut nodes)
            .unwrap();
        let inn = nodes[0].innovation;
        // Rounding of the level and of a 2×2 product: ~1e-16 of |x| ≤ 1.1e-2.
        assert!(
            inn.residual.abs() <= 1e-14,
            "timing-aware innovation must vanish when the level is the true angle at              k_t − T_t/2 (1e-14 rad, rounding): {:e} (input term a T_t²/8 = {:e})",
            inn.residual,
            acc * TT * TT / 8.0
        );
        let speed = v0 + acc * kt as f64 * TT;
        let r = speed * speed * TT * TT / 12.0;
        let prior_var = (nodes[0].prior.p[(0, 0)] - TT * nodes[0].prior.p[(0, 1)]
            + 0.25 * TT * TT * nodes[0].prior.p[(1, 1)])
            .max(0.0);
        assert!(
            (inn.variance - (r + prior_var)).abs() <= 1e-9 * inn.variance,
            "innovation variance must be h P h' + (ẏ T_t)²/12 with h = [1, −T_t/2] and ẏ the              rate at the event tick (1e-9 relative): {:e} vs {:e}",
            inn.variance,
            r + prior_var
        );
    }
}

#[test]
fn events_outside_the_period_or_out_of_order_are_rejected() {
    const N: u32 = 10;
    let cfg = common::config(1e-4, N, row(1.0, 0.0), ThresholdUpdate::Perfect);
    let init = Gaussian {
        x: V2::new(3e-3, 10.0),
        p: M2::new(1e-6, 0.0, 0.0, 100.0),
    };
    let ev = |tick| ThresholdEvent {
        tick,
        sensor: 0,
        level: 3.49e-3,
        direction: 1,
    };
    let u = SVector::<f64, 1>::zeros();
    for bad in [vec![ev(0)], vec![ev(11)], vec![ev(6), ev(4)]] {
        let mut kf = ThresholdKalman::new(cfg.clone(), init, 0).unwrap();
        let mut nodes = Vec::new();
        assert!(
            kf.step(&u, &bad, 3e-3, &mut nodes).is_err(),
            "events {bad:?} lie outside (0, {N}] or out of order and must be rejected"
        );
    }
    let _ = TS;
}

/// Intervals longer than the tick cache (a gap in a lab recording, where
/// `step_interval` grows the cache, or beyond its cap of max(64 N, 4096)
/// ticks discretises on the spot): the prior at the sample is the exact
/// discretisation over the whole gap, as `discretise` gives it here.
#[test]
fn a_gap_longer_than_the_cache_is_predicted_exactly() {
    let cfg = common::config(1e-4, 20, row(1.0, 0.0), ThresholdUpdate::None);
    let g0 = Gaussian {
        x: V2::new(1e-3, 0.5),
        p: M2::new(1e-6, 0.0, 0.0, 1.0),
    };
    let u = SVector::<f64, 1>::new(6.3);
    for gap in [3000u64, 10_000] {
        let mut kf = ThresholdKalman::new(cfg.clone(), g0, 0).unwrap();
        let mut nodes = Vec::new();
        kf.step_interval(&u, &[], 2e-3, gap, &mut nodes).unwrap();
        let d =
            twin_estimation::discretise::discretise(&cfg.model, gap as f64 * cfg.tick_s).unwrap();
        let want = twin_estimation::kalman::predict(&g0, &d, &u);
        let got = &nodes[0].prior;
        for i in 0..2 {
            assert!(
                (got.x[i] - want.x[i]).abs() <= 1e-9 * want.x[i].abs(),
                "gap {gap}: x[{i}] {} vs {}",
                got.x[i],
                want.x[i]
            );
        }
        assert!(
            scaled_norm(&(got.p - want.p)) <= 1e-9 * scaled_norm(&want.p),
            "gap {gap}: P {} vs {}",
            got.p,
            want.p
        );
    }
}
