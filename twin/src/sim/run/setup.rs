//! Setting up a one-axis run: its streams, the true plant with its
//! disturbance, the sensors, the detectors, the controller and the filter
//! (in that order: the order of the random draws).

use std::sync::Arc;

use twin_estimation::augmented::{AugmentedKalman, NA};
use twin_estimation::control::Ilc;
use twin_estimation::hysteresis::{HysteresisKalman, NH};
use twin_estimation::late::LateEventFilter;
use twin_estimation::metrics::PhaseClock;
use twin_estimation::{EstimationError, ThresholdEvent, ThresholdKalman};
use twin_mechanics::stage::BodyPose;
use twin_mechanics::{ModalAxis, ModalPlant, ModalPlantConfig, PeriodicDisturbance};
use twin_sensors::{
    AnalogSensor, Crossing, GyroSample, GyroSampler, SensorError, ThresholdDetector,
};

use crate::model::axis::{DivergenceLimit, PdLaw, periodic_disturbance};
use crate::model::capacitive::CapacitiveThresholds;
use crate::model::derived::Derived;
use crate::model::filter::{
    augmented_config, filter_config, hysteresis_config, initial_augmented, initial_estimate,
    initial_hysteresis, initial_input_bias, input_bias_config,
};
use crate::scene::{Case, ControlKind, Scene, ThresholdSensor, UpdateModel};
use crate::sim::run::filter::RunFilter;
use crate::sim::run::output::{FilterKind, MAX_READOUT_SAMPLES, RunError, RunSpec};
use crate::sim::run::plant::AxisPlant;
use crate::sim::streams::Streams;
use crate::sim::window::{KeptCycles, TrackingRms};

/// What a run is asked for.
#[derive(Debug, Clone, Copy)]
pub(super) struct Ask<'a> {
    pub(super) s: &'a Scene,
    pub(super) d: &'a Derived,
    pub(super) case: &'a Case,
    pub(super) spec: &'a RunSpec,
    pub(super) kind: FilterKind,
}

impl Ask<'_> {
    pub(super) fn estimation(&self, source: EstimationError) -> RunError {
        RunError::Estimation {
            case: self.case.id.clone(),
            seed: self.spec.seed_index,
            source,
        }
    }
    pub(super) fn sensor(&self, sensor: &'static str, source: SensorError) -> RunError {
        RunError::Sensor {
            case: self.case.id.clone(),
            sensor,
            source,
        }
    }
}

/// A one-axis run in progress: everything [`setup`] built, and what the
/// slow periods have logged so far.
pub(super) struct OneAxisRun<'a, P, F> {
    pub(super) ask: Ask<'a>,
    pub(super) rng: Streams,
    pub(super) plant: P,
    /// Half the platform's x side (stage plants), else 1 [m].
    pub(super) edge_m: f64,
    /// Stage plants: per axis `(min, max)` over the kept cycles' ticks.
    pub(super) span: Option<[(f64, f64); 6]>,
    pub(super) analog: AnalogSensor,
    pub(super) detector: ThresholdDetector,
    pub(super) cap: Option<CapacitiveThresholds>,
    pub(super) gyro: Option<GyroSampler>,
    pub(super) filter: F,
    pub(super) kept: KeptCycles,
    pub(super) pd: PdLaw,
    pub(super) ilc: Option<Ilc>,
    pub(super) limit: DivergenceLimit,
    pub(super) total_samples: u64,
    /// The true state at every tick (16 bytes a tick): late events and the
    /// metrics look truth up by tick.
    pub(super) truth: Vec<[f64; 2]>,
    /// The nominal input of every slow period [V].
    pub(super) inputs: Vec<f64>,
    pub(super) gyro_samples: Vec<GyroSample>,
    pub(super) crossings: Vec<Crossing>,
    pub(super) events: Vec<ThresholdEvent>,
    pub(super) late: Vec<ThresholdEvent>,
    pub(super) tracking: TrackingRms,
    pub(super) pose_log: Vec<(u64, [f64; 6])>,
    pub(super) body_log: Vec<(u64, Vec<BodyPose>)>,
    /// First slow sample whose body poses the 3D recording draws.
    pub(super) body_from: u64,
}

