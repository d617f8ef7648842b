//! `twin`: run a scene of the microstage twin.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};

use twin::experiment::{RunOptions, run_scene};

/// Digital twin of a piezoelectric MEMS microstage for gyroscope calibration.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scene: print its table and write summary.json, traces and models.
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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            scene,
            out,
            seeds,
            threads,
            overrides,
        } => {
            let s = twin::scene::load_with_overrides(&scene, &overrides)?;
            let d = twin::derived::Derived::new(&s)
                .with_context(|| format!("{}: deriving the model", scene.display()))?;
            let start = std::time::Instant::now();
            let result = run_scene(
                &s,
                &RunOptions {
                    threads: threads as usize,
                    seeds,
                },
            )
            .with_context(|| format!("running {}", scene.display()))?;
            let elapsed = start.elapsed();
            let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&s.name));
            twin::output::write_all(&dir, &s, &d, &result)
                .with_context(|| format!("writing results to {}", dir.display()))?;
            let text = format!(
                "{}{} seeds (+{} held-out) in {:.3} s on {threads} thread(s); results in {}\n",
                twin::output::table(&result),
                result.summary.seeds,
                result.summary.seeds,
                elapsed.as_secs_f64(),
                dir.display()
            );
            print_stdout(&text)?;
        }
    }
    Ok(())
}
