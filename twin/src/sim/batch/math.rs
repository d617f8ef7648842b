//! `ln`, `sin` and `cos` from `+ − × ÷` only, in one fixed order of
//! operations, so the CPU engine and the WGSL kernel (where `f64` has no
//! transcendental built-ins on most back ends) compute the same bits. Used
//! by the Box–Muller normals ([`super::philox`]); the coefficients are
//! written into the shader from these constants ([`SIN_COEFFS`] …), so the
//! two sides cannot drift apart.

/// `1/√2`.
const FRAC_1_SQRT_2: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// `ln 2`.
pub(crate) const LN_2: f64 = std::f64::consts::LN_2;

/// `2/(2k+1)`, `k = 11 … 0`: `ln m = s · Σ 2 s^{2k}/(2k+1)`, `s = (m−1)/(m+1)`
/// (the atanh series; `|s| ≤ 0.172` on `[√½, √2)`, truncation < 1e-19).
pub(crate) const LN_COEFFS: [f64; 12] = [
    2.0 / 23.0,
    2.0 / 21.0,
    2.0 / 19.0,
    2.0 / 17.0,
    2.0 / 15.0,
    2.0 / 13.0,
    2.0 / 11.0,
    2.0 / 9.0,
    2.0 / 7.0,
    2.0 / 5.0,
    2.0 / 3.0,
    2.0,
];

/// `(−1)^k/(2k+1)!`, `k = 8 … 0` (Taylor, truncation < 2e-18 on `|x| ≤ π/4`).
pub(crate) const SIN_COEFFS: [f64; 9] = [
    1.0 / 355_687_428_096_000.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 39_916_800.0,
    1.0 / 362_880.0,
    -1.0 / 5_040.0,
    1.0 / 120.0,
    -1.0 / 6.0,
    1.0,
];

/// `(−1)^k/(2k)!`, `k = 8 … 0`.
pub(crate) const COS_COEFFS: [f64; 9] = [
    1.0 / 20_922_789_888_000.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 479_001_600.0,
    -1.0 / 3_628_800.0,
    1.0 / 40_320.0,
    -1.0 / 720.0,
    1.0 / 24.0,
    -1.0 / 2.0,
    1.0,
];

/// `ln u` for `u ∈ (0, 1]`: `u = m 2^{−e}` with `m ∈ [√½, √2)` by exact
/// doublings, then the atanh series of `m`.
pub(crate) fn ln_unit(u: f64) -> f64 {
    let (m, e) = split_unit(u);
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut p = 0.0;
    for c in LN_COEFFS {
        p = p * s2 + c;
    }
    s * p - e * LN_2
}

/// `u = m 2^{−e}` with `m ∈ [1/√2, √2)` (`1/√2` rounded as the constant),
/// for a normal `u ∈ (0, 1)`: the `m` and `e` that doubling `u` until it
/// reaches `1/√2` gives (the WGSL kernel's loop), from the exponent bits at
/// once (scaling by a power of two is exact, so they are the same numbers;
/// `split_unit_is_the_doubling_loop` checks it), without the loop's
/// unpredictable branch. `u` = 1 (or any `u ≥ 1/√2`) gives `(u, 0)`.
#[inline]
fn split_unit(u: f64) -> (f64, f64) {
    if u >= FRAC_1_SQRT_2 {
        return (u, 0.0);
    }
    if !u.is_normal() {
        // Not a Box–Muller input (those are ≥ 2⁻⁵³); the loop itself.
        let (mut m, mut e) = (u, 0.0);
        while m < FRAC_1_SQRT_2 && m > 0.0 {
            m *= 2.0;
            e += 1.0;
        }
        return (m, e);
    }
    let bits = u.to_bits();
    // u = f 2^x with f ∈ [1, 2): x < 0 here.
    let x = ((bits >> 52) & 0x7ff) as i32 - 1023;
    let f = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let half = 0.5 * f;
    if half >= FRAC_1_SQRT_2 {
        (half, f64::from(-x - 1))
    } else {
        (f, f64::from(-x))
    }
}

/// `(sin x, cos x)` for `|x| ≤ π/4`.
pub(crate) fn sincos_quarter(x: f64) -> (f64, f64) {
    let x2 = x * x;
    let (mut s, mut c) = (0.0, 0.0);
    for (a, b) in SIN_COEFFS.iter().zip(COS_COEFFS) {
        s = s * x2 + a;
        c = c * x2 + b;
    }
    (x * s, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exponent split equals the doubling loop it replaces, bit for
    /// bit, over the Box–Muller inputs' range and its edges.
    #[test]
    fn split_unit_is_the_doubling_loop() {
        let looped = |u: f64| {
            let (mut m, mut e) = (u, 0.0_f64);
            while m < FRAC_1_SQRT_2 {
                m *= 2.0;
                e += 1.0;
            }
            (m, e)
        };
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut cases: Vec<f64> = (0..200_000)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                ((x >> 12) as f64 + 0.5) * 2f64.powi(-52)
            })
            .collect();
        cases.extend([
            0.5 * 2f64.powi(-52),
            FRAC_1_SQRT_2,
            FRAC_1_SQRT_2 / 2.0,
            f64::from_bits(FRAC_1_SQRT_2.to_bits() - 1),
            f64::from_bits((FRAC_1_SQRT_2 / 2.0).to_bits() - 1),
            0.5,
            0.25,
            1.0 - f64::EPSILON / 2.0,
            1.0,
        ]);
        for u in cases {
            let (a, b) = (split_unit(u), looped(u));
            assert_eq!(a.0.to_bits(), b.0.to_bits(), "m of {u:e}");
            assert_eq!(a.1.to_bits(), b.1.to_bits(), "e of {u:e}");
        }
    }

    /// Against `std` over the ranges used: `ln` within 4 ulp of `|ln u|`
    /// (the last step rounds twice), `sin`/`cos` within 2 ulp.
    #[test]
    fn own_functions_match_std() {
        for i in 1..20_000_u32 {
            let u = f64::from(i) / 20_000.0;
            let want = u.ln();
            let got = ln_unit(u);
            assert!(
                (got - want).abs() <= 4.0 * f64::EPSILON * want.abs().max(0.5),
                "ln {u}"
            );
            let x = (u - 0.5) * std::f64::consts::FRAC_PI_2;
            let (s, c) = sincos_quarter(x);
            assert!((s - x.sin()).abs() <= 2.0 * f64::EPSILON, "sin {x}");
            assert!((c - x.cos()).abs() <= 2.0 * f64::EPSILON, "cos {x}");
        }
        let tiny = 2f64.powi(-52) * 0.5;
        assert!((ln_unit(tiny) - tiny.ln()).abs() <= 4.0 * f64::EPSILON * tiny.ln().abs());
        assert_eq!(ln_unit(1.0), 0.0);
    }
}