/// Builds the run's streams, disturbance and plant, then the rest of the
/// run on that plant ([`OneAxisRun::new`]), runs every slow period and
/// finishes. Stage plants start at rest at r(0), on their static shape (the
/// rapier stage settled there before tick 0, see `StageModel::drive`).
pub(super) fn run(ask: Ask<'_>) -> Result<crate::sim::run::output::RunOutput, RunError> {
    let (s, d) = (ask.s, ask.d);
    let case = || ask.case.id.clone();
    let mut rng = Streams::new(s.base_seed, ask.spec.seed_index);
    let periodic =
        periodic_disturbance(s, &mut rng.disturbance, d.disturbance_scale_v).map_err(|source| {
            RunError::Mechanics {
                case: case(),
                source,
            }
        })?;
    let hysteresis_v = s.plant.hysteresis_fraction * d.disturbance_scale_v;
    match &d.stage {
        None => {
            let plant = modal_plant(s, d, hysteresis_v, periodic).map_err(|source| {
                RunError::Mechanics {
                    case: case(),
                    source,
                }
            })?;
            with_filter(ask, rng, plant)
        }
        Some(m) => {
            let plant = m
                .drive(
                    d.true_input_psd_v2_s,
                    hysteresis_v,
                    periodic,
                    d.reference_rad[0],
                )
                .map_err(|source| RunError::Stage {
                    case: case(),
                    source,
                })?;
            with_filter(ask, rng, plant)
        }
    }
}

/// The rest of the run on `plant`, with the filter `ask.kind`.
fn with_filter<P: AxisPlant>(
    ask: Ask<'_>,
    rng: Streams,
    plant: P,
) -> Result<crate::sim::run::output::RunOutput, RunError> {
    match ask.kind {
        FilterKind::TwoState => OneAxisRun::new(ask, rng, plant, two_state)?.run(),
        FilterKind::AugmentedGain => OneAxisRun::new(ask, rng, plant, augmented)?.run(),
        FilterKind::InputBias => OneAxisRun::new(ask, rng, plant, input_bias)?.run(),
        FilterKind::Hysteresis => OneAxisRun::new(ask, rng, plant, hysteresis)?.run(),
    }
}

/// The modal plant of `[plant]`, at r(0) at rest.
fn modal_plant(
    s: &Scene,
    d: &Derived,
    hysteresis_v: f64,
    periodic: PeriodicDisturbance,
) -> Result<ModalPlant, twin_mechanics::MechanicsError> {
    ModalPlant::new(ModalPlantConfig {
        axis: ModalAxis {
            natural_freq_hz: s.plant.natural_freq_hz,
            damping_ratio: s.plant.damping_ratio,
            gain_rad_per_v: s.plant.gain_rad_per_v,
        },
        tick_s: d.tick_s,
        random_psd_v2_s: d.true_input_psd_v2_s,
        hysteresis_v,
        periodic,
        initial_angle_rad: d.reference_rad[0],
        initial_rate_rad_s: 0.0,
    })
}

