//! Why a sweep could not be planned or run.

use std::path::PathBuf;

use crate::model::derived::DeriveError;
use crate::scene::SceneError;
use crate::sim::batch::BatchError;
use crate::study::error::StudyError;

/// Why a sweep spec could not be read, or one of its points run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The spec file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The spec file.
        file: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type in the spec (the
    /// parser's message names the key, line and column).
    #[error("{file}: {message}")]
    Parse {
        /// The spec file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A spec value that is out of range or inconsistent.
    #[error("{file}: key `{key}`: {message}")]
    Spec {
        /// The spec file.
        file: PathBuf,
        /// Dotted key, e.g. `design.key[1].lo`.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The spec's scene file itself is invalid.
    #[error("the spec's scene: {0}")]
    BaseScene(SceneError),
    /// A point's scene (the scene with the point's overrides) is invalid:
    /// the scene's own error, naming the override.
    #[error("point {point}: {error}")]
    Scene {
        /// Point index.
        point: usize,
        /// The scene's error.
        error: SceneError,
    },
    /// A point's constants could not be derived.
    #[error("point {point}: deriving the model: {error}")]
    Derive {
        /// Point index.
        point: usize,
        /// Cause.
        error: DeriveError,
    },
    /// A point's six-axis drive names an axis the stage cannot drive.
    #[error("point {point}: key `{key}`: {message}")]
    Drive {
        /// Point index.
        point: usize,
        /// Scene key.
        key: String,
        /// Message.
        message: String,
    },
    /// One item (point × seed) failed.
    #[error("point {point}, seed {seed}: {error}")]
    Run {
        /// Point index.
        point: usize,
        /// Seed index within the point.
        seed: u32,
        /// Cause.
        error: StudyError,
    },
    /// A point on the batched engine (`--engine cpu|gpu`): its scene is
    /// outside the engine ([`BatchError::Unsupported`], naming the key and
    /// why), or one of its batches failed.
    #[error("point {point}: engine `{engine}`: {error}{hint}", hint = batch_hint(.error))]
    Batch {
        /// Point index.
        point: usize,
        /// The engine that ran it (`cpu` or `gpu`).
        engine: &'static str,
        /// The engine's error.
        error: BatchError,
    },
}

impl SweepError {
    /// An error on `key` of the spec `file`.
    pub(crate) fn spec(
        file: &std::path::Path,
        key: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Spec {
            file: file.to_owned(),
            key: key.into(),
            message: message.into(),
        }
    }
}

/// What a user can do about a batched engine's error in a sweep.
fn batch_hint(e: &BatchError) -> &'static str {
    match e {
        BatchError::Unsupported { .. } => " (`--engine run`, the default, sweeps every model)",
        _ => "",
    }
}
