//! `twin sweep`: a scene over a design of points (issue 14), sharded for
//! clusters and merged (issue 15), with Slurm scripts; docs/sweep.md.

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use twin::io::sweep::shard::{merge, write_shard};
use twin::io::sweep::slurm::{SlurmJob, array_script, merge_script, parse_job_id};
use twin::io::sweep::tables::write_outputs;
use twin::study::sweep::run::{Engine, run_items};
use twin::study::sweep::shard::{ShardId, shard_items};
use twin::study::sweep::spec::{Spec, load};

use crate::cli::print_stdout;

/// The arguments of `twin sweep`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub(crate) struct SweepArgs {
    #[command(subcommand)]
    cmd: Option<SweepCmd>,
    /// The sweep spec (TOML; docs/sweep.md).
    #[arg(required = true)]
    spec: Option<PathBuf>,
    /// Output folder [default: out/sweep/<name>, a shard's out/sweep/<name>/shards/K].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (results are identical for any value).
    #[arg(long, default_value_t = default_threads(), value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: u32,
    /// The engine: `run` (the per-seed engine of `twin run`, every model),
    /// `cpu` (the batched engine on CPU threads: the modal axis, ideal
    /// thresholds, no ILC, no gyro) or `gpu` (the same on a Vulkan GPU in
    /// f64; without an f64 adapter: an error on stderr, then `cpu`).
    #[arg(long, value_enum, default_value = "run")]
    engine: EngineArg,
    /// Run only shard K of N (0 <= K < N) into its own folder, for `twin sweep merge`.
    #[arg(long, value_name = "K/N", conflicts_with = "slurm")]
    shard: Option<ShardId>,
    /// Write Slurm scripts (OUT/slurm/{sweep,merge}.sbatch) instead of running.
    #[arg(long)]
    slurm: bool,
    /// With --slurm: submit the array and its merge job with sbatch.
    #[arg(long, requires = "slurm")]
    submit: bool,
    /// With --slurm: shards (array tasks) [default: 4].
    #[arg(long, requires = "slurm", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    shards: Option<u32>,
    /// With --slurm: the partition.
    #[arg(long, requires = "slurm")]
    partition: Option<String>,
    /// With --slurm: each task's time limit (Slurm's format, e.g. 1:00:00).
    #[arg(long, requires = "slurm")]
    time: Option<String>,
    /// With --slurm: generic resources per task, e.g. gpu:1 (for --engine gpu).
    #[arg(long, requires = "slurm")]
    gres: Option<String>,
}

#[derive(Debug, clap::Subcommand)]
enum SweepCmd {
    /// Merge shard folders into the tables and figures of the unsharded run
    /// (byte for byte); lists missing, incomplete, corrupt or mismatched
    /// shards and exits non-zero.
    Merge(MergeArgs),
}

#[derive(Debug, clap::Args)]
struct MergeArgs {
    /// The shard folders.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// The merged output folder.
    #[arg(long)]
    out: PathBuf,
}

/// `--engine`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum EngineArg {
    Run,
    Cpu,
    Gpu,
}

impl EngineArg {
    fn engine(self) -> Engine {
        match self {
            Self::Run => Engine::Run,
            Self::Cpu => Engine::Cpu,
            Self::Gpu => Engine::Gpu,
        }
    }
}

fn default_threads() -> u32 {
    std::thread::available_parallelism().map_or(1, |n| n.get() as u32)
}

/// `twin sweep`.
pub(crate) fn sweep(args: &SweepArgs) -> anyhow::Result<()> {
    if let Some(SweepCmd::Merge(m)) = &args.cmd {
        return merge_cmd(m);
    }
    let path = args.spec.as_deref().context("a sweep spec is required")?;
    let spec = load(path)?;
    if args.slurm {
        return slurm(args, path, &spec);
    }
    let resolved = args.engine.engine().resolve();
    if let Some(why) = &resolved.fallback {
        eprintln!(
            "error: --engine gpu: {why}\nrunning the sweep on the CPU batched engine instead (--engine cpu: the same model and noise; its files record engine `cpu`)"
        );
    }
    let mut plan = spec.plan.clone();
    plan.engine = resolved.record.clone();
    let plan = &plan;
    let shard = args.shard.unwrap_or(ShardId::ALL);
    let items = shard_items(plan.items(), plan.seeds, shard);
    let bar = std::io::stderr().is_terminal();
    let progress = |done: usize, total: usize| {
        if bar {
            let w = 40 * done / total.max(1);
            eprint!(
                "\r[{}{}] {done}/{total} items",
                "#".repeat(w),
                " ".repeat(40 - w)
            );
            if done == total {
                eprintln!();
            }
        }
    };
    let start = Instant::now();
    let results = run_items(
        plan,
        &spec.scene_path,
        &items,
        resolved.engine,
        args.threads as usize,
        &progress,
    )
    .with_context(|| format!("running {}", path.display()))?;
    let secs = start.elapsed().as_secs_f64();
    note_unknown_figure_choices(plan, &results);
    let base = PathBuf::from("out").join("sweep").join(&plan.name);
    let dir = match (&args.out, args.shard) {
        (Some(d), _) => d.clone(),
        (None, Some(s)) => base.join("shards").join(s.k.to_string()),
        (None, None) => base,
    };
    if args.shard.is_some() {
        write_shard(&dir, plan, shard, &results)
    } else {
        write_outputs(&dir, plan, &results)
    }
    .with_context(|| format!("writing {}", dir.display()))?;
    print_stdout(&format!(
        "{}: {} items ({} points x {} seeds{}) in {secs:.3} s on {} thread(s){}; results in {}\n",
        plan.name,
        items.len(),
        plan.points.len(),
        plan.seeds,
        args.shard
            .map(|s| format!(", shard {}/{}", s.k, s.n))
            .unwrap_or_default(),
        args.threads,
        plan.engine
            .as_ref()
            .map(|e| format!(", engine {e}"))
            .unwrap_or_default(),
        dir.display()
    ))
}

