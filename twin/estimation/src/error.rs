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
    /// Fewer threshold intervals than the fit has unknowns plus one.
    #[error("{intervals} threshold intervals, at least {needed} needed")]
    TooFewIntervals {
        /// Intervals available.
        intervals: usize,
        /// Intervals needed.
        needed: usize,
    },
    /// Fewer than two distinct threshold levels: the gain is not identifiable.
    #[error("{levels} distinct threshold level(s), at least 2 needed")]
    TooFewLevels {
        /// Distinct levels seen.
        levels: usize,
    },
    /// Times that must increase strictly do not.
    #[error("{what} times are not strictly increasing at index {index}")]
    NotSorted {
        /// Which series.
        what: &'static str,
        /// First index whose time is not after its predecessor's.
        index: usize,
    },
    /// A time outside the span that a record covers.
    #[error("time {time_s} s is outside the {what} record [{first_s}, {last_s}] s")]
    NotCovered {
        /// Which record.
        what: &'static str,
        /// The time asked for.
        time_s: f64,
        /// Start of the record.
        first_s: f64,
        /// End of the record.
        last_s: f64,
    },
    /// A least-squares design whose columns are (numerically) dependent.
    #[error("singular design in {what}: {reason}")]
    SingularDesign {
        /// Which fit.
        what: &'static str,
        /// Which columns, or why.
        reason: String,
    },
    /// Threshold crossings that a continuous angle cannot produce.
    #[error("crossing {index} is inconsistent: {reason}")]
    InconsistentCrossing {
        /// Index of the offending crossing.
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
}
