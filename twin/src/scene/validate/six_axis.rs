//! `[six_axis]`: the six-axis study's section. Its values are checked
//! whether or not the study is enabled; which axes the stage can drive needs
//! the linearisation and is checked later (`model::six_axis::drive`).

use crate::scene::invalid::Invalid;
use crate::scene::six_axis::SixAxisDrive;
use crate::scene::{ControlKind, PlantKind, Scene};

/// The error on `six_axis.<key>`.
fn bad(key: &str, message: String) -> Result<(), Invalid> {
    Err(Invalid::new(format!("six_axis.{key}"), message))
}

/// `[six_axis]` and its `[[six_axis.drive]]` tables.
pub(super) fn check_six_axis(s: &Scene) -> Result<(), Invalid> {
    check_enabled(s)?;
    check_drives(s)?;
    check_control(s)?;
    check_gyro_frequencies(s)?;
    check_sensors(s)
}

/// An enabled study needs a stage plant with six axes and no `[coupling]`.
fn check_enabled(s: &Scene) -> Result<(), Invalid> {
    let x = &s.six_axis;
    if x.enabled
        && !s
            .stage
            .as_ref()
            .is_some_and(|st| st.plant != PlantKind::Modal)
    {
        return bad(
            "enabled",
            "needs a [stage] table with plant = \"linearised\" or \"rapier\"".into(),
        );
    }
    if x.enabled && s.coupling.is_some() {
        return bad(
            "enabled",
            "cannot be combined with [coupling]: set the stage's asymmetry in [stage]".into(),
        );
    }
    Ok(())
}

/// `[[six_axis.drive]]`: 1..=4 drives, each axis once, amplitude, period
/// and PD gains in range.
fn check_drives(s: &Scene) -> Result<(), Invalid> {
    let x = &s.six_axis;
    if (x.enabled && x.drive.is_empty()) || x.drive.len() > 4 {
        return bad(
            "drive",
            format!(
                "must list 1..=4 [[six_axis.drive]] tables (four leg voltages: at most four patterns; got {})",
                x.drive.len()
            ),
        );
    }
    let mut seen = Vec::new();
    for (i, d) in x.drive.iter().enumerate() {
        if seen.contains(&d.axis) {
            return bad(
                &format!("drive[{i}].axis"),
                format!("axis {:?} is driven twice", d.axis),
            );
        }
        seen.push(d.axis);
        if !(d.amplitude_rad.is_finite() && d.amplitude_rad > 0.0 && d.amplitude_rad < 0.1) {
            return bad(
                &format!("drive[{i}].amplitude_rad"),
                format!("must be in (0, 0.1) rad (got {})", d.amplitude_rad),
            );
        }
        if let Some(n) = d.samples_per_cycle
            && !(4..=100_000).contains(&n)
        {
            return bad(
                &format!("drive[{i}].samples_per_cycle"),
                format!("must be an integer in 4..=100000 (got {n})"),
            );
        }
        for (key, g) in [
            ("kp_v_per_rad", d.kp_v_per_rad),
            ("kd_v_s_per_rad", d.kd_v_s_per_rad),
        ] {
            if let Some(g) = g
                && !(g.is_finite() && g >= 0.0)
            {
                return bad(
                    &format!("drive[{i}].{key}"),
                    format!("must be finite and >= 0 (got {g})"),
                );
            }
        }
    }
    Ok(())
}

/// `six_axis.control`: no ILC, and no PD together with the gyro calibration.
fn check_control(s: &Scene) -> Result<(), Invalid> {
    let x = &s.six_axis;
    match x.control {
        Some(ControlKind::Ilc) => bad(
            "control",
            "\"ilc\" is not implemented for the six-axis study; allowed: \"none\", \"pd\"".into(),
        ),
        Some(ControlKind::Pd) if x.enabled && s.gyro.enabled => bad(
            "control",
            "\"pd\" cannot be combined with [gyro] enabled (the calibration needs one recording shared by every update model; closed loop gives one per model)".into(),
        ),
        _ => Ok(()),
    }
}

/// The gyro calibration regresses on the driven rotation rates: at one
/// frequency (and the same feedforward phase) they are collinear.
fn check_gyro_frequencies(s: &Scene) -> Result<(), Invalid> {
    let x = &s.six_axis;
    if !(x.enabled && s.gyro.enabled) {
        return Ok(());
    }
    let ns = |d: &SixAxisDrive| d.samples_per_cycle.unwrap_or(s.reference.samples_per_cycle);
    let rot: Vec<(usize, &SixAxisDrive)> = x
        .drive
        .iter()
        .enumerate()
        .filter(|(_, d)| d.axis.index() >= 3)
        .collect();
    for (k, (i, d)) in rot.iter().enumerate() {
        if let Some((i0, _)) = rot[..k].iter().find(|(_, e)| ns(e) == ns(d)) {
            return bad(
                &format!("drive[{i}].samples_per_cycle"),
                format!(
                    "with [gyro] enabled the driven rotation axes need distinct frequencies (drive[{i0}] also has {} samples per cycle): at one frequency their rates are collinear and the cross-axis terms cannot be separated",
                    ns(d)
                ),
            );
        }
    }
    Ok(())
}

/// Every axis's sensors: threshold fractions, analog gain error, and the
/// scale floor of undriven axes.
fn check_sensors(s: &Scene) -> Result<(), Invalid> {
    let x = &s.six_axis;
    if x.threshold_fractions.len() > 8 {
        return bad("threshold_fractions", "at most 8 levels".into());
    }
    for (i, f) in x.threshold_fractions.iter().enumerate() {
        if !(f.is_finite() && *f > 0.0 && *f < 1.0) {
            return bad(
                "threshold_fractions",
                format!("fraction {i} = {f} must be in (0, 1)"),
            );
        }
        if x.threshold_fractions[..i].contains(f) {
            return bad("threshold_fractions", format!("fraction {f} is repeated"));
        }
    }
    if !(x.analog_gain_error.is_finite() && x.analog_gain_error > -1.0) {
        return bad(
            "analog_gain_error",
            format!("must be finite and > -1 (got {})", x.analog_gain_error),
        );
    }
    if !(x.undriven_floor_fraction.is_finite()
        && x.undriven_floor_fraction > 0.0
        && x.undriven_floor_fraction <= 1.0)
    {
        return bad(
            "undriven_floor_fraction",
            format!("must be in (0, 1] (got {})", x.undriven_floor_fraction),
        );
    }
    Ok(())
}
