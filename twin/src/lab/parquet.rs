//! Parquet inputs of `twin estimate`: `--analog` and `--events` files whose
//! extension is `.parquet` hold the columns of the CSV formats
//! ([`super::formats`]), in the same order, one row per CSV line. They are
//! read batch by batch (bounded memory) and checked by the same rules,
//! with the same errors (`formats::RowFields`, implemented there for
//! [`PqRow`]: this module knows tables, not the lab's rules); the number after
//! the file name in an error is the 1-based row (the first row is 1, pandas'
//! index + 1).
//!
//! Column types: `tick`, `sensor`, `direction`: any integer type; `time_s`,
//! `y_rad`, `u_v`, `level_rad`: Float64 or Float32 (widened exactly), or an
//! integer type whose values are exact in f64 (|v| ≤ 2⁵³). Another type is
//! [`PqError::ColumnType`]; a null, like an empty CSV field, is "not a
//! number".

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{
    Float32Type, Float64Type, Int8Type, Int16Type, Int32Type, Int64Type, UInt8Type, UInt16Type,
    UInt32Type, UInt64Type,
};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::{
    ArrowReaderOptions, ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder,
};

/// Why a Parquet table cannot be read (turned into a `LabError` naming the
/// file by `formats`).
#[derive(Debug)]
pub(super) enum PqError {
    /// The file cannot be opened.
    Io(std::io::Error),
    /// The parquet crate's error; `row`: the 1-based row being read when
    /// it came, `None` while opening.
    Parquet {
        /// The row being read.
        row: Option<u64>,
        /// The cause.
        source: parquet::errors::ParquetError,
    },
    /// The parquet decoder panicked on damaged bytes (upstream bugs such as
    /// apache/arrow-rs#11121, an out-of-bounds index in the BYTE_STREAM_SPLIT
    /// decoder, still open in parquet 60): caught here and reported as a
    /// damaged file, never passed on as a panic.
    Damaged {
        /// The row being read, `None` while opening.
        row: Option<u64>,
        /// The panic's message.
        message: String,
    },
    /// The columns are not the allowed ones.
    Header {
        /// The column names found.
        found: String,
        /// What is allowed.
        expected: String,
    },
    /// A column has a type that cannot hold its values.
    ColumnType {
        /// 1-based column.
        column: usize,
        /// Column name.
        name: String,
        /// The column's Arrow type.
        found: String,
        /// What is allowed.
        expected: &'static str,
    },
}

/// Rows per batch read.
const BATCH_ROWS: usize = 8192;

/// A Parquet table read row by row.
pub(super) struct ParquetRows {
    file: PathBuf,
    reader: ParquetRecordBatchReader,
    names: Vec<String>,
    time_in_ticks: bool,
    /// The current batch, column by column.
    cells: Vec<Vec<Cell>>,
    /// Index of the current row in `cells`.
    pos: usize,
    /// 1-based row of the current row in the file.
    row: u64,
}

impl std::fmt::Debug for ParquetRows {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParquetRows")
            .field("file", &self.file)
            .field("row", &self.row)
            .finish_non_exhaustive()
    }
}

fn is_int(t: &DataType) -> bool {
    t.is_integer()
}

fn is_float(t: &DataType) -> bool {
    matches!(t, DataType::Float32 | DataType::Float64) || t.is_integer()
}