impl<'a, P: AxisPlant, F: RunFilter> OneAxisRun<'a, P, F> {
    /// The sensors, detectors, controller and filter (`filter` builds it)
    /// on `plant`, and the plant's state at tick 0 observed.
    fn new(
        ask: Ask<'a>,
        mut rng: Streams,
        plant: P,
        filter: fn(Ask<'_>) -> Result<F, RunError>,
    ) -> Result<Self, RunError> {
        let (s, d, spec) = (ask.s, ask.d, ask.spec);
        let edge_m = d
            .stage
            .as_ref()
            .map_or(1.0, |m| 0.5 * m.params.platform_x_m);
        let analog = AnalogSensor::new(1.0 + ask.case.analog_gain_error, d.analog_noise_std_rad)
            .map_err(|e| ask.sensor("analog sensor", e))?;
        let with_thresholds = spec.update != UpdateModel::None;
        let capacitive = with_thresholds && s.thresholds.sensor == ThresholdSensor::Capacitive;
        let levels = if with_thresholds && !capacitive {
            s.thresholds.levels_rad.clone()
        } else {
            Vec::new()
        };
        let mut detector =
            ThresholdDetector::new(levels).map_err(|e| ask.sensor("threshold detector", e))?;
        let cap = capacitive_thresholds(ask, capacitive)?;
        let mut gyro = if s.gyro.enabled {
            Some(
                GyroSampler::new(crate::model::gyro::gyro3(s))
                    .map_err(|e| ask.sensor("gyro", e))?,
            )
        } else {
            None
        };
        let filter = filter(ask)?;
        let ns = d.samples_per_cycle;
        let clock = PhaseClock {
            ticks_per_sample: d.ticks_per_sample,
            samples_per_cycle: ns as u64,
        };
        let cycles = u64::from(s.metrics.cycles);
        let kept = KeptCycles::last(clock, cycles, u64::from(s.metrics.averaged_cycles));
        let pd = PdLaw::new(s, s.control.pd.kp_v_per_rad, s.control.pd.kd_v_s_per_rad);
        let ilc = match ask.case.control {
            ControlKind::Ilc => {
                let init = if s.control.ilc.start_from_feedforward {
                    d.feedforward_v.clone()
                } else {
                    vec![0.0; ns]
                };
                let gain = spec.ilc_gain_v_per_rad.unwrap_or(0.0);
                let empty = || RunError::EmptyIlcPeriod {
                    case: ask.case.id.clone(),
                };
                let ilc = Ilc::new(ns, gain, init).ok_or_else(empty)?;
                Some(match s.control.ilc.learned_harmonics {
                    None => ilc,
                    Some(h) => ilc.with_learned_harmonics(h as usize).ok_or_else(empty)?,
                })
            }
            _ => None,
        };
        let limit = DivergenceLimit::new(d.amplitude_rad.max(s.reference.max_rad.abs()));
        let total_samples = cycles * ns as u64;
        let mut truth = Vec::with_capacity((total_samples * d.ticks_per_sample + 1) as usize);
        truth.push([plant.angle_rad(), plant.rate_rad_s()]);
        let mut crossings = Vec::new();
        detector.observe(0, plant.angle_rad(), &mut crossings);
        let mut gyro_samples = Vec::new();
        if let Some(g) = gyro.as_mut() {
            g.observe_tick(0, 0.0, plant.gyro_rates(), &mut rng.gyro, &mut gyro_samples)
                .map_err(|e| ask.sensor("gyro", e))?;
        }
        Ok(Self {
            ask,
            rng,
            plant,
            edge_m,
            span: None,
            analog,
            detector,
            cap,
            gyro,
            filter,
            kept,
            pd,
            ilc,
            limit,
            total_samples,
            truth,
            inputs: Vec::with_capacity(total_samples as usize),
            gyro_samples,
            crossings,
            events: Vec::new(),
            late: Vec::new(),
            tracking: TrackingRms::default(),
            pose_log: Vec::new(),
            body_log: Vec::new(),
            body_from: total_samples.saturating_sub(s.stage_window() as u64),
        })
    }

    /// Every slow period, then the smoothing and metrics.
    fn run(mut self) -> Result<crate::sim::run::output::RunOutput, RunError> {
        for m in 0..self.total_samples {
            self.step_period(m)?;
        }
        self.finish()
    }
}

/// The capacitive readout and peak detectors, when the thresholds are
/// capacitive (keeping the averaged cycles' readout for a recorded run).
fn capacitive_thresholds(
    ask: Ask<'_>,
    capacitive: bool,
) -> Result<Option<CapacitiveThresholds>, RunError> {
    let (s, d) = (ask.s, ask.d);
    match (&ask.spec.capacitive, capacitive) {
        (Some(tables), true) => {
            let mut c = CapacitiveThresholds::new(s, Arc::clone(tables)).map_err(|source| {
                RunError::Capacitive {
                    case: ask.case.id.clone(),
                    source,
                }
            })?;
            if ask.spec.keep_trace {
                let per_cycle = d.ticks_per_sample * d.samples_per_cycle as u64;
                let cycles = u64::from(s.metrics.cycles);
                let first = cycles - u64::from(s.metrics.averaged_cycles);
                // The ticks of the averaged cycles, (first, last] periods.
                c.keep_readout(
                    first * per_cycle + 1,
                    cycles * per_cycle + 1,
                    MAX_READOUT_SAMPLES,
                );
            }
            Ok(Some(c))
        }
        (None, true) => Err(RunError::MissingElectrodeTables {
            case: ask.case.id.clone(),
        }),
        _ => Ok(None),
    }
}

/// The 2-state filter at the initial estimate.
fn two_state(ask: Ask<'_>) -> Result<LateEventFilter<2, 1>, RunError> {
    let (s, d, update) = (ask.s, ask.d, ask.spec.update);
    let horizon = s.thresholds.capacitive.late_horizon_periods as usize;
    let est = |e| ask.estimation(e);
    let mut kf =
        ThresholdKalman::new(filter_config(s, d, update), initial_estimate(d), 0).map_err(est)?;
    if let Some(gate) = event_gate(s) {
        kf.set_event_gate(gate).map_err(est)?;
    }
    LateEventFilter::new(kf, horizon).map_err(est)
}

/// The input-bias filter at its initial estimate.
fn input_bias(ask: Ask<'_>) -> Result<LateEventFilter<3, 1>, RunError> {
    let (s, d, update) = (ask.s, ask.d, ask.spec.update);
    let horizon = s.thresholds.capacitive.late_horizon_periods as usize;
    let est = |e| ask.estimation(e);
    let cfg = input_bias_config(s, d, update).map_err(est)?;
    let mut kf = ThresholdKalman::new(cfg, initial_input_bias(s, d), 0).map_err(est)?;
    if let Some(gate) = event_gate(s) {
        kf.set_event_gate(gate).map_err(est)?;
    }
    LateEventFilter::new(kf, horizon).map_err(est)
}

/// The hysteresis filter at its initial estimate.
fn hysteresis(ask: Ask<'_>) -> Result<LateEventFilter<NH, 1, HysteresisKalman>, RunError> {
    let (s, d, update) = (ask.s, ask.d, ask.spec.update);
    let horizon = s.thresholds.capacitive.late_horizon_periods as usize;
    let est = |e| ask.estimation(e);
    let cfg = hysteresis_config(s, d, update).map_err(est)?;
    let mut kf = HysteresisKalman::new(cfg, initial_hysteresis(s, d), 0).map_err(est)?;
    if let Some(gate) = event_gate(s) {
        kf.set_event_gate(gate).map_err(est)?;
    }
    LateEventFilter::new(kf, horizon).map_err(est)
}

/// The gain-augmented filter at its initial estimate.
fn augmented(ask: Ask<'_>) -> Result<LateEventFilter<NA, 1, AugmentedKalman>, RunError> {
    let (s, d, update) = (ask.s, ask.d, ask.spec.update);
    let horizon = s.thresholds.capacitive.late_horizon_periods as usize;
    let est = |e| ask.estimation(e);
    let mut kf = AugmentedKalman::new(augmented_config(s, d, update), initial_augmented(s, d), 0)
        .map_err(est)?;
    if let Some(gate) = event_gate(s) {
        kf.set_event_gate(gate).map_err(est)?;
    }
    LateEventFilter::new(kf, horizon).map_err(est)
}

/// The event gate (`thresholds.capacitive.event_gate_nis`), for the
/// capacitive sensor only: its pulses can be doubled, spurious or mistimed;
/// the ideal detector's cannot, and gating them would drop the genuine
/// events a model mismatch makes improbable (e.g. the perfect update on
/// exact data), changing results the gate is not meant to touch.
pub(crate) fn event_gate(s: &Scene) -> Option<f64> {
    let gate = s.thresholds.capacitive.event_gate_nis;
    (s.thresholds.sensor == ThresholdSensor::Capacitive && gate > 0.0).then_some(gate)
}
