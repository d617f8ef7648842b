//! Modal analysis of the linearisation, free-decay identification of the
//! rapier model, numerical damping, and the axis participation table.
//!
//! * Undamped modes: `K φ = ω² M φ`, solved as the symmetric problem
//!   `L⁻¹ K L⁻ᵀ ψ = ω² ψ` with `M = L Lᵀ`, `φ = L⁻ᵀ ψ`.
//! * Damping ratios: from the eigenvalues `λ` of the 12-state `A`,
//!   `ω_n = |λ|`, `ζ = −Re λ / |λ|`, each matched to the undamped mode of
//!   nearest frequency.
//! * Participation of axis `j` in mode `n`: the share of the mode's
//!   diagonal kinetic energy, `P_nj = M_jj φ_nj² / Σ_i M_ii φ_ni²` (rows sum
//!   to 1; off-diagonal entries are the cross-axis coupling).
//! * Free decay: the platform is given velocity `ω φ_n η₀` with the legs on
//!   their static shapes; the modal coordinate `η = φ_nᵀ M q` (φ M-normalised)
//!   is recorded and fitted by second-order linear prediction
//!   `η_{k+1} = a₁ η_k + a₂ η_{k−1}` (least squares; exact for one damped
//!   sinusoid): `r = √(−a₂)`, `ω_d Δ = acos(a₁ / 2r)`, `σ = −ln r / Δ`.

use nalgebra::{Matrix6, SVector};

use super::MultiAxisPlant;
use super::build::RapierConfig;
use super::linear::{Linearisation, RapierPlant};
use super::params::StageParams;
use crate::{MechanicsError, Result};

/// Axis names, in the order of the platform DOF.
pub const AXIS_NAMES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

/// One mode of the linearisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Undamped natural frequency \[Hz\].
    pub freq_hz: f64,
    /// Damping ratio from the damped eigenvalue.
    pub damping_ratio: f64,
    /// M-normalised shape `φ` (`φᵀ M φ = 1`) \[SI / √kg-units\].
    pub shape: [f64; 6],
    /// Axis participation `P_n·` (module docs), sums to 1.
    pub participation: [f64; 6],
    /// The axis this mode is assigned to (dominant participation).
    pub axis: usize,
}

/// Modes of `lin`, one per axis, indexed by axis (`[x y z rx ry rz]`).
///
/// # Errors
/// A mass matrix that is not positive definite, or a mode that is not
/// underdamped.
pub fn modal_analysis(lin: &Linearisation) -> Result<[Mode; 6]> {
    let chol = lin
        .mass
        .cholesky()
        .ok_or(MechanicsError::NotPositiveDefinite {
            what: "mass matrix",
        })?;
    let l = chol.l();
    let l_inv = l.try_inverse().ok_or(MechanicsError::Singular {
        what: "mass Cholesky factor",
    })?;
    let a_sym = l_inv * lin.stiffness * l_inv.transpose();
    let a_sym: Matrix6<f64> = (a_sym + a_sym.transpose()) * 0.5;
    let eig = a_sym.symmetric_eigen();
    let (a, _) = lin.state_space()?;
    let lambdas: Vec<nalgebra::Complex<f64>> = a
        .complex_eigenvalues()
        .iter()
        .copied()
        .filter(|z| z.im > 0.0)
        .collect();
    let mut used = vec![false; lambdas.len()];
    let mut raw = Vec::with_capacity(6);
    for n in 0..6 {
        let w2 = eig.eigenvalues[n];
        if !(w2.is_finite() && w2 > 0.0) {
            return Err(MechanicsError::NotPositiveDefinite {
                what: "stiffness matrix",
            });
        }
        let w = w2.sqrt();
        let psi = eig.eigenvectors.column(n).into_owned();
        let phi = l_inv.transpose() * psi;
        let energy: Vec<f64> = (0..6).map(|j| lin.mass[(j, j)] * phi[j] * phi[j]).collect();
        let total: f64 = energy.iter().sum();
        let mut participation = [0.0; 6];
        for j in 0..6 {
            participation[j] = energy[j] / total;
        }
        // Nearest unused damped eigenvalue.
        let mut best = None;
        for (i, z) in lambdas.iter().enumerate() {
            if used[i] {
                continue;
            }
            let d = (z.norm() - w).abs();
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((i, d));
            }
        }
        let (i, _) = best.ok_or(MechanicsError::NotConverged {
            what: "underdamped eigenvalue",
            residual: f64::NAN,
        })?;
        used[i] = true;
        let z = lambdas[i];
        let mut shape = [0.0; 6];
        for j in 0..6 {
            shape[j] = phi[j];
        }
        raw.push(Mode {
            freq_hz: w / std::f64::consts::TAU,
            damping_ratio: -z.re / z.norm(),
            shape,
            participation,
            axis: 0,
        });
    }
    // Assign modes to axes: strongest participations first.
    let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(36);
    for (n, m) in raw.iter().enumerate() {
        for j in 0..6 {
            pairs.push((m.participation[j], n, j));
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out: [Option<Mode>; 6] = [None; 6];
    let mut mode_done = [false; 6];
    for (_, n, j) in pairs {
        if mode_done[n] || out[j].is_some() {
            continue;
        }
        mode_done[n] = true;
        out[j] = Some(Mode { axis: j, ..raw[n] });
    }
    let mut modes = [raw[0]; 6];
    for j in 0..6 {
        modes[j] = out[j].ok_or(MechanicsError::Singular {
            what: "mode assignment",
        })?;
    }
    Ok(modes)
}

/// The 6×6 participation table, row = mode (by assigned axis), column = axis.
pub fn participation_table(modes: &[Mode; 6]) -> [[f64; 6]; 6] {
    modes.map(|m| m.participation)
}

/// Largest off-diagonal participation of the table.
pub fn max_cross_participation(modes: &[Mode; 6]) -> f64 {
    let mut worst: f64 = 0.0;
    for (n, m) in modes.iter().enumerate() {
        for (j, p) in m.participation.iter().enumerate() {
            if j != n {
                worst = worst.max(*p);
            }
        }
    }
    worst
}

/// A fitted damped oscillation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecayFit {
    /// Undamped natural frequency `√(ω_d² + σ²)/2π` \[Hz\].
    pub freq_hz: f64,
    /// Damping ratio `σ/ω_n`.
    pub damping_ratio: f64,
}

