//! The plan of a six-axis run: per axis its pattern, model, scale,
//! feedforward, threshold levels and filter settings; the coupled model.

use nalgebra::{Complex, DMatrix, SMatrix, SVector};
use twin_estimation::discretise::discretise;
use twin_estimation::{ContinuousModel, EstimationError};
use twin_mechanics::stage::modal_analysis;
use twin_mechanics::stage::modes::AXIS_NAMES;

use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::axis_scale;
use crate::model::six_axis::drive::Drivability;
use crate::model::six_axis::drive::drivability;
use crate::model::six_axis::drive::drivable_check;
use crate::model::six_axis::identify::AxisIdentified;
use crate::model::six_axis::identify::identify_axis;
use crate::model::stage::StageModel;
use crate::scene::Scene;
use crate::scene::six_axis::SixAxisDrive;

/// Open-loop feedforward of a second-order model whose sampled response is
/// `−a cos(2πk/N_s)` (as `Derived::new`, centred at zero) [V].
pub fn feedforward(
    fn_hz: f64,
    zeta: f64,
    gain: f64,
    amp: f64,
    ns: usize,
    ts: f64,
) -> Result<Vec<f64>, EstimationError> {
    let nominal = ContinuousModel::second_order(fn_hz, zeta, gain, 0.0)?;
    let d = discretise(&nominal, ts)?;
    let theta = std::f64::consts::TAU / ns as f64;
    let z = Complex::from_polar(1.0, theta);
    let m11 = z - d.a[(0, 0)];
    let m12 = Complex::from(-d.a[(0, 1)]);
    let m21 = Complex::from(-d.a[(1, 0)]);
    let m22 = z - d.a[(1, 1)];
    let det = m11 * m22 - m12 * m21;
    let h = (m22 * d.b[(0, 0)] - m12 * d.b[(1, 0)]) / det;
    let u1 = Complex::from(-amp) / h;
    Ok((0..ns)
        .map(|k| (u1 * Complex::from_polar(1.0, theta * k as f64)).re)
        .collect())
}

/// Everything fixed for a six-axis study.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Per axis.
    pub axes: Vec<AxisPlan>,
    /// The drivability analysis.
    pub drivability: Drivability,
    /// The coupled filter's model (axis units, 12 states, 4 leg inputs).
    pub coupled_model: ContinuousModel<12, 4>,
    /// Slow samples in a run.
    pub total_samples: u64,
    /// Ticks per slow sample.
    pub ticks_per_sample: u64,
    /// Tick [s].
    pub tick_s: f64,
    /// Axis-unit scale per DOF.
    pub scale: [f64; 6],
}

/// One axis of a [`Plan`].
#[derive(Debug, Clone)]
pub struct AxisPlan {
    /// Index in `[x, y, z, rx, ry, rz]`.
    pub axis: usize,
    /// Driven by its own pattern.
    pub driven: bool,
    /// Leg pattern [V per V of axis input] (zero when undriven).
    pub pattern: [f64; 4],
    /// Scale `a` (drive amplitude, or the undriven scale of the module docs).
    pub amplitude_rad: f64,
    /// Steady-state amplitude the linearisation predicts for the drive.
    pub predicted_rad: f64,
    /// Slow samples per cycle of its phase clock.
    pub samples_per_cycle: usize,
    /// Identified model.
    pub identified: AxisIdentified,
    /// The linearisation's mode `(f_n, ζ)`.
    pub linear_mode: (f64, f64),
    /// Feedforward per sample of the period [V] (empty when undriven).
    pub feedforward_v: Vec<f64>,
    /// `max |u_ff|` [V].
    pub peak_input_v: f64,
    /// The per-axis filter's model.
    pub model: ContinuousModel<2, 1>,
    /// Threshold levels [axis units].
    pub levels_rad: Vec<f64>,
    /// Analog noise std [axis units].
    pub noise_std_rad: f64,
    /// Initial covariance of the per-axis state.
    pub initial_cov: SMatrix<f64, 2, 2>,
    /// True white input disturbance std per tick [V] (driven axes).
    pub true_noise_std_v: f64,
    /// Reference per sample of the period, `−a cos(2π k / N_s)` (the
    /// feedforward's nominal response) [axis units] (empty when undriven).
    pub reference_rad: Vec<f64>,
    /// Its rate `a ω sin(2π k / N_s)` [axis units/s].
    pub reference_rate_rad_s: Vec<f64>,
    /// PD gains `(K_p [V/axis unit], K_d [V·s/axis unit])` (zero when undriven).
    pub pd_gains: (f64, f64),
}

