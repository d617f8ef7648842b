//! Parquet tables: the trace (`twin run`'s `<case>/trace*.parquet` and `twin
//! estimate`'s `trace.parquet`) and `twin estimate`'s `rates.parquet`, the
//! same columns as the CSV files ([`crate::io::trace::TRACE_HEADER`]), the
//! same values bit for bit (the CSV prints each float in shortest round-trip
//! form, the Parquet file stores its bits; tests/lab.rs compares the two).
//!
//! Column types: `tick` UInt64; `kind` Utf8 (`sample`, `event`); `sensor`
//! UInt32 and `direction` Int8, null on samples (empty in the CSV); `x_true`,
//! `v_true` Float64, null without a truth (a recording; empty in the CSV);
//! every other column Float64. Each field carries its unit as field
//! metadata `unit` (as in docs/outputs.md). Rows are grouped by
//! [`ROW_GROUP_ROWS`]; floats are written PLAIN (they are noise-like: a
//! dictionary would not pay), `tick` delta-encoded, the small columns with a
//! dictionary; min/max statistics per row group for `tick` and `time_s`.

use std::collections::HashMap;
use std::io::Write;
use std::sync::Arc;

use arrow_array::{
    ArrayRef, Float64Array, Int8Array, RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression as Codec, Encoding, ZstdLevel};
use parquet::errors::ParquetError;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;

use crate::io::trace::TraceLine;

/// Rows per Parquet row group (bounds the writer's memory: one row group of
/// encoded pages, ≈ 24 MB for the trace).
pub const ROW_GROUP_ROWS: usize = 1 << 17;

/// Compression of a Parquet output (CLI `--compression`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Uncompressed pages.
    None,
    /// Snappy (the default: fast, read by every Parquet reader).
    #[default]
    Snappy,
    /// Zstandard at a level in 1..=22.
    Zstd(i32),
}

impl Compression {
    /// The allowed spellings, for error messages.
    pub const ALLOWED: &'static str = "none, snappy, zstd (level 1) or zstd-N with N in 1..=22";

    fn codec(self) -> Result<Codec, ParquetError> {
        Ok(match self {
            Self::None => Codec::UNCOMPRESSED,
            Self::Snappy => Codec::SNAPPY,
            Self::Zstd(level) => Codec::ZSTD(ZstdLevel::try_new(level)?),
        })
    }
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("unknown compression `{s}`: allowed {}", Self::ALLOWED);
        match s {
            "none" => Ok(Self::None),
            "snappy" => Ok(Self::Snappy),
            "zstd" => Ok(Self::Zstd(1)),
            _ => {
                let level: i32 = s
                    .strip_prefix("zstd-")
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(bad)?;
                if (1..=22).contains(&level) {
                    Ok(Self::Zstd(level))
                } else {
                    Err(bad())
                }
            }
        }
    }
}

impl std::fmt::Display for Compression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::None => f.write_str("none"),
            Self::Snappy => f.write_str("snappy"),
            Self::Zstd(1) => f.write_str("zstd"),
            Self::Zstd(l) => write!(f, "zstd-{l}"),
        }
    }
}

/// The file format of the large tables (trace, rates): CLI `--format` of
/// `twin estimate`, `--trace-format` of `twin run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TableFormat {
    /// CSV, floats in shortest round-trip form (the default).
    #[default]
    Csv,
    /// Parquet with this compression.
    Parquet(Compression),
}

impl TableFormat {
    /// The file extension (`csv`, `parquet`).
    pub fn extension(self) -> &'static str {
        match self {
            Self::Csv => "csv",
            Self::Parquet(_) => "parquet",
        }
    }
}

fn field(name: &str, ty: DataType, nullable: bool, unit: &str) -> Field {
    let f = Field::new(name, ty, nullable);
    if unit.is_empty() {
        f
    } else {
        f.with_metadata(HashMap::from([("unit".to_owned(), unit.to_owned())]))
    }
}

/// The float columns of the trace after `y, x_true, v_true`, with units.
const TRACE_FLOATS: [(&str, &str); 15] = [
    ("x_prior", "rad"),
    ("v_prior", "rad/s"),
    ("x_est", "rad"),
    ("v_est", "rad/s"),
    ("x_smooth", "rad"),
    ("v_smooth", "rad/s"),
    ("p11", "rad^2"),
    ("p12", "rad^2/s"),
    ("p22", "rad^2/s^2"),
    ("s11", "rad^2"),
    ("s12", "rad^2/s"),
    ("s22", "rad^2/s^2"),
    ("innovation", "rad"),
    ("innovation_var", "rad^2"),
    ("u", "V"),
];

