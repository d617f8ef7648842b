//! Timing error of peak events against the true crossing times, as a
//! function of the readout SNR: the study behind the `peak_timing` example.
//!
//! Not part of the library's API: it is example code, shared with the
//! detector tests (`tests/peak_detector.rs` includes this file with
//! `#[path]`, which also keeps the study's own test running under
//! `cargo test -p twin-sensors`).
//!
//! The stage follows `θ(t) = θ_c + A sin(2π f t + φ₀)` (the paper's motion
//! between 0 and 1° by default). The true crossings of an array's peak
//! angle `θp` are closed-form, `2π f t + φ₀ = asin(s)` (rising) or
//! `π − asin(s)` (falling) mod 2π, `s = (θp − θ_c)/A`. The readout is
//! `c(n) = C(θ(n T_t)) + σ ξ_n` at the nominal pose, with
//! `σ = modulation / SNR` (`modulation = C(θp) − C(θp + w)`, see
//! [`PeakSensitivity::modulation_f`](twin_sensors::PeakSensitivity)).
//! The auxiliary signal is the true angle (an ideal direction signal), so
//! the table isolates the capacitance readout. The hysteresis grows with the
//! noise, `h = max(h_config, hysteresis_noise_multiple · σ/√M)`.
//!
//! Each event is matched to the nearest unused true crossing within a
//! quarter period; its error is `peak_time_ticks − t_true/T_t`.

use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::{PI, TAU};

use twin_sensors::{
    Direction, ElectrodeArray, PeakDetector, PeakDetectorConfig, PeakOutcome, Result, SensorError,
};

/// A sinusoidal sweep through an array's peak angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SweepScenario {
    /// Centre `θ_c` \[rad\]. Default 0.5° (motion between 0 and 1°).
    pub(crate) centre_rad: f64,
    /// Amplitude `A` \[rad\] (`> 0`). Default 0.5°.
    pub(crate) amplitude_rad: f64,
    /// Frequency `f` \[Hz\] (`> 0`). Default 1000 (the table-1 scene's
    /// drive: 44 rad/s through 0.2°).
    pub(crate) frequency_hz: f64,
    /// Initial phase `φ₀` \[rad\]. Default `−π/2` (start at `θ_c − A`).
    pub(crate) start_phase_rad: f64,
    /// Fast-clock period `T_t` \[s\] (`> 0`). Default 1 µs (1 MHz).
    pub(crate) tick_s: f64,
    /// Number of drive cycles per trial (`≥ 1`). Default 20.
    pub(crate) cycles: usize,
    /// `h ≥ hysteresis_noise_multiple · σ/√M` \[1\]. Default 8 (a false
    /// peak from smoothed Gaussian noise needs an 8σ excursion).
    pub(crate) hysteresis_noise_multiple: f64,
}

impl Default for SweepScenario {
    fn default() -> Self {
        Self {
            centre_rad: 0.5_f64.to_radians(),
            amplitude_rad: 0.5_f64.to_radians(),
            frequency_hz: 1000.0,
            start_phase_rad: -0.5 * PI,
            tick_s: 1.0e-6,
            cycles: 20,
            hysteresis_noise_multiple: 8.0,
        }
    }
}

/// Statistics at one SNR, pooled over all trials.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TimingRow {
    /// `modulation / σ` \[1\] (`∞` = noiseless).
    pub(crate) snr: f64,
    /// Readout noise σ per sample \[F\].
    pub(crate) noise_std_f: f64,
    /// Hysteresis used \[F\].
    pub(crate) hysteresis_f: f64,
    /// True crossings.
    pub(crate) true_crossings: usize,
    /// Accepted events.
    pub(crate) events: usize,
    /// Events matched to a true crossing.
    pub(crate) matched: usize,
    /// Matched events with the wrong direction.
    pub(crate) wrong_direction: usize,
    /// Rejected maxima.
    pub(crate) rejected: usize,
    /// Mean of `peak_time_ticks − t_true/T_t` over matched events \[ticks\].
    pub(crate) mean_error_ticks: f64,
    /// RMS of that error \[ticks\].
    pub(crate) rms_error_ticks: f64,
    /// RMS of `peak_tick − t_true/T_t` (the integer tick) \[ticks\].
    pub(crate) rms_tick_error_ticks: f64,
    /// RMS of the events' own stated std, `peak_time_std_ticks` \[ticks\]:
    /// equal to `rms_error_ticks` when the stated std is right.
    pub(crate) rms_stated_std_ticks: f64,
    /// Largest `|error|` \[ticks\].
    pub(crate) max_abs_error_ticks: f64,
    /// Mean `detected_tick − t_true/T_t` \[ticks\]: how late events arrive.
    pub(crate) mean_latency_ticks: f64,
}

