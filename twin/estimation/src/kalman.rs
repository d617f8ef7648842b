//! Kalman filter steps (strategy 1 of the paper, eqs. 7–9 corrected), written as
//! pure functions on a [`Gaussian`] so the threshold filter, the smoother and
//! tests can compose them.

use nalgebra::{SMatrix, SVector};

use crate::discretise::Discrete;
use crate::{EstimationError, Result};

/// A row vector: one scalar output `y = C x`.
pub type Row<const NX: usize> = SMatrix<f64, 1, NX>;

/// A state estimate and its error covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian<const NX: usize> {
    /// Mean.
    pub x: SVector<f64, NX>,
    /// Covariance (`P` a priori, `Z` a posteriori).
    pub p: SMatrix<f64, NX, NX>,
}

/// The innovation of a scalar update: `ν = y − C x̂`, variance `S = C P C' + R`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Innovation {
    /// `ν`.
    pub residual: f64,
    /// `S`.
    pub variance: f64,
}

impl Innovation {
    /// The normalised innovation squared `ν²/S`.
    pub fn nis(&self) -> f64 {
        self.residual * self.residual / self.variance
    }
}

/// Prediction over one interval (eqs. 7–8, and 11–12, 15–16 corrected:
/// the input enters through `B`, not `A`):
/// `x̂_p = A x̂_c + B u`, `P = A Z A' + Q`.
#[inline]
pub fn predict<const NX: usize, const NU: usize>(
    g: &Gaussian<NX>,
    d: &Discrete<NX, NU>,
    u: &SVector<f64, NU>,
) -> Gaussian<NX> {
    let x = d.a * g.x + d.b * u;
    let mut p = congruence(&d.a, &g.p);
    p += d.q;
    Gaussian { x, p }
}

/// `M P M'` for a symmetric `P`, computed on the lower triangle and mirrored,
/// so the result is exactly symmetric without a separate symmetrisation.
#[inline]
pub fn congruence<const NX: usize>(
    m: &SMatrix<f64, NX, NX>,
    p: &SMatrix<f64, NX, NX>,
) -> SMatrix<f64, NX, NX> {
    let t = m * p;
    let mut out = SMatrix::<f64, NX, NX>::zeros();
    for i in 0..NX {
        for j in 0..=i {
            let mut acc = 0.0;
            for k in 0..NX {
                acc += t[(i, k)] * m[(j, k)];
            }
            out[(i, j)] = acc;
            out[(j, i)] = acc;
        }
    }
    out
}

/// Scalar measurement update `y = C x + v`, `var(v) = R` (eq. 9 corrected:
/// innovation `y − C x̂`, gain `P C' (C P C' + R)⁻¹`), in Joseph form
/// `Z = (I − K C) P (I − K C)' + K R K'`, which stays symmetric PSD under
/// rounding. With `R = 0` it is the perfect update of eqs. 13–14 (corrected).
#[inline]
pub fn update<const NX: usize>(
    g: &Gaussian<NX>,
    c: &Row<NX>,
    y: f64,
    r: f64,
    what: &'static str,
) -> Result<(Gaussian<NX>, Innovation)> {
    let pct = g.p * c.transpose();
    let s = (c * pct)[(0, 0)] + r;
    if !(s.is_finite() && s > 0.0) {
        return Err(EstimationError::SingularInnovation { what, variance: s });
    }
    let residual = y - (c * g.x)[(0, 0)];
    let k = pct / s;
    let x = g.x + k * residual;
    let i_kc = SMatrix::<f64, NX, NX>::identity() - k * c;
    // Joseph form: (I − KC) P (I − KC)' + K R K'.
    let mut p = congruence(&i_kc, &g.p);
    if r != 0.0 {
        p += k * k.transpose() * r;
    }
    let out = Gaussian { x, p };
    check(&out, what)?;
    Ok((
        out,
        Innovation {
            residual,
            variance: s,
        },
    ))
}

/// `(P + P') / 2`.
#[inline]
pub fn symmetrise<const NX: usize>(p: &SMatrix<f64, NX, NX>) -> SMatrix<f64, NX, NX> {
    (p + p.transpose()) * 0.5
}

/// Cheap per-step sanity: finite, non-negative variances, and every 2×2
/// principal minor non-negative (`P_ij² ≤ P_ii P_jj`, with a rounding margin).
pub fn check<const NX: usize>(g: &Gaussian<NX>, what: &'static str) -> Result<()> {
    // A NaN or ±inf anywhere makes the sum non-finite (inf − inf = NaN).
    if !(g.x.sum() + g.p.sum()).is_finite() {
        return Err(EstimationError::NonFinite { what });
    }
    let scale = g.p.trace().abs();
    let tiny = 1e-30 * scale * scale;
    for i in 0..NX {
        let pii = g.p[(i, i)];
        if pii < -1e-12 * scale {
            return Err(EstimationError::NotPositiveSemiDefinite { what });
        }
        for j in 0..i {
            let pij = g.p[(i, j)];
            let pjj = g.p[(j, j)];
            if pij * pij > pii.max(0.0) * pjj.max(0.0) * (1.0 + 1e-6) + tiny {
                return Err(EstimationError::NotPositiveSemiDefinite { what });
            }
        }
    }
    Ok(())
}

/// `Ok` when every value is finite, else [`EstimationError::NonFinite`]
/// naming `what`: the per-call input check of the public filter steps, so a
/// NaN or an infinity in an input is reported as the input it was rather
/// than as a non-finite state later (no allocation).
#[inline]
pub fn check_finite<'a>(
    values: impl IntoIterator<Item = &'a f64>,
    what: &'static str,
) -> Result<()> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(EstimationError::NonFinite { what })
    }
}

/// The smallest eigenvalue of a symmetric matrix (for tests and diagnostics).
pub fn min_eigenvalue<const NX: usize>(p: &SMatrix<f64, NX, NX>) -> f64 {
    // Via a dynamic matrix: nalgebra's eigen-solvers need typenum bounds that
    // const-generic sizes do not carry; this is a diagnostic, not a hot path.
    nalgebra::DMatrix::from_column_slice(NX, NX, p.as_slice())
        .symmetric_eigenvalues()
        .min()
}
