//! One simulated run: a case of a scene, one threshold update model, one seed.
//!
//! Per slow period (DESIGN.md, "One slow period, as data flows"): the
//! controller computes the input from the last posterior; the plant advances
//! `N` ticks with it held while the threshold detector watches every tick; the
//! analog sensor samples at the period's end; the filter takes the period's
//! events in time order and then the analog sample.

use nalgebra::SVector;
use twin_estimation::augmented::{AugmentedKalman, NA};
use twin_estimation::control::{Ilc, Pd};
use twin_estimation::kalman::Gaussian;
use twin_estimation::late::LateEventFilter;
use twin_estimation::metrics::{PhaseAccumulator, PhaseClock, PhaseKey, PhaseStat};
use twin_estimation::smoother::rts_smooth;
use twin_estimation::{EstimationError, Node, NodeKind, ThresholdEvent, ThresholdKalman};
use twin_mechanics::{ModalAxis, ModalPlant, ModalPlantConfig, PeriodicDisturbance, Plant};
use twin_sensors::{AnalogSensor, Crossing, GyroSample, GyroSampler, ThresholdDetector};

use crate::model::capacitive::{CapacitiveSetup, CapacitiveThresholds};
use std::sync::Arc;

use crate::model::derived::Derived;
use crate::model::filter::{
    augmented_config, filter_config, initial_augmented, initial_estimate, threshold_event,
};
use crate::scene::{Case, ControlKind, Scene, ThresholdSensor, UpdateModel};
use crate::sim::phases::EventPhases;
use crate::sim::streams::Streams;

/// A failure of one run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The estimator failed numerically.
    #[error("case {case}, seed {seed}: estimation: {source}")]
    Estimation {
        /// Case id.
        case: String,
        /// Seed index.
        seed: u64,
        /// Cause.
        source: EstimationError,
    },
    /// The plant or a sensor could not be built.
    #[error("case {case}: setup: {message}")]
    Setup {
        /// Case id.
        case: String,
        /// Cause.
        message: String,
    },
    /// The closed loop diverged (e.g. an unstable ILC gain).
    #[error(
        "case {case}, seed {seed}: the closed loop diverged (|θ| > {limit_rad} rad at tick {tick})"
    )]
    Diverged {
        /// Case id.
        case: String,
        /// Seed index.
        seed: u64,
        /// Where.
        tick: u64,
        /// Limit [rad].
        limit_rad: f64,
    },
}

/// One row of a run's trace: a filter node with its truth and input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// The filter node.
    pub node: Node<2>,
    /// True `[θ, θ̇]` at the node.
    pub truth: [f64; 2],
    /// Smoothed estimate.
    pub smoothed: Gaussian<2>,
    /// Nominal input held over the node's period [V].
    pub input_v: f64,
}

/// What a run yields.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// Per-phase errors of the filter's a posteriori rate.
    pub filter_phases: Vec<PhaseStat>,
    /// Per-phase errors of the smoothed rate.
    pub smoother_phases: Vec<PhaseStat>,
    /// RMS of `θ − r` over the slow samples of the averaged cycles [rad].
    pub tracking_rms_rad: f64,
    /// Per-phase means of the true angle (Fig. 4's abscissa), estimator
    /// variances and gyro output.
    pub phase_extra: Vec<(PhaseKey, PhaseExtra)>,
    /// Gyro samples taken.
    pub gyro_samples: usize,
    /// Capacitive maxima rejected as turnarounds.
    pub capacitive_rejected: u64,
    /// Capacitive events emitted.
    pub capacitive_events: u64,
    /// The full trace, when asked for.
    pub trace: Option<Vec<TraceRow>>,
    /// Stage plants: peak-to-peak motion of each axis `[x, y, z, rx, ry, rz]`
    /// over the ticks of the averaged cycles, translations divided by half
    /// the platform's x side (the tilt-equivalent angle at its edge) [rad].
    pub cross_axis_amplitude_rad: Option<[f64; 6]>,
    /// Augmented-filter runs: the final estimate of the analog sensor's gain
    /// and offset.
    pub analog_gain: Option<AnalogGainEstimate>,
    /// The sensor streams for recording (runs with `keep_trace` only).
    pub sensor_log: Option<SensorLog>,
}

