//! `twin lab-recording --rows N --out DIR`: a synthetic lab recording of any
//! length, streamed to disk in the input formats of `twin estimate`
//! ([`super::formats`]), for benchmarking `twin estimate` on long inputs
//! (a scene's `--export-recording` keeps its whole trace in memory).
//!
//! One underdamped axis (1200 Hz, ζ = 0.05, 0.01 rad/V), driven by a 100 Hz
//! sine of 0.5 V, simulated exactly (ZOH discretisation over each sample
//! period, no process noise), sampled at `T_s = 100 µs` with `N = 50` ticks
//! per sample and 10 µrad of Gaussian analog noise (seeded, reproducible).
//! Threshold crossings of the levels `[-3, 0, 3]` mrad are placed at the tick
//! nearest the linear interpolation of the true angle between samples: about
//! 6 events per 100 samples. Every 1000th sample interval is 1 tick longer
//! than nominal (jitter, so the irregular-interval path is exercised).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use nalgebra::{SVector, Vector2};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use twin_estimation::ContinuousModel;
use twin_estimation::discretise::discretise;

use super::formats::{LabInitial, LabModel, LabThresholds, model_toml};

/// What was written.
#[derive(Debug, Clone, Copy)]
pub struct SynthReport {
    /// Analog rows (including the start row).
    pub analog_rows: u64,
    /// Event rows.
    pub event_rows: u64,
}

/// The synthetic axis's model: the simulated axis, with a small process-noise
/// PSD that the (noise-free) simulation does not have.
pub fn synth_model() -> LabModel {
    LabModel {
        natural_freq_hz: 1200.0,
        damping_ratio: 0.05,
        gain_rad_per_v: 0.01,
        sample_period_s: 1e-4,
        ticks_per_sample: 50,
        analog_noise_std_rad: 1e-5,
        input_noise_psd_v2_s: 1e-9,
        update: "perfect".to_owned(),
        time_tolerance_ticks: 0.01,
        thresholds: LabThresholds {
            levels_rad: vec![-0.003, 0.0, 0.003],
        },
        initial: LabInitial {
            state: [0.0, 0.0],
            covariance: [[1e-8, 0.0], [0.0, 1e-2]],
        },
        input_bias: None,
        hysteresis: None,
    }
}

/// Write `dir/{analog.csv, events.csv, model.toml}` with `rows` analog rows.
pub fn write_recording(dir: &Path, rows: u64, seed: u64) -> std::io::Result<SynthReport> {
    write_recording_as(dir, rows, seed, false)
}

/// One of the recording's two tables being written, as CSV or Parquet
/// (the same values: CSV floats in shortest round-trip form).
enum Table {
    Csv(std::io::BufWriter<std::fs::File>, String),
    Parquet(
        Box<crate::io::parquet::TableWriter<std::io::BufWriter<std::fs::File>>>,
        super::parquet::InputColumns,
    ),
}

impl Table {
    fn create(dir: &Path, name: &str, columns: &[&str], parquet: bool) -> std::io::Result<Self> {
        let ext = if parquet { "parquet" } else { "csv" };
        let f = std::io::BufWriter::with_capacity(
            1 << 20,
            std::fs::File::create(dir.join(format!("{name}.{ext}")))?,
        );
        if parquet {
            let cols = super::parquet::InputColumns::new(columns);
            let w = crate::io::parquet::TableWriter::new(
                f,
                cols.schema(),
                crate::io::parquet::Compression::Snappy,
            )
            .map_err(std::io::Error::other)?;
            Ok(Self::Parquet(Box::new(w), cols))
        } else {
            let mut f = f;
            writeln!(f, "{}", columns.join(","))?;
            Ok(Self::Csv(f, String::with_capacity(1 << 16)))
        }
    }

