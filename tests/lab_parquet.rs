//! Parquet outputs and inputs of `twin estimate` (and `twin run`'s Parquet
//! traces) hold the CSV files' values bit for bit, on an input that spans
//! several chunks of the streamed passes; the chunked smoother and node log
//! equal the in-memory filter and smoother over all nodes; bad Parquet data
//! gets the CSV's errors.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int8Type, UInt32Type, UInt64Type};
use arrow_array::{ArrayRef, Float64Array, Int64Array, RecordBatch, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use twin::io::parquet::{Compression, TableFormat};
use twin::lab::estimate::{CHUNK, EstimateOptions, EstimateReport, estimate_with};

/// Analog rows of the long recording: > 3 chunks of nodes.
const LONG_ROWS: u64 = 200_000;

/// The long synthetic recording, as CSV in `rec/` and as Parquet in `rec_pq/`.
fn long_recording(dir: &Path) -> (PathBuf, PathBuf) {
    let (csv, pq) = (dir.join("rec"), dir.join("rec_pq"));
    let a = twin::lab::synth::write_recording_as(&csv, LONG_ROWS, 11, false).unwrap();
    let b = twin::lab::synth::write_recording_as(&pq, LONG_ROWS, 11, true).unwrap();
    assert_eq!((a.analog_rows, a.event_rows), (b.analog_rows, b.event_rows));
    (csv, pq)
}

fn run(rec: &Path, ext: &str, out: &Path, format: TableFormat) -> EstimateReport {
    estimate_with(
        &rec.join(format!("analog.{ext}")),
        &rec.join(format!("events.{ext}")),
        &rec.join("model.toml"),
        out,
        &EstimateOptions {
            trace: true,
            format,
        },
    )
    .unwrap()
}

/// A column of a Parquet file as text cells the way the CSV writes them
/// (None = empty) and, for floats, bits; the whole file read.
#[derive(Debug, PartialEq)]
enum Col {
    U64(Vec<Option<u64>>),
    I64(Vec<Option<i64>>),
    F64(Vec<Option<u64>>),
    Str(Vec<String>),
}

fn read_parquet(path: &Path) -> (Vec<String>, Vec<Col>) {
    let f = std::fs::File::open(path).unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(f)
        .unwrap()
        .build()
        .unwrap();
    let mut names = Vec::new();
    let mut cols: Vec<Col> = Vec::new();
    for batch in reader {
        let batch = batch.unwrap();
        if cols.is_empty() {
            for f in batch.schema().fields() {
                names.push(f.name().clone());
                cols.push(match f.data_type() {
                    DataType::UInt64 | DataType::UInt32 => Col::U64(Vec::new()),
                    DataType::Int8 => Col::I64(Vec::new()),
                    DataType::Float64 => Col::F64(Vec::new()),
                    DataType::Utf8 => Col::Str(Vec::new()),
                    t => panic!("unexpected type {t}"),
                });
            }
        }
        for (a, c) in batch.columns().iter().zip(&mut cols) {
            let valid = |i: usize| a.is_valid(i);
            let n = a.len();
            match c {
                Col::U64(v) => match a.data_type() {
                    DataType::UInt64 => {
                        let p = a.as_primitive::<UInt64Type>();
                        v.extend((0..n).map(|i| valid(i).then(|| p.value(i))));
                    }
                    _ => {
                        let p = a.as_primitive::<UInt32Type>();
                        v.extend((0..n).map(|i| valid(i).then(|| u64::from(p.value(i)))));
                    }
                },
                Col::I64(v) => {
                    let p = a.as_primitive::<Int8Type>();
                    v.extend((0..n).map(|i| valid(i).then(|| i64::from(p.value(i)))));
                }
                Col::F64(v) => {
                    let p = a.as_primitive::<Float64Type>();
                    v.extend((0..n).map(|i| valid(i).then(|| p.value(i).to_bits())));
                }
                Col::Str(v) => {
                    let s = a.as_string::<i32>();
                    v.extend((0..n).map(|i| s.value(i).to_owned()));
                }
            }
        }
    }
    (names, cols)
}

/// A CSV file parsed with the Parquet file's column types (floats as bits).
fn read_csv_like(path: &Path, like: &[Col]) -> (Vec<String>, Vec<Col>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    let mut cols: Vec<Col> = like
        .iter()
        .map(|c| match c {
            Col::U64(_) => Col::U64(Vec::new()),
            Col::I64(_) => Col::I64(Vec::new()),
            Col::F64(_) => Col::F64(Vec::new()),
            Col::Str(_) => Col::Str(Vec::new()),
        })
        .collect();
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), cols.len(), "{line}");
        for (f, c) in fields.iter().zip(&mut cols) {
            let empty = f.is_empty();
            match c {
                Col::U64(v) => v.push((!empty).then(|| f.parse().unwrap())),
                Col::I64(v) => v.push((!empty).then(|| f.parse().unwrap())),
                Col::F64(v) => v.push((!empty).then(|| f.parse::<f64>().unwrap().to_bits())),
                Col::Str(v) => v.push((*f).to_owned()),
            }
        }
    }
    (names, cols)
}

