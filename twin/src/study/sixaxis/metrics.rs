//! Per-axis phase statistics of the six-axis study's estimators.

use twin_estimation::metrics::{PhaseAccumulator, PhaseClock, PhaseStat};

/// Per-phase statistics of items `(tick, event (sensor, direction) or
/// sample, estimated rate, true rate)` over the kept cycles (as the run
/// loop), and the RMS error and RMS true rate over the kept sample nodes.
pub fn phase_stats(
    clock: PhaseClock,
    first: u64,
    cycles: u64,
    items: impl Iterator<Item = (u64, Option<(u32, i8)>, f64, f64)>,
) -> AxisStats {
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
        acc.add(key, est, truth);
    }
    let nf = n.max(1) as f64;
    AxisStats {
        phases: acc.finish(),
        rms_error_rad_s: (se / nf).sqrt(),
        rms_rate_rad_s: (sr / nf).sqrt(),
    }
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

/// Filter kinds compared.
pub const KINDS: [&str; 2] = ["per_axis", "coupled"];

/// Estimators compared.
pub const ESTIMATORS: [&str; 2] = ["filter", "smoother"];

/// One seed's phase statistics: `[variant][kind][estimator][axis]`.
pub type SeedStats = Vec<[[[AxisStats; 6]; 2]; 2]>;
