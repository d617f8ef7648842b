//! The `[coupling]` sweep: the scene's cases re-run on stage variants with
//! one knob changed, reporting the driven axis's accuracy and the
//! cross-axis motion of each.

use crate::model::derived::Derived;
use crate::scene::stage::with_knob;
use crate::scene::{CouplingSection, Scene, StageSection};
use crate::study::error::StudyError;
use crate::study::estimator::Estimator;
use crate::study::runner::{RunOptions, run_cases};
use crate::study::summary::CouplingRow;

/// Axis index of rx, the driven axis, in `[x, y, z, rx, ry, rz]`.
const RX: usize = 3;

/// The sweep of `c` over the stage `st` of `s`: one row per knob value.
pub fn sweep(
    s: &Scene,
    st: &StageSection,
    c: &CouplingSection,
    opts: &RunOptions,
) -> Result<Vec<CouplingRow>, StudyError> {
    c.values
        .iter()
        .map(|&value| variant_row(s, st, c, value, opts))
        .collect()
}

/// The row of one knob value: the first case's primary-update filter row
/// of the stage variant.
fn variant_row(
    s: &Scene,
    st: &StageSection,
    c: &CouplingSection,
    value: f64,
    opts: &RunOptions,
) -> Result<CouplingRow, StudyError> {
    let variant = Scene {
        stage: Some(with_knob(st, c.knob, value)),
        coupling: None,
        ..s.clone()
    };
    let dv = Derived::new(&variant).map_err(|source| StudyError::CouplingVariant {
        knob: c.knob,
        value,
        source,
    })?;
    let r = run_cases(&variant, &dv, opts)?;
    let primary = variant.primary_update();
    let row = r
        .summary
        .rows
        .iter()
        .find(|row| row.update == primary && row.estimator == Estimator::Filter)
        .ok_or(StudyError::CouplingRow)?;
    let amp = row.cross_axis_amplitude_rad.unwrap_or([f64::NAN; 6]);
    let off = amp
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != RX)
        .fold(0.0_f64, |m, (_, a)| m.max(*a));
    let (fn_hz, zeta) = dv.identified.as_ref().map_or((f64::NAN, f64::NAN), |i| {
        (i.natural_freq_hz, i.damping_ratio)
    });
    Ok(CouplingRow {
        knob: c.knob,
        value,
        case: row.case.clone(),
        update: row.update,
        estimator: row.estimator,
        best_ppm: row.best_ppm,
        heldout_best_ppm: row.heldout_best_ppm,
        cross_axis_amplitude_rad: amp,
        cross_axis_ratio: off / amp[RX],
        identified_hz: fn_hz,
        identified_zeta: zeta,
    })
}