/// `csv` and `parquet` hold the same table: names, types, every value's bits.
fn assert_same_table(csv: &Path, parquet: &Path) -> usize {
    let (pn, pc) = read_parquet(parquet);
    let (cn, cc) = read_csv_like(csv, &pc);
    assert_eq!(pn, cn, "{}: column names", parquet.display());
    for ((name, a), b) in pn.iter().zip(&pc).zip(&cc) {
        assert!(a == b, "{}: column {name} differs", parquet.display());
    }
    match &pc[0] {
        Col::U64(v) => v.len(),
        _ => panic!("tick is the first column"),
    }
}

/// The recording's statistics of `summary.json`, without the file names.
fn recording_stats(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let r = v["recording"].as_object_mut().unwrap();
    for k in ["analog", "events", "model", "outputs", "trace_csv"] {
        r.remove(k);
    }
    v["recording"].take()
}

#[test]
fn parquet_outputs_and_inputs_equal_csv_bit_for_bit_over_several_chunks() {
    let tmp = tempfile::tempdir().unwrap();
    let (rec, rec_pq) = long_recording(tmp.path());
    let out = |n: &str| tmp.path().join(n);
    let csv_csv = run(&rec, "csv", &out("csv_csv"), TableFormat::Csv);
    assert!(
        csv_csv.nodes > 3 * CHUNK as u64,
        "{} nodes: the passes must span several chunks",
        csv_csv.nodes
    );
    let snappy = TableFormat::Parquet(Compression::Snappy);
    let zstd = TableFormat::Parquet(Compression::Zstd(3));
    let none = TableFormat::Parquet(Compression::None);
    let runs = [
        ("csv_pq", run(&rec, "csv", &out("csv_pq"), snappy)),
        ("pq_pq", run(&rec_pq, "parquet", &out("pq_pq"), zstd)),
        (
            "pq_pq_none",
            run(&rec_pq, "parquet", &out("pq_pq_none"), none),
        ),
    ];
    for (name, r) in &runs {
        assert_eq!(
            (r.analog_rows, r.event_rows, r.nodes),
            (csv_csv.analog_rows, csv_csv.event_rows, csv_csv.nodes),
            "{name}"
        );
        let d = out(name);
        let traced = assert_same_table(&out("csv_csv").join("trace.csv"), &d.join("trace.parquet"));
        assert_eq!(traced as u64, csv_csv.nodes, "{name}: a trace row per node");
        let rated = assert_same_table(&out("csv_csv").join("rates.csv"), &d.join("rates.parquet"));
        assert_eq!(rated as u64, LONG_ROWS - 1, "{name}: a rate row per sample");
        assert_eq!(
            recording_stats(&d),
            recording_stats(&out("csv_csv")),
            "{name}"
        );
        assert!(!d.join("trace.csv").exists() && !d.join("rates.csv").exists());
    }
    // Parquet inputs, CSV outputs: the very bytes of the CSV run.
    run(&rec_pq, "parquet", &out("pq_csv"), TableFormat::Csv);
    for f in ["trace.csv", "rates.csv"] {
        assert!(
            std::fs::read(out("pq_csv").join(f)).unwrap()
                == std::fs::read(out("csv_csv").join(f)).unwrap(),
            "{f}: Parquet inputs give the CSV inputs' outputs"
        );
    }
    // A CSV run into a folder with Parquet outputs removes them (stale).
    run(&rec, "csv", &out("csv_pq"), TableFormat::Csv);
    assert!(!out("csv_pq").join("trace.parquet").exists());
    assert!(!out("csv_pq").join("rates.parquet").exists());
}

