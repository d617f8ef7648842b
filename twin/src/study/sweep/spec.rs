//! The sweep spec file (TOML) and the [`Plan`] it resolves to.
//!
//! ```toml
//! name = "fig5"                 # optional; default: the spec file's stem
//! scene = "fig4.toml"           # relative to the spec file
//! set = ["metrics.cycles=60"]   # optional overrides applied at every point
//! metric = "heldout_best_ppm"   # the figures' metric (default)
//! figure_rows = ["rows/fig4/timing_aware/smoother"]  # default: every rows/… row
//! [seeds]
//! count = 15                    # seeds per point
//! base = 2015                   # optional; default: the scene's base_seed
//! [design]
//! kind = "grid"                 # grid | axes | random | lhs
//! n = 20                        # random / lhs: points
//! seed = 1                      # random / lhs: the design's own seed
//! [[design.key]]
//! name = "timing.ticks_per_sample"
//! values = [10, 50, 200]        # grid / axes
//! [[design.key]]
//! name = "plant.natural_freq_hz"
//! lo = 800.0                    # random / lhs
//! hi = 1600.0
//! log = true                    # sample (and plot) on a log scale
//! integer = false               # round to an integer (integer scene keys)
//! ```
//!
//! A key `KEY[i]` is element `i` of the array key `KEY` (e.g.
//! `thresholds.levels_rad[0]`): a point sets the whole array from its
//! elements, which must be `0..n` (not in an `axes` design).
//!
//! Seed `k` of every point runs the scene with `base_seed = base + k` and
//! one main plus one held-out seed (docs/sweep.md: common random numbers
//! across points, every seed an independent replicate of the point).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::study::sweep::design::{DesignFile, DesignKind, indexed, points};
use crate::study::sweep::error::SweepError;

/// The spec file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: Option<String>,
    scene: String,
    #[serde(default)]
    set: Vec<String>,
    #[serde(default = "default_metric")]
    metric: String,
    #[serde(default)]
    figure_rows: Vec<String>,
    seeds: SeedsFile,
    design: DesignFile,
}

fn default_metric() -> String {
    "heldout_best_ppm".to_owned()
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SeedsFile {
    count: u32,
    base: Option<u64>,
}

/// A resolved sweep: what every shard and the merge must agree on
/// (`spec.json`, and the manifest of every shard).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Format tag, [`Plan::FORMAT`].
    pub format: String,
    /// The sweep's name.
    pub name: String,
    /// The scene file as the spec names it (relative to the spec file).
    pub scene: String,
    /// Overrides applied at every point.
    pub set: Vec<String>,
    /// The design kind.
    pub design: DesignKind,
    /// The swept keys, in spec order.
    pub keys: Vec<String>,
    /// Per key: plotted (and, for random designs, sampled) on a log scale.
    pub log_keys: Vec<bool>,
    /// Per point, per key, the value as TOML text (`None`: the scene's own,
    /// for an `axes` design).
    pub points: Vec<Vec<Option<String>>>,
    /// Seeds per point.
    pub seeds: u32,
    /// The `base_seed` of seed 0 (seed `k` runs with `base + k`).
    pub base_seed: u64,
    /// The figures' metric.
    pub metric: String,
    /// The rows the figures show (empty: every `rows/…` row).
    pub figure_rows: Vec<String>,
    /// FNV-1a 64 of the spec file's bytes followed by the scene file's.
    pub spec_fnv1a64: String,
    /// The batched engine that ran the items (`--engine cpu|gpu`; `None`,
    /// and absent from the files, for `--engine run`). Part of what shards
    /// must agree on: [`crate::io::sweep::shard::merge`] refuses shards of
    /// different engines (or GPU adapters), whose values agree within
    /// 1e-9, not bit for bit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<EngineRecord>,
}

/// The engine that ran a sweep's items, as its files record it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EngineRecord {
    /// `cpu` or `gpu`: the engine actually used (`cpu` where `--engine
    /// gpu` found no adapter with `f64` and fell back).
    pub name: String,
    /// The GPU adapter (name, type, driver) when `name` is `gpu`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapter: Option<String>,
}

impl std::fmt::Display for EngineRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.adapter {
            Some(a) => write!(f, "`{}` on {a}", self.name),
            None => write!(f, "`{}`", self.name),
        }
    }
}

impl Plan {
    /// The format tag of this layout.
    pub const FORMAT: &'static str = "twin-sweep-plan/1";

    /// Items (point × seed) in the sweep.
    pub fn items(&self) -> u64 {
        self.points.len() as u64 * u64::from(self.seeds)
    }

