//! `twin run`: load a scene, run it, write its outputs, print its tables,
//! and record it for the Rerun viewer.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use twin::model::derived::Derived;
use twin::scene::{Invalid, Scene, SceneError};
use twin::study::experiment::run_scene_with;
use twin::study::runner::{RunOptions, SceneResult};

use crate::cli::print_stdout;

/// The arguments of `twin run`.
#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// Output folder [default: out/<scene name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the scene's number of seeds.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    seeds: Option<u32>,
    /// Worker threads (results are identical for any value).
    #[arg(long, default_value_t = default_threads(), value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: u32,
    /// Override a scene key, e.g. `--set timing.ticks_per_sample=100` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Do not record for the Rerun viewer.
    #[arg(long, conflicts_with_all = ["save", "connect", "stdout"])]
    no_record: bool,
    /// The seed (0..seeds) whose runs are recorded.
    #[arg(long, default_value_t = 0)]
    record_seed: u64,
    #[command(flatten)]
    rerun: rerun::clap::RerunArgs,
    /// Also write, for the first seed of every case and update model, the
    /// sensor streams as a lab recording: DIR/<case>/<update>/{analog.csv,
    /// events.csv, model.toml} (the input formats of `twin estimate`), and
    /// model_input_bias.toml / model_hysteresis.toml where the scene runs
    /// those filters.
    #[arg(long, value_name = "DIR")]
    export_recording: Option<PathBuf>,
    /// The traces' file format: `trace*.csv` or `trace*.parquet` (same
    /// columns and values, docs/outputs.md).
    #[arg(long, value_enum, default_value = "csv")]
    trace_format: crate::cli::lab::FormatArg,
    /// Compression of Parquet traces: none, snappy, zstd, zstd-N (N in 1..=22).
    #[arg(long, default_value = "snappy", value_parser = crate::cli::lab::parse_compression)]
    compression: twin::io::parquet::Compression,
}

fn default_threads() -> u32 {
    std::thread::available_parallelism().map_or(1, |n| n.get() as u32)
}

/// Where the recording goes.
#[derive(Debug)]
pub(crate) enum Sink {
    /// No recording.
    None,
    /// The default: `OUT/run.rrd`, written to a temporary name and renamed.
    File,
    /// Whatever rerun's own arguments say (`--save`, `--spawn`, `--connect`, `--stdout`).
    Rerun,
}

impl Sink {
    /// The sink `args` ask for; `matches` (of the `run` subcommand) tell
    /// whether one of rerun's own sink options was given on the command line.
    pub(crate) fn of(args: &RunArgs, matches: Option<&clap::ArgMatches>) -> Self {
        let explicit = matches.is_some_and(|m| {
            ["spawn", "save", "connect", "stdout"]
                .iter()
                .any(|id| m.value_source(id) == Some(clap::parser::ValueSource::CommandLine))
        });
        match (args.no_record, explicit) {
            (true, _) => Self::None,
            (false, true) => Self::Rerun,
            (false, false) => Self::File,
        }
    }
}

/// Run the scene of `args` and record it to `sink`.
pub(crate) fn run(args: &RunArgs, sink: Sink) -> anyhow::Result<()> {
    let (s, d) = load(args)?;
    let start = Instant::now();
    let result = run_scene_with(
        &s,
        &d,
        &RunOptions {
            threads: args.threads as usize,
            seeds: args.seeds,
            record_seed: Some(args.record_seed),
        },
    )
    .with_context(|| format!("running {}", args.scene.display()))?;
    let sim_s = start.elapsed().as_secs_f64();
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&s.name));
    start_output(&dir).with_context(|| format!("preparing {}", dir.display()))?;
    let format = args.trace_format.with(args.compression);
    twin::io::output::write_all_with(&dir, &s, &d, &result, format)
        .with_context(|| format!("writing results to {}", dir.display()))?;
    twin::io::calibration_record::write(&dir, &s, &result.summary.calibration)
        .with_context(|| format!("writing the calibration record to {}", dir.display()))?;
    if let Some(export) = &args.export_recording {
        twin::lab::export::export_recording(export, &s, &d, &result)
            .with_context(|| format!("exporting the recording to {}", export.display()))?;
    }
    let table = tables(&d, &result);
    let ran = Ran {
        scene: &s,
        derived: &d,
        result: &result,
        table: &table,
        dir: &dir,
    };
    let rec_line = record(args, sink, &ran)?;
    finish_output(&dir).with_context(|| format!("finishing {}", dir.display()))?;
    let text = format!(
        "{table}{} seeds (+{} held-out) in {sim_s:.3} s on {} thread(s); results in {}\n{rec_line}",
        result.summary.seeds,
        result.summary.seeds,
        args.threads,
        dir.display()
    );
    print_stdout(&text)
}

/// The file in an output folder that a run is writing: present from before
/// the first output is written until the last (the recording) is in place,
/// so an interrupted run never leaves a folder that looks complete.
pub(crate) const INCOMPLETE: &str = "INCOMPLETE";

