//! Same scene + seed ⇒ bit-identical output for any thread count (STYLE.md),
//! for every scene in `scenes/`: each runs on reduced seeds with `--threads`
//! 1, 2 and 3 and every file it writes (summary.json, the traces, model.json,
//! profiles) must be byte-identical. The reductions keep every code path of
//! the scene (its cases, update models, estimators, stage plant, held-out
//! seeds) and only shorten it: fewer seeds, and for the rapier stage fewer
//! cycles.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A `twin sweep` spec (its `[design]` table) rather than a scene; it must
/// load as one. Sweeps are checked for thread-count identity in
/// tests/sweep.rs, on a small spec.
fn is_sweep_spec(f: &Path) -> bool {
    let text = std::fs::read_to_string(f).unwrap();
    let spec = text.lines().any(|l| l.trim() == "[design]");
    if spec && let Err(e) = twin::study::sweep::spec::load(f) {
        panic!("{}: not a scene and not a sweep spec: {e}", f.display());
    }
    spec
}

/// Every scene file under `scenes/`, sorted (sweep specs aside).
fn scenes() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in std::fs::read_dir("scenes").unwrap() {
        let dir = dir.unwrap().path();
        if dir.is_dir() {
            for f in std::fs::read_dir(&dir).unwrap() {
                let f = f.unwrap().path();
                if f.extension().is_some_and(|e| e == "toml") && !is_sweep_spec(&f) {
                    out.push(f);
                }
            }
        }
    }
    out.sort();
    out
}

/// The reduced run of a scene: `--seeds` and `--set` arguments.
fn reduced(scene: &Path) -> Vec<String> {
    let name = scene.file_stem().unwrap().to_string_lossy().into_owned();
    let mut args = vec!["--seeds".to_owned(), "1".to_owned()];
    match name.as_str() {
        // The slowest scene (~40 s a run on 2 cores at full length).
        "sixaxis_rapier" => args.extend([
            "--set".into(),
            "metrics.cycles=3".into(),
            "--set".into(),
            "metrics.averaged_cycles=2".into(),
        ]),
        // Cheap: two seeds, so jobs of several seeds meet in one worker.
        "table1" | "fig4" | "table2" | "prototype" | "coupling" => args[1] = "2".into(),
        _ => {}
    }
    args
}

/// Every file under `dir`, by relative path.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn run(scene: &Path, extra: &[String], threads: u32, out: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let o = crate::twin_bin()
        .arg("run")
        .arg(scene)
        .args(extra)
        .args(["--no-record", "--threads", &threads.to_string(), "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} {extra:?} --threads {threads}: {}",
        scene.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    files(out)
}

fn check(scene: &Path, extra: &[String], dir: &Path) {
    let one = run(scene, extra, 1, &dir.join("t1"));
    assert!(
        one.keys().any(|k| k == Path::new("summary.json")),
        "{}: no summary.json",
        scene.display()
    );
    for threads in [2, 3] {
        let other = run(scene, extra, threads, &dir.join(format!("t{threads}")));
        assert_eq!(
            one.keys().collect::<Vec<_>>(),
            other.keys().collect::<Vec<_>>(),
            "{} {extra:?}: --threads {threads} wrote other files",
            scene.display()
        );
        for (path, bytes) in &one {
            assert!(
                &other[path] == bytes,
                "{} {extra:?}: {} differs between --threads 1 and {threads}",
                scene.display(),
                path.display()
            );
        }
    }
}

#[test]
fn every_scene_is_bit_identical_for_one_two_and_three_threads() {
    let all = scenes();
    assert!(all.len() >= 11, "scenes found: {all:?}");
    let tmp = tempfile::tempdir().unwrap();
    for (i, scene) in all.iter().enumerate() {
        check(scene, &reduced(scene), &tmp.path().join(i.to_string()));
    }
    // Paths the scenes leave off: the gain-augmented filter (issue 16).
    let mut extra = reduced(Path::new("table1"));
    extra.extend(["--set".into(), "filter.estimate_analog_gain=true".into()]);
    check(
        Path::new("scenes/paper/table1.toml"),
        &extra,
        &tmp.path().join("augmented"),
    );
}
