//! `twin check` against the committed baselines (tests/baselines/, made by
//! `tests/baselines/regenerate.sh`; docs/regression.md): the same seeds give
//! the paired test, so unchanged code passes with every per-seed log ratio
//! exactly 0, and an injected fault fails. Plus the exit codes: 0 pass,
//! 1 regression, 2 error (bad baseline named with its file and key).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_twin");

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn twin(args: &[String]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(root())
        .output()
        .expect("the twin binary runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `twin check` of a committed baseline (its scene and overrides as it
/// records them) with `extra` arguments, the report written to `json`.
fn check(baseline: &Path, json: &Path, extra: &[&str]) -> (Output, serde_json::Value) {
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(baseline).expect("baseline readable"))
            .expect("baseline JSON");
    let mut args = vec![
        "check".to_owned(),
        b["scene_file"].as_str().expect("scene_file").to_owned(),
        "--baseline".to_owned(),
        baseline.display().to_string(),
        "--json".to_owned(),
        json.display().to_string(),
    ];
    for o in b["overrides"].as_array().expect("overrides") {
        args.push("--set".to_owned());
        args.push(o.as_str().expect("override").to_owned());
    }
    args.extend(extra.iter().map(|s| (*s).to_owned()));
    let o = twin(&args);
    let report = std::fs::read_to_string(json)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (o, report)
}

fn baselines() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("tests/baselines"))
        .expect("tests/baselines")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    v.sort();
    v
}

#[test]
fn the_code_passes_its_own_baselines_with_zero_differences() {
    let dir = tempfile::tempdir().expect("temp dir");
    let all = baselines();
    let names: Vec<String> = all
        .iter()
        .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .collect();
    for want in ["table1", "calibrate", "stage", "sixaxis"] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} baseline: {names:?}"
        );
    }
    for b in &all {
        // Row keys are unique (a repeated key would pair different rows).
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(b).expect("readable")).expect("JSON");
        let keys: Vec<&str> = v["seeds"]["rows"]
            .as_array()
            .expect("rows")
            .iter()
            .filter_map(|r| r["row"].as_str())
            .collect();
        let unique: std::collections::BTreeSet<&str> = keys.iter().copied().collect();
        assert_eq!(
            unique.len(),
            keys.len(),
            "{}: repeated row keys",
            b.display()
        );
        assert!(keys.iter().all(|k| !k.contains('#')), "{}", b.display());
        let (o, r) = check(b, &dir.path().join("c.json"), &[]);
        assert_eq!(o.status.code(), Some(0), "{}: {}", b.display(), text(&o));
        assert_eq!(r["report"]["design"], "paired", "{}", b.display());
        let rows = r["report"]["rows"].as_array().expect("rows");
        let tested: Vec<_> = rows.iter().filter(|c| c["verdict"] == "pass").collect();
        assert!(
            tested.len() > 50,
            "{}: {} tested",
            b.display(),
            tested.len()
        );
        // Bit-identical per-seed values: every ratio is exactly 1, p = 1.
        for c in tested {
            assert_eq!(c["ratio"].as_f64(), Some(1.0), "{}: {c}", b.display());
            assert_eq!(c["p"].as_f64(), Some(1.0), "{}: {c}", b.display());
        }
    }
}

