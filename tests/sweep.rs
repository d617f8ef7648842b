//! `twin sweep` end to end (issues 14, 15): the output is the same bytes
//! for any thread count; shards merged give the unsharded run's files byte
//! for byte; a missing, incomplete, corrupt or mismatched shard is listed
//! and the merge exits non-zero; the summary is the mean and standard error
//! of the table's per-seed values (recomputed here from table.csv); bad
//! specs name the file and the key. The batched engines (`--engine
//! cpu|gpu`): the same invariances, the same rows and metrics as `--engine
//! run` with means that agree within their standard errors, named errors
//! for scenes outside the engine, and the GPU equal to the CPU within 1e-9
//! (or the recorded fallback to the CPU).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_twin");
const SPEC: &str = "tests/sweep/small.toml";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn twin(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(root())
        .env_remove("RUST_BACKTRACE")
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

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// Every file of `dir`, sorted, with its bytes.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("output folder")
        .map(|e| {
            let p = e.expect("entry").path();
            let bytes = std::fs::read(&p).expect("readable");
            (p.file_name().expect("name").into(), bytes)
        })
        .collect();
    v.sort();
    v
}

fn sweep(out: &Path, extra: &[&str]) {
    let mut args = vec!["sweep", SPEC, "--out", s(out)];
    args.extend_from_slice(extra);
    let o = twin(&args);
    assert!(o.status.success(), "twin sweep {extra:?}: {}", text(&o));
}

#[test]
fn output_is_identical_for_any_thread_count_and_sharding() {
    let dir = tempfile::tempdir().expect("temp dir");
    let one = dir.path().join("one");
    let two = dir.path().join("two");
    sweep(&one, &["--threads", "1"]);
    sweep(&two, &["--threads", "3"]);
    let f1 = files(&one);
    let names: Vec<String> = f1.iter().map(|f| f.0.display().to_string()).collect();
    for want in [
        "table.csv",
        "table.parquet",
        "summary.csv",
        "summary.json",
        "spec.json",
        "figures.json",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    assert!(!names.iter().any(|n| n == "INCOMPLETE"), "{names:?}");
    assert_eq!(f1, files(&two), "1 vs 3 threads");
    // 4 shards of 12 items, each on its own thread count.
    let mut shards = Vec::new();
    for k in 0..4 {
        let d = dir.path().join(format!("shard{k}"));
        sweep(
            &d,
            &[
                "--shard",
                &format!("{k}/4"),
                "--threads",
                &(1 + k % 2).to_string(),
            ],
        );
        shards.push(d);
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["sweep", "merge"];
    args.extend(shards.iter().map(|p| s(p)));
    args.extend(["--out", s(&merged)]);
    let o = twin(&args);
    assert!(o.status.success(), "merge: {}", text(&o));
    assert_eq!(f1, files(&merged), "merged shards vs the unsharded run");
}

#[test]
fn merge_lists_missing_incomplete_corrupt_and_mismatched_shards() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d: Vec<PathBuf> = (0..4).map(|k| dir.path().join(format!("s{k}"))).collect();
    for (k, p) in d.iter().enumerate().take(3) {
        sweep(p, &["--shard", &format!("{k}/4")]);
    }
    // s1 stopped part way, s2 corrupt, s3 never ran; one folder of another
    // sweep (same spec, another seed count) given too.
    std::fs::write(d[1].join("INCOMPLETE"), "x").expect("write");
    std::fs::write(d[2].join("items.json"), "[{\"item\": 2").expect("write");
    let other = dir.path().join("other");
    let spec = dir.path().join("other.toml");
    let text_spec = std::fs::read_to_string(root().join(SPEC))
        .expect("spec")
        .replace("count = 3", "count = 2")
        .replace("../../scenes", &format!("{}/scenes", root().display()));
    std::fs::write(&spec, text_spec).expect("write");
    let o = twin(&["sweep", s(&spec), "--shard", "3/4", "--out", s(&other)]);
    assert!(o.status.success(), "{}", text(&o));
    let mut args = vec!["sweep", "merge"];
    args.extend(d.iter().map(|p| s(p)));
    let m = dir.path().join("m");
    args.extend([s(&other), "--out", s(&m)]);
    let o = twin(&args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains(&format!("{}: incomplete", d[1].display())),
        "{t}"
    );
    assert!(
        t.contains(&format!("{}: corrupt items.json", d[2].display())),
        "{t}"
    );
    assert!(
        t.contains(&format!("{}: no such folder", d[3].display())),
        "{t}"
    );
    assert!(
        t.contains(&format!("{}: mismatched", other.display())),
        "{t}"
    );
    for k in 1..4 {
        assert!(t.contains(&format!("shard {k}/4: missing")), "{t}");
    }
    assert!(!t.contains("shard 0/4: missing"), "{t}");
    assert!(!m.join("table.csv").exists());
}

/// Sample mean and standard error, written out independently of the crate.
fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let ss: f64 = v.iter().map(|x| (x - m) * (x - m)).sum();
    (m, (ss / (n - 1.0) / n).sqrt())
}

