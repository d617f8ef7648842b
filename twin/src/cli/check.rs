//! `twin baseline` and `twin check`: a scene's per-seed metrics saved as a
//! baseline, and a later run tested against it for accuracy regressions
//! (docs/regression.md; the tests are [`twin::study::compare`]).
//!
//! `twin check` exits 0 when no metric grew significantly, 1 on a
//! regression, 2 on an error (a bad scene, baseline or argument).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;

use twin::sim::batch::Backend;
use twin::study::compare::{Baseline, CompareOptions, Report, Verdict, compare, fnv1a64};
use twin::study::experiment::run_scene_with;
use twin::study::runner::RunOptions;
use twin::study::seeds::SceneSeeds;
use twin::study::sweep::batched::scene_seeds;
use twin::study::sweep::item::PointModel;

use crate::cli::{print_stdout, write_json};

/// The arguments of `twin baseline`.
#[derive(Debug, clap::Args)]
pub(crate) struct BaselineArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// The baseline file to write (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Override the scene's number of seeds.
    #[arg(long, value_parser = clap::value_parser!(u32).range(2..=100_000))]
    seeds: Option<u32>,
    /// Worker threads (results are identical for any value).
    #[arg(long, default_value_t = default_threads(), value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: u32,
    /// Override a scene key (repeatable), as for `twin run`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// The engine: `run` (`twin run`'s, every row) or `cpu` (the batched
    /// engine: the 2-state rows of the modal cases it covers, ~10x faster,
    /// for baselines of hundreds of seeds; docs/regression.md).
    #[arg(long, value_enum, default_value_t = CheckEngine::Run)]
    engine: CheckEngine,
}

/// The arguments of `twin check`.
#[derive(Debug, clap::Args)]
pub(crate) struct CheckArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// The baseline written by `twin baseline`.
    #[arg(long)]
    baseline: PathBuf,
    /// Seeds to run [default: the baseline's; the same seeds give a paired test].
    #[arg(long, value_parser = clap::value_parser!(u32).range(2..=100_000))]
    seeds: Option<u32>,
    /// Family-wise false-alarm rate over all (row, metric) tests (Holm).
    #[arg(long, default_value_t = 1e-3, value_parser = parse_alpha)]
    alpha: f64,
    /// Growth of a metric's geometric mean tolerated before it counts (≥ 1).
    #[arg(long, default_value_t = 1.0, value_parser = parse_margin)]
    margin: f64,
    /// Worker threads (results are identical for any value).
    #[arg(long, default_value_t = default_threads(), value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: u32,
    /// Override a scene key (repeatable), e.g. `--set base_seed=7` for fresh seeds.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Where the comparison is written as JSON [default: out/<scene>/check.json].
    #[arg(long)]
    json: Option<PathBuf>,
    /// Fail on a significant change in either direction (an improvement too:
    /// the baseline then no longer describes the code).
    #[arg(long)]
    two_sided: bool,
    /// Print every comparison, not only failures and the closest passes.
    #[arg(long)]
    all: bool,
    /// The engine [default: the baseline's]; see `twin baseline --engine`.
    #[arg(long, value_enum)]
    engine: Option<CheckEngine>,
}

/// The engine of `twin baseline` / `twin check`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum CheckEngine {
    /// `twin run`'s per-seed engine.
    Run,
    /// The batched engine on CPU threads.
    Cpu,
}

impl CheckEngine {
    /// What a baseline records (`None` for `twin run`'s engine).
    fn record(self) -> Option<String> {
        match self {
            Self::Run => None,
            Self::Cpu => Some("cpu".to_owned()),
        }
    }

    /// The engine a baseline's `engine` field names.
    fn of_baseline(path: &Path, engine: Option<&str>) -> anyhow::Result<Self> {
        match engine {
            None => Ok(Self::Run),
            Some("cpu") => Ok(Self::Cpu),
            Some(other) => anyhow::bail!(
                "{}: key `engine` is `{other}`; this twin checks `cpu` or no engine (twin run's)",
                path.display()
            ),
        }
    }
}

fn default_threads() -> u32 {
    std::thread::available_parallelism().map_or(1, |n| n.get() as u32)
}

fn parse_alpha(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(a) if a > 0.0 && a < 1.0 => Ok(a),
        _ => Err(format!(
            "`{s}`: the false-alarm rate must be a number in (0, 1)"
        )),
    }
}

