//! The six-axis simulation: the stage driven on its drivable axes at once,
//! analog and threshold sensors on all six axes, the gyro on its own clock.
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

use nalgebra::{SVector, Vector2};
use rand_distr::{Distribution, StandardNormal};
use twin_estimation::kalman::Gaussian;
use twin_estimation::metrics::PhaseClock;
use twin_estimation::{EstimationError, Node, ThresholdEvent, ThresholdKalman, ThresholdUpdate};
use twin_mechanics::PeriodicDisturbance;
use twin_mechanics::stage::MultiAxisPlant;
use twin_sensors::{
    AnalogSensor, Crossing, GyroSample, GyroSampler, SensorError, ThresholdDetector,
};

use crate::model::axis::{DivergenceLimit, PdLaw, axis_filter_config, periodic_disturbance};
use crate::model::filter::threshold_event;
use crate::model::gyro::gyro3;
use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::plan::AxisPlan;
use crate::model::six_axis::plan::Plan;
use crate::scene::Scene;
use crate::sim::streams::SixAxisStreams;
use crate::sim::window::{KeptCycles, TrackingRms};

/// What one seed's plant and sensors produced.
#[derive(Debug)]
pub struct Recording {
    /// Analog samples per slow sample, six axes.
    pub analog: Vec<[f64; 6]>,
    /// Threshold events per axis, in time order.
    pub events: Vec<Vec<ThresholdEvent>>,
    /// True velocity per tick, six axes [axis units/s].
    pub truth: Vec<[f64; 6]>,
    /// Peak-to-peak motion per axis over its averaged cycles.
    pub motion_pp: [f64; 6],
    /// The three-axis gyro's samples on its own clock (`[gyro] enabled`).
    pub gyro: Vec<GyroSample>,
    /// The input applied per slow sample, per axis (feedforward or PD) [V].
    pub inputs: Vec<[f64; 6]>,
    /// RMS tracking error `θ − r` per driven axis at the slow samples of its
    /// averaged cycles [axis units] (0 for undriven axes).
    pub tracking_rms_rad: [f64; 6],
}

/// The kept cycles of an axis (the one-axis run's window, on the axis's
/// own phase clock).
pub fn kept_cycles(s: &Scene, plan: &Plan, ap: &AxisPlan) -> KeptCycles {
    let clock = PhaseClock {
        ticks_per_sample: plan.ticks_per_sample,
        samples_per_cycle: ap.samples_per_cycle as u64,
    };
    let cycles = plan.total_samples / ap.samples_per_cycle as u64;
    KeptCycles::last(clock, cycles, u64::from(s.metrics.averaged_cycles))
}

/// The kept-cycle range of an axis: `(clock, first kept, cycles)` (see
/// [`kept_cycles`]).
pub fn kept(s: &Scene, plan: &Plan, ap: &AxisPlan) -> (PhaseClock, u64, u64) {
    let k = kept_cycles(s, plan, ap);
    (k.clock, k.first, k.cycles)
}

/// The per-axis filter of axis `ap` (shared by the offline run and the
/// closed loop, so both compute the same posteriors): the one-axis run's
/// 2-state configuration on the axis's model, at zero.
///
/// # Errors
/// [`EstimationError`] for an invalid model or initial covariance.
pub fn per_axis_kalman(
    plan: &Plan,
    ap: &AxisPlan,
    update: ThresholdUpdate,
) -> Result<ThresholdKalman<2, 1>, EstimationError> {
    let cfg = axis_filter_config(
        ap.model,
        plan.tick_s,
        plan.ticks_per_sample as u32,
        ap.noise_std_rad,
        update,
    );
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
///
/// # Errors
/// [`SixAxisError`] if a sensor or filter cannot be built or fails, or the
/// stage diverges.
pub fn simulate<P: MultiAxisPlant>(
    s: &Scene,
    plan: &Plan,
    plant: &mut P,
    seed: u64,
    closed: Option<ThresholdUpdate>,
) -> Result<Recording, SixAxisError> {
    let mut sim = SixAxisSim::new(s, plan, plant, seed, closed)?;
    for m in 0..plan.total_samples {
        sim.step_period(m)?;
    }
    Ok(sim.finish())
}

fn gyro_err(source: SensorError) -> SixAxisError {
    SixAxisError::Sensor {
        sensor: "gyro",
        source,
    }
}

/// One axis's sensors and, in closed loop, its filter and PD law.
struct AxisRun {
    periodic: Option<PeriodicDisturbance>,
    detector: ThresholdDetector,
    sensor: AnalogSensor,
    kept: KeptCycles,
    /// Closed loop: the per-axis filter and the PD law on it.
    closed: Option<(ThresholdKalman<2, 1>, PdLaw)>,
    tracking: TrackingRms,
}

/// A six-axis simulation in progress.
struct SixAxisSim<'a, P> {
    plan: &'a Plan,
    plant: &'a mut P,
    seed: u64,
    closed: Option<ThresholdUpdate>,
    rng: SixAxisStreams,
    gyro: Option<GyroSampler>,
    axes: Vec<AxisRun>,
    limit: DivergenceLimit,
    /// Per axis `(min, max)` over its kept cycles' ticks.
    span: [(f64, f64); 6],
    rec: Recording,
    crossings: Vec<Crossing>,
    scratch: Vec<Node<2>>,
}