/// A note on stderr when the spec's `metric` or a `figure_rows` entry is
/// reported by no row of the results (the figures would be empty), with
/// what there is.
fn note_unknown_figure_choices(
    plan: &twin::study::sweep::spec::Plan,
    results: &[twin::study::sweep::run::ItemResult],
) {
    let rows = || results.iter().flat_map(|r| r.rows.iter());
    if !rows().any(|r| r.metrics.iter().any(|m| m.metric == plan.metric)) {
        let mut have: Vec<&str> = rows()
            .flat_map(|r| r.metrics.iter().map(|m| m.metric.as_str()))
            .collect();
        have.sort_unstable();
        have.dedup();
        eprintln!(
            "note: the spec's metric `{}` is reported by no row, so the figures are empty; the rows report: {}",
            plan.metric,
            have.join(", ")
        );
    }
    for f in &plan.figure_rows {
        if !rows().any(|r| r.row == *f) {
            let mut have: Vec<&str> = rows().map(|r| r.row.as_str()).collect();
            have.sort_unstable();
            have.dedup();
            eprintln!(
                "note: figure_rows entry `{f}` is no row of this sweep; its rows are: {}",
                have.join(", ")
            );
        }
    }
}

/// `twin sweep merge`.
fn merge_cmd(m: &MergeArgs) -> anyhow::Result<()> {
    let (plan, results) = merge(&m.dirs)?;
    write_outputs(&m.out, &plan, &results)
        .with_context(|| format!("writing {}", m.out.display()))?;
    print_stdout(&format!(
        "{}: merged {} shard folder(s), {} items -> {}\n",
        plan.name,
        m.dirs.len(),
        results.len(),
        m.out.display()
    ))
}

/// `twin sweep --slurm`: write the scripts, submit them with `--submit`.
fn slurm(args: &SweepArgs, path: &Path, spec: &Spec) -> anyhow::Result<()> {
    let plan = &spec.plan;
    let shards = args.shards.unwrap_or(4);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join("sweep").join(&plan.name));
    let out = std::path::absolute(&out).with_context(|| format!("resolving {}", out.display()))?;
    let spec_abs =
        std::path::absolute(path).with_context(|| format!("resolving {}", path.display()))?;
    let twin = std::env::current_exe().context("finding the twin binary")?;
    let job = SlurmJob {
        name: &plan.name,
        twin: &twin,
        spec: &spec_abs,
        out: &out,
        shards,
        partition: args.partition.as_deref(),
        time: args.time.as_deref(),
        gres: args.gres.as_deref(),
        threads: args.threads,
        engine: args.engine.engine().name(),
    };
    let dir = out.join("slurm");
    let (array, merge_sh) = (dir.join("sweep.sbatch"), dir.join("merge.sbatch"));
    for (p, text) in [
        (&array, array_script(&job)),
        (&merge_sh, merge_script(&job)),
    ] {
        twin::io::output::write_atomic(p, text.as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let mut text = format!(
        "{}: {} items in {} shards: {} and {}\n",
        plan.name,
        plan.items(),
        shards,
        array.display(),
        merge_sh.display()
    );
    if args.submit {
        let id = sbatch(&[array.as_os_str()])?;
        let dep = format!("--dependency=afterany:{id}");
        let mid = sbatch(&[std::ffi::OsStr::new(&dep), merge_sh.as_os_str()])?;
        text.push_str(&format!("submitted array job {id} and merge job {mid}\n"));
    } else {
        text.push_str(&format!(
            "submit: id=$(sbatch --parsable {}) && sbatch --dependency=afterany:$id {}\n",
            array.display(),
            merge_sh.display()
        ));
    }
    print_stdout(&text)
}

/// Run `sbatch --parsable ARGS` and return the job id.
fn sbatch(args: &[&std::ffi::OsStr]) -> anyhow::Result<u64> {
    let o = std::process::Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .context("running sbatch (is Slurm installed and on PATH?)")?;
    let stdout = String::from_utf8_lossy(&o.stdout);
    if !o.status.success() {
        anyhow::bail!(
            "sbatch failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    parse_job_id(&stdout).with_context(|| format!("sbatch printed no job id: `{}`", stdout.trim()))
}
