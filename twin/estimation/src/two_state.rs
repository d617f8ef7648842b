//! The 2-state, one-input, scalar-measurement Kalman step written out by hand
//! (issue 14): the same mathematics as [`crate::kalman::predict`] followed by
//! [`crate::kalman::update`] (eqs. 7–9 corrected; with `R = 0` the perfect
//! update of eqs. 13–14 corrected), on plain `f64` fields, with the symmetric
//! covariance held as its three distinct entries.
//!
//! What makes it fast is what it leaves out, not a different algorithm:
//! - no matrix temporaries, and short dependency chains (a run is a chain of
//!   dependent steps, so its speed is their latency): `A P A' + Q` is, per
//!   entry, three independent products of precomputed coefficients and a
//!   sum; the gain is 4 products and one division;
//! - the covariance update is the short form `P − h h' / S` (with `h = P C'`)
//!   rather than the Joseph form of the generic path; for a 2×2 covariance
//!   and `S > 0` both are the same matrix in exact arithmetic, and
//!   `tests/two_state.rs` bounds their difference in floating point over long
//!   runs (and checks the covariance stays positive semi-definite);
//! - one finiteness check of the result per step, as the generic path.
//!
//! It is the step a batched engine runs per seed; its layout (plain fields,
//! no generics) is what a structure-of-arrays or a GPU kernel repeats.

use crate::discretise::Discrete;
use crate::kalman::{Gaussian, Innovation, Row};
use crate::{EstimationError, Result};

/// A 2-state estimate: mean `(x0, x1)` and the symmetric covariance
/// `[[p00, p01], [p01, p11]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State2 {
    /// Mean, first state (the angle θ [rad]).
    pub x0: f64,
    /// Mean, second state (the rate θ̇ [rad/s]).
    pub x1: f64,
    /// Covariance, (0, 0).
    pub p00: f64,
    /// Covariance, (0, 1) = (1, 0).
    pub p01: f64,
    /// Covariance, (1, 1).
    pub p11: f64,
}

impl State2 {
    /// From a [`Gaussian<2>`] (its covariance taken as symmetric: the lower
    /// off-diagonal entry is used).
    pub fn from_gaussian(g: &Gaussian<2>) -> Self {
        Self {
            x0: g.x[0],
            x1: g.x[1],
            p00: g.p[(0, 0)],
            p01: g.p[(1, 0)],
            p11: g.p[(1, 1)],
        }
    }

    /// As a [`Gaussian<2>`].
    pub fn to_gaussian(&self) -> Gaussian<2> {
        Gaussian {
            x: [self.x0, self.x1].into(),
            p: nalgebra::Matrix2::new(self.p00, self.p01, self.p01, self.p11),
        }
    }
}

/// One interval's discrete model `A`, `B` (one input) and `Q`, unpacked,
/// with the coefficients of `A P A'` as a linear map of `(p00, p01, p11)`
/// precomputed, so that the prediction of each covariance entry is three
/// independent products and a sum (a short dependency chain: a filter run is
/// a chain of dependent steps, so its speed is their latency).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model2 {
    /// `A`, row-major.
    pub a: [[f64; 2]; 2],
    /// `B`.
    pub b: [f64; 2],
    /// `Q` (symmetric): (0,0), (0,1), (1,1).
    pub q: [f64; 3],
    /// Row `i` maps `(p00, p01, p11)` to entry `i` of `A P A'` (in the order
    /// (0,0), (0,1), (1,1)).
    pub apa: [[f64; 3]; 3],
}

impl Model2 {
    /// From a discretised model ([`crate::discretise::discretise`]); `Q`'s
    /// lower off-diagonal entry is used.
    ///
    /// # Errors
    /// [`EstimationError::NonFinite`] if an entry is NaN or infinite.
    pub fn new(d: &Discrete<2, 1>) -> Result<Self> {
        if !(d.a.sum() + d.b.sum() + d.q.sum()).is_finite() {
            return Err(EstimationError::NonFinite {
                what: "two-state model",
            });
        }
        let [a00, a01, a10, a11] = [d.a[(0, 0)], d.a[(0, 1)], d.a[(1, 0)], d.a[(1, 1)]];
        Ok(Self {
            a: [[a00, a01], [a10, a11]],
            b: [d.b[(0, 0)], d.b[(1, 0)]],
            q: [d.q[(0, 0)], d.q[(1, 0)], d.q[(1, 1)]],
            apa: [
                [a00 * a00, 2.0 * a00 * a01, a01 * a01],
                [a00 * a10, a00 * a11 + a01 * a10, a01 * a11],
                [a10 * a10, 2.0 * a10 * a11, a11 * a11],
            ],
        })
    }
}

