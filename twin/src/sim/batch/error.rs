//! The batched engine's errors.

use twin_estimation::EstimationError;
use twin_mechanics::MechanicsError;

/// A failure of a batched run.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The scene uses something the batched engine does not cover.
    #[error("the batched engine does not cover `{key}`: {why}; run it with `twin run`")]
    Unsupported {
        /// The scene key.
        key: String,
        /// What is not covered.
        why: String,
    },
    /// The filter's model could not be discretised.
    #[error("batched engine setup: {source}")]
    Setup {
        /// Cause.
        source: EstimationError,
    },
    /// A seed's periodic disturbance could not be drawn.
    #[error("batched engine setup: periodic disturbance: {source}")]
    Disturbance {
        /// Cause.
        source: MechanicsError,
    },
    /// A seed's closed loop diverged.
    #[error("seed {seed}: diverged at tick {tick} (|θ| > {limit_rad} rad)")]
    Diverged {
        /// Seed index.
        seed: u64,
        /// Tick of the period end where it was seen.
        tick: u64,
        /// The limit [rad].
        limit_rad: f64,
    },
    /// A seed's filter or smoother failed numerically.
    #[error("seed {seed}, tick {tick}: {what}")]
    Numerical {
        /// Seed index.
        seed: u64,
        /// Tick of the node.
        tick: u64,
        /// What failed.
        what: &'static str,
    },
    /// A level was crossed more often in one direction in one cycle than
    /// the metric slots hold.
    #[error("seed {seed}: more than {max} crossings of one level in one direction in a cycle")]
    TooManyCrossings {
        /// Seed index.
        seed: u64,
        /// [`super::plan::MAX_OCCURRENCES`].
        max: usize,
    },
    /// No Vulkan adapter was found.
    #[error(
        "GPU back end: no Vulkan adapter (install a Vulkan driver, e.g. Debian's mesa-vulkan-drivers for lavapipe); use the CPU engine"
    )]
    NoGpuAdapter,
    /// No adapter offers `f64` in shaders (`SHADER_F64`); the engine never
    /// falls back to `f32`.
    #[error(
        "GPU back end: no adapter with SHADER_F64 (f64 shaders) among: {adapters}; use the CPU engine"
    )]
    GpuWithoutF64 {
        /// The adapters found.
        adapters: String,
    },
    /// The GPU back end failed.
    #[error("GPU back end: {0}")]
    Gpu(String),
}