#[test]
fn summary_is_the_tables_mean_and_standard_error() {
    let dir = tempfile::tempdir().expect("temp dir");
    sweep(dir.path(), &[]);
    let table = std::fs::read_to_string(dir.path().join("table.csv")).expect("table");
    let mut lines = table.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).expect("column");
    let (pc, rc, mc) = (col("point"), col("row"), col("best_ppm"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 4 points x 3 seeds x (2 updates x 2 estimators).
    assert_eq!(rows.len(), 4 * 3 * 4);
    let summary = std::fs::read_to_string(dir.path().join("summary.csv")).expect("summary");
    let mut checked = 0;
    for l in summary.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let (point, row, metric) = (f[0], f[3], f[4]);
        if metric != "best_ppm" {
            continue;
        }
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| r[pc] == point && r[rc] == row)
            .map(|r| r[mc].parse().expect("a value"))
            .collect();
        let (m, se) = mean_se(&v);
        let (gm, gse): (f64, f64) = (f[6].parse().expect("mean"), f[7].parse().expect("se"));
        assert_eq!(f[5], "3");
        assert!((gm - m).abs() <= 1e-12 * m.abs(), "{l}: mean {m}");
        assert!((gse - se).abs() <= 1e-9 * se, "{l}: se {se}");
        checked += 1;
    }
    assert_eq!(checked, 16, "4 points x 4 rows");
}

#[test]
fn bad_specs_are_named_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let base = std::fs::read_to_string(root().join(SPEC))
        .expect("spec")
        .replace("../../scenes", &format!("{}/scenes", root().display()));
    let cases = [
        (
            base.replace("values = [10, 50]", "lo = 1.0"),
            "design.key[1].lo",
        ),
        (base.replace("count = 3", "count = 0"), "seeds.count"),
        (
            base.replace("kind = \"grid\"", "kind = \"sobol\""),
            "unknown variant `sobol`",
        ),
        (
            base.replace("timing.ticks_per_sample", "timing.no_such_key"),
            "timing.no_such_key",
        ),
        (
            base.replace("values = [10, 50]", "values = [10, -5]"),
            "timing.ticks_per_sample",
        ),
    ];
    for (i, (spec, want)) in cases.iter().enumerate() {
        let p = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&p, spec).expect("write");
        let o = twin(&["sweep", s(&p), "--out", s(&dir.path().join("o"))]);
        let t = text(&o);
        assert!(!o.status.success(), "case {i} passed: {t}");
        assert!(t.contains(want), "case {i}: `{want}` not in {t}");
        assert!(!t.contains("panicked"), "{t}");
        if i < 3 {
            assert!(
                t.contains(&format!("bad{i}.toml")),
                "case {i} names no file: {t}"
            );
        }
    }
}

