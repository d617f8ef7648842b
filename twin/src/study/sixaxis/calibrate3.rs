//! The three-axis gyro calibration of the six-axis study: the gyro's
//! sensitivity matrix and biases fitted on each estimator's rates.

use serde::Serialize;
use twin_estimation::calibration::least_squares_hac;
use twin_mechanics::stage::modes::AXIS_NAMES;
use twin_sensors::{GyroSample, GyroSampler};

use crate::model::gyro::gyro3;
use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::plan::Plan;
use crate::scene::{Scene, UpdateModel};
use crate::sim::six_axis::Recording;

/// What one seed's gyro calibration regresses on: the gyro's own samples in
/// the window (times and the three outputs), the excited rotation axes (the
/// regressors) and the HAC lag.
#[derive(Debug)]
pub struct CalInput {
    /// Rotation axes (indices 3..6) with a drive of their own, ascending.
    pub excited: Vec<usize>,
    /// Stage times of the gyro samples in the window [s].
    pub times_s: Vec<f64>,
    /// Gyro outputs x, y, z at those times [V].
    pub gyro_v: [Vec<f64>; 3],
    /// Newey–West lag [gyro samples]: one period of the slowest regressor.
    pub lag: usize,
    /// Tick [s] and ticks per slow sample.
    pub tick_s: f64,
    pub ticks_per_sample: u64,
}

impl CalInput {
    pub fn new(s: &Scene, plan: &Plan, rec: &Recording) -> Self {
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
    pub fn truth_at(&self, truth: &dyn Fn(u64) -> f64) -> Vec<f64> {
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
    pub fn estimates_at(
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
    pub fn fit(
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
            let f = least_squares_hac(&cols, &self.gyro_v[i], self.lag).map_err(|e| {
                SixAxisError::Setup(format!(
                    "gyro calibration ({filter}): output {i}: {e} (are two driven rotation axes at one frequency?)"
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
    pub fn leak(&self, s: &Scene, truth: &dyn Fn(u64, usize) -> f64) -> Result<Leak, SixAxisError> {
        let k_true = gyro3(s).sensitivity_matrix();
        let n = self.times_s.len();
        let ones = vec![1.0; n];
        let rates: Vec<Vec<f64>> = (3..6).map(|j| self.truth_at(&|k| truth(k, j))).collect();
        let mut cols: Vec<&[f64]> = vec![&ones];
        cols.extend(self.excited.iter().map(|&j| rates[j - 3].as_slice()));
        let mut dk = [[0.0; 3]; 3];
        let mut db = [0.0; 3];
        for u in (3..6).filter(|u| !self.excited.contains(u)) {
            let f = least_squares_hac(&cols, &rates[u - 3], 0).map_err(|e| {
                SixAxisError::Setup(format!("gyro calibration: the true rates: {e}"))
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
pub type Leak = ([[f64; 3]; 3], [f64; 3], [f64; 3]);

/// The calibration window `(start, end)` [s]: the last
/// `metrics.averaged_cycles` periods of the slowest drive (that axis's phase
/// metrics window), or the whole run if shorter; gyro samples strictly
/// inside it are regressed.
pub fn window_s(s: &Scene, plan: &Plan) -> (f64, f64) {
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
pub struct Cal3Seed {
    pub filter: &'static str,
    pub update: Option<UpdateModel>,
    /// `K̂` (NaN where not identifiable) [V/(rad/s)].
    pub k: [[f64; 3]; 3],
    /// Its HAC standard errors.
    pub k_std: [[f64; 3]; 3],
    /// `b̂` [V].
    pub b: [f64; 3],
    /// Its HAC standard errors [V].
    pub b_std: [f64; 3],
    /// The true-rate source only: the not-excited axes' leak.
    pub leak: Option<Leak>,
    /// Gyro samples regressed.
    pub points: usize,
    /// HAC lag [gyro samples].
    pub lag: usize,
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
    /// Per-seed values (`seeds.json`, not in `summary.json`), in seed
    /// order: `k_<out><rate>_error_ppm` (e.g. `k_xy_error_ppm`, signed
    /// `K̂ − K` in ppm of the output's scale) for every identifiable entry,
    /// and `bias_<out>_error_v`.
    #[serde(skip)]
    pub per_seed: Vec<crate::study::seeds::Series>,
}

/// The per-seed errors of rate source `r` (see [`Calibration3Row::per_seed`]).
fn per_seed_series(
    seeds: &[&[Cal3Seed]],
    r: usize,
    k_true: &[[f64; 3]; 3],
    bias_true_v: &[f64; 3],
    identifiable: &[[bool; 3]; 3],
    scale: &[f64; 3],
) -> Vec<crate::study::seeds::Series> {
    use crate::study::seeds::{SeedSet, Series, all};
    const XYZ: [&str; 3] = ["x", "y", "z"];
    let mut out = Vec::new();
    for i in 0..3 {
        for j in (0..3).filter(|&j| identifiable[i][j]) {
            out.push(Series::new(
                &format!("k_{}{}_error_ppm", XYZ[i], XYZ[j]),
                SeedSet::Fits,
                all(seeds
                    .iter()
                    .map(|sd| (sd[r].k[i][j] - k_true[i][j]) * 1e6 / scale[i].abs())),
            ));
        }
    }
    for i in 0..3 {
        out.push(Series::new(
            &format!("bias_{}_error_v", XYZ[i]),
            SeedSet::Fits,
            all(seeds.iter().map(|sd| sd[r].b[i] - bias_true_v[i])),
        ));
    }
    out
}

pub fn summarise3(
    s: &Scene,
    plan: &Plan,
    seeds: &[&[Cal3Seed]],
) -> Result<Calibration3, SixAxisError> {
    let g = gyro3(s);
    let km = g.sensitivity_matrix();
    let k_true: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| km[(i, j)]));
    let scale = g.scale_v_per_rad_s;
    let noise_std_v = GyroSampler::new(g)
        .map_err(|source| SixAxisError::Sensor {
            sensor: "gyro",
            source,
        })?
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
            per_seed: per_seed_series(seeds, r, &k_true, &g.bias_v, &identifiable, &scale),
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
