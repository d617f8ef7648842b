//! `[stage]` against `[timing]`, and the `[coupling]` sweep over stage
//! variants (the `[stage]` table's own ranges are `scene::stage::check_section`).

use crate::scene::invalid::{Invalid, check};
use crate::scene::stage::{check_section, steps_per_tick, with_knob};
use crate::scene::{PlantKind, Scene};

/// `[stage]`, if present: its ranges, and with the rapier plant a fast-clock
/// tick that is a whole number of rapier steps.
pub(super) fn check_stage(s: &Scene) -> Result<(), Invalid> {
    let Some(st) = &s.stage else {
        return Ok(());
    };
    check_section(st)?;
    if st.plant == PlantKind::Rapier {
        let tick_s = s.timing.tick_s();
        check(
            steps_per_tick(tick_s, st.rapier.step_s).is_some(),
            "stage.rapier.step_s",
            || {
                format!(
                    "with plant = \"rapier\" the fast-clock tick T_t = timing.sample_period_s / timing.ticks_per_sample = {tick_s:e} s must be a whole number of rapier steps (got step_s = {:e} s): e.g. sample_period_s = 1e-4 with ticks_per_sample = 10 and step_s = 1e-5",
                    st.rapier.step_s
                )
            },
        )?;
    }
    Ok(())
}

/// `[coupling]`, if present: a stage plant with other axes, and every swept
/// value giving a valid `[stage]`.
pub(super) fn check_coupling(s: &Scene) -> Result<(), Invalid> {
    let Some(c) = &s.coupling else {
        return Ok(());
    };
    check(s.stage.is_some(), "coupling", || {
        "needs a [stage] table".into()
    })?;
    check(
        s.stage
            .as_ref()
            .is_some_and(|st| st.plant != PlantKind::Modal),
        "coupling",
        || {
            "needs stage.plant = \"linearised\" or \"rapier\" (the modal plant has no other axes)"
                .into()
        },
    )?;
    check(
        !c.values.is_empty() && c.values.len() <= 64,
        "coupling.values",
        || "must list 1..=64 values".into(),
    )?;
    for (i, &v) in c.values.iter().enumerate() {
        check(v.is_finite(), "coupling.values", || {
            format!("value {i} = {v} must be finite")
        })?;
        if let Some(st) = &s.stage {
            check_section(&with_knob(st, c.knob, v)).map_err(|e| {
                Invalid::new("coupling.values", format!("value {i} = {v}: {}", e.message))
            })?;
        }
    }
    Ok(())
}