    /// The `--set` overrides of point `p`: the spec's `set`, then the
    /// point's keys; the elements `KEY[i]` of an array key are joined into
    /// one `KEY=[v0, v1, …]` after the plain keys.
    pub fn overrides(&self, p: usize) -> Vec<String> {
        let mut v = self.set.clone();
        let mut arrays: Vec<(&str, Vec<(usize, &str)>)> = Vec::new();
        if let Some(values) = self.points.get(p) {
            for (k, val) in self.keys.iter().zip(values) {
                let Some(val) = val else { continue };
                match indexed(k) {
                    Some((base, i)) => match arrays.iter_mut().find(|(b, _)| *b == base) {
                        Some((_, e)) => e.push((i, val)),
                        None => arrays.push((base, vec![(i, val)])),
                    },
                    None => v.push(format!("{k}={val}")),
                }
            }
        }
        for (base, mut e) in arrays {
            e.sort_by_key(|x| x.0);
            let items: Vec<&str> = e.iter().map(|x| x.1).collect();
            v.push(format!("{base}=[{}]", items.join(", ")));
        }
        v
    }
}

/// A loaded spec: the plan and where its scene file is.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The resolved plan.
    pub plan: Plan,
    /// The scene file's path (the spec's `scene` joined to its folder).
    pub scene_path: PathBuf,
}

/// Read and resolve a spec file. Errors name the file and the key; the
/// scene itself is checked when its points are loaded.
pub fn load(path: &Path) -> Result<Spec, SweepError> {
    let io = |source| SweepError::Io {
        file: path.to_owned(),
        source,
    };
    let src = std::fs::read(path).map_err(io)?;
    let text = String::from_utf8_lossy(&src);
    let f: SpecFile = toml::from_str(&text).map_err(|e| SweepError::Parse {
        file: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    let scene_path = path
        .parent()
        .unwrap_or_else(|| Path::new(""))
        .join(&f.scene);
    let scene_bytes = std::fs::read(&scene_path).map_err(|source| {
        SweepError::spec(
            path,
            "scene",
            format!("cannot read {}: {source}", scene_path.display()),
        )
    })?;
    let scene = crate::scene::load(&scene_path).map_err(SweepError::BaseScene)?;
    if f.seeds.count == 0 || f.seeds.count > 1_000_000 {
        return Err(SweepError::spec(
            path,
            "seeds.count",
            "must be in 1..=1000000",
        ));
    }
    if let Some(o) = f.set.iter().find(|o| !o.contains('=')) {
        return Err(SweepError::spec(
            path,
            "set",
            format!("`{o}` is not KEY=VALUE"),
        ));
    }
    let base_seed = f.seeds.base.unwrap_or(scene.base_seed);
    if base_seed.checked_add(u64::from(f.seeds.count)).is_none() {
        return Err(SweepError::spec(
            path,
            "seeds.base",
            "base + count must fit in 64 bits",
        ));
    }
    let design = points(path, &f.design)?;
    let mut all = src.clone();
    all.extend_from_slice(&scene_bytes);
    let name = f.name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map_or_else(|| "sweep".to_owned(), |s| s.to_string_lossy().into_owned())
    });
    Ok(Spec {
        plan: Plan {
            format: Plan::FORMAT.to_owned(),
            name,
            scene: f.scene,
            set: f.set,
            design: f.design.kind,
            keys: design.keys,
            log_keys: design.log_keys,
            points: design.points,
            seeds: f.seeds.count,
            base_seed,
            metric: f.metric,
            figure_rows: f.figure_rows,
            spec_fnv1a64: crate::study::compare::fnv1a64(&all),
            engine: None,
        },
        scene_path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::sweep::design::{Design, KeyFile};

    fn key(name: &str, lo: f64, hi: f64) -> KeyFile {
        KeyFile {
            name: name.into(),
            values: None,
            lo: Some(lo),
            hi: Some(hi),
            log: false,
            integer: false,
        }
    }

    fn design(key: Vec<KeyFile>) -> DesignFile {
        DesignFile {
            kind: DesignKind::Random,
            n: Some(2),
            seed: 3,
            key,
        }
    }

    /// Array elements join into one override, in index order; gaps are errors.
    #[test]
    fn array_elements_make_one_override() {
        let d = design(vec![
            key("t.l[1]", 2.0, 3.0),
            key("t.l[0]", 0.0, 1.0),
            key("x", 5.0, 6.0),
        ]);
        let Design {
            keys,
            log_keys,
            points: pts,
        } = points(Path::new("s.toml"), &d).expect("valid");
        let plan = Plan {
            format: String::new(),
            name: String::new(),
            scene: String::new(),
            set: vec!["a=1".into()],
            design: DesignKind::Random,
            keys,
            log_keys,
            points: pts.clone(),
            seeds: 1,
            base_seed: 0,
            metric: String::new(),
            figure_rows: Vec::new(),
            spec_fnv1a64: String::new(),
            engine: None,
        };
        let o = plan.overrides(0);
        let p = &pts[0];
        let (e1, e0, x) = (
            p[0].as_deref().expect("set"),
            p[1].as_deref().expect("set"),
            p[2].as_deref().expect("set"),
        );
        assert_eq!(
            o,
            vec![
                "a=1".to_owned(),
                format!("x={x}"),
                format!("t.l=[{e0}, {e1}]")
            ]
        );
        let gap = design(vec![key("t.l[1]", 2.0, 3.0)]);
        let e = points(Path::new("s.toml"), &gap)
            .expect_err("gap")
            .to_string();
        assert!(e.contains("t.l[0] .. t.l[n-1]"), "{e}");
    }
}
