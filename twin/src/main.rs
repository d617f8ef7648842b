//! `twin`: run a scene of the microstage twin.
//!
//! The clap skeleton: parse the command line, dispatch to a handler in
//! [`cli`] (each subcommand's arguments live beside its handler).

mod cli;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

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
    Run(cli::run::RunArgs),
    /// Filter and smooth a lab recording: writes OUT/{trace.csv, rates.csv, summary.json}.
    Estimate(cli::lab::EstimateArgs),
    /// Write a synthetic lab recording of any length (for benchmarking `twin
    /// estimate`): OUT/{analog.csv, events.csv, model.toml}.
    LabRecording(cli::lab::LabRecordingArgs),
    /// Print the stage's six modes (linearisation vs rapier free decay,
    /// numerical damping) and the 6×6 axis participation table.
    Modes(cli::inspect::ModesArgs),
    /// The capacitance curves of a scene's threshold electrodes (CSV on stdout,
    /// sensitivities as `#` lines) and the peak's invariance to gap and tilt.
    Electrodes(cli::inspect::ElectrodesArgs),
    /// Identify one axis's second-order model (f_n, zeta, gain) from a sweep or a free decay.
    Identify(cli::lab::IdentifyArgs),
    /// Run a scene and write its per-seed metrics as a baseline for `twin check`.
    Baseline(cli::check::BaselineArgs),
    /// Run a scene and test every row's metrics against a baseline (exit 0
    /// pass, 1 regression, 2 error); see docs/regression.md.
    Check(cli::check::CheckArgs),
    /// Run a scene over a design of points (grid, axes, random, Latin
    /// hypercube) × seeds: tidy table, per-point summary with standard
    /// errors, figures; `--shard K/N`, `merge` and `--slurm` for clusters
    /// (docs/sweep.md).
    Sweep(cli::sweep::SweepArgs),
}

fn main() -> anyhow::Result<()> {
    let matches = Cli::command().get_matches();
    let parsed = Cli::from_arg_matches(&matches)?;
    match parsed.command {
        Command::Run(args) => {
            let sink = cli::run::Sink::of(&args, matches.subcommand_matches("run"));
            cli::run::run(&args, sink)
        }
        Command::Estimate(args) => cli::lab::estimate(&args),
        Command::LabRecording(args) => cli::lab::lab_recording(&args),
        Command::Modes(args) => cli::inspect::modes(&args),
        Command::Electrodes(args) => cli::inspect::electrodes(&args),
        Command::Identify(args) => cli::lab::identify(&args),
        Command::Baseline(args) => cli::check::baseline(&args),
        Command::Check(args) => cli::check::check(&args),
        Command::Sweep(args) => cli::sweep::sweep(&args),
    }
}
