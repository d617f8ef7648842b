//! Six-axis estimation (`[six_axis] enabled = true`): the stage driven on its
//! drivable axes at once, an analog sensor and threshold sensors on every one
//! of its six axes, and two estimators on the SAME recorded samples:
//!
//! * six per-axis threshold filters (the spine's 2-state [`ThresholdKalman`]),
//!   each with a second-order model identified from the twin per axis (a tap
//!   free decay for `f_n, ζ`, a settled 1 V step along the axis's drive
//!   pattern for the gain), and
//! * one coupled 12-state threshold filter on the linearisation
//!   (`Linearisation::state_space`), the paper's future work one step further.
//!
//! # Which axes can be driven
//! The stage has four leg voltages, so at most four independent drive
//! patterns. In modal coordinates (M-normalised shapes `φ_n`, `ω_n`) the
//! static response of mode `n` per leg volt is `H_nk = s_n φ_n,n (φ_nᵀ B)_k / ω_n²`
//! (`s_n = 1` for rotations, `1 / (platform_x / 2)` for translations: the
//! tilt-equivalent angle at the platform edge, rad per V). With `H⁺` its
//! pseudo-inverse (singular values below `1e-6 σ_max` dropped), the
//! least-squares pattern for mode `n` is `p_n = H⁺ e_n` (scaled so the largest
//! leg voltage is 1 V per volt of axis input) and its *reach* is
//! `(H H⁺)_nn ∈ [0, 1]`: the fraction of a pure mode-`n` motion the four legs
//! can produce. An axis is drivable if its reach is at least
//! [`MIN_REACH`]. (On the symmetric stage this generalises `rx_pattern`: the
//! rx pattern is `±1` per leg.)
//!
//! # Units
//! Every axis works in "axis units": rad for rotations, metres divided by
//! half the platform's x side for translations (as the coupling sweep).
//!
//! # Undriven axes
//! An axis with no drive of its own has a per-axis filter with zero input:
//! its motion (cross-coupling from the driven axes) is, to that filter,
//! process noise. Its scale `a_j` (for the analog noise and threshold levels)
//! is the steady-state amplitude the linearisation predicts for the nominal
//! drive, floored at `undriven_floor_fraction` times the smallest drive
//! amplitude; its filter's process noise is the same input-noise fraction of
//! an equivalent gain `a_j / U` (`U`: the largest peak drive voltage).
//! The coupled filter models the coupling, so it needs no such stand-in, but
//! it gets the same process noise on every axis (same disturbance model).
//!
//! # Closed loop
//! `six_axis.control = "pd"` closes, per driven axis `j`, a PD on that
//! axis's own per-axis filter: at the start of slow period `k` (the filter's
//! posterior at that tick, as the one-axis run loop `sim::run_one`)
//! `u_j = u_ff,j(k) + K_p,j (r_j(k) − θ̂_j) + K_d,j (ṙ_j(k) − θ̂̇_j)` (section
//! IV-C; `u_ff` only with `control.pd.feedforward`), held over the period and
//! applied through the axis's leg pattern. `r_j(k) = −a cos(2π k / N_s)` is the
//! feedforward's nominal response. The loop is closed by the per-axis filter
//! of each threshold update model in turn, so the plant runs once per update
//! model (open loop: once for all). The coupled 12-state filter does NOT close
//! the loop: it runs on the same recording (the same samples, events and
//! applied inputs), open-loop-on-the-same-data, so the per-axis vs coupled
//! comparison stays on identical samples. Gains per drive
//! (`kp_v_per_rad`, `kd_v_s_per_rad`) default to `control.pd`'s scaled by
//! `plant.gain_rad_per_v / g_j`: the one-axis PD's loop gain `K g`. The
//! summary's `tracking` is the RMS of `θ_j − r_j` at the slow samples of the
//! averaged cycles (the one-axis run's tracking metric), present whenever
//! `six_axis.control` is given (`"none"` gives the open-loop figure). ILC is
//! not implemented here; the scene's `[[case]]` `control` still selects the
//! one-axis run's controller only (the six-axis study runs once per scene).
//!
//! # Three-axis gyro
//! With `[gyro] enabled = true` the gyro samples the plant's true body rates
//! (rx, ry, rz) on its own clock and its sensitivity matrix and biases are
//! calibrated from each estimator's rates: [`Calibration3`].

use nalgebra::{Complex, DMatrix, SMatrix, SVector, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use twin_estimation::calibration::least_squares_hac;
use twin_estimation::discretise::discretise;
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::metrics::{
    PhaseAccumulator, PhaseClock, PhaseStat, Selection, best_two, evaluate, select_phases,
};
use twin_estimation::multi::{AnalogRow, MultiRowConfig, MultiRowKalman, MultiRun, merge_events};
use twin_estimation::threshold::AxisFilterConfig;
use twin_estimation::{
    ContinuousModel, EstimationError, Node, NodeKind, ThresholdEvent, ThresholdKalman,
    ThresholdUpdate,
};
use twin_mechanics::PeriodicDisturbance;
use twin_mechanics::stage::modes::AXIS_NAMES;
use twin_mechanics::stage::{
    LinearPlant, Linearisation, MultiAxisPlant, RapierPlant, modal_analysis,
};
use twin_sensors::{AnalogSensor, Crossing, Gyro3, GyroSample, GyroSampler, ThresholdDetector};

use crate::scene::{ControlKind, PlantKind, Scene, UpdateModel};
use crate::sim::mix;
use crate::stage::StageModel;

/// Smallest reach `(H H⁺)_nn` of a drivable axis (module docs).
pub const MIN_REACH: f64 = 0.99;

/// An axis of the platform, as spelled in scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisName {
    /// Translation x.
    X,
    /// Translation y.
    Y,
    /// Translation z.
    Z,
    /// Rotation about x.
    Rx,
    /// Rotation about y.
    Ry,
    /// Rotation about z.
    Rz,
}

impl AxisName {
    /// Index in `[x, y, z, rx, ry, rz]`.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// `[six_axis]`: the six-axis estimation study (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SixAxisSection {
    /// Run the study (needs `stage.plant = "linearised"` or `"rapier"`).
    /// Default false.
    pub enabled: bool,
    /// The drives, one per drivable axis (at least one when enabled).
    pub drive: Vec<SixAxisDrive>,
    /// Threshold levels of every axis, as fractions of its range
    /// `[−a, a]`: level `−a + 2a f` (each `f` in (0, 1), distinct). Default
    /// `[0.2, 0.65]`, the paper's (Fig. 4: 0.2 and 0.65 of its range).
    pub threshold_fractions: Vec<f64>,
    /// Analog gain error of every axis's sensor (finite, > −1). Default 0.01.
    pub analog_gain_error: f64,
    /// Scale floor of an undriven axis, as a fraction of the smallest drive
    /// amplitude (in (0, 1]). Default 1e-3.
    pub undriven_floor_fraction: f64,
    /// Also run the coupled 12-state filter. Default true.
    pub coupled: bool,
    /// Control of the driven axes (module docs, "Closed loop"): `"none"`
    /// (open loop: the feedforward) or `"pd"` (per driven axis, a PD on that
    /// axis's own per-axis filter estimate). Absent (the default): open loop,
    /// and the summary has no tracking fields (the output of scenes written
    /// before the key). `"ilc"` is not implemented here and is rejected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlKind>,
}

impl Default for SixAxisSection {
    fn default() -> Self {
        Self {
            enabled: false,
            drive: Vec::new(),
            threshold_fractions: vec![0.2, 0.65],
            analog_gain_error: 0.01,
            undriven_floor_fraction: 1e-3,
            coupled: true,
            control: None,
        }
    }
}

/// `[[six_axis.drive]]`: one driven axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SixAxisDrive {
    /// `"x"`, `"y"`, `"z"`, `"rx"`, `"ry"` or `"rz"` (a drivable one).
    pub axis: AxisName,
    /// Motion amplitude `a` (the axis moves in `[−a, a]`) in axis units
    /// (module docs) [rad].
    pub amplitude_rad: f64,
    /// Slow samples per drive period (drive frequency `1 / (N_s T_s)`).
    /// Default `reference.samples_per_cycle`.
    #[serde(default)]
    pub samples_per_cycle: Option<u32>,
    /// PD proportional gain `K_p` of this axis [V per axis unit] (finite
    /// and at least 0). Default: `control.pd.kp_v_per_rad` scaled by
    /// `plant.gain_rad_per_v / g` (`g`: this axis's identified static gain
    /// along its pattern), the same loop gain as the one-axis PD, as
    /// `scenes/twin/stage.toml` scales the paper's gains.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp_v_per_rad: Option<f64>,
    /// PD derivative gain `K_d` [V·s per axis unit] (finite, >= 0). Default:
    /// `control.pd.kd_v_s_per_rad` scaled as `kp_v_per_rad`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd_v_s_per_rad: Option<f64>,
}

