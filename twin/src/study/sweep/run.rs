//! Running the items of a sweep with the per-seed engine (`--engine run`):
//! point `p`'s scene (the spec's scene with the point's overrides, loaded
//! and derived once per point) with `base_seed = base + k` for seed `k`,
//! one main and one held-out seed, reduced to that seed's `seeds.json`
//! values ([`crate::study::summary::Summary::seeds`]).
//!
//! Items run on `threads` workers with results in item order
//! ([`crate::study::jobs::map_in_order`]; each item itself on one thread),
//! so the result is the same for any thread count.
//!
//! With `--engine cpu|gpu` the items of each point run on the batched
//! engine instead ([`crate::study::sweep::batched`]), after [`Engine::resolve`]
//! has found the engine actually used (the CPU one where no GPU adapter has
//! `f64`).

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::model::derived::Derived;
use crate::sim::batch::{Backend, BatchError};
use crate::study::experiment::run_scene_with;
use crate::study::runner::RunOptions;
use crate::study::sweep::error::SweepError;
pub use crate::study::sweep::item::{ItemResult, ItemRow, MetricBits, PointModel};
use crate::study::sweep::shard::Item;
use crate::study::sweep::spec::{EngineRecord, Plan};

/// Points whose scenes and models are held at once.
const POINTS_PER_CHUNK: usize = 256;

/// Which engine runs the items.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engine {
    /// The per-seed engine of `twin run`.
    Run,
    /// The batched engine on CPU threads (issue 14).
    Cpu,
    /// The batched engine as a wgpu compute kernel in `f64` (issue 14).
    Gpu,
}

/// The engine a sweep runs on, as [`Engine::resolve`] found it.
#[derive(Debug)]
pub struct Resolved {
    /// The engine that will run the items.
    pub engine: Engine,
    /// What the sweep's files record ([`Plan::engine`]; `None` for
    /// [`Engine::Run`]).
    pub record: Option<EngineRecord>,
    /// Why the GPU engine asked for is not used (the items then run on the
    /// CPU batched engine: same model, same noise, values within 1e-9).
    pub fallback: Option<BatchError>,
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

    /// The engine that will run a sweep asked to run on `self`: `Gpu` only
    /// with a Vulkan adapter that has `SHADER_F64` (the engine never runs in
    /// `f32`); otherwise `Cpu`, with the reason in [`Resolved::fallback`]
    /// for the caller to report.
    pub fn resolve(self) -> Resolved {
        let record = |name: &str, adapter: Option<String>| {
            Some(EngineRecord {
                name: name.to_owned(),
                adapter,
            })
        };
        match self {
            Self::Run => Resolved {
                engine: self,
                record: None,
                fallback: None,
            },
            Self::Cpu => Resolved {
                engine: self,
                record: record("cpu", None),
                fallback: None,
            },
            Self::Gpu => match gpu_adapter() {
                Ok(name) => Resolved {
                    engine: self,
                    record: record("gpu", Some(name)),
                    fallback: None,
                },
                Err(e) => Resolved {
                    engine: Self::Cpu,
                    record: record("cpu", None),
                    fallback: Some(e),
                },
            },
        }
    }
}

/// The GPU adapter the batched engine would use.
#[cfg(feature = "gpu")]
fn gpu_adapter() -> Result<String, BatchError> {
    crate::sim::batch::gpu::adapter_name()
}

/// Without the `gpu` feature there is none.
#[cfg(not(feature = "gpu"))]
fn gpu_adapter() -> Result<String, BatchError> {
    Err(BatchError::Gpu(
        "this binary was built without the `gpu` feature".to_owned(),
    ))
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
/// item order; `progress(done, total)` after each item or, on the batched
/// engines, each point (from any worker). `engine` is run as given: a
/// caller wanting the GPU fallback resolves it first ([`Engine::resolve`]).
///
/// # Errors
/// The first failing point's or item's error, in item order; on the batched
/// engines every point of a chunk is checked against the engine's coverage
/// before any of them runs.
pub fn run_items(
    plan: &Plan,
    scene: &Path,
    items: &[Item],
    engine: Engine,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<ItemResult>, SweepError> {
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
        match engine {
            Engine::Run => {
                let part = crate::study::jobs::map_in_order(chunk, threads, |_, it| {
                    let r = match by_point.get(&it.point) {
                        Some(m) => run_item(plan, m, *it),
                        None => {
                            load_point(plan, scene, it.point).and_then(|m| run_item(plan, &m, *it))
                        }
                    };
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, items.len());
                    r
                });
                for r in part {
                    results.push(r?);
                }
            }
            Engine::Cpu | Engine::Gpu => {
                let backend = if engine == Engine::Gpu {
                    Backend::Gpu
                } else {
                    Backend::Cpu
                };
                let part = crate::study::sweep::batched::run_chunk(
                    plan,
                    chunk,
                    &by_point,
                    (backend, engine.name()),
                    threads,
                    &mut |n| progress(done.fetch_add(n, Ordering::Relaxed) + n, items.len()),
                )?;
                results.extend(part);
            }
        }
        start = end;
    }
    Ok(results)
}
