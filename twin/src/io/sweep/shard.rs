//! A shard's folder and the merge of shards (issue 15).
//!
//! A shard folder holds `manifest.json` (format, the [`Plan`] with its spec
//! hash, `K`, `N`, its item indices) and `items.json` (its
//! [`ItemResult`]s, floats as bits), written under an `INCOMPLETE` mark.
//! [`merge`] checks every folder and the coverage of `0..N`, and lists
//! every missing, incomplete, corrupt or mismatched shard; the merged
//! results then give [`crate::io::sweep::tables::write_outputs`] the same
//! input an unsharded run gives it, hence the same bytes.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io::output::write_atomic;
use crate::io::sweep::tables::{INCOMPLETE, finish_output, start_output};
use crate::study::sweep::run::ItemResult;
use crate::study::sweep::shard::{ShardId, shard_items};
use crate::study::sweep::spec::Plan;

/// `manifest.json` of a shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format tag, [`Manifest::FORMAT`].
    pub format: String,
    /// The plan's spec hash (also inside `plan`), for a quick look.
    pub spec_fnv1a64: String,
    /// This shard, `0..shards`.
    pub shard: u32,
    /// Shards in all.
    pub shards: u32,
    /// Its item indices, ascending.
    pub items: Vec<u64>,
    /// The sweep's plan.
    pub plan: Plan,
}

impl Manifest {
    /// The format tag of this layout.
    pub const FORMAT: &'static str = "twin-sweep-shard/1";
}

/// Write shard `id`'s folder `dir`.
pub fn write_shard(
    dir: &Path,
    plan: &Plan,
    id: ShardId,
    results: &[ItemResult],
) -> std::io::Result<()> {
    start_output(dir, "this shard")?;
    let m = Manifest {
        format: Manifest::FORMAT.to_owned(),
        spec_fnv1a64: plan.spec_fnv1a64.clone(),
        shard: id.k,
        shards: id.n,
        items: results.iter().map(|r| r.item).collect(),
        plan: plan.clone(),
    };
    let items = serde_json::to_string(results).map_err(std::io::Error::other)?;
    write_atomic(&dir.join("items.json"), items.as_bytes())?;
    let text = serde_json::to_string_pretty(&m).map_err(std::io::Error::other)?;
    write_atomic(&dir.join("manifest.json"), text.as_bytes())?;
    finish_output(dir)
}

/// Why shards could not be merged: every problem found, one per line.
#[derive(Debug, thiserror::Error)]
#[error("cannot merge the shards:\n  {}", problems.join("\n  "))]
pub struct MergeError {
    /// One line per missing, incomplete, corrupt or mismatched shard.
    pub problems: Vec<String>,
    /// The shard numbers `K` to run again (missing or unusable).
    pub rerun: Vec<u32>,
}

/// A shard folder read and checked on its own.
fn read_shard(dir: &Path) -> Result<(Manifest, Vec<ItemResult>), String> {
    let d = dir.display();
    if !dir.is_dir() {
        return Err(format!("{d}: no such folder (the shard never ran?)"));
    }
    if dir.join(INCOMPLETE).exists() {
        return Err(format!(
            "{d}: incomplete (its INCOMPLETE mark is present: the shard stopped part way)"
        ));
    }
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|e| format!("{d}: cannot read {name}: {e}"))
    };
    let m: Manifest = serde_json::from_str(&read("manifest.json")?)
        .map_err(|e| format!("{d}: corrupt manifest.json: {e}"))?;
    if m.format != Manifest::FORMAT {
        return Err(format!(
            "{d}: manifest.json format `{}`; this twin reads `{}`",
            m.format,
            Manifest::FORMAT
        ));
    }
    let items: Vec<ItemResult> = serde_json::from_str(&read("items.json")?)
        .map_err(|e| format!("{d}: corrupt items.json: {e}"))?;
    let want: Vec<u64> = match (m.shards, m.shard) {
        (n, k) if n > 0 && k < n => shard_items(m.plan.items(), m.plan.seeds, ShardId { k, n })
            .iter()
            .map(|i| i.index)
            .collect(),
        (n, k) => return Err(format!("{d}: manifest.json names shard {k} of {n}")),
    };
    let got: Vec<u64> = items.iter().map(|r| r.item).collect();
    if m.items != want || got != want {
        return Err(format!(
            "{d}: corrupt: shard {}/{} should hold {} items, manifest.json names {}, items.json holds {}",
            m.shard,
            m.shards,
            want.len(),
            m.items.len(),
            got.len()
        ));
    }
    Ok((m, items))
}

/// How plan `p`'s engine reads in a mismatch with plan `other`: named only
/// when the two differ.
fn engine_text(p: &Plan, other: &Plan) -> String {
    if p.engine == other.engine {
        return String::new();
    }
    p.engine.as_ref().map_or_else(
        || " on engine `run`".to_owned(),
        |e| format!(" on engine {e}"),
    )
}

/// Merge shard folders: the plan and every item result in item order, or
/// every problem found. Shards must agree on the whole [`Plan`], the engine
/// that ran them included ([`Plan::engine`]: the batched engines' values
/// agree with each other within 1e-9, not bit for bit, and with `--engine
/// run` in distribution only).
pub fn merge(dirs: &[PathBuf]) -> Result<(Plan, Vec<ItemResult>), MergeError> {
    let mut problems = Vec::new();
    let mut good: Vec<(&PathBuf, Manifest, Vec<ItemResult>)> = Vec::new();
    for dir in dirs {
        match read_shard(dir) {
            Ok((m, items)) => good.push((dir, m, items)),
            Err(p) => problems.push(p),
        }
    }
    let Some((ref_dir, ref_m, _)) = good.first() else {
        problems.push("no complete shard among the folders given".to_owned());
        return Err(MergeError {
            problems,
            rerun: Vec::new(),
        });
    };
    let (ref_dir, plan, n) = ((*ref_dir).clone(), ref_m.plan.clone(), ref_m.shards);
    let mut have: Vec<Option<&PathBuf>> = vec![None; n as usize];
    let mut results = Vec::new();
    for (dir, m, items) in &good {
        if m.plan != plan || m.shards != n {
            problems.push(format!(
                "{}: mismatched: spec {} in {} shards{}, but {} is spec {} in {n} shards{}",
                dir.display(),
                m.spec_fnv1a64,
                m.shards,
                engine_text(&m.plan, &plan),
                ref_dir.display(),
                plan.spec_fnv1a64,
                engine_text(&plan, &m.plan)
            ));
            continue;
        }
        let slot = &mut have[m.shard as usize];
        if let Some(first) = slot {
            problems.push(format!(
                "{}: shard {}/{n} given twice (also {})",
                dir.display(),
                m.shard,
                first.display()
            ));
            continue;
        }
        *slot = Some(dir);
        results.extend(items.iter().cloned());
    }
    let rerun: Vec<u32> = (0..n).filter(|k| have[*k as usize].is_none()).collect();
    for k in &rerun {
        problems.push(format!(
            "shard {k}/{n}: missing (run it again: --shard {k}/{n})"
        ));
    }
    if !problems.is_empty() {
        return Err(MergeError { problems, rerun });
    }
    results.sort_by_key(|r| r.item);
    Ok((plan, results))
}
