//! The one error type of this crate.

/// Everything that can go wrong while estimating. Numerical failures carry what
/// failed so a caller can report it once.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimationError {
    /// A state or covariance became NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
    },
    /// A covariance has a negative variance or violates `|P_ij|² ≤ P_ii P_jj`.
    #[error("covariance is not positive semi-definite in {what}")]
    NotPositiveSemiDefinite {
        /// Which quantity.
        what: &'static str,
    },
    /// The innovation variance `C P C' + R` is not positive: the update is undefined.
    #[error("singular innovation variance {variance:e} in {what}")]
    SingularInnovation {
        /// Which update.
        what: &'static str,
        /// The offending variance.
        variance: f64,
    },
    /// A parameter is outside its allowed range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// What is allowed.
        reason: String,
    },
    /// An event does not lie inside the slow period being processed, or events
    /// are not in time order.
    #[error(
        "threshold event at tick {tick} is outside the period ({start}, {end}] or out of order"
    )]
    EventOutOfPeriod {
        /// Event tick.
        tick: u64,
        /// Exclusive start tick of the period.
        start: u64,
        /// Inclusive end tick of the period.
        end: u64,
    },
    /// An interval longer than the precomputed discretisation cache.
    #[error("interval of {ticks} ticks exceeds the discretisation cache of {max} ticks")]
    IntervalTooLong {
        /// Requested ticks.
        ticks: u64,
        /// Cache size.
        max: usize,
    },
    /// The stored run is empty or inconsistent.
    #[error("invalid run: {reason}")]
    InvalidRun {
        /// What is wrong.
        reason: String,
    },
}
