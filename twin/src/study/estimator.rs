//! Which estimate a result row reports: the forward filter or the RTS
//! smoother, of the 2-state threshold filter or of its gain-augmented form.

use serde::Serialize;

/// The estimate a row of `summary.json` reports (serialised as its
/// [`name`](Self::name)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// The 2-state threshold Kalman filter's a posteriori estimate.
    Filter,
    /// The RTS smoother's estimate over the filter's nodes (eqs. 17–18
    /// corrected).
    Smoother,
    /// The gain-augmented filter (`filter.estimate_analog_gain`).
    AugmentedFilter,
    /// The RTS smoother over the gain-augmented filter.
    AugmentedSmoother,
    /// The input-bias filter (`filter.estimate_input_bias`).
    BiasFilter,
    /// The RTS smoother over the input-bias filter.
    BiasSmoother,
    /// The hysteresis filter (`filter.estimate_hysteresis`).
    HystFilter,
    /// The RTS smoother over the hysteresis filter.
    HystSmoother,
}

impl Estimator {
    /// Every estimator, in the order rows are written.
    pub const ALL: [Self; 8] = [
        Self::Filter,
        Self::Smoother,
        Self::AugmentedFilter,
        Self::AugmentedSmoother,
        Self::BiasFilter,
        Self::BiasSmoother,
        Self::HystFilter,
        Self::HystSmoother,
    ];

    /// The forward filter and its smoother (of the 2-state filter).
    pub const PLAIN: [Self; 2] = [Self::Filter, Self::Smoother];

    /// The forward filter and its smoother of the gain-augmented filter.
    pub const AUGMENTED: [Self; 2] = [Self::AugmentedFilter, Self::AugmentedSmoother];

    /// The forward filter and its smoother of the input-bias filter.
    pub const BIAS: [Self; 2] = [Self::BiasFilter, Self::BiasSmoother];

    /// The forward filter and its smoother of the hysteresis filter.
    pub const HYST: [Self; 2] = [Self::HystFilter, Self::HystSmoother];

    /// The name in `summary.json`, tables and profiles.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Filter => "filter",
            Self::Smoother => "smoother",
            Self::AugmentedFilter => "augmented_filter",
            Self::AugmentedSmoother => "augmented_smoother",
            Self::BiasFilter => "bias_filter",
            Self::BiasSmoother => "bias_smoother",
            Self::HystFilter => "hyst_filter",
            Self::HystSmoother => "hyst_smoother",
        }
    }

    /// A forward filter (its estimate at a node uses the data up to it);
    /// otherwise a smoother.
    pub const fn is_filter(self) -> bool {
        matches!(
            self,
            Self::Filter | Self::AugmentedFilter | Self::BiasFilter | Self::HystFilter
        )
    }

    /// Of the gain-augmented filter.
    pub const fn is_augmented(self) -> bool {
        matches!(self, Self::AugmentedFilter | Self::AugmentedSmoother)
    }
}

#[cfg(test)]
mod tests {
    use super::Estimator;

    #[test]
    fn serialised_names_are_the_names() {
        for e in Estimator::ALL {
            let json = serde_json::to_string(&e).unwrap_or_default();
            assert_eq!(json, format!("\"{}\"", e.name()), "{e:?}");
        }
    }
}