/// Most capacitance readouts kept per array and run for recording (8 MiB).
pub const MAX_READOUT_SAMPLES: usize = 1 << 20;

/// Sensor streams of a run kept for the Rerun recording (`keep_trace` runs
/// only, so the other runs do not pay for them).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorLog {
    /// Every sample of the virtual gyro (`[gyro] enabled`), on its own clock.
    pub gyro: Vec<GyroSample>,
    /// Capacitive thresholds: the noisy readout of every array at every tick
    /// of the averaged cycles (at most [`MAX_READOUT_SAMPLES`] per array).
    pub capacitance: Option<crate::model::capacitive::CapacitanceReadout>,
    /// Stage plants: `(tick, [x, y, z, rx, ry, rz])` of the platform at
    /// every slow sample [m, rad].
    pub pose: Vec<(u64, [f64; 6])>,
    /// The rapier plant: `(tick, every body's true pose)` at the slow
    /// samples of the recorded 3D window ([`crate::scene::Scene::stage_window`]:
    /// the last averaged cycles, at most [`crate::scene::MAX_STAGE_FRAMES`]),
    /// bodies in `display_geometry`'s order; empty for other plants.
    pub body_poses: Vec<(u64, Vec<twin_mechanics::stage::BodyPose>)>,
}

/// Which estimator a run uses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum FilterKind {
    /// The paper's 2-state `[θ, θ̇]` filter, which believes the analog gain is 1.
    #[default]
    TwoState,
    /// The 4-state `[θ, θ̇, γ, β]` filter that estimates the analog sensor's
    /// gain and offset online (`twin_estimation::augmented`).
    AugmentedGain,
}

/// The augmented filter's final posterior of the analog sensor's gain and
/// offset (= the smoothed value: the end of the run has seen all the data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalogGainEstimate {
    /// The true gain `1 + analog_gain_error`.
    pub true_gain: f64,
    /// `γ̂`.
    pub gain: f64,
    /// `√P_γγ`.
    pub gain_std: f64,
    /// `β̂` [rad] (the true offset is 0).
    pub offset_rad: f64,
    /// `√P_ββ` [rad].
    pub offset_std_rad: f64,
}

/// The filter in the loop, with late-event support for either kind.
#[allow(clippy::large_enum_variant)]
enum RunFilter {
    Two(LateEventFilter<2, 1>),
    Aug(LateEventFilter<NA, 1, AugmentedKalman>),
}

/// The angle–rate part of an augmented estimate.
fn head(g: &Gaussian<NA>) -> Gaussian<2> {
    Gaussian {
        x: g.x.fixed_rows::<2>(0).into_owned(),
        p: g.p.fixed_view::<2, 2>(0, 0).into_owned(),
    }
}

/// Nodes (projected on `[θ, θ̇]`), their smoothed estimates, and the gain.
type Finished = (Vec<Node<2>>, Vec<Gaussian<2>>, Option<AnalogGainEstimate>);

impl RunFilter {
    /// `(θ̂, θ̂̇)` of the current posterior and its tick.
    #[inline]
    fn estimate(&self) -> (f64, f64, u64) {
        match self {
            Self::Two(f) => {
                let (g, t) = f.filter().posterior();
                (g.x[0], g.x[1], t)
            }
            Self::Aug(f) => {
                let (g, t) = f.filter().posterior();
                (g.x[0], g.x[1], t)
            }
        }
    }
    #[inline]
    fn step(&mut self, u: f64, events: &[ThresholdEvent], y: f64) -> Result<(), EstimationError> {
        let u = SVector::<f64, 1>::new(u);
        match self {
            Self::Two(f) => f.step(&u, events, y),
            Self::Aug(f) => f.step(&u, events, y),
        }
    }
    fn late_event(&mut self, e: ThresholdEvent) -> Result<(), EstimationError> {
        match self {
            Self::Two(f) => f.late_event(e),
            Self::Aug(f) => f.late_event(e),
        }
    }
    /// The a priori angle of the last node (the ILC's measurement).
    fn last_prior_angle(&self) -> Option<f64> {
        match self {
            Self::Two(f) => f.nodes().last().map(|n| n.prior.x[0]),
            Self::Aug(f) => f.nodes().last().map(|n| n.prior.x[0]),
        }
    }
    /// Smooth the run (RTS over all nodes, eqs. 17–18).
    fn finish(self, true_gain: f64) -> Result<Finished, EstimationError> {
        match self {
            Self::Two(f) => {
                let cache = f.filter().cache().clone();
                let nodes = f.into_nodes();
                let smoothed = rts_smooth(&nodes, &cache)?;
                Ok((nodes, smoothed, None))
            }
            Self::Aug(f) => {
                let cache = f.filter().cache().clone();
                let end = *f.filter().posterior().0;
                let nodes = f.into_nodes();
                let smoothed = rts_smooth(&nodes, &cache)?;
                let gain = AnalogGainEstimate {
                    true_gain,
                    gain: end.x[2],
                    gain_std: end.p[(2, 2)].max(0.0).sqrt(),
                    offset_rad: end.x[3],
                    offset_std_rad: end.p[(3, 3)].max(0.0).sqrt(),
                };
                let nodes = nodes
                    .iter()
                    .map(|n| Node {
                        tick: n.tick,
                        kind: n.kind,
                        interval_ticks: n.interval_ticks,
                        y: n.y,
                        prior: head(&n.prior),
                        posterior: head(&n.posterior),
                        innovation: n.innovation,
                    })
                    .collect();
                Ok((nodes, smoothed.iter().map(head).collect(), Some(gain)))
            }
        }
    }
}

