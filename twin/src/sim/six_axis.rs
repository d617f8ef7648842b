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
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::metrics::PhaseClock;
use twin_estimation::threshold::AxisFilterConfig;
use twin_estimation::{EstimationError, Node, ThresholdEvent, ThresholdKalman, ThresholdUpdate};
use twin_mechanics::PeriodicDisturbance;
use twin_mechanics::stage::MultiAxisPlant;
use twin_sensors::{AnalogSensor, Crossing, GyroSample, GyroSampler, ThresholdDetector};

use crate::model::gyro::gyro3;
use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::plan::AxisPlan;
use crate::model::six_axis::plan::Plan;
use crate::scene::Scene;
use crate::sim::streams::mix;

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

/// The kept-cycle range of an axis: `(first kept, cycles)`.
pub fn kept(s: &Scene, plan: &Plan, ap: &AxisPlan) -> (PhaseClock, u64, u64) {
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
pub fn per_axis_kalman(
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
pub fn simulate<P: MultiAxisPlant>(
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
                events[j].extend(crossings.iter().map(crate::model::filter::threshold_event));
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
