//! Running the items of a sweep with the per-seed engine (`--engine run`):
//! point `p`'s scene (the spec's scene with the point's overrides, loaded
//! and derived once per point) with `base_seed = base + k` for seed `k`,
//! one main and one held-out seed, reduced to that seed's `seeds.json`
//! values ([`crate::study::summary::Summary::seeds`]).
//!
//! Items run on `threads` workers with results in item order
//! ([`crate::study::jobs::map_in_order`]; each item itself on one thread),
//! so the result is the same for any thread count.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::model::derived::Derived;
use crate::scene::Scene;
use crate::study::experiment::run_scene_with;
use crate::study::runner::RunOptions;
use crate::study::sweep::error::SweepError;
use crate::study::sweep::shard::Item;
use crate::study::sweep::spec::Plan;

/// Points whose scenes and models are held at once.
const POINTS_PER_CHUNK: usize = 256;

/// Which engine runs the items.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engine {
    /// The per-seed engine of `twin run`.
    Run,
    /// The batched CPU engine (issue 14; not in this build).
    Cpu,
    /// The batched wgpu engine (issue 14; not in this build).
    Gpu,
}

impl Engine {
    /// The engine's CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Run => "run",
            Self::Cpu => "cpu",
            Self::Gpu => "gpu",
        }
    }
}

/// One metric value of one row, its float as IEEE-754 bits so that a
/// shard's file gives the merge the value bit for bit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MetricBits {
    /// The metric's name (as in `seeds.json`).
    pub metric: String,
    /// `f64::to_bits` of the value; `None` where the seed has none.
    pub bits: Option<u64>,
}

/// One row (`rows/<case>/<update>/<estimator>`, `calibration/…`,
/// `six_axis/…`) of one item.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ItemRow {
    /// The row's key, as in `seeds.json`.
    pub row: String,
    /// Its metrics, in `seeds.json` order.
    pub metrics: Vec<MetricBits>,
}

/// What one item produced.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ItemResult {
    /// Item index.
    pub item: u64,
    /// Point index.
    pub point: usize,
    /// Seed index within the point.
    pub seed: u32,
    /// Its rows.
    pub rows: Vec<ItemRow>,
}

/// A point's scene and derived model.
#[derive(Debug)]
pub struct PointModel {
    /// The scene with the point's overrides.
    pub scene: Scene,
    /// Its derived constants.
    pub derived: Derived,
}

/// Load and derive point `p` of `plan` (scene file `scene`).
pub fn load_point(plan: &Plan, scene: &Path, p: usize) -> Result<PointModel, SweepError> {
    let s = crate::scene::load_with_overrides(scene, &plan.overrides(p))
        .map_err(|error| SweepError::Scene { point: p, error })?;
    let d = Derived::new(&s).map_err(|error| SweepError::Derive { point: p, error })?;
    if let Some(m) = &d.stage {
        crate::model::six_axis::drive::check_drivable(&s, m).map_err(|e| SweepError::Drive {
            point: p,
            key: e.key,
            message: e.message,
        })?;
    }
    Ok(PointModel {
        scene: s,
        derived: d,
    })
}

/// The values of one series at one seed: its only value, or the mean of
/// its present values where a series has several per seed (per-fit series
/// of calibrations with several fits), `None` when it has none.
fn one_value(values: &[Option<f64>]) -> Option<f64> {
    match values {
        [v] => *v,
        [] => None,
        many => {
            let present: Vec<f64> = many.iter().flatten().copied().collect();
            (!present.is_empty()).then(|| crate::study::stats::mean(present.iter().copied()))
        }
    }
}

/// Run one item at its point.
pub fn run_item(plan: &Plan, m: &PointModel, it: Item) -> Result<ItemResult, SweepError> {
    let mut s = m.scene.clone();
    s.base_seed = plan.base_seed + u64::from(it.seed);
    let opts = RunOptions {
        threads: 1,
        seeds: Some(1),
        record_seed: None,
    };
    let r = run_scene_with(&s, &m.derived, &opts).map_err(|error| SweepError::Run {
        point: it.point,
        seed: it.seed,
        error,
    })?;
    let seeds = r.summary.seeds(s.base_seed);
    let rows = seeds
        .rows
        .into_iter()
        .map(|row| ItemRow {
            row: row.row,
            metrics: row
                .series
                .iter()
                .map(|x| MetricBits {
                    metric: x.metric.clone(),
                    bits: one_value(&x.values).map(f64::to_bits),
                })
                .collect(),
        })
        .collect();
    Ok(ItemResult {
        item: it.index,
        point: it.point,
        seed: it.seed,
        rows,
    })
}

/// Run `items` of `plan` with `engine` on `threads` workers, results in
/// item order; `progress(done, total)` after each item (from any worker).
pub fn run_items(
    plan: &Plan,
    scene: &Path,
    items: &[Item],
    engine: Engine,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<ItemResult>, SweepError> {
    if engine != Engine::Run {
        return Err(SweepError::EngineUnavailable {
            engine: engine.name(),
        });
    }
    // Points in chunks, so that a design of many points holds only one
    // chunk's scenes and models at a time (results stay in item order).
    let done = AtomicUsize::new(0);
    let mut results = Vec::with_capacity(items.len());
    let mut start = 0;
    while start < items.len() {
        let first = items[start].point;
        let end = items[start..]
            .iter()
            .position(|i| i.point >= first + POINTS_PER_CHUNK)
            .map_or(items.len(), |e| start + e);
        let chunk = &items[start..end];
        let mut needed: Vec<usize> = chunk.iter().map(|i| i.point).collect();
        needed.dedup();
        let models =
            crate::study::jobs::map_in_order(&needed, threads, |_, &p| load_point(plan, scene, p));
        let mut by_point = std::collections::BTreeMap::new();
        for (p, m) in needed.iter().zip(models) {
            by_point.insert(*p, m?);
        }
        let part = crate::study::jobs::map_in_order(chunk, threads, |_, it| {
            let r = match by_point.get(&it.point) {
                Some(m) => run_item(plan, m, *it),
                None => load_point(plan, scene, it.point).and_then(|m| run_item(plan, &m, *it)),
            };
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, items.len());
            r
        });
        for r in part {
            results.push(r?);
        }
        start = end;
    }
    Ok(results)
}