/// The true plant of a run: the modal axis, or the rx drive of the stage.
/// (The modal plant stays inline: it is the hot path of every paper scene.)
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
enum TruePlant {
    Modal(ModalPlant),
    Stage(crate::model::stage::StageDrive),
}

impl TruePlant {
    #[inline]
    fn apply_hysteresis(&mut self, u: f64) -> f64 {
        match self {
            Self::Modal(p) => p.apply_hysteresis(u),
            Self::Stage(p) => p.apply_hysteresis(u),
        }
    }
    #[inline]
    fn advance_tick_with<R: rand::Rng + ?Sized>(&mut self, u: f64, rng: &mut R) {
        match self {
            Self::Modal(p) => p.advance_tick_with(u, rng),
            Self::Stage(p) => p.advance(u, rng),
        }
    }
    #[inline]
    fn angle_rad(&self) -> f64 {
        match self {
            Self::Modal(p) => p.angle_rad(),
            Self::Stage(p) => p.pose()[3],
        }
    }
    #[inline]
    fn rate_rad_s(&self) -> f64 {
        match self {
            Self::Modal(p) => p.rate_rad_s(),
            Self::Stage(p) => p.velocity()[3],
        }
    }
    #[inline]
    fn tick(&self) -> u64 {
        match self {
            Self::Modal(p) => p.tick(),
            Self::Stage(p) => p.tick(),
        }
    }
    /// Angular rates `[ωx, ωy, ωz]` the gyro sees (modal: rx only).
    #[inline]
    fn gyro_rates(&self) -> [f64; 3] {
        match self {
            Self::Modal(p) => [p.rate_rad_s(), 0.0, 0.0],
            Self::Stage(p) => {
                let v = p.velocity();
                [v[3], v[4], v[5]]
            }
        }
    }
}

/// What to run: one update model and seed of a case.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Threshold update model (`None`: analog only).
    pub update: UpdateModel,
    /// Seed index (main seeds `0..S`, held-out `S..2S`).
    pub seed_index: u64,
    /// ILC learning gain [V/rad] for ILC cases.
    pub ilc_gain_v_per_rad: Option<f64>,
    /// Keep the full trace.
    pub keep_trace: bool,
    /// Tabulated electrodes when the scene's thresholds are capacitive.
    pub capacitive: Option<Arc<CapacitiveSetup>>,
}

/// Run one case with one update model and one seed (the 2-state filter).
pub fn run_one(s: &Scene, d: &Derived, case: &Case, spec: &RunSpec) -> Result<RunOutput, RunError> {
    run_with(s, d, case, spec, FilterKind::TwoState)
}