/// Marks `dir` as being written ([`INCOMPLETE`]) and removes the
/// `summary.json` of an earlier run there, which would otherwise stand
/// beside this run's files if it stopped part way.
fn start_output(dir: &Path) -> std::io::Result<()> {
    // Written in place, not atomically: its existence is the mark.
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join(INCOMPLETE),
        b"twin run: outputs are being written; this file is removed when the run completes\n",
    )?;
    match std::fs::remove_file(dir.join("summary.json")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Every output is in place: remove the [`INCOMPLETE`] mark.
fn finish_output(dir: &Path) -> std::io::Result<()> {
    std::fs::remove_file(dir.join(INCOMPLETE))
}

/// The scene with its overrides, its derived model, and the check that
/// every six-axis drive is on an axis the stage can drive (an error on the
/// scene file's key).
fn load(args: &RunArgs) -> anyhow::Result<(Scene, Derived)> {
    load_scene(&args.scene, &args.overrides)
}

/// [`load`] of a scene file and its `--set` overrides (also `twin baseline`
/// and `twin check`).
pub(crate) fn load_scene(scene: &Path, overrides: &[String]) -> anyhow::Result<(Scene, Derived)> {
    let s = twin::scene::load_with_overrides(scene, overrides)?;
    let d = Derived::new(&s).with_context(|| format!("{}: deriving the model", scene.display()))?;
    if let Some(m) = &d.stage {
        twin::model::six_axis::drive::check_drivable(&s, m).map_err(
            |Invalid { key, message }| {
                let src = std::fs::read_to_string(scene).unwrap_or_default();
                SceneError::Invalid {
                    file: scene.to_owned(),
                    line: twin::scene::validate::locate(&src, &key),
                    key,
                    message,
                }
            },
        )?;
    }
    Ok((s, d))
}

/// The printed tables: Table I, the identified model, the coupling sweep
/// and the six-axis study.
fn tables(d: &Derived, result: &SceneResult) -> String {
    let mut table = twin::io::tables::table(result);
    if let Some(i) = &d.identified {
        table.push_str(&format!(
            "identified from the {:?} twin (free decay + 1 V step): f_n = {:.3} ± {:.3} Hz, zeta = {:.5} ± {:.5}, gain = {:.6e} rad/V (linearisation: {:.3} Hz, {:.5}, {:.6e} rad/V)\n",
            i.plant,
            i.natural_freq_hz,
            i.natural_freq_std_hz,
            i.damping_ratio,
            i.damping_ratio_std,
            i.gain_rad_per_v,
            i.linear_rx_hz,
            i.linear_rx_zeta,
            i.linear_gain_rad_per_v
        ));
    }
    table.push_str(&twin::io::tables::coupling_table(&result.summary.coupling));
    if let Some(x) = &result.summary.six_axis {
        table.push_str(&twin::io::sixaxis_tables::table(x));
        if let Some(c) = &x.calibration3 {
            table.push_str(&twin::io::sixaxis_tables::table3(c));
        }
    }
    table
}

/// A finished run: what the recording shows.
struct Ran<'a> {
    scene: &'a Scene,
    derived: &'a Derived,
    result: &'a SceneResult,
    /// The printed tables (recorded as a text document).
    table: &'a str,
    /// The output folder.
    dir: &'a Path,
}

/// An open recording stream.
struct Stream {
    rec: rerun::RecordingStream,
    /// `(temporary, final)` paths of a file sink, renamed when complete.
    file: Option<(PathBuf, PathBuf)>,
    /// Keeps a served viewer alive until the run's line is written.
    _guard: Option<rerun::clap::ServeGuard>,
}

/// Record `ran` to `sink`; the `recording: …` line of the output.
fn record(args: &RunArgs, sink: Sink, ran: &Ran<'_>) -> anyhow::Result<String> {
    let s = ran.scene;
    let blueprint = twin::io::record::blueprint(s, s.primary_update());
    let rec_start = Instant::now();
    let stream = match sink {
        Sink::None => return Ok(String::from("recording: off\n")),
        Sink::File => {
            let final_path = ran.dir.join("run.rrd");
            let tmp = ran.dir.join(format!(".run.rrd.tmp-{}", std::process::id()));
            let rec = rerun::RecordingStreamBuilder::new("twin")
                .with_blueprint(blueprint)
                .save(&tmp)
                .with_context(|| format!("opening {}", tmp.display()))?;
            Stream {
                rec,
                file: Some((tmp, final_path)),
                _guard: None,
            }
        }
        Sink::Rerun => {
            let (rec, guard) = args.rerun.init_with_blueprint("twin", blueprint)?;
            Stream {
                rec,
                file: None,
                _guard: Some(guard),
            }
        }
    };
    let Stream { rec, file, _guard } = stream;
    let stats = twin::io::record::record_scene(
        &rec,
        s,
        ran.derived.stage.as_deref(),
        ran.result,
        ran.table,
    )
    .context("recording for the Rerun viewer")?;
    rec.flush_blocking().context("flushing the recording")?;
    drop(rec);
    let rec_s = rec_start.elapsed().as_secs_f64();
    let mut where_ = String::from("rerun sink");
    if let Some((tmp, final_path)) = file {
        let bytes = std::fs::metadata(&tmp).map(|m| m.len()).unwrap_or(0);
        std::fs::rename(&tmp, &final_path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), final_path.display()))?;
        where_ = format!(
            "{} ({bytes} bytes, {:.1} bytes/scalar)",
            final_path.display(),
            bytes as f64 / stats.scalars.max(1) as f64
        );
    }
    Ok(format!(
        "recording: seed {}, {} scalars in {rec_s:.3} s ({:.2} M scalars/s) to {where_}\n",
        args.record_seed,
        stats.scalars,
        stats.scalars as f64 / rec_s / 1e6
    ))
}
