//! One simulated run: a case of a scene, one threshold update model, one seed.
//!
//! A run is set up ([`setup`]: streams, plant, sensors, controller, filter),
//! stepped one slow period at a time ([`step`]), and finished ([`finish`]:
//! smoothing, metrics, trace). It is generic over its true plant
//! ([`plant`]), so the modal plant of the paper scenes is stepped inline.

mod filter;
mod finish;
mod output;
mod plant;
mod setup;
mod step;

pub(crate) use filter::{head, head_node};
pub use output::{
    AnalogGainEstimate, FilterKind, MAX_READOUT_SAMPLES, PhaseExtra, RunError, RunOutput, RunSpec,
    SensorLog, TraceRow,
};
pub(crate) use setup::event_gate;

use crate::model::derived::Derived;
use crate::scene::{Case, Scene};

/// Run one case with one update model and one seed (the 2-state filter).
///
/// # Errors
/// [`RunError`] if the run cannot be set up, its filter fails or it diverges.
pub fn run_one(s: &Scene, d: &Derived, case: &Case, spec: &RunSpec) -> Result<RunOutput, RunError> {
    run_with(s, d, case, spec, FilterKind::TwoState)
}

/// Run one case with one update model and one seed, with the given filter.
/// The same seed gives the same plant, disturbance and sensor noise for
/// either filter (open loop: the same data; closed loop: the same noise).
///
/// # Errors
/// [`RunError`] if the run cannot be set up, its filter fails or it diverges.
pub fn run_with(
    s: &Scene,
    d: &Derived,
    case: &Case,
    spec: &RunSpec,
    kind: FilterKind,
) -> Result<RunOutput, RunError> {
    setup::run(setup::Ask {
        s,
        d,
        case,
        spec,
        kind,
    })
}