/// Fits one damped sinusoid to uniformly sampled `y` (spacing `dt_s` \[s\])
/// by second-order linear prediction (module docs).
///
/// # Errors
/// [`MechanicsError::NotConverged`] if the samples are not an oscillation.
pub fn fit_decay(y: &[f64], dt_s: f64) -> Result<DecayFit> {
    let bad = |residual| MechanicsError::NotConverged {
        what: "free-decay fit",
        residual,
    };
    if y.len() < 8 {
        return Err(bad(y.len() as f64));
    }
    let (mut s11, mut s12, mut s22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 1..y.len() - 1 {
        let (p, q, t) = (y[k], y[k - 1], y[k + 1]);
        s11 += p * p;
        s12 += p * q;
        s22 += q * q;
        b1 += p * t;
        b2 += q * t;
    }
    let det = s11 * s22 - s12 * s12;
    if det.abs() <= f64::MIN_POSITIVE {
        return Err(bad(det));
    }
    let a1 = (b1 * s22 - b2 * s12) / det;
    let a2 = (s11 * b2 - s12 * b1) / det;
    if a2 >= 0.0 {
        return Err(bad(a2));
    }
    let r = (-a2).sqrt();
    let c = a1 / (2.0 * r);
    if c.abs() >= 1.0 {
        return Err(bad(c));
    }
    let wd = c.acos() / dt_s;
    let sigma = -r.ln() / dt_s;
    let wn = (wd * wd + sigma * sigma).sqrt();
    Ok(DecayFit {
        freq_hz: wn / std::f64::consts::TAU,
        damping_ratio: sigma / wn,
    })
}

/// Free decay of `mode` in the full rapier model of `params` under
/// `config`, over `cycles` periods (cut short once the amplitude has fallen
/// by 1e3), fitted by [`fit_decay`]. `lin` supplies the leg shapes.
///
/// # Errors
/// As [`RapierPlant::new`] and [`fit_decay`].
pub fn rapier_free_decay(
    params: &StageParams,
    config: &RapierConfig,
    lin: &Linearisation,
    mode: &Mode,
    cycles: f64,
) -> Result<DecayFit> {
    let mut plant = RapierPlant::new(params, config)?;
    let phi = SVector::<f64, 6>::from_column_slice(&mode.shape);
    let w = std::f64::consts::TAU * mode.freq_hz;
    // Amplitude: 1e-5 rad, or 1e-5 of the platform size, whichever binds.
    let mut peak: f64 = 0.0;
    for j in 0..6 {
        let s = if j < 3 { params.platform_x_m } else { 1.0 };
        peak = peak.max(phi[j].abs() / s);
    }
    let eta0 = 1.0e-5 / peak;
    let v0 = phi * (w * eta0);
    plant.set_velocity_with_shapes(lin, &[v0[0], v0[1], v0[2], v0[3], v0[4], v0[5]]);
    let proj: SVector<f64, 6> = lin.mass * phi;
    let period_s = 1.0 / mode.freq_hz;
    let dt = config.tick_s();
    let stride = ((period_s / (24.0 * dt)).round() as usize).max(1);
    let decay_s = (1.0e3_f64).ln() / (mode.damping_ratio.max(1e-6) * w);
    let duration_s = (cycles * period_s).min(decay_s.max(3.0 * period_s));
    let ticks = (duration_s / dt).ceil() as usize;
    let mut samples = Vec::with_capacity(ticks / stride + 2);
    let zero = [0.0; 4];
    for k in 0..=ticks {
        if k % stride == 0 {
            let q = SVector::<f64, 6>::from_column_slice(&plant.pose());
            samples.push(proj.dot(&q));
        }
        plant.advance_tick(&zero);
    }
    fit_decay(&samples, dt * stride as f64)
}

/// One row of the modal table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModalRow {
    /// Axis index (`AXIS_NAMES`).
    pub axis: usize,
    /// Linearisation: natural frequency \[Hz\].
    pub linear_hz: f64,
    /// Linearisation: damping ratio.
    pub linear_zeta: f64,
    /// Rapier free decay under the given config: natural frequency \[Hz\].
    pub sim_hz: f64,
    /// Rapier free decay under the given config: damping ratio (physical +
    /// whatever numerical damping the config leaves).
    pub sim_zeta: f64,
    /// Uncompensated numerical damping ratio: the damping ratio fitted to a
    /// rapier free decay with the physical damping off and
    /// `compensate_numerical_damping` off, same step, substeps and PGS
    /// iterations; i.e. what backward Euler adds (theory `ω_n h / 2`,
    /// measured within 0.1 % of it for all six modes at h ≤ 2 µs and within
    /// 4 % at 10 µs: `examples/mode_convergence.rs`). It does not depend on
    /// whether the given config compensates.
    pub numerical_zeta: f64,
    /// Numerical damping left under the given config: `sim_zeta −
    /// linear_zeta` (after compensation when the config compensates; then it
    /// is the compensated scheme's residual, theory `−ζ² ω_n h`, plus the
    /// loop closures' splitting error, see `build` module docs).
    pub residual_numerical_zeta: f64,
}

