//! The plan of a six-axis run: per axis its pattern, model, scale,
//! feedforward, threshold levels and filter settings; the coupled model.

use nalgebra::{Complex, DMatrix, SMatrix, SVector};
use twin_estimation::ContinuousModel;
use twin_mechanics::stage::modal_analysis;
use twin_mechanics::stage::modes::AXIS_NAMES;

use crate::model::axis::SampledAxis;
use crate::model::derived::disturbance_scale_v;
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
    /// The scale of the disturbance fractions [V] (`disturbance.fraction_of`).
    pub disturbance_scale_v: f64,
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
    let scale = axis_scale(m);
    let dr = drivability(&m.lin, &scale)?;
    let modes = modal_analysis(&m.lin)?;
    drivable_check(s, &dr)
        .map_err(|crate::scene::Invalid { key, message }| SixAxisError::Scene { key, message })?;
    let drives = Drives::new(s);
    let n = u64::from(s.timing.ticks_per_sample);
    // Identify every axis and build the driven axes' feedforward.
    let mut ids = Vec::with_capacity(6);
    for (j, mode) in modes.iter().enumerate() {
        let d = drives.of(j);
        let amp = d.map_or(drives.min_amp, |d| d.amplitude_rad);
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
    let ff = feedforwards(s, &drives, &ids)?;
    let (a_c, b_c) = m.lin.state_space()?;
    let predicted = predicted_amplitudes(s, &drives, &dr, &ff, (&a_c, &b_c), &scale)?;
    let u_max = ff.iter().map(|v| peak(v)).fold(0.0_f64, f64::max);
    let mut axes = Vec::with_capacity(6);
    for j in 0..6 {
        axes.push(axis_plan(
            s,
            &drives,
            AxisInputs {
                axis: j,
                identified: &ids[j],
                linear_mode: (modes[j].freq_hz, modes[j].damping_ratio),
                pattern: dr.pattern[j],
                predicted_rad: predicted[j],
                feedforward_v: &ff[j],
                u_max,
            },
        )?);
    }
    let coupled_model = coupled_model(s, (&a_c, &b_c), &scale, &axes);
    Ok(Plan {
        axes,
        drivability: dr,
        coupled_model,
        total_samples: u64::from(s.metrics.cycles) * drives.max_ns as u64,
        ticks_per_sample: n,
        tick_s: s.timing.tick_s(),
        scale,
    })
}

/// The scene's drive table, with the defaults every axis needs.
struct Drives<'a> {
    table: &'a [SixAxisDrive],
    /// `reference.samples_per_cycle`.
    default_ns: usize,
    /// Samples per cycle of the first drive (the undriven axes' clock).
    first_ns: usize,
    /// The longest cycle [samples].
    max_ns: usize,
    /// The smallest drive amplitude [axis units].
    min_amp: f64,
}

impl<'a> Drives<'a> {
    fn new(s: &'a Scene) -> Self {
        let table = &s.six_axis.drive[..];
        let default_ns = s.reference.samples_per_cycle as usize;
        let mut d = Self {
            table,
            default_ns,
            first_ns: default_ns,
            max_ns: default_ns,
            min_amp: table
                .iter()
                .map(|d| d.amplitude_rad)
                .fold(f64::INFINITY, f64::min),
        };
        d.first_ns = table.first().map_or(default_ns, |x| d.ns_of(x));
        d.max_ns = table.iter().map(|x| d.ns_of(x)).max().unwrap_or(default_ns);
        d
    }
    /// Samples per cycle of a drive.
    fn ns_of(&self, d: &SixAxisDrive) -> usize {
        d.samples_per_cycle.map_or(self.default_ns, |v| v as usize)
    }
    /// The drive of axis `j`, if any.
    fn of(&self, j: usize) -> Option<&'a SixAxisDrive> {
        self.table.iter().find(|d| d.axis.index() == j)
    }
}

/// `max |u|` [V].
fn peak(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |a, u| a.max(u.abs()))
}

/// The driven axes' feedforward on their identified models (the one-axis
/// run's sampled `H(z)`, centred at zero); empty for undriven axes [V].
fn feedforwards(
    s: &Scene,
    drives: &Drives<'_>,
    ids: &[AxisIdentified],
) -> Result<Vec<Vec<f64>>, SixAxisError> {
    let ts = s.timing.sample_period_s;
    let mut ff: Vec<Vec<f64>> = vec![Vec::new(); 6];
    for d in drives.table {
        let j = d.axis.index();
        let g = ids[j].gain_rad_per_v.unwrap_or(f64::NAN);
        ff[j] = SampledAxis::new(ids[j].natural_freq_hz, ids[j].damping_ratio, g, ts)
            .map(|a| a.cosine_feedforward_v(d.amplitude_rad, drives.ns_of(d)))
            .map_err(|source| SixAxisError::AxisModel {
                what: "feedforward",
                axis: AXIS_NAMES[j],
                source,
            })?;
    }
    Ok(ff)
}

