//! Drivability of the stage's axes through its four leg voltages
//! (`crate::model::six_axis`, "Which axes can be driven").

use nalgebra::DMatrix;
use serde::Serialize;
use twin_mechanics::stage::modes::AXIS_NAMES;
use twin_mechanics::stage::{Linearisation, modal_analysis};

use crate::model::six_axis::MIN_REACH;
use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::axis_scale;
use crate::model::stage::StageModel;
use crate::scene::{Invalid, Scene};

/// The drivability of the stage's axes through its four leg voltages.
#[derive(Debug, Clone, Serialize)]
pub struct Drivability {
    /// Singular values of `H` (module docs), descending [rad/V].
    pub singular_values_rad_per_v: Vec<f64>,
    /// Singular values kept (the number of independent patterns).
    pub rank: usize,
    /// Per axis `(H H⁺)_nn`.
    pub reach: [f64; 6],
    /// Per axis the least-squares leg pattern (largest entry ±1; zero for
    /// an axis with reach below [`MIN_REACH`]) [V/V].
    pub pattern: [[f64; 4]; 6],
}

/// The drivability analysis of `lin` (module docs).
///
/// # Errors
/// The modal analysis fails.
pub fn drivability(lin: &Linearisation, scale: &[f64; 6]) -> Result<Drivability, SixAxisError> {
    let modes = modal_analysis(lin)?;
    let mut h = DMatrix::<f64>::zeros(6, 4);
    for (n, mode) in modes.iter().enumerate() {
        let w2 = (std::f64::consts::TAU * mode.freq_hz).powi(2);
        for k in 0..4 {
            let f: f64 = (0..6).map(|i| mode.shape[i] * lin.actuation[(i, k)]).sum();
            h[(n, k)] = scale[n] * mode.shape[n] * f / w2;
        }
    }
    let svd = h.clone().svd(true, true);
    let mut sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    let smax = sv.first().copied().unwrap_or(0.0);
    let eps = 1e-6 * smax;
    let rank = sv.iter().filter(|s| **s > eps).count();
    let pinv = svd
        .pseudo_inverse(eps)
        .map_err(SixAxisError::DrivePatterns)?;
    let proj = &h * &pinv;
    let mut reach = [0.0; 6];
    let mut pattern = [[0.0; 4]; 6];
    for n in 0..6 {
        reach[n] = proj[(n, n)];
        let col: Vec<f64> = (0..4).map(|k| pinv[(k, n)]).collect();
        let big = col.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        // An unreachable axis's column is rounding noise: no pattern.
        if reach[n] >= MIN_REACH && big > 0.0 && big.is_finite() {
            for k in 0..4 {
                pattern[n][k] = col[k] / big;
            }
        }
    }
    Ok(Drivability {
        singular_values_rad_per_v: sv,
        rank,
        reach,
        pattern,
    })
}

/// The first drive of `s` on an axis the stage `m` cannot drive (reach
/// below [`MIN_REACH`]); for scene-file errors with a line (the check needs
/// the linearisation, so it is not in `validate`).
///
/// # Errors
/// The key and message; a failed modal analysis is reported on `six_axis`.
pub fn check_drivable(s: &Scene, m: &StageModel) -> Result<(), Invalid> {
    if !s.six_axis.enabled {
        return Ok(());
    }
    let dr =
        drivability(&m.lin, &axis_scale(m)).map_err(|e| Invalid::new("six_axis", e.to_string()))?;
    drivable_check(s, &dr)
}

pub fn drivable_check(s: &Scene, dr: &Drivability) -> Result<(), Invalid> {
    for (i, d) in s.six_axis.drive.iter().enumerate() {
        let j = d.axis.index();
        if dr.reach[j] < MIN_REACH {
            let ok: Vec<&str> = (0..6)
                .filter(|k| dr.reach[*k] >= MIN_REACH)
                .map(|k| AXIS_NAMES[k])
                .collect();
            return Err(Invalid::new(
                format!("six_axis.drive[{i}].axis"),
                format!(
                    "axis {} cannot be driven by the four legs (reach {:.3e} < {MIN_REACH}); drivable axes of this stage: {}",
                    AXIS_NAMES[j],
                    dr.reach[j],
                    ok.join(", ")
                ),
            ));
        }
    }
    Ok(())
}