/// The modal table (one row per axis) of `params` under `config`.
///
/// # Errors
/// As [`modal_analysis`] and [`rapier_free_decay`].
pub fn modal_table(
    params: &StageParams,
    config: &RapierConfig,
    lin: &Linearisation,
    cycles: f64,
) -> Result<Vec<ModalRow>> {
    let modes = modal_analysis(lin)?;
    let undamped = RapierConfig {
        physical_damping: false,
        compensate_numerical_damping: false,
        ..*config
    };
    let mut rows = Vec::with_capacity(6);
    for m in &modes {
        let sim = rapier_free_decay(params, config, lin, m, cycles)?;
        let num = rapier_free_decay(params, &undamped, lin, m, cycles)?;
        rows.push(ModalRow {
            axis: m.axis,
            linear_hz: m.freq_hz,
            linear_zeta: m.damping_ratio,
            sim_hz: sim.freq_hz,
            sim_zeta: sim.damping_ratio,
            numerical_zeta: num.damping_ratio,
            residual_numerical_zeta: sim.damping_ratio - m.damping_ratio,
        });
    }
    Ok(rows)
}

/// Beam-theory undamped natural frequencies \[Hz\], by axis, of the
/// massless-leg model (continuous beams, [`super::beam`]).
///
/// # Errors
/// As [`super::beam::platform_stiffness`] and [`modal_analysis`].
pub fn beam_theory_hz(params: &StageParams) -> Result<[f64; 6]> {
    let k = super::beam::platform_stiffness(params, super::beam::Discretisation::Continuous)?;
    let m = super::beam::platform_mass_matrix(params);
    let lin = Linearisation::from_matrices(m, k, Matrix6::zeros(), super::linear::Mat6x4::zeros());
    Ok(modal_analysis(&lin)?.map(|m| m.freq_hz))
}