/// A scalar measurement `y = c0 x0 + c1 x1 + v`, `var(v) = r`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement2 {
    /// Output row, first entry.
    pub c0: f64,
    /// Output row, second entry.
    pub c1: f64,
    /// Noise variance `R` (0: the perfect update).
    pub r: f64,
}

impl Measurement2 {
    /// From an output row and its noise variance.
    ///
    /// # Errors
    /// [`EstimationError::NonFinite`] for a NaN or infinite entry, and
    /// [`EstimationError::InvalidParameter`] for `r < 0`.
    pub fn new(c: &Row<2>, r: f64) -> Result<Self> {
        if !(c[(0, 0)] + c[(0, 1)] + r).is_finite() {
            return Err(EstimationError::NonFinite {
                what: "two-state measurement",
            });
        }
        if r < 0.0 {
            return Err(EstimationError::InvalidParameter {
                name: "two-state measurement R",
                reason: format!("noise variance {r} must be >= 0"),
            });
        }
        Ok(Self {
            c0: c[(0, 0)],
            c1: c[(0, 1)],
            r,
        })
    }
}

/// Prediction over one interval (eqs. 7–8 corrected): `x ← A x + B u`,
/// `P ← A P A' + Q` (through [`Model2::apa`]).
#[inline]
pub fn predict(s: &mut State2, m: &Model2, u: f64) {
    let [[a00, a01], [a10, a11]] = m.a;
    let x0 = (a00 * s.x0 + a01 * s.x1) + m.b[0] * u;
    let x1 = (a10 * s.x0 + a11 * s.x1) + m.b[1] * u;
    let (p00, p01, p11) = (s.p00, s.p01, s.p11);
    let row = |c: &[f64; 3], q: f64| (c[0] * p00 + c[1] * p01) + (c[2] * p11 + q);
    s.p00 = row(&m.apa[0], m.q[0]);
    s.p01 = row(&m.apa[1], m.q[1]);
    s.p11 = row(&m.apa[2], m.q[2]);
    s.x0 = x0;
    s.x1 = x1;
}

/// Scalar measurement update (eq. 9 corrected; eqs. 13–14 with `r = 0`):
/// `S = C P C' + R`, `K = P C' / S`, `x ← x + K (y − C x)`, `P ← P − P C' C P / S`.
///
/// # Errors
/// [`EstimationError::SingularInnovation`] if `S` is not a positive finite
/// number, [`EstimationError::NonFinite`] if the result is not finite (a NaN
/// or infinite `y`, say); `s` is then left as it was.
#[inline]
pub fn update(s: &mut State2, c: &Measurement2, y: f64) -> Result<Innovation> {
    // `P C'` and `S`; for the usual analog row `C = [c0, 0]` without the
    // zero terms (the same numbers: adding the ±0 products is exact for
    // finite P), which shortens the chain before the division.
    let (h0, h1, variance) = if c.c1 == 0.0 {
        let (h0, h1) = (s.p00 * c.c0, s.p01 * c.c0);
        (h0, h1, c.c0 * h0 + c.r)
    } else {
        let h0 = s.p00 * c.c0 + s.p01 * c.c1;
        let h1 = s.p01 * c.c0 + s.p11 * c.c1;
        (h0, h1, c.c0 * h0 + c.c1 * h1 + c.r)
    };
    if !(variance.is_finite() && variance > 0.0) {
        return Err(EstimationError::SingularInnovation {
            what: "two-state update",
            variance,
        });
    }
    let residual = y - (c.c0 * s.x0 + c.c1 * s.x1);
    let inv = 1.0 / variance;
    let (k0, k1) = (h0 * inv, h1 * inv);
    let out = State2 {
        x0: s.x0 + k0 * residual,
        x1: s.x1 + k1 * residual,
        p00: s.p00 - k0 * h0,
        p01: s.p01 - k0 * h1,
        p11: s.p11 - k1 * h1,
    };
    if !(out.x0 + out.x1 + out.p00 + out.p01 + out.p11).is_finite() {
        return Err(EstimationError::NonFinite {
            what: "two-state update",
        });
    }
    *s = out;
    Ok(Innovation { residual, variance })
}

/// One slow step of the plain filter: predict over the interval, then the
/// analog update.
///
/// # Errors
/// [`EstimationError::NonFinite`] for a NaN or infinite `u` or `y`, checked
/// first (`s` is left as it was); then as [`update`] (`s` is then the
/// prediction, as the generic path leaves its prior).
#[inline]
pub fn step(s: &mut State2, m: &Model2, u: f64, c: &Measurement2, y: f64) -> Result<Innovation> {
    if !(u + y).is_finite() {
        return Err(EstimationError::NonFinite {
            what: "two-state step: input or measurement",
        });
    }
    predict(s, m, u);
    update(s, c, y)
}
