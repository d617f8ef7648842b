//! The plain Kalman filter (strategy 1) and the discretisation it stands on:
//! steady state against the DARE solved by an independent method (SDA),
//! statistical consistency on a consistent model, the semigroup property of
//! the exact discretisation, and the event-free threshold filter.
#![allow(clippy::unwrap_used)]

mod common;

use common::{M2, R_ANALOG, TS, V2, gaussian, model, row, scaled_norm};
use nalgebra::SVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use twin_estimation::discretise::{TickCache, discretise};
use twin_estimation::kalman::{Gaussian, predict, update};
use twin_estimation::threshold::{ThresholdEvent, ThresholdKalman, ThresholdUpdate};

/// Input PSD large enough that `Q_d` over one `T_s` is not negligible: its
/// angle variance is ~10 % of `R`.
const Q_PSD: f64 = 1e-3;

fn chi2(dof: f64, p: f64) -> f64 {
    ChiSquared::new(dof).unwrap().inverse_cdf(p)
}

/// Structure-preserving doubling (Chu, Fan, Lin 2005) for
/// `X = Ā' X (I + G X)⁻¹ Ā + H`; with `Ā = A'`, `G = C' R⁻¹ C`, `H = Q` its
/// solution is the filter's a priori steady-state covariance.
fn dare_sda(a: &M2, g: &M2, h: &M2) -> M2 {
    let (mut ak, mut gk, mut hk) = (*a, *g, *h);
    for _ in 0..100 {
        let w = (M2::identity() + gk * hk).try_inverse().unwrap();
        let a1 = ak * w * ak;
        let g1 = gk + ak * w * gk * ak.transpose();
        let h1 = hk + ak.transpose() * hk * w * ak;
        let done = scaled_norm(&(h1 - hk)) <= 1e-17 * scaled_norm(&h1);
        (ak, gk, hk) = (a1, g1, h1);
        if done {
            break;
        }
    }
    (hk + hk.transpose()) * 0.5
}

#[test]
fn steady_state_covariance_solves_dare_by_sda() {
    let d = discretise(&model(Q_PSD), TS).unwrap();
    let c = row(1.0, 0.0);
    let u = SVector::<f64, 1>::zeros();
    // Q_d must matter, otherwise the test is about R alone.
    assert!(
        d.q[(0, 0)] > 0.05 * R_ANALOG,
        "Q_d angle variance {:e} should be a sizeable fraction of R {:e}",
        d.q[(0, 0)],
        R_ANALOG
    );

    let mut g = Gaussian {
        x: V2::zeros(),
        p: M2::new(1e-4, 0.0, 0.0, 1e2),
    };
    let mut prior_p = M2::zeros();
    for _ in 0..20_000 {
        let prior = predict(&g, &d, &u);
        prior_p = prior.p;
        g = update(&prior, &c, 0.0, R_ANALOG, "test").unwrap().0;
    }

    let gm = c.transpose() * c / R_ANALOG;
    let x = dare_sda(&d.a.transpose(), &gm, &d.q);
    // Independent sanity of the SDA result: it satisfies the DARE itself.
    let s = (c * x * c.transpose())[(0, 0)] + R_ANALOG;
    let resid = d.a * (x - x * c.transpose() * c * x / s) * d.a.transpose() + d.q - x;
    assert!(
        scaled_norm(&resid) <= 1e-12 * scaled_norm(&x),
        "SDA solution must satisfy the DARE to rounding (1e-12 relative): residual {:e}",
        scaled_norm(&resid) / scaled_norm(&x)
    );

    let rel = scaled_norm(&(prior_p - x)) / scaled_norm(&x);
    assert!(
        rel <= 1e-9,
        "converged a priori P must equal the DARE solution to 1e-9 relative (two \
         different algorithms, each accurate to ~1e-13 times the Riccati condition \
         number): got {rel:e}\nP = {prior_p}\nX = {x}"
    );
}

/// What one Monte-Carlo batch of the consistency test gives.
struct Consistency {
    /// Per time step, the NIS averaged over seeds.
    nis_mean: Vec<f64>,
    /// Per time step, the NEES (a posteriori `Z`) averaged over seeds.
    nees_mean: Vec<f64>,
    /// Normalised innovation autocorrelations at lags 1..=20, every seed.
    autocorr: Vec<f64>,
    /// Innovations per seed (the length the autocorrelation bound uses).
    steps: usize,
}

