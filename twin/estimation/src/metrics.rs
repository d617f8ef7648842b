//! The paper's accuracy metrics (section IV-A): per-phase cycle-averaged
//! velocity error, relative error, best and second best, the implied scale
//! error (eq. 23), and a selection-free (held-out) version of them.
//!
//! A *phase* is a point of the excitation cycle: each slow sample of the
//! period, and each threshold event (sensor, direction, occurrence in the
//! cycle). For each phase the velocity error is averaged over the kept cycles;
//! its magnitude over the mean true speed at that phase is the relative error.

use std::collections::BTreeMap;

use crate::calibration::implied_scale_error;
use crate::{EstimationError, Result};

/// A phase of the excitation cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PhaseKey {
    /// Slow sample `index` of the period (`0..N_s`).
    Sample {
        /// Sample index in the period.
        index: u32,
    },
    /// A threshold event.
    Event {
        /// Sensor index.
        sensor: u32,
        /// +1 rising, −1 falling.
        direction: i8,
        /// 0 for the first such crossing in the cycle, 1 for the next, …
        occurrence: u32,
    },
}

/// Maps ticks to cycles and phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhaseClock {
    /// `N`: ticks per slow sample.
    pub ticks_per_sample: u64,
    /// `N_s`: slow samples per reference period.
    pub samples_per_cycle: u64,
}

impl PhaseClock {
    /// Ticks per cycle `N · N_s`.
    pub fn ticks_per_cycle(&self) -> u64 {
        self.ticks_per_sample * self.samples_per_cycle
    }

    /// The cycle a tick belongs to.
    pub fn cycle(&self, tick: u64) -> u64 {
        tick / self.ticks_per_cycle()
    }

    /// The phase of a slow sample at `tick` (a multiple of `N`).
    pub fn sample_phase(&self, tick: u64) -> PhaseKey {
        PhaseKey::Sample {
            index: ((tick / self.ticks_per_sample) % self.samples_per_cycle) as u32,
        }
    }
}

/// Per-phase accumulator of one run.
#[derive(Debug, Clone, Default)]
pub struct PhaseAccumulator {
    map: BTreeMap<PhaseKey, (f64, f64, u32)>,
}

impl PhaseAccumulator {
    /// Add one cycle's estimate and truth at a phase.
    ///
    /// # Errors
    /// [`EstimationError::NonFinite`] if either rate is NaN or infinite; the
    /// accumulator is then left as it was (a NaN would otherwise spread to
    /// every figure of its phase).
    pub fn add(&mut self, key: PhaseKey, rate_est_rad_s: f64, rate_true_rad_s: f64) -> Result<()> {
        if !rate_est_rad_s.is_finite() {
            return Err(EstimationError::NonFinite {
                what: "phase accumulator: estimated rate",
            });
        }
        if !rate_true_rad_s.is_finite() {
            return Err(EstimationError::NonFinite {
                what: "phase accumulator: true rate",
            });
        }
        let e = self.map.entry(key).or_insert((0.0, 0.0, 0));
        e.0 += rate_est_rad_s - rate_true_rad_s;
        e.1 += rate_true_rad_s;
        e.2 += 1;
        Ok(())
    }

    /// Per-phase statistics, in phase order.
    pub fn finish(&self) -> Vec<PhaseStat> {
        self.map
            .iter()
            .map(|(&key, &(se, sr, n))| PhaseStat {
                key,
                mean_error_rad_s: se / f64::from(n),
                mean_rate_rad_s: sr / f64::from(n),
                cycles: n,
            })
            .collect()
    }
}

/// Cycle-averaged error at one phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseStat {
    /// The phase.
    pub key: PhaseKey,
    /// Mean velocity error (estimate − truth) [rad/s].
    pub mean_error_rad_s: f64,
    /// Mean true velocity [rad/s].
    pub mean_rate_rad_s: f64,
    /// Number of cycles averaged.
    pub cycles: u32,
}