/// Builds the study's plan: drivability, identification of all six axes,
/// feedforward, scales, sensors and both filters' models.
///
/// # Errors
/// An undrivable axis in the drive table, or a failed identification.
pub fn plan(s: &Scene, m: &StageModel) -> Result<Plan, SixAxisError> {
    let x = &s.six_axis;
    let scale = axis_scale(m);
    let dr = drivability(&m.lin, &scale)?;
    let modes = modal_analysis(&m.lin)?;
    let ts = s.timing.sample_period_s;
    let n = u64::from(s.timing.ticks_per_sample);
    drivable_check(s, &dr)
        .map_err(|crate::scene::Invalid { key, message }| SixAxisError::Scene { key, message })?;
    let default_ns = s.reference.samples_per_cycle as usize;
    let ns_of = |d: &SixAxisDrive| d.samples_per_cycle.map_or(default_ns, |v| v as usize);
    let first_ns = x.drive.first().map_or(default_ns, ns_of);
    let max_ns = x.drive.iter().map(ns_of).max().unwrap_or(default_ns);
    let min_amp = x
        .drive
        .iter()
        .map(|d| d.amplitude_rad)
        .fold(f64::INFINITY, f64::min);
    // Identify every axis and build the driven axes' feedforward.
    let mut ids = Vec::with_capacity(6);
    for (j, mode) in modes.iter().enumerate() {
        let d = x.drive.iter().find(|d| d.axis.index() == j);
        let amp = d.map_or(min_amp, |d| d.amplitude_rad);
        ids.push(identify_axis(
            m,
            j,
            d.map(|_| &dr.pattern[j]),
            n,
            amp,
            mode.freq_hz,
            mode.damping_ratio,
        )?);
    }
    let mut ff: Vec<Vec<f64>> = vec![Vec::new(); 6];
    for d in &x.drive {
        let j = d.axis.index();
        let g = ids[j].gain_rad_per_v.unwrap_or(f64::NAN);
        ff[j] = feedforward(
            ids[j].natural_freq_hz,
            ids[j].damping_ratio,
            g,
            d.amplitude_rad,
            ns_of(d),
            ts,
        )
        .map_err(|e| SixAxisError::Setup(format!("feedforward of {}: {e}", AXIS_NAMES[j])))?;
    }
    let peak = |v: &[f64]| v.iter().fold(0.0_f64, |a, u| a.max(u.abs()));
    let u_max = ff.iter().map(|v| peak(v)).fold(0.0_f64, f64::max);
    // Predicted steady-state amplitudes: the fundamental of each drive
    // through (jωI − A)⁻¹ B_c p (axis units).
    let (a_c, b_c) = m.lin.state_space()?;
    let mut predicted = [0.0; 6];
    for d in &x.drive {
        let j = d.axis.index();
        let ns = ns_of(d);
        let w = std::f64::consts::TAU / (ns as f64 * ts);
        // Amplitude of the feedforward's fundamental: max over the period.
        let u1 = peak(&ff[j]);
        let mut mat = DMatrix::<Complex<f64>>::zeros(12, 12);
        let mut rhs = DMatrix::<Complex<f64>>::zeros(12, 1);
        for r in 0..12 {
            for c in 0..12 {
                mat[(r, c)] = Complex::from(-a_c[(r, c)]);
            }
            mat[(r, r)] += Complex::new(0.0, w);
            rhs[(r, 0)] =
                Complex::from((0..4).map(|k| b_c[(r, k)] * dr.pattern[j][k]).sum::<f64>() * u1);
        }
        let xs = mat
            .lu()
            .solve(&rhs)
            .ok_or_else(|| SixAxisError::Setup("singular frequency response".into()))?;
        for (i, p) in predicted.iter_mut().enumerate() {
            *p += xs[(i, 0)].norm() * scale[i];
        }
    }
    let filter_psd = |u: f64| (s.filter.input_noise_fraction * u).powi(2) * ts;
    let mut axes = Vec::with_capacity(6);
    for j in 0..6 {
        let d = x.drive.iter().find(|d| d.axis.index() == j);
        let id = &ids[j];
        let (amp, ns) = match d {
            Some(d) => (d.amplitude_rad, ns_of(d)),
            None => (
                predicted[j].max(x.undriven_floor_fraction * min_amp),
                first_ns,
            ),
        };
        let peak_u = peak(&ff[j]);
        let model = match d {
            Some(_) => ContinuousModel::second_order(
                id.natural_freq_hz,
                id.damping_ratio,
                id.gain_rad_per_v.unwrap_or(f64::NAN),
                filter_psd(peak_u),
            ),
            None => ContinuousModel::second_order(
                id.natural_freq_hz,
                id.damping_ratio,
                amp / u_max,
                filter_psd(u_max),
            ),
        }
        .map_err(|e| SixAxisError::Setup(format!("model of {}: {e}", AXIS_NAMES[j])))?;
        let w_drive = std::f64::consts::TAU / (ns as f64 * ts);
        let theta = std::f64::consts::TAU / ns as f64;
        let (reference_rad, reference_rate_rad_s, pd_gains) = match d {
            Some(d) => {
                // Same loop gain K g as the one-axis PD on the scene's plant.
                let g = id.gain_rad_per_v.unwrap_or(f64::NAN);
                let ratio = s.plant.gain_rad_per_v / g;
                (
                    (0..ns).map(|k| -amp * (theta * k as f64).cos()).collect(),
                    (0..ns)
                        .map(|k| amp * w_drive * (theta * k as f64).sin())
                        .collect(),
                    (
                        d.kp_v_per_rad.unwrap_or(s.control.pd.kp_v_per_rad * ratio),
                        d.kd_v_s_per_rad
                            .unwrap_or(s.control.pd.kd_v_s_per_rad * ratio),
                    ),
                )
            }
            None => (Vec::new(), Vec::new(), (0.0, 0.0)),
        };
        if !(pd_gains.0.is_finite() && pd_gains.1.is_finite()) {
            return Err(SixAxisError::Setup(format!(
                "PD gains of {} are not finite (identified gain {:?})",
                AXIS_NAMES[j], id.gain_rad_per_v
            )));
        }
        let initial_cov = SMatrix::<f64, 2, 2>::new(
            (s.filter.initial_angle_std_fraction * amp).powi(2),
            0.0,
            0.0,
            (s.filter.initial_rate_std_fraction * amp * w_drive).powi(2),
        );
        axes.push(AxisPlan {
            axis: j,
            driven: d.is_some(),
            pattern: if d.is_some() { dr.pattern[j] } else { [0.0; 4] },
            amplitude_rad: amp,
            predicted_rad: predicted[j],
            samples_per_cycle: ns,
            identified: id.clone(),
            linear_mode: (modes[j].freq_hz, modes[j].damping_ratio),
            feedforward_v: ff[j].clone(),
            peak_input_v: peak_u,
            model,
            levels_rad: x
                .threshold_fractions
                .iter()
                .map(|f| -amp + 2.0 * amp * f)
                .collect(),
            noise_std_rad: s.analog.noise_fraction * amp,
            initial_cov,
            true_noise_std_v: ((s.disturbance.random_fraction * peak_u).powi(2) * ts
                / s.timing.tick_s())
            .sqrt(),
            reference_rad,
            reference_rate_rad_s,
            pd_gains,
        });
    }
    // The coupled model in axis units: x̃ = diag(S, S) x.
    let mut a = SMatrix::<f64, 12, 12>::zeros();
    let mut b = SMatrix::<f64, 12, 4>::zeros();
    let sc = |i: usize| scale[i % 6];
    for r in 0..12 {
        for c in 0..12 {
            a[(r, c)] = sc(r) * a_c[(r, c)] / sc(c);
        }
        for k in 0..4 {
            b[(r, k)] = sc(r) * b_c[(r, k)];
        }
    }
    // Process noise: each axis's per-axis input noise, through its pattern
    // for a driven axis (B p q pᵀ Bᵀ), on its acceleration for an undriven
    // one ((g_eq ω²)² q), as the per-axis filters.
    let mut q = SMatrix::<f64, 12, 12>::zeros();
    for ap in &axes {
        if ap.driven {
            let bp: SVector<f64, 12> = b * SVector::<f64, 4>::from_column_slice(&ap.pattern);
            q += bp * bp.transpose() * filter_psd(ap.peak_input_v);
        } else {
            q[(6 + ap.axis, 6 + ap.axis)] += ap.model.q_psd[(1, 1)];
        }
    }
    Ok(Plan {
        axes,
        drivability: dr,
        coupled_model: ContinuousModel { a, b, q_psd: q },
        total_samples: u64::from(s.metrics.cycles) * max_ns as u64,
        ticks_per_sample: n,
        tick_s: s.timing.tick_s(),
        scale,
    })
}

/// The four leg voltages the coupled filter assumes over slow period
/// `period` (the driven axes' feedforward through their patterns) [V].
pub fn coupled_input(plan: &Plan, period: u64) -> [f64; 4] {
    let mut u = [0.0; 4];
    for ap in plan.axes.iter().filter(|a| a.driven) {
        let uj = ap.feedforward_v[(period % ap.samples_per_cycle as u64) as usize];
        for (uk, pk) in u.iter_mut().zip(&ap.pattern) {
            *uk += pk * uj;
        }
    }
    u
}
