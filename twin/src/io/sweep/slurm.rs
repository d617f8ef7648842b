//! The Slurm scripts of `twin sweep --slurm` (issue 15): a job array with
//! one task per shard (`--shard $SLURM_ARRAY_TASK_ID/N`) and a merge job
//! that runs after the array whatever its tasks' fate
//! (`--dependency=afterany:<array>`), so that it lists the shards to
//! resubmit (`sbatch --array=K sweep.sbatch`).

use std::fmt::Write as _;
use std::path::Path;

/// What the scripts run and where.
#[derive(Debug, Clone)]
pub struct SlurmJob<'a> {
    /// The sweep's name (job names).
    pub name: &'a str,
    /// The `twin` binary (absolute).
    pub twin: &'a Path,
    /// The spec file (absolute).
    pub spec: &'a Path,
    /// The output folder (absolute): shards in `OUT/shards/K`, logs in
    /// `OUT/slurm`, the merged result in `OUT`.
    pub out: &'a Path,
    /// Shards (array tasks).
    pub shards: u32,
    /// `--partition`.
    pub partition: Option<&'a str>,
    /// `--time`.
    pub time: Option<&'a str>,
    /// `--gres` (e.g. `gpu:1` for `--engine gpu`).
    pub gres: Option<&'a str>,
    /// Threads per task (`--cpus-per-task`).
    pub threads: u32,
    /// The engine's CLI name.
    pub engine: &'a str,
}

/// A shell word, single-quoted when it needs quoting.
pub fn sh_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c))
    {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn header(j: &SlurmJob<'_>, what: &str, log: &str) -> String {
    let mut t = String::from("#!/bin/bash\n");
    let _ = writeln!(t, "#SBATCH --job-name=twin-{}-{what}", j.name);
    let _ = writeln!(
        t,
        "#SBATCH --output={}",
        sh_quote(&j.out.join("slurm").join(log).display().to_string())
    );
    for (opt, v) in [("partition", j.partition), ("time", j.time)] {
        if let Some(v) = v {
            let _ = writeln!(t, "#SBATCH --{opt}={}", sh_quote(v));
        }
    }
    t
}

/// The array script `sweep.sbatch`.
pub fn array_script(j: &SlurmJob<'_>) -> String {
    let mut t = header(j, "shards", "shard-%a.log");
    let _ = writeln!(t, "#SBATCH --array=0-{}", j.shards.saturating_sub(1));
    let _ = writeln!(t, "#SBATCH --cpus-per-task={}", j.threads);
    if let Some(g) = j.gres {
        let _ = writeln!(t, "#SBATCH --gres={}", sh_quote(g));
    }
    let _ = writeln!(
        t,
        "# One task per shard; resubmit lost shards with: sbatch --array=K,L,... {}",
        sh_quote(
            &j.out
                .join("slurm")
                .join("sweep.sbatch")
                .display()
                .to_string()
        )
    );
    t.push_str("set -euo pipefail\n");
    let _ = writeln!(
        t,
        "exec {} sweep {} --shard \"$SLURM_ARRAY_TASK_ID/{}\" --out {}/\"$SLURM_ARRAY_TASK_ID\" --threads \"${{SLURM_CPUS_PER_TASK:-{}}}\" --engine {}",
        sh_quote(&j.twin.display().to_string()),
        sh_quote(&j.spec.display().to_string()),
        j.shards,
        sh_quote(&j.out.join("shards").display().to_string()),
        j.threads,
        j.engine
    );
    t
}

/// The merge script `merge.sbatch` (every shard folder named, so that a
/// missing one is reported by name).
pub fn merge_script(j: &SlurmJob<'_>) -> String {
    let mut t = header(j, "merge", "merge-%j.log");
    t.push_str("#SBATCH --cpus-per-task=1\nset -euo pipefail\n");
    let _ = write!(
        t,
        "exec {} sweep merge",
        sh_quote(&j.twin.display().to_string())
    );
    for k in 0..j.shards {
        let _ = write!(
            t,
            " {}",
            sh_quote(
                &j.out
                    .join("shards")
                    .join(k.to_string())
                    .display()
                    .to_string()
            )
        );
    }
    let _ = writeln!(t, " --out {}", sh_quote(&j.out.display().to_string()));
    t
}

/// The job id in `sbatch --parsable`'s output (`ID` or `ID;cluster`).
pub fn parse_job_id(stdout: &str) -> Option<u64> {
    stdout.trim().split(';').next()?.trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_name_every_shard_and_parse_ids() {
        let j = SlurmJob {
            name: "s",
            twin: Path::new("/bin/twin"),
            spec: Path::new("/a b/s.toml"),
            out: Path::new("/o"),
            shards: 3,
            partition: Some("gpu"),
            time: None,
            gres: Some("gpu:1"),
            threads: 2,
            engine: "gpu",
        };
        let a = array_script(&j);
        assert!(
            a.contains("#SBATCH --array=0-2\n")
                && a.contains("--gres=gpu:1")
                && a.contains("'/a b/s.toml'"),
            "{a}"
        );
        assert!(a.contains("--shard \"$SLURM_ARRAY_TASK_ID/3\""), "{a}");
        let m = merge_script(&j);
        assert!(
            m.contains("/o/shards/0 /o/shards/1 /o/shards/2 --out /o"),
            "{m}"
        );
        assert_eq!(parse_job_id("1234\n"), Some(1234));
        assert_eq!(parse_job_id("77;cluster"), Some(77));
        assert_eq!(parse_job_id("sbatch: error"), None);
    }
}
