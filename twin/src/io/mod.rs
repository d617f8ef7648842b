//! Files and views of results: atomic writes, the outputs of `twin run`
//! (summary.json, traces, models, tables) and the Rerun recorder.

pub mod calibration_record;
pub mod output;
pub mod parquet;
pub mod record;
pub mod sixaxis_tables;
pub mod sweep;
pub mod tables;
pub mod trace;