/// Checks `[six_axis]`: `(dotted key, message)` of the first bad value.
pub fn check_section(s: &Scene) -> Result<(), (String, String)> {
    let x = &s.six_axis;
    let bad = |key: &str, message: String| Err((format!("six_axis.{key}"), message));
    // The values are checked whether or not the study is enabled.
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
    match x.control {
        Some(ControlKind::Ilc) => {
            return bad(
                "control",
                "\"ilc\" is not implemented for the six-axis study; allowed: \"none\", \"pd\""
                    .into(),
            );
        }
        Some(ControlKind::Pd) if x.enabled && s.gyro.enabled => {
            return bad(
                "control",
                "\"pd\" cannot be combined with [gyro] enabled (the calibration needs one recording shared by every update model; closed loop gives one per model)".into(),
            );
        }
        _ => {}
    }
    // The gyro calibration regresses on the driven rotation rates: at one
    // frequency (and the same feedforward phase) they are collinear.
    if x.enabled && s.gyro.enabled {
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
    }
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

/// A failure of the six-axis study.
#[derive(Debug, thiserror::Error)]
pub enum SixAxisError {
    /// The scene asks for something the stage cannot do.
    #[error("six_axis: key `{key}`: {message}")]
    Scene {
        /// Dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The stage could not be built or stepped.
    #[error("six_axis: stage: {0}")]
    Mechanics(#[from] twin_mechanics::MechanicsError),
    /// The estimator failed numerically.
    #[error("six_axis: estimation (seed {seed}): {source}")]
    Estimation {
        /// Seed index.
        seed: u64,
        /// Cause.
        source: EstimationError,
    },
    /// Identification or setup failed.
    #[error("six_axis: {0}")]
    Setup(String),
}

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

/// Half the platform's x side: translations are divided by it [m].
fn edge_m(m: &StageModel) -> f64 {
    0.5 * m.params.platform_x_m
}

/// Axis-unit scale of each DOF (module docs).
fn axis_scale(m: &StageModel) -> [f64; 6] {
    let e = edge_m(m);
    [1.0 / e, 1.0 / e, 1.0 / e, 1.0, 1.0, 1.0]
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
        .map_err(|e| SixAxisError::Setup(format!("drive patterns: {e}")))?;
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

/// `(dotted key, message)` of the first drive of `s` on an axis the stage
/// `m` cannot drive (reach below [`MIN_REACH`]); for scene-file errors with
/// a line (the check needs the linearisation, so it is not in `validate`).
///
/// # Errors
/// The key and message; a failed modal analysis is reported on `six_axis`.
pub fn check_drivable(s: &Scene, m: &StageModel) -> Result<(), (String, String)> {
    if !s.six_axis.enabled {
        return Ok(());
    }
    let dr =
        drivability(&m.lin, &axis_scale(m)).map_err(|e| ("six_axis".to_owned(), e.to_string()))?;
    drivable_check(s, &dr)
}

fn drivable_check(s: &Scene, dr: &Drivability) -> Result<(), (String, String)> {
    for (i, d) in s.six_axis.drive.iter().enumerate() {
        let j = d.axis.index();
        if dr.reach[j] < MIN_REACH {
            let ok: Vec<&str> = (0..6)
                .filter(|k| dr.reach[*k] >= MIN_REACH)
                .map(|k| AXIS_NAMES[k])
                .collect();
            return Err((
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

/// One axis identified from the twin.
#[derive(Debug, Clone, Serialize)]
pub struct AxisIdentified {
    /// Natural frequency from the free decay [Hz].
    pub natural_freq_hz: f64,
    /// Its jackknife standard deviation [Hz].
    pub natural_freq_std_hz: f64,
    /// Damping ratio from the free decay.
    pub damping_ratio: f64,
    /// Its jackknife standard deviation.
    pub damping_ratio_std: f64,
    /// Static gain from a settled 1 V step along the axis's pattern
    /// [axis units/V] (`None`: undriven axis, not measured).
    pub gain_rad_per_v: Option<f64>,
    /// The decay's sample interval [s].
    pub decay_dt_s: f64,
    /// Decay samples fitted.
    pub decay_samples: usize,
}

/// Records axis `j` (axis units) every `n` ticks, `count` samples.
fn record_axis<P: MultiAxisPlant>(
    p: &mut P,
    v: &[f64; 4],
    j: usize,
    scale: f64,
    count: usize,
    n: u64,
    out: &mut Vec<f64>,
) {
    for k in 0..count {
        if k > 0 {
            for _ in 0..n {
                p.advance_tick(v);
            }
        }
        out.push(p.pose()[j] * scale);
    }
}

/// Identifies axis `j` of `model` from the twin: a tap (platform velocity
/// along axis `j` only, legs on their static shapes) recorded at a rate of at
/// least 20 samples per period of the linearisation's mode `f_lin` (a
/// multiple of the tick, at most the slow sample period) until the envelope
/// has fallen by 1e3 (or 200 periods), fitted with
/// `twin_estimation::identify::free_decay`; for a driven axis then a 1 V step
/// along `pattern`, held for 12 time constants, its gain the mean of the last
/// 20 % of axis `j`'s displacement. No noise (a lab averages it out).
///
/// # Errors
/// A plant that cannot be built or a fit that fails.
pub fn identify_axis(
    model: &StageModel,
    j: usize,
    pattern: Option<&[f64; 4]>,
    ticks_per_sample: u64,
    amplitude_rad: f64,
    f_lin_hz: f64,
    zeta_lin: f64,
) -> Result<AxisIdentified, SixAxisError> {
    let scale = axis_scale(model)[j];
    let tick_s = model.tick_s;
    let per_sample = ((1.0 / (20.0 * f_lin_hz * tick_s)).floor() as u64).clamp(1, ticks_per_sample);
    let dt = per_sample as f64 * tick_s;
    let w_lin = std::f64::consts::TAU * f_lin_hz;
    let decay_s = (1e3_f64.ln() / (zeta_lin.max(1e-4) * w_lin)).min(200.0 / f_lin_hz);
    let samples = ((decay_s / dt).ceil() as usize + 1).max(200);
    let mut rate0 = [0.0; 6];
    rate0[j] = amplitude_rad.abs().max(1e-6) * w_lin / scale;
    let mut y = Vec::with_capacity(samples);
    match model.kind {
        PlantKind::Rapier => {
            let mut p = RapierPlant::new(&model.params, &model.config)?;
            p.set_velocity_with_shapes(&model.lin, &rate0);
            record_axis(&mut p, &[0.0; 4], j, scale, samples, per_sample, &mut y);
        }
        _ => {
            let mut p = LinearPlant::new(&model.lin, tick_s)?;
            p.set_state(&[0.0; 6], &rate0);
            record_axis(&mut p, &[0.0; 4], j, scale, samples, per_sample, &mut y);
        }
    }
    let fit = twin_estimation::identify::free_decay(&y, dt)
        .map_err(|e| SixAxisError::Setup(format!("identifying axis {}: {e}", AXIS_NAMES[j])))?;
    let (fn_hz, zeta) = (fit.natural_freq_hz.value, fit.damping_ratio.value);
    if !(fn_hz.is_finite() && fn_hz > 0.0 && zeta.is_finite() && zeta > 0.0 && zeta < 1.0) {
        return Err(SixAxisError::Setup(format!(
            "identifying axis {}: the free decay gave f_n = {fn_hz} Hz, zeta = {zeta}",
            AXIS_NAMES[j]
        )));
    }
    let gain = match pattern {
        None => None,
        Some(u) => {
            let settle_s = 12.0 / (zeta * std::f64::consts::TAU * fn_hz);
            let ts = ticks_per_sample as f64 * tick_s;
            let count = (settle_s / ts).ceil() as usize + 1;
            let mut ys = Vec::with_capacity(count);
            match model.kind {
                PlantKind::Rapier => {
                    let mut p = RapierPlant::new(&model.params, &model.config)?;
                    record_axis(&mut p, u, j, scale, count, ticks_per_sample, &mut ys);
                }
                _ => {
                    let mut p = LinearPlant::new(&model.lin, tick_s)?;
                    record_axis(&mut p, u, j, scale, count, ticks_per_sample, &mut ys);
                }
            }
            let tail = &ys[ys.len() - (ys.len() / 5).max(1)..];
            Some(tail.iter().sum::<f64>() / tail.len() as f64)
        }
    };
    Ok(AxisIdentified {
        natural_freq_hz: fn_hz,
        natural_freq_std_hz: fit.natural_freq_hz.std,
        damping_ratio: zeta,
        damping_ratio_std: fit.damping_ratio.std,
        gain_rad_per_v: gain,
        decay_dt_s: dt,
        decay_samples: y.len(),
    })
}

/// Open-loop feedforward of a second-order model whose sampled response is
/// `−a cos(2πk/N_s)` (as `Derived::new`, centred at zero) [V].
fn feedforward(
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
    drivable_check(s, &dr).map_err(|(key, message)| SixAxisError::Scene { key, message })?;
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

/// What one seed's plant and sensors produced.
struct Recording {
    /// Analog samples per slow sample, six axes.
    analog: Vec<[f64; 6]>,
    /// Threshold events per axis, in time order.
    events: Vec<Vec<ThresholdEvent>>,
    /// True velocity per tick, six axes [axis units/s].
    truth: Vec<[f64; 6]>,
    /// Peak-to-peak motion per axis over its averaged cycles.
    motion_pp: [f64; 6],
    /// The three-axis gyro's samples on its own clock (`[gyro] enabled`).
    gyro: Vec<GyroSample>,
    /// The input applied per slow sample, per axis (feedforward or PD) [V].
    inputs: Vec<[f64; 6]>,
    /// RMS tracking error `θ − r` per driven axis at the slow samples of its
    /// averaged cycles [axis units] (0 for undriven axes).
    tracking_rms_rad: [f64; 6],
}

/// The kept-cycle range of an axis: `(first kept, cycles)`.
fn kept(s: &Scene, plan: &Plan, ap: &AxisPlan) -> (PhaseClock, u64, u64) {
    let clock = PhaseClock {
        ticks_per_sample: plan.ticks_per_sample,
        samples_per_cycle: ap.samples_per_cycle as u64,
    };
    let cycles = plan.total_samples / ap.samples_per_cycle as u64;
    let first = cycles.saturating_sub(u64::from(s.metrics.averaged_cycles));
    (clock, first, cycles)
}

/// The per-axis filter of axis `ap` (shared by the offline run and the
/// closed loop, so both compute the same posteriors).
fn per_axis_kalman(
    plan: &Plan,
    ap: &AxisPlan,
    update: ThresholdUpdate,
) -> Result<ThresholdKalman<2, 1>, EstimationError> {
    let cfg = AxisFilterConfig {
        model: ap.model,
        tick_s: plan.tick_s,
        ticks_per_sample: plan.ticks_per_sample as u32,
        c_analog: Row::<2>::new(1.0, 0.0),
        r_analog: ap.noise_std_rad.powi(2),
        c_threshold: Row::<2>::new(1.0, 0.0),
        update,
    };
    let init = Gaussian {
        x: Vector2::zeros(),
        p: ap.initial_cov,
    };
    ThresholdKalman::new(cfg, init, 0)
}

/// Steps the plant and sensors of one seed. `closed`: `None` drives every
/// axis with its feedforward (open loop); `Some(update)` closes a PD per
/// driven axis on that axis's per-axis filter (threshold update `update`),
/// its posterior at the start of each slow period (as the one-axis run
/// loop): `u = u_ff + K_p (r − θ̂) + K_d (ṙ − θ̂̇)`.
fn simulate<P: MultiAxisPlant>(
    s: &Scene,
    plan: &Plan,
    plant: &mut P,
    seed: u64,
    closed: Option<ThresholdUpdate>,
) -> Result<Recording, SixAxisError> {
    let base = mix(s.base_seed ^ mix(seed ^ 0x5158_0000));
    let mut rng_plant = ChaCha8Rng::seed_from_u64(mix(base ^ 1));
    let mut rng_analog = ChaCha8Rng::seed_from_u64(mix(base ^ 2));
    let mut rng_dist = ChaCha8Rng::seed_from_u64(mix(base ^ 3));
    let mut rng_gyro = ChaCha8Rng::seed_from_u64(mix(base ^ 4));
    let n = plan.ticks_per_sample;
    let gyro_err = |e: twin_sensors::SensorError| SixAxisError::Setup(format!("gyro: {e}"));
    let mut gyro = if s.gyro.enabled {
        Some(GyroSampler::new(gyro3(s)).map_err(gyro_err)?)
    } else {
        None
    };
    let mut gyro_samples: Vec<GyroSample> = Vec::new();
    let body_rate = |p: &P| {
        let w = p.velocity();
        [w[3], w[4], w[5]]
    };
    if let Some(g) = gyro.as_mut() {
        g.observe_tick(
            plant.tick(),
            plant.tick() as f64 * plan.tick_s,
            body_rate(plant),
            &mut rng_gyro,
            &mut gyro_samples,
        )
        .map_err(gyro_err)?;
    }
    let mut periodic = Vec::with_capacity(6);
    for ap in &plan.axes {
        periodic.push(if ap.driven {
            Some(
                PeriodicDisturbance::random(
                    &mut rng_dist,
                    s.disturbance.periodic_tones as usize,
                    (
                        s.disturbance.periodic_band_hz[0],
                        s.disturbance.periodic_band_hz[1],
                    ),
                    s.disturbance.periodic_fraction * ap.peak_input_v,
                )
                .map_err(|e| SixAxisError::Setup(e.to_string()))?,
            )
        } else {
            None
        });
    }
    let mut detectors = Vec::with_capacity(6);
    let mut sensors = Vec::with_capacity(6);
    for ap in &plan.axes {
        detectors.push(
            ThresholdDetector::new(ap.levels_rad.clone())
                .map_err(|e| SixAxisError::Setup(e.to_string()))?,
        );
        sensors.push(
            AnalogSensor::new(1.0 + s.six_axis.analog_gain_error, ap.noise_std_rad)
                .map_err(|e| SixAxisError::Setup(e.to_string()))?,
        );
    }
    let scale = plan.scale;
    let pose = |p: &P| {
        let q = p.pose();
        std::array::from_fn::<f64, 6, _>(|i| q[i] * scale[i])
    };
    let vel = |p: &P| {
        let q = p.velocity();
        std::array::from_fn::<f64, 6, _>(|i| q[i] * scale[i])
    };
    let ranges: Vec<(PhaseClock, u64, u64)> =
        plan.axes.iter().map(|ap| kept(s, plan, ap)).collect();
    let total = plan.total_samples;
    let mut truth = Vec::with_capacity((total * n + 1) as usize);
    truth.push(vel(plant));
    let mut analog = Vec::with_capacity(total as usize);
    let mut events: Vec<Vec<ThresholdEvent>> = vec![Vec::new(); 6];
    let mut crossings: Vec<Crossing> = Vec::new();
    let mut span = [(f64::INFINITY, f64::NEG_INFINITY); 6];
    let q0 = pose(plant);
    for (j, d) in detectors.iter_mut().enumerate() {
        d.observe(0, q0[j], &mut crossings);
    }
    crossings.clear();
    let limit = 1e3
        * plan
            .axes
            .iter()
            .map(|a| a.amplitude_rad)
            .fold(0.0_f64, f64::max);
    let est = |source| SixAxisError::Estimation { seed, source };
    let mut loops: Vec<Option<ThresholdKalman<2, 1>>> = Vec::with_capacity(6);
    for ap in &plan.axes {
        loops.push(match closed {
            Some(update) if ap.driven => Some(per_axis_kalman(plan, ap, update).map_err(est)?),
            _ => None,
        });
    }
    let ff_pd = if s.control.pd.feedforward { 1.0 } else { 0.0 };
    let mut scratch: Vec<Node<2>> = Vec::new();
    let mut inputs: Vec<[f64; 6]> = Vec::with_capacity(total as usize);
    let mut track = [(0.0_f64, 0u64); 6];
    for m in 0..total {
        let u_nom: [f64; 6] = std::array::from_fn(|j| {
            let ap = &plan.axes[j];
            if !ap.driven {
                return 0.0;
            }
            let k = (m % ap.samples_per_cycle as u64) as usize;
            match &loops[j] {
                None => ap.feedforward_v[k],
                Some(kf) => {
                    let x = kf.posterior().0.x;
                    twin_estimation::control::Pd {
                        kp_v_per_rad: ap.pd_gains.0,
                        kd_v_s_per_rad: ap.pd_gains.1,
                    }
                    .input_v(
                        ff_pd * ap.feedforward_v[k],
                        ap.reference_rad[k],
                        ap.reference_rate_rad_s[k],
                        x[0],
                        x[1],
                    )
                }
            }
        });
        inputs.push(u_nom);
        let ev_start: [usize; 6] = std::array::from_fn(|j| events[j].len());
        for _ in 0..n {
            let t_s = plant.tick() as f64 * plan.tick_s;
            let mut v = [0.0; 4];
            for (j, ap) in plan.axes.iter().enumerate() {
                if !ap.driven {
                    continue;
                }
                let w: f64 = StandardNormal.sample(&mut rng_plant);
                let per = periodic[j].as_ref().map_or(0.0, |p| p.value_v(t_s));
                let u = u_nom[j] + per + ap.true_noise_std_v * w;
                for (vk, pk) in v.iter_mut().zip(&ap.pattern) {
                    *vk += pk * u;
                }
            }
            plant.advance_tick(&v);
            let tick = plant.tick();
            let q = pose(plant);
            truth.push(vel(plant));
            if let Some(g) = gyro.as_mut() {
                g.observe_tick(
                    tick,
                    tick as f64 * plan.tick_s,
                    body_rate(plant),
                    &mut rng_gyro,
                    &mut gyro_samples,
                )
                .map_err(gyro_err)?;
            }
            for j in 0..6 {
                let (clock, first, cycles) = ranges[j];
                let c = clock.cycle(tick);
                if c >= first && c < cycles {
                    span[j].0 = span[j].0.min(q[j]);
                    span[j].1 = span[j].1.max(q[j]);
                }
                crossings.clear();
                detectors[j].observe(tick, q[j], &mut crossings);
                events[j].extend(crossings.iter().map(crate::sim::threshold_event));
            }
        }
        let q = pose(plant);
        if q.iter().any(|v| !v.is_finite() || v.abs() > limit) {
            return Err(SixAxisError::Setup(format!(
                "seed {seed}: the stage diverged at tick {}",
                plant.tick()
            )));
        }
        let y: [f64; 6] = std::array::from_fn(|j| sensors[j].sample(q[j], &mut rng_analog));
        analog.push(y);
        for (j, kf) in loops.iter_mut().enumerate() {
            if let Some(kf) = kf {
                let ev = if closed == Some(ThresholdUpdate::None) {
                    &[][..]
                } else {
                    &events[j][ev_start[j]..]
                };
                scratch.clear();
                kf.step(&SVector::<f64, 1>::new(u_nom[j]), ev, y[j], &mut scratch)
                    .map_err(est)?;
            }
        }
        let tick = plant.tick();
        for (j, ap) in plan.axes.iter().enumerate() {
            let (clock, first, cycles) = ranges[j];
            let c = clock.cycle(tick);
            if ap.driven && c >= first && c < cycles {
                let r = ap.reference_rad[((m + 1) % ap.samples_per_cycle as u64) as usize];
                track[j].0 += (q[j] - r).powi(2);
                track[j].1 += 1;
            }
        }
    }
    Ok(Recording {
        inputs,
        tracking_rms_rad: track.map(|(sq, n)| if n > 0 { (sq / n as f64).sqrt() } else { 0.0 }),
        analog,
        events,
        truth,
        motion_pp: span.map(|(lo, hi)| if hi >= lo { hi - lo } else { 0.0 }),
        gyro: gyro_samples,
    })
}

/// Per-phase statistics of items `(tick, event (sensor, direction) or
/// sample, estimated rate, true rate)` over the kept cycles (as the run
/// loop), and the RMS error and RMS true rate over the kept sample nodes.
fn phase_stats(
    clock: PhaseClock,
    first: u64,
    cycles: u64,
    items: impl Iterator<Item = (u64, Option<(u32, i8)>, f64, f64)>,
) -> AxisStats {
    let mut acc = PhaseAccumulator::default();
    let mut occurrence = crate::sim::EventPhases::default();
    let (mut se, mut sr, mut n) = (0.0, 0.0, 0u64);
    for (tick, ev, est, truth) in items {
        let cycle = clock.cycle(tick);
        if cycle < first || cycle >= cycles {
            continue;
        }
        let key = match ev {
            None => {
                se += (est - truth).powi(2);
                sr += truth * truth;
                n += 1;
                clock.sample_phase(tick)
            }
            Some((sensor, direction)) => occurrence.key(cycle, sensor, direction),
        };
        acc.add(key, est, truth);
    }
    let nf = n.max(1) as f64;
    AxisStats {
        phases: acc.finish(),
        rms_error_rad_s: (se / nf).sqrt(),
        rms_rate_rad_s: (sr / nf).sqrt(),
    }
}

/// A node as the metrics see it: tick, event `(sensor, direction)` or
/// sample, estimated and true rate.
type Item = (u64, Option<(u32, i8)>, f64, f64);

/// One axis's statistics from one run of one estimator.
#[derive(Debug, Clone, Default)]
struct AxisStats {
    /// Per-phase cycle-averaged errors.
    phases: Vec<PhaseStat>,
    /// RMS of `estimate − truth` over the kept slow samples [rad/s].
    rms_error_rad_s: f64,
    /// RMS true rate over the same samples [rad/s].
    rms_rate_rad_s: f64,
}

/// Filter kinds compared.
pub const KINDS: [&str; 2] = ["per_axis", "coupled"];
/// Estimators compared.
pub const ESTIMATORS: [&str; 2] = ["filter", "smoother"];

/// One seed's phase statistics: `[variant][kind][estimator][axis]`.
type SeedStats = Vec<[[[AxisStats; 6]; 2]; 2]>;

/// The events of axis `j` within `(start, end]`.
fn period_events(ev: &[ThresholdEvent], start: u64, end: u64) -> &[ThresholdEvent] {
    let a = ev.partition_point(|e| e.tick <= start);
    let b = ev.partition_point(|e| e.tick <= end);
    &ev[a..b]
}

fn per_axis_filter(
    plan: &Plan,
    ap: &AxisPlan,
    rec: &Recording,
    update: ThresholdUpdate,
    seed: u64,
) -> Result<(Vec<Node<2>>, Vec<Gaussian<2>>), SixAxisError> {
    let est = |source| SixAxisError::Estimation { seed, source };
    let j = ap.axis;
    let mut kf = per_axis_kalman(plan, ap, update).map_err(est)?;
    let n = plan.ticks_per_sample;
    let mut nodes = Vec::with_capacity(rec.analog.len() * 2);
    for (m, y) in rec.analog.iter().enumerate() {
        let start = m as u64 * n;
        // The applied input (the feedforward in open loop).
        let u = if ap.driven { rec.inputs[m][j] } else { 0.0 };
        let ev = if update == ThresholdUpdate::None {
            &[][..]
        } else {
            period_events(&rec.events[j], start, start + n)
        };
        kf.step(&SVector::<f64, 1>::new(u), ev, y[j], &mut nodes)
            .map_err(est)?;
    }
    let smoothed = twin_estimation::smoother::rts_smooth(&nodes, kf.cache()).map_err(est)?;
    Ok((nodes, smoothed))
}

/// What the coupled filter produced for one seed.
struct CoupledRun {
    /// One node per event tick and per slow sample.
    nodes: Vec<Node<12>>,
    /// The `(axis, sensor, direction)` events of each node (empty for a sample).
    tags: Vec<Vec<(usize, u32, i8)>>,
    /// The RTS-smoothed state at each node.
    smoothed: Vec<Gaussian<12>>,
}

/// The coupled 12-state threshold filter, [`MultiRowKalman`] with one
/// threshold row `C_t = e_jᵀ` per axis and the six analog outputs (module
/// docs of [`twin_estimation::multi`]: events of all axes in time order,
/// those at one tick one node, eqs. 11–16 corrected; the analog samples as
/// sequential scalar updates, eq. 9 corrected), then the RTS smoother
/// (eqs. 17–18 corrected) over its nodes.
fn coupled_filter(
    plan: &Plan,
    rec: &Recording,
    update: ThresholdUpdate,
    seed: u64,
) -> Result<CoupledRun, SixAxisError> {
    let est = |source| SixAxisError::Estimation { seed, source };
    let unit = |j: usize| {
        let mut r = Row::<12>::zeros();
        r[(0, j)] = 1.0;
        r
    };
    let mut p0 = SMatrix::<f64, 12, 12>::zeros();
    for ap in &plan.axes {
        p0[(ap.axis, ap.axis)] = ap.initial_cov[(0, 0)];
        p0[(6 + ap.axis, 6 + ap.axis)] = ap.initial_cov[(1, 1)];
    }
    let cfg = MultiRowConfig {
        model: plan.coupled_model,
        tick_s: plan.tick_s,
        ticks_per_sample: plan.ticks_per_sample as u32,
        analog: plan
            .axes
            .iter()
            .map(|ap| AnalogRow {
                c_analog: unit(ap.axis),
                r_analog: ap.noise_std_rad.powi(2),
            })
            .collect(),
        c_threshold: (0..6).map(unit).collect(),
        update,
    };
    let initial = Gaussian {
        x: SVector::<f64, 12>::zeros(),
        p: p0,
    };
    let mut kf = MultiRowKalman::new(cfg, initial, 0).map_err(est)?;
    let n = plan.ticks_per_sample;
    let mut run = MultiRun::with_capacity(rec.analog.len() * 2);
    let mut merged = Vec::new();
    let mut y_analog = Vec::with_capacity(plan.axes.len());
    for (m, y) in rec.analog.iter().enumerate() {
        let start = m as u64 * n;
        let end = start + n;
        let mut u = SVector::<f64, 4>::zeros();
        for ap in plan.axes.iter().filter(|a| a.driven) {
            let uj = rec.inputs[m][ap.axis];
            for k in 0..4 {
                u[k] += ap.pattern[k] * uj;
            }
        }
        merged.clear();
        if update != ThresholdUpdate::None {
            merge_events(
                rec.events.iter().map(|ev| period_events(ev, start, end)),
                &mut merged,
            );
        }
        y_analog.clear();
        y_analog.extend(plan.axes.iter().map(|ap| y[ap.axis]));
        kf.step(&u, &merged, &y_analog, &mut run).map_err(est)?;
    }
    let smoothed = twin_estimation::smoother::rts_smooth(run.nodes(), kf.cache()).map_err(est)?;
    let tags = (0..run.nodes().len())
        .map(|i| {
            run.node_events(i)
                .iter()
                .map(|e| (e.row, e.event.sensor, e.event.direction))
                .collect()
        })
        .collect();
    Ok(CoupledRun {
        nodes: run.into_nodes(),
        tags,
        smoothed,
    })
}

/// One seed: the plant once, then every update model × filter kind on the
/// same samples.
fn run_seed(
    s: &Scene,
    m: &StageModel,
    plan: &Plan,
    variants: &[UpdateModel],
    seed: u64,
) -> Result<SeedOut, SixAxisError> {
    let sim = |closed: Option<ThresholdUpdate>| -> Result<Recording, SixAxisError> {
        match m.kind {
            PlantKind::Rapier => {
                let mut p = RapierPlant::new(&m.params, &m.config)?;
                simulate(s, plan, &mut p, seed, closed)
            }
            _ => {
                let mut p = LinearPlant::new(&m.lin, m.tick_s)?;
                simulate(s, plan, &mut p, seed, closed)
            }
        }
    };
    // Open loop: one recording shared by every update model. Closed loop:
    // the trajectory depends on the filter closing the loop, so one
    // recording per update model (its per-axis filters in the loop), and
    // the coupled filter runs on that recording's samples and inputs.
    let closed = s.six_axis.control == Some(ControlKind::Pd);
    let rec0 = if closed { None } else { Some(sim(None)?) };
    let ranges: Vec<(PhaseClock, u64, u64)> =
        plan.axes.iter().map(|ap| kept(s, plan, ap)).collect();
    let mut out: SeedStats = Vec::with_capacity(variants.len());
    let mut tracking: Vec<[f64; 6]> = Vec::with_capacity(variants.len());
    let mut motion_pp: Option<[f64; 6]> = rec0.as_ref().map(|r| r.motion_pp);
    let cal = match (&rec0, s.gyro.enabled) {
        (Some(r), true) => Some(CalInput::new(s, plan, r)),
        _ => None,
    };
    let mut cal_out: Vec<Cal3Seed> = Vec::new();
    if let (Some(c), Some(rec)) = (&cal, &rec0) {
        let truth_at =
            |tick: u64, j: usize| rec.truth.get(tick as usize).map_or(f64::NAN, |t| t[j]);
        let regs: Vec<Vec<f64>> = c
            .excited
            .iter()
            .map(|&j| c.truth_at(&|k| truth_at(k, j)))
            .collect();
        let mut row = c.fit("truth", None, &regs)?;
        row.leak = Some(c.leak(s, &|t, j| truth_at(t, j))?);
        cal_out.push(row);
    }
    for &v in variants {
        let update = crate::sim::threshold_update(v);
        let rec_v;
        let rec: &Recording = match &rec0 {
            Some(r) => r,
            None => {
                rec_v = sim(Some(update))?;
                &rec_v
            }
        };
        motion_pp.get_or_insert(rec.motion_pp);
        tracking.push(rec.tracking_rms_rad);
        let truth_at =
            |tick: u64, j: usize| rec.truth.get(tick as usize).map_or(f64::NAN, |t| t[j]);
        let mut per: [[[AxisStats; 6]; 2]; 2] = Default::default();
        let mut cal_regs: Vec<(usize, Vec<f64>)> = Vec::new();
        for ap in &plan.axes {
            let j = ap.axis;
            let (clock, first, cycles) = ranges[j];
            let (nodes, smoothed) = per_axis_filter(plan, ap, rec, update, seed)?;
            if let Some(c) = cal.as_ref().filter(|c| c.excited.contains(&j)) {
                let ticks: Vec<u64> = nodes.iter().map(|nd| nd.tick).collect();
                let (a, b) = (ap.model.a, ap.model.b);
                let deriv = |i: usize, period: u64| {
                    let x = smoothed[i].x;
                    let u = ap.feedforward_v[(period % ap.samples_per_cycle as u64) as usize];
                    a[(1, 0)] * x[0] + a[(1, 1)] * x[1] + b[(1, 0)] * u
                };
                cal_regs.push((j, c.estimates_at(&ticks, &|i| smoothed[i].x[1], &deriv)));
            }
            let key = |nd: &Node<2>| match nd.kind {
                NodeKind::Sample => None,
                NodeKind::Event { sensor, direction } => Some((sensor, direction)),
            };
            per[0][0][j] = phase_stats(
                clock,
                first,
                cycles,
                nodes
                    .iter()
                    .map(|nd| (nd.tick, key(nd), nd.posterior.x[1], truth_at(nd.tick, j))),
            );
            per[0][1][j] = phase_stats(
                clock,
                first,
                cycles,
                nodes
                    .iter()
                    .zip(&smoothed)
                    .map(|(nd, sm)| (nd.tick, key(nd), sm.x[1], truth_at(nd.tick, j))),
            );
        }
        if let Some(c) = &cal {
            let regs: Vec<Vec<f64>> = c
                .excited
                .iter()
                .map(|j| {
                    cal_regs
                        .iter()
                        .find(|r| r.0 == *j)
                        .map(|r| r.1.clone())
                        .unwrap_or_default()
                })
                .collect();
            let name = if v == UpdateModel::None {
                "analog"
            } else {
                "per_axis"
            };
            cal_out.push(c.fit(name, Some(v), &regs)?);
        }
        if s.six_axis.coupled {
            let CoupledRun {
                nodes,
                tags,
                smoothed,
            } = coupled_filter(plan, rec, update, seed)?;
            if let Some(c) = &cal {
                let ticks: Vec<u64> = nodes.iter().map(|nd| nd.tick).collect();
                let regs: Vec<Vec<f64>> = c
                    .excited
                    .iter()
                    .map(|&j| {
                        let model = &plan.coupled_model;
                        let deriv = |i: usize, period: u64| {
                            let x = smoothed[i].x;
                            let u = coupled_input(plan, period);
                            (0..12).map(|c| model.a[(6 + j, c)] * x[c]).sum::<f64>()
                                + (0..4).map(|k| model.b[(6 + j, k)] * u[k]).sum::<f64>()
                        };
                        c.estimates_at(&ticks, &|i| smoothed[i].x[6 + j], &deriv)
                    })
                    .collect();
                let name = if v == UpdateModel::None {
                    "analog_coupled"
                } else {
                    "coupled"
                };
                cal_out.push(c.fit(name, Some(v), &regs)?);
            }
            for j in 0..6 {
                let (clock, first, cycles) = ranges[j];
                let items = |smooth: bool| {
                    let nodes = &nodes;
                    let smoothed = &smoothed;
                    nodes
                        .iter()
                        .zip(&tags)
                        .enumerate()
                        .flat_map(move |(i, (nd, tag))| {
                            let est = if smooth {
                                smoothed[i].x[6 + j]
                            } else {
                                nd.posterior.x[6 + j]
                            };
                            let t = truth_at(nd.tick, j);
                            let evs: Vec<Item> = if matches!(nd.kind, NodeKind::Sample) {
                                vec![(nd.tick, None, est, t)]
                            } else {
                                tag.iter()
                                    .filter(|(a, _, _)| *a == j)
                                    .map(|(_, sn, d)| (nd.tick, Some((*sn, *d)), est, t))
                                    .collect()
                            };
                            evs
                        })
                };
                per[1][0][j] = phase_stats(clock, first, cycles, items(false));
                per[1][1][j] = phase_stats(clock, first, cycles, items(true));
            }
        }
        out.push(per);
    }
    Ok((out, motion_pp.unwrap_or([f64::NAN; 6]), cal_out, tracking))
}

/// One result of one axis.
#[derive(Debug, Clone, Serialize)]
pub struct AxisResult {
    /// `"per_axis"` or `"coupled"`.
    pub filter: &'static str,
    /// Threshold update model.
    pub update: UpdateModel,
    /// `"filter"` or `"smoother"`.
    pub estimator: &'static str,
    /// Mean over the main seeds of the per-seed best relative velocity
    /// error [ppm] (NaN where no phase was eligible).
    pub best_ppm: f64,
    /// Selection-free best: phases chosen on the main seeds, measured on the
    /// held-out seeds [ppm].
    pub heldout_best_ppm: f64,
    /// Mean over the main seeds of the RMS velocity error at the slow
    /// samples of the averaged cycles [axis units/s].
    pub rms_error_rad_s: f64,
    /// The RMS true velocity over the same samples [axis units/s].
    pub rms_rate_rad_s: f64,
    /// Main seeds without two eligible phases.
    pub seeds_without_selection: u32,
}

/// One axis of the summary.
#[derive(Debug, Clone, Serialize)]
pub struct AxisSummary {
    /// Axis name.
    pub axis: &'static str,
    /// Driven by its own pattern.
    pub driven: bool,
    /// Its reach `(H H⁺)_nn` (module docs).
    pub reach: f64,
    /// Its least-squares leg pattern [V/V].
    pub pattern: [f64; 4],
    /// Identified from the twin.
    pub identified: AxisIdentified,
    /// The linearisation's mode [Hz].
    pub linear_hz: f64,
    /// The linearisation's damping ratio.
    pub linear_zeta: f64,
    /// Scale `a` [axis units].
    pub amplitude_rad: f64,
    /// Predicted steady-state amplitude (linearisation) [axis units].
    pub predicted_rad: f64,
    /// Mean over the main seeds of the peak-to-peak motion over the
    /// averaged cycles [axis units].
    pub motion_pp_rad: f64,
    /// Drive frequency of its phase clock [Hz].
    pub clock_freq_hz: f64,
    /// Threshold levels [axis units].
    pub levels_rad: Vec<f64>,
    /// Analog noise std [axis units].
    pub analog_noise_std_rad: f64,
    /// Results per filter kind, update model and estimator.
    pub results: Vec<AxisResult>,
    /// With `six_axis.control` given: per update model (the one closing
    /// the loop; the same recording for every model in open loop), the
    /// RMS tracking error of a driven axis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking: Option<Vec<Tracking>>,
}

/// The tracking error of one driven axis under one update model.
#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// Threshold update model of the per-axis filter in the loop (open
    /// loop: of the filters run on the shared recording).
    pub update: UpdateModel,
    /// Mean over the main seeds of the RMS of `θ − r` at the slow samples
    /// of the averaged cycles [axis units].
    pub rms_rad: f64,
}

/// `summary.json` `"six_axis"`.
#[derive(Debug, Clone, Serialize)]
pub struct SixAxisSummary {
    /// The plant stepped.
    pub plant: PlantKind,
    /// Main seeds (as many held out).
    pub seeds: u32,
    /// Singular values of the drive map `H` [rad/V].
    pub singular_values_rad_per_v: Vec<f64>,
    /// Independent drive patterns.
    pub rank: usize,
    /// Axes with reach >= [`MIN_REACH`].
    pub drivable: Vec<&'static str>,
    /// `six_axis.control` when given: `"none"` (open loop) or `"pd"` (per
    /// driven axis, a PD on its per-axis filter; the coupled filter runs on
    /// the same samples and applied inputs without closing the loop).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlKind>,
    /// Per axis.
    pub axes: Vec<AxisSummary>,
    /// The three-axis gyro's sensitivity-matrix calibration (`[gyro]
    /// enabled`; module docs of [`Calibration3`]).
    pub calibration3: Option<Calibration3>,
}

fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Runs the six-axis study of `s` on the stage `m` with `threads` workers
/// (results do not depend on it) and `seeds` main seeds (as many held out).
///
/// # Errors
/// [`SixAxisError`].
pub fn run(
    s: &Scene,
    m: &StageModel,
    seeds: u32,
    threads: usize,
) -> Result<SixAxisSummary, SixAxisError> {
    let plan = plan(s, m)?;
    let variants = crate::experiment::variants(s);
    let jobs: Vec<u64> = (0..2 * u64::from(seeds)).collect();
    let outs = crate::jobs::map_in_order(&jobs, threads, |_, &seed| {
        run_seed(s, m, &plan, &variants, seed)
    })
    .into_iter()
    .collect::<Result<Vec<SeedOut>, SixAxisError>>()?;
    let sel = Selection {
        min_speed_fraction: s.metrics.min_speed_fraction,
        min_separation_fraction: s.metrics.min_separation_fraction,
    };
    let main_n = seeds as usize;
    let mut axes = Vec::with_capacity(6);
    for ap in &plan.axes {
        let j = ap.axis;
        let w_clock =
            std::f64::consts::TAU / (ap.samples_per_cycle as f64 * s.timing.sample_period_s);
        let mut results = Vec::new();
        for (vi, &v) in variants.iter().enumerate() {
            for (ki, kind) in KINDS.iter().enumerate() {
                if ki == 1 && !s.six_axis.coupled {
                    continue;
                }
                for (ei, estimator) in ESTIMATORS.iter().enumerate() {
                    let runs: Vec<&AxisStats> = outs.iter().map(|o| &o.0[vi][ki][ei][j]).collect();
                    // Phases slower than min_speed_fraction of the axis's
                    // scale speed a·ω are not eligible: an undriven axis of
                    // the symmetric stage has no phase to calibrate at.
                    let floor = s.metrics.min_speed_fraction * ap.amplitude_rad * w_clock;
                    let stats: Vec<Vec<PhaseStat>> = runs
                        .iter()
                        .map(|r| {
                            r.phases
                                .iter()
                                .filter(|p| p.mean_rate_rad_s.abs() >= floor)
                                .copied()
                                .collect()
                        })
                        .collect();
                    let (main, held) = stats.split_at(main_n);
                    let per: Vec<_> = main.iter().filter_map(|st| best_two(st, &sel)).collect();
                    let chosen = select_phases(main, &sel);
                    let heldout: Vec<_> = chosen
                        .map(|(k1, k2)| held.iter().filter_map(|st| evaluate(st, k1, k2)).collect())
                        .unwrap_or_default();
                    results.push(AxisResult {
                        filter: kind,
                        update: v,
                        estimator,
                        best_ppm: mean(per.iter().map(|b| b.best.relative_error() * 1e6)),
                        heldout_best_ppm: mean(heldout.iter().map(
                            |b: &twin_estimation::metrics::BestTwo| b.best.relative_error() * 1e6,
                        )),
                        rms_error_rad_s: mean(runs[..main_n].iter().map(|r| r.rms_error_rad_s)),
                        rms_rate_rad_s: mean(runs[..main_n].iter().map(|r| r.rms_rate_rad_s)),
                        seeds_without_selection: (main.len() - per.len()) as u32,
                    });
                }
            }
        }
        axes.push(AxisSummary {
            axis: AXIS_NAMES[j],
            driven: ap.driven,
            reach: plan.drivability.reach[j],
            pattern: plan.drivability.pattern[j],
            identified: ap.identified.clone(),
            linear_hz: ap.linear_mode.0,
            linear_zeta: ap.linear_mode.1,
            amplitude_rad: ap.amplitude_rad,
            predicted_rad: ap.predicted_rad,
            motion_pp_rad: mean(outs[..main_n].iter().map(|o| o.1[j])),
            clock_freq_hz: 1.0 / (ap.samples_per_cycle as f64 * s.timing.sample_period_s),
            levels_rad: ap.levels_rad.clone(),
            analog_noise_std_rad: ap.noise_std_rad,
            results,
            tracking: (s.six_axis.control.is_some() && ap.driven).then(|| {
                variants
                    .iter()
                    .enumerate()
                    .map(|(vi, &v)| Tracking {
                        update: v,
                        rms_rad: mean(outs[..main_n].iter().map(|o| o.3[vi][j])),
                    })
                    .collect()
            }),
        });
    }
    let calibration3 = if s.gyro.enabled {
        let seeds_cal: Vec<&[Cal3Seed]> = outs.iter().map(|o| o.2.as_slice()).collect();
        Some(summarise3(s, &plan, &seeds_cal)?)
    } else {
        None
    };
    Ok(SixAxisSummary {
        calibration3,
        plant: m.kind,
        seeds,
        singular_values_rad_per_v: plan.drivability.singular_values_rad_per_v.clone(),
        rank: plan.drivability.rank,
        control: s.six_axis.control,
        drivable: (0..6)
            .filter(|k| plan.drivability.reach[*k] >= MIN_REACH)
            .map(|k| AXIS_NAMES[k])
            .collect(),
        axes,
    })
}

/// The study as a text table: per axis, the identified model and the
/// smoother's best / held-out velocity errors of both filter kinds for each
/// update model.
pub fn table(x: &SixAxisSummary) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "six-axis estimation on the {:?} stage ({} seeds + {} held out); drive map singular values [rad/V]: {}; drivable: {}",
        x.plant,
        x.seeds,
        x.seeds,
        x.singular_values_rad_per_v
            .iter()
            .map(|v| format!("{v:.3e}"))
            .collect::<Vec<_>>()
            .join(" "),
        x.drivable.join(", ")
    );
    let _ = writeln!(
        t,
        "{:<4} {:<6} {:>10} {:>9} {:>9} {:>10} {:>10} | {:<13} {:>10} {:>10} {:>10} {:>10} | {:>9} {:>9}",
        "axis",
        "driven",
        "f_id Hz",
        "f_lin Hz",
        "zeta_id",
        "a [rad]",
        "p-p [rad]",
        "update",
        "axis best",
        "axis held",
        "12st best",
        "12st held",
        "axis rms",
        "12st rms"
    );
    for a in &x.axes {
        let mut first = true;
        let updates: Vec<UpdateModel> = {
            let mut u: Vec<UpdateModel> = a.results.iter().map(|r| r.update).collect();
            u.dedup();
            u
        };
        for u in updates {
            let find = |kind: &str| {
                a.results
                    .iter()
                    .find(|r| r.update == u && r.filter == kind && r.estimator == "smoother")
            };
            let get = |kind: &str, held: bool| {
                find(kind).map_or(
                    f64::NAN,
                    |r| if held { r.heldout_best_ppm } else { r.best_ppm },
                )
            };
            let rms = |kind: &str| find(kind).map_or(f64::NAN, |r| r.rms_error_rad_s);
            let head = if first {
                format!(
                    "{:<4} {:<6} {:>10.3} {:>9.3} {:>9.5} {:>10.3e} {:>10.3e}",
                    a.axis,
                    if a.driven { "yes" } else { "no" },
                    a.identified.natural_freq_hz,
                    a.linear_hz,
                    a.identified.damping_ratio,
                    a.amplitude_rad,
                    a.motion_pp_rad
                )
            } else {
                format!("{:<70}", "")
            };
            first = false;
            let _ = writeln!(
                t,
                "{head} | {:<13} {:>10.0} {:>10.0} {:>10.0} {:>10.0} | {:>9.2e} {:>9.2e}",
                crate::record::update_name(u),
                get("per_axis", false),
                get("per_axis", true),
                get("coupled", false),
                get("coupled", true),
                rms("per_axis"),
                rms("coupled")
            );
        }
    }
    let _ = writeln!(
        t,
        "(smoother's cycle-averaged relative velocity error [ppm]: best phase, mean over seeds; held = phases chosen on the main seeds, measured on the held-out ones; axis = six per-axis 2-state filters, 12st = coupled 12-state filter; same runs; NaN: no phase faster than min_speed_fraction of a·ω; rms = RMS velocity error at the slow samples [rad/s])"
    );
    if let Some(c) = x.control {
        let _ = writeln!(
            t,
            "tracking RMS of theta - r per driven axis and update model in the loop (control = {c:?}):"
        );
        for a in &x.axes {
            for tr in a.tracking.iter().flatten() {
                let _ = writeln!(
                    t,
                    "  {:<3} {:<13} {:>9.3e} rad",
                    a.axis,
                    crate::record::update_name(tr.update),
                    tr.rms_rad
                );
            }
        }
    }
    t
}

/// One seed's output: phase statistics, peak-to-peak motion per axis, and
/// the gyro calibrations (empty without `[gyro] enabled`).
/// One seed: statistics, motion p-p per axis, gyro calibration rows and
/// tracking RMS per update model and axis.
type SeedOut = (SeedStats, [f64; 6], Vec<Cal3Seed>, Vec<[f64; 6]>);

/// The three-axis gyro of `s` (`[gyro]`, the same for all three axes).
pub fn gyro3(s: &Scene) -> Gyro3 {
    let g = &s.gyro;
    Gyro3 {
        scale_v_per_rad_s: [g.scale_v_per_rad_s; 3],
        bias_v: [g.bias_v; 3],
        noise_density_v_per_sqrt_hz: [g.noise_density_v_per_sqrt_hz; 3],
        bandwidth_hz: g.bandwidth_hz,
        sample_rate_hz: g.sample_rate_hz,
        clock_ppm: g.clock_ppm,
        cross_axis: g.cross_axis,
        misalignment_rad: g.misalignment_rad,
        ..Gyro3::default()
    }
}

/// What one seed's gyro calibration regresses on: the gyro's own samples in
/// the window (times and the three outputs), the excited rotation axes (the
/// regressors) and the HAC lag.
struct CalInput {
    /// Rotation axes (indices 3..6) with a drive of their own, ascending.
    excited: Vec<usize>,
    /// Stage times of the gyro samples in the window [s].
    times_s: Vec<f64>,
    /// Gyro outputs x, y, z at those times [V].
    gyro_v: [Vec<f64>; 3],
    /// Newey–West lag [gyro samples]: one period of the slowest regressor.
    lag: usize,
    /// Tick [s] and ticks per slow sample.
    tick_s: f64,
    ticks_per_sample: u64,
}

impl CalInput {
    fn new(s: &Scene, plan: &Plan, rec: &Recording) -> Self {
        let excited: Vec<usize> = plan
            .axes
            .iter()
            .filter(|a| a.driven && a.axis >= 3)
            .map(|a| a.axis)
            .collect();
        let (lo, hi) = window_s(s, plan);
        let kept: Vec<&GyroSample> = rec
            .gyro
            .iter()
            .filter(|g| g.time_s > lo && g.time_s < hi)
            .collect();
        let slowest = plan
            .axes
            .iter()
            .filter(|a| excited.contains(&a.axis))
            .map(|a| a.samples_per_cycle)
            .max()
            .unwrap_or(1) as f64;
        let lag = (slowest * s.timing.sample_period_s * s.gyro.sample_rate_hz).ceil() as usize;
        Self {
            excited,
            times_s: kept.iter().map(|g| g.time_s).collect(),
            gyro_v: std::array::from_fn(|i| kept.iter().map(|g| g.vout_v[i]).collect()),
            lag: lag.max(1),
            tick_s: plan.tick_s,
            ticks_per_sample: plan.ticks_per_sample,
        }
    }

    /// A true rate (per tick) at the gyro's times, interpolated linearly
    /// between ticks: the input the gyro itself sees (twin-sensors' gyro
    /// module docs), so the true-rate fit is exact up to rounding.
    fn truth_at(&self, truth: &dyn Fn(u64) -> f64) -> Vec<f64> {
        self.times_s
            .iter()
            .map(|&t| {
                let x = t / self.tick_s;
                let k = x.floor().max(0.0) as u64;
                let f = x - k as f64;
                truth(k) + f * (truth(k + 1) - truth(k))
            })
            .collect()
    }

    /// An estimator's rate at the gyro's times from its nodes: cubic
    /// Hermite between consecutive nodes `(tick, rate, d/dt rate)`, the
    /// derivative from the filter's own model with the input held over the
    /// interval's slow period (`deriv(node, period)`; every slow-sample
    /// instant is a node, so no interval straddles an input step: the rate's
    /// kinks at the held input's steps are respected). Error
    /// `≤ (ω h)⁴/384` of the amplitude for a node spacing `h ≤ T_s`.
    fn estimates_at(
        &self,
        ticks: &[u64],
        rate: &dyn Fn(usize) -> f64,
        deriv: &dyn Fn(usize, u64) -> f64,
    ) -> Vec<f64> {
        let ts = self.tick_s;
        self.times_s
            .iter()
            .map(|&t| {
                let b = ticks.partition_point(|&k| (k as f64) * ts < t);
                if b == 0 || b >= ticks.len() {
                    return f64::NAN;
                }
                let (ta, tb) = (ticks[b - 1] as f64 * ts, ticks[b] as f64 * ts);
                if tb == t {
                    let last = ticks.partition_point(|&k| (k as f64) * ts <= t) - 1;
                    return rate(last);
                }
                let period = (ticks[b] - 1) / self.ticks_per_sample;
                let h = tb - ta;
                let x = (t - ta) / h;
                let (x2, x3) = (x * x, x * x * x);
                (2.0 * x3 - 3.0 * x2 + 1.0) * rate(b - 1)
                    + (x3 - 2.0 * x2 + x) * h * deriv(b - 1, period)
                    + (-2.0 * x3 + 3.0 * x2) * rate(b)
                    + (x3 - x2) * h * deriv(b, period)
            })
            .collect()
    }

    /// Regresses each gyro output on `[1, regs...]` (eq. 21 per axis, with
    /// the cross-axis columns).
    fn fit(
        &self,
        filter: &'static str,
        update: Option<UpdateModel>,
        regs: &[Vec<f64>],
    ) -> Result<Cal3Seed, SixAxisError> {
        let n = self.times_s.len();
        if regs.len() != self.excited.len() || regs.iter().any(|r| r.len() != n) {
            return Err(SixAxisError::Setup(format!(
                "gyro calibration ({filter}): the estimates do not cover the window's {n} gyro samples"
            )));
        }
        let ones = vec![1.0; n];
        let mut cols: Vec<&[f64]> = vec![&ones];
        cols.extend(regs.iter().map(Vec::as_slice));
        let mut row = Cal3Seed {
            filter,
            update,
            k: [[f64::NAN; 3]; 3],
            k_std: [[f64::NAN; 3]; 3],
            b: [f64::NAN; 3],
            b_std: [f64::NAN; 3],
            leak: None,
            points: n,
            lag: self.lag,
        };
        for i in 0..3 {
            let f = least_squares_hac(&cols, &self.gyro_v[i], self.lag).ok_or_else(|| {
                SixAxisError::Setup(format!(
                    "gyro calibration ({filter}): output {i}: singular or non-finite regression (are two driven rotation axes at one frequency?)"
                ))
            })?;
            row.b[i] = f.coef[0];
            row.b_std[i] = f.std[0];
            for (c, &j) in self.excited.iter().enumerate() {
                row.k[i][j - 3] = f.coef[1 + c];
                row.k_std[i][j - 3] = f.std[1 + c];
            }
        }
        Ok(row)
    }

    /// The error the true motion of the NOT excited rotation axes puts into
    /// the fit: each such rate `ω_u` regressed (true rates) on the design
    /// `[1, ω_excited...]` gives `c_u`, and output `i`'s estimates move by
    /// `K_iu c_u` (`K` the true matrix): `(ΔK [V/(rad/s)], Δb [V], RMS of
    /// the three true rates [rad/s])`.
    fn leak(&self, s: &Scene, truth: &dyn Fn(u64, usize) -> f64) -> Result<Leak, SixAxisError> {
        let k_true = gyro3(s).sensitivity_matrix();
        let n = self.times_s.len();
        let ones = vec![1.0; n];
        let rates: Vec<Vec<f64>> = (3..6).map(|j| self.truth_at(&|k| truth(k, j))).collect();
        let mut cols: Vec<&[f64]> = vec![&ones];
        cols.extend(self.excited.iter().map(|&j| rates[j - 3].as_slice()));
        let mut dk = [[0.0; 3]; 3];
        let mut db = [0.0; 3];
        for u in (3..6).filter(|u| !self.excited.contains(u)) {
            let f = least_squares_hac(&cols, &rates[u - 3], 0).ok_or_else(|| {
                SixAxisError::Setup("gyro calibration: singular design of the true rates".into())
            })?;
            for i in 0..3 {
                db[i] += k_true[(i, u - 3)] * f.coef[0];
                for (c, &j) in self.excited.iter().enumerate() {
                    dk[i][j - 3] += k_true[(i, u - 3)] * f.coef[1 + c];
                }
            }
        }
        let rms = std::array::from_fn(|a| {
            (rates[a].iter().map(|w| w * w).sum::<f64>() / n.max(1) as f64).sqrt()
        });
        Ok((dk, db, rms))
    }
}

/// `(ΔK, Δb, RMS true rates)` of [`CalInput::leak`].
type Leak = ([[f64; 3]; 3], [f64; 3], [f64; 3]);

/// The calibration window `(start, end)` [s]: the last
/// `metrics.averaged_cycles` periods of the slowest drive (that axis's phase
/// metrics window), or the whole run if shorter; gyro samples strictly
/// inside it are regressed.
fn window_s(s: &Scene, plan: &Plan) -> (f64, f64) {
    let max_ns = plan
        .axes
        .iter()
        .filter(|a| a.driven)
        .map(|a| a.samples_per_cycle as u64)
        .max()
        .unwrap_or(1);
    let total = plan.total_samples;
    let len = (u64::from(s.metrics.averaged_cycles) * max_ns).min(total);
    let ts = plan.ticks_per_sample as f64 * plan.tick_s;
    ((total - len) as f64 * ts, total as f64 * ts)
}

/// One seed's fit of one rate source.
#[derive(Debug, Clone)]
struct Cal3Seed {
    filter: &'static str,
    update: Option<UpdateModel>,
    /// `K̂` (NaN where not identifiable) [V/(rad/s)].
    k: [[f64; 3]; 3],
    /// Its HAC standard errors.
    k_std: [[f64; 3]; 3],
    /// `b̂` [V].
    b: [f64; 3],
    /// Its HAC standard errors [V].
    b_std: [f64; 3],
    /// The true-rate source only: the not-excited axes' leak.
    leak: Option<Leak>,
    /// Gyro samples regressed.
    points: usize,
    /// HAC lag [gyro samples].
    lag: usize,
}

/// `summary.json` `"six_axis"."calibration3"`: the three-axis gyro's
/// sensitivity matrix calibrated on the stage.
///
/// # Model and method
/// Per gyro output `i` (x, y, z), `v_i = b_i + Σ_j K_ij ω_j` (eq. 21 with
/// the cross-axis columns; `K = diag(scale) (I + S) Rᵀ`, `Gyro3`'s
/// definition), `ω` the platform's body rates about x, y, z. Each output,
/// at the gyro's OWN sample times in the window (`window_s`; raw samples,
/// not interpolated), is regressed by ordinary least squares on a constant
/// and the smoothed rate estimates of the EXCITED rotation axes (those with
/// a drive of their own, at distinct frequencies so the regressors are not
/// collinear), carried to the gyro's times by `CalInput::estimates_at`
/// (Hermite with the filter's model slope). Why not the estimator's node
/// times: the held input puts a kink in the true rate at every slow sample,
/// and a cubic through gyro samples across it biases the gain by ~+3700 ppm
/// at 40 kHz. Why not cycle-averaged phases: the excited axes run on
/// different clocks, so no single phase clock averages both; and a smoothed
/// estimate is a conditional mean whose error is uncorrelated with it, so
/// regressing on it does not attenuate the slope (no errors-in-variables
/// bias to average away; a systematic estimator error does bias it).
/// Standard errors are Newey–West over one period of the slowest regressor:
/// the smoother's errors are correlated over many samples.
///
/// # Identifiability
/// A column `K_·j` is estimated only if axis `j` is excited. The paper's
/// stage cannot be driven about z (rank-3 drive: z, rx, ry), so the rz
/// column is not identifiable; its motion (exactly zero on the symmetric
/// stage, small where coupling moves it) enters the other columns and the
/// biases as `K_iz c` (`c`: the true ωz regressed on the design), reported
/// as `leak_k_ppm` / `leak_bias_v`.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration3 {
    /// The regressors (excited rotation axes).
    pub regressors: Vec<&'static str>,
    /// Slow samples regressed per seed.
    pub window_samples: usize,
    /// Newey–West lag [samples].
    pub hac_lag: usize,
    /// Seeds calibrated (main and held-out: all independent).
    pub seeds: usize,
    /// The true `K` (rows: outputs x, y, z; columns: rates about x, y, z)
    /// [V/(rad/s)].
    pub k_true: [[f64; 3]; 3],
    /// The true biases [V].
    pub bias_true_v: [f64; 3],
    /// Per-axis scale the ppm are relative to [V/(rad/s)].
    pub scale_v_per_rad_s: [f64; 3],
    /// `identifiable[i][j]`: column `j` excited.
    pub identifiable: [[bool; 3]; 3],
    /// The gyro's output noise std per sample [V].
    pub noise_std_v: [f64; 3],
    /// RMS true rate about x, y, z over the window (mean over seeds) [rad/s].
    pub rate_rms_rad_s: [f64; 3],
    /// Mean over seeds of the not-excited axes' leak into `K̂` [ppm of scale].
    pub leak_k_ppm: [[f64; 3]; 3],
    /// ... and into `b̂` [V].
    pub leak_bias_v: [f64; 3],
    /// One row per rate source.
    pub rows: Vec<Calibration3Row>,
}

/// One rate source's calibration over the seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration3Row {
    /// `"truth"` (the true rates), `"analog"` / `"analog_coupled"` (per-axis
    /// / coupled smoother, analog samples only), `"per_axis"`, `"coupled"`
    /// (with threshold updates).
    pub filter: &'static str,
    /// Threshold update model (`None` for the true rates).
    pub update: Option<UpdateModel>,
    /// The true `K` [V/(rad/s)].
    pub k_true: [[f64; 3]; 3],
    /// Mean over seeds of `K̂` (NaN = null: not identifiable) [V/(rad/s)].
    pub k_est: [[f64; 3]; 3],
    /// Mean over seeds of the regression's (HAC) standard error of `K̂`.
    pub k_std: [[f64; 3]; 3],
    /// Standard deviation of `K̂` over the seeds.
    pub k_std_seeds: [[f64; 3]; 3],
    /// Mean error `K̂ − K` [ppm of the output's scale].
    pub k_error_ppm: [[f64; 3]; 3],
    /// RMS over seeds of the error [ppm of scale].
    pub k_rms_error_ppm: [[f64; 3]; 3],
    /// `k_std` [ppm of scale].
    pub k_std_ppm: [[f64; 3]; 3],
    /// `identifiable[i][j]`: column `j` excited.
    pub identifiable: [[bool; 3]; 3],
    /// The true biases [V].
    pub bias_true_v: [f64; 3],
    /// Mean over seeds of `b̂` [V].
    pub bias_est_v: [f64; 3],
    /// Mean regression standard error of `b̂` [V].
    pub bias_std_v: [f64; 3],
    /// Standard deviation of `b̂` over the seeds [V].
    pub bias_std_seeds_v: [f64; 3],
    /// Mean error `b̂ − b` [V].
    pub bias_error_v: [f64; 3],
    /// RMS over seeds of the bias error [V].
    pub bias_rms_error_v: [f64; 3],
    /// Seeds.
    pub seeds: usize,
}

fn summarise3(s: &Scene, plan: &Plan, seeds: &[&[Cal3Seed]]) -> Result<Calibration3, SixAxisError> {
    let g = gyro3(s);
    let km = g.sensitivity_matrix();
    let k_true: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| km[(i, j)]));
    let scale = g.scale_v_per_rad_s;
    let noise_std_v = GyroSampler::new(g)
        .map_err(|e| SixAxisError::Setup(format!("gyro: {e}")))?
        .noise_std_v();
    let excited: Vec<usize> = plan
        .axes
        .iter()
        .filter(|a| a.driven && a.axis >= 3)
        .map(|a| a.axis)
        .collect();
    let identifiable = std::array::from_fn(|_| std::array::from_fn(|j| excited.contains(&(3 + j))));
    let first = seeds.first().copied().unwrap_or(&[]);
    let n = seeds.len();
    let nf = n.max(1) as f64;
    let m3 = |f: &dyn Fn(usize, usize) -> f64| -> [[f64; 3]; 3] {
        std::array::from_fn(|i| std::array::from_fn(|j| f(i, j)))
    };
    let m1 = |f: &dyn Fn(usize) -> f64| -> [f64; 3] { std::array::from_fn(f) };
    let mean_of =
        |v: &dyn Fn(&Cal3Seed) -> f64, r: usize| seeds.iter().map(|sd| v(&sd[r])).sum::<f64>() / nf;
    let sd_of = |v: &dyn Fn(&Cal3Seed) -> f64, r: usize| {
        let mu = mean_of(v, r);
        (seeds.iter().map(|sd| (v(&sd[r]) - mu).powi(2)).sum::<f64>() / (nf - 1.0).max(1.0)).sqrt()
    };
    let mut rows = Vec::with_capacity(first.len());
    for (r, head) in first.iter().enumerate() {
        if seeds.iter().any(|sd| {
            sd.get(r)
                .is_none_or(|x| x.filter != head.filter || x.update != head.update)
        }) {
            return Err(SixAxisError::Setup(
                "gyro calibration: seeds disagree on the rate sources".into(),
            ));
        }
        let ppm = |i: usize| 1e6 / scale[i].abs();
        rows.push(Calibration3Row {
            filter: head.filter,
            update: head.update,
            k_true,
            k_est: m3(&|i, j| mean_of(&|x| x.k[i][j], r)),
            k_std: m3(&|i, j| mean_of(&|x| x.k_std[i][j], r)),
            k_std_seeds: m3(&|i, j| sd_of(&|x| x.k[i][j], r)),
            k_error_ppm: m3(&|i, j| mean_of(&|x| x.k[i][j] - k_true[i][j], r) * ppm(i)),
            k_rms_error_ppm: m3(&|i, j| {
                mean_of(&|x| (x.k[i][j] - k_true[i][j]).powi(2), r).sqrt() * ppm(i)
            }),
            k_std_ppm: m3(&|i, j| mean_of(&|x| x.k_std[i][j], r) * ppm(i)),
            identifiable,
            bias_true_v: g.bias_v,
            bias_est_v: m1(&|i| mean_of(&|x| x.b[i], r)),
            bias_std_v: m1(&|i| mean_of(&|x| x.b_std[i], r)),
            bias_std_seeds_v: m1(&|i| sd_of(&|x| x.b[i], r)),
            bias_error_v: m1(&|i| mean_of(&|x| x.b[i] - g.bias_v[i], r)),
            bias_rms_error_v: m1(&|i| mean_of(&|x| (x.b[i] - g.bias_v[i]).powi(2), r).sqrt()),
            seeds: n,
        });
    }
    let leaks: Vec<&Leak> = seeds
        .iter()
        .filter_map(|sd| sd.iter().find_map(|x| x.leak.as_ref()))
        .collect();
    let lf = leaks.len().max(1) as f64;
    let leak_k_ppm = m3(&|i, j| {
        if identifiable[i][j] {
            leaks.iter().map(|l| l.0[i][j]).sum::<f64>() / lf * 1e6 / scale[i].abs()
        } else {
            f64::NAN
        }
    });
    Ok(Calibration3 {
        regressors: excited.iter().map(|&j| AXIS_NAMES[j]).collect(),
        window_samples: seeds
            .first()
            .and_then(|sd| sd.first())
            .map_or(0, |x| x.points),
        hac_lag: seeds.first().and_then(|sd| sd.first()).map_or(0, |x| x.lag),
        seeds: n,
        k_true,
        bias_true_v: g.bias_v,
        scale_v_per_rad_s: scale,
        identifiable,
        noise_std_v,
        rate_rms_rad_s: m1(&|a| leaks.iter().map(|l| l.2[a]).sum::<f64>() / lf),
        leak_k_ppm,
        leak_bias_v: m1(&|i| leaks.iter().map(|l| l.1[i]).sum::<f64>() / lf),
        rows,
    })
}

/// The gyro calibration as a text table: per rate source, the mean error of
/// every identifiable `K` entry (ppm of scale) with its regression standard
/// error, and the bias errors.
pub fn table3(c: &Calibration3) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let axes = ["x", "y", "z"];
    let cols: Vec<usize> = (0..3).filter(|j| c.identifiable[0][*j]).collect();
    let missing: Vec<&str> = (0..3)
        .filter(|j| !c.identifiable[0][*j])
        .map(|j| ["rx", "ry", "rz"][j])
        .collect();
    let _ = writeln!(
        t,
        "gyro sensitivity matrix v = b + K w, regressed on the estimated {} rates at the gyro's own {} samples per seed ({} seeds, HAC lag {} samples); columns not identifiable (axis not driven): {}",
        c.regressors.join(", "),
        c.window_samples,
        c.seeds,
        c.hac_lag,
        if missing.is_empty() {
            "none".to_owned()
        } else {
            missing.join(", ")
        }
    );
    let _ = writeln!(
        t,
        "K_true [V/(rad/s)] rows x,y,z: {}; rate RMS [rad/s] x,y,z: {:.3e} {:.3e} {:.3e}; gyro noise {:.2e} V/sample",
        c.k_true
            .iter()
            .map(|r| format!("[{:.6} {:.6} {:.6}]", r[0], r[1], r[2]))
            .collect::<Vec<_>>()
            .join(" "),
        c.rate_rms_rad_s[0],
        c.rate_rms_rad_s[1],
        c.rate_rms_rad_s[2],
        c.noise_std_v[0]
    );
    let mut head = format!("{:<15} {:<13}", "rates", "update");
    for i in 0..3 {
        for &j in &cols {
            let _ = write!(head, " {:>17}", format!("K{}{} ppm", axes[i], axes[j]));
        }
    }
    for a in axes {
        let _ = write!(head, " {:>12}", format!("b{a} uV"));
    }
    let _ = writeln!(t, "{head}");
    for r in &c.rows {
        let mut line = format!(
            "{:<15} {:<13}",
            r.filter,
            r.update.map_or("-", crate::record::update_name)
        );
        for i in 0..3 {
            for &j in &cols {
                let _ = write!(
                    line,
                    " {:>17}",
                    format!(
                        "{:+.0}/{:.0}/{:.0}",
                        r.k_error_ppm[i][j], r.k_rms_error_ppm[i][j], r.k_std_ppm[i][j]
                    )
                );
            }
        }
        for i in 0..3 {
            let _ = write!(
                line,
                " {:>12}",
                format!(
                    "{:+.1}/{:.1}",
                    r.bias_error_v[i] * 1e6,
                    r.bias_rms_error_v[i] * 1e6
                )
            );
        }
        let _ = writeln!(t, "{line}");
    }
    let _ = writeln!(
        t,
        "(K: mean / RMS over seeds of K_est - K_true, and the regression's HAC standard error of one seed, in ppm of the output's scale; b: mean / RMS of b_est - b_true in uV; truth = the true rates; analog = smoothers without threshold updates; rz leak (true rz motion into the fit): K {} ppm, b {} uV)",
        c.leak_k_ppm
            .iter()
            .flat_map(|r| cols.iter().map(move |&j| format!("{:+.2}", r[j])))
            .collect::<Vec<_>>()
            .join(" "),
        c.leak_bias_v
            .iter()
            .map(|b| format!("{:+.3}", b * 1e6))
            .collect::<Vec<_>>()
            .join(" ")
    );
    t
}

/// The four leg voltages the coupled filter assumes over slow period
/// `period` (the driven axes' feedforward through their patterns) [V].
fn coupled_input(plan: &Plan, period: u64) -> [f64; 4] {
    let mut u = [0.0; 4];
    for ap in plan.axes.iter().filter(|a| a.driven) {
        let uj = ap.feedforward_v[(period % ap.samples_per_cycle as u64) as usize];
        for (uk, pk) in u.iter_mut().zip(&ap.pattern) {
            *uk += pk * uj;
        }
    }
    u
}