fn parse_margin(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(m) if m.is_finite() && m >= 1.0 => Ok(m),
        _ => Err(format!("`{s}`: the margin must be a finite number ≥ 1")),
    }
}

/// Run `scene` with `overrides` and return its per-seed metrics, with the
/// scene file's bytes.
fn run_seeds(
    scene: &Path,
    overrides: &[String],
    seeds: Option<u32>,
    threads: u32,
    engine: CheckEngine,
    heldout_at: Option<&SceneSeeds>,
) -> anyhow::Result<(SceneSeeds, Vec<u8>)> {
    let bytes = std::fs::read(scene).with_context(|| format!("reading {}", scene.display()))?;
    let (s, d) = crate::cli::run::load_scene(scene, overrides)?;
    if engine == CheckEngine::Cpu {
        let seeds = seeds.unwrap_or(s.seeds).max(1);
        let model = PointModel {
            scene: s,
            derived: d,
        };
        let (result, skipped) =
            scene_seeds(&model, seeds, Backend::Cpu, threads as usize, heldout_at)
                .with_context(|| format!("{}: on the batched engine", scene.display()))?;
        for (what, why) in skipped {
            eprintln!(
                "note: {}: {what} not run by the batched engine: {why}",
                scene.display()
            );
        }
        return Ok((result, bytes));
    }
    let opts = RunOptions {
        threads: threads as usize,
        seeds,
        record_seed: None,
    };
    let result =
        run_scene_with(&s, &d, &opts).with_context(|| format!("running {}", scene.display()))?;
    Ok((result.summary.seeds(s.base_seed), bytes))
}

/// `twin baseline`: run the scene and write its per-seed metrics.
pub(crate) fn baseline(args: &BaselineArgs) -> anyhow::Result<()> {
    let (seeds, bytes) = run_seeds(
        &args.scene,
        &args.overrides,
        args.seeds,
        args.threads,
        args.engine,
        None,
    )?;
    let b = Baseline {
        format: Baseline::FORMAT.to_owned(),
        twin_version: env!("CARGO_PKG_VERSION").to_owned(),
        git_commit: option_env!("TWIN_GIT_COMMIT").map(str::to_owned),
        scene_file: args.scene.display().to_string(),
        scene_fnv1a64: fnv1a64(&bytes),
        overrides: args.overrides.clone(),
        engine: args.engine.record(),
        seeds,
    };
    write_json(&args.out, &b)?;
    let series: usize = b.seeds.rows.iter().map(|r| r.series.len()).sum();
    print_stdout(&format!(
        "baseline of {} ({} + {} held-out seeds, base_seed {}): {} rows, {series} series -> {}\n",
        b.seeds.scene,
        b.seeds.seeds,
        b.seeds.seeds,
        b.seeds.base_seed,
        b.seeds.rows.len(),
        args.out.display()
    ))
}

/// Read and validate a baseline file (errors name the file, and serde's
/// line and column of the offending key).
fn read_baseline(path: &Path) -> anyhow::Result<Baseline> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let b: Baseline = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a twin baseline", path.display()))?;
    if b.format != Baseline::FORMAT {
        anyhow::bail!(
            "{}: key `format` is `{}`; this twin reads `{}`",
            path.display(),
            b.format,
            Baseline::FORMAT
        );
    }
    if b.seeds.format != SceneSeeds::FORMAT {
        anyhow::bail!(
            "{}: key `seeds.format` is `{}`; this twin reads `{}`",
            path.display(),
            b.seeds.format,
            SceneSeeds::FORMAT
        );
    }
    Ok(b)
}

/// `twin check`: exits 0 (pass), 1 (regression) or 2 (error).
pub(crate) fn check(args: &CheckArgs) -> anyhow::Result<()> {
    use std::io::Write as _;
    let code = match check_inner(args) {
        Ok(failed) => i32::from(failed),
        Err(e) => {
            eprintln!("Error: {e:#}");
            2
        }
    };
    let _ = std::io::stdout().flush();
    std::process::exit(code)
}

