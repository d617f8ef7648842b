//! `twin estimate`, `twin lab-recording` and `twin identify`: lab data in,
//! estimates and identified models out.

use std::path::PathBuf;

use anyhow::Context;

use crate::cli::{print_stdout, write_json};

/// The arguments of `twin estimate`.
#[derive(Debug, clap::Args)]
pub(crate) struct EstimateArgs {
    /// Analog samples: CSV `tick,y_rad,u_v` or `time_s,y_rad,u_v`, or
    /// Parquet with these columns (by the extension `.parquet`).
    #[arg(long)]
    analog: PathBuf,
    /// Threshold events: CSV `tick,sensor,level_rad,direction` (or
    /// `time_s,...`), or Parquet with these columns (`.parquet`).
    #[arg(long)]
    events: PathBuf,
    /// The axis model (TOML, docs/lab.md): the 2-state filter, with
    /// `[input_bias]` the input-bias filter, with `[hysteresis]` as well the
    /// hysteresis filter.
    #[arg(long)]
    model: PathBuf,
    /// Output folder [default: out/estimate].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Do not write trace.csv (about 80 % of the output bytes): only
    /// rates.csv and summary.json; a trace.csv already in OUT is removed.
    #[arg(long)]
    no_trace: bool,
    /// The outputs' file format: trace.csv and rates.csv, or trace.parquet
    /// and rates.parquet (same columns and values, docs/lab.md).
    #[arg(long, value_enum, default_value = "csv")]
    format: FormatArg,
    /// Compression of Parquet outputs: none, snappy, zstd, zstd-N (N in 1..=22).
    #[arg(long, default_value = "snappy", value_parser = parse_compression)]
    compression: twin::io::parquet::Compression,
}

/// `--format` / `--trace-format`: the file format of the large tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum FormatArg {
    /// CSV, floats in shortest round-trip form.
    Csv,
    /// Apache Parquet (compression: `--compression`).
    Parquet,
}

impl FormatArg {
    /// The table format with `compression` (used by Parquet only).
    pub(crate) fn with(
        self,
        compression: twin::io::parquet::Compression,
    ) -> twin::io::parquet::TableFormat {
        match self {
            Self::Csv => twin::io::parquet::TableFormat::Csv,
            Self::Parquet => twin::io::parquet::TableFormat::Parquet(compression),
        }
    }
}

/// Parse `--compression`.
pub(crate) fn parse_compression(s: &str) -> Result<twin::io::parquet::Compression, String> {
    s.parse()
}

/// Filter and smooth a lab recording, and print the throughput.
pub(crate) fn estimate(args: &EstimateArgs) -> anyhow::Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join("estimate"));
    let r = twin::lab::estimate::estimate_with(
        &args.analog,
        &args.events,
        &args.model,
        &out,
        &twin::lab::estimate::EstimateOptions {
            trace: !args.no_trace,
            format: args.format.with(args.compression),
        },
    )?;
    let total = r.forward_s + r.backward_s + r.output_s;
    print_stdout(&format!(
        "{} analog rows, {} events, {} nodes in {total:.3} s ({:.2} M input rows/s; forward {:.3} s = {:.2} M rows/s, smoother {:.3} s, output {:.3} s of which fsync {:.3} s); results in {}\n",
        r.analog_rows,
        r.event_rows,
        r.nodes,
        r.rows_per_s() / 1e6,
        r.forward_s,
        (r.analog_rows + r.event_rows) as f64 / r.forward_s / 1e6,
        r.backward_s,
        r.output_s,
        r.sync_s,
        r.out.display()
    ))
}

/// The arguments of `twin lab-recording`.
#[derive(Debug, clap::Args)]
pub(crate) struct LabRecordingArgs {
    /// Analog rows (the first sets the start); about 6 % as many events.
    #[arg(long, value_parser = clap::value_parser!(u64).range(2..))]
    rows: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the analog noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The tables' format: analog.csv and events.csv, or analog.parquet and
    /// events.parquet (the same values).
    #[arg(long, value_enum, default_value = "csv")]
    format: FormatArg,
}

/// Write a synthetic lab recording.
pub(crate) fn lab_recording(args: &LabRecordingArgs) -> anyhow::Result<()> {
    let out = &args.out;
    let parquet = args.format == FormatArg::Parquet;
    let r = twin::lab::synth::write_recording_as(out, args.rows, args.seed, parquet)
        .with_context(|| format!("writing the recording to {}", out.display()))?;
    print_stdout(&format!(
        "{} analog rows, {} events in {}\n",
        r.analog_rows,
        r.event_rows,
        out.display()
    ))
}

/// The arguments of `twin identify`.
#[derive(Debug, clap::Args)]
pub(crate) struct IdentifyArgs {
    /// CSV `freq_hz,h_re_rad_per_v,h_im_rad_per_v` (a frequency response) or `time_s,y_rad` (a free decay).
    #[arg(long)]
    sweep: PathBuf,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Identify one axis's model from a sweep or a free decay.
pub(crate) fn identify(args: &IdentifyArgs) -> anyhow::Result<()> {
    let ids = twin::lab::identify::identify(&args.sweep)?;
    if let Some(path) = &args.json {
        write_json(path, &twin::lab::identify::to_json(&args.sweep, &ids))?;
    }
    print_stdout(&twin::lab::identify::table(&ids))
}