/// Simulate the truth with exactly the discrete model of the filter's own
/// cache (`x ← A x + B u + w`, `w ~ N(0, Q)`, `y = C x + v`) and run a filter
/// that believes `q_psd · q_factor`.
fn run_consistency(seeds: u64, steps: usize, q_factor: f64) -> Consistency {
    const N: u32 = 10;
    let truth_cfg = common::config(Q_PSD, N, row(1.0, 0.0), ThresholdUpdate::None);
    let truth_cache = TickCache::new(&truth_cfg.model, truth_cfg.tick_s, N as usize).unwrap();
    let d = *truth_cache.get(u64::from(N)).unwrap();
    let mut filt_cfg = truth_cfg.clone();
    filt_cfg.model = model(Q_PSD * q_factor);

    let p0 = M2::new(4e-6, 0.0, 0.0, 400.0);
    let mut nis_sum = vec![0.0; steps];
    let mut nees_sum = vec![0.0; steps];
    let mut autocorr = Vec::new();
    for seed in 0..seeds {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
        let x0_est = V2::new(5e-3, 0.0);
        let mut x = gaussian(&mut rng, &x0_est, &p0);
        let init = Gaussian { x: x0_est, p: p0 };
        let mut kf = ThresholdKalman::new(filt_cfg.clone(), init, 0).unwrap();
        let mut nodes = Vec::new();
        let mut z = Vec::with_capacity(steps);
        for k in 0..steps {
            let u = SVector::<f64, 1>::new(common::drive_v(k));
            x = d.a * x + d.b * u + gaussian(&mut rng, &V2::zeros(), &d.q);
            let y = x[0] + R_ANALOG.sqrt() * common::normal(&mut rng);
            kf.step(&u, &[], y, &mut nodes).unwrap();
            let node = nodes.last().unwrap();
            nis_sum[k] += node.innovation.nis();
            z.push(node.innovation.residual / node.innovation.variance.sqrt());
            let e = x - node.posterior.x;
            let zinv = node.posterior.p.cholesky().unwrap();
            nees_sum[k] += (e.transpose() * zinv.solve(&e))[(0, 0)];
        }
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        let c: Vec<f64> = z.iter().map(|v| v - mean).collect();
        let c0: f64 = c.iter().map(|v| v * v).sum();
        for lag in 1..=20 {
            let cl: f64 = c.iter().zip(&c[lag..]).map(|(a, b)| a * b).sum();
            autocorr.push(cl / c0);
        }
    }
    let m = seeds as f64;
    Consistency {
        nis_mean: nis_sum.iter().map(|s| s / m).collect(),
        nees_mean: nees_sum.iter().map(|s| s / m).collect(),
        autocorr,
        steps,
    }
}

fn fraction_inside(v: &[f64], lo: f64, hi: f64) -> f64 {
    v.iter().filter(|&&x| (lo..=hi).contains(&x)).count() as f64 / v.len() as f64
}

#[test]
fn filter_is_consistent_on_a_consistent_model() {
    const M: u64 = 50;
    const STEPS: usize = 400;
    let r = run_consistency(M, STEPS, 1.0);
    let m = M as f64;

    // (a) whiteness of the normalised innovations, every seed, lags 1..=20.
    let bound = 1.96 / (r.steps as f64).sqrt();
    let white = fraction_inside(&r.autocorr, -bound, bound);
    assert!(
        white >= 0.90,
        "innovation autocorrelation must lie within ±1.96/√n for ≥ 90 % of lags \
         (95 % expected for a white sequence, the margin is > 5 binomial σ over \
         {} lags): got {:.3}",
        r.autocorr.len(),
        white
    );

    // (b) NIS and NEES per step: M·mean ~ χ²(M·dim).
    let (nis_lo, nis_hi) = (chi2(m, 0.025) / m, chi2(m, 0.975) / m);
    let nis_in = fraction_inside(&r.nis_mean, nis_lo, nis_hi);
    assert!(
        nis_in >= 0.90,
        "MC-average NIS must lie in the 95 % χ²({M})/{M} interval [{nis_lo:.3}, \
         {nis_hi:.3}] for ≥ 90 % of steps (95 % expected): got {nis_in:.3}"
    );
    let (nees_lo, nees_hi) = (chi2(2.0 * m, 0.025) / m, chi2(2.0 * m, 0.975) / m);
    let nees_in = fraction_inside(&r.nees_mean, nees_lo, nees_hi);
    assert!(
        nees_in >= 0.90,
        "MC-average NEES (a posteriori Z) must lie in the 95 % χ²({})/{M} interval \
         [{nees_lo:.3}, {nees_hi:.3}] for ≥ 90 % of steps (95 % expected): got {nees_in:.3}",
        2 * M
    );

    // Overall time-averaged NIS: M·K·mean ~ χ²(M·K) (innovations are independent).
    let mk = m * STEPS as f64;
    let all = r.nis_mean.iter().sum::<f64>() / STEPS as f64;
    let (lo, hi) = (chi2(mk, 0.005) / mk, chi2(mk, 0.995) / mk);
    assert!(
        (lo..=hi).contains(&all),
        "time-averaged NIS {all:.4} must lie in the 99 % χ²({mk})/{mk} interval [{lo:.4}, {hi:.4}]"
    );
}