/// Columns of a CSV by name, as text.
fn csv_columns(path: &Path, names: &[&str]) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| header.iter().position(|h| h == n).unwrap())
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            idx.iter().map(|&i| f[i].to_owned()).collect()
        })
        .collect()
}

/// The streamed estimate (node log on disk, priors recomputed from it, the
/// smoother run backwards chunk by chunk, the outputs formatted chunk by
/// chunk on several threads) equals the filter run over the whole
/// recording in memory and `rts_smooth` over all its nodes, bit for bit, on
/// more than three chunks.
#[test]
fn chunked_csv_path_equals_the_in_memory_filter_and_smoother() {
    use nalgebra::SVector;
    use twin_estimation::{Node, ThresholdEvent, ThresholdKalman};
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    twin::lab::synth::write_recording(&rec, LONG_ROWS, 5).unwrap();
    let out = tmp.path().join("out");
    let r = run(&rec, "csv", &out, TableFormat::Csv);
    assert!(r.nodes > 3 * CHUNK as u64, "{} nodes", r.nodes);

    // In memory: read every row, filter, smooth the whole run.
    let m = twin::lab::formats::load_model(&rec.join("model.toml")).unwrap();
    let mut analog =
        twin::lab::formats::AnalogReader::open(&rec.join("analog.csv"), m.time).unwrap();
    let mut events = twin::lab::formats::EventReader::open(
        &rec.join("events.csv"),
        m.time,
        m.model.thresholds.levels_rad.clone(),
    )
    .unwrap();
    let first = analog.next_row().unwrap().unwrap();
    let mut filter = ThresholdKalman::new(m.config.clone(), m.initial, first.tick).unwrap();
    let mut pending = events.next_row().unwrap();
    let (mut nodes, mut inputs): (Vec<Node<2>>, Vec<f64>) = (Vec::new(), Vec::new());
    let mut u_prev = first.u_v;
    while let Some(row) = analog.next_row().unwrap() {
        let mut batch = Vec::new();
        while let Some(e) = pending
            && e.tick <= row.tick
        {
            batch.push(ThresholdEvent {
                tick: e.tick,
                sensor: e.sensor,
                level: e.level_rad,
                direction: e.direction,
            });
            pending = events.next_row().unwrap();
        }
        let before = nodes.len();
        filter
            .step_interval(
                &SVector::<f64, 1>::new(u_prev),
                &batch,
                row.y_rad,
                row.tick,
                &mut nodes,
            )
            .unwrap();
        inputs.resize(nodes.len(), u_prev);
        assert!(nodes.len() > before);
        u_prev = row.u_v;
    }
    let smoothed = twin_estimation::smoother::rts_smooth(&nodes, filter.cache()).unwrap();
    assert_eq!(nodes.len() as u64, r.nodes);

    let names = [
        "tick",
        "x_prior",
        "v_prior",
        "x_est",
        "v_est",
        "x_smooth",
        "v_smooth",
        "p11",
        "p12",
        "p22",
        "s11",
        "s12",
        "s22",
        "innovation",
        "innovation_var",
        "u",
        "y",
    ];
    let rows = csv_columns(&out.join("trace.csv"), &names);
    assert_eq!(rows.len(), nodes.len());
    for (k, ((row, n), s)) in rows.iter().zip(&nodes).zip(&smoothed).enumerate() {
        let want = [
            n.prior.x[0],
            n.prior.x[1],
            n.posterior.x[0],
            n.posterior.x[1],
            s.x[0],
            s.x[1],
            n.posterior.p[(0, 0)],
            n.posterior.p[(0, 1)],
            n.posterior.p[(1, 1)],
            s.p[(0, 0)],
            s.p[(0, 1)],
            s.p[(1, 1)],
            n.innovation.residual,
            n.innovation.variance,
            inputs[k],
            n.y,
        ];
        assert_eq!(row[0], n.tick.to_string(), "node {k}: tick");
        for (j, (text, w)) in row[1..].iter().zip(want).enumerate() {
            let got: f64 = text.parse().unwrap();
            assert_eq!(
                got.to_bits(),
                w.to_bits(),
                "node {k} (chunk {}), column {}: streamed {got} vs in memory {w}",
                k / CHUNK,
                names[j + 1]
            );
        }
    }
}

