//! Scene files: TOML descriptions of an experiment (plant, timing, sensors,
//! disturbances, control cases, metrics). Every key has a documented default;
//! unknown keys, wrong types and out-of-range values are errors naming the
//! file, the key and, where known, its line.
//!
//! The layer at the bottom of the application: it depends on the library
//! crates' parameter types only. `document` holds the whole [`Scene`],
//! `sections` its tables, `kinds` the named choices, `six_axis` the six-axis
//! study's section, `load` the parsing with `--set` overrides, `validate`
//! the range checks (errors of type [`Invalid`]) and `stage` the `[stage]` table's translation to the
//! mechanics crate.

pub mod document;
mod invalid;
pub mod kinds;
pub mod load;
pub mod sections;
pub mod six_axis;
pub mod stage;
pub mod validate;

pub use document::{MAX_STAGE_FRAMES, Scene};
pub use invalid::Invalid;
pub use kinds::{
    ControlKind, CouplingKnob, InputScale, PlantKind, StagePreset, ThresholdSensor, UpdateModel,
};
pub use load::{SceneError, load, load_with_overrides, parse};
pub use sections::*;
