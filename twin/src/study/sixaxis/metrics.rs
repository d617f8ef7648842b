//! Per-axis phase statistics of the six-axis study's estimators.

use serde::Serialize;
use twin_estimation::EstimationError;
use twin_estimation::metrics::{PhaseAccumulator, PhaseClock, PhaseStat};

use crate::study::estimator::Estimator;

/// Per-phase statistics of items `(tick, event (sensor, direction) or
/// sample, estimated rate, true rate)` over the kept cycles (as the run
/// loop), and the RMS error and RMS true rate over the kept sample nodes.
pub fn phase_stats(
    clock: PhaseClock,
    first: u64,
    cycles: u64,
    items: impl Iterator<Item = (u64, Option<(u32, i8)>, f64, f64)>,
) -> Result<AxisStats, EstimationError> {
    let mut acc = PhaseAccumulator::default();
    let mut occurrence = crate::sim::phases::EventPhases::default();
    let (mut se, mut sr, mut n) = (0.0, 0.0, 0u64);
    for (tick, ev, est, truth) in items {
        let cycle = clock.cycle(tick);
        if cycle < first || cycle >= cycles {
            continue;
        }
        let key = match ev {
            None => {
                se += (est - truth).powi(2);
                sr += truth * truth;
                n += 1;
                clock.sample_phase(tick)
            }
            Some((sensor, direction)) => occurrence.key(cycle, sensor, direction),
        };
        acc.add(key, est, truth)?;
    }
    let nf = n.max(1) as f64;
    Ok(AxisStats {
        phases: acc.finish(),
        rms_error_rad_s: (se / nf).sqrt(),
        rms_rate_rad_s: (sr / nf).sqrt(),
    })
}

/// A node as the metrics see it: tick, event `(sensor, direction)` or
/// sample, estimated and true rate.
pub type Item = (u64, Option<(u32, i8)>, f64, f64);

/// One axis's statistics from one run of one estimator.
#[derive(Debug, Clone, Default)]
pub struct AxisStats {
    /// Per-phase cycle-averaged errors.
    pub phases: Vec<PhaseStat>,
    /// RMS of `estimate − truth` over the kept slow samples [rad/s].
    pub rms_error_rad_s: f64,
    /// RMS true rate over the same samples [rad/s].
    pub rms_rate_rad_s: f64,
}

/// The two six-axis estimators compared on the same samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SixAxisFilter {
    /// Six per-axis 2-state threshold filters.
    PerAxis,
    /// One coupled 12-state threshold filter on the linearisation.
    Coupled,
}

impl SixAxisFilter {
    /// Both, in the order results are written.
    pub const ALL: [Self; 2] = [Self::PerAxis, Self::Coupled];

    /// The name in `summary.json`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::PerAxis => "per_axis",
            Self::Coupled => "coupled",
        }
    }
}

/// The estimates of each filter kind: its forward filter and its smoother.
pub const ESTIMATORS: [Estimator; 2] = Estimator::PLAIN;

/// One update model's statistics in one seed, per filter kind, estimator
/// ([`ESTIMATORS`]) and axis.
#[derive(Debug, Clone, Default)]
pub struct VariantStats {
    /// `[kind][estimator][axis]`.
    stats: [[[AxisStats; 6]; 2]; 2],
}

impl VariantStats {
    fn index(kind: SixAxisFilter, estimator: Estimator) -> (usize, usize) {
        let k = match kind {
            SixAxisFilter::PerAxis => 0,
            SixAxisFilter::Coupled => 1,
        };
        (k, usize::from(!estimator.is_filter()))
    }

    /// The per-axis statistics of one filter kind and estimator.
    pub fn get(&self, kind: SixAxisFilter, estimator: Estimator) -> &[AxisStats; 6] {
        let (k, e) = Self::index(kind, estimator);
        &self.stats[k][e]
    }

    /// The same, to fill in.
    pub fn get_mut(&mut self, kind: SixAxisFilter, estimator: Estimator) -> &mut [AxisStats; 6] {
        let (k, e) = Self::index(kind, estimator);
        &mut self.stats[k][e]
    }
}
