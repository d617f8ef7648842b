//! The one injected fault that needs its own code path (`[fault]`, for
//! testing `twin check`, docs/regression.md): the RTS smoother with every
//! gain `J` scaled. With scale 1 [`smooth`] is [`rts_smooth`] itself, so a
//! scene without `[fault]` runs the science path unchanged, bit for bit.

use nalgebra::SMatrix;
use twin_estimation::EstimationError;
use twin_estimation::discretise::TickCache;
use twin_estimation::kalman::{Gaussian, symmetrise};
use twin_estimation::smoother::{rts_smooth, rts_smooth_mapped, smoother_gain};
use twin_estimation::threshold::Node;

/// The RTS smoother of `nodes` (eqs. 17–18 corrected) with every gain
/// multiplied by `gain_scale` (exactly [`rts_smooth`] when it is 1).
///
/// # Errors
/// A smoother gain that cannot be computed.
pub fn smooth<const NX: usize, const NU: usize>(
    nodes: &[Node<NX>],
    cache: &TickCache<NX, NU>,
    gain_scale: f64,
) -> Result<Vec<Gaussian<NX>>, EstimationError> {
    if gain_scale == 1.0 {
        return rts_smooth(nodes, cache);
    }
    smooth_mapped(nodes, cache, gain_scale, |_| None)
}

/// [`smooth`] through the state maps of
/// [`twin_estimation::smoother::rts_smooth_mapped`] (the hysteresis
/// filter's sign changes): exactly `rts_smooth_mapped` when `gain_scale` is 1.
///
/// # Errors
/// A smoother gain that cannot be computed.
pub fn smooth_mapped<const NX: usize, const NU: usize>(
    nodes: &[Node<NX>],
    cache: &TickCache<NX, NU>,
    gain_scale: f64,
    map: impl Fn(usize) -> Option<SMatrix<f64, NX, NX>>,
) -> Result<Vec<Gaussian<NX>>, EstimationError> {
    if gain_scale == 1.0 {
        return rts_smooth_mapped(nodes, cache, map);
    }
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
        let z = nodes[k].posterior.p;
        let j = smoother_gain(&z, &a, &next.prior.p)? * gain_scale;
        let x = nodes[k].posterior.x + j * (out[k + 1].x - next.prior.x);
        let p = z + j * (out[k + 1].p - next.prior.p) * j.transpose();
        out[k] = Gaussian {
            x,
            p: symmetrise(&p),
        };
    }
    Ok(out)
}