/// `twin run --trace-format parquet` writes the CSV traces' values.
#[test]
fn run_traces_as_parquet_equal_the_csv_traces() {
    let scene = twin::scene::load_with_overrides(
        Path::new("scenes/paper/table1.toml"),
        &[
            "metrics.cycles=30".to_owned(),
            "metrics.averaged_cycles=10".to_owned(),
        ],
    )
    .unwrap();
    let d = twin::model::derived::Derived::new(&scene).unwrap();
    let result = twin::study::experiment::run_scene(
        &scene,
        &twin::study::runner::RunOptions {
            threads: 2,
            seeds: Some(1),
            record_seed: None,
        },
    )
    .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("csv"), tmp.path().join("pq"));
    twin::io::output::write_all(&a, &scene, &d, &result).unwrap();
    let pq = TableFormat::Parquet(Compression::Zstd(1));
    twin::io::output::write_all_with(&b, &scene, &d, &result, pq).unwrap();
    let mut compared = 0;
    for case in &scene.cases {
        for entry in std::fs::read_dir(a.join(&case.id)).unwrap() {
            let name = entry.unwrap().file_name().into_string().unwrap();
            if let Some(stem) = name
                .strip_prefix("trace")
                .and_then(|n| n.strip_suffix(".csv"))
            {
                let p = b.join(&case.id).join(format!("trace{stem}.parquet"));
                let rows = assert_same_table(&a.join(&case.id).join(&name), &p);
                assert!(rows > 100, "{}: {rows} rows", p.display());
                assert!(!b.join(&case.id).join(&name).exists());
                compared += 1;
            }
        }
    }
    assert!(compared >= 4, "{compared} traces compared");
}