/// Negative control: the same checks must reject a filter that believes a
/// process noise 100× too small (the test can fail).
#[test]
fn consistency_checks_reject_a_mistuned_filter() {
    const M: u64 = 20;
    const STEPS: usize = 400;
    let r = run_consistency(M, STEPS, 0.01);
    let m = M as f64;
    let mk = m * STEPS as f64;
    let all = r.nis_mean.iter().sum::<f64>() / STEPS as f64;
    let hi = chi2(mk, 0.995) / mk;
    let bound = 1.96 / (r.steps as f64).sqrt();
    let white = fraction_inside(&r.autocorr, -bound, bound);
    assert!(
        all > hi && white < 0.90,
        "a filter with Q 100× too small must fail the NIS bound ({all:.3} vs ≤ {hi:.3}) \
         and the whiteness check ({white:.3} vs ≥ 0.90)"
    );
}

#[test]
fn tick_cache_is_a_semigroup_at_every_split() {
    // Exact discretisation: A(a+b) = A(b)A(a), B(a+b) = A(b)B(a) + B(b),
    // Q(a+b) = A(b)Q(a)A(b)' + Q(b), whatever way each term is computed.
    const N: u64 = 40;
    let cfg = common::config(Q_PSD, N as u32, row(1.0, 0.0), ThresholdUpdate::None);
    let cache = TickCache::new(&cfg.model, cfg.tick_s, N as usize).unwrap();
    let full = cache.get(N).unwrap();
    let s = common::scaling();
    for n in 1..N {
        let (d1, d2) = (cache.get(n).unwrap(), cache.get(N - n).unwrap());
        let ea = (d2.a * d1.a - full.a).norm() / full.a.norm();
        // B in scaled units: [θ, θ̇/ω_n].
        let eb = (s * (d2.a * d1.b + d2.b - full.b)).norm() / (s * full.b).norm();
        let q = d2.a * d1.q * d2.a.transpose() + d2.q;
        let eq = scaled_norm(&(q - full.q)) / scaled_norm(&full.q);
        assert!(
            ea <= 1e-12 && eb <= 1e-12 && eq <= 1e-12,
            "split {n}+{}: semigroup property of the exact discretisation must hold \
             to 1e-12 relative (matrix exponentials are accurate to ~1e-15): \
             A {ea:e}, B {eb:e}, Q {eq:e}",
            N - n
        );
    }
    // Zero ticks is the identity.
    let d0 = cache.get(0).unwrap();
    assert_eq!(d0.a, M2::identity(), "A(0) must be I exactly");
    assert_eq!(d0.q, M2::zeros(), "Q(0) must be 0 exactly");
}

#[test]
fn threshold_filter_without_updates_is_a_plain_kalman_step() {
    const N: u32 = 16;
    let cfg = common::config(Q_PSD, N, row(1.0, 0.0), ThresholdUpdate::None);
    // Second route to the period's model: one discretisation over T_s.
    let d = discretise(&cfg.model, TS).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let init = Gaussian {
        x: V2::new(1e-3, -20.0),
        p: M2::new(4e-6, 1e-3, 1e-3, 400.0),
    };
    let mut kf = ThresholdKalman::new(cfg.clone(), init, 0).unwrap();
    let mut g = init;
    let mut nodes = Vec::new();
    for k in 0..50u64 {
        let u = SVector::<f64, 1>::new(common::drive_v(k as usize));
        let y = 5e-3 + 3e-3 * common::normal(&mut rng);
        // Events are present but must be ignored by ThresholdUpdate::None.
        let ev = [ThresholdEvent {
            tick: k * u64::from(N) + 5,
            sensor: 0,
            level: 3.49e-3,
            direction: 1,
        }];
        let before = nodes.len();
        kf.step(&u, &ev, y, &mut nodes).unwrap();
        assert_eq!(
            nodes.len(),
            before + 1,
            "ThresholdUpdate::None adds only the sample node"
        );
        let prior = predict(&g, &d, &u);
        let (post, inn) = update(&prior, &cfg.c_analog, y, cfg.r_analog, "test").unwrap();
        let node = nodes.last().unwrap();
        let s = common::scaling();
        let ex = (s * (node.posterior.x - post.x)).norm() / (s * post.x).norm().max(1e-6);
        let ep = scaled_norm(&(node.posterior.p - post.p)) / scaled_norm(&post.p);
        let epp = scaled_norm(&(node.prior.p - prior.p)) / scaled_norm(&prior.p);
        let ei = (node.innovation.residual - inn.residual).abs() / inn.variance.sqrt();
        assert!(
            ex <= 1e-10 && ep <= 1e-10 && epp <= 1e-10 && ei <= 1e-10,
            "step {k}: must equal predict over T_s + analog update (1e-10 relative: \
             the two discretisations differ by rounding only): x {ex:e}, Z {ep:e}, P {epp:e}, ν {ei:e}"
        );
        assert_eq!(
            node.interval_ticks,
            u64::from(N),
            "sample node interval is N ticks"
        );
        g = post;
    }
}
