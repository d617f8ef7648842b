//! The six-axis stage behind a scene's `[stage]` table: building its
//! parameters and rapier configuration, its linearisation, the rx drive
//! plants of the run loop, and identifying the rx axis from the twin the way
//! a lab would (a free decay for `f_n, ζ`, a settled step for the gain).

use serde::Serialize;
use twin_mechanics::stage::modes::modal_analysis;
use twin_mechanics::stage::{
    AxisDrive, AxisDriveConfig, BodyPose, LinearPlant, Linearisation, MultiAxisPlant, RapierConfig,
    RapierPlant, StageParams, axis_static_gain, rx_pattern,
};
use twin_mechanics::{MechanicsError, PeriodicDisturbance};

use crate::scene::stage::{stage_params, steps_per_tick};
use crate::scene::{PlantKind, Scene, StageRapier, StageSection};

/// A failure to build or identify the stage.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// A stage parameter was rejected by the mechanics crate.
    #[error("stage: {0}")]
    Mechanics(#[from] MechanicsError),
    /// The free-decay fit of the rx axis failed.
    #[error("stage: identifying the rx axis: {0}")]
    Identify(#[source] twin_estimation::EstimationError),
    /// The rx free decay gave no damped oscillation.
    #[error(
        "stage: identifying the rx axis: the free decay gave f_n = {natural_freq_hz} Hz, zeta = {damping_ratio}"
    )]
    BadFit {
        /// Fitted natural frequency [Hz].
        natural_freq_hz: f64,
        /// Fitted damping ratio.
        damping_ratio: f64,
    },
}

/// The rapier configuration of `[stage.rapier]`, with `steps_per_tick`
/// steps per fast-clock tick.
pub fn rapier_config(r: &StageRapier, steps_per_tick: u32) -> RapierConfig {
    RapierConfig {
        step_s: r.step_s,
        steps_per_tick,
        substeps: r.substeps,
        pgs_iterations: r.pgs_iterations,
        compensate_numerical_damping: r.compensate_numerical_damping,
        ..RapierConfig::default()
    }
}

/// The stage a scene runs on: parameters, rapier settings, linearisation
/// and the rx drive pattern.
#[derive(Debug, Clone)]
pub struct StageModel {
    /// Which plant the run loop steps (`Rapier` or `Linearised`).
    pub kind: PlantKind,
    /// Stage parameters.
    pub params: StageParams,
    /// Rapier configuration (tick = the scene's `T_t`).
    pub config: RapierConfig,
    /// The linearisation about rest.
    pub lin: Linearisation,
    /// Per-leg voltage per volt of the rx input.
    pub pattern: [f64; 4],
    /// Static displacement per volt of the rx input, all six axes `K⁻¹Bp`.
    pub static_gain: [f64; 6],
    /// The linearisation's rx mode `(f_n [Hz], ζ)`.
    pub rx_mode: (f64, f64),
    /// The linearisation's lowest mode frequency [Hz].
    pub slowest_mode_hz: f64,
    /// Fast-clock tick [s].
    pub tick_s: f64,
}

impl StageModel {
    /// The stage of a scene whose `[stage].plant` is not `"modal"`
    /// (`None` for the modal plant).
    ///
    /// # Errors
    /// [`StageError`] if the stage cannot be built or linearised.
    pub fn from_scene(s: &Scene) -> Result<Option<Self>, StageError> {
        let Some(st) = s.stage.as_ref() else {
            return Ok(None);
        };
        if st.plant == PlantKind::Modal {
            return Ok(None);
        }
        let tick_s = s.timing.tick_s();
        let spt = match st.plant {
            PlantKind::Rapier => steps_per_tick(tick_s, st.rapier.step_s).unwrap_or(1),
            _ => 1,
        };
        Self::build(st, tick_s, spt).map(Some)
    }

    /// Builds the stage of `st` stepped every `tick_s` with `spt` rapier
    /// steps per tick.
    ///
    /// # Errors
    /// [`StageError`] if the stage cannot be built or linearised.
    pub fn build(st: &StageSection, tick_s: f64, spt: u32) -> Result<Self, StageError> {
        let params = stage_params(st);
        let lin_config = rapier_config(&st.rapier, 1);
        let config = rapier_config(&st.rapier, spt);
        let lin = Linearisation::new(&params, &lin_config)?;
        let pattern = rx_pattern(&lin)?;
        let static_gain = axis_static_gain(&lin, &pattern)?;
        let modes = modal_analysis(&lin)?;
        let rx = modes[3];
        Ok(Self {
            kind: st.plant,
            params,
            config,
            lin,
            pattern,
            static_gain,
            rx_mode: (rx.freq_hz, rx.damping_ratio),
            slowest_mode_hz: modes
                .iter()
                .map(|m| m.freq_hz)
                .fold(f64::INFINITY, f64::min),
            tick_s,
        })
    }