/// Seed k of a point is `twin run` of the point's scene with `base_seed =
/// base + k` and one seed, bit for bit: every value of the table equals the
/// one in that run's seeds.json (a second path through the CLI: `--set`
/// overrides, seeds.json, no sweep code).
#[test]
fn a_seed_of_a_point_is_twin_run_of_that_seed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sw = dir.path().join("sw");
    sweep(&sw, &[]);
    let table = std::fs::read_to_string(sw.join("table.csv")).expect("table");
    let mut lines = table.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // Point 3 (samples_per_cycle 40, ticks_per_sample 50), seed 2: base_seed 102.
    let run = dir.path().join("run");
    let o = twin(&[
        "run",
        "scenes/paper/fig4.toml",
        "--no-record",
        "--seeds",
        "1",
        "--out",
        s(&run),
        "--set",
        "metrics.cycles=30",
        "--set",
        "metrics.averaged_cycles=10",
        "--set",
        "thresholds.updates=[\"timing_aware\"]",
        "--set",
        "reference.samples_per_cycle=40",
        "--set",
        "timing.ticks_per_sample=50",
        "--set",
        "base_seed=102",
    ]);
    assert!(o.status.success(), "twin run: {}", text(&o));
    let seeds: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("seeds.json")).expect("seeds.json"))
            .expect("JSON");
    let mut compared = 0;
    for r in seeds["rows"].as_array().expect("rows") {
        let key = r["row"].as_str().expect("row");
        let line = rows
            .iter()
            .find(|l| l[0] == "3" && l[1] == "2" && l[5] == key)
            .unwrap_or_else(|| panic!("no table line for {key}"));
        for series in r["series"].as_array().expect("series") {
            let m = series["metric"].as_str().expect("metric");
            let col = head.iter().position(|h| *h == m).expect("metric column");
            let want = series["values"][0].as_f64();
            // Both files print the shortest round-trip text of the value;
            // the table's text goes through serde_json's float parser too
            // (which, without its float_roundtrip feature, can land 1 ULP
            // off the exact value) so equal values compare equal.
            let got = (!line[col].is_empty())
                .then(|| serde_json::from_str::<f64>(line[col]).expect("float"));
            assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "{key} {m}");
            compared += 1;
        }
    }
    assert!(compared >= 4 * 8, "{compared} values compared");
}

/// table.parquet holds table.csv's columns and values: every float the
/// same bits as the CSV's shortest round-trip text parsed by the standard
/// library (exact), nulls where the CSV is empty, numeric keys as Float64.
#[test]
fn the_parquet_table_is_the_csv_table() {
    use arrow_array::Array;
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float64Type, UInt64Type};
    use arrow_schema::DataType;
    let dir = tempfile::tempdir().expect("temp dir");
    sweep(dir.path(), &[]);
    let csv = std::fs::read_to_string(dir.path().join("table.csv")).expect("csv");
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let f = std::fs::File::open(dir.path().join("table.parquet")).expect("parquet");
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
        .expect("a Parquet file")
        .build()
        .expect("reader");
    let batches: Vec<_> = reader.map(|b| b.expect("batch")).collect();
    let batch = only_batch(&batches);
    let names: Vec<String> = batch
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert_eq!(names, head);
    assert_eq!(batch.num_rows(), rows.len());
    let mut floats = 0;
    for (j, name) in head.iter().enumerate() {
        let col = batch.column(j);
        for (i, r) in rows.iter().enumerate() {
            let cell = r[j];
            match col.data_type() {
                DataType::Float64 => {
                    let a = col.as_primitive::<Float64Type>();
                    if cell.is_empty() {
                        assert!(a.is_null(i), "{name} line {i}: null expected");
                    } else {
                        let want: f64 = cell.parse().expect("float");
                        assert_eq!(a.value(i).to_bits(), want.to_bits(), "{name} line {i}");
                        floats += 1;
                    }
                }
                DataType::UInt64 => {
                    assert_eq!(
                        col.as_primitive::<UInt64Type>().value(i).to_string(),
                        cell,
                        "{name}"
                    );
                }
                DataType::UInt32 => {
                    let a = col.as_primitive::<arrow_array::types::UInt32Type>();
                    assert_eq!(a.value(i).to_string(), cell, "{name}");
                }
                DataType::Utf8 => assert_eq!(col.as_string::<i32>().value(i), cell, "{name}"),
                other => panic!("{name}: unexpected type {other}"),
            }
        }
    }
    assert!(
        matches!(batch.column(3).data_type(), DataType::Float64),
        "a numeric key is Float64"
    );
    assert!(floats > rows.len() * 8, "{floats} floats compared");
}