impl ParquetRows {
    /// Open `path`; its columns must be `tick` or `time_s`, then `rest`, of
    /// the allowed types.
    pub(super) fn open(path: &Path, rest: &[&str]) -> Result<Self, PqError> {
        let pq = |source| PqError::Parquet { row: None, source };
        let f = std::fs::File::open(path).map_err(PqError::Io)?;
        // The column types come from the Parquet schema alone: the Arrow
        // schema that writers embed in the footer (`ARROW:schema`) is not
        // decoded, because arrow-ipc 58 panics on a damaged one (found by
        // tests/robust/fuzz_parquet.rs), and the readers need only the
        // physical and logical types, which carry the same integer and float
        // widths.
        let options = ArrowReaderOptions::new().with_skip_arrow_metadata(true);
        let builder = guarded(None, || {
            ParquetRecordBatchReaderBuilder::try_new_with_options(f, options).map_err(pq)
        })?;
        let schema = builder.schema().clone();
        let names: Vec<String> = schema.fields().iter().map(|f| f.name().clone()).collect();
        let tail = rest.join(",");
        let found = names.join(",");
        let time_in_ticks = if found == format!("tick,{tail}") {
            true
        } else if found == format!("time_s,{tail}") {
            false
        } else {
            return Err(PqError::Header {
                found,
                expected: format!(
                    "the columns `tick,{tail}` or `time_s,{tail}`, in this order (Parquet)"
                ),
            });
        };
        for (i, field) in schema.fields().iter().enumerate() {
            let t = field.data_type();
            let (ok, expected) = match (i, field.name().as_str()) {
                (0, "tick") | (_, "sensor" | "direction") => (is_int(t), "an integer type"),
                _ => (
                    is_float(t),
                    "Float64, Float32 or an integer type (values exact in f64)",
                ),
            };
            if !ok {
                return Err(PqError::ColumnType {
                    column: i + 1,
                    name: field.name().clone(),
                    found: t.to_string(),
                    expected,
                });
            }
        }
        let reader = guarded(None, || {
            builder.with_batch_size(BATCH_ROWS).build().map_err(pq)
        })?;
        Ok(Self {
            file: path.to_owned(),
            reader,
            names,
            time_in_ticks,
            cells: Vec::new(),
            pos: 0,
            row: 0,
        })
    }

    /// The file.
    pub(super) fn file(&self) -> &Path {
        &self.file
    }

    /// Advance to the next row; `None` at the end.
    pub(super) fn next_row(&mut self) -> Result<Option<PqRow<'_>>, PqError> {
        loop {
            let rows = self.cells.first().map_or(0, Vec::len);
            if self.row > 0 && self.pos + 1 < rows {
                self.pos += 1;
                break;
            }
            let row = Some(self.row + 1);
            let reader = &mut self.reader;
            match guarded(row, || Ok(reader.next()))? {
                None => {
                    self.cells.clear();
                    return Ok(None);
                }
                Some(Err(e)) => {
                    return Err(PqError::Parquet {
                        row,
                        source: e.into(),
                    });
                }
                Some(Ok(b)) => {
                    self.cells.resize_with(b.num_columns(), Vec::new);
                    for (c, a) in self.cells.iter_mut().zip(b.columns()) {
                        c.clear();
                        c.extend((0..a.len()).map(|i| cell(a, i)));
                    }
                    if b.num_rows() > 0 {
                        self.pos = 0;
                        break;
                    }
                }
            }
        }
        self.row += 1;
        Ok(Some(PqRow {
            rows: self,
            i: self.pos,
        }))
    }
}

/// `f()`, with a panic inside the parquet crate turned into
/// [`PqError::Damaged`] at `row`. The reader is not used again after one: the
/// error ends the read.
fn guarded<T>(row: Option<u64>, f: impl FnOnce() -> Result<T, PqError>) -> Result<T, PqError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|m| (*m).to_owned())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "the decoder panicked".to_owned());
        Err(PqError::Damaged { row, message })
    })
}

/// A value of a numeric cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Cell {
    Null,
    Int(i128),
    Float(f64),
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Null => f.write_str("null"),
            Self::Int(v) => write!(f, "{v}"),
            Self::Float(v) => write!(f, "{v}"),
        }
    }
}

/// The value at `i` of a column of one of the allowed types.
fn cell(a: &ArrayRef, i: usize) -> Cell {
    if a.is_null(i) {
        return Cell::Null;
    }
    macro_rules! int {
        ($t:ty) => {
            Cell::Int(i128::from(a.as_primitive::<$t>().value(i)))
        };
    }
    match a.data_type() {
        DataType::Float64 => Cell::Float(a.as_primitive::<Float64Type>().value(i)),
        DataType::Float32 => Cell::Float(f64::from(a.as_primitive::<Float32Type>().value(i))),
        DataType::Int8 => int!(Int8Type),
        DataType::Int16 => int!(Int16Type),
        DataType::Int32 => int!(Int32Type),
        DataType::Int64 => int!(Int64Type),
        DataType::UInt8 => int!(UInt8Type),
        DataType::UInt16 => int!(UInt16Type),
        DataType::UInt32 => int!(UInt32Type),
        DataType::UInt64 => int!(UInt64Type),
        // Refused at open.
        _ => Cell::Null,
    }
}

