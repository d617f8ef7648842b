//! What a scene implies before anything runs: derived constants, the stage
//! model and its identification, the capacitive electrodes' tables, the
//! gyro payload and the filter configurations shared by every run.

pub mod axis;
pub mod capacitive;
pub mod derived;
pub mod filter;
pub mod gyro;
pub mod six_axis;
pub mod stage;
