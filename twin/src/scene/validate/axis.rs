//! The one axis and its signals: the scene's own keys, `[timing]`,
//! `[plant]`, `[reference]`, `[disturbance]` and `[analog]`.

use crate::scene::Scene;
use crate::scene::invalid::{Invalid, check, fraction, non_negative, positive};

/// `name`, `seeds` and `record.motion_scale`.
pub(super) fn check_document(s: &Scene) -> Result<(), Invalid> {
    check(!s.name.trim().is_empty(), "name", || {
        "must not be empty".into()
    })?;
    check(s.seeds >= 1, "seeds", || "must be >= 1".into())?;
    positive(s.record.motion_scale, "record.motion_scale")
}

/// `[timing]`.
pub(super) fn check_timing(s: &Scene) -> Result<(), Invalid> {
    let t = &s.timing;
    positive(t.sample_period_s, "timing.sample_period_s")?;
    check(
        (1..=100_000).contains(&t.ticks_per_sample),
        "timing.ticks_per_sample",
        || {
            format!(
                "must be an integer in 1..=100000 (got {})",
                t.ticks_per_sample
            )
        },
    )
}

/// `[plant]`, including its frequency against the slow Nyquist frequency of
/// `[timing]` (checked before).
pub(super) fn check_plant(s: &Scene) -> Result<(), Invalid> {
    let p = &s.plant;
    positive(p.natural_freq_hz, "plant.natural_freq_hz")?;
    check(
        p.damping_ratio.is_finite() && p.damping_ratio > 0.0 && p.damping_ratio < 1.0,
        "plant.damping_ratio",
        || {
            format!(
                "must be in (0, 1): the axis is underdamped (got {})",
                p.damping_ratio
            )
        },
    )?;
    check(
        p.gain_rad_per_v.is_finite() && p.gain_rad_per_v != 0.0,
        "plant.gain_rad_per_v",
        || format!("must be finite and non-zero (got {})", p.gain_rad_per_v),
    )?;
    fraction(p.hysteresis_fraction, "plant.hysteresis_fraction")?;
    let nyquist_hz = 0.5 / s.timing.sample_period_s;
    check(
        p.natural_freq_hz < nyquist_hz,
        "plant.natural_freq_hz",
        || {
            format!(
                "must be below the slow Nyquist frequency {nyquist_hz} Hz (got {})",
                p.natural_freq_hz
            )
        },
    )
}

/// `[reference]`.
pub(super) fn check_reference(s: &Scene) -> Result<(), Invalid> {
    let r = &s.reference;
    check(r.min_rad.is_finite(), "reference.min_rad", || {
        "must be finite".into()
    })?;
    check(
        r.max_rad.is_finite() && r.max_rad > r.min_rad,
        "reference.max_rad",
        || {
            format!(
                "must be finite and > reference.min_rad = {} (got {})",
                r.min_rad, r.max_rad
            )
        },
    )?;
    check(
        (r.max_rad - r.min_rad).is_finite(),
        "reference.max_rad",
        || "the range max_rad - min_rad must be finite".into(),
    )?;
    check(
        (4..=100_000).contains(&r.samples_per_cycle),
        "reference.samples_per_cycle",
        || {
            format!(
                "must be an integer in 4..=100000 (got {})",
                r.samples_per_cycle
            )
        },
    )
}

/// `[disturbance]`.
pub(super) fn check_disturbance(s: &Scene) -> Result<(), Invalid> {
    let d = &s.disturbance;
    fraction(d.random_fraction, "disturbance.random_fraction")?;
    fraction(d.periodic_fraction, "disturbance.periodic_fraction")?;
    check(
        d.periodic_tones >= 1 || d.periodic_fraction == 0.0,
        "disturbance.periodic_tones",
        || "must be >= 1 when disturbance.periodic_fraction > 0".into(),
    )?;
    let [lo, hi] = d.periodic_band_hz;
    check(
        lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo,
        "disturbance.periodic_band_hz",
        || format!("must be [low, high] with 0 < low < high (got [{lo}, {hi}])"),
    )
}

/// `[analog]`.
pub(super) fn check_analog(s: &Scene) -> Result<(), Invalid> {
    non_negative(s.analog.noise_fraction, "analog.noise_fraction")?;
    check(
        s.analog.noise_fraction > 0.0,
        "analog.noise_fraction",
        || "must be > 0: the Kalman filter needs R > 0".into(),
    )
}
