//! The end of a one-axis run: RTS smoothing, the optional rate low-pass,
//! the per-phase metrics over the kept cycles, the trace and the sensor log.

use std::collections::BTreeMap;

use twin_estimation::kalman::Gaussian;
use twin_estimation::metrics::{PhaseAccumulator, PhaseKey};
use twin_estimation::{EstimationError, Node, NodeKind};
use twin_sensors::GyroSample;

use crate::scene::NodeInterpolation;

use crate::model::capacitive::CapacitiveThresholds;
use crate::sim::phases::EventPhases;
use crate::sim::run::filter::RunFilter;
use crate::sim::run::filter::Smoothed;
use crate::sim::run::output::{PhaseExtra, RunError, RunOutput, SensorLog, TraceRow};
use crate::sim::run::plant::AxisPlant;
use crate::sim::run::setup::OneAxisRun;
use crate::sim::window::KeptCycles;

impl<P: AxisPlant, F: RunFilter> OneAxisRun<'_, P, F> {
    /// Smooths the run and reduces it to its output.
    pub(super) fn finish(mut self) -> Result<RunOutput, RunError> {
        let (s, d, case) = (self.ask.s, self.ask.d, self.ask.case);
        let ask = self.ask;
        let Smoothed {
            nodes,
            smoothed,
            analog_gain,
        } = self
            .filter
            .finish(1.0 + case.analog_gain_error, s.fault.smoother_gain_scale)
            .map_err(|e| ask.estimation(e))?;
        let (rate_f, rate_s) = smoothed_rates(&nodes, &smoothed, s.filter.lowpass_hz, d.tick_s);
        let logged = Logged {
            truth: &self.truth,
            inputs: &self.inputs,
            ticks_per_sample: d.ticks_per_sample,
        };
        let record = self
            .gyro
            .as_ref()
            .and_then(|_| crate::model::gyro::gyro_record(s, &self.gyro_samples));
        let samples = &self.gyro_samples[..];
        // `fault.gyro_linear_interpolation` (testing `twin check` only):
        // linear interpolation of the point values instead of either model.
        let linear = s.fault.gyro_linear_interpolation;
        let gyro_at = |t: f64| match (&record, s.calibration.node_interpolation) {
            _ if linear => interpolate(samples, t, true),
            (Some(r), NodeInterpolation::SamplingModel) => r
                .value_v(t)
                .unwrap_or_else(|_| interpolate(samples, t, false)),
            _ => interpolate(samples, t, false),
        };
        let gyro = self
            .gyro
            .is_some()
            .then_some(&gyro_at as &dyn Fn(f64) -> f64);
        let interval = match &record {
            Some(r) if s.calibration.intervals && !s.thresholds.levels_rad.is_empty() => {
                let fit_std = self.cap.as_ref().map_or(&[][..], |c| &c.time_std_ticks[..]);
                interval_records(s, r, &nodes, &self.truth, d.tick_s, fit_std)
            }
            _ => Vec::new(),
        };
        let phases = Phases {
            nodes: &nodes,
            smoothed: &smoothed,
            rate_f: &rate_f,
            rate_s: &rate_s,
        };
        let (acc_f, acc_s, phase_extra) = phases
            .reduce(&self.kept, &logged, gyro, d.tick_s)
            .map_err(|e| ask.estimation(e))?;
        let trace = self.ask.spec.keep_trace.then(|| {
            nodes
                .iter()
                .zip(&smoothed)
                .map(|(node, sm)| TraceRow {
                    node: *node,
                    truth: logged.node_truth(node),
                    smoothed: *sm,
                    input_v: logged.node_input(node),
                })
                .collect()
        });
        Ok(RunOutput {
            filter_phases: acc_f.finish(),
            smoother_phases: acc_s.finish(),
            tracking_rms_rad: self.tracking.rms(),
            phase_extra,
            gyro_samples: self.gyro_samples.len(),
            capacitive_rejected: self.cap.as_ref().map_or(0, |c| c.rejected),
            capacitive_events: self.cap.as_ref().map_or(0, |c| c.emitted),
            trace,
            cross_axis_amplitude_rad: self.span.map(|sp| sp.map(|(lo, hi)| hi - lo)),
            analog_gain,
            interval,
            sensor_log: self.ask.spec.keep_trace.then(|| SensorLog {
                gyro: self.gyro_samples,
                capacitance: self
                    .cap
                    .as_mut()
                    .and_then(CapacitiveThresholds::take_readout),
                pose: self.pose_log,
                body_poses: self.body_log,
            }),
        })
    }
}

/// What the periods logged, looked up by node.
struct Logged<'r> {
    truth: &'r [[f64; 2]],
    inputs: &'r [f64],
    ticks_per_sample: u64,
}

impl Logged<'_> {
    /// True `[θ, θ̇]` at a node (NaN past the run).
    fn node_truth(&self, node: &Node<2>) -> [f64; 2] {
        self.truth
            .get(node.tick as usize)
            .copied()
            .unwrap_or([f64::NAN; 2])
    }

    /// The nominal input held over a node's period [V] (NaN past the run).
    fn node_input(&self, node: &Node<2>) -> f64 {
        let period = (node.tick.max(1) - 1) / self.ticks_per_sample;
        self.inputs
            .get(period as usize)
            .copied()
            .unwrap_or(f64::NAN)
    }
}

