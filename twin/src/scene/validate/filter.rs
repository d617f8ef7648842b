//! `[filter]`: the Kalman filter's noise, initial covariance, model errors
//! and the optional analog gain and offset states.

use crate::scene::Scene;
use crate::scene::invalid::{Invalid, check, non_negative, positive};

/// `[filter]`; the analog gain estimate needs two levels in `[thresholds]`.
pub(super) fn check_filter(s: &Scene) -> Result<(), Invalid> {
    let f = &s.filter;
    positive(f.input_noise_fraction, "filter.input_noise_fraction")?;
    positive(
        f.initial_angle_std_fraction,
        "filter.initial_angle_std_fraction",
    )?;
    positive(
        f.initial_rate_std_fraction,
        "filter.initial_rate_std_fraction",
    )?;
    for (key, v) in [
        (
            "filter.model_freq_error_fraction",
            f.model_freq_error_fraction,
        ),
        (
            "filter.model_damping_error_fraction",
            f.model_damping_error_fraction,
        ),
        (
            "filter.model_gain_error_fraction",
            f.model_gain_error_fraction,
        ),
    ] {
        check(v.is_finite() && v > -0.5 && v < 0.5, key, || {
            format!("must be in (-0.5, 0.5) (got {v})")
        })?;
    }
    if let Some(fc) = f.lowpass_hz {
        positive(fc, "filter.lowpass_hz")?;
    }
    positive(f.initial_gain_std, "filter.initial_gain_std")?;
    positive(
        f.initial_offset_std_fraction,
        "filter.initial_offset_std_fraction",
    )?;
    non_negative(f.gain_walk_psd_per_s, "filter.gain_walk_psd_per_s")?;
    non_negative(
        f.offset_walk_psd_rad2_per_s,
        "filter.offset_walk_psd_rad2_per_s",
    )?;
    for (key, v) in [
        (
            "filter.initial_angle_error_fraction",
            f.initial_angle_error_fraction,
        ),
        (
            "filter.initial_rate_error_fraction",
            f.initial_rate_error_fraction,
        ),
    ] {
        check(v.is_finite() && v.abs() <= 10.0, key, || {
            format!("must be finite and in [-10, 10] (got {v})")
        })?;
    }
    positive(f.analog_noise_scale, "filter.analog_noise_scale")?;
    non_negative(
        f.input_bias_walk_psd_v2_per_s,
        "filter.input_bias_walk_psd_v2_per_s",
    )?;
    positive(
        f.initial_input_bias_std_fraction,
        "filter.initial_input_bias_std_fraction",
    )?;
    non_negative(
        f.hysteresis_walk_psd_v2_per_s,
        "filter.hysteresis_walk_psd_v2_per_s",
    )?;
    positive(
        f.initial_hysteresis_std_fraction,
        "filter.initial_hysteresis_std_fraction",
    )?;
    let levels = s.thresholds.levels_rad.len();
    check(
        !f.estimate_analog_gain || levels >= 2,
        "filter.estimate_analog_gain",
        || {
            format!(
                "needs at least two threshold levels in thresholds.levels_rad (got {levels}): one level pins the angle at one value only, so the analog gain and offset cannot be told apart",
            )
        },
    )
}

/// `[fault]` (testing `twin check` only): the smoother gain scale in (0, 10].
pub(super) fn check_fault(s: &Scene) -> Result<(), Invalid> {
    let g = s.fault.smoother_gain_scale;
    check(
        g.is_finite() && g > 0.0 && g <= 10.0,
        "fault.smoother_gain_scale",
        || format!("must be in (0, 10] (got {g})"),
    )
}
