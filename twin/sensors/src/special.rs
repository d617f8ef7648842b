//! Special functions and quadrature rules used by the electrode model.
//!
//! * `erf` by the everywhere-convergent series with positive terms
//!   `erf(x) = 2/√π · e^{−x²} · Σ_{n≥0} 2ⁿ x^{2n+1} / (1·3·…·(2n+1))`
//!   (Abramowitz & Stegun 7.1.6): no cancellation, relative error ≈ 1 ulp
//!   per term; `|erf(x)| = 1` to double precision for `|x| ≥ 6`.
//! * The standard normal pdf `ϕ`, cdf `Φ(x) = ½(1 + erf(x/√2))` and its
//!   antiderivative `I(x) = ∫_{−∞}^x Φ = x·Φ(x) + ϕ(x)`.
//! * Gauss–Legendre nodes and weights on `[−1, 1]` by Newton iteration on
//!   the three-term recurrence of the Legendre polynomials.

use std::f64::consts::{FRAC_2_SQRT_PI, PI, SQRT_2};

/// Error function, odd by construction (`erf(−x) = −erf(x)` bit for bit).
pub(crate) fn erf(x: f64) -> f64 {
    let ax = x.abs();
    if ax >= 6.0 {
        return x.signum();
    }
    let two_x2 = 2.0 * ax * ax;
    let mut term = ax;
    let mut sum = ax;
    let mut n = 0.0_f64;
    // Terms rise until n ≈ x² and then fall geometrically; at most ≈ 150
    // terms for |x| < 6.
    while n < 400.0 {
        n += 1.0;
        term *= two_x2 / (2.0 * n + 1.0);
        sum += term;
        if term < 1.0e-17 * sum {
            break;
        }
    }
    let value = (FRAC_2_SQRT_PI * (-ax * ax).exp() * sum).min(1.0);
    value.copysign(x)
}

/// Standard normal density `ϕ(x) = e^{−x²/2}/√(2π)`.
pub(crate) fn normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * PI).sqrt()
}

/// Standard normal distribution function `Φ(x) = ½(1 + erf(x/√2))`.
pub(crate) fn normal_cdf(x: f64) -> f64 {
    0.5 * (1.0 + erf(x / SQRT_2))
}

/// Antiderivative of `Φ`: `I(x) = ∫_{−∞}^x Φ(s) ds = x·Φ(x) + ϕ(x)`.
pub(crate) fn normal_cdf_integral(x: f64) -> f64 {
    x * normal_cdf(x) + normal_pdf(x)
}

/// Gauss–Legendre rule with `n ≥ 1` points on `[−1, 1]`: `(nodes, weights)`,
/// nodes ascending. Exact for polynomials of degree `≤ 2n − 1`.
pub(crate) fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    let nf = n as f64;
    for i in 0..n.div_ceil(2) {
        // Tricomi's initial guess, then Newton on P_n.
        let mut x = (PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre_and_derivative(n, x);
            dp = d;
            let dx = p / d;
            x -= dx;
            if dx.abs() < 1.0e-16 {
                break;
            }
        }
        let (_, d) = legendre_and_derivative(n, x);
        if d.is_finite() {
            dp = d;
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes[i] = -x;
        nodes[n - 1 - i] = x;
        weights[i] = w;
        weights[n - 1 - i] = w;
    }
    if !n.is_multiple_of(2) {
        nodes[n / 2] = 0.0;
    }
    (nodes, weights)
}

/// `(P_n(x), P_n'(x))` by the Bonnet recurrence.
fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let mut p0 = 1.0;
    let mut p1 = x;
    if n == 0 {
        return (1.0, 0.0);
    }
    for j in 2..=n {
        let jf = j as f64;
        let p2 = ((2.0 * jf - 1.0) * x * p1 - (jf - 1.0) * p0) / jf;
        p0 = p1;
        p1 = p2;
    }
    let nf = n as f64;
    (p1, nf * (x * p1 - p0) / (x * x - 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_matches_published_values() {
        // Abramowitz & Stegun Table 7.1 / high-precision references.
        let table = [
            (0.1, 0.112_462_916_018_284_9),
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (3.0, 0.999_977_909_503_001_4),
        ];
        for (x, want) in table {
            let got = erf(x);
            assert!(
                (got - want).abs() < 2.0e-16 * 4.0,
                "erf({x}) = {got}, want {want}"
            );
            assert_eq!(erf(-x), -got);
        }
        assert_eq!(erf(0.0), 0.0);
        assert_eq!(erf(7.0), 1.0);
    }

    #[test]
    fn cdf_integral_is_antiderivative() {
        // Central difference of I against Φ; step 1e-5 gives O(h²)≈1e-11.
        for x in [-4.0, -1.0, 0.0, 0.3, 2.5] {
            let h = 1.0e-5;
            let d = (normal_cdf_integral(x + h) - normal_cdf_integral(x - h)) / (2.0 * h);
            assert!((d - normal_cdf(x)).abs() < 1.0e-9, "x = {x}");
        }
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in [1, 2, 5, 16, 24, 64] {
            let (x, w) = gauss_legendre(n);
            let wsum: f64 = w.iter().sum();
            assert!((wsum - 2.0).abs() < 1.0e-13, "n = {n}");
            // ∫_{−1}^{1} x^{2k} dx = 2/(2k+1) for 2k ≤ 2n − 1.
            for k in 0..n {
                let deg = 2 * k;
                if deg > 2 * n - 1 {
                    break;
                }
                let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(deg as i32)).sum();
                let exact = 2.0 / (deg as f64 + 1.0);
                assert!((q - exact).abs() < 1.0e-13, "n = {n}, degree {deg}");
            }
        }
    }
}
