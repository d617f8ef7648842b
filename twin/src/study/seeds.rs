//! Per-seed values of the metrics `summary.json` reports as means or RMS
//! over seeds, so that a check (`twin check`, a user's own CI) can test them
//! against seed noise instead of comparing two means (docs/regression.md).
//!
//! Written next to `summary.json` as `seeds.json` ([`crate::io::output`]);
//! `summary.json` itself is unchanged. A value is `None` (JSON `null`) for a
//! seed where the metric does not exist (no two eligible phases).

use serde::{Deserialize, Serialize};
use twin_estimation::metrics::{
    BestTwo, PhaseKey, PhaseStat, Selection, best_two, evaluate, select_phases,
};

/// Which seeds a series is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedSet {
    /// The main seeds `0..S`.
    Main,
    /// The held-out seeds `S..2S`.
    Heldout,
    /// Per-seed fits whose seed indices are not kept (in seed order, seeds
    /// without a fit skipped): only comparable by position when the counts
    /// agree.
    Fits,
}

/// The per-seed values of one metric of one row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Series {
    /// The metric's name in `summary.json` (e.g. `heldout_best_ppm`).
    pub metric: String,
    /// Which seeds the values are over.
    pub set: SeedSet,
    /// One value per seed (or per fit), `None` where the seed has none.
    pub values: Vec<Option<f64>>,
    /// Held-out series: the two phases chosen on the main seeds at which
    /// every value was measured (values of two runs are draws of one
    /// distribution only when these agree). Empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub phases: Vec<String>,
}

impl Series {
    /// A series of `metric` over `set`.
    pub fn new(metric: &str, set: SeedSet, values: Vec<Option<f64>>) -> Self {
        Self {
            metric: metric.to_owned(),
            set,
            values,
            phases: Vec::new(),
        }
    }

    /// The same series, measured at `phases`.
    pub fn at(mut self, phases: &[String]) -> Self {
        self.phases = phases.to_vec();
        self
    }
}

/// The per-seed values of one row of `summary.json`, named by a stable key
/// (e.g. `rows/3/timing_aware/smoother`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowSeeds {
    /// The row's key.
    pub row: String,
    /// Its metrics.
    pub series: Vec<Series>,
}

/// The per-seed values of a whole scene (`seeds.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneSeeds {
    /// Format tag, [`SceneSeeds::FORMAT`].
    pub format: String,
    /// Scene name.
    pub scene: String,
    /// The scene's `base_seed`: seeds coincide when it and `seeds` do.
    pub base_seed: u64,
    /// Main seeds `S` (as many held out).
    pub seeds: u32,
    /// Every row's values.
    pub rows: Vec<RowSeeds>,
}

impl SceneSeeds {
    /// The format tag of this layout.
    pub const FORMAT: &'static str = "twin-seeds/1";
}

/// The per-seed best-two figures of a set of main and held-out seeds: what
/// [`crate::study::stats::SeedReduction`] averages, seed by seed
/// (`phase_name`: [`crate::study::reduce::phase_name`]).
pub fn best_two_series(
    main: &[Vec<PhaseStat>],
    held: &[Vec<PhaseStat>],
    sel: &Selection,
    phase_name: &dyn Fn(&PhaseKey) -> String,
) -> Vec<Series> {
    best_two_series_at(main, held, sel, phase_name, None)
}

/// [`best_two_series`], its held-out seeds evaluated at the phases named
/// `at` (e.g. a baseline's, so that a check on fresh seeds compares the
/// held-out error at the same two phases) instead of at the phases chosen
/// on `main`; a name that is not a phase of the first main seed falls back
/// to the selection on `main`.
pub fn best_two_series_at(
    main: &[Vec<PhaseStat>],
    held: &[Vec<PhaseStat>],
    sel: &Selection,
    phase_name: &dyn Fn(&PhaseKey) -> String,
    at: Option<[&str; 2]>,
) -> Vec<Series> {
    let per: Vec<Option<BestTwo>> = main.iter().map(|st| best_two(st, sel)).collect();
    let named = at.and_then(|[a, b]| {
        let key = |name: &str| {
            main.first()?
                .iter()
                .map(|p| p.key)
                .find(|k| phase_name(k) == name)
        };
        Some((key(a)?, key(b)?))
    });
    let chosen = named.or_else(|| select_phases(main, sel));
    let heldout: Vec<Option<BestTwo>> = match chosen {
        Some((k1, k2)) => held.iter().map(|st| evaluate(st, k1, k2)).collect(),
        None => vec![None; held.len()],
    };
    let phases: Vec<String> = chosen
        .map(|(a, b)| vec![phase_name(&a), phase_name(&b)])
        .unwrap_or_default();
    let ppm = |v: &[Option<BestTwo>], f: &dyn Fn(&BestTwo) -> f64| {
        v.iter().map(|b| b.as_ref().map(|b| f(b) * 1e6)).collect()
    };
    let best = |b: &BestTwo| b.best.relative_error();
    let second = |b: &BestTwo| b.second.relative_error();
    let implied = |b: &BestTwo| b.implied_scale;
    let quad = |b: &BestTwo| b.best.relative_error().hypot(b.second.relative_error());
    vec![
        Series::new("best_ppm", SeedSet::Main, ppm(&per, &best)),
        Series::new("second_ppm", SeedSet::Main, ppm(&per, &second)),
        Series::new("implied_scale_ppm", SeedSet::Main, ppm(&per, &implied)),
        Series::new("quadrature_ppm", SeedSet::Main, ppm(&per, &quad)),
        Series::new("heldout_best_ppm", SeedSet::Heldout, ppm(&heldout, &best)).at(&phases),
        Series::new(
            "heldout_second_ppm",
            SeedSet::Heldout,
            ppm(&heldout, &second),
        )
        .at(&phases),
        Series::new(
            "heldout_implied_scale_ppm",
            SeedSet::Heldout,
            ppm(&heldout, &implied),
        )
        .at(&phases),
    ]
}

