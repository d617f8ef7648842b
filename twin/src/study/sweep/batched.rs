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
//! own [`crate::study::seeds::best_two_series`] from the engine's per-phase statistics. The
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
use crate::study::seeds::{RowSeeds, SceneSeeds, SeedSet, dedup_row_keys, row_series};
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
    if m.scene.filter.estimate_hysteresis {
        return no("filter.estimate_hysteresis", "hysteresis filter");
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
    let sel = s.metrics.selection();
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
            dedup_row_keys(rows.iter_mut().map(|r| &mut r.row));
            ItemResult {
                item: it.index,
                point: it.point,
                seed: it.seed,
                rows,
            }
        })
        .collect())
}

/// A scene's per-seed metrics (the layout of `seeds.json`) from the batched
/// engine, for `twin baseline` / `twin check --engine cpu`
/// (docs/regression.md): `seeds` main seeds and as many held out, lane
/// `(base_seed, i)` for seed `i` of `0..2S`, the seeds `twin run --seeds S`
/// draws, reduced as `twin run` reduces them ([`crate::study::seeds::best_two_series`]: phases
/// chosen on all main seeds, evaluated on every held-out seed).
///
/// It holds the rows of the 2-state filter and smoother of every case the
/// engine covers; the second value lists what it leaves out, as
/// `(what, why)`: a case outside [`crate::sim::batch::coverage`] (e.g.
/// ILC), and the input-bias, hysteresis and gain-augmented rows, which the engine does
/// not run. A scene of which nothing is covered is an error.
///
/// With `heldout_at` (a baseline's seeds), each row's held-out seeds are
/// evaluated at the two phases that row's held-out series of `heldout_at`
/// names, where it names them, instead of at the phases chosen on this
/// run's main seeds: on fresh seeds the selection of a row whose phases
/// nearly tie can differ, and the held-out error at other phases is not the
/// same quantity (`twin check` skips such a comparison; measured at 1000
/// seeds: 4 of 36 held-out comparisons on two fresh seed sets).
///
/// # Errors
/// [`BatchError::Unsupported`] when no case is covered (naming the first
/// case's key), or a failed batch.
pub fn scene_seeds(
    m: &PointModel,
    seeds: u32,
    backend: Backend,
    threads: usize,
    heldout_at: Option<&SceneSeeds>,
) -> Result<(SceneSeeds, Vec<(String, String)>), BatchError> {
    let s = &m.scene;
    let lanes: Vec<Lane> = (0..2 * seeds)
        .map(|seed_index| Lane {
            base_seed: s.base_seed,
            seed_index: u64::from(seed_index),
        })
        .collect();
    let sel = s.metrics.selection();
    let mut skipped = Vec::new();
    if let Err(e) = filters_covered(m) {
        skipped.push((
            "input-bias / hysteresis / gain-augmented rows".to_owned(),
            e.to_string(),
        ));
    }
    let mut rows = Vec::new();
    let mut first_uncovered = None;
    for case in &s.cases {
        if let Err(e) = crate::sim::batch::coverage(s, &m.derived, case) {
            skipped.push((format!("case {}", case.id), e.to_string()));
            first_uncovered.get_or_insert(e);
            continue;
        }
        for update in s.update_models() {
            let runs = run_batch_lanes(s, &m.derived, case, update, &lanes, backend, threads)?;
            let (main, held) = runs.split_at(seeds as usize);
            for e in Estimator::PLAIN {
                let main_phases: Vec<Vec<PhaseStat>> =
                    main.iter().map(|r| phases_of(e, r)).collect();
                let held_phases: Vec<Vec<PhaseStat>> =
                    held.iter().map(|r| phases_of(e, r)).collect();
                let row = format!("rows/{}/{}/{}", case.id, update.name(), e.name());
                let at = heldout_at.and_then(|b| {
                    let s = b
                        .rows
                        .iter()
                        .find(|r| r.row == row)?
                        .series
                        .iter()
                        .find(|s| s.set == SeedSet::Heldout)?;
                    match s.phases.as_slice() {
                        [a, b] => Some([a.as_str(), b.as_str()]),
                        _ => None,
                    }
                });
                let series = row_series(
                    &main_phases,
                    &held_phases,
                    &sel,
                    &phase_name,
                    at,
                    main.iter().map(|r| r.tracking_rms_rad),
                );
                rows.push(RowSeeds { row, series });
            }
        }
    }
    if rows.is_empty()
        && let Some(e) = first_uncovered
    {
        return Err(e);
    }
    dedup_row_keys(rows.iter_mut().map(|r| &mut r.row));
    Ok((
        SceneSeeds {
            format: SceneSeeds::FORMAT.to_owned(),
            scene: s.name.clone(),
            base_seed: s.base_seed,
            seeds,
            rows,
        },
        skipped,
    ))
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
            let series = row_series(
                &[phases_of(*e, main)],
                &[phases_of(*e, held)],
                sel,
                &phase_name,
                None,
                [main.tracking_rms_rad],
            );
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

/// The per-phase statistics of estimator `e` (filter or smoother) of a run.
fn phases_of(e: Estimator, r: &SeedMetrics) -> Vec<PhaseStat> {
    if e.is_filter() {
        r.filter_phases.clone()
    } else {
        r.smoother_phases.clone()
    }
}
