//! Why a scene could not be run.

use crate::model::derived::DeriveError;
use crate::model::six_axis::SixAxisError;
use crate::scene::CouplingKnob;
use crate::sim::run::RunError;

/// A boxed cause from a lower layer that reports its errors as text.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Why a scene (its cases, six-axis study or coupling sweep) could not be
/// run.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// One run failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The scene's constants could not be derived.
    #[error(transparent)]
    Derive(#[from] DeriveError),
    /// The six-axis study failed.
    #[error(transparent)]
    SixAxis(#[from] SixAxisError),
    /// `--record-seed` names a seed the scene does not run.
    #[error("the recorded seed {record_seed} is not one of the {seeds} seeds (0..{seeds})")]
    RecordSeed {
        /// The seed asked for.
        record_seed: u64,
        /// Main seeds run.
        seeds: u32,
    },
    /// Every gain of the fine ILC search diverged.
    #[error("case {case}: ILC gain search: every gain of control.ilc.search_fine diverged")]
    IlcSearch {
        /// Case id.
        case: String,
    },
    /// The capacitive threshold sensing could not be set up.
    #[error("electrodes: {0}")]
    Electrodes(#[source] Cause),
    /// A stage variant of the `[coupling]` sweep could not be derived.
    #[error("coupling {} = {value}: {source}", knob.name())]
    CouplingVariant {
        /// The knob swept.
        knob: CouplingKnob,
        /// Its value.
        value: f64,
        /// Cause.
        source: DeriveError,
    },
    /// A stage variant of the `[coupling]` sweep has no filter row of the
    /// primary update model.
    #[error("coupling: no row for the primary update")]
    CouplingRow,
}