/// True crossing times \[s\] and directions of `level_rad` in `[0, t_end_s]`.
pub(crate) fn sweep_crossings(
    scenario: &SweepScenario,
    level_rad: f64,
    t_end_s: f64,
) -> Vec<(f64, Direction)> {
    let s = (level_rad - scenario.centre_rad) / scenario.amplitude_rad;
    if s.is_nan() || s.abs() >= 1.0 {
        return Vec::new();
    }
    let w = TAU * scenario.frequency_hz;
    let mut out = Vec::new();
    for (phase, direction) in [
        (s.asin(), Direction::Rising),
        (PI - s.asin(), Direction::Falling),
    ] {
        let mut k = ((scenario.start_phase_rad - phase) / TAU).floor() as i64 - 1;
        loop {
            let t = (phase + TAU * k as f64 - scenario.start_phase_rad) / w;
            if t > t_end_s {
                break;
            }
            if t >= 0.0 {
                out.push((t, direction));
            }
            k += 1;
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Runs `trials` noisy sweeps per SNR in `snrs` (use `f64::INFINITY` for
/// noiseless) and pools the timing statistics (module docs).
///
/// # Errors
/// Invalid scenario ([`SensorError::InvalidParameter`] /
/// [`SensorError::InvalidCount`]), array or detector configuration.
pub(crate) fn timing_error_vs_snr(
    array: &ElectrodeArray,
    config: &PeakDetectorConfig,
    scenario: &SweepScenario,
    snrs: &[f64],
    trials: usize,
    rng: &mut dyn RngCore,
) -> Result<Vec<TimingRow>> {
    for (name, value) in [
        ("amplitude_rad", scenario.amplitude_rad),
        ("frequency_hz", scenario.frequency_hz),
        ("tick_s", scenario.tick_s),
        (
            "hysteresis_noise_multiple",
            scenario.hysteresis_noise_multiple,
        ),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(SensorError::InvalidParameter {
                name,
                value,
                requirement: "finite and > 0",
            });
        }
    }
    if scenario.cycles == 0 || trials == 0 {
        return Err(SensorError::InvalidCount {
            name: "cycles/trials",
            value: 0,
            requirement: ">= 1",
        });
    }
    config.validate()?;
    let modulation_f = array.capacitance_f(&array.nominal_pose(array.peak_angle_rad))?
        - array
            .capacitance_f(&array.nominal_pose(array.peak_angle_rad + array.sector_width_rad))?;
    let ticks = (scenario.cycles as f64 / (scenario.frequency_hz * scenario.tick_s)).round() as u64;
    let w = TAU * scenario.frequency_hz;
    let angle = |n: u64| {
        scenario.centre_rad
            + scenario.amplitude_rad
                * (w * n as f64 * scenario.tick_s + scenario.start_phase_rad).sin()
    };
    let mut clean_f = Vec::with_capacity(ticks as usize + 1);
    for n in 0..=ticks {
        clean_f.push(array.capacitance_f(&array.nominal_pose(angle(n)))?);
    }
    let truth = sweep_crossings(
        scenario,
        array.peak_angle_rad,
        ticks as f64 * scenario.tick_s,
    );
    let quarter_ticks = 0.25 / (scenario.frequency_hz * scenario.tick_s);
    let mut rows = Vec::with_capacity(snrs.len());
    for &snr in snrs {
        let noise_std_f = if snr.is_finite() {
            modulation_f / snr
        } else {
            0.0
        };
        let hysteresis_f = config.hysteresis_f.max(
            scenario.hysteresis_noise_multiple * noise_std_f
                / (config.smoothing_ticks as f64).sqrt(),
        );
        let cfg = PeakDetectorConfig {
            hysteresis_f,
            ..*config
        };
        let mut row = TimingRow {
            snr,
            noise_std_f,
            hysteresis_f,
            true_crossings: 0,
            events: 0,
            matched: 0,
            wrong_direction: 0,
            rejected: 0,
            mean_error_ticks: 0.0,
            rms_error_ticks: 0.0,
            rms_tick_error_ticks: 0.0,
            rms_stated_std_ticks: 0.0,
            max_abs_error_ticks: 0.0,
            mean_latency_ticks: 0.0,
        };
        let (mut sum, mut sum2, mut sum2_int, mut sum_lat) = (0.0, 0.0, 0.0, 0.0);
        let mut sum_var = 0.0;
        for _ in 0..trials {
            let mut det = PeakDetector::new(0, array.peak_angle_rad, cfg)?;
            let mut out = Vec::new();
            for (n, &c) in clean_f.iter().enumerate() {
                let xi: f64 = StandardNormal.sample(rng);
                det.observe(n as u64, c + noise_std_f * xi, angle(n as u64), &mut out);
            }
            row.true_crossings += truth.len();
            let mut used = vec![false; truth.len()];
            for outcome in &out {
                let e = match outcome {
                    PeakOutcome::Event(e) => e,
                    PeakOutcome::Rejected { .. } => {
                        row.rejected += 1;
                        continue;
                    }
                };
                row.events += 1;
                let nearest = truth
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !used[*i])
                    .map(|(i, (t, d))| (i, t / scenario.tick_s, *d))
                    .min_by(|a, b| {
                        (a.1 - e.peak_time_ticks)
                            .abs()
                            .total_cmp(&(b.1 - e.peak_time_ticks).abs())
                    });
                let Some((i, t_true, d)) = nearest else {
                    continue;
                };
                let err = e.peak_time_ticks - t_true;
                if err.abs() > quarter_ticks {
                    continue;
                }
                used[i] = true;
                row.matched += 1;
                if d != e.direction {
                    row.wrong_direction += 1;
                }
                sum += err;
                sum2 += err * err;
                sum2_int += (e.peak_tick as f64 - t_true).powi(2);
                sum_lat += e.detected_tick as f64 - t_true;
                sum_var += e.peak_time_std_ticks.powi(2);
                row.max_abs_error_ticks = row.max_abs_error_ticks.max(err.abs());
            }
        }
        if row.matched > 0 {
            let m = row.matched as f64;
            row.mean_error_ticks = sum / m;
            row.rms_error_ticks = (sum2 / m).sqrt();
            row.rms_tick_error_ticks = (sum2_int / m).sqrt();
            row.mean_latency_ticks = sum_lat / m;
            row.rms_stated_std_ticks = (sum_var / m).sqrt();
        }
        rows.push(row);
    }
    Ok(rows)
}