/// The trace's schema (the columns of [`crate::io::trace::TRACE_HEADER`]).
pub fn trace_schema() -> SchemaRef {
    let mut fields = vec![
        field("tick", DataType::UInt64, false, "tick"),
        field("time_s", DataType::Float64, false, "s"),
        field("kind", DataType::Utf8, false, ""),
        field("sensor", DataType::UInt32, true, ""),
        field("direction", DataType::Int8, true, ""),
        field("y", DataType::Float64, false, "rad"),
        field("x_true", DataType::Float64, true, "rad"),
        field("v_true", DataType::Float64, true, "rad/s"),
    ];
    for (name, unit) in TRACE_FLOATS {
        fields.push(field(name, DataType::Float64, false, unit));
    }
    Arc::new(Schema::new(fields))
}

/// The rates' schema (the columns of `twin estimate`'s `rates.csv`).
pub fn rates_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        field("tick", DataType::UInt64, false, "tick"),
        field("time_s", DataType::Float64, false, "s"),
        field("rate_filter_rad_s", DataType::Float64, false, "rad/s"),
        field("rate_filter_std_rad_s", DataType::Float64, false, "rad/s"),
        field("rate_smooth_rad_s", DataType::Float64, false, "rad/s"),
        field("rate_smooth_std_rad_s", DataType::Float64, false, "rad/s"),
    ]))
}

/// Trace rows gathered column by column, turned into a [`RecordBatch`] by
/// [`TraceColumns::take_batch`]. The values are those
/// [`crate::io::trace::push_trace_row`] prints, computed by the same
/// expressions (`time_s = tick · T_t`).
#[derive(Debug, Clone, Default)]
pub struct TraceColumns {
    tick: Vec<u64>,
    time_s: Vec<f64>,
    /// Whether the node is an event (else a sample: `sensor`, `direction` null).
    is_event: Vec<bool>,
    sensor: Vec<u32>,
    direction: Vec<i8>,
    y: Vec<f64>,
    /// Whether the row has a truth (else `x_true`, `v_true` null).
    has_truth: Vec<bool>,
    x_true: Vec<f64>,
    v_true: Vec<f64>,
    floats: [Vec<f64>; 15],
}

/// `values` with the nulls where `valid` is false (none if all are valid;
/// an all-null array takes no value buffer).
fn nullable<T: arrow_array::ArrowPrimitiveType>(
    values: Vec<T::Native>,
    valid: Vec<bool>,
) -> Result<arrow_array::PrimitiveArray<T>, ParquetError> {
    let nulls = (!valid.iter().all(|&v| v)).then(|| arrow_buffer::NullBuffer::from(valid));
    Ok(arrow_array::PrimitiveArray::try_new(values.into(), nulls)?)
}

impl TraceColumns {
    /// Rows held.
    pub fn len(&self) -> usize {
        self.tick.len()
    }

    /// No rows held.
    pub fn is_empty(&self) -> bool {
        self.tick.is_empty()
    }

    /// Make room for `n` more rows.
    pub fn reserve(&mut self, n: usize) {
        self.tick.reserve(n);
        self.time_s.reserve(n);
        self.is_event.reserve(n);
        self.sensor.reserve(n);
        self.direction.reserve(n);
        self.y.reserve(n);
        self.has_truth.reserve(n);
        self.x_true.reserve(n);
        self.v_true.reserve(n);
        for c in &mut self.floats {
            c.reserve(n);
        }
    }

    /// Append one row; `tick_s` is `T_t` [s].
    pub fn push(&mut self, row: &TraceLine<'_>, tick_s: f64) {
        let n = row.node;
        let s = row.smoothed;
        self.tick.push(n.tick);
        self.time_s.push(n.tick as f64 * tick_s);
        let (is_event, sensor, direction) = match n.kind {
            twin_estimation::NodeKind::Sample => (false, 0, 0),
            twin_estimation::NodeKind::Event { sensor, direction } => (true, sensor, direction),
        };
        self.is_event.push(is_event);
        self.sensor.push(sensor);
        self.direction.push(direction);
        self.y.push(n.y);
        let [x, v] = row.truth.unwrap_or([0.0; 2]);
        self.has_truth.push(row.truth.is_some());
        self.x_true.push(x);
        self.v_true.push(v);
        let values = [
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
            row.input_v,
        ];
        for (c, v) in self.floats.iter_mut().zip(values) {
            c.push(v);
        }
    }