/// Predicted steady-state amplitudes: the fundamental of each drive
/// through `(jωI − A)⁻¹ B_c p`, summed over the drives (axis units).
fn predicted_amplitudes(
    s: &Scene,
    drives: &Drives<'_>,
    dr: &Drivability,
    ff: &[Vec<f64>],
    (a_c, b_c): (&SMatrix<f64, 12, 12>, &SMatrix<f64, 12, 4>),
    scale: &[f64; 6],
) -> Result<[f64; 6], SixAxisError> {
    let ts = s.timing.sample_period_s;
    let mut predicted = [0.0; 6];
    for d in drives.table {
        let j = d.axis.index();
        let ns = drives.ns_of(d);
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
        let xs = mat.lu().solve(&rhs).ok_or(SixAxisError::SingularResponse)?;
        for (i, p) in predicted.iter_mut().enumerate() {
            *p += xs[(i, 0)].norm() * scale[i];
        }
    }
    Ok(predicted)
}

/// What [`axis_plan`] needs of one axis beyond the scene.
struct AxisInputs<'r> {
    axis: usize,
    identified: &'r AxisIdentified,
    linear_mode: (f64, f64),
    pattern: [f64; 4],
    predicted_rad: f64,
    feedforward_v: &'r [f64],
    /// The largest peak drive voltage `U` [V].
    u_max: f64,
}

/// The filter's input-noise PSD for a peak input `u` [V²·s].
fn filter_psd(s: &Scene, u: f64) -> f64 {
    (s.filter.input_noise_fraction * u).powi(2) * s.timing.sample_period_s
}

/// One axis of the plan: its scale, clock, model, reference, PD gains,
/// sensors and initial covariance (module docs, "Undriven axes").
fn axis_plan(s: &Scene, drives: &Drives<'_>, a: AxisInputs<'_>) -> Result<AxisPlan, SixAxisError> {
    let (x, j, id) = (&s.six_axis, a.axis, a.identified);
    let ts = s.timing.sample_period_s;
    let d = drives.of(j);
    let (amp, ns) = match d {
        Some(d) => (d.amplitude_rad, drives.ns_of(d)),
        None => (
            a.predicted_rad
                .max(x.undriven_floor_fraction * drives.min_amp),
            drives.first_ns,
        ),
    };
    let peak_u = peak(a.feedforward_v);
    let dist_u = disturbance_scale_v(s, a.feedforward_v);
    let model = match d {
        Some(_) => ContinuousModel::second_order(
            id.natural_freq_hz,
            id.damping_ratio,
            id.gain_rad_per_v.unwrap_or(f64::NAN),
            filter_psd(s, peak_u),
        ),
        None => ContinuousModel::second_order(
            id.natural_freq_hz,
            id.damping_ratio,
            amp / a.u_max,
            filter_psd(s, a.u_max),
        ),
    }
    .map_err(|source| SixAxisError::AxisModel {
        what: "model",
        axis: AXIS_NAMES[j],
        source,
    })?;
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
        return Err(SixAxisError::PdGains {
            axis: AXIS_NAMES[j],
            gain_rad_per_v: id.gain_rad_per_v,
        });
    }
    let initial_cov = SMatrix::<f64, 2, 2>::new(
        (s.filter.initial_angle_std_fraction * amp).powi(2),
        0.0,
        0.0,
        (s.filter.initial_rate_std_fraction * amp * w_drive).powi(2),
    );
    Ok(AxisPlan {
        axis: j,
        driven: d.is_some(),
        pattern: if d.is_some() { a.pattern } else { [0.0; 4] },
        amplitude_rad: amp,
        predicted_rad: a.predicted_rad,
        samples_per_cycle: ns,
        identified: id.clone(),
        linear_mode: a.linear_mode,
        feedforward_v: a.feedforward_v.to_vec(),
        peak_input_v: peak_u,
        disturbance_scale_v: dist_u,
        model,
        levels_rad: x
            .threshold_fractions
            .iter()
            .map(|f| -amp + 2.0 * amp * f)
            .collect(),
        noise_std_rad: s.analog.noise_fraction * amp,
        initial_cov,
        true_noise_std_v: ((s.disturbance.random_fraction * dist_u).powi(2) * ts
            / s.timing.tick_s())
        .sqrt(),
        reference_rad,
        reference_rate_rad_s,
        pd_gains,
    })
}

/// The coupled model in axis units, `x̃ = diag(S, S) x`. Process noise:
/// each axis's per-axis input noise, through its pattern for a driven axis
/// (`B p q pᵀ Bᵀ`), on its acceleration for an undriven one
/// (`(g_eq ω²)² q`), as the per-axis filters.
fn coupled_model(
    s: &Scene,
    (a_c, b_c): (&SMatrix<f64, 12, 12>, &SMatrix<f64, 12, 4>),
    scale: &[f64; 6],
    axes: &[AxisPlan],
) -> ContinuousModel<12, 4> {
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
    let mut q = SMatrix::<f64, 12, 12>::zeros();
    for ap in axes {
        if ap.driven {
            let bp: SVector<f64, 12> = b * SVector::<f64, 4>::from_column_slice(&ap.pattern);
            q += bp * bp.transpose() * filter_psd(s, ap.peak_input_v);
        } else {
            q[(6 + ap.axis, 6 + ap.axis)] += ap.model.q_psd[(1, 1)];
        }
    }
    ContinuousModel { a, b, q_psd: q }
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
