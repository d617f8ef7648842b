//! `[stage]`: the stage section's translation into the mechanics crate's
//! parameters, its range checks, and its coupling-sweep variants.

use twin_mechanics::MechanicsError;
use twin_mechanics::stage::StageParams;

use crate::scene::invalid::Invalid;
use crate::scene::{CouplingKnob, StagePreset, StageSection};

/// The stage parameters of a `[stage]` table.
pub fn stage_params(st: &StageSection) -> StageParams {
    let mut p = match st.preset {
        StagePreset::PaperSimulation => StageParams::paper_simulation(),
        StagePreset::Prototype => StageParams::prototype(),
    };
    if let Some(z) = st.damping_ratio_rx {
        p.damping_ratio_rx = z;
    }
    if let Some(n) = st.segments_per_beam {
        p.segments_per_beam = n;
    }
    p.asymmetry.leg_stiffness_scale = st.leg_stiffness_scale;
    p.asymmetry.com_offset_m = st.com_offset_m;
    p.asymmetry.leg_misalignment_rad = st.leg_misalignment_rad;
    p
}

/// Rapier steps per fast-clock tick `tick_s / step_s` if it is a whole
/// number (to 1e-9), else `None`.
pub fn steps_per_tick(tick_s: f64, step_s: f64) -> Option<u32> {
    let r = tick_s / step_s;
    let n = r.round();
    ((r - n).abs() <= 1e-9 * n.max(1.0) && n >= 1.0 && n <= f64::from(u32::MAX)).then_some(n as u32)
}

/// A stage variant with one asymmetry knob set to `value`.
pub fn with_knob(st: &StageSection, knob: CouplingKnob, value: f64) -> StageSection {
    let mut v = st.clone();
    match knob {
        CouplingKnob::LegStiffnessScale => v.leg_stiffness_scale[0] = value,
        CouplingKnob::ComOffsetXM => v.com_offset_m[0] = value,
        CouplingKnob::ComOffsetZM => v.com_offset_m[2] = value,
        CouplingKnob::LegMisalignmentRad => v.leg_misalignment_rad[0] = value,
    }
    v
}

/// Checks a `[stage]` table.
///
/// # Errors
/// The first bad value, on its `stage.…` key.
pub fn check_section(st: &StageSection) -> Result<(), Invalid> {
    let bad = |key: &str, message: String| Err(Invalid::new(format!("stage.{key}"), message));
    let p = stage_params(st);
    if let Err(MechanicsError::InvalidParameter {
        name,
        value,
        requirement,
    }) = p.validate()
    {
        let key = match name {
            "asymmetry.leg_stiffness_scale" => "leg_stiffness_scale",
            "asymmetry.com_offset_m" => "com_offset_m",
            "asymmetry.leg_misalignment_rad" => "leg_misalignment_rad",
            other => other,
        };
        return bad(key, format!("must be {requirement} (got {value})"));
    }
    let r = &st.rapier;
    if !(r.step_s.is_finite() && r.step_s > 0.0 && r.step_s <= 1e-3) {
        return bad(
            "rapier.step_s",
            format!("must be in (0, 1e-3] s (got {})", r.step_s),
        );
    }
    if !(1..=64).contains(&r.substeps) {
        return bad(
            "rapier.substeps",
            format!("must be an integer in 1..=64 (got {})", r.substeps),
        );
    }
    if !(1..=256).contains(&r.pgs_iterations) {
        return bad(
            "rapier.pgs_iterations",
            format!("must be an integer in 1..=256 (got {})", r.pgs_iterations),
        );
    }
    if !(st.modes_cycles.is_finite() && st.modes_cycles >= 3.0 && st.modes_cycles <= 1000.0) {
        return bad(
            "modes_cycles",
            format!("must be in [3, 1000] (got {})", st.modes_cycles),
        );
    }
    Ok(())
}
