//! Running the items of a sweep on the batched engine (`--engine cpu|gpu`,
//! [`crate::sim::batch`]): per point, every seed of the point among the
//! items, in one batch per (case, update model) of the point's scene.
//!
//! Seed `k` of a point is what `twin run --seeds 1 --set base_seed=base+k`
//! runs (docs/sweep.md), so in the batch it is two lanes: the main seed
//! (base seed `base + k`, seed index 0) and its held-out seed (the same base
//! seed, index 1: `twin run` with one seed holds out seed `S = 1`). Its
//! rows are `rows/<case>/<update>/<estimator>` for the 2-state filter and
//! its smoother, with the metrics of `seeds.json` under their names
//! (`best_ppm`, `second_ppm`, `implied_scale_ppm`, `quadrature_ppm`, the
//! three `heldout_*` and `tracking_rms_rad`), reduced by the study layer's
//! own [`best_two_series`] from the engine's per-phase statistics. The
//! engine computes every one of them; what it does not run is an error, not
//! a missing row: a scene outside its coverage
//! ([`crate::sim::batch::coverage`]), and the input-bias and gain-augmented
//! filters (`filter.estimate_input_bias`, `filter.estimate_analog_gain`),
//! are [`BatchError::Unsupported`] naming the key. Calibration and
//! six-axis rows need the gyro or a stage, which are outside it too.
//!
//! The lanes of a batch run on `threads` CPU threads in contiguous blocks
//! ([`crate::sim::batch::run_lanes`]), so the result does not depend on
//! the thread count; points run one after another.

use std::collections::BTreeMap;

use twin_estimation::metrics::{PhaseStat, Selection};

use crate::scene::UpdateModel;
use crate::sim::batch::{Backend, BatchError, Lane, SeedMetrics, run_batch_lanes};
use crate::study::estimator::Estimator;
use crate::study::reduce::phase_name;
use crate::study::seeds::{SeedSet, Series, best_two_series};
use crate::study::sweep::error::SweepError;
use crate::study::sweep::item::{ItemResult, ItemRow, MetricBits, PointModel};
use crate::study::sweep::shard::Item;
use crate::study::sweep::spec::Plan;

/// The batched engine's error for the filters it does not run.
fn filters_covered(m: &PointModel) -> Result<(), BatchError> {
    let no = |key: &str, what: &str| {
        Err(BatchError::Unsupported {
            key: key.to_owned(),
            why: format!(
                "the {what} is not batched (the batched engine runs the 2-state filter and its smoother; set it to false in the spec's `set` to sweep those rows alone)"
            ),
        })
    };
    if m.scene.filter.estimate_input_bias {
        return no("filter.estimate_input_bias", "input-bias filter");
    }
    if m.scene.filter.estimate_analog_gain {
        return no("filter.estimate_analog_gain", "gain-augmented filter");
    }
    Ok(())
}

/// Whether point `m` is inside the batched engine: every case's coverage
/// and the filters, checked before anything runs.
///
/// # Errors
/// [`BatchError::Unsupported`] naming the first uncovered key.
pub fn check_point(m: &PointModel) -> Result<(), BatchError> {
    filters_covered(m)?;
    for case in &m.scene.cases {
        crate::sim::batch::coverage(&m.scene, &m.derived, case)?;
    }
    Ok(())
}