/// Run one case with one update model and one seed, with the given filter.
/// The same seed gives the same plant, disturbance and sensor noise for
/// either filter (open loop: the same data; closed loop: the same noise).
pub fn run_with(
    s: &Scene,
    d: &Derived,
    case: &Case,
    spec: &RunSpec,
    kind: FilterKind,
) -> Result<RunOutput, RunError> {
    let (update, seed_index) = (spec.update, spec.seed_index);
    let setup = |message: String| RunError::Setup {
        case: case.id.clone(),
        message,
    };
    let est = |source: EstimationError| RunError::Estimation {
        case: case.id.clone(),
        seed: seed_index,
        source,
    };
    let mut rng = Streams::new(s.base_seed, seed_index);
    let axis = ModalAxis {
        natural_freq_hz: s.plant.natural_freq_hz,
        damping_ratio: s.plant.damping_ratio,
        gain_rad_per_v: s.plant.gain_rad_per_v,
    };
    let periodic = PeriodicDisturbance::random(
        &mut rng.disturbance,
        s.disturbance.periodic_tones as usize,
        (
            s.disturbance.periodic_band_hz[0],
            s.disturbance.periodic_band_hz[1],
        ),
        s.disturbance.periodic_fraction * d.peak_input_v,
    )
    .map_err(|e| setup(e.to_string()))?;
    let hysteresis_v = s.plant.hysteresis_fraction * d.peak_input_v;
    // Stage plants start at rest at r(0), on their static shape (the rapier
    // stage settled there before tick 0, see StageModel::drive).
    let mut plant = match &d.stage {
        None => TruePlant::Modal(
            ModalPlant::new(ModalPlantConfig {
                axis,
                tick_s: d.tick_s,
                random_psd_v2_s: d.true_input_psd_v2_s,
                hysteresis_v,
                periodic,
                initial_angle_rad: d.reference_rad[0],
                initial_rate_rad_s: 0.0,
            })
            .map_err(|e| setup(e.to_string()))?,
        ),
        Some(m) => TruePlant::Stage(
            m.drive(
                d.true_input_psd_v2_s,
                hysteresis_v,
                periodic,
                d.reference_rad[0],
            )
            .map_err(|e| setup(e.to_string()))?,
        ),
    };
    let edge_m = d
        .stage
        .as_ref()
        .map_or(1.0, |m| 0.5 * m.params.platform_x_m);
    let mut span: Option<[(f64, f64); 6]> = None;
    let analog = AnalogSensor::new(1.0 + case.analog_gain_error, d.analog_noise_std_rad)
        .map_err(|e| setup(e.to_string()))?;
    let with_thresholds = update != UpdateModel::None;
    let capacitive = with_thresholds && s.thresholds.sensor == ThresholdSensor::Capacitive;
    let levels = if with_thresholds && !capacitive {
        s.thresholds.levels_rad.clone()
    } else {
        Vec::new()
    };
    let mut detector = ThresholdDetector::new(levels).map_err(|e| setup(e.to_string()))?;
    let mut cap = match (&spec.capacitive, capacitive) {
        (Some(tables), true) => {
            let mut c = CapacitiveThresholds::new(s, Arc::clone(tables)).map_err(setup)?;
            if spec.keep_trace {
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
            Some(c)
        }
        (None, true) => {
            return Err(setup(
                "capacitive thresholds without electrode tables".into(),
            ));
        }
        _ => None,
    };
    let mut gyro = if s.gyro.enabled {
        Some(GyroSampler::new(crate::model::gyro::gyro3(s)).map_err(|e| setup(e.to_string()))?)
    } else {
        None
    };
    let horizon = s.thresholds.capacitive.late_horizon_periods as usize;
    let mut filter = match kind {
        FilterKind::TwoState => {
            let kf = ThresholdKalman::new(filter_config(s, d, update), initial_estimate(d), 0)
                .map_err(est)?;
            RunFilter::Two(LateEventFilter::new(kf, horizon).map_err(est)?)
        }
        FilterKind::AugmentedGain => {
            let kf =
                AugmentedKalman::new(augmented_config(s, d, update), initial_augmented(s, d), 0)
                    .map_err(est)?;
            RunFilter::Aug(LateEventFilter::new(kf, horizon).map_err(est)?)
        }
    };

    let n = d.ticks_per_sample;
    let ns = d.samples_per_cycle;
    let cycles = u64::from(s.metrics.cycles);
    let first_kept = cycles - u64::from(s.metrics.averaged_cycles);
    let clock = PhaseClock {
        ticks_per_sample: n,
        samples_per_cycle: ns as u64,
    };
    let pd = Pd {
        kp_v_per_rad: s.control.pd.kp_v_per_rad,
        kd_v_s_per_rad: s.control.pd.kd_v_s_per_rad,
    };
    let ff_pd = if s.control.pd.feedforward { 1.0 } else { 0.0 };
    let mut ilc = match case.control {
        ControlKind::Ilc => {
            let init = if s.control.ilc.start_from_feedforward {
                d.feedforward_v.clone()
            } else {
                vec![0.0; ns]
            };
            let gain = spec.ilc_gain_v_per_rad.unwrap_or(0.0);
            Some(Ilc::new(ns, gain, init).ok_or_else(|| setup("empty ILC period".into()))?)
        }
        _ => None,
    };
    let divergence_limit_rad = 1e3 * d.amplitude_rad.max(s.reference.max_rad.abs());

    let total_samples = cycles * ns as u64;
    // The true state at every tick (16 bytes a tick): late events and the
    // metrics look truth up by tick.
    let mut truth: Vec<[f64; 2]> = Vec::with_capacity((total_samples * n + 1) as usize);
    truth.push([plant.angle_rad(), plant.rate_rad_s()]);
    let mut inputs: Vec<f64> = Vec::with_capacity(total_samples as usize);
    let mut gyro_samples: Vec<GyroSample> = Vec::new();
    let mut crossings: Vec<Crossing> = Vec::new();
    let mut events: Vec<ThresholdEvent> = Vec::new();
    let mut late: Vec<ThresholdEvent> = Vec::new();
    let mut tracking_sq = 0.0;
    let mut tracking_n = 0u64;
    let mut pose_log: Vec<(u64, [f64; 6])> = Vec::new();
    let mut body_log: Vec<(u64, Vec<twin_mechanics::stage::BodyPose>)> = Vec::new();
    // First slow sample whose body poses the 3D recording draws.
    let body_from = total_samples.saturating_sub(s.stage_window() as u64);
    detector.observe(0, plant.angle_rad(), &mut crossings);
    let gyro_err = |e: twin_sensors::SensorError| setup(format!("gyro: {e}"));
    if let Some(g) = gyro.as_mut() {
        g.observe_tick(0, 0.0, plant.gyro_rates(), &mut rng.gyro, &mut gyro_samples)
            .map_err(gyro_err)?;
    }

    for m in 0..total_samples {
        let k = (m % ns as u64) as usize;
        let (x_hat, v_hat, start_tick) = filter.estimate();
        let u_nom = match case.control {
            ControlKind::None => d.feedforward_v[k],
            ControlKind::Pd => pd.input_v(
                ff_pd * d.feedforward_v[k],
                d.reference_rad[k],
                d.reference_rate_rad_s[k],
                x_hat,
                v_hat,
            ),
            ControlKind::Ilc => ilc.as_ref().map_or(0.0, |c| c.input_v(k)),
        };
        let u_act = plant.apply_hysteresis(u_nom);
        events.clear();
        late.clear();
        for _ in 0..n {
            plant.advance_tick_with(u_act, &mut rng.plant);
            let tick = plant.tick();
            truth.push([plant.angle_rad(), plant.rate_rad_s()]);
            if let TruePlant::Stage(p) = &plant {
                let c = clock.cycle(tick);
                if c >= first_kept && c < cycles {
                    let q = p.pose();
                    let sp = span.get_or_insert([(f64::INFINITY, f64::NEG_INFINITY); 6]);
                    for (j, (lo, hi)) in sp.iter_mut().enumerate() {
                        let v = if j < 3 { q[j] / edge_m } else { q[j] };
                        *lo = lo.min(v);
                        *hi = hi.max(v);
                    }
                }
            }
            crossings.clear();
            detector.observe(tick, plant.angle_rad(), &mut crossings);
            events.extend(crossings.iter().map(threshold_event));
            if let Some(c) = cap.as_mut() {
                // The estimator's angle, extrapolated from the period's start.
                let aux = x_hat + v_hat * (tick - start_tick) as f64 * d.tick_s;
                c.observe(tick, plant.angle_rad(), aux, &mut rng.readout, &mut late);
            }
            if let Some(g) = gyro.as_mut() {
                g.observe_tick(
                    tick,
                    tick as f64 * d.tick_s,
                    plant.gyro_rates(),
                    &mut rng.gyro,
                    &mut gyro_samples,
                )
                .map_err(gyro_err)?;
            }
        }
        if spec.keep_trace
            && let TruePlant::Stage(p) = &plant
        {
            pose_log.push((p.tick(), p.pose()));
            if m >= body_from
                && let Some(b) = p.body_poses()
            {
                body_log.push((p.tick(), b));
            }
        }
        let angle = plant.angle_rad();
        if !angle.is_finite() || angle.abs() > divergence_limit_rad {
            return Err(RunError::Diverged {
                case: case.id.clone(),
                seed: seed_index,
                tick: plant.tick(),
                limit_rad: divergence_limit_rad,
            });
        }
        let y = analog.sample(angle, &mut rng.analog);
        filter.step(u_nom, &events, y).map_err(est)?;
        for e in &late {
            filter.late_event(*e).map_err(est)?;
        }
        inputs.push(u_nom);
        if let Some(c) = ilc.as_mut() {
            let next = (k + 1) % ns;
            if let Some(last) = filter.last_prior_angle() {
                c.record(k, d.reference_rad[next], last);
            }
            if next == 0 {
                c.end_iteration();
            }
        }
        let sample_cycle = clock.cycle(plant.tick());
        if sample_cycle >= first_kept && sample_cycle < cycles {
            let r = d.reference_rad[((m + 1) % ns as u64) as usize];
            tracking_sq += (angle - r).powi(2);
            tracking_n += 1;
        }
    }

    let (nodes, smoothed, analog_gain) =
        filter.finish(1.0 + case.analog_gain_error).map_err(est)?;
    let node_truth = |node: &Node<2>| {
        truth
            .get(node.tick as usize)
            .copied()
            .unwrap_or([f64::NAN; 2])
    };
    let node_input = |node: &Node<2>| {
        let period = (node.tick.max(1) - 1) / n;
        inputs.get(period as usize).copied().unwrap_or(f64::NAN)
    };
    let gyro_at = |t_s: f64| interpolate(&gyro_samples, t_s);
    let (rate_f, rate_s): (Vec<f64>, Vec<f64>) = {
        let f: Vec<f64> = nodes.iter().map(|n| n.posterior.x[1]).collect();
        let sm: Vec<f64> = smoothed.iter().map(|g| g.x[1]).collect();
        match s.filter.lowpass_hz {
            Some(fc) => {
                let ticks: Vec<u64> = nodes.iter().map(|n| n.tick).collect();
                (
                    zero_phase_lowpass(&f, &ticks, d.tick_s, fc),
                    zero_phase_lowpass(&sm, &ticks, d.tick_s, fc),
                )
            }
            None => (f, sm),
        }
    };
    let mut acc_f = PhaseAccumulator::default();
    let mut acc_s = PhaseAccumulator::default();
    let mut occurrence = EventPhases::default();
    let mut extra: std::collections::BTreeMap<PhaseKey, PhaseExtra> = Default::default();
    for (i, node) in nodes.iter().enumerate() {
        let cycle = clock.cycle(node.tick);
        if cycle < first_kept || cycle >= cycles {
            continue;
        }
        let key = match node.kind {
            NodeKind::Sample => clock.sample_phase(node.tick),
            NodeKind::Event { sensor, direction } => occurrence.key(cycle, sensor, direction),
        };
        let t = node_truth(node);
        let x = extra.entry(key).or_default();
        x.angle_sum += t[0];
        x.rate_var_filter_sum += node.posterior.p[(1, 1)];
        x.rate_var_smoother_sum += smoothed[i].p[(1, 1)];
        if gyro.is_some() {
            x.gyro_v_sum += gyro_at(node.tick as f64 * d.tick_s);
        }
        x.n += 1;
        acc_f.add(key, rate_f[i], t[1]);
        acc_s.add(key, rate_s[i], t[1]);
    }
    let trace = spec.keep_trace.then(|| {
        nodes
            .iter()
            .zip(&smoothed)
            .map(|(node, sm)| TraceRow {
                node: *node,
                truth: node_truth(node),
                smoothed: *sm,
                input_v: node_input(node),
            })
            .collect()
    });
    let phase_extra: Vec<(PhaseKey, PhaseExtra)> = extra
        .into_iter()
        .map(|(k, x)| {
            let n = f64::from(x.n.max(1));
            (
                k,
                PhaseExtra {
                    angle_sum: x.angle_sum / n,
                    rate_var_filter_sum: x.rate_var_filter_sum / n,
                    rate_var_smoother_sum: x.rate_var_smoother_sum / n,
                    gyro_v_sum: x.gyro_v_sum / n,
                    n: x.n,
                },
            )
        })
        .collect();
    Ok(RunOutput {
        filter_phases: acc_f.finish(),
        smoother_phases: acc_s.finish(),
        tracking_rms_rad: (tracking_sq / tracking_n.max(1) as f64).sqrt(),
        phase_extra,
        gyro_samples: gyro_samples.len(),
        capacitive_rejected: cap.as_ref().map_or(0, |c| c.rejected),
        capacitive_events: cap.as_ref().map_or(0, |c| c.emitted),
        trace,
        cross_axis_amplitude_rad: span.map(|sp| sp.map(|(lo, hi)| hi - lo)),
        analog_gain,
        sensor_log: spec.keep_trace.then(|| SensorLog {
            gyro: gyro_samples,
            capacitance: cap.as_mut().and_then(CapacitiveThresholds::take_readout),
            pose: pose_log,
            body_poses: body_log,
        }),
    })
}

/// Per-phase means beyond the rate error (after `finish`, the `_sum` fields
/// hold means over the averaged cycles).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseExtra {
    /// True angle [rad].
    pub angle_sum: f64,
    /// Filter's a posteriori rate variance [(rad/s)²].
    pub rate_var_filter_sum: f64,
    /// Smoother's rate variance [(rad/s)²].
    pub rate_var_smoother_sum: f64,
    /// Gyro output interpolated at the node's time [V].
    pub gyro_v_sum: f64,
    /// Cycles averaged.
    pub n: u32,
}

