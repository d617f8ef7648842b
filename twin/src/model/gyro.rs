//! The virtual gyro payload a scene describes (`[gyro]`).

use twin_estimation::interval::recursive::{RecursiveConfig, calibrate_recursive};
use twin_estimation::interval::{
    Clock, Crossing, Direction, GyroRecord, IntervalConfig, Lag, SamplingModel, calibrate_intervals,
};
use twin_sensors::{Gyro3, GyroSample, GyroSampler};

use crate::scene::{GyroOutput, Scene};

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
        integrating: g.output == GyroOutput::Integrating,
        ..Gyro3::default()
    }
}

/// The sampling model of the scene's gyro output (`gyro.output`), for
/// twin-estimation's quadratures.
pub fn sampling_model(s: &Scene) -> SamplingModel {
    match s.gyro.output {
        GyroOutput::Integrating => SamplingModel::IntegratingAdc,
        GyroOutput::Point => SamplingModel::PointCubic,
    }
}

/// The gyro's first-order lag `τ = 1/(2π B)` [s] (0 for `bandwidth_hz = inf`).
pub fn lag_s(s: &Scene) -> f64 {
    if s.gyro.bandwidth_hz.is_finite() {
        1.0 / (std::f64::consts::TAU * s.gyro.bandwidth_hz)
    } else {
        0.0
    }
}

/// The x output of a one-axis run's gyro samples as a record under the
/// scene's sampling model, on the stage's clock (the twin knows each sample's
/// stage time, so the clock error is known exactly and given as 0); `None`
/// with fewer than [`twin_estimation::interval::MIN_SAMPLES`] samples.
pub fn gyro_record(s: &Scene, samples: &[GyroSample]) -> Option<GyroRecord> {
    let noise = GyroSampler::new(gyro3(s)).ok()?.noise_std_v()[0];
    GyroRecord::new(
        samples.iter().map(|g| g.time_s).collect(),
        samples.iter().map(|g| g.vout_v[0]).collect(),
        sampling_model(s),
        noise,
    )
    .ok()
}

/// One interval-method estimate of `K` and `b` with its stated σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalEstimate {
    /// `K` [V/(rad/s)].
    pub gain_v_per_rad_s: f64,
    /// `b` \[V\].
    pub bias_v: f64,
    /// The method's own σ of `K` [V/(rad/s)].
    pub gain_std_v_per_rad_s: f64,
}

/// The interval methods on one record length of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalRecord {
    /// The requested record length [s] (`None`: the whole run).
    pub requested_s: Option<f64>,
    /// From the first to the last crossing used [s].
    pub record_s: f64,
    /// Crossings used (detected times).
    pub crossings: usize,
    /// Batch fit on the detected crossing times.
    pub intervals: Option<IntervalEstimate>,
    /// Recursive filter on the detected crossing times.
    pub recursive: Option<IntervalEstimate>,
    /// Batch fit on the true crossing times (the stage-side error removed).
    pub intervals_true: Option<IntervalEstimate>,
    /// Recursive filter on the true crossing times.
    pub recursive_true: Option<IntervalEstimate>,
}

/// A detected threshold crossing: `(tick, level index, +1 rising / −1 falling)`.
pub type DetectedCrossing = (u64, usize, i8);

/// Builds [`Crossing`]s of `levels` from detected ones: a crossing reported
/// at tick `n` (the first tick past the level, eq. 6) happened in
/// `(n−1, n]`, so its time is `(n − ½) T_t` with `σ_t = T_t/√12` from the
/// tick alone. A capacitive event also carries its detector's timing noise:
/// `fit_std_ticks` holds `(tick, sensor, σ_fit)` of the detected events
/// (the vertex fit's stated std, [`crate::model::capacitive`]), and such an
/// event gets `σ_t = T_t √(1/12 + σ_fit²)` (the fit error and the rounding
/// to a tick are independent). Crossings that break the alternation of
/// their level (a level crossed twice one way in a row: a missed or
/// spurious capacitive event) or that are not later than the last kept one
/// are dropped.
pub fn detected_crossings(
    detected: &[DetectedCrossing],
    levels: &[f64],
    tick_s: f64,
    fit_std_ticks: &[(u64, u32, f64)],
) -> Vec<Crossing> {
    let mut fit: Vec<(u64, u32, f64)> = fit_std_ticks.to_vec();
    fit.sort_by_key(|e| (e.0, e.1));
    let fit_var = |tick: u64, sensor: usize| {
        fit.binary_search_by(|e| (e.0, e.1 as usize).cmp(&(tick, sensor)))
            .map_or(0.0, |k| fit[k].2 * fit[k].2)
    };
    let mut v: Vec<Crossing> = detected
        .iter()
        .filter_map(|&(tick, i, dir)| {
            Some(Crossing {
                time_s: (tick as f64 - 0.5) * tick_s,
                level_rad: *levels.get(i)?,
                direction: if dir > 0 {
                    Direction::Rising
                } else {
                    Direction::Falling
                },
                time_std_s: if fit.is_empty() {
                    tick_s / 12f64.sqrt()
                } else {
                    tick_s * (1.0 / 12.0 + fit_var(tick, i)).sqrt()
                },
            })
        })
        .collect();
    v.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    sanitise(v)
}

