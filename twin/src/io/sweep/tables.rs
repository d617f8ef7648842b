//! The sweep's tables: `table.csv` / `table.parquet` (one line per point ×
//! seed × row: its point's key values, the row's case, update and
//! estimator, every metric), `summary.csv` / `summary.json` (mean, standard
//! error and count over seeds per point × row × metric), `spec.json` (the
//! [`Plan`]) and the figures, written under an `INCOMPLETE` mark.
//!
//! Floats in the CSV files are in shortest round-trip form (empty: no
//! value); the Parquet file stores their bits.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use parquet::errors::ParquetError;

use crate::io::output::write_atomic;
use crate::io::parquet::{Compression, TableWriter};
use crate::study::sweep::design::float_text;
use crate::study::sweep::run::ItemResult;
use crate::study::sweep::spec::Plan;
use crate::study::sweep::table::{SummaryLine, Tidy, summarise, tidy};

/// The mark present in an output folder while it is being written.
pub const INCOMPLETE: &str = "INCOMPLETE";

/// A float cell: shortest round-trip text, empty for none.
fn cell(v: Option<f64>) -> String {
    v.map(float_text).unwrap_or_default()
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// `(case, update, estimator)` of a row key: `rows/c/u/e`,
/// `calibration/c/u/e/…`, `six_axis/<axis>/<filter>/u/e` (case = axis).
pub fn row_parts(row: &str) -> (String, String, String) {
    let p: Vec<&str> = row.split('/').collect();
    let get = |i: usize| p.get(i).map_or_else(String::new, |s| (*s).to_owned());
    match p.first() {
        Some(&"six_axis") => (get(1), get(3), get(4)),
        _ => (get(1), get(2), get(3)),
    }
}

/// The value text of key `k` at point `p`.
fn key_value(plan: &Plan, p: usize, k: usize) -> Option<&str> {
    plan.points
        .get(p)
        .and_then(|v| v.get(k))
        .and_then(|v| v.as_deref())
}

/// `table.csv`.
pub fn table_csv(plan: &Plan, t: &Tidy) -> String {
    let mut out = String::from("point,seed,base_seed");
    for k in &plan.keys {
        let _ = write!(out, ",{}", csv_field(k));
    }
    out.push_str(",row,case,update,estimator");
    for m in &t.metrics {
        let _ = write!(out, ",{}", csv_field(m));
    }
    out.push('\n');
    for l in &t.lines {
        let _ = write!(
            out,
            "{},{},{}",
            l.point,
            l.seed,
            plan.base_seed + u64::from(l.seed)
        );
        for k in 0..plan.keys.len() {
            let _ = write!(
                out,
                ",{}",
                csv_field(key_value(plan, l.point, k).unwrap_or(""))
            );
        }
        let (c, u, e) = row_parts(&l.row);
        let _ = write!(
            out,
            ",{},{},{},{}",
            csv_field(&l.row),
            csv_field(&c),
            csv_field(&u),
            csv_field(&e)
        );
        for v in &l.values {
            let _ = write!(out, ",{}", cell(*v));
        }
        out.push('\n');
    }
    out
}

/// Key `k`'s column: Float64 when every value given is a number, else Utf8.
fn key_column(plan: &Plan, t: &Tidy, k: usize) -> (DataType, ArrayRef) {
    let texts: Vec<Option<&str>> = t
        .lines
        .iter()
        .map(|l| key_value(plan, l.point, k))
        .collect();
    let nums: Option<Vec<Option<f64>>> = texts
        .iter()
        .map(|s| s.map_or(Some(None), |s| s.parse::<f64>().ok().map(Some)))
        .collect();
    match nums {
        Some(v) => (DataType::Float64, Arc::new(Float64Array::from(v))),
        None => (DataType::Utf8, Arc::new(StringArray::from(texts))),
    }
}

/// `table.parquet`: the columns of `table.csv`; keys Float64 when numeric.
pub fn table_parquet(plan: &Plan, t: &Tidy) -> Result<Vec<u8>, ParquetError> {
    let mut fields = vec![
        Field::new("point", DataType::UInt64, false),
        Field::new("seed", DataType::UInt32, false),
        Field::new("base_seed", DataType::UInt64, false),
    ];
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from_iter_values(
            t.lines.iter().map(|l| l.point as u64),
        )),
        Arc::new(UInt32Array::from_iter_values(
            t.lines.iter().map(|l| l.seed),
        )),
        Arc::new(UInt64Array::from_iter_values(
            t.lines.iter().map(|l| plan.base_seed + u64::from(l.seed)),
        )),
    ];
    for (k, name) in plan.keys.iter().enumerate() {
        let (ty, col) = key_column(plan, t, k);
        fields.push(Field::new(name, ty, true));
        cols.push(col);
    }
    let parts: Vec<(String, String, String)> = t.lines.iter().map(|l| row_parts(&l.row)).collect();
    fields.push(Field::new("row", DataType::Utf8, false));
    cols.push(Arc::new(StringArray::from_iter_values(
        t.lines.iter().map(|l| l.row.as_str()),
    )));
    for (name, pick) in [("case", 0usize), ("update", 1), ("estimator", 2)] {
        fields.push(Field::new(name, DataType::Utf8, false));
        cols.push(Arc::new(StringArray::from_iter_values(parts.iter().map(
            |p| match pick {
                0 => p.0.as_str(),
                1 => p.1.as_str(),
                _ => p.2.as_str(),
            },
        ))));
    }
    for (j, m) in t.metrics.iter().enumerate() {
        fields.push(Field::new(m, DataType::Float64, true));
        cols.push(Arc::new(Float64Array::from(
            t.lines.iter().map(|l| l.values[j]).collect::<Vec<_>>(),
        )));
    }
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), cols)?;
    let mut w = TableWriter::new(Vec::new(), schema, Compression::Snappy)?;
    w.write(&batch)?;
    w.finish()
}