/// Repeated row keys get `#2`, `#3`, … (none is expected), so that every
/// key of `seeds.json` and of a sweep's rows is unique.
pub fn dedup_row_keys<'a>(keys: impl Iterator<Item = &'a mut String>) {
    let mut seen = std::collections::BTreeMap::<String, usize>::new();
    for key in keys {
        let n = seen.entry(key.clone()).or_insert(0);
        *n += 1;
        if *n > 1 {
            *key = format!("{key}#{n}");
        }
    }
}

/// A Table I row's per-seed series (`seeds.json`): the best-two figures of
/// [`best_two_series_at`] and `tracking_rms_rad` over the main seeds
/// (`tracking`, one per main seed).
pub fn row_series(
    main: &[Vec<PhaseStat>],
    held: &[Vec<PhaseStat>],
    sel: &Selection,
    phase_name: &dyn Fn(&PhaseKey) -> String,
    at: Option<[&str; 2]>,
    tracking: impl IntoIterator<Item = f64>,
) -> Vec<Series> {
    let mut v = best_two_series_at(main, held, sel, phase_name, at);
    v.push(Series::new(
        "tracking_rms_rad",
        SeedSet::Main,
        all(tracking),
    ));
    v
}

/// Every value of `v` as a present value.
pub fn all(v: impl IntoIterator<Item = f64>) -> Vec<Option<f64>> {
    v.into_iter().map(Some).collect()
}

/// The per-fit values of a calibration row from its fits `(K, V_b,
/// implied)` against the true gain `k` and bias `b`: the signed relative
/// gain error [ppm] and bias error [V] whose RMS the row reports.
pub fn fit_series(fits: &[(f64, f64, f64)], (k, b): (f64, f64)) -> Vec<Series> {
    vec![
        Series::new(
            "gain_error_ppm",
            SeedSet::Fits,
            all(fits.iter().map(|f| (f.0 - k) / k * 1e6)),
        ),
        Series::new(
            "bias_error_v",
            SeedSet::Fits,
            all(fits.iter().map(|f| f.1 - b)),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::stats::{SeedReduction, mean};

    fn stat(index: u32, rate: f64, err: f64) -> PhaseStat {
        PhaseStat {
            key: PhaseKey::Sample { index },
            cycles: 4,
            mean_rate_rad_s: rate,
            mean_error_rad_s: err,
        }
    }

    /// The means of the per-seed series are the means `reduce` reports
    /// (same seeds, same selection), seeds without a selection skipped.
    #[test]
    fn series_means_are_the_reduction_means() {
        let sel = Selection {
            min_speed_fraction: 0.1,
            min_separation_fraction: 0.1,
        };
        let seed = |k: f64| {
            vec![
                stat(0, 10.0, 0.01 * k),
                stat(1, 5.0, 0.02),
                stat(2, 1.0, 0.3 * k),
            ]
        };
        let main: Vec<_> = [1.0, 2.0, 3.0].map(seed).to_vec();
        let held: Vec<_> = [0.5, 4.0].map(seed).to_vec();
        let series = best_two_series(&main, &held, &sel, &|k| format!("{k:?}"));
        let red = SeedReduction::new(&main, &held, &sel);
        let get = |m: &str| {
            let s = series
                .iter()
                .find(|s| s.metric == m)
                .map(|s| s.values.clone());
            mean(s.unwrap_or_default().into_iter().flatten())
        };
        let best = mean(red.per_seed.iter().map(|b| b.best.relative_error() * 1e6));
        let held_best = mean(red.heldout.iter().map(|b| b.best.relative_error() * 1e6));
        assert_eq!(get("best_ppm"), best);
        assert_eq!(get("heldout_best_ppm"), held_best);
        assert_eq!(series[0].values.len(), 3);
        assert_eq!(series[4].values.len(), 2);
    }
}
