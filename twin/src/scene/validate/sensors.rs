//! The sensors: `[thresholds]` (levels, update models, the capacitive
//! electrodes) and `[gyro]`.

use std::collections::BTreeSet;

use crate::scene::invalid::{Invalid, check, non_negative, positive};
use crate::scene::{GyroOutput, Scene, ThresholdSensor, UpdateModel};

/// `[thresholds]`: levels inside the reference's range (checked before),
/// the update models, and `[thresholds.capacitive]`.
pub(super) fn check_thresholds(s: &Scene) -> Result<(), Invalid> {
    let r = &s.reference;
    let th = &s.thresholds;
    let mut seen = BTreeSet::new();
    for (i, &y0) in th.levels_rad.iter().enumerate() {
        check(
            y0.is_finite() && y0 > r.min_rad && y0 < r.max_rad,
            "thresholds.levels_rad",
            || {
                format!(
                    "level {i} = {y0} rad is outside the motion range ({}, {}) rad of the reference: it would never be crossed",
                    r.min_rad, r.max_rad
                )
            },
        )?;
        check(seen.insert(y0.to_bits()), "thresholds.levels_rad", || {
            format!("level {y0} rad is repeated")
        })?;
    }
    check(
        !th.updates.is_empty() || th.levels_rad.is_empty(),
        "thresholds.updates",
        || "must list at least one of \"perfect\", \"timing_aware\" when levels are given".into(),
    )?;
    let mut seen_updates = BTreeSet::new();
    for u in &th.updates {
        check(*u != UpdateModel::None, "thresholds.updates", || {
            "\"none\" is not a threshold update: list \"perfect\" and/or \"timing_aware\" (the run without thresholds is always included)".into()
        })?;
        check(seen_updates.insert(*u), "thresholds.updates", || {
            format!("update {u:?} is repeated")
        })?;
    }
    check_capacitive(s)
}

/// The fault-injection keys of `[thresholds.capacitive]` and its event gate.
fn check_faults(s: &Scene) -> Result<(), Invalid> {
    let c = &s.thresholds.capacitive;
    for (v, key) in [
        (
            c.fault_drop_fraction,
            "thresholds.capacitive.fault_drop_fraction",
        ),
        (
            c.fault_double_fraction,
            "thresholds.capacitive.fault_double_fraction",
        ),
    ] {
        check((0.0..=1.0).contains(&v), key, || {
            format!("must be in [0, 1] (got {v})")
        })?;
    }
    check(
        c.fault_drop_fraction + c.fault_double_fraction <= 1.0,
        "thresholds.capacitive.fault_double_fraction",
        || "fault_drop_fraction + fault_double_fraction must be <= 1".into(),
    )?;
    let per_tick = c.fault_spurious_per_s * s.timing.tick_s();
    check(
        (0.0..=1.0).contains(&per_tick),
        "thresholds.capacitive.fault_spurious_per_s",
        || {
            format!(
                "must be >= 0 and at most one per tick, 1/T_t = {} /s (got {})",
                1.0 / s.timing.tick_s(),
                c.fault_spurious_per_s
            )
        },
    )?;
    check(
        c.event_gate_nis.is_finite() && c.event_gate_nis >= 0.0,
        "thresholds.capacitive.event_gate_nis",
        || format!("must be finite and >= 0 (0: off; got {})", c.event_gate_nis),
    )
}

/// `[thresholds.capacitive]`.
fn check_capacitive(s: &Scene) -> Result<(), Invalid> {
    check_faults(s)?;
    let c = &s.thresholds.capacitive;
    positive(c.readout_snr, "thresholds.capacitive.readout_snr")?;
    check(
        c.late_horizon_periods >= 1,
        "thresholds.capacitive.late_horizon_periods",
        || "must be >= 1".into(),
    )?;
    check(
        c.sector_count >= 1,
        "thresholds.capacitive.sector_count",
        || "must be >= 1".into(),
    )?;
    check(
        matches!(c.peak_fit_degree, 2 | 3 | 5),
        "thresholds.capacitive.peak_fit_degree",
        || format!("must be 2, 3 or 5 (got {})", c.peak_fit_degree),
    )?;
    positive(c.sector_width_rad, "thresholds.capacitive.sector_width_rad")?;
    positive(c.inner_radius_m, "thresholds.capacitive.inner_radius_m")?;
    check(
        c.outer_radius_m.is_finite() && c.outer_radius_m > c.inner_radius_m,
        "thresholds.capacitive.outer_radius_m",
        || {
            format!(
                "must be finite and > inner_radius_m = {} (got {})",
                c.inner_radius_m, c.outer_radius_m
            )
        },
    )?;
    positive(c.gap_m, "thresholds.capacitive.gap_m")
}