fn check_inner(args: &CheckArgs) -> anyhow::Result<bool> {
    let base = read_baseline(&args.baseline)?;
    let seeds = Some(args.seeds.unwrap_or(base.seeds.seeds));
    let base_engine = CheckEngine::of_baseline(&args.baseline, base.engine.as_deref())?;
    let engine = args.engine.unwrap_or(base_engine);
    if engine != base_engine {
        anyhow::bail!(
            "{}: the baseline was made on engine `{}`, not `{}` (their values are draws of the same model, not the same numbers); check it with --engine {}",
            args.baseline.display(),
            base.engine.as_deref().unwrap_or("run"),
            engine.record().as_deref().unwrap_or("run"),
            base.engine.as_deref().unwrap_or("run"),
        );
    }
    let (now, bytes) = run_seeds(
        &args.scene,
        &args.overrides,
        seeds,
        args.threads,
        engine,
        Some(&base.seeds),
    )?;
    if now.scene != base.seeds.scene {
        anyhow::bail!(
            "{}: the baseline is of scene `{}`, {} is scene `{}`",
            args.baseline.display(),
            base.seeds.scene,
            args.scene.display(),
            now.scene
        );
    }
    let opts = CompareOptions {
        alpha: args.alpha,
        margin: args.margin,
        two_sided: args.two_sided,
    };
    let report = compare(&base.seeds, &now, &opts);
    let hash = fnv1a64(&bytes);
    let json_path = args
        .json
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&now.scene).join("check.json"));
    let doc = serde_json::json!({
        "format": "twin-check/1",
        "scene_file": args.scene.display().to_string(),
        "scene_fnv1a64": hash,
        "baseline_file": args.baseline.display().to_string(),
        "baseline_scene_fnv1a64": base.scene_fnv1a64,
        "baseline_git_commit": base.git_commit,
        "twin_version": env!("CARGO_PKG_VERSION"),
        "git_commit": option_env!("TWIN_GIT_COMMIT"),
        "overrides": args.overrides,
        "engine": engine.record(),
        "base_seed": now.base_seed,
        "seeds": now.seeds,
        "baseline_base_seed": base.seeds.base_seed,
        "baseline_seeds": base.seeds.seeds,
        "failed": report.failed(),
        "report": report,
    });
    write_json(&json_path, &doc)?;
    let mut text = table(&report, args.all);
    if hash != base.scene_fnv1a64 {
        let _ = writeln!(
            text,
            "note: {} differs from the baseline's scene file (FNV-1a {hash} vs {})",
            args.scene.display(),
            base.scene_fnv1a64
        );
    }
    let _ = writeln!(
        text,
        "{}: {} tests ({:?}{}, {} + {} seeds vs {} + {}), alpha {} (Holm), margin {}: {} -> {}",
        now.scene,
        report.tested,
        report.design,
        if args.two_sided { ", two-sided" } else { "" },
        now.seeds,
        now.seeds,
        base.seeds.seeds,
        base.seeds.seeds,
        report.alpha,
        report.margin,
        if report.failed() {
            format!(
                "REGRESSION ({} failing)",
                report.failures + report.missing_rows.len()
            )
        } else {
            "pass".to_owned()
        },
        json_path.display()
    );
    print_stdout(&text)?;
    Ok(report.failed())
}

/// The printed table: failures, then (without `all`) the five smallest p
/// values among the passes.
fn table(r: &Report, all: bool) -> String {
    let mut out = format!(
        "{:<46} {:<26} {:>12} {:>12} {:>7} {:>8} {:>9}  verdict\n",
        "row", "metric", "baseline", "now", "ratio", "t", "p"
    );
    let mut shown: Vec<_> = r.rows.iter().collect();
    if !all {
        let mut passes: Vec<_> = shown
            .iter()
            .copied()
            .filter(|c| c.verdict == Verdict::Pass)
            .collect();
        passes.sort_by(|a, b| a.p.total_cmp(&b.p));
        passes.truncate(5);
        shown.retain(|c| {
            matches!(
                c.verdict,
                Verdict::Regression | Verdict::Changed | Verdict::Missing
            ) || passes.iter().any(|p| std::ptr::eq(*p, *c))
        });
    }
    for c in shown {
        let verdict = match c.verdict {
            Verdict::Pass => "ok",
            Verdict::Regression => "REGRESSION",
            Verdict::Changed => "CHANGED",
            Verdict::Missing => "MISSING",
            Verdict::Skipped => "skipped",
        };
        let _ = writeln!(
            out,
            "{:<46} {:<26} {:>12.5e} {:>12.5e} {:>7.3} {:>8.2} {:>9.2e}  {verdict}",
            c.row,
            format!("{} ({:?})", c.metric, c.set).to_lowercase(),
            c.baseline,
            c.now,
            c.ratio,
            c.t,
            c.p
        );
    }
    for m in &r.missing_rows {
        let _ = writeln!(out, "{m:<46} (row absent from the run)  MISSING");
    }
    out
}
