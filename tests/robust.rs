//! Robustness (issue 16): `--set` errors name the argument, every scene is
//! bit-identical for any thread count, an interrupted run never leaves a
//! folder that looks complete, and the scene and lab-file parsers survive
//! generated inputs (CSV and Parquet) with errors that name the file and the key or line.
//! One test binary (each links the app crate): `cargo test --release --test robust`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod robust {
    pub(crate) mod determinism;
    pub(crate) mod fuzz_lab;
    pub(crate) mod fuzz_parquet;
    pub(crate) mod fuzz_scene;
    pub(crate) mod inputs;
    pub(crate) mod interrupt;
    pub(crate) mod overrides;
    pub(crate) mod pulse_faults;
}

use std::process::Command;

/// The binary under test.
pub(crate) fn twin_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_twin"))
}