/// A Parquet file with these columns (None = null).
fn write_parquet(path: &Path, columns: Vec<(&str, ArrayRef)>) {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(n, a)| Field::new(*n, a.data_type().clone(), true))
        .collect();
    let batch = RecordBatch::try_new(
        Arc::new(Schema::new(fields)),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .unwrap();
    let mut w =
        ArrowWriter::try_new(std::fs::File::create(path).unwrap(), batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
}

const MODEL: &str = "natural_freq_hz = 1200.0\ndamping_ratio = 0.05\ngain_rad_per_v = 0.01\n\
sample_period_s = 1e-4\nticks_per_sample = 50\nanalog_noise_std_rad = 1e-4\n\
input_noise_psd_v2_s = 1e-6\nupdate = \"perfect\"\n\n[thresholds]\nlevels_rad = [0.0035, 0.0113]\n\n\
[initial]\nstate = [0.0, 0.0]\ncovariance = [[1e-6, 0.0], [0.0, 1e-2]]\n";

/// Analog rows `(tick, y, u)` as CSV text and as a Parquet file.
struct Analog {
    tick: Vec<i64>,
    y: Vec<Option<f64>>,
    u: Vec<f64>,
}

fn good_analog() -> Analog {
    Analog {
        tick: vec![0, 50, 100, 150],
        y: vec![Some(0.0), Some(0.001), Some(0.004), Some(0.008)],
        u: vec![0.5; 4],
    }
}

impl Analog {
    fn csv(&self) -> String {
        let mut s = String::from("tick,y_rad,u_v\n");
        for i in 0..self.tick.len() {
            let y = self.y[i].map(|v| v.to_string()).unwrap_or_default();
            s += &format!("{},{y},{}\n", self.tick[i], self.u[i]);
        }
        s
    }
    fn parquet(&self, path: &Path) {
        write_parquet(
            path,
            vec![
                ("tick", Arc::new(Int64Array::from(self.tick.clone()))),
                ("y_rad", Arc::new(Float64Array::from(self.y.clone()))),
                ("u_v", Arc::new(Float64Array::from(self.u.clone()))),
            ],
        );
    }
}

/// The error of `twin estimate` on the analog data as CSV and as Parquet
/// (the same events, CSV), and that nothing was written.
fn errors_of(a: &Analog) -> (String, String) {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path();
    std::fs::write(p.join("model.toml"), MODEL).unwrap();
    std::fs::write(
        p.join("events.csv"),
        "tick,sensor,level_rad,direction\n97,0,0.0035,1\n",
    )
    .unwrap();
    std::fs::write(p.join("analog.csv"), a.csv()).unwrap();
    a.parquet(&p.join("analog.parquet"));
    let err = |name: &str, out: &str| {
        let o = p.join(out);
        let e = twin::lab::estimate::estimate(
            &p.join(name),
            &p.join("events.csv"),
            &p.join("model.toml"),
            &o,
        )
        .unwrap_err()
        .to_string();
        let left: Vec<_> = std::fs::read_dir(&o)
            .map(|d| d.map(|e| e.unwrap().file_name()).collect())
            .unwrap_or_default();
        assert!(
            left.is_empty(),
            "{name}: nothing is written, found {left:?}"
        );
        e.replace(&p.display().to_string(), "DIR")
    };
    (
        err("analog.csv", "out_csv"),
        err("analog.parquet", "out_pq"),
    )
}

/// The CSV error with its line number turned into the Parquet row number
/// (the header is line 1 of a CSV; rows of a Parquet file count from 1) and
/// the extension changed.
fn as_parquet_error(csv: &str) -> String {
    let rest = csv.strip_prefix("DIR/analog.csv:").unwrap();
    let (line, tail) = rest.split_once(':').unwrap();
    let row = line.parse::<u64>().unwrap() - 1;
    format!("DIR/analog.parquet:{row}:{tail}")
}

/// A change to the good analog rows.
type Change = Box<dyn Fn(&mut Analog)>;
/// Named columns of a Parquet file.
type Columns = Vec<(&'static str, ArrayRef)>;

#[test]
fn bad_parquet_inputs_get_the_csv_errors_naming_file_row_and_column() {
    let cases: Vec<(&str, Change, &str)> = vec![
        (
            "nan",
            Box::new(|a| a.y[2] = Some(f64::NAN)),
            "column 2 `y_rad`: must be a finite number",
        ),
        (
            "inf",
            Box::new(|a| a.u[1] = f64::INFINITY),
            "column 3 `u_v`: must be a finite number",
        ),
        (
            "negative tick",
            Box::new(|a| a.tick[0] = -5),
            "column 1 `tick`: must be a non-negative integer tick",
        ),
        (
            "backwards",
            Box::new(|a| a.tick[2] = 40),
            "time must be strictly increasing",
        ),
        (
            "standing",
            Box::new(|a| a.tick[3] = 100),
            "time must be strictly increasing",
        ),
    ];
    for (what, change, expect) in &cases {
        let mut a = good_analog();
        change(&mut a);
        let (csv, pq) = errors_of(&a);
        assert!(csv.contains(expect), "{what}: CSV error `{csv}`");
        assert_eq!(
            pq,
            as_parquet_error(&csv),
            "{what}: the Parquet error is the CSV's"
        );
    }
    // A null is refused as an empty CSV field is.
    let mut a = good_analog();
    a.y[1] = None;
    let (csv, pq) = errors_of(&a);
    assert!(
        csv.contains("DIR/analog.csv:3: column 2 `y_rad`: must be a number (got ``)"),
        "{csv}"
    );
    assert!(
        pq.contains("DIR/analog.parquet:2: column 2 `y_rad`: must be a number (got `null`)"),
        "{pq}"
    );

    // Schema errors: a missing column, a wrong type.
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path();
    std::fs::write(p.join("model.toml"), MODEL).unwrap();
    std::fs::write(p.join("events.csv"), "tick,sensor,level_rad,direction\n").unwrap();
    let ticks: ArrayRef = Arc::new(UInt64Array::from(vec![0u64, 50]));
    let ys: ArrayRef = Arc::new(Float64Array::from(vec![0.0, 1e-3]));
    let bad: Vec<(&str, Columns, &str)> = vec![
        (
            "missing",
            vec![("tick", ticks.clone()), ("y_rad", ys.clone())],
            "analog.parquet:1: header `tick,y_rad`: expected the columns `tick,y_rad,u_v` or `time_s,y_rad,u_v`",
        ),
        (
            "float tick",
            vec![
                ("tick", ys.clone()),
                ("y_rad", ys.clone()),
                ("u_v", ys.clone()),
            ],
            "analog.parquet: column 1 `tick`: type Float64: expected an integer type",
        ),
        (
            "string y",
            vec![
                ("tick", ticks.clone()),
                (
                    "y_rad",
                    Arc::new(arrow_array::StringArray::from(vec!["0", "1"])),
                ),
                ("u_v", ys.clone()),
            ],
            "analog.parquet: column 2 `y_rad`: type Utf8: expected Float64",
        ),
    ];
    for (what, cols, expect) in bad {
        write_parquet(&p.join("analog.parquet"), cols);
        let e = twin::lab::estimate::estimate(
            &p.join("analog.parquet"),
            &p.join("events.csv"),
            &p.join("model.toml"),
            &p.join("out"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(expect), "{what}: `{e}`");
    }
}

#[test]
fn bad_parquet_events_name_row_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path();
    std::fs::write(p.join("model.toml"), MODEL).unwrap();
    good_analog().parquet(&p.join("analog.parquet"));
    let events = |sensor: i64, direction: i64, level: f64| -> Vec<(&'static str, ArrayRef)> {
        vec![
            ("tick", Arc::new(Int64Array::from(vec![60, 97]))),
            ("sensor", Arc::new(Int64Array::from(vec![0, sensor]))),
            (
                "level_rad",
                Arc::new(Float64Array::from(vec![0.0035, level])),
            ),
            ("direction", Arc::new(Int64Array::from(vec![1, direction]))),
        ]
    };
    let cases = [
        (events(0, 1, 0.0035), None),
        (
            events(7, 1, 0.0035),
            Some("events.parquet:2: column 2 `sensor`: unknown sensor id 7"),
        ),
        (
            events(0, 2, 0.0035),
            Some(
                "events.parquet:2: column 4 `direction`: must be 1 (rising) or -1 (falling) (got `2`)",
            ),
        ),
        (
            events(-1, 1, 0.0035),
            Some(
                "events.parquet:2: column 2 `sensor`: must be a non-negative integer sensor id (got `-1`)",
            ),
        ),
        (
            events(1, 1, 0.0035),
            Some(
                "events.parquet:2: column 3 `level_rad`: must equal the model's level 0.0113 rad of sensor 1",
            ),
        ),
    ];
    for (cols, expect) in cases {
        write_parquet(&p.join("events.parquet"), cols);
        let r = twin::lab::estimate::estimate(
            &p.join("analog.parquet"),
            &p.join("events.parquet"),
            &p.join("model.toml"),
            &p.join("out"),
        );
        match expect {
            None => assert_eq!(r.unwrap().event_rows, 2),
            Some(e) => {
                let got = r.unwrap_err().to_string();
                assert!(got.contains(e), "`{got}` should contain `{e}`");
            }
        }
    }
}

#[test]
fn compression_names_parse_and_refuse() {
    for (s, c) in [
        ("none", Compression::None),
        ("snappy", Compression::Snappy),
        ("zstd", Compression::Zstd(1)),
        ("zstd-9", Compression::Zstd(9)),
    ] {
        assert_eq!(s.parse::<Compression>().unwrap(), c);
        assert_eq!(c.to_string(), s);
    }
    for bad in ["zstd-0", "zstd-23", "gzip", "zstd-x", ""] {
        let e = bad.parse::<Compression>().unwrap_err();
        assert!(e.contains("allowed none, snappy, zstd"), "{bad}: {e}");
    }
}
