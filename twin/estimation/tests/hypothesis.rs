//! The one-sided tests of `hypothesis` against closed forms, published
//! tables and statrs (an independent implementation).

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
use twin_estimation::hypothesis::{
    holm, incomplete_beta, ln_gamma, normal_quantile, paired_t, seeds_needed, student_t_sf, welch_t,
};

#[test]
fn ln_gamma_matches_factorials_and_half_integers() {
    // Γ(n) = (n − 1)!, Γ(½) = √π, Γ(3/2) = √π/2.
    let mut f = 1.0_f64;
    for n in 1..25 {
        assert!(
            (ln_gamma(f64::from(n)) - f.ln()).abs() < 1e-12 * f.ln().abs().max(1.0),
            "{n}"
        );
        f *= f64::from(n);
    }
    let pi = std::f64::consts::PI;
    assert!((ln_gamma(0.5) - pi.sqrt().ln()).abs() < 1e-14);
    assert!((ln_gamma(1.5) - (pi.sqrt() / 2.0).ln()).abs() < 1e-14);
    assert!((ln_gamma(0.1) - 2.252_712_651_734_206).abs() < 1e-13);
}

#[test]
fn incomplete_beta_closed_forms() {
    // I_x(1, b) = 1 − (1 − x)^b; I_x(a, 1) = x^a; I_½(a, a) = ½.
    for &x in &[0.01_f64, 0.2, 0.5, 0.77, 0.999] {
        for &b in &[0.5, 1.0, 3.0, 10.0] {
            let want = 1.0 - (1.0 - x).powf(b);
            assert!(
                (incomplete_beta(1.0, b, x) - want).abs() < 1e-13,
                "x {x} b {b}"
            );
            assert!(
                (incomplete_beta(b, 1.0, x) - x.powf(b)).abs() < 1e-13,
                "x {x} a {b}"
            );
        }
    }
    for &a in &[0.5, 2.0, 7.5, 40.0] {
        assert!((incomplete_beta(a, a, 0.5) - 0.5).abs() < 1e-13, "{a}");
    }
}

#[test]
fn student_t_matches_closed_forms_and_tables() {
    // ν = 1 (Cauchy): P(T > t) = ½ − atan(t)/π; ν = 2: ½ (1 − t/√(2 + t²)).
    for &t in &[-3.0, -0.5, 0.0, 0.3, 1.0, 4.0, 30.0] {
        let cauchy = 0.5 - f64::atan(t) / std::f64::consts::PI;
        assert!((student_t_sf(t, 1.0) - cauchy).abs() < 1e-13, "{t}");
        let two = 0.5 * (1.0 - t / (2.0 + t * t).sqrt());
        assert!((student_t_sf(t, 2.0) - two).abs() < 1e-13, "{t}");
    }
    // Published one-sided critical values (e.g. NIST/SEMATECH e-Handbook
    // table 1.3.6.7.2): t_{0.95, 10} = 1.812, t_{0.99, 20} = 2.528,
    // t_{0.999, 5} = 5.893, t_{0.975, 30} = 2.042.
    for (t, df, tail) in [
        (1.812, 10.0, 0.05),
        (2.528, 20.0, 0.01),
        (5.893, 5.0, 0.001),
        (2.042, 30.0, 0.025),
    ] {
        let p = student_t_sf(t, df);
        assert!((p - tail).abs() < 2e-3 * tail * 10.0, "t {t} df {df}: {p}");
    }
    assert_eq!(student_t_sf(f64::INFINITY, 3.0), 0.0);
    assert_eq!(student_t_sf(f64::NEG_INFINITY, 3.0), 1.0);
}

#[test]
fn student_t_matches_statrs() {
    for &df in &[1.0, 2.5, 4.0, 9.0, 14.0, 29.0, 100.0, 1000.0] {
        let d = StudentsT::new(0.0, 1.0, df).expect("valid");
        for &t in &[-6.0, -2.0, -0.1, 0.0, 0.7, 1.5, 3.0, 5.0, 9.0] {
            let want = 1.0 - d.cdf(t);
            let got = student_t_sf(t, df);
            assert!(
                (got - want).abs() < 1e-11 + 1e-8 * want,
                "df {df} t {t}: {got} vs {want}"
            );
        }
    }
}

