//! Running a batch of seeds of one case and update model on a back end,
//! on all cores, and turning the per-phase sums into the metrics
//! `twin run` reports (`PhaseStat`, section IV-A).

use twin_estimation::metrics::{PhaseKey, PhaseStat};

use crate::model::derived::Derived;
use crate::scene::{Case, Scene, UpdateModel};
use crate::sim::batch::error::BatchError;
use crate::sim::batch::lane::{Noise, PhiloxNoise, SlotSums, run_seed};
use crate::sim::batch::philox::seed_key;
use crate::sim::batch::plan::{MAX_OCCURRENCES, Plan, SeedPlan};

/// Which back end runs the lanes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// CPU threads, one seed per lane.
    Cpu,
    /// wgpu compute in `f64` (`SHADER_F64`), one invocation per seed.
    Gpu,
}

/// One seed's figures, as `twin run`'s `RunOutput` holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedMetrics {
    /// The seed index.
    pub seed_index: u64,
    /// The filter's per-phase cycle-averaged rate errors.
    pub filter_phases: Vec<PhaseStat>,
    /// The smoother's.
    pub smoother_phases: Vec<PhaseStat>,
    /// RMS of `θ − r` at the kept periods' ends [rad].
    pub tracking_rms_rad: f64,
}

/// One lane of a batch: seed `seed_index` of the scene run with
/// `base_seed` (what `twin run --set base_seed=… ` runs as that seed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lane {
    /// The base seed the lane's streams are keyed by.
    pub base_seed: u64,
    /// The seed index under it.
    pub seed_index: u64,
}

/// Runs `seeds` of `case` with `update` on `backend` (`threads` CPU
/// threads; results do not depend on it), with the engine's Philox noise.
///
/// # Errors
/// [`BatchError::Unsupported`] for a scene outside the engine; the first
/// failing seed's error (in seed order) otherwise.
pub fn run_batch(
    s: &Scene,
    d: &Derived,
    case: &Case,
    update: UpdateModel,
    seeds: &[u64],
    backend: Backend,
    threads: usize,
) -> Result<Vec<SeedMetrics>, BatchError> {
    let lanes: Vec<Lane> = seeds
        .iter()
        .map(|&seed_index| Lane {
            base_seed: s.base_seed,
            seed_index,
        })
        .collect();
    run_batch_lanes(s, d, case, update, &lanes, backend, threads)
}

/// [`run_batch`] with every lane's own base seed: lane `(b, k)` is seed `k`
/// of the scene with `base_seed = b` (its tones, from `twin run`'s
/// disturbance stream, and its Philox key), results in lane order. A
/// sweep's seeds, each `twin run --seeds 1 --set base_seed=…`, run in one
/// batch this way.
///
/// # Errors
/// As [`run_batch`].
pub fn run_batch_lanes(
    s: &Scene,
    d: &Derived,
    case: &Case,
    update: UpdateModel,
    lanes: &[Lane],
    backend: Backend,
    threads: usize,
) -> Result<Vec<SeedMetrics>, BatchError> {
    let plan = Plan::new(s, d, case, update)?;
    let seed_plans = lanes
        .iter()
        .map(|l| SeedPlan::new_at(s, d, &plan, l.base_seed, l.seed_index))
        .collect::<Result<Vec<_>, _>>()?;
    let sums = match backend {
        Backend::Cpu => run_lanes(&plan, &seed_plans, threads, |sp| PhiloxNoise {
            key: seed_key(sp.base_seed, sp.seed_index),
        })?,
        Backend::Gpu => gpu(&plan, &seed_plans)?,
    };
    Ok(seed_plans
        .iter()
        .zip(&sums)
        .map(|(sp, sum)| metrics(&plan, sp.seed_index, sum))
        .collect())
}

#[cfg(feature = "gpu")]
fn gpu(plan: &Plan, seeds: &[SeedPlan]) -> Result<Vec<SlotSums>, BatchError> {
    crate::sim::batch::gpu::run(plan, seeds)
}

#[cfg(not(feature = "gpu"))]
fn gpu(_: &Plan, _: &[SeedPlan]) -> Result<Vec<SlotSums>, BatchError> {
    Err(BatchError::Gpu(
        "this binary was built without the `gpu` feature (cargo build --release --features gpu)"
            .to_owned(),
    ))
}

/// The CPU lanes: `seeds` split into `threads` contiguous blocks, each seed
/// with the noise `noise` gives it; results in seed order.
///
/// # Errors
/// The first failing seed's error, in seed order.
pub fn run_lanes<N: Noise, F: Fn(&SeedPlan) -> N + Sync>(
    plan: &Plan,
    seeds: &[SeedPlan],
    threads: usize,
    noise: F,
) -> Result<Vec<SlotSums>, BatchError> {
    let threads = threads.clamp(1, seeds.len().max(1));
    let block = seeds.len().div_ceil(threads).max(1);
    let results: Vec<Vec<Result<SlotSums, BatchError>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = seeds
            .chunks(block)
            .map(|chunk| {
                let noise = &noise;
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|sp| run_seed(plan, sp, noise(sp)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    vec![Err(BatchError::Gpu("a CPU lane panicked".to_owned()))]
                })
            })
            .collect()
    });
    results.into_iter().flatten().collect()
}

/// The phase of metric slot `i` ([`Plan::slots`]).
pub fn slot_key(plan: &Plan, i: usize) -> PhaseKey {
    let ns = plan.samples_per_cycle as usize;
    if i < ns {
        return PhaseKey::Sample { index: i as u32 };
    }
    let kind = (i - ns) / MAX_OCCURRENCES;
    PhaseKey::Event {
        sensor: (kind / 2) as u32,
        direction: if kind % 2 == 1 { 1 } else { -1 },
        occurrence: ((i - ns) % MAX_OCCURRENCES) as u32,
    }
}

/// A seed's metrics from its slot sums: the filled slots in phase order
/// (`PhaseAccumulator::finish`).
pub fn metrics(plan: &Plan, seed_index: u64, sums: &SlotSums) -> SeedMetrics {
    let stat = |i: usize, se: f64| PhaseStat {
        key: slot_key(plan, i),
        mean_error_rad_s: se / f64::from(sums.count[i]),
        mean_rate_rad_s: sums.rate[i] / f64::from(sums.count[i]),
        cycles: sums.count[i],
    };
    let filled = || (0..sums.count.len()).filter(|&i| sums.count[i] > 0);
    SeedMetrics {
        seed_index,
        filter_phases: filled().map(|i| stat(i, sums.filter_error[i])).collect(),
        smoother_phases: filled().map(|i| stat(i, sums.smoother_error[i])).collect(),
        tracking_rms_rad: (sums.tracking_sum_sq / sums.tracking_n.max(1) as f64).sqrt(),
    }
}