/// The one batch of a small table (the reader batches 1024 rows).
fn only_batch(b: &[arrow_array::RecordBatch]) -> arrow_array::RecordBatch {
    assert_eq!(b.len(), 1, "a table of fewer than 1024 rows is one batch");
    b[0].clone()
}

/// `twin sweep SPEC --engine E` into `out`, which must succeed; its stderr.
fn sweep_with(spec: &str, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["sweep", spec, "--out", s(out)];
    args.extend_from_slice(extra);
    let o = twin(&args);
    assert!(
        o.status.success(),
        "twin sweep {spec} {extra:?}: {}",
        text(&o)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `spec.json`'s recorded engine: `(name, adapter)`, `None` for `run`.
fn recorded_engine(dir: &Path) -> Option<(String, Option<String>)> {
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("spec.json")).expect("spec.json"))
            .expect("JSON");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    assert_eq!(
        spec["engine"], summary["engine"],
        "spec.json vs summary.json"
    );
    let e = spec.get("engine")?;
    Some((
        e["name"].as_str().expect("engine name").to_owned(),
        e["adapter"].as_str().map(str::to_owned),
    ))
}

/// `summary.csv` as `(point, row, metric) -> (n, mean, se)`.
type SummaryMap = std::collections::BTreeMap<(String, String, String), (u32, f64, f64)>;

fn summary_map(dir: &Path) -> SummaryMap {
    let text = std::fs::read_to_string(dir.join("summary.csv")).expect("summary.csv");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).expect("column");
    let (p, r, m, n, mean, se) = (
        col("point"),
        col("row"),
        col("metric"),
        col("n"),
        col("mean"),
        col("se"),
    );
    let num = |s: &str| {
        if s.is_empty() {
            f64::NAN
        } else {
            s.parse().expect("float")
        }
    };
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[p].to_owned(), f[r].to_owned(), f[m].to_owned()),
                (f[n].parse().expect("n"), num(f[mean]), num(f[se])),
            )
        })
        .collect()
}