    /// The rows held as a batch of [`trace_schema`]; leaves `self` empty.
    pub fn take_batch(&mut self) -> Result<RecordBatch, ParquetError> {
        let is_event = std::mem::take(&mut self.is_event);
        let has_truth = std::mem::take(&mut self.has_truth);
        let kind = StringArray::from_iter_values(
            is_event.iter().map(|&e| if e { "event" } else { "sample" }),
        );
        let sensor: UInt32Array = nullable(std::mem::take(&mut self.sensor), is_event.clone())?;
        let direction: Int8Array = nullable(std::mem::take(&mut self.direction), is_event)?;
        let x_true: Float64Array = nullable(std::mem::take(&mut self.x_true), has_truth.clone())?;
        let v_true: Float64Array = nullable(std::mem::take(&mut self.v_true), has_truth)?;
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(UInt64Array::from(std::mem::take(&mut self.tick))),
            Arc::new(Float64Array::from(std::mem::take(&mut self.time_s))),
            Arc::new(kind),
            Arc::new(sensor),
            Arc::new(direction),
            Arc::new(Float64Array::from(std::mem::take(&mut self.y))),
            Arc::new(x_true),
            Arc::new(v_true),
        ];
        for c in &mut self.floats {
            columns.push(Arc::new(Float64Array::from(std::mem::take(c))));
        }
        Ok(RecordBatch::try_new(trace_schema(), columns)?)
    }
}

/// Rows of `rates` gathered column by column.
#[derive(Debug, Clone, Default)]
pub struct RatesColumns {
    tick: Vec<u64>,
    floats: [Vec<f64>; 5],
}

impl RatesColumns {
    /// Make room for `n` more rows.
    pub fn reserve(&mut self, n: usize) {
        self.tick.reserve(n);
        for c in &mut self.floats {
            c.reserve(n);
        }
    }

    /// Append one row: tick, then `time_s`, filter rate and its standard
    /// deviation, smoothed rate and its standard deviation.
    pub fn push(&mut self, tick: u64, values: [f64; 5]) {
        self.tick.push(tick);
        for (c, v) in self.floats.iter_mut().zip(values) {
            c.push(v);
        }
    }

    /// The rows held as a batch of [`rates_schema`]; leaves `self` empty.
    pub fn take_batch(&mut self) -> Result<RecordBatch, ParquetError> {
        let mut columns: Vec<ArrayRef> =
            vec![Arc::new(UInt64Array::from(std::mem::take(&mut self.tick)))];
        for c in &mut self.floats {
            columns.push(Arc::new(Float64Array::from(std::mem::take(c))));
        }
        Ok(RecordBatch::try_new(rates_schema(), columns)?)
    }
}

/// The writer properties of the tables: `compression`, statistics per
/// column chunk of `tick` and `time_s`, row groups of [`ROW_GROUP_ROWS`], dictionaries only for the
/// small columns, `tick` delta-encoded.
fn properties(compression: Compression) -> Result<WriterProperties, ParquetError> {
    let mut b = WriterProperties::builder()
        .set_compression(compression.codec()?)
        .set_statistics_enabled(EnabledStatistics::None)
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_dictionary_enabled(false)
        .set_created_by(format!("twin {}", env!("CARGO_PKG_VERSION")))
        .set_column_encoding(ColumnPath::from("tick"), Encoding::DELTA_BINARY_PACKED);
    for c in ["kind", "sensor", "direction"] {
        b = b.set_column_dictionary_enabled(ColumnPath::from(c), true);
    }
    // Statistics (min, max per column chunk) for the time columns only, by
    // which readers skip row groups; on the other columns they would cost
    // a comparison per value and serve no query.
    for c in ["tick", "time_s"] {
        b = b.set_column_statistics_enabled(ColumnPath::from(c), EnabledStatistics::Chunk);
    }
    Ok(b.build())
}

/// A Parquet table being written to `W`.
pub struct TableWriter<W: Write + Send> {
    inner: ArrowWriter<W>,
}

impl<W: Write + Send> std::fmt::Debug for TableWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TableWriter").finish_non_exhaustive()
    }
}

impl<W: Write + Send> TableWriter<W> {
    /// Start a table of `schema` on `out`.
    pub fn new(out: W, schema: SchemaRef, compression: Compression) -> Result<Self, ParquetError> {
        Ok(Self {
            inner: ArrowWriter::try_new(out, schema, Some(properties(compression)?))?,
        })
    }

    /// Append the rows of `batch`.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), ParquetError> {
        self.inner.write(batch)
    }

    /// Write the last row group and the footer; hand back the output.
    pub fn finish(self) -> Result<W, ParquetError> {
        self.inner.into_inner()
    }
}

/// A whole trace as a Parquet file in memory (`twin run`'s traces, written
/// by [`crate::io::output::write_atomic`]).
pub fn trace_parquet(
    rows: &[crate::sim::run::TraceRow],
    tick_s: f64,
    compression: Compression,
) -> Result<Vec<u8>, ParquetError> {
    let mut w = TableWriter::new(Vec::new(), trace_schema(), compression)?;
    for part in rows.chunks(ROW_GROUP_ROWS) {
        let mut cols = TraceColumns::default();
        cols.reserve(part.len());
        for r in part {
            let line = TraceLine {
                node: &r.node,
                truth: Some(r.truth),
                smoothed: &r.smoothed,
                input_v: r.input_v,
            };
            cols.push(&line, tick_s);
        }
        w.write(&cols.take_batch()?)?;
    }
    w.finish()
}