/// `summary.csv`.
pub fn summary_csv(plan: &Plan, s: &[SummaryLine]) -> String {
    let mut out = String::from("point");
    for k in &plan.keys {
        let _ = write!(out, ",{}", csv_field(k));
    }
    out.push_str(",row,metric,n,mean,se\n");
    for l in s {
        let _ = write!(out, "{}", l.point);
        for k in 0..plan.keys.len() {
            let _ = write!(
                out,
                ",{}",
                csv_field(key_value(plan, l.point, k).unwrap_or(""))
            );
        }
        let _ = writeln!(
            out,
            ",{},{},{},{},{}",
            csv_field(&l.row),
            csv_field(&l.metric),
            l.n,
            cell(l.mean),
            cell(l.se)
        );
    }
    out
}

/// `summary.json`.
/// The batched engines add `engine` (the engine used and its GPU adapter,
/// [`Plan::engine`]); `--engine run` writes none.
pub fn summary_json(plan: &Plan, s: &[SummaryLine]) -> serde_json::Result<String> {
    let mut v = serde_json::json!({
        "format": "twin-sweep-summary/1",
        "name": plan.name,
        "keys": plan.keys,
        "points": plan.points,
        "seeds": plan.seeds,
        "lines": s,
    });
    if let (Some(e), Some(o)) = (&plan.engine, v.as_object_mut()) {
        o.insert("engine".to_owned(), serde_json::to_value(e)?);
    }
    serde_json::to_string_pretty(&v)
}

fn other(e: impl std::error::Error + Send + Sync + 'static) -> std::io::Error {
    std::io::Error::other(e)
}

/// Mark `dir` as being written.
pub fn start_output(dir: &Path, what: &str) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join(INCOMPLETE),
        format!("twin sweep: {what} is being written; this file is removed when it is complete\n"),
    )
}

/// Remove the mark of [`start_output`].
pub fn finish_output(dir: &Path) -> std::io::Result<()> {
    std::fs::remove_file(dir.join(INCOMPLETE))
}

/// Every output of a sweep into `dir` from its item `results` (in item
/// order): the same bytes for the same results, however they were run.
pub fn write_outputs(dir: &Path, plan: &Plan, results: &[ItemResult]) -> std::io::Result<()> {
    start_output(dir, "the sweep's output")?;
    let t = tidy(results);
    let s = summarise(&t);
    let spec = serde_json::to_string_pretty(plan).map_err(other)?;
    write_atomic(&dir.join("spec.json"), spec.as_bytes())?;
    write_atomic(&dir.join("table.csv"), table_csv(plan, &t).as_bytes())?;
    write_atomic(
        &dir.join("table.parquet"),
        &table_parquet(plan, &t).map_err(other)?,
    )?;
    write_atomic(&dir.join("summary.csv"), summary_csv(plan, &s).as_bytes())?;
    write_atomic(
        &dir.join("summary.json"),
        summary_json(plan, &s).map_err(other)?.as_bytes(),
    )?;
    crate::io::sweep::figure::write(dir, plan, &s)?;
    finish_output(dir)
}