impl<'a, P: MultiAxisPlant> SixAxisSim<'a, P> {
    /// The streams, gyro, per-axis disturbances, sensors, detectors and
    /// filters (in that order: the order of the random draws), and the
    /// state at the start observed.
    fn new(
        s: &Scene,
        plan: &'a Plan,
        plant: &'a mut P,
        seed: u64,
        closed: Option<ThresholdUpdate>,
    ) -> Result<Self, SixAxisError> {
        let mut rng = SixAxisStreams::new(s.base_seed, seed);
        let mut gyro = if s.gyro.enabled {
            Some(GyroSampler::new(gyro3(s)).map_err(gyro_err)?)
        } else {
            None
        };
        let mut gyro_samples: Vec<GyroSample> = Vec::new();
        if let Some(g) = gyro.as_mut() {
            g.observe_tick(
                plant.tick(),
                plant.tick() as f64 * plan.tick_s,
                body_rate(plant),
                &mut rng.gyro,
                &mut gyro_samples,
            )
            .map_err(gyro_err)?;
        }
        let mut periodic = Vec::with_capacity(6);
        for ap in &plan.axes {
            periodic.push(if ap.driven {
                Some(
                    periodic_disturbance(s, &mut rng.disturbance, ap.disturbance_scale_v)
                        .map_err(SixAxisError::Disturbance)?,
                )
            } else {
                None
            });
        }
        let mut axes = Vec::with_capacity(6);
        for (ap, periodic) in plan.axes.iter().zip(periodic) {
            axes.push(AxisRun {
                periodic,
                detector: ThresholdDetector::new(ap.levels_rad.clone()).map_err(|source| {
                    SixAxisError::Sensor {
                        sensor: "threshold detector",
                        source,
                    }
                })?,
                sensor: AnalogSensor::new(1.0 + s.six_axis.analog_gain_error, ap.noise_std_rad)
                    .map_err(|source| SixAxisError::Sensor {
                        sensor: "analog sensor",
                        source,
                    })?,
                kept: kept_cycles(s, plan, ap),
                closed: None,
                tracking: TrackingRms::default(),
            });
        }
        let total = plan.total_samples;
        let mut truth = Vec::with_capacity((total * plan.ticks_per_sample + 1) as usize);
        truth.push(scaled(plan, plant.velocity()));
        let mut crossings: Vec<Crossing> = Vec::new();
        let q0 = scaled(plan, plant.pose());
        for (j, a) in axes.iter_mut().enumerate() {
            a.detector.observe(0, q0[j], &mut crossings);
        }
        crossings.clear();
        let limit = DivergenceLimit::new(
            plan.axes
                .iter()
                .map(|a| a.amplitude_rad)
                .fold(0.0_f64, f64::max),
        );
        for (a, ap) in axes.iter_mut().zip(&plan.axes) {
            if let Some(update) = closed.filter(|_| ap.driven) {
                let kf = per_axis_kalman(plan, ap, update)
                    .map_err(|source| SixAxisError::Estimation { seed, source })?;
                a.closed = Some((kf, PdLaw::new(s, ap.pd_gains.0, ap.pd_gains.1)));
            }
        }
        Ok(Self {
            plan,
            plant,
            seed,
            closed,
            rng,
            gyro,
            axes,
            limit,
            span: [(f64::INFINITY, f64::NEG_INFINITY); 6],
            rec: Recording {
                analog: Vec::with_capacity(total as usize),
                events: vec![Vec::new(); 6],
                truth,
                motion_pp: [0.0; 6],
                gyro: gyro_samples,
                inputs: Vec::with_capacity(total as usize),
                tracking_rms_rad: [0.0; 6],
            },
            crossings,
            scratch: Vec::new(),
        })
    }

    /// Axis `j`'s nominal input over slow period `m` [V]: its feedforward,
    /// or in closed loop the PD law on its filter's posterior now.
    fn input_v(&self, j: usize, m: u64) -> f64 {
        let ap = &self.plan.axes[j];
        if !ap.driven {
            return 0.0;
        }
        let k = (m % ap.samples_per_cycle as u64) as usize;
        match &self.axes[j].closed {
            None => ap.feedforward_v[k],
            Some((kf, pd)) => {
                let x = kf.posterior().0.x;
                pd.input_v(
                    ap.feedforward_v[k],
                    ap.reference_rad[k],
                    ap.reference_rate_rad_s[k],
                    x[0],
                    x[1],
                )
            }
        }
    }

