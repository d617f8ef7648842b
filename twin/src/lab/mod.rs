//! The lab-data path: a lab with a real stage has recordings, not scenes.
//!
//! * [`estimate`](estimate::estimate) (`twin estimate --analog FILE --events FILE --model FILE`):
//!   the threshold Kalman filter and the RTS smoother on recorded data,
//!   streamed in bounded memory, irregular sample times propagated over their
//!   true interval;
//! * [`identify`](identify::identify) (`twin identify --sweep FILE`): the
//!   second-order model of one axis from a frequency sweep (circle fit, and
//!   least squares as a cross-check) or a free decay, with uncertainties;
//! * [`export`](export::export_recording) (`twin run SCENE --export-recording DIR`):
//!   a scene's sensor streams in exactly the input formats of `estimate`;
//! * [`synth`](synth::write_recording) (`twin lab-recording --rows N --out DIR`):
//!   a synthetic recording of any length, streamed, for benchmarking `estimate`.
//!
//! The formats are documented in [`formats`]; the mathematics of
//! identification lives in `twin_estimation::identify` (no file formats there).

pub mod estimate;
pub mod export;
pub mod formats;
pub mod identify;
mod nodelog;
pub mod numfmt;
mod parquet;
mod prefetch;
pub mod sink;
pub mod summary;
pub mod synth;

pub use formats::{LabError, is_parquet};
