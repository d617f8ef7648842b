//! `twin`: run a scene of the microstage twin.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

use twin::study::experiment::run_scene_with;
use twin::study::runner::RunOptions;

/// Digital twin of a piezoelectric MEMS microstage for gyroscope calibration.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scene: print its table and write summary.json, traces, models and
    /// a Rerun recording (OUT/run.rrd unless --no-record, --save, --spawn or --connect).
    Run {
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
        /// events.csv, model.toml} (the input formats of `twin estimate`).
        #[arg(long, value_name = "DIR")]
        export_recording: Option<PathBuf>,
    },
    /// Filter and smooth a lab recording: writes OUT/{trace.csv, rates.csv, summary.json}.
    Estimate {
        /// Analog samples: CSV `tick,y_rad,u_v` or `time_s,y_rad,u_v`.
        #[arg(long)]
        analog: PathBuf,
        /// Threshold events: CSV `tick,sensor,level_rad,direction` (or `time_s,...`).
        #[arg(long)]
        events: PathBuf,
        /// The axis model (TOML).
        #[arg(long)]
        model: PathBuf,
        /// Output folder [default: out/estimate].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not write trace.csv (about 80 % of the output bytes): only
        /// rates.csv and summary.json; a trace.csv already in OUT is removed.
        #[arg(long)]
        no_trace: bool,
    },
    /// Write a synthetic lab recording of any length (for benchmarking `twin
    /// estimate`): OUT/{analog.csv, events.csv, model.toml}.
    LabRecording {
        /// Analog rows (the first sets the start); about 6 % as many events.
        #[arg(long, value_parser = clap::value_parser!(u64).range(2..))]
        rows: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Seed of the analog noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Print the stage's six modes (linearisation vs rapier free decay,
    /// numerical damping) and the 6×6 axis participation table.
    Modes {
        /// The scene file (TOML) whose [stage] table describes the stage.
        scene: PathBuf,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// The capacitance curves of a scene's threshold electrodes (CSV on stdout,
    /// sensitivities as `#` lines) and the peak's invariance to gap and tilt.
    Electrodes {
        /// The scene file (TOML); its [thresholds] levels and [thresholds.capacitive] geometry.
        scene: PathBuf,
        /// Also write the sensitivities as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Angles at which the curves are printed.
        #[arg(long, default_value_t = 1001, value_parser = clap::value_parser!(u32).range(2..=1_000_000))]
        points: u32,
    },
    /// Identify one axis's second-order model (f_n, zeta, gain) from a sweep or a free decay.
    Identify {
        /// CSV `freq_hz,h_re_rad_per_v,h_im_rad_per_v` (a frequency response) or `time_s,y_rad` (a free decay).
        #[arg(long)]
        sweep: PathBuf,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn default_threads() -> u32 {
    std::thread::available_parallelism().map_or(1, |n| n.get() as u32)
}

/// Write to stdout; a closed pipe (`twin run … | head`) is not an error.
fn print_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// Where the recording goes.
enum Sink {
    /// No recording.
    None,
    /// The default: `OUT/run.rrd`, written to a temporary name and renamed.
    File,
    /// Whatever rerun's own arguments say (`--save`, `--spawn`, `--connect`, `--stdout`).
    Rerun,
}

fn main() -> anyhow::Result<()> {
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches)?;
    match cli.command {
        Command::Run {
            scene,
            out,
            seeds,
            threads,
            overrides,
            no_record,
            record_seed,
            rerun,
            export_recording,
        } => {
            let explicit = matches.subcommand_matches("run").is_some_and(|m| {
                ["spawn", "save", "connect", "stdout"]
                    .iter()
                    .any(|id| m.value_source(id) == Some(clap::parser::ValueSource::CommandLine))
            });
            let sink = match (no_record, explicit) {
                (true, _) => Sink::None,
                (false, true) => Sink::Rerun,
                (false, false) => Sink::File,
            };
            run(
                &scene,
                out,
                seeds,
                threads,
                &overrides,
                record_seed,
                sink,
                &rerun,
                export_recording.as_deref(),
            )
        }
        Command::Estimate {
            analog,
            events,
            model,
            out,
            no_trace,
        } => {
            let out = out.unwrap_or_else(|| PathBuf::from("out").join("estimate"));
            let r = twin::lab::estimate::estimate_with(
                &analog,
                &events,
                &model,
                &out,
                &twin::lab::estimate::EstimateOptions { trace: !no_trace },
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
        Command::LabRecording { rows, out, seed } => {
            let r = twin::lab::synth::write_recording(&out, rows, seed)
                .with_context(|| format!("writing the recording to {}", out.display()))?;
            print_stdout(&format!(
                "{} analog rows, {} events in {}\n",
                r.analog_rows,
                r.event_rows,
                out.display()
            ))
        }
        Command::Modes { scene, json } => {
            let s = twin::scene::load(&scene)?;
            let r = twin::study::modes::modes(&s)
                .with_context(|| format!("{}: modal analysis", scene.display()))?;
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&r)?;
                twin::io::output::write_atomic(&path, text.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            print_stdout(&twin::study::modes::table(&r))
        }
        Command::Electrodes {
            scene,
            json,
            points,
        } => {
            let s = twin::scene::load(&scene)?;
            let (r, csv) = twin::study::electrodes::electrodes(&s, points as usize)
                .map_err(|e| anyhow::anyhow!("{}: electrodes: {e}", scene.display()))?;
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&r)?;
                twin::io::output::write_atomic(&path, text.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            print_stdout(&format!("{}{csv}", twin::study::electrodes::header(&r)))
        }
        Command::Identify { sweep, json } => {
            let ids = twin::lab::identify::identify(&sweep)?;
            if let Some(path) = json {
                let text =
                    serde_json::to_string_pretty(&twin::lab::identify::to_json(&sweep, &ids))?;
                twin::io::output::write_atomic(&path, text.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            print_stdout(&twin::lab::identify::table(&ids))
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run(
    scene: &Path,
    out: Option<PathBuf>,
    seeds: Option<u32>,
    threads: u32,
    overrides: &[String],
    record_seed: u64,
    sink: Sink,
    rerun_args: &rerun::clap::RerunArgs,
    export_recording: Option<&Path>,
) -> anyhow::Result<()> {
    let s = twin::scene::load_with_overrides(scene, overrides)?;
    let d = twin::model::derived::Derived::new(&s)
        .with_context(|| format!("{}: deriving the model", scene.display()))?;
    if let Some(m) = &d.stage {
        twin::model::six_axis::drive::check_drivable(&s, m).map_err(|(key, message)| {
            let src = std::fs::read_to_string(scene).unwrap_or_default();
            twin::scene::SceneError::Invalid {
                file: scene.to_owned(),
                line: twin::scene::validate::locate(&src, &key),
                key,
                message,
            }
        })?;
    }
    let start = std::time::Instant::now();
    let result = run_scene_with(
        &s,
        &d,
        &RunOptions {
            threads: threads as usize,
            seeds,
            record_seed: Some(record_seed),
        },
    )
    .with_context(|| format!("running {}", scene.display()))?;
    let sim_s = start.elapsed().as_secs_f64();
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&s.name));
    twin::io::output::write_all(&dir, &s, &d, &result)
        .with_context(|| format!("writing results to {}", dir.display()))?;
    if let Some(export) = export_recording {
        twin::lab::export::export_recording(export, &s, &d, &result)
            .with_context(|| format!("exporting the recording to {}", export.display()))?;
    }
    let mut table = twin::io::tables::table(&result);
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
    let primary = s.primary_update();
    let blueprint = twin::io::record::blueprint(&s, primary);
    let rec_start = std::time::Instant::now();
    let recording = match sink {
        Sink::None => None,
        Sink::File => {
            let final_path = dir.join("run.rrd");
            let tmp = dir.join(format!(".run.rrd.tmp-{}", std::process::id()));
            let rec = rerun::RecordingStreamBuilder::new("twin")
                .with_blueprint(blueprint)
                .save(&tmp)
                .with_context(|| format!("opening {}", tmp.display()))?;
            Some((rec, Some((tmp, final_path)), None))
        }
        Sink::Rerun => {
            let (rec, guard) = rerun_args.init_with_blueprint("twin", blueprint)?;
            Some((rec, None, Some(guard)))
        }
    };
    let mut rec_line = String::from("recording: off\n");
    if let Some((rec, paths, _guard)) = recording {
        let stats = twin::io::record::record_scene(&rec, &s, d.stage.as_deref(), &result, &table)
            .context("recording for the Rerun viewer")?;
        rec.flush_blocking().context("flushing the recording")?;
        drop(rec);
        let rec_s = rec_start.elapsed().as_secs_f64();
        let mut where_ = String::from("rerun sink");
        if let Some((tmp, final_path)) = paths {
            let bytes = std::fs::metadata(&tmp).map(|m| m.len()).unwrap_or(0);
            std::fs::rename(&tmp, &final_path).with_context(|| {
                format!("renaming {} to {}", tmp.display(), final_path.display())
            })?;
            where_ = format!(
                "{} ({bytes} bytes, {:.1} bytes/scalar)",
                final_path.display(),
                bytes as f64 / stats.scalars.max(1) as f64
            );
        }
        rec_line = format!(
            "recording: seed {record_seed}, {} scalars in {rec_s:.3} s ({:.2} M scalars/s) to {where_}\n",
            stats.scalars,
            stats.scalars as f64 / rec_s / 1e6
        );
    }
    let text = format!(
        "{table}{} seeds (+{} held-out) in {sim_s:.3} s on {threads} thread(s); results in {}\n{rec_line}",
        result.summary.seeds,
        result.summary.seeds,
        dir.display()
    );
    print_stdout(&text)
}