/// `truth` (true crossings) as an ideal detector on a clock of period
/// `period_s` from t = 0 reports them: at the first tick `n` of that clock
/// past the crossing, read as `(n − ½) period_s` with `σ_t = period_s/√12`.
pub fn clocked_crossings(truth: &[Crossing], period_s: f64) -> Vec<Crossing> {
    let v = truth
        .iter()
        .map(|c| Crossing {
            time_s: ((c.time_s / period_s).ceil() - 0.5) * period_s,
            time_std_s: period_s / 12f64.sqrt(),
            ..*c
        })
        .collect();
    sanitise(v)
}

/// The true crossings of `levels` by the per-tick truth `[θ, θ̇]`, located
/// inside each tick by the cubic Hermite through both ends (error
/// `O(T_t⁴ θ⁗)`); `σ_t` is set to `10⁻³ T_t` so the covariance stays
/// positive definite without gyro noise.
pub fn true_crossings(truth: &[[f64; 2]], levels: &[f64], tick_s: f64) -> Vec<Crossing> {
    let mut v = Vec::new();
    for &level in levels {
        for (n, w) in truth.windows(2).enumerate() {
            let (a, b) = (w[0][0] - level, w[1][0] - level);
            let direction = if a < 0.0 && b >= 0.0 {
                Direction::Rising
            } else if a > 0.0 && b <= 0.0 {
                Direction::Falling
            } else {
                continue;
            };
            let (m0, m1) = (w[0][1] * tick_s, w[1][1] * tick_s);
            let p = |x: f64| {
                let (x2, x3) = (x * x, x * x * x);
                (2.0 * x3 - 3.0 * x2 + 1.0) * a
                    + (x3 - 2.0 * x2 + x) * m0
                    + (-2.0 * x3 + 3.0 * x2) * b
                    + (x3 - x2) * m1
            };
            let dp = |x: f64| {
                let x2 = x * x;
                (6.0 * x2 - 6.0 * x) * (a - b)
                    + (3.0 * x2 - 4.0 * x + 1.0) * m0
                    + (3.0 * x2 - 2.0 * x) * m1
            };
            let mut x = a / (a - b);
            for _ in 0..4 {
                let d = dp(x);
                if d == 0.0 {
                    break;
                }
                x = (x - p(x) / d).clamp(0.0, 1.0);
            }
            v.push(Crossing {
                time_s: (n as f64 + x) * tick_s,
                level_rad: level,
                direction,
                time_std_s: 1e-3 * tick_s,
            });
        }
    }
    v.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    sanitise(v)
}

/// Drops the crossings that break their level's alternation or are not
/// strictly later than the last one kept.
fn sanitise(v: Vec<Crossing>) -> Vec<Crossing> {
    let mut last: Vec<(f64, Direction)> = Vec::new();
    let mut out: Vec<Crossing> = Vec::with_capacity(v.len());
    for c in v {
        if out.last().is_some_and(|p| c.time_s <= p.time_s) {
            continue;
        }
        match last.iter_mut().find(|(l, _)| *l == c.level_rad) {
            Some((_, d)) if *d == c.direction => continue,
            Some((_, d)) => *d = c.direction,
            None => last.push((c.level_rad, c.direction)),
        }
        out.push(c);
    }
    out
}

/// The interval methods (batch and recursive, on detected and true crossing
/// times) over the whole run and over each `calibration.record_s` prefix
/// from the first crossing, in that order: the whole run first.
pub fn interval_records(
    s: &Scene,
    record: &GyroRecord,
    detected: &[Crossing],
    truth: &[Crossing],
) -> Vec<IntervalRecord> {
    let lag = if s.calibration.fit_lag {
        Lag::Fitted
    } else {
        Lag::Known(lag_s(s))
    };
    let config = IntervalConfig {
        lag,
        clock: Clock::Given(0.0),
    };
    let rconfig = RecursiveConfig {
        bias_walk_v_per_sqrt_s: s.calibration.bias_walk_v_per_sqrt_s,
        lag_s: lag_s(s),
        ..RecursiveConfig::default()
    };
    let batch = |c: &[Crossing]| {
        calibrate_intervals(c, record, &config)
            .ok()
            .map(|f| IntervalEstimate {
                gain_v_per_rad_s: f.gain_v_per_rad_s,
                bias_v: f.bias_v,
                gain_std_v_per_rad_s: f.gain_std_v_per_rad_s,
            })
    };
    let recursive = |c: &[Crossing]| {
        calibrate_recursive(c, record, &rconfig)
            .ok()
            .map(|f| IntervalEstimate {
                gain_v_per_rad_s: f.last.gain_v_per_rad_s,
                bias_v: f.last.bias_v,
                gain_std_v_per_rad_s: f.last.gain_std_v_per_rad_s,
            })
    };
    let start = detected.first().map_or(0.0, |c| c.time_s);
    let prefix = |c: &[Crossing], r: Option<f64>| -> usize {
        r.map_or(c.len(), |r| c.partition_point(|x| x.time_s <= start + r))
    };
    std::iter::once(None)
        .chain(s.calibration.record_s.iter().map(|&r| Some(r)))
        .map(|r| {
            let d = &detected[..prefix(detected, r)];
            let t = &truth[..prefix(truth, r)];
            IntervalRecord {
                requested_s: r,
                record_s: match (d.first(), d.last()) {
                    (Some(a), Some(b)) => b.time_s - a.time_s,
                    _ => 0.0,
                },
                crossings: d.len(),
                intervals: batch(d),
                recursive: recursive(d),
                intervals_true: batch(t),
                recursive_true: recursive(t),
            }
        })
        .collect()
}