#[test]
fn an_injected_fault_is_a_regression() {
    let dir = tempfile::tempdir().expect("temp dir");
    let b = root().join("tests/baselines/table1.json");
    let (o, r) = check(
        &b,
        &dir.path().join("c.json"),
        &["--set", "fault.smoother_gain_scale=1.1"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert_eq!(r["failed"], true);
    let rows = r["report"]["rows"].as_array().expect("rows");
    let bad: Vec<_> = rows
        .iter()
        .filter(|c| c["verdict"] == "regression")
        .collect();
    assert!(!bad.is_empty());
    // Only smoother rows (2-state, bias, augmented) can be hurt by the smoother's gain.
    for c in bad {
        assert!(
            c["row"].as_str().is_some_and(|r| r.ends_with("smoother")),
            "{c}"
        );
    }
    assert!(text(&o).contains("REGRESSION"));
}

#[test]
fn baseline_then_check_round_trips_and_bad_baselines_exit_2() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = |n: &str| dir.path().join(n).display().to_string();
    let own = dir.path().join("own.json");
    let o = twin(&[
        "baseline".into(),
        "scenes/paper/table1.toml".into(),
        "--seeds".into(),
        "3".into(),
        "--out".into(),
        own.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&own).expect("written")).expect("JSON");
    assert_eq!(b["format"], "twin-baseline/1");
    assert_eq!(b["twin_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(b["seeds"]["seeds"], 3);
    assert_eq!(b["scene_fnv1a64"].as_str().map(str::len), Some(16));
    // The same seeds: paired, passes.
    let (o, _) = check(&own, &dir.path().join("c.json"), &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // Absent baseline: exit 2, the file named.
    let absent = p("absent.json");
    let o = twin(&[
        "check".into(),
        "scenes/paper/table1.toml".into(),
        "--baseline".into(),
        absent.clone(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains(&absent), "{}", text(&o));
    // A baseline missing a key: exit 2, the file, key and line named.
    let t = std::fs::read_to_string(&own).expect("readable");
    let broken = t.replacen("\"scene_fnv1a64\"", "\"scene_hash\"", 1);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, broken).expect("writable");
    let o = twin(&[
        "check".into(),
        "scenes/paper/table1.toml".into(),
        "--baseline".into(),
        bad.display().to_string(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let e = text(&o);
    assert!(
        e.contains("bad.json") && e.contains("scene_hash") && e.contains("line"),
        "{e}"
    );
    // A baseline of another scene: exit 2.
    let o = twin(&[
        "check".into(),
        "scenes/twin/calibrate.toml".into(),
        "--baseline".into(),
        own.display().to_string(),
        "--seeds".into(),
        "2".into(),
        "--json".into(),
        p("x.json"),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("table1"), "{}", text(&o));
    // Bad arguments (clap): exit 2.
    let o = twin(&[
        "check".into(),
        "scenes/paper/table1.toml".into(),
        "--baseline".into(),
        own.display().to_string(),
        "--alpha".into(),
        "2".into(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

/// The power the issue asks of the suite, measured on the batched Table I
/// baseline (tests/baselines/table1_batched.json, `--engine cpu`, 1000 + 1000
/// seeds; docs/regression.md "Seed counts" has the computation): on fresh
/// seeds (`base_seed` 1 and 2, Welch's test; the held-out seeds evaluated at
/// the baseline's phases, as `twin check --engine cpu` does), the code as it
/// is raises no alarm, and every row's held-out best error grown 1.5× and
/// best error grown 2× (one row and metric at a time, every other series
/// unchanged, Holm over all 144) is flagged. The computation predicts power ≥ 0.99 for the
/// noisiest row (σ of ln|x| 1.22 held-out, 1.69 best), so over the 72 trials
/// at most 3 misses are allowed (P(> 3 misses) ≈ 0.5 % at power 0.99; a
/// power of 0.9 would miss ≈ 7).
#[test]
fn the_batched_baseline_detects_a_1_5x_heldout_and_2x_best_degradation() {
    use twin::study::compare::{Baseline, CompareOptions, Verdict, compare};
    let path = root().join("tests/baselines/table1_batched.json");
    let base: Baseline =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("readable")).expect("baseline");
    assert_eq!(base.engine.as_deref(), Some("cpu"));
    let opts = CompareOptions {
        alpha: 1e-3,
        margin: 1.0,
        two_sided: false,
    };
    let (mut trials, mut missed) = (0usize, Vec::new());
    // TWIN_POWER_SETS=K measures over K fresh seed sets (docs/regression.md).
    let sets: u64 = std::env::var("TWIN_POWER_SETS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    for fresh in 1..=sets {
        let mut overrides = base.overrides.clone();
        overrides.push(format!("base_seed={fresh}"));
        let scene = twin::scene::load_with_overrides(&root().join(&base.scene_file), &overrides)
            .expect("scene");
        let derived = twin::model::derived::Derived::new(&scene).expect("derived");
        let model = twin::study::sweep::item::PointModel { scene, derived };
        let (now, _) = twin::study::sweep::batched::scene_seeds(
            &model,
            base.seeds.seeds,
            twin::sim::batch::Backend::Cpu,
            2,
            Some(&base.seeds),
        )
        .expect("batched run");
        let clean = compare(&base.seeds, &now, &opts);
        assert!(
            !clean.failed(),
            "false alarm on base_seed {fresh}: {clean:?}"
        );
        for (r, row) in now.rows.iter().enumerate() {
            for (metric, factor) in [("heldout_best_ppm", 1.5), ("best_ppm", 2.0)] {
                let mut worse = now.clone();
                let Some(s) = worse.rows[r].series.iter_mut().find(|s| s.metric == metric) else {
                    panic!("{}: no {metric}", row.row);
                };
                for v in s.values.iter_mut().flatten() {
                    *v *= factor;
                }
                let rep = compare(&base.seeds, &worse, &opts);
                trials += 1;
                let c = rep
                    .rows
                    .iter()
                    .find(|c| c.row == row.row && c.metric == metric)
                    .expect("compared");
                if c.verdict != Verdict::Regression {
                    missed.push(format!(
                        "{} {metric} x{factor} (base_seed {fresh}): {:?}, ratio {:.3}, p {:.2e}",
                        row.row, c.verdict, c.ratio, c.p
                    ));
                }
            }
        }
    }
    assert_eq!(trials, 36 * sets as usize);
    // At power 0.99: 0.72 misses expected of 72, P(> 3) ≈ 0.5 %; for more
    // sets 2 % of the trials (P(> 8 of 360) ≈ 1 %).
    let allowed = 3.max((trials as f64 * 0.02).ceil() as usize);
    assert!(
        missed.len() <= allowed,
        "{} of {trials} missed: {missed:?}",
        missed.len()
    );
    eprintln!(
        "power: {} of {trials} degradations flagged; missed {missed:?}",
        trials - missed.len()
    );
}