impl PhaseStat {
    /// `|mean error| / |mean rate|`.
    pub fn relative_error(&self) -> f64 {
        self.mean_error_rad_s.abs() / self.mean_rate_rad_s.abs()
    }
}

/// Which phases may be chosen for calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Selection {
    /// Phases slower than this fraction of the peak speed are not eligible
    /// (a relative error at a near-zero speed is meaningless).
    pub min_speed_fraction: f64,
    /// The two chosen phases must differ in rate by at least this fraction of
    /// the peak speed (eq. 23 divides by `|ω₁ − ω₂|`).
    pub min_separation_fraction: f64,
}

/// The best and second best phases and the implied scale error (eq. 23).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BestTwo {
    /// Smallest relative error.
    pub best: PhaseStat,
    /// Smallest relative error among phases of a distinct speed.
    pub second: PhaseStat,
    /// Eq. 23 with these two.
    pub implied_scale: f64,
}

fn peak_speed(stats: &[PhaseStat]) -> f64 {
    stats
        .iter()
        .map(|s| s.mean_rate_rad_s.abs())
        .fold(0.0, f64::max)
}

/// Pick the best phase and the best one at a distinct speed from candidates
/// `(key, score, rate)`, sorted by score.
fn pick(
    mut cands: Vec<(PhaseKey, f64, f64)>,
    peak: f64,
    sel: &Selection,
) -> Option<(PhaseKey, PhaseKey)> {
    cands.retain(|c| c.1.is_finite() && c.2.abs() >= sel.min_speed_fraction * peak);
    cands.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let best = *cands.first()?;
    // A distinct speed: never the best phase itself, even with a zero separation.
    let second = cands.iter().find(|c| {
        let d = (c.2 - best.2).abs();
        d > 0.0 && d >= sel.min_separation_fraction * peak
    })?;
    Some((best.0, second.0))
}

/// The paper's figures for one run: best, second best and eq. 23. Only phases
/// seen in every kept cycle are eligible.
pub fn best_two(stats: &[PhaseStat], sel: &Selection) -> Option<BestTwo> {
    let full = stats.iter().map(|s| s.cycles).max()?;
    let peak = peak_speed(stats);
    let cands = stats
        .iter()
        .filter(|s| s.cycles == full)
        .map(|s| (s.key, s.relative_error(), s.mean_rate_rad_s))
        .collect();
    let (k1, k2) = pick(cands, peak, sel)?;
    evaluate(stats, k1, k2)
}

/// Choose two phases on a set of runs (by their mean relative error over the
/// runs), without looking at the runs they will be evaluated on.
pub fn select_phases(runs: &[Vec<PhaseStat>], sel: &Selection) -> Option<(PhaseKey, PhaseKey)> {
    let first = runs.first()?;
    let full = first.iter().map(|s| s.cycles).max()?;
    let peak = peak_speed(first);
    let mut cands = Vec::new();
    'phase: for s in first.iter().filter(|s| s.cycles == full) {
        let (mut rel, mut rate) = (0.0, 0.0);
        for run in runs {
            match run.iter().find(|r| r.key == s.key && r.cycles == full) {
                Some(r) => {
                    rel += r.relative_error();
                    rate += r.mean_rate_rad_s;
                }
                None => continue 'phase,
            }
        }
        let n = runs.len() as f64;
        cands.push((s.key, rel / n, rate / n));
    }
    pick(cands, peak, sel)
}

/// The figures of a run at two given phases; `None` if the run lacks one.
pub fn evaluate(stats: &[PhaseStat], k1: PhaseKey, k2: PhaseKey) -> Option<BestTwo> {
    let best = *stats.iter().find(|s| s.key == k1)?;
    let second = *stats.iter().find(|s| s.key == k2)?;
    Some(BestTwo {
        best,
        second,
        implied_scale: implied_scale_error(
            best.mean_error_rad_s,
            second.mean_error_rad_s,
            best.mean_rate_rad_s,
            second.mean_rate_rad_s,
        ),
    })
}