/// The interval calibrations of a run from its event nodes (detected
/// crossings) and its per-tick truth (true crossings).
fn interval_records(
    s: &crate::scene::Scene,
    record: &twin_estimation::interval::GyroRecord,
    nodes: &[Node<2>],
    truth: &[[f64; 2]],
    tick_s: f64,
    fit_std_ticks: &[(u64, u32, f64)],
) -> Vec<crate::model::gyro::IntervalRecord> {
    use crate::model::gyro::{clocked_crossings, detected_crossings, true_crossings};
    let levels = &s.thresholds.levels_rad;
    let detected: Vec<_> = nodes
        .iter()
        .filter_map(|n| match n.kind {
            NodeKind::Event { sensor, direction } => Some((n.tick, sensor as usize, direction)),
            NodeKind::Sample => None,
        })
        .collect();
    if detected.is_empty() {
        return Vec::new();
    }
    let t = true_crossings(truth, levels, tick_s);
    let ppm = s.calibration.threshold_clock_ppm;
    let d = if ppm == 0.0 {
        detected_crossings(&detected, levels, tick_s, fit_std_ticks)
    } else {
        clocked_crossings(&t, tick_s / (1.0 + 1e-6 * ppm))
    };
    crate::model::gyro::interval_records(s, record, &d, &t)
}

/// The smoothed run's nodes and their (low-passed) rates.
struct Phases<'r> {
    nodes: &'r [Node<2>],
    smoothed: &'r [Gaussian<2>],
    rate_f: &'r [f64],
    rate_s: &'r [f64],
}

/// The filter's and the smoother's per-phase accumulators, and the per-phase
/// means of [`PhaseExtra`].
type Reduced = (
    PhaseAccumulator,
    PhaseAccumulator,
    Vec<(PhaseKey, PhaseExtra)>,
);

impl Phases<'_> {
    /// The per-phase rate errors of filter and smoother, and the per-phase
    /// means of [`PhaseExtra`], over the nodes of the kept cycles.
    /// `gyro`: the gyro's samples when it is enabled.
    fn reduce(
        &self,
        kept: &KeptCycles,
        logged: &Logged<'_>,
        gyro: Option<&dyn Fn(f64) -> f64>,
        tick_s: f64,
    ) -> Result<Reduced, EstimationError> {
        let (nodes, smoothed) = (self.nodes, self.smoothed);
        let (rate_f, rate_s) = (self.rate_f, self.rate_s);
        let clock = kept.clock;
        let mut acc_f = PhaseAccumulator::default();
        let mut acc_s = PhaseAccumulator::default();
        let mut occurrence = EventPhases::default();
        let mut extra: BTreeMap<PhaseKey, PhaseExtra> = BTreeMap::new();
        for (i, node) in nodes.iter().enumerate() {
            let cycle = clock.cycle(node.tick);
            if !kept.has_cycle(cycle) {
                continue;
            }
            let key = match node.kind {
                NodeKind::Sample => clock.sample_phase(node.tick),
                NodeKind::Event { sensor, direction } => occurrence.key(cycle, sensor, direction),
            };
            let t = logged.node_truth(node);
            let x = extra.entry(key).or_default();
            x.angle_sum += t[0];
            x.rate_var_filter_sum += node.posterior.p[(1, 1)];
            x.rate_var_smoother_sum += smoothed[i].p[(1, 1)];
            if let Some(g) = gyro {
                x.gyro_v_sum += g(node.tick as f64 * tick_s);
            }
            x.n += 1;
            acc_f.add(key, rate_f[i], t[1])?;
            acc_s.add(key, rate_s[i], t[1])?;
        }
        let phase_extra = extra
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
        Ok((acc_f, acc_s, phase_extra))
    }
}

/// The filter's and the smoother's rate at every node, low-passed without
/// phase lag when `filter.lowpass_hz` is set.
fn smoothed_rates(
    nodes: &[Node<2>],
    smoothed: &[Gaussian<2>],
    lowpass_hz: Option<f64>,
    tick_s: f64,
) -> (Vec<f64>, Vec<f64>) {
    let f: Vec<f64> = nodes.iter().map(|n| n.posterior.x[1]).collect();
    let sm: Vec<f64> = smoothed.iter().map(|g| g.x[1]).collect();
    match lowpass_hz {
        Some(fc) => {
            let ticks: Vec<u64> = nodes.iter().map(|n| n.tick).collect();
            (
                zero_phase_lowpass(&f, &ticks, tick_s, fc),
                zero_phase_lowpass(&sm, &ticks, tick_s, fc),
            )
        }
        None => (f, sm),
    }
}

/// The gyro's x output at `t_s`, interpolated between its own samples (it
/// samples on its own clock, not the stage's) by the cubic through the four
/// nearest samples (error ~ (ωh)⁴/128 of the amplitude: ~1e-6 for a 1 kHz
/// drive sampled at 40 kHz; linear would be ~3e-3); linear or constant at
/// the ends (and everywhere with `linear`, the `[fault]` of that name).
fn interpolate(samples: &[GyroSample], t_s: f64, linear: bool) -> f64 {
    let j = samples.partition_point(|g| g.time_s <= t_s);
    if !linear && j >= 2 && j + 1 < samples.len() {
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