/// The gyro's x output at `t_s`, interpolated between its own samples (it
/// samples on its own clock, not the stage's) by the cubic through the four
/// nearest samples (error ~ (ωh)⁴/128 of the amplitude: ~1e-6 for a 1 kHz
/// drive sampled at 40 kHz; linear would be ~3e-3); linear or constant at
/// the ends.
fn interpolate(samples: &[GyroSample], t_s: f64) -> f64 {
    let j = samples.partition_point(|g| g.time_s <= t_s);
    if j >= 2 && j + 1 < samples.len() {
        let p = &samples[j - 2..j + 2];
        let mut v = 0.0;
        for (a, pa) in p.iter().enumerate() {
            let mut l = 1.0;
            for (b, pb) in p.iter().enumerate() {
                if a != b {
                    l *= (t_s - pb.time_s) / (pa.time_s - pb.time_s);
                }
            }
            v += l * pa.vout_v[0];
        }
        return v;
    }
    match (
        j.checked_sub(1).and_then(|i| samples.get(i)),
        samples.get(j),
    ) {
        (Some(a), Some(b)) if b.time_s > a.time_s => {
            let f = (t_s - a.time_s) / (b.time_s - a.time_s);
            a.vout_v[0] + f * (b.vout_v[0] - a.vout_v[0])
        }
        (Some(a), _) => a.vout_v[0],
        (None, Some(b)) => b.vout_v[0],
        (None, None) => f64::NAN,
    }
}

/// Forward-backward first-order low-pass over irregularly spaced nodes
/// (cut-off `fc`; per interval `α = 1 − e^{−Δt·2πfc}`), so the result has no
/// phase lag. Applied to rate estimates before the metrics when
/// `filter.lowpass_hz` is set.
fn zero_phase_lowpass(x: &[f64], ticks: &[u64], tick_s: f64, fc_hz: f64) -> Vec<f64> {
    let w = std::f64::consts::TAU * fc_hz;
    let alpha = |a: u64, b: u64| 1.0 - (-(b.abs_diff(a) as f64) * tick_s * w).exp();
    let mut y = x.to_vec();
    for i in 1..y.len() {
        y[i] = y[i - 1] + alpha(ticks[i - 1], ticks[i]) * (y[i] - y[i - 1]);
    }
    for i in (0..y.len().saturating_sub(1)).rev() {
        y[i] = y[i + 1] + alpha(ticks[i], ticks[i + 1]) * (y[i] - y[i + 1]);
    }
    y
}