/// `[gyro]`.
pub(super) fn check_gyro(s: &Scene) -> Result<(), Invalid> {
    let g = &s.gyro;
    check(
        g.scale_v_per_rad_s.is_finite() && g.scale_v_per_rad_s != 0.0,
        "gyro.scale_v_per_rad_s",
        || "must be finite and non-zero".into(),
    )?;
    check(g.bias_v.is_finite(), "gyro.bias_v", || {
        "must be finite".into()
    })?;
    non_negative(
        g.noise_density_v_per_sqrt_hz,
        "gyro.noise_density_v_per_sqrt_hz",
    )?;
    check(
        g.bandwidth_hz > 0.0 && !g.bandwidth_hz.is_nan(),
        "gyro.bandwidth_hz",
        || {
            format!(
                "must be > 0, or inf for no low-pass (ideal anti-aliasing at Nyquist) (got {})",
                g.bandwidth_hz
            )
        },
    )?;
    positive(g.sample_rate_hz, "gyro.sample_rate_hz")?;
    check(
        g.clock_ppm.is_finite() && g.clock_ppm.abs() < 1e5,
        "gyro.clock_ppm",
        || "must be finite with |ppm| < 100000".into(),
    )?;
    for (i, row) in g.cross_axis.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            check(
                v.is_finite() && v.abs() < 0.5 && (i != j || v == 0.0),
                "gyro.cross_axis",
                || {
                    format!(
                        "entry [{i}][{j}] = {v}: must be finite with |S| < 0.5, and 0 on the diagonal (the scale is gyro.scale_v_per_rad_s)"
                    )
                },
            )?;
        }
    }
    check(
        g.misalignment_rad
            .iter()
            .all(|m| m.is_finite() && m.abs() < 0.5),
        "gyro.misalignment_rad",
        || {
            format!(
                "must be finite with |m| < 0.5 rad (got {:?})",
                g.misalignment_rad
            )
        },
    )
}

/// `[calibration]`.
pub(super) fn check_calibration(s: &Scene) -> Result<(), Invalid> {
    let c = &s.calibration;
    non_negative(
        c.bias_walk_v_per_sqrt_s,
        "calibration.bias_walk_v_per_sqrt_s",
    )?;
    let period_s = s.timing.sample_period_s * f64::from(s.reference.samples_per_cycle);
    let run_s = f64::from(s.metrics.cycles) * period_s;
    for (i, &r) in c.record_s.iter().enumerate() {
        check(
            r.is_finite() && r > 0.0 && r <= run_s,
            "calibration.record_s",
            || {
                format!(
                    "entry {i} = {r}: must be > 0 and at most the run's {run_s} s (metrics.cycles = {} drive periods of {period_s} s); raise metrics.cycles for longer records",
                    s.metrics.cycles
                )
            },
        )?;
    }
    check(
        !(s.six_axis.enabled && s.gyro.enabled && s.gyro.output == GyroOutput::Integrating),
        "gyro.output",
        || {
            "the six-axis study's three-axis calibration regresses point samples at their own times: set gyro.output = \"point\" (\"integrating\" is for the one-axis calibration)".into()
        },
    )?;
    check(
        c.threshold_clock_ppm.is_finite() && c.threshold_clock_ppm.abs() < 1e5,
        "calibration.threshold_clock_ppm",
        || {
            format!(
                "must be finite with |ppm| < 100000 (got {})",
                c.threshold_clock_ppm
            )
        },
    )?;
    check(
        c.threshold_clock_ppm == 0.0 || s.thresholds.sensor == ThresholdSensor::Ideal,
        "calibration.threshold_clock_ppm",
        || {
            "needs thresholds.sensor = \"ideal\" (a capacitive event's time comes from its own peak detector)".into()
        },
    )?;
    check(
        c.record_s.windows(2).all(|w| w[0] < w[1]),
        "calibration.record_s",
        || format!("must increase strictly (got {:?})", c.record_s),
    )
}