/// The current row of a [`ParquetRows`].
pub(super) struct PqRow<'a> {
    rows: &'a ParquetRows,
    i: usize,
}

impl PqRow<'_> {
    /// The cell at `column` (1-based) of the row.
    pub(super) fn cell(&self, column: usize) -> Cell {
        // Columns 1..=K exist: the schema was checked at open.
        self.rows
            .cells
            .get(column - 1)
            .and_then(|c| c.get(self.i))
            .copied()
            .unwrap_or(Cell::Null)
    }

    /// 1-based row in the file.
    pub(super) fn row(&self) -> u64 {
        self.rows.row
    }

    /// The file.
    pub(super) fn file(&self) -> &Path {
        &self.rows.file
    }

    /// The name of `column` (1-based).
    pub(super) fn name(&self, column: usize) -> String {
        self.rows.names.get(column - 1).cloned().unwrap_or_default()
    }

    /// Whether the time column is `tick` (else `time_s`).
    pub(super) fn time_in_ticks(&self) -> bool {
        self.rows.time_in_ticks
    }
}

/// The columns of an input table being written (`twin lab-recording
/// --format parquet`): `tick` UInt64, `sensor` UInt32, `direction` Int8,
/// the others Float64.
#[derive(Debug, Clone)]
pub(super) struct InputColumns {
    names: Vec<String>,
    tick: Vec<u64>,
    /// The columns after `tick`, as f64 (`sensor`, `direction`: integers).
    rest: Vec<Vec<f64>>,
}

impl InputColumns {
    /// `names`: `tick` first.
    pub(super) fn new(names: &[&str]) -> Self {
        Self {
            names: names.iter().map(|&n| n.to_owned()).collect(),
            tick: Vec::new(),
            rest: vec![Vec::new(); names.len().saturating_sub(1)],
        }
    }

    fn data_type(name: &str) -> DataType {
        match name {
            "tick" => DataType::UInt64,
            "sensor" => DataType::UInt32,
            "direction" => DataType::Int8,
            _ => DataType::Float64,
        }
    }

    /// The table's schema.
    pub(super) fn schema(&self) -> arrow_schema::SchemaRef {
        let fields: Vec<arrow_schema::Field> = self
            .names
            .iter()
            .map(|n| {
                let f = arrow_schema::Field::new(n, Self::data_type(n), false);
                let unit = match n.as_str() {
                    "tick" => "tick",
                    "time_s" => "s",
                    "y_rad" | "level_rad" => "rad",
                    "u_v" => "V",
                    _ => return f,
                };
                let meta = [("unit".to_owned(), unit.to_owned())];
                f.with_metadata(meta.into_iter().collect())
            })
            .collect();
        std::sync::Arc::new(arrow_schema::Schema::new(fields))
    }

    /// Rows held.
    pub(super) fn len(&self) -> usize {
        self.tick.len()
    }

    /// Append a row.
    pub(super) fn push(&mut self, tick: u64, rest: &[f64]) {
        self.tick.push(tick);
        for (c, &v) in self.rest.iter_mut().zip(rest) {
            c.push(v);
        }
    }

    /// The rows held as a batch; leaves `self` empty.
    pub(super) fn take_batch(&mut self) -> Result<RecordBatch, parquet::errors::ParquetError> {
        use arrow_array::{Float64Array, Int8Array, UInt32Array, UInt64Array};
        let mut columns: Vec<ArrayRef> = vec![std::sync::Arc::new(UInt64Array::from(
            std::mem::take(&mut self.tick),
        ))];
        for (name, c) in self.names[1..].iter().zip(&mut self.rest) {
            let c = std::mem::take(c);
            let a: ArrayRef = match name.as_str() {
                "sensor" => {
                    std::sync::Arc::new(UInt32Array::from_iter_values(c.iter().map(|&v| v as u32)))
                }
                "direction" => {
                    std::sync::Arc::new(Int8Array::from_iter_values(c.iter().map(|&v| v as i8)))
                }
                _ => std::sync::Arc::new(Float64Array::from(c)),
            };
            columns.push(a);
        }
        Ok(RecordBatch::try_new(self.schema(), columns)?)
    }
}