#[test]
fn normal_quantile_matches_statrs_and_tables() {
    let n = Normal::new(0.0, 1.0).expect("valid");
    for &p in &[
        1e-9,
        1e-6,
        1e-3,
        0.01,
        0.024,
        0.3,
        0.5,
        0.8,
        0.99,
        0.999,
        1.0 - 1e-7,
    ] {
        let want = n.inverse_cdf(p);
        assert!(
            (normal_quantile(p) - want).abs() < 2e-9 * want.abs().max(1.0),
            "{p}"
        );
    }
    // z_{0.99} = 2.326348, z_{0.999} = 3.090232 (standard tables).
    assert!((normal_quantile(0.99) - 2.326_347_874).abs() < 1e-8);
    assert!((normal_quantile(0.999) - 3.090_232_306).abs() < 1e-8);
    assert!(normal_quantile(0.0).is_nan() && normal_quantile(1.0).is_nan());
}

#[test]
fn paired_t_by_hand() {
    // d = 1, 2, 3, 4: mean 2.5, s = √(5/3), t = 2.5/(s/2) = 3.873, df 3.
    let r = paired_t(&[1.0, 2.0, 3.0, 4.0], 0.0).expect("valid");
    let t = 2.5 / ((5.0_f64 / 3.0).sqrt() / 2.0);
    assert!((r.t - t).abs() < 1e-12);
    assert_eq!(r.df, 3.0);
    assert!((r.p - student_t_sf(t, 3.0)).abs() < 1e-15);
    // The margin shifts the null: H₀ E[d] ≤ 2.5 gives t = 0, p = ½.
    let r = paired_t(&[1.0, 2.0, 3.0, 4.0], 2.5).expect("valid");
    assert!(r.t.abs() < 1e-12 && (r.p - 0.5).abs() < 1e-12);
    // Zero spread: identical runs pass, a constant degradation fails.
    assert_eq!(paired_t(&[0.0; 5], 0.0).expect("valid").p, 1.0);
    let c = paired_t(&[0.4; 5], 0.0).expect("valid");
    assert_eq!((c.p, c.t), (0.0, f64::INFINITY));
    assert_eq!(paired_t(&[-0.4; 5], 0.0).expect("valid").p, 1.0);
    assert!(paired_t(&[1.0], 0.0).is_err());
    assert!(paired_t(&[1.0, f64::NAN], 0.0).is_err());
}

#[test]
fn welch_by_hand() {
    // x = 1..5 (mean 3, s² 2.5), y = 2, 4, 6, 8 (mean 5, s² 20/3).
    let x = [1.0, 2.0, 3.0, 4.0, 5.0];
    let y = [2.0, 4.0, 6.0, 8.0];
    let r = welch_t(&x, &y, 0.0).expect("valid");
    let (ax, ay): (f64, f64) = (2.5 / 5.0, 20.0 / 3.0 / 4.0);
    let t = 2.0 / (ax + ay).sqrt();
    let df = (ax + ay).powi(2) / (ax * ax / 4.0 + ay * ay / 3.0);
    assert!((r.t - t).abs() < 1e-12 && (r.df - df).abs() < 1e-12);
    assert!((r.p - student_t_sf(t, df)).abs() < 1e-15);
    // Swapping the samples flips the sign and the tail.
    let s = welch_t(&y, &x, 0.0).expect("valid");
    assert!((s.t + t).abs() < 1e-12 && (s.p - (1.0 - r.p)).abs() < 1e-12);
    assert!(welch_t(&x, &[1.0], 0.0).is_err());
    // Two constant samples: no spread, so the difference is certain; the
    // degrees of freedom fall back to the pooled nx + ny − 2, never 0/0.
    // (The one-sided alternative is y above x, as above.)
    let c = welch_t(&[1.0; 3], &[2.0; 4], 0.0).expect("valid");
    assert_eq!(c.df, 5.0);
    assert_eq!(c.p, 0.0, "{c:?}");
    let c = welch_t(&[2.0; 3], &[1.0; 4], 0.0).expect("valid");
    assert_eq!(c.p, 1.0, "{c:?}");
}

#[test]
fn holm_steps_down() {
    // m = 4, α = 0.05: thresholds 0.0125, 0.0167, 0.025, 0.05.
    let p = [0.04, 0.001, 0.013, 0.03];
    assert_eq!(holm(&p, 0.05), vec![false, true, true, false]);
    // Stops at the first failure even if a later p is below α.
    assert_eq!(holm(&[0.02, 0.02], 0.03), vec![false, false]);
    assert_eq!(holm(&[0.01, f64::NAN], 0.05), vec![true, false]);
    assert!(holm(&[], 0.05).is_empty());
}

#[test]
fn seeds_needed_textbook_example() {
    // One-sided α = 0.05, power 0.8, δ = σ: n = 2 (1.645 + 0.842)² = 12.37 → 13.
    assert_eq!(seeds_needed(1.0, 1.0, 0.05, 0.8), 13.0);
}