/// The batched CPU engine: the same bytes for 1 and 2 threads, and shards
/// (each on its own thread count) merged give the unsharded run's files
/// byte for byte; its files record the engine, and the merge refuses to mix
/// its shards with `--engine run` shards, naming both engines.
#[test]
fn batched_cpu_output_is_identical_for_any_thread_count_and_sharding() {
    let dir = tempfile::tempdir().expect("temp dir");
    let one = dir.path().join("one");
    let two = dir.path().join("two");
    sweep_with(SPEC, &one, &["--engine", "cpu", "--threads", "1"]);
    sweep_with(SPEC, &two, &["--engine", "cpu", "--threads", "2"]);
    let f1 = files(&one);
    assert_eq!(f1, files(&two), "1 vs 2 threads");
    assert_eq!(recorded_engine(&one), Some(("cpu".to_owned(), None)));
    let mut shards = Vec::new();
    for k in 0..3 {
        let d = dir.path().join(format!("shard{k}"));
        let threads = (1 + k % 2).to_string();
        sweep_with(
            SPEC,
            &d,
            &[
                "--engine",
                "cpu",
                "--shard",
                &format!("{k}/3"),
                "--threads",
                &threads,
            ],
        );
        shards.push(d);
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["sweep", "merge"];
    args.extend(shards.iter().map(|p| s(p)));
    args.extend(["--out", s(&merged)]);
    let o = twin(&args);
    assert!(o.status.success(), "merge: {}", text(&o));
    assert_eq!(f1, files(&merged), "merged shards vs the unsharded run");
    // Shard 2 of the per-seed engine instead: refused, the engines named.
    let run2 = dir.path().join("run2");
    sweep_with(SPEC, &run2, &["--shard", "2/3"]);
    let mut args = vec!["sweep", "merge", s(&shards[0]), s(&shards[1]), s(&run2)];
    let bad = dir.path().join("bad");
    args.extend(["--out", s(&bad)]);
    let o = twin(&args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains(&format!("{}: mismatched", run2.display()))
            && t.contains("on engine `run`")
            && t.contains("on engine `cpu`"),
        "{t}"
    );
    assert!(!bad.join("table.csv").exists());
}

/// The batched CPU engine reports the rows and metrics `--engine run`
/// reports (same keys, same names, same counts), and per point, row and
/// metric the two means agree within 4 combined standard errors. The
/// engines differ only in the white noise (Philox, the plant's input noise
/// drawn per period: docs/design.md, "Batched engine"); each seed's
/// periodic disturbance is the same in both. 96 comparisons of 24 seeds.
#[test]
fn batched_cpu_agrees_with_twin_run_within_standard_errors() {
    let spec = "tests/sweep/engines.toml";
    let dir = tempfile::tempdir().expect("temp dir");
    let (run, cpu) = (dir.path().join("run"), dir.path().join("cpu"));
    sweep_with(spec, &run, &[]);
    sweep_with(spec, &cpu, &["--engine", "cpu"]);
    let (r, c) = (summary_map(&run), summary_map(&cpu));
    assert_eq!(
        r.keys().collect::<Vec<_>>(),
        c.keys().collect::<Vec<_>>(),
        "the same (point, row, metric) lines"
    );
    // 2 points x 3 updates x 2 estimators x 8 metrics.
    assert_eq!(r.len(), 96, "{:?}", r.keys().collect::<Vec<_>>());
    let mut worst = (0.0_f64, String::new());
    for (k, &(rn, rm, rse)) in &r {
        let (cn, cm, cse) = c[k];
        assert!(rn >= 20 && cn >= 20, "{k:?}: n {rn} vs {cn}");
        let z = (cm - rm) / rse.hypot(cse);
        assert!(
            z.abs() < 4.0,
            "{k:?}: batched {cm} ± {cse}, twin run {rm} ± {rse}: z = {z}"
        );
        if z.abs() > worst.0 {
            worst = (z.abs(), format!("{k:?}"));
        }
    }
    eprintln!("largest |z| {:.2} at {}", worst.0, worst.1);
}

/// A point outside the batched engine is an error naming the point, the
/// key and why, exits 1, and writes nothing (the output folder is not
/// created); the same for the filters the engine does not run.
#[test]
fn uncovered_scenes_are_named_errors_on_the_batched_engine() {
    let dir = tempfile::tempdir().expect("temp dir");
    let base = std::fs::read_to_string(root().join(SPEC))
        .expect("spec")
        .replace("../../scenes", &format!("{}/scenes", root().display()));
    // Point 1 (of 2) has capacitive thresholds; point 0 is covered.
    let capacitive = base.replace(
        "name = \"timing.ticks_per_sample\"\nvalues = [10, 50]",
        "name = \"thresholds.sensor\"\nvalues = [\"ideal\", \"capacitive\"]",
    );
    let capacitive = capacitive.replace(
        "[[design.key]]\nname = \"reference.samples_per_cycle\"\nvalues = [20, 40]\nlog = true\n",
        "",
    );
    let bias = base.replace(
        "thresholds.updates=[\\\"timing_aware\\\"]\"]",
        "thresholds.updates=[\\\"timing_aware\\\"]\", \"filter.estimate_input_bias=true\"]",
    );
    assert_ne!(bias, base, "the spec's set line");
    for (name, spec, want) in [
        (
            "cap",
            capacitive,
            vec![
                "point 1",
                "engine `cpu`",
                "`thresholds.sensor`",
                "capacitive thresholds",
                "--engine run",
            ],
        ),
        (
            "bias",
            bias,
            vec![
                "point 0",
                "`filter.estimate_input_bias`",
                "input-bias filter",
            ],
        ),
    ] {
        let p = dir.path().join(format!("{name}.toml"));
        std::fs::write(&p, spec).expect("write");
        for shard in [None, Some("1/2")] {
            let out = dir.path().join(format!("{name}-out"));
            let mut args = vec!["sweep", s(&p), "--engine", "cpu", "--out", s(&out)];
            if let Some(k) = shard {
                args.extend(["--shard", k]);
            }
            let o = twin(&args);
            let t = text(&o);
            assert_eq!(o.status.code(), Some(1), "{name} {shard:?}: {t}");
            for w in &want {
                assert!(t.contains(w), "{name} {shard:?}: `{w}` not in {t}");
            }
            assert!(!t.contains("panicked"), "{t}");
            assert!(
                !out.exists(),
                "{name} {shard:?}: {} was written",
                out.display()
            );
        }
    }
}

/// `--engine gpu`: with an adapter that has f64 the tables equal the CPU
/// engine's within 1e-9 relative (every value of table.csv) and the files
/// record `gpu` and the adapter; without one (allowed only when
/// `TWIN_REQUIRE_GPU` is not 1) stderr says why, the sweep runs on the CPU
/// engine and records `cpu`, and its files are the CPU engine's bytes.
#[test]
fn gpu_engine_equals_cpu_engine_or_falls_back_to_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let spec = dir.path().join("gpu.toml");
    let text_spec = std::fs::read_to_string(root().join(SPEC))
        .expect("spec")
        .replace("../../scenes", &format!("{}/scenes", root().display()))
        // The GPU back end runs scenes without thresholds only (its
        // threshold path is wrong on lavapipe: docs/sweep.md).
        .replace(
            "\"metrics.cycles=30\",",
            "\"metrics.cycles=30\", \"thresholds.levels_rad=[]\", \"thresholds.updates=[]\",",
        );
    assert!(text_spec.contains("thresholds.updates=[]"));
    std::fs::write(&spec, text_spec).expect("write");
    let (cpu, gpu) = (dir.path().join("cpu"), dir.path().join("gpu"));
    sweep_with(s(&spec), &cpu, &["--engine", "cpu"]);
    let err = sweep_with(s(&spec), &gpu, &["--engine", "gpu"]);
    let required = std::env::var("TWIN_REQUIRE_GPU").is_ok_and(|v| v == "1");
    match recorded_engine(&gpu) {
        Some((name, Some(adapter))) if name == "gpu" => {
            eprintln!("GPU engine on {adapter}");
            let read = |d: &Path| std::fs::read_to_string(d.join("table.csv")).expect("table");
            let (tc, tg) = (read(&cpu), read(&gpu));
            assert_eq!(tc.lines().count(), tg.lines().count());
            let mut worst = 0.0_f64;
            let mut floats = 0;
            for (lc, lg) in tc.lines().zip(tg.lines()) {
                for (a, b) in lc.split(',').zip(lg.split(',')) {
                    match (a.parse::<f64>(), b.parse::<f64>()) {
                        (Ok(x), Ok(y)) => {
                            let m = x.abs().max(y.abs());
                            let rel = if m == 0.0 { 0.0 } else { (x - y).abs() / m };
                            assert!(rel <= 1e-9, "gpu {y} vs cpu {x} in\n{lg}\n{lc}");
                            worst = worst.max(rel);
                            floats += 1;
                        }
                        _ => assert_eq!(a, b),
                    }
                }
            }
            assert!(floats > 100, "{floats} values compared");
            eprintln!("GPU vs CPU tables: largest relative difference {worst:e}");
        }
        Some((name, None)) if name == "cpu" => {
            assert!(
                !required,
                "TWIN_REQUIRE_GPU=1 but the GPU engine fell back: {err}"
            );
            assert!(
                err.contains("error: --engine gpu:") && err.contains("CPU batched engine instead"),
                "{err}"
            );
            assert_eq!(files(&cpu), files(&gpu), "the fallback is the CPU engine");
        }
        other => panic!("recorded engine {other:?}"),
    }
}