/// The items `chunk` (in item order) of the points `models` holds (every
/// point of the chunk), on `backend` (named `engine.1`): every point checked
/// against the engine's coverage first, then point by point, `done(n)`
/// after each point's `n` items. Results in item order.
///
/// # Errors
/// [`SweepError::Batch`] naming the first uncovered point (before anything
/// runs), or the first failing point.
pub fn run_chunk(
    plan: &Plan,
    chunk: &[Item],
    models: &BTreeMap<usize, PointModel>,
    engine: (Backend, &'static str),
    threads: usize,
    done: &mut dyn FnMut(usize),
) -> Result<Vec<ItemResult>, SweepError> {
    for (&point, m) in models {
        check_point(m).map_err(|error| SweepError::Batch {
            point,
            engine: engine.1,
            error,
        })?;
    }
    let mut out = Vec::with_capacity(chunk.len());
    // Items are in index order: a point's items are adjacent, and the
    // groups come in the (ascending) order of `models`.
    for (group, (&point, m)) in chunk.chunk_by(|a, b| a.point == b.point).zip(models) {
        debug_assert_eq!(group[0].point, point);
        out.extend(run_point(
            plan, m, point, group, engine.0, engine.1, threads,
        )?);
        done(group.len());
    }
    Ok(out)
}

/// The items `items` (all of point `point`, in item order) on `backend`:
/// their results in item order.
///
/// # Errors
/// [`SweepError::Batch`] naming the point: a scene outside the engine, or
/// a failed batch.
pub fn run_point(
    plan: &Plan,
    m: &PointModel,
    point: usize,
    items: &[Item],
    backend: Backend,
    engine: &'static str,
    threads: usize,
) -> Result<Vec<ItemResult>, SweepError> {
    let err = |error| SweepError::Batch {
        point,
        engine,
        error,
    };
    check_point(m).map_err(err)?;
    let s = &m.scene;
    let lanes: Vec<Lane> = items
        .iter()
        .flat_map(|it| {
            let base_seed = plan.base_seed + u64::from(it.seed);
            [0, 1].map(|seed_index| Lane {
                base_seed,
                seed_index,
            })
        })
        .collect();
    let sel = Selection {
        min_speed_fraction: s.metrics.min_speed_fraction,
        min_separation_fraction: s.metrics.min_separation_fraction,
    };
    let mut rows: Vec<Vec<ItemRow>> = vec![Vec::new(); items.len()];
    for case in &s.cases {
        for update in s.update_models() {
            let runs = run_batch_lanes(s, &m.derived, case, update, &lanes, backend, threads)
                .map_err(err)?;
            for (j, pair) in runs.chunks_exact(2).enumerate() {
                if let [main, held] = pair {
                    rows[j].extend(item_rows(&case.id, update, main, held, &sel));
                }
            }
        }
    }
    Ok(items
        .iter()
        .zip(rows)
        .map(|(it, mut rows)| {
            dedup_keys(&mut rows);
            ItemResult {
                item: it.index,
                point: it.point,
                seed: it.seed,
                rows,
            }
        })
        .collect())
}

/// One seed's rows of one (case, update): filter, then smoother, each with
/// the metrics of `seeds.json` in its order.
fn item_rows(
    case: &str,
    update: UpdateModel,
    main: &SeedMetrics,
    held: &SeedMetrics,
    sel: &Selection,
) -> Vec<ItemRow> {
    Estimator::PLAIN
        .iter()
        .map(|e| {
            let pick = |r: &SeedMetrics| -> Vec<PhaseStat> {
                if e.is_filter() {
                    r.filter_phases.clone()
                } else {
                    r.smoother_phases.clone()
                }
            };
            let mut series = best_two_series(&[pick(main)], &[pick(held)], sel, &phase_name);
            series.push(Series::new(
                "tracking_rms_rad",
                SeedSet::Main,
                vec![Some(main.tracking_rms_rad)],
            ));
            ItemRow {
                row: format!("rows/{case}/{}/{}", update.name(), e.name()),
                metrics: series
                    .iter()
                    .map(|x| MetricBits {
                        metric: x.metric.clone(),
                        bits: x.values.first().copied().flatten().map(f64::to_bits),
                    })
                    .collect(),
            }
        })
        .collect()
}

/// Repeated row keys get `#2`, `#3`, … as in `seeds.json`
/// ([`crate::study::summary::Summary::seeds`]).
fn dedup_keys(rows: &mut [ItemRow]) {
    let mut seen = std::collections::BTreeMap::<String, usize>::new();
    for r in rows {
        let n = seen.entry(r.row.clone()).or_insert(0);
        *n += 1;
        if *n > 1 {
            r.row = format!("{}#{n}", r.row);
        }
    }
}
