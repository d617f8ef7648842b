//! `twin electrodes SCENE`: the capacitance curves of a scene's threshold
//! electrode arrays and the property that makes them thresholds — the peak's
//! angle barely moves under a gap change or a tilt while its value does.

use std::fmt::Write as _;

use serde::Serialize;
use twin_sensors::{Perturbation, SensorError, analyse_arrays};

use crate::model::capacitive::{angle_range, arrays};
use crate::scene::Scene;
use crate::study::error::Cause;

/// Why a scene's electrode arrays could not be analysed.
#[derive(Debug, thiserror::Error)]
pub enum ElectrodesError {
    /// The arrays could not be built from the scene.
    #[error(transparent)]
    Arrays(Cause),
    /// The scene has no threshold levels, hence no arrays.
    #[error("the scene has no threshold levels (thresholds.levels_rad)")]
    NoLevels,
    /// A capacitance or sensitivity could not be computed.
    #[error(transparent)]
    Analysis(#[from] SensorError),
}

/// One array's figures.
#[derive(Debug, Clone, Serialize)]
pub struct ArrayReport {
    /// The threshold level the array is built for [rad].
    pub level_rad: f64,
    /// Its capacitance maximum at the nominal pose [rad].
    pub peak_angle_rad: f64,
    /// Peak shift per unit relative gap change [rad].
    pub peak_shift_rad_per_gap_fraction: f64,
    /// Peak shift per radian of tilt about x and y [rad/rad].
    pub peak_shift_rad_per_tilt_rad: [f64; 2],
    /// Peak capacitance [F].
    pub peak_capacitance_f: f64,
    /// `C(θp) − C(θp + w)` [F].
    pub modulation_f: f64,
}

/// The report (`--json`).
#[derive(Debug, Clone, Serialize)]
pub struct ElectrodeReport {
    /// Peak angle of each array [rad].
    pub peak_angles_rad: Vec<f64>,
    /// The largest |peak shift per gap fraction| over the arrays [rad].
    pub peak_shift_rad_per_gap_fraction: f64,
    /// The largest |peak shift per tilt radian| over arrays and axes [rad/rad].
    pub peak_shift_rad_per_tilt_rad: f64,
    /// The gap fraction and tilt the sensitivities were measured with.
    pub gap_fraction: f64,
    /// Tilt [rad].
    pub tilt_rad: f64,
    /// Per array.
    pub arrays: Vec<ArrayReport>,
}

/// Analyse the arrays of `s` over its motion range (`points` angles); returns
/// the report and the curves as CSV (`angle_rad,c0_f,c1_f,...`).
pub fn electrodes(s: &Scene, points: usize) -> Result<(ElectrodeReport, String), ElectrodesError> {
    let arrays = arrays(s).map_err(|e| ElectrodesError::Arrays(e.into()))?;
    if arrays.is_empty() {
        return Err(ElectrodesError::NoLevels);
    }
    let (lo, hi) = angle_range(s);
    let n = points.max(2);
    let angles: Vec<f64> = (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect();
    let pert = Perturbation::default();
    let a = analyse_arrays(&arrays, &angles, &pert)?;
    let per: Vec<ArrayReport> = arrays
        .iter()
        .zip(&a.sensitivities)
        .enumerate()
        .map(|(i, (arr, sens))| ArrayReport {
            level_rad: arr.peak_angle_rad,
            peak_angle_rad: a.peak_angles_rad[i],
            peak_shift_rad_per_gap_fraction: a.peak_shift_rad_per_gap_fraction[i],
            peak_shift_rad_per_tilt_rad: a.peak_shift_rad_per_tilt_rad[i],
            peak_capacitance_f: sens.nominal.capacitance_f,
            modulation_f: sens.modulation_f,
        })
        .collect();
    let report = ElectrodeReport {
        peak_angles_rad: a.peak_angles_rad.clone(),
        peak_shift_rad_per_gap_fraction: per
            .iter()
            .map(|p| p.peak_shift_rad_per_gap_fraction.abs())
            .fold(0.0, f64::max),
        peak_shift_rad_per_tilt_rad: per
            .iter()
            .flat_map(|p| p.peak_shift_rad_per_tilt_rad)
            .map(f64::abs)
            .fold(0.0, f64::max),
        gap_fraction: pert.gap_fraction,
        tilt_rad: pert.tilt_rad,
        arrays: per,
    };
    let mut csv = String::from("angle_rad");
    for i in 0..arrays.len() {
        let _ = write!(csv, ",c{i}_f");
    }
    csv.push('\n');
    for (j, angle) in angles.iter().enumerate() {
        let _ = write!(csv, "{angle}");
        for c in &a.curves_f {
            let _ = write!(csv, ",{}", c[j]);
        }
        csv.push('\n');
    }
    Ok((report, csv))
}

/// The sensitivities as `#` comment lines (they precede the CSV on stdout).
pub fn header(r: &ElectrodeReport) -> String {
    let mut t = String::new();
    for (i, a) in r.arrays.iter().enumerate() {
        let _ = writeln!(
            t,
            "# array {i}: level {:.6e} rad, peak at {:.6e} rad, C_peak {:.4e} F, modulation {:.4e} F; \
             peak shift {:.3e} rad for a {:.0} % gap change, {:.3e} / {:.3e} rad for a {:.3} deg tilt about x / y",
            a.level_rad,
            a.peak_angle_rad,
            a.peak_capacitance_f,
            a.modulation_f,
            a.peak_shift_rad_per_gap_fraction * r.gap_fraction,
            100.0 * r.gap_fraction,
            a.peak_shift_rad_per_tilt_rad[0] * r.tilt_rad,
            a.peak_shift_rad_per_tilt_rad[1] * r.tilt_rad,
            r.tilt_rad.to_degrees()
        );
    }
    t
}
