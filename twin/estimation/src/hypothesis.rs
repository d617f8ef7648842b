//! One-sided tests for "is this error larger than it was?" over seeds, and
//! the multiple-comparison control of a table of them (docs/regression.md):
//!
//! * [`paired_t`]: Student's paired t test of per-seed differences (the same
//!   seeds run twice);
//! * [`welch_t`]: Welch's two-sample t test with the Welch–Satterthwaite
//!   degrees of freedom (different seeds);
//! * [`holm`]: Holm's step-down procedure, family-wise error ≤ α over rows;
//! * [`student_t_sf`], [`normal_quantile`]: the distributions they need
//!   (regularised incomplete beta by Lentz's continued fraction; Acklam's
//!   rational approximation).
//!
//! Pure arithmetic on `f64` slices; callers apply any transform (the check
//! tests logarithms of errors).

/// Why a test cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TestError {
    /// A sample is too small.
    #[error("{what}: needs at least {needed} values, got {got}")]
    TooFew {
        /// Which test.
        what: &'static str,
        /// Values needed.
        needed: usize,
        /// Values given.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what}: a value is not finite")]
    NonFinite {
        /// Which test.
        what: &'static str,
    },
}

/// Result of a test.
pub type Result<T> = std::result::Result<T, TestError>;

/// A one-sided test's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TTest {
    /// Observations used (pairs, or `n_x + n_y`).
    pub n: usize,
    /// The estimated shift `mean(d) − δ₀` (paired) or `mean(y) − mean(x) − δ₀`.
    pub shift: f64,
    /// The t statistic (±∞ when the spread is zero and the shift is not).
    pub t: f64,
    /// Degrees of freedom.
    pub df: f64,
    /// One-sided p value of "the shift is > 0".
    pub p: f64,
}

fn mean_var(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let ss = v.iter().map(|x| (x - m).powi(2)).sum::<f64>();
    (m, ss / (n - 1.0))
}

fn finite(v: &[f64], what: &'static str) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(TestError::NonFinite { what })
    }
}

/// The t statistic and p value of `shift/se` on `df` degrees of freedom, with a zero spread handled:
/// `t = ±∞` gives 0 or 1, `0/0` (no shift, no spread) gives 1.
fn one_sided(n: usize, shift: f64, se: f64, df: f64) -> TTest {
    let t = if se > 0.0 {
        shift / se
    } else if shift > 0.0 {
        f64::INFINITY
    } else if shift < 0.0 {
        f64::NEG_INFINITY
    } else {
        0.0
    };
    let p = if se > 0.0 {
        student_t_sf(t, df)
    } else if shift > 0.0 {
        0.0
    } else {
        1.0
    };
    TTest { n, shift, t, df, p }
}

/// Paired one-sided t test of `H₀: E[d] ≤ δ₀` against `E[d] > δ₀` for the
/// per-seed differences `d` (Student 1908): `t = (d̄ − δ₀)/(s_d/√n)` on
/// `n − 1` degrees of freedom.
///
/// # Errors
/// Fewer than two differences, or a non-finite one.
pub fn paired_t(d: &[f64], delta0: f64) -> Result<TTest> {
    if d.len() < 2 {
        return Err(TestError::TooFew {
            what: "paired t test",
            needed: 2,
            got: d.len(),
        });
    }
    finite(d, "paired t test differences")?;
    let n = d.len();
    let (m, var) = mean_var(d);
    Ok(one_sided(
        n,
        m - delta0,
        (var / n as f64).sqrt(),
        (n - 1) as f64,
    ))
}