    /// Append a row: the tick, then the other columns (integers as f64).
    fn push(&mut self, tick: u64, rest: &[f64]) -> std::io::Result<()> {
        match self {
            Self::Csv(f, line) => {
                let _ = write!(line, "{tick}");
                for v in rest {
                    let _ = write!(line, ",{v}");
                }
                line.push('\n');
                if line.len() > (1 << 16) - 256 {
                    f.write_all(line.as_bytes())?;
                    line.clear();
                }
            }
            Self::Parquet(w, cols) => {
                cols.push(tick, rest);
                if cols.len() >= crate::io::parquet::ROW_GROUP_ROWS {
                    let b = cols.take_batch().map_err(std::io::Error::other)?;
                    w.write(&b).map_err(std::io::Error::other)?;
                }
            }
        }
        Ok(())
    }

    fn finish(self) -> std::io::Result<()> {
        match self {
            Self::Csv(mut f, line) => {
                f.write_all(line.as_bytes())?;
                f.flush()
            }
            Self::Parquet(mut w, mut cols) => {
                let b = cols.take_batch().map_err(std::io::Error::other)?;
                w.write(&b).map_err(std::io::Error::other)?;
                w.finish().map_err(std::io::Error::other)?.flush()
            }
        }
    }
}

/// [`write_recording`], the tables as `analog.parquet` and `events.parquet`
/// if `parquet` (`twin lab-recording --format parquet`).
pub fn write_recording_as(
    dir: &Path,
    rows: u64,
    seed: u64,
    parquet: bool,
) -> std::io::Result<SynthReport> {
    let m = synth_model();
    let cont =
        ContinuousModel::second_order(m.natural_freq_hz, m.damping_ratio, m.gain_rad_per_v, 0.0)
            .map_err(std::io::Error::other)?;
    let n = u64::from(m.ticks_per_sample);
    let tick_s = m.sample_period_s / n as f64;
    let nominal = discretise(&cont, n as f64 * tick_s).map_err(std::io::Error::other)?;
    let long = discretise(&cont, (n + 1) as f64 * tick_s).map_err(std::io::Error::other)?;
    let noise = Normal::new(0.0, m.analog_noise_std_rad).map_err(std::io::Error::other)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    std::fs::create_dir_all(dir)?;
    crate::io::output::write_atomic(&dir.join("model.toml"), model_toml(&m).as_bytes())?;
    let mut analog = Table::create(dir, "analog", &["tick", "y_rad", "u_v"], parquet)?;
    let mut events = Table::create(
        dir,
        "events",
        &["tick", "sensor", "level_rad", "direction"],
        parquet,
    )?;
    let drive = |tick: u64| 0.5 * (2.0 * std::f64::consts::PI * 100.0 * tick as f64 * tick_s).sin();
    let (mut x, mut tick) = (Vector2::new(0.0, 0.0), 0u64);
    let mut u = drive(0);
    analog.push(0, &[0.0, u])?;
    let mut event_rows = 0u64;
    for k in 1..rows {
        let (d, len) = if k % 1000 == 0 {
            (&long, n + 1)
        } else {
            (&nominal, n)
        };
        let next = d.a * x + d.b * SVector::<f64, 1>::new(u);
        let mut crossed: Vec<(u64, usize, f64, i8)> = Vec::new();
        for (sensor, &level) in m.thresholds.levels_rad.iter().enumerate() {
            let (a, b) = (x[0] - level, next[0] - level);
            if (a < 0.0) != (b < 0.0) && a != b {
                let frac = a / (a - b);
                let at = tick + ((frac * len as f64).round() as u64).clamp(1, len);
                crossed.push((at, sensor, level, if b > a { 1 } else { -1 }));
            }
        }
        crossed.sort_by_key(|c| c.0);
        for (at, sensor, level, dir) in crossed {
            events.push(at, &[sensor as f64, level, f64::from(dir)])?;
            event_rows += 1;
        }
        tick += len;
        x = next;
        u = drive(tick);
        let y = x[0] + noise.sample(&mut rng);
        analog.push(tick, &[y, u])?;
    }
    analog.finish()?;
    events.finish()?;
    Ok(SynthReport {
        analog_rows: rows,
        event_rows,
    })
}
