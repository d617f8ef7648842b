//! # twin
//!
//! The application layer of the microstage twin, as a stack of layers whose
//! imports point one way (`tests/layers.rs` fails on a circle or an upward
//! import):
//!
//! 1. [`scene`]: scene data, loading, `--set` overrides and validation;
//! 2. [`model`]: what a scene implies: derived constants, the stage model and
//!    its identification, capacitive and gyro setup, filter configurations;
//! 3. [`sim`]: the simulated runs: random streams, the one-axis run loop, the
//!    six-axis simulation;
//! 4. [`study`]: studies over runs: the scene runner, the Table I reduction,
//!    coupling sweeps, the six-axis study, calibration, jobs;
//! 5. [`io`]: files and views: atomic writes, the trace format, JSON outputs,
//!    text tables, the Rerun recorder;
//! 6. [`lab`]: recorded lab data: `twin estimate`, identification, export.
//!
//! The binary (`main.rs`) is the clap skeleton over these; its command
//! handlers are the top layer, `cli` (`twin/src/cli/`, a module of the
//! binary, not of this library).

pub mod scene;

pub mod model;

pub mod sim;

pub mod study;

pub mod io;

pub mod lab;