/// Welch's one-sided two-sample t test of `H₀: E[y] − E[x] ≤ δ₀` (Welch
/// 1947): `t = (ȳ − x̄ − δ₀)/√(s_x²/n_x + s_y²/n_y)` on the
/// Welch–Satterthwaite degrees of freedom
/// `(s_x²/n_x + s_y²/n_y)² / ((s_x²/n_x)²/(n_x−1) + (s_y²/n_y)²/(n_y−1))`.
///
/// # Errors
/// Fewer than two values in either sample, or a non-finite one.
pub fn welch_t(x: &[f64], y: &[f64], delta0: f64) -> Result<TTest> {
    for v in [x, y] {
        if v.len() < 2 {
            return Err(TestError::TooFew {
                what: "Welch t test",
                needed: 2,
                got: v.len(),
            });
        }
    }
    finite(x, "Welch t test sample")?;
    finite(y, "Welch t test sample")?;
    let (nx, ny) = (x.len() as f64, y.len() as f64);
    let ((mx, vx), (my, vy)) = (mean_var(x), mean_var(y));
    let (ax, ay) = (vx / nx, vy / ny);
    let se2 = ax + ay;
    let df = if se2 > 0.0 {
        se2 * se2 / (ax * ax / (nx - 1.0) + ay * ay / (ny - 1.0))
    } else {
        nx + ny - 2.0
    };
    Ok(one_sided(
        x.len() + y.len(),
        my - mx - delta0,
        se2.sqrt(),
        df,
    ))
}

/// Holm's step-down procedure (Holm 1979): which of the hypotheses with p
/// values `p` are rejected at family-wise error `alpha`. Sorted ascending,
/// `p_(i)` is rejected while `p_(j) ≤ α/(m − j + 1)` for every `j ≤ i`.
/// Ties keep their input order; NaN p values are never rejected.
pub fn holm(p: &[f64], alpha: f64) -> Vec<bool> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut reject = vec![false; m];
    for (rank, &i) in order.iter().enumerate() {
        if p[i].is_nan() || p[i] > alpha / (m - rank) as f64 {
            break;
        }
        reject[i] = true;
    }
    reject
}

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, 9 terms; relative error < 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).abs().ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    let t = x + G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The continued fraction of the incomplete beta (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..1000 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < TINY { TINY } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < TINY { TINY } else { c };
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < TINY { TINY } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < TINY { TINY } else { c };
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

/// The regularised incomplete beta `I_x(a, b)` for `a, b > 0`, `0 ≤ x ≤ 1`.
pub fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    let front = ln_front.exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// `P(T > t)` for Student's t on `df > 0` degrees of freedom:
/// `½ I_{df/(df+t²)}(df/2, ½)` for `t ≥ 0`, by symmetry otherwise.
pub fn student_t_sf(t: f64, df: f64) -> f64 {
    if t.is_nan() || df.is_nan() || df <= 0.0 {
        return f64::NAN;
    }
    if t == f64::INFINITY {
        return 0.0;
    }
    if t == f64::NEG_INFINITY {
        return 1.0;
    }
    let tail = 0.5 * incomplete_beta(0.5 * df, 0.5, df / (df + t * t));
    if t >= 0.0 { tail } else { 1.0 - tail }
}

/// The standard normal quantile `Φ⁻¹(p)` for `0 < p < 1` (Acklam's
/// rational approximation, relative error < 1.2e-9), used to size seed
/// counts: `n = 2 σ² (z_{1−α} + z_{power})² / δ²` per sample.
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    let tail = |q: f64| {
        let q = (-2.0 * q.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.024_25 {
        tail(p)
    } else if p > 1.0 - 0.024_25 {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Seeds per sample for a one-sided two-sample test at level `alpha` to
/// detect a shift `delta` with probability `power`, both samples of standard
/// deviation `sigma` (normal approximation):
/// `n = 2 σ² (z_{1−α} + z_{power})² / δ²`, rounded up.
pub fn seeds_needed(sigma: f64, delta: f64, alpha: f64, power: f64) -> f64 {
    let z = normal_quantile(1.0 - alpha) + normal_quantile(power);
    (2.0 * sigma * sigma * z * z / (delta * delta)).ceil()
}
