//! `twin modes` and `twin electrodes`: a scene's stage modes and threshold
//! electrodes, without running it.

use std::path::PathBuf;

use anyhow::Context;

use crate::cli::{print_stdout, write_json};

/// The arguments of `twin modes`.
#[derive(Debug, clap::Args)]
pub(crate) struct ModesArgs {
    /// The scene file (TOML) whose [stage] table describes the stage.
    scene: PathBuf,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Print the stage's modes and axis participation (and write them as JSON).
pub(crate) fn modes(args: &ModesArgs) -> anyhow::Result<()> {
    let s = twin::scene::load(&args.scene)?;
    let r = twin::study::modes::modes(&s)
        .with_context(|| format!("{}: modal analysis", args.scene.display()))?;
    if let Some(path) = &args.json {
        write_json(path, &r)?;
    }
    print_stdout(&twin::study::modes::table(&r))
}

/// The arguments of `twin electrodes`.
#[derive(Debug, clap::Args)]
pub(crate) struct ElectrodesArgs {
    /// The scene file (TOML); its [thresholds] levels and [thresholds.capacitive] geometry.
    scene: PathBuf,
    /// Also write the sensitivities as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Angles at which the curves are printed.
    #[arg(long, default_value_t = 1001, value_parser = clap::value_parser!(u32).range(2..=1_000_000))]
    points: u32,
}

/// Print the electrodes' capacitance curves (and write the sensitivities as JSON).
pub(crate) fn electrodes(args: &ElectrodesArgs) -> anyhow::Result<()> {
    let s = twin::scene::load(&args.scene)?;
    let (r, csv) = twin::study::electrodes::electrodes(&s, args.points as usize)
        .map_err(|e| anyhow::anyhow!("{}: electrodes: {e}", args.scene.display()))?;
    if let Some(path) = &args.json {
        write_json(path, &r)?;
    }
    print_stdout(&format!("{}{csv}", twin::study::electrodes::header(&r)))
}
