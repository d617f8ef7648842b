//! Rauch–Tung–Striebel smoother over a stored run (strategy 3 of the paper,
//! eqs. 17–18 corrected), with event nodes as ordinary nodes whose `A` is the
//! `A⁻` or `A⁺` of their interval:
//!
//! `J(k) = Z(k) A' P(k+1)⁻¹`,
//! `x̂_T(k) = x̂_c(k) + J(k) (x̂_T(k+1) − x̂_p(k+1))`,
//! `P_T(k) = Z(k) + J(k) (P_T(k+1) − P(k+1)) J(k)'`.
//!
//! `P(k+1)⁻¹` is never formed: `J'` solves `P(k+1) J' = A Z(k)` by Cholesky;
//! where `P(k+1)` is singular (two nodes at the same tick after a perfect
//! update: `A = I`, `Q = 0`, `P(k+1) = Z(k)` singular along `C_t'`) the
//! minimum-norm least-squares solution (SVD pseudo-inverse) is used, which is
//! the correct limit: the smoother gain acts only in the range of `P(k+1)`.

use nalgebra::SMatrix;

use crate::discretise::TickCache;
use crate::kalman::{Gaussian, check, symmetrise};
use crate::threshold::Node;
use crate::{EstimationError, Result};

/// Smooth a run. `nodes[0]` must be the first node after the initial state; the
/// result has one smoothed estimate per node.
pub fn rts_smooth<const NX: usize, const NU: usize>(
    nodes: &[Node<NX>],
    cache: &TickCache<NX, NU>,
) -> Result<Vec<Gaussian<NX>>> {
    rts_smooth_mapped(nodes, cache, |_| None)
}

/// [`rts_smooth`] for a filter that maps its state by a known matrix `M`
/// between two nodes (the hysteresis offset's sign change,
/// [`crate::hysteresis`]): `map(k)` is the `M` applied to node `k − 1`'s
/// posterior before the interval into node `k` (`None`: none), so the
/// transition into node `k` is `A M`. With no map it is [`rts_smooth`], bit
/// for bit.
///
/// # Errors
/// As [`rts_smooth`].
pub fn rts_smooth_mapped<const NX: usize, const NU: usize>(
    nodes: &[Node<NX>],
    cache: &TickCache<NX, NU>,
    map: impl Fn(usize) -> Option<SMatrix<f64, NX, NX>>,
) -> Result<Vec<Gaussian<NX>>> {
    let Some(last) = nodes.last() else {
        return Ok(Vec::new());
    };
    let mut out = vec![last.posterior; nodes.len()];
    for k in (0..nodes.len() - 1).rev() {
        let next = &nodes[k + 1];
        let mut a = cache.get(next.interval_ticks)?.a;
        if let Some(m) = map(k + 1) {
            a *= m;
        }
        out[k] = rts_step(&nodes[k].posterior, &a, &next.prior, &out[k + 1])?;
    }
    Ok(out)
}

/// One backward step of the smoother (eqs. 17–18 corrected): the smoothed
/// estimate at node `k` from its posterior `(x̂_c(k), Z(k))`, the transition
/// `A` of the interval to node `k+1`, node `k+1`'s prior `(x̂_p(k+1), P(k+1))`
/// and its smoothed estimate `(x̂_T(k+1), P_T(k+1))`:
///
/// `J = Z A' P(k+1)⁻¹` ([`smoother_gain`]),
/// `x̂_T(k) = x̂_c(k) + J (x̂_T(k+1) − x̂_p(k+1))`,
/// `P_T(k) = Z + J (P_T(k+1) − P(k+1)) J'`, re-symmetrised.
///
/// Pure: [`rts_smooth`] calls it over a run in memory, and a streamed
/// smoother (`twin estimate`) chunk by chunk, with the same bits.
///
/// # Errors
/// A smoother gain that cannot be computed, or a smoothed estimate that is
/// not finite and positive semi-definite.
pub fn rts_step<const NX: usize>(
    posterior: &Gaussian<NX>,
    a: &SMatrix<f64, NX, NX>,
    next_prior: &Gaussian<NX>,
    next_smoothed: &Gaussian<NX>,
) -> Result<Gaussian<NX>> {
    let z = posterior.p;
    let j = smoother_gain(&z, a, &next_prior.p)?;
    let x = posterior.x + j * (next_smoothed.x - next_prior.x);
    let p = z + j * (next_smoothed.p - next_prior.p) * j.transpose();
    let g = Gaussian {
        x,
        p: symmetrise(&p),
    };
    check(&g, "RTS smoother (eqs. 17-18)")?;
    Ok(g)
}

/// `J = Z A' P⁻¹` by solving `P J' = A Z` (never inverting blindly).
#[inline]
pub fn smoother_gain<const NX: usize>(
    z: &SMatrix<f64, NX, NX>,
    a: &SMatrix<f64, NX, NX>,
    p_next: &SMatrix<f64, NX, NX>,
) -> Result<SMatrix<f64, NX, NX>> {
    // Checked before the factorisations: a non-finite matrix has no gain.
    crate::kalman::check_finite(
        z.iter().chain(a.iter()).chain(p_next.iter()),
        "smoother gain inputs",
    )?;
    let rhs = a * z;
    if let Some(ch) = p_next.cholesky() {
        let jt = ch.solve(&rhs);
        if jt.iter().all(|v| v.is_finite()) {
            return Ok(jt.transpose());
        }
    }
    let eps = 1e-12 * p_next.amax().max(f64::MIN_POSITIVE);
    // Singular P(k+1) is rare (coincident nodes): a dynamic SVD is fine here.
    let pinv = nalgebra::DMatrix::from_column_slice(NX, NX, p_next.as_slice())
        .svd(true, true)
        .pseudo_inverse(eps)
        .map_err(|_| EstimationError::NonFinite {
            what: "smoother gain pseudo-inverse",
        })?;
    let pinv = SMatrix::<f64, NX, NX>::from_column_slice(pinv.as_slice());
    Ok((pinv * rhs).transpose())
}
