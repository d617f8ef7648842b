//! `twin modes`: the stage's six modes from the linearisation's
//! eigen-analysis next to the same measured from free decays of the full
//! rapier simulation, the solver's numerical damping, and the 6×6 axis
//! participation table.

use serde::Serialize;
use twin_mechanics::stage::modes::{AXIS_NAMES, participation_table};
use twin_mechanics::stage::{Linearisation, modal_analysis, modal_table};

use crate::model::stage::{StageError, rapier_config};
use crate::scene::Scene;
use crate::scene::stage::stage_params;

/// One mode of the report.
#[derive(Debug, Clone, Serialize)]
pub struct ModeRow {
    /// Axis the mode is assigned to (`"x"`, `"y"`, `"z"`, `"rx"`, `"ry"`, `"rz"`).
    pub axis: &'static str,
    /// Linearisation: natural frequency [Hz].
    pub linear_hz: f64,
    /// Linearisation: damping ratio.
    pub linear_zeta: f64,
    /// Rapier free decay: natural frequency [Hz].
    pub sim_hz: f64,
    /// Rapier free decay: damping ratio (physical + residual numerical).
    pub sim_zeta: f64,
    /// Rapier free decay with physical damping and its compensation both
    /// off: the solver's numerical damping ratio alone, uncompensated
    /// (≈ ω·h/2 for h = step / substeps).
    pub numerical_zeta: f64,
    /// `sim_zeta − linear_zeta`: the numerical damping left in the
    /// scene's configuration (after compensation, when it is on).
    pub residual_numerical_zeta: f64,
}

/// The report of `twin modes`.
#[derive(Debug, Clone, Serialize)]
pub struct ModesReport {
    /// One row per axis, in the order x, y, z, rx, ry, rz.
    pub modes: Vec<ModeRow>,
    /// Row = mode (by assigned axis), column = axis: share of the mode's
    /// diagonal kinetic energy (rows sum to 1).
    pub participation: [[f64; 6]; 6],
}

/// Computes the report of the scene's `[stage]` (defaults if absent).
///
/// # Errors
/// [`StageError`] if the stage cannot be built, linearised or decayed.
pub fn modes(s: &Scene) -> Result<ModesReport, StageError> {
    let st = s.stage.clone().unwrap_or_default();
    let params = stage_params(&st);
    let config = rapier_config(&st.rapier, 1);
    let lin = Linearisation::new(&params, &config)?;
    let m = modal_analysis(&lin)?;
    let rows = modal_table(&params, &config, &lin, st.modes_cycles)?;
    Ok(ModesReport {
        modes: rows
            .iter()
            .map(|r| ModeRow {
                axis: AXIS_NAMES[r.axis.min(5)],
                linear_hz: r.linear_hz,
                linear_zeta: r.linear_zeta,
                sim_hz: r.sim_hz,
                sim_zeta: r.sim_zeta,
                numerical_zeta: r.numerical_zeta,
                residual_numerical_zeta: r.residual_numerical_zeta,
            })
            .collect(),
        participation: participation_table(&m),
    })
}

/// The report as text tables.
pub fn table(r: &ModesReport) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{:>4} {:>11} {:>11} {:>11} {:>11} {:>14} {:>15} {:>10}",
        "axis",
        "linear_hz",
        "linear_zeta",
        "sim_hz",
        "sim_zeta",
        "numerical_zeta",
        "residual_zeta",
        "sim/lin-1"
    );
    for m in &r.modes {
        let _ = writeln!(
            t,
            "{:>4} {:>11.3} {:>11.5} {:>11.3} {:>11.5} {:>14.5} {:>+15.2e} {:>+10.2e}",
            m.axis,
            m.linear_hz,
            m.linear_zeta,
            m.sim_hz,
            m.sim_zeta,
            m.numerical_zeta,
            m.residual_numerical_zeta,
            m.sim_hz / m.linear_hz - 1.0
        );
    }
    let _ = writeln!(t, "participation (row = mode, column = axis):");
    let _ = writeln!(
        t,
        "{:>4} {}",
        "",
        AXIS_NAMES
            .iter()
            .map(|a| format!("{a:>9}"))
            .collect::<String>()
    );
    for (n, row) in r.participation.iter().enumerate() {
        let _ = writeln!(
            t,
            "{:>4} {}",
            AXIS_NAMES[n],
            row.iter().map(|p| format!("{p:>9.2e}")).collect::<String>()
        );
    }
    t
}