    /// Slow period `m`: the inputs held over `N` ticks, the analog samples
    /// at its end, the closed-loop filters' step, the tracking error.
    fn step_period(&mut self, m: u64) -> Result<(), SixAxisError> {
        let plan = self.plan;
        let u_nom: [f64; 6] = std::array::from_fn(|j| self.input_v(j, m));
        self.rec.inputs.push(u_nom);
        let ev_start: [usize; 6] = std::array::from_fn(|j| self.rec.events[j].len());
        for _ in 0..plan.ticks_per_sample {
            self.step_tick(&u_nom)?;
        }
        let q = scaled(plan, self.plant.pose());
        if q.iter().any(|v| self.limit.exceeded(*v)) {
            return Err(SixAxisError::Diverged {
                seed: self.seed,
                tick: self.plant.tick(),
                limit_rad: self.limit.limit_rad,
            });
        }
        let y: [f64; 6] =
            std::array::from_fn(|j| self.axes[j].sensor.sample(q[j], &mut self.rng.analog));
        self.rec.analog.push(y);
        let seed = self.seed;
        let analog_only = self.closed == Some(ThresholdUpdate::None);
        for (j, a) in self.axes.iter_mut().enumerate() {
            if let Some((kf, _)) = a.closed.as_mut() {
                let ev = if analog_only {
                    &[][..]
                } else {
                    &self.rec.events[j][ev_start[j]..]
                };
                self.scratch.clear();
                kf.step(
                    &SVector::<f64, 1>::new(u_nom[j]),
                    ev,
                    y[j],
                    &mut self.scratch,
                )
                .map_err(|source| SixAxisError::Estimation { seed, source })?;
            }
        }
        let tick = self.plant.tick();
        for (j, (a, ap)) in self.axes.iter_mut().zip(&plan.axes).enumerate() {
            if ap.driven && a.kept.has_tick(tick) {
                let r = ap.reference_rad[((m + 1) % ap.samples_per_cycle as u64) as usize];
                a.tracking.add(q[j] - r);
            }
        }
        Ok(())
    }

    /// One tick: every driven axis's input (nominal + periodic + white
    /// noise, one normal draw per driven axis in order) through its leg
    /// pattern, then the gyro, the motion span and the detectors.
    fn step_tick(&mut self, u_nom: &[f64; 6]) -> Result<(), SixAxisError> {
        let plan = self.plan;
        let t_s = self.plant.tick() as f64 * plan.tick_s;
        let mut v = [0.0; 4];
        for ((ap, a), u_j) in plan.axes.iter().zip(&self.axes).zip(u_nom) {
            if !ap.driven {
                continue;
            }
            let w: f64 = StandardNormal.sample(&mut self.rng.plant);
            let per = a.periodic.as_ref().map_or(0.0, |p| p.value_v(t_s));
            let u = u_j + per + ap.true_noise_std_v * w;
            for (vk, pk) in v.iter_mut().zip(&ap.pattern) {
                *vk += pk * u;
            }
        }
        self.plant.advance_tick(&v);
        let tick = self.plant.tick();
        let q = scaled(plan, self.plant.pose());
        self.rec.truth.push(scaled(plan, self.plant.velocity()));
        if let Some(g) = self.gyro.as_mut() {
            g.observe_tick(
                tick,
                tick as f64 * plan.tick_s,
                body_rate(self.plant),
                &mut self.rng.gyro,
                &mut self.rec.gyro,
            )
            .map_err(gyro_err)?;
        }
        for (j, a) in self.axes.iter_mut().enumerate() {
            if a.kept.has_tick(tick) {
                self.span[j].0 = self.span[j].0.min(q[j]);
                self.span[j].1 = self.span[j].1.max(q[j]);
            }
            self.crossings.clear();
            a.detector.observe(tick, q[j], &mut self.crossings);
            self.rec.events[j].extend(self.crossings.iter().map(threshold_event));
        }
        Ok(())
    }

    /// The recording, with the motion span and tracking RMS per axis.
    fn finish(self) -> Recording {
        Recording {
            tracking_rms_rad: std::array::from_fn(|j| self.axes[j].tracking.rms()),
            motion_pp: self
                .span
                .map(|(lo, hi)| if hi >= lo { hi - lo } else { 0.0 }),
            ..self.rec
        }
    }
}

/// The body's angular rates `[ωx, ωy, ωz]` (what the gyro sees).
fn body_rate<P: MultiAxisPlant>(p: &P) -> [f64; 3] {
    let w = p.velocity();
    [w[3], w[4], w[5]]
}

/// A six-axis pose or velocity in axis units.
fn scaled(plan: &Plan, q: [f64; 6]) -> [f64; 6] {
    std::array::from_fn(|i| q[i] * plan.scale[i])
}
