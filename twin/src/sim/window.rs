//! The averaged ("kept") cycles of a run and the tracking error over them,
//! as both simulated paths measure them: the last `metrics.averaged_cycles`
//! cycles of an axis's phase clock.

use twin_estimation::metrics::PhaseClock;

/// The kept cycles of one axis: `first ≤ cycle < cycles` on `clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeptCycles {
    /// The axis's phase clock.
    pub clock: PhaseClock,
    /// First kept cycle.
    pub first: u64,
    /// Cycles in the run (one past the last kept).
    pub cycles: u64,
}

impl KeptCycles {
    /// The last `averaged` of `cycles` cycles of `clock`.
    pub fn last(clock: PhaseClock, cycles: u64, averaged: u64) -> Self {
        Self {
            clock,
            first: cycles.saturating_sub(averaged),
            cycles,
        }
    }

    /// Whether `cycle` is kept.
    #[inline]
    pub fn has_cycle(&self, cycle: u64) -> bool {
        cycle >= self.first && cycle < self.cycles
    }

    /// Whether the cycle of `tick` is kept.
    #[inline]
    pub fn has_tick(&self, tick: u64) -> bool {
        self.has_cycle(self.clock.cycle(tick))
    }
}

/// RMS of the tracking error `θ − r` over the slow samples added.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackingRms {
    sum_sq: f64,
    n: u64,
}

impl TrackingRms {
    /// Adds one sample's error.
    #[inline]
    pub fn add(&mut self, error_rad: f64) {
        self.sum_sq += error_rad.powi(2);
        self.n += 1;
    }

    /// The RMS (0 with no samples).
    pub fn rms(&self) -> f64 {
        (self.sum_sq / self.n.max(1) as f64).sqrt()
    }
}