    /// The rx drive of this stage with the given disturbances, at rest. The
    /// linearised plant starts at the static equilibrium whose rx angle is
    /// `initial_rx_rad` (all six axes `K⁻¹Bp · initial_rx_rad / g_rx`: the
    /// shape a held rx input gives, so an asymmetric stage starts on its
    /// coupled deflection), as the modal plant starts at `r(0)`. The rapier
    /// plant is brought there by [`RapierPlant::settle`] before tick 0: the
    /// held rx input `initial_rx_rad / g_rx` is ramped in by a raised cosine
    /// over 5 periods of the stage's slowest mode, then held for
    /// `12 / (ζ ω)` of its rx mode (the transient falls below e⁻¹² ≈ 6e-6;
    /// the rapier stage has no pose setter for its leg chains).
    ///
    /// # Errors
    /// [`StageError`] if the plant cannot be built.
    pub fn drive(
        &self,
        random_psd_v2_s: f64,
        hysteresis_v: f64,
        periodic: PeriodicDisturbance,
        initial_rx_rad: f64,
    ) -> Result<StageDrive, StageError> {
        let cfg = AxisDriveConfig {
            pattern: self.pattern,
            tick_s: self.tick_s,
            random_psd_v2_s,
            hysteresis_v,
            periodic,
        };
        Ok(match self.kind {
            PlantKind::Rapier => {
                let mut p = RapierPlant::new(&self.params, &self.config)?;
                let g = self.static_gain[3];
                if initial_rx_rad != 0.0 && g.is_finite() && g != 0.0 {
                    let u0 = initial_rx_rad / g;
                    let v = self.pattern.map(|k| k * u0);
                    let step_s = self.config.step_s;
                    let ramp = (5.0 / self.slowest_mode_hz / step_s).ceil() as u64;
                    let (f, z) = self.rx_mode;
                    let hold = (12.0 / (z * std::f64::consts::TAU * f) / step_s).ceil() as u64;
                    p.settle(&v, ramp, hold);
                }
                StageDrive::Rapier(Box::new(AxisDrive::new(p, cfg)?))
            }
            _ => {
                let mut p = LinearPlant::new(&self.lin, self.tick_s)?;
                let g = self.static_gain[3];
                if initial_rx_rad != 0.0 && g.is_finite() && g != 0.0 {
                    let pose = self.static_gain.map(|v| v * initial_rx_rad / g);
                    p.set_state(&pose, &[0.0; 6]);
                }
                StageDrive::Linear(Box::new(AxisDrive::new(p, cfg)?))
            }
        })
    }
}

/// The rx drive of a stage plant.
#[derive(Debug)]
pub enum StageDrive {
    /// The linearised plant.
    Linear(Box<AxisDrive<LinearPlant>>),
    /// The full rapier plant.
    Rapier(Box<AxisDrive<RapierPlant>>),
}

impl StageDrive {
    /// Applies hysteresis to a nominal input (once per control update).
    pub fn apply_hysteresis(&mut self, u: f64) -> f64 {
        match self {
            Self::Linear(p) => p.apply_hysteresis(u),
            Self::Rapier(p) => p.apply_hysteresis(u),
        }
    }
    /// Advances one tick.
    #[inline]
    pub fn advance<R: rand::Rng + ?Sized>(&mut self, u: f64, rng: &mut R) {
        match self {
            Self::Linear(p) => p.advance_tick_with(u, rng),
            Self::Rapier(p) => p.advance_tick_with(u, rng),
        }
    }
    /// Pose, six axes.
    pub fn pose(&self) -> [f64; 6] {
        match self {
            Self::Linear(p) => p.pose(),
            Self::Rapier(p) => p.pose(),
        }
    }
    /// Velocity, six axes.
    pub fn velocity(&self) -> [f64; 6] {
        match self {
            Self::Linear(p) => p.velocity(),
            Self::Rapier(p) => p.velocity(),
        }
    }
    /// Ticks advanced.
    pub fn tick(&self) -> u64 {
        match self {
            Self::Linear(p) => p.plant().tick(),
            Self::Rapier(p) => p.plant().tick(),
        }
    }
    /// The rapier plant: every body's true pose, in
    /// [`twin_mechanics::stage::display_geometry`]'s body order; `None` for
    /// the linearised plant (its legs are drawn from the linearisation).
    pub fn body_poses(&self) -> Option<Vec<BodyPose>> {
        match self {
            Self::Linear(_) => None,
            Self::Rapier(p) => Some(p.plant().body_poses()),
        }
    }
}

/// The rx axis identified from the twin.
#[derive(Debug, Clone, Serialize)]
pub struct Identified {
    /// The plant identified.
    pub plant: PlantKind,
    /// Natural frequency from the free decay [Hz].
    pub natural_freq_hz: f64,
    /// Its jackknife standard deviation [Hz].
    pub natural_freq_std_hz: f64,
    /// Damping ratio from the free decay.
    pub damping_ratio: f64,
    /// Its jackknife standard deviation.
    pub damping_ratio_std: f64,
    /// Static gain from a settled 1 V step [rad/V].
    pub gain_rad_per_v: f64,
    /// The linearisation's rx mode, for comparison [Hz].
    pub linear_rx_hz: f64,
    /// The linearisation's rx damping ratio, for comparison.
    pub linear_rx_zeta: f64,
    /// The linearisation's static rx gain `(K⁻¹Bp)_rx`, for comparison [rad/V].
    pub linear_gain_rad_per_v: f64,
    /// Free-decay samples fitted (at the slow rate).
    pub decay_samples: usize,
    /// Step length before the gain was read [s].
    pub step_settle_s: f64,
}

