//! One axis of the stage identified from the twin: a tap free decay for
//! `f_n, ζ` and a settled 1 V step along its drive pattern for the gain.

use serde::Serialize;
use twin_mechanics::stage::modes::AXIS_NAMES;

use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::axis_scale;
use crate::model::stage::{StageModel, record_axis, tail_mean};

/// One axis identified from the twin.
#[derive(Debug, Clone, Serialize)]
pub struct AxisIdentified {
    /// Natural frequency from the free decay [Hz].
    pub natural_freq_hz: f64,
    /// Its jackknife standard deviation [Hz].
    pub natural_freq_std_hz: f64,
    /// Damping ratio from the free decay.
    pub damping_ratio: f64,
    /// Its jackknife standard deviation.
    pub damping_ratio_std: f64,
    /// Static gain from a settled 1 V step along the axis's pattern
    /// [axis units/V] (`None`: undriven axis, not measured).
    pub gain_rad_per_v: Option<f64>,
    /// The decay's sample interval [s].
    pub decay_dt_s: f64,
    /// Decay samples fitted.
    pub decay_samples: usize,
}

/// Identifies axis `j` of `model` from the twin: a tap (platform velocity
/// along axis `j` only, legs on their static shapes) recorded at a rate of at
/// least 20 samples per period of the linearisation's mode `f_lin` (a
/// multiple of the tick, at most the slow sample period) until the envelope
/// has fallen by 1e3 (or 200 periods), fitted with
/// `twin_estimation::identify::free_decay`; for a driven axis then a 1 V step
/// along `pattern`, held for 12 time constants, its gain the mean of the last
/// 20 % of axis `j`'s displacement. No noise (a lab averages it out).
///
/// # Errors
/// A plant that cannot be built or a fit that fails.
pub fn identify_axis(
    model: &StageModel,
    j: usize,
    pattern: Option<&[f64; 4]>,
    ticks_per_sample: u64,
    amplitude_rad: f64,
    f_lin_hz: f64,
    zeta_lin: f64,
) -> Result<AxisIdentified, SixAxisError> {
    let scale = axis_scale(model)[j];
    let tick_s = model.tick_s;
    let per_sample = ((1.0 / (20.0 * f_lin_hz * tick_s)).floor() as u64).clamp(1, ticks_per_sample);
    let dt = per_sample as f64 * tick_s;
    let w_lin = std::f64::consts::TAU * f_lin_hz;
    let decay_s = (1e3_f64.ln() / (zeta_lin.max(1e-4) * w_lin)).min(200.0 / f_lin_hz);
    let samples = ((decay_s / dt).ceil() as usize + 1).max(200);
    let mut rate0 = [0.0; 6];
    rate0[j] = amplitude_rad.abs().max(1e-6) * w_lin / scale;
    let y = record_axis(
        model,
        Some(&rate0),
        &[0.0; 4],
        j,
        scale,
        samples,
        per_sample,
    )?;
    let fit =
        twin_estimation::identify::free_decay(&y, dt).map_err(|source| SixAxisError::Identify {
            axis: AXIS_NAMES[j],
            source,
        })?;
    let (fn_hz, zeta) = (fit.natural_freq_hz.value, fit.damping_ratio.value);
    if !(fn_hz.is_finite() && fn_hz > 0.0 && zeta.is_finite() && zeta > 0.0 && zeta < 1.0) {
        return Err(SixAxisError::BadFit {
            axis: AXIS_NAMES[j],
            natural_freq_hz: fn_hz,
            damping_ratio: zeta,
        });
    }
    let gain = match pattern {
        None => None,
        Some(u) => {
            let settle_s = 12.0 / (zeta * std::f64::consts::TAU * fn_hz);
            let ts = ticks_per_sample as f64 * tick_s;
            let count = (settle_s / ts).ceil() as usize + 1;
            let ys = record_axis(model, None, u, j, scale, count, ticks_per_sample)?;
            Some(tail_mean(&ys))
        }
    };
    Ok(AxisIdentified {
        natural_freq_hz: fn_hz,
        natural_freq_std_hz: fit.natural_freq_hz.std,
        damping_ratio: zeta,
        damping_ratio_std: fit.damping_ratio.std,
        gain_rad_per_v: gain,
        decay_dt_s: dt,
        decay_samples: y.len(),
    })
}