/// Identifies the rx axis of `model` from the twin itself: a free decay
/// from an initial rx rate (platform velocity along rx only, legs at rest:
/// what a tap does), recorded at the slow rate `sample_period_s` and fitted
/// with `twin_estimation::identify::free_decay`; then a 1 V step held for
/// 12 time constants `1/(ζω_n)` of the fitted model, its gain read as the
/// mean rx angle over the last 20 % of the step divided by 1 V. No noise or
/// disturbance is applied (a lab averages those out).
///
/// # Errors
/// [`StageError`] if a plant cannot be built or the fit fails.
pub fn identify(
    model: &StageModel,
    sample_period_s: f64,
    ticks_per_sample: u64,
    amplitude_rad: f64,
) -> Result<Identified, StageError> {
    let (f_lin, z_lin) = model.rx_mode;
    let w_lin = std::f64::consts::TAU * f_lin;
    // Free decay: until the envelope has fallen by 1e3 or 200 periods.
    let decay_s = (1e3_f64.ln() / (z_lin.max(1e-4) * w_lin)).min(200.0 / f_lin);
    let samples = (decay_s / sample_period_s).ceil() as usize + 1;
    let mut rate0 = [0.0; 6];
    rate0[3] = amplitude_rad.abs().max(1e-6) * w_lin;
    let y = record_axis(
        model,
        Some(&rate0),
        &[0.0; 4],
        3,
        1.0,
        samples,
        ticks_per_sample,
    )?;
    let fit =
        twin_estimation::identify::free_decay(&y, sample_period_s).map_err(StageError::Identify)?;
    let (fn_hz, zeta) = (fit.natural_freq_hz.value, fit.damping_ratio.value);
    if !(fn_hz.is_finite() && fn_hz > 0.0 && zeta.is_finite() && zeta > 0.0 && zeta < 1.0) {
        return Err(StageError::BadFit {
            natural_freq_hz: fn_hz,
            damping_ratio: zeta,
        });
    }
    let settle_s = 12.0 / (zeta * std::f64::consts::TAU * fn_hz);
    let step_samples = (settle_s / sample_period_s).ceil() as usize + 1;
    let ys = record_axis(
        model,
        None,
        &model.pattern,
        3,
        1.0,
        step_samples,
        ticks_per_sample,
    )?;
    let gain = tail_mean(&ys);
    Ok(Identified {
        plant: model.kind,
        natural_freq_hz: fn_hz,
        natural_freq_std_hz: fit.natural_freq_hz.std,
        damping_ratio: zeta,
        damping_ratio_std: fit.damping_ratio.std,
        gain_rad_per_v: gain,
        linear_rx_hz: f_lin,
        linear_rx_zeta: z_lin,
        linear_gain_rad_per_v: model.static_gain[3],
        decay_samples: y.len(),
        step_settle_s: (step_samples - 1) as f64 * sample_period_s,
    })
}

/// Records axis `j` of a fresh plant of `model` (`scale` × its pose: axis
/// units), `count` samples every `n` ticks from now, the leg voltages `v`
/// held: from rest, or after a tap (`tap_rate`: the platform's velocity, the
/// legs on their static shapes). The identification of the rx axis here and
/// of every axis of the six-axis study both record this way.
///
/// # Errors
/// [`MechanicsError`] if the plant cannot be built.
pub fn record_axis(
    model: &StageModel,
    tap_rate: Option<&[f64; 6]>,
    v: &[f64; 4],
    j: usize,
    scale: f64,
    count: usize,
    n: u64,
) -> Result<Vec<f64>, MechanicsError> {
    let mut out = Vec::with_capacity(count);
    match model.kind {
        PlantKind::Rapier => {
            let mut p = RapierPlant::new(&model.params, &model.config)?;
            if let Some(rate) = tap_rate {
                p.set_velocity_with_shapes(&model.lin, rate);
            }
            record(&mut p, v, j, scale, count, n, &mut out);
        }
        _ => {
            let mut p = LinearPlant::new(&model.lin, model.tick_s)?;
            if let Some(rate) = tap_rate {
                p.set_state(&[0.0; 6], rate);
            }
            record(&mut p, v, j, scale, count, n, &mut out);
        }
    }
    Ok(out)
}

/// Records axis `j` of `p` (times `scale`) every `n` ticks, `count` samples
/// from now, with the leg voltages `v` held.
fn record<P: MultiAxisPlant>(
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

/// A settled step's gain: the mean of the last 20 % of its samples.
pub fn tail_mean(ys: &[f64]) -> f64 {
    let tail = &ys[ys.len() - (ys.len() / 5).max(1)..];
    tail.iter().sum::<f64>() / tail.len() as f64
}
