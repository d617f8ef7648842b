//! The lab file formats: streamed CSV readers for the analog samples and the
//! threshold events, and the per-axis model TOML. Every malformed input is a
//! [`LabError`] naming the file, the line (1-based, the header is line 1), the
//! column where one is at fault, and what is allowed.
//!
//! ## `analog.csv`
//! Header `tick,y_rad,u_v` or `time_s,y_rad,u_v`, then one row per analog
//! sample in strictly increasing time: the fast-clock tick (integer) or the
//! time in seconds, the analog measurement `y_p` [rad], and the commanded input
//! `u` [V] *held from this sample until the next one* (the filter propagates
//! with it; the last row's `u_v` is not used). The model's initial state is the
//! estimate at the first row's time: that row gives the start time and the
//! first input, its `y_rad` is not a measurement (no node is made for it).
//!
//! ## `events.csv`
//! Header `tick,sensor,level_rad,direction` or `time_s,sensor,level_rad,direction`,
//! then one row per threshold crossing in non-decreasing time: the tick (or
//! time) at which it was recorded (eq. 6), the sensor id (an index into the
//! model's `thresholds.levels_rad`), its level [rad] (must equal the model's
//! level for that sensor to within [`LEVEL_TOLERANCE_RAD`]; the model's value
//! is used), and the direction `1` (rising) or `-1` (falling). Every event must
//! lie in `(first sample, last sample]`.
//!
//! ## Seconds and ticks
//! A time in seconds is converted to ticks of `T_t = T_s / N` by rounding to
//! the nearest tick; it must lie within `time_tolerance_ticks` of that tick
//! (model key, default 0.01: timestamps derived from the tick counter pass,
//! a time on another clock is an error unless the lab accepts up to half a
//! tick of timing error by setting 0.5).
//!
//! ## `model.toml`
//! See [`LabModel`]: the per-axis second-order parameters, `T_s`, `N`, noise
//! levels, threshold levels, the update model and the initial estimate — the
//! filter's beliefs from a scene's `model.json` — and, optionally, the input
//! bias and eq. 2's hysteresis offset as extra states (`[input_bias]`,
//! `[hysteresis]`, [`LabOffset`]).

use std::path::{Path, PathBuf};

use nalgebra::{SMatrix, Vector2};
use serde::Deserialize;
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::threshold::AxisFilterConfig;
use twin_estimation::{ContinuousModel, EstimationError, ThresholdUpdate};

use super::numfmt::{parse_f64, parse_u64};
use super::parquet::{Cell, ParquetRows, PqError, PqRow};

/// An event's level may differ from the model's by this much [rad]
/// (≈ 0.06 µdeg: a level printed with 9 significant digits passes).
pub const LEVEL_TOLERANCE_RAD: f64 = 1e-9;

/// Everything that can be wrong with lab data or its processing.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// A file cannot be read or written.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The header is not one of the allowed ones.
    #[error("{}:1: header `{found}`: expected {expected}", file.display())]
    Header {
        /// The file.
        file: PathBuf,
        /// The header found.
        found: String,
        /// What is allowed.
        expected: String,
    },
    /// A Parquet column has a type that cannot hold the column's values.
    #[error("{}: column {column} `{name}`: type {found}: expected {expected}", file.display())]
    ColumnType {
        /// The file.
        file: PathBuf,
        /// 1-based column.
        column: usize,
        /// Column name.
        name: String,
        /// The column's Arrow type.
        found: String,
        /// What is allowed.
        expected: &'static str,
    },
    /// A row has the wrong number of columns.
    #[error("{}:{line}: {found} column(s), expected {expected} ({header})", file.display())]
    Columns {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: u64,
        /// Columns found.
        found: usize,
        /// Columns expected.
        expected: usize,
        /// The header, naming them.
        header: String,
    },
    /// A field does not parse or is out of range.
    #[error("{}:{line}: column {column} `{name}`: {message} (got `{text}`)", file.display())]
    Value {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: u64,
        /// 1-based column.
        column: usize,
        /// Column name.
        name: String,
        /// The field's text.
        text: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// Time goes backwards (or, for samples, stands still).
    #[error("{}:{line}: column 1 `{name}`: time must be {rule}: tick {tick} after tick {previous}", file.display())]
    NonMonotonic {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: u64,
        /// Column name.
        name: String,
        /// "strictly increasing" or "non-decreasing".
        rule: &'static str,
        /// This row's tick.
        tick: u64,
        /// The previous row's tick.
        previous: u64,
    },
    /// An event outside `(first sample, last sample]`.
    #[error("{}:{line}: event at tick {tick} is outside the recording: events must lie in (first sample, last sample] = ({first}, {last}]", file.display())]
    EventOutside {
        /// The events file.
        file: PathBuf,
        /// 1-based line.
        line: u64,
        /// Event tick.
        tick: u64,
        /// First analog tick.
        first: u64,
        /// Last analog tick (so far, or at the end).
        last: u64,
    },
    /// An event names a sensor the model does not have.
    #[error("{}:{line}: column 2 `sensor`: unknown sensor id {sensor}: the model has {known} threshold sensor(s), ids 0..{known}", file.display())]
    UnknownSensor {
        /// The events file.
        file: PathBuf,
        /// 1-based line.
        line: u64,
        /// The id.
        sensor: u64,
        /// How many the model has.
        known: usize,
    },
    /// The model file is malformed (the TOML parser names the key, line, column).
    #[error("{}: {}", file.display(), source.to_string().trim_end())]
    ModelParse {
        /// The model file.
        file: PathBuf,
        /// The parser's error.
        source: toml::de::Error,
    },
    /// A model value is out of range.
    #[error("{}{}: key `{key}`: {message}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    ModelInvalid {
        /// The model file.
        file: PathBuf,
        /// Dotted key.
        key: String,
        /// 1-based line of the key.
        line: Option<usize>,
        /// What is allowed.
        message: String,
    },
    /// The estimation library refuses a model value.
    #[error("{}{}: key `{key}`: {rule}{source}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    ModelRejected {
        /// The model file.
        file: PathBuf,
        /// Dotted key.
        key: String,
        /// 1-based line of the key.
        line: Option<usize>,
        /// What is allowed, before the library's reason (may be empty).
        rule: &'static str,
        /// The library's reason (boxed: it would make every `Result` of
        /// this crate large).
        source: Box<EstimationError>,
    },
    /// The data are too short to estimate anything.
    #[error("{}: {message}", file.display())]
    Empty {
        /// The file.
        file: PathBuf,
        /// What is missing.
        message: String,
    },
    /// An output cannot be serialised.
    #[error("{}: {source}", file.display())]
    Json {
        /// The output file.
        file: PathBuf,
        /// The serialiser's error.
        source: serde_json::Error,
    },
    /// A Parquet file cannot be read or written (the parquet crate's error).
    #[error("{}{row}: parquet: {source}", file.display())]
    Parquet {
        /// The file.
        file: PathBuf,
        /// `:N`, the 1-based row being read when it failed; empty when the
        /// file failed as a whole (opening, writing).
        row: String,
        /// The cause (boxed, as in `ModelRejected`).
        source: Box<parquet::errors::ParquetError>,
    },
    /// The parquet decoder failed on damaged bytes (it panicked; caught).
    #[error("{}{row}: damaged Parquet file: the decoder failed ({message}); re-export the file", file.display())]
    ParquetDamaged {
        /// The file.
        file: PathBuf,
        /// `:N`, the 1-based row being read, or empty while opening.
        row: String,
        /// The decoder's message.
        message: String,
    },
    /// The filter or smoother failed numerically at a row.
    #[error("{}:{line}: estimation failed: {source}", file.display())]
    Estimation {
        /// The file whose row caused it.
        file: PathBuf,
        /// 1-based line.
        line: u64,
        /// Cause (boxed, as in `ModelRejected`).
        source: Box<EstimationError>,
    },
}

/// How times are read: ticks directly, or seconds converted to ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeBase {
    /// `T_t` [s].
    pub tick_s: f64,
    /// Largest allowed distance of a time in seconds from its tick [ticks].
    pub tolerance_ticks: f64,
}

/// A streaming CSV reader over a large byte buffer: a row is a byte range of
/// the buffer (no per-line allocation, no UTF-8 check of whole lines); only
/// a field in an error message is turned into text.
#[derive(Debug)]
struct Csv {
    file: PathBuf,
    reader: std::fs::File,
    /// Bytes read and not yet consumed are `buf[pos..end]`.
    buf: Vec<u8>,
    pos: usize,
    end: usize,
    eof: bool,
    /// The current row, `buf[row.0..row.1]` (line terminator removed).
    row: (usize, usize),
    line: u64,
    header: String,
    time_in_ticks: bool,
}

/// Read buffer size (a row longer than this grows the buffer).
const READ_BYTES: usize = 1 << 20;

impl Csv {
    /// Open `path` and check its header against `rest` (the columns after the
    /// time column).
    fn open(path: &Path, rest: &str) -> Result<Self, LabError> {
        let io = |source| LabError::Io {
            file: path.to_owned(),
            source,
        };
        let reader = std::fs::File::open(path).map_err(io)?;
        let mut csv = Self {
            file: path.to_owned(),
            reader,
            buf: vec![0; READ_BYTES],
            pos: 0,
            end: 0,
            eof: false,
            row: (0, 0),
            line: 0,
            header: String::new(),
            time_in_ticks: true,
        };
        let have = csv.next_line()?;
        // A header that is not UTF-8 is a wrong header (on line 1), not an
        // I/O error without a line.
        let text = if have {
            let (a, b) = csv.row;
            String::from_utf8_lossy(&csv.buf[a..b])
        } else {
            "".into()
        };
        let found: String = text.split(',').map(str::trim).collect::<Vec<_>>().join(",");
        let ticks = format!("tick,{rest}");
        let secs = format!("time_s,{rest}");
        csv.time_in_ticks = if found == ticks {
            true
        } else if found == secs {
            false
        } else {
            return Err(LabError::Header {
                file: path.to_owned(),
                found,
                expected: format!("`{ticks}` or `{secs}` (a header line is required)"),
            });
        };
        csv.header = found;
        Ok(csv)
    }

    /// Advance to the next line (`\n`-terminated, or the last one without
    /// it) and strip its trailing `\n` and `\r`s; `false` at the end.
    fn next_line(&mut self) -> Result<bool, LabError> {
        let mut scanned = self.pos;
        loop {
            if let Some(i) = self.buf[scanned..self.end].iter().position(|&c| c == b'\n') {
                let stop = scanned + i;
                self.set_row(stop);
                self.pos = stop + 1;
                return Ok(true);
            }
            if self.eof {
                if self.pos == self.end {
                    return Ok(false);
                }
                let stop = self.end;
                self.set_row(stop);
                self.pos = stop;
                return Ok(true);
            }
            // Move the partial line to the front (or grow), then read more.
            let partial = self.end - self.pos;
            self.buf.copy_within(self.pos..self.end, 0);
            self.pos = 0;
            self.end = partial;
            scanned = partial;
            if self.end == self.buf.len() {
                self.buf.resize(self.buf.len() * 2, 0);
            }
            let n = loop {
                match std::io::Read::read(&mut self.reader, &mut self.buf[self.end..]) {
                    Ok(n) => break n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(source) => {
                        return Err(LabError::Io {
                            file: self.file.clone(),
                            source,
                        });
                    }
                }
            };
            if n == 0 {
                self.eof = true;
            }
            self.end += n;
        }
    }

    fn set_row(&mut self, mut stop: usize) {
        while stop > self.pos && matches!(self.buf[stop - 1], b'\r' | b'\n') {
            stop -= 1;
        }
        self.row = (self.pos, stop);
        self.line += 1;
    }

    /// Read the next row and store its fields' byte ranges (trimmed) in
    /// `fields`; `false` at the end of the file.
    fn next_fields<const K: usize>(
        &mut self,
        fields: &mut [(usize, usize); K],
    ) -> Result<bool, LabError> {
        if !self.next_line()? {
            return Ok(false);
        }
        let (a, b) = self.row;
        let mut count = 0;
        let mut start = a;
        let bytes = &self.buf[..b];
        loop {
            let stop = bytes[start..b]
                .iter()
                .position(|&c| c == b',')
                .map_or(b, |i| start + i);
            if count < K {
                let (mut x, mut y) = (start, stop);
                while x < y && bytes[x].is_ascii_whitespace() {
                    x += 1;
                }
                while y > x && bytes[y - 1].is_ascii_whitespace() {
                    y -= 1;
                }
                fields[count] = (x, y);
            }
            count += 1;
            if stop == b {
                break;
            }
            start = stop + 1;
        }
        if count != K {
            return Err(LabError::Columns {
                file: self.file.clone(),
                line: self.line,
                found: count,
                expected: K,
                header: self.header.clone(),
            });
        }
        Ok(true)
    }

    /// The bytes of a field of the current row.
    fn field(&self, r: (usize, usize)) -> &[u8] {
        self.buf.get(r.0..r.1).unwrap_or(&[])
    }

    /// The current row's time column (`tick` or `time_s`) broke `rule`.
    fn non_monotonic(&self, rule: &'static str, tick: u64, previous: u64) -> LabError {
        LabError::NonMonotonic {
            file: self.file.clone(),
            line: self.line,
            name: self.header.split(',').next().unwrap_or("tick").to_owned(),
            rule,
            tick,
            previous,
        }
    }

    fn value_error(&self, column: usize, text: &[u8], message: impl Into<String>) -> LabError {
        let name = self
            .header
            .split(',')
            .nth(column - 1)
            .unwrap_or("?")
            .to_owned();
        LabError::Value {
            file: self.file.clone(),
            line: self.line,
            column,
            name,
            text: String::from_utf8_lossy(text).into_owned(),
            message: message.into(),
        }
    }
}

/// Why a float field is refused (`None`: it is a finite number).
pub(super) const NOT_FINITE: &str = "must be a finite number (no NaN or inf)";
/// Why a field that is not a number is refused.
pub(super) const NOT_A_NUMBER: &str = "must be a number";
/// Why a tick is refused.
pub(super) const NOT_A_TICK: &str = "must be a non-negative integer tick";
/// Why a sensor id is refused.
pub(super) const NOT_A_SENSOR: &str = "must be a non-negative integer sensor id";
/// Why a direction is refused.
pub(super) const NOT_A_DIRECTION: &str = "must be 1 (rising) or -1 (falling)";

/// A time in seconds `t` as a tick of `base`, or why not.
pub(super) fn seconds_to_tick(t: f64, base: &TimeBase) -> Result<u64, String> {
    let ticks = t / base.tick_s;
    let rounded = ticks.round();
    if !(0.0..9.0e15).contains(&rounded) {
        return Err("must be >= 0 and below 9e15 ticks".to_owned());
    }
    if (ticks - rounded).abs() > base.tolerance_ticks {
        return Err(format!(
            "is {:.3} ticks from the nearest tick of T_t = {} s; allowed: {} (model key time_tolerance_ticks)",
            (ticks - rounded).abs(),
            base.tick_s,
            base.tolerance_ticks
        ));
    }
    Ok(rounded as u64)
}

/// The current row of a table (CSV or Parquet): its fields read with the
/// same rules and the same errors, whatever the file format. Columns are
/// 1-based; column 1 is the time (`tick` or `time_s`).
pub(super) trait RowFields {
    /// 1-based line (CSV, the header is line 1) or row (Parquet).
    fn line(&self) -> u64;
    /// The file.
    fn file(&self) -> &Path;
    /// The time column as a tick.
    fn tick(&self, base: &TimeBase) -> Result<u64, LabError>;
    /// A finite float.
    fn float(&self, column: usize) -> Result<f64, LabError>;
    /// A non-negative integer; `message` says why another value is refused.
    fn uint(&self, column: usize, message: &str) -> Result<u64, LabError>;
    /// `1` or `-1` (CSV: also `+1`).
    fn direction(&self, column: usize) -> Result<i8, LabError>;
    /// The field at `column` is refused for `message`.
    fn bad(&self, column: usize, message: String) -> LabError;
    /// The time column broke `rule`.
    fn non_monotonic(&self, rule: &'static str, tick: u64, previous: u64) -> LabError;
}

/// A CSV row: the fields' byte ranges in the reader's buffer.
struct CsvRow<'a, const K: usize> {
    csv: &'a Csv,
    f: &'a [(usize, usize); K],
}

impl<const K: usize> CsvRow<'_, K> {
    fn text(&self, column: usize) -> &[u8] {
        self.csv.field(self.f[column - 1])
    }
}

impl<const K: usize> RowFields for CsvRow<'_, K> {
    fn line(&self) -> u64 {
        self.csv.line
    }

    fn file(&self) -> &Path {
        &self.csv.file
    }

    fn tick(&self, base: &TimeBase) -> Result<u64, LabError> {
        let text = self.text(1);
        if self.csv.time_in_ticks {
            return parse_u64(text).ok_or_else(|| self.csv.value_error(1, text, NOT_A_TICK));
        }
        let t = self.float(1)?;
        seconds_to_tick(t, base).map_err(|m| self.csv.value_error(1, text, m))
    }

    fn float(&self, column: usize) -> Result<f64, LabError> {
        let text = self.text(column);
        match parse_f64(text) {
            Some(v) if v.is_finite() => Ok(v),
            Some(_) => Err(self.csv.value_error(column, text, NOT_FINITE)),
            None => Err(self.csv.value_error(column, text, NOT_A_NUMBER)),
        }
    }

    fn uint(&self, column: usize, message: &str) -> Result<u64, LabError> {
        let text = self.text(column);
        parse_u64(text).ok_or_else(|| self.csv.value_error(column, text, message))
    }

    fn direction(&self, column: usize) -> Result<i8, LabError> {
        match self.text(column) {
            b"1" | b"+1" => Ok(1),
            b"-1" => Ok(-1),
            d => Err(self.csv.value_error(column, d, NOT_A_DIRECTION)),
        }
    }

    fn bad(&self, column: usize, message: String) -> LabError {
        self.csv.value_error(column, self.text(column), message)
    }

    fn non_monotonic(&self, rule: &'static str, tick: u64, previous: u64) -> LabError {
        self.csv.non_monotonic(rule, tick, previous)
    }
}

/// Whether `path` is read as Parquet (extension `.parquet`, any case) rather than CSV.
pub fn is_parquet(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("parquet"))
}

/// A table being read: CSV, or Parquet ([`super::parquet`]).
#[derive(Debug)]
enum Source {
    Csv(Csv),
    Parquet(Box<ParquetRows>),
}

impl Source {
    /// Open `path` (by its extension) with the columns `tick` or `time_s`, then `rest`.
    fn open(path: &Path, rest: &[&str]) -> Result<Self, LabError> {
        if is_parquet(path) {
            let rows = ParquetRows::open(path, rest).map_err(|e| pq_error(path, e))?;
            Ok(Self::Parquet(Box::new(rows)))
        } else {
            Ok(Self::Csv(Csv::open(path, &rest.join(","))?))
        }
    }

    fn file(&self) -> &Path {
        match self {
            Self::Csv(c) => &c.file,
            Self::Parquet(p) => p.file(),
        }
    }
}

/// `:N` for a 1-based row, nothing without one.
fn row_text(row: Option<u64>) -> String {
    row.map(|r| format!(":{r}")).unwrap_or_default()
}

/// The `LabError` of a Parquet table's error in `file`.
fn pq_error(file: &Path, e: PqError) -> LabError {
    let file = file.to_owned();
    match e {
        PqError::Io(source) => LabError::Io { file, source },
        PqError::Parquet { row, source } => LabError::Parquet {
            file,
            row: row_text(row),
            source: Box::new(source),
        },
        PqError::Damaged { row, message } => LabError::ParquetDamaged {
            file,
            row: row_text(row),
            message,
        },
        PqError::Header { found, expected } => LabError::Header {
            file,
            found,
            expected,
        },
        PqError::ColumnType {
            column,
            name,
            found,
            expected,
        } => LabError::ColumnType {
            file,
            column,
            name,
            found,
            expected,
        },
    }
}

impl PqRow<'_> {
    fn error(&self, column: usize, value: Cell, message: impl Into<String>) -> LabError {
        LabError::Value {
            file: self.file().to_owned(),
            line: self.row(),
            column,
            name: self.name(column),
            text: value.to_string(),
            message: message.into(),
        }
    }
}

/// Largest integer magnitude that f64 holds exactly.
const EXACT_INT: i128 = 1 << 53;

/// A Parquet row (`super::parquet`): the cells' values checked as the CSV
/// fields' texts are.
impl RowFields for PqRow<'_> {
    fn line(&self) -> u64 {
        self.row()
    }

    fn file(&self) -> &Path {
        PqRow::file(self)
    }

    fn tick(&self, base: &TimeBase) -> Result<u64, LabError> {
        if self.time_in_ticks() {
            return self.uint(1, NOT_A_TICK);
        }
        let t = self.float(1)?;
        seconds_to_tick(t, base).map_err(|m| self.error(1, self.cell(1), m))
    }

    fn float(&self, column: usize) -> Result<f64, LabError> {
        match self.cell(column) {
            Cell::Float(v) if v.is_finite() => Ok(v),
            c @ Cell::Float(_) => Err(self.error(column, c, NOT_FINITE)),
            Cell::Int(v) if v.abs() <= EXACT_INT => Ok(v as f64),
            c @ Cell::Int(_) => Err(self.error(
                column,
                c,
                "must be exact as a float: an integer of magnitude at most 2^53",
            )),
            Cell::Null => Err(self.error(column, Cell::Null, NOT_A_NUMBER)),
        }
    }

    fn uint(&self, column: usize, message: &str) -> Result<u64, LabError> {
        match self.cell(column) {
            Cell::Int(v) => u64::try_from(v).map_err(|_| self.error(column, Cell::Int(v), message)),
            c => Err(self.error(column, c, message)),
        }
    }

    fn direction(&self, column: usize) -> Result<i8, LabError> {
        match self.cell(column) {
            Cell::Int(1) => Ok(1),
            Cell::Int(-1) => Ok(-1),
            c => Err(self.error(column, c, NOT_A_DIRECTION)),
        }
    }

    fn bad(&self, column: usize, message: String) -> LabError {
        self.error(column, self.cell(column), message)
    }

    fn non_monotonic(&self, rule: &'static str, tick: u64, previous: u64) -> LabError {
        LabError::NonMonotonic {
            file: PqRow::file(self).to_owned(),
            line: self.row(),
            name: self.name(1),
            rule,
            tick,
            previous,
        }
    }
}

/// An analog row from any row view.
fn analog_row<R: RowFields>(
    r: &R,
    base: &TimeBase,
    last: &mut Option<u64>,
) -> Result<AnalogRow, LabError> {
    let tick = r.tick(base)?;
    let y_rad = r.float(2)?;
    let u_v = r.float(3)?;
    if let Some(previous) = *last
        && tick <= previous
    {
        return Err(r.non_monotonic("strictly increasing", tick, previous));
    }
    *last = Some(tick);
    Ok(AnalogRow {
        line: r.line(),
        tick,
        y_rad,
        u_v,
    })
}

/// An event row from any row view.
fn event_row<R: RowFields>(
    r: &R,
    base: &TimeBase,
    levels_rad: &[f64],
    last: &mut Option<u64>,
) -> Result<EventRow, LabError> {
    let tick = r.tick(base)?;
    let sensor = r.uint(2, NOT_A_SENSOR)?;
    let level = r.float(3)?;
    let direction = r.direction(4)?;
    let Some(&model_level) = usize::try_from(sensor).ok().and_then(|i| levels_rad.get(i)) else {
        return Err(LabError::UnknownSensor {
            file: r.file().to_owned(),
            line: r.line(),
            sensor,
            known: levels_rad.len(),
        });
    };
    if (level - model_level).abs() > LEVEL_TOLERANCE_RAD {
        return Err(r.bad(
            3,
            format!(
                "must equal the model's level {model_level} rad of sensor {sensor} (to {LEVEL_TOLERANCE_RAD} rad)"
            ),
        ));
    }
    if let Some(previous) = *last
        && tick < previous
    {
        return Err(r.non_monotonic("non-decreasing", tick, previous));
    }
    *last = Some(tick);
    Ok(EventRow {
        line: r.line(),
        tick,
        sensor: sensor as u32,
        level_rad: model_level,
        direction,
    })
}

/// One analog row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalogRow {
    /// 1-based line in the file.
    pub line: u64,
    /// Fast-clock tick.
    pub tick: u64,
    /// Analog measurement [rad].
    pub y_rad: f64,
    /// Input held from this sample to the next [V].
    pub u_v: f64,
}

/// Streams `analog.csv` (or `analog.parquet`).
#[derive(Debug)]
pub struct AnalogReader {
    src: Source,
    base: TimeBase,
    last: Option<u64>,
}

impl AnalogReader {
    /// Open and check the header (CSV) or the schema (Parquet, by the extension).
    pub fn open(path: &Path, base: TimeBase) -> Result<Self, LabError> {
        Ok(Self {
            src: Source::open(path, &["y_rad", "u_v"])?,
            base,
            last: None,
        })
    }

    /// The file.
    pub fn file(&self) -> &Path {
        self.src.file()
    }

    /// The next row, `None` at the end.
    pub fn next_row(&mut self) -> Result<Option<AnalogRow>, LabError> {
        match &mut self.src {
            Source::Csv(csv) => {
                let mut f = [(0, 0); 3];
                if !csv.next_fields(&mut f)? {
                    return Ok(None);
                }
                let row = CsvRow { csv, f: &f };
                analog_row(&row, &self.base, &mut self.last).map(Some)
            }
            Source::Parquet(pq) => match pq.next_row() {
                Ok(Some(row)) => analog_row(&row, &self.base, &mut self.last).map(Some),
                Ok(None) => Ok(None),
                Err(e) => Err(pq_error(pq.file(), e)),
            },
        }
    }
}

/// One event row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRow {
    /// 1-based line in the file.
    pub line: u64,
    /// Fast-clock tick of the crossing.
    pub tick: u64,
    /// Sensor id.
    pub sensor: u32,
    /// The model's level for that sensor [rad].
    pub level_rad: f64,
    /// +1 rising, −1 falling.
    pub direction: i8,
}

/// Streams `events.csv` (or `events.parquet`).
#[derive(Debug)]
pub struct EventReader {
    src: Source,
    base: TimeBase,
    levels_rad: Vec<f64>,
    last: Option<u64>,
}

impl EventReader {
    /// Open and check the header (CSV) or the schema (Parquet, by the
    /// extension); `levels_rad` are the model's per-sensor levels.
    pub fn open(path: &Path, base: TimeBase, levels_rad: Vec<f64>) -> Result<Self, LabError> {
        Ok(Self {
            src: Source::open(path, &["sensor", "level_rad", "direction"])?,
            base,
            levels_rad,
            last: None,
        })
    }

    /// The file.
    pub fn file(&self) -> &Path {
        self.src.file()
    }

    /// The next row, `None` at the end.
    pub fn next_row(&mut self) -> Result<Option<EventRow>, LabError> {
        let (base, levels) = (&self.base, &self.levels_rad[..]);
        match &mut self.src {
            Source::Csv(csv) => {
                let mut f = [(0, 0); 4];
                if !csv.next_fields(&mut f)? {
                    return Ok(None);
                }
                let row = CsvRow { csv, f: &f };
                event_row(&row, base, levels, &mut self.last).map(Some)
            }
            Source::Parquet(pq) => match pq.next_row() {
                Ok(Some(row)) => event_row(&row, base, levels, &mut self.last).map(Some),
                Ok(None) => Ok(None),
                Err(e) => Err(pq_error(pq.file(), e)),
            },
        }
    }
}

/// Threshold sensors of the model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabThresholds {
    /// Level `y_t0` of sensor id `i` [rad] (eq. 5, `C_t = [1, 0]` exact).
    pub levels_rad: Vec<f64>,
}

/// The initial estimate.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabInitial {
    /// `[θ, θ̇]` at the first analog row [rad, rad/s].
    pub state: [f64; 2],
    /// Its covariance, symmetric positive semi-definite [rad², rad²/s, rad²/s²].
    pub covariance: [[f64; 2]; 2],
}

fn default_tolerance() -> f64 {
    0.01
}

/// An input-referred offset carried as a filter state (`[input_bias]`,
/// `[hysteresis]` of `model.toml`): it enters where the input does, starts
/// at 0 with standard deviation `initial_std_v`, and walks with PSD
/// `walk_psd_v2_per_s` (0: a constant).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabOffset {
    /// Random-walk PSD [V²/s], finite and ≥ 0.
    pub walk_psd_v2_per_s: f64,
    /// Standard deviation of the initial estimate (mean 0) [V], finite and ≥ 0.
    pub initial_std_v: f64,
}

/// The states the filter of a model carries beyond `[θ, θ̇]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LabStates {
    /// The paper's 2-state filter `[θ, θ̇]`.
    Axis,
    /// `[θ, θ̇, b]`: the input bias (`[input_bias]`).
    InputBias(LabOffset),
    /// `[θ, θ̇, b, z]`: the input bias and eq. 2's hysteresis offset
    /// `z = s δu` (`[input_bias]` and `[hysteresis]`).
    Hysteresis {
        /// The input bias `b`.
        bias: LabOffset,
        /// The hysteresis amplitude `δu` (`z = s δu`).
        hysteresis: LabOffset,
    },
}

impl LabStates {
    /// The filter's name in `summary.json`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Axis => "axis",
            Self::InputBias(_) => "input_bias",
            Self::Hysteresis { .. } => "hysteresis",
        }
    }
}

/// `[θ, θ̇]`'s configuration with the offset states of `model` appended
/// (`C = [1, 0, …]`), and the initial estimate: the axis part, then state
/// `2 + i` at 0 with the variance of `offsets[i]`, uncorrelated.
fn with_offsets<const NX: usize>(
    axis: &AxisFilterConfig<2, 1>,
    model: ContinuousModel<NX, 1>,
    initial: &Gaussian<2>,
    offsets: &[&LabOffset],
) -> (AxisFilterConfig<NX, 1>, Gaussian<NX>) {
    let mut c = Row::<NX>::zeros();
    c[0] = 1.0;
    let mut g = Gaussian {
        x: nalgebra::SVector::<f64, NX>::zeros(),
        p: SMatrix::<f64, NX, NX>::zeros(),
    };
    g.x.fixed_rows_mut::<2>(0).copy_from(&initial.x);
    g.p.fixed_view_mut::<2, 2>(0, 0).copy_from(&initial.p);
    for (i, o) in (2..NX).zip(offsets) {
        g.p[(i, i)] = o.initial_std_v.powi(2);
    }
    let cfg = AxisFilterConfig {
        model,
        tick_s: axis.tick_s,
        ticks_per_sample: axis.ticks_per_sample,
        c_analog: c,
        r_analog: axis.r_analog,
        c_threshold: c,
        update: axis.update,
    };
    (cfg, g)
}

/// `model.toml`: what the filter believes about one axis.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabModel {
    /// Natural frequency `f_n` [Hz].
    pub natural_freq_hz: f64,
    /// Damping ratio `ζ`, in (0, 1).
    pub damping_ratio: f64,
    /// Static gain `g` [rad/V].
    pub gain_rad_per_v: f64,
    /// Nominal analog sample period `T_s` [s] (the actual intervals may jitter).
    pub sample_period_s: f64,
    /// Fast-clock ticks per nominal sample `N` (eq. 4): `T_t = T_s / N`.
    pub ticks_per_sample: u32,
    /// Analog noise standard deviation [rad] (`R = σ²`, `C_p = [1, 0]`).
    pub analog_noise_std_rad: f64,
    /// Input-referred white process noise PSD [V²·s] (`Q_c = B B' q`).
    pub input_noise_psd_v2_s: f64,
    /// Threshold update model: "perfect", "timing_aware" or "none".
    pub update: String,
    /// Allowed distance of a time in seconds from its tick [ticks]. Default 0.01.
    #[serde(default = "default_tolerance")]
    pub time_tolerance_ticks: f64,
    /// Threshold sensors.
    pub thresholds: LabThresholds,
    /// Initial estimate at the first analog row.
    pub initial: LabInitial,
    /// The input bias `b` as a third state (the input-bias filter of a
    /// scene's `filter.estimate_input_bias`). Absent: not estimated.
    #[serde(default)]
    pub input_bias: Option<LabOffset>,
    /// Eq. 2's hysteresis offset `z = s δu` as a fourth state beside `b`
    /// (`filter.estimate_hysteresis`; `s` follows the input's direction, as
    /// the plant's rule: needs `[input_bias]`). Absent: not estimated.
    #[serde(default)]
    pub hysteresis: Option<LabOffset>,
}

/// A validated model, ready for the filter.
#[derive(Debug, Clone)]
pub struct LoadedModel {
    /// The file's contents.
    pub model: LabModel,
    /// The filter configuration.
    pub config: AxisFilterConfig<2, 1>,
    /// The initial estimate.
    pub initial: Gaussian<2>,
    /// The time base.
    pub time: TimeBase,
    /// The states beyond `[θ, θ̇]`.
    pub states: LabStates,
}

impl LoadedModel {
    /// The input-bias filter's configuration and initial estimate.
    ///
    /// # Errors
    /// A walk PSD the model rejects (validation already excludes it).
    pub fn input_bias(
        &self,
        bias: &LabOffset,
    ) -> Result<(AxisFilterConfig<3, 1>, Gaussian<3>), EstimationError> {
        let model = ContinuousModel::with_input_bias(&self.config.model, bias.walk_psd_v2_per_s)?;
        Ok(with_offsets(&self.config, model, &self.initial, &[bias]))
    }

    /// The hysteresis filter's configuration and initial estimate.
    ///
    /// # Errors
    /// A walk PSD the model rejects (validation already excludes it).
    pub fn hysteresis(
        &self,
        bias: &LabOffset,
        hysteresis: &LabOffset,
    ) -> Result<(AxisFilterConfig<4, 1>, Gaussian<4>), EstimationError> {
        let model = ContinuousModel::with_input_bias_and_hysteresis(
            &self.config.model,
            bias.walk_psd_v2_per_s,
            hysteresis.walk_psd_v2_per_s,
        )?;
        Ok(with_offsets(
            &self.config,
            model,
            &self.initial,
            &[bias, hysteresis],
        ))
    }
}

/// Read and validate `model.toml`.
pub fn load_model(path: &Path) -> Result<LoadedModel, LabError> {
    let src = std::fs::read_to_string(path).map_err(|source| LabError::Io {
        file: path.to_owned(),
        source,
    })?;
    let model: LabModel = toml::from_str(&src).map_err(|source| LabError::ModelParse {
        file: path.to_owned(),
        source,
    })?;
    let bad = |key: &str, message: String| LabError::ModelInvalid {
        file: path.to_owned(),
        key: key.to_owned(),
        line: crate::scene::validate::locate(&src, key),
        message,
    };
    let pos = |key: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(bad(key, format!("must be finite and > 0 (got {v})")))
        }
    };
    pos("natural_freq_hz", model.natural_freq_hz)?;
    pos("sample_period_s", model.sample_period_s)?;
    pos("analog_noise_std_rad", model.analog_noise_std_rad)?;
    if !(model.damping_ratio > 0.0 && model.damping_ratio < 1.0) {
        return Err(bad(
            "damping_ratio",
            format!(
                "must be in (0, 1): the axis is underdamped (got {})",
                model.damping_ratio
            ),
        ));
    }
    if !(model.gain_rad_per_v.is_finite() && model.gain_rad_per_v != 0.0) {
        return Err(bad(
            "gain_rad_per_v",
            format!("must be finite and non-zero (got {})", model.gain_rad_per_v),
        ));
    }
    if !(model.input_noise_psd_v2_s.is_finite() && model.input_noise_psd_v2_s >= 0.0) {
        return Err(bad(
            "input_noise_psd_v2_s",
            format!(
                "must be finite and >= 0 (got {})",
                model.input_noise_psd_v2_s
            ),
        ));
    }
    if model.ticks_per_sample == 0 {
        return Err(bad("ticks_per_sample", "must be >= 1".to_owned()));
    }
    if !(0.0..=0.5).contains(&model.time_tolerance_ticks) {
        return Err(bad(
            "time_tolerance_ticks",
            format!("must be in [0, 0.5] (got {})", model.time_tolerance_ticks),
        ));
    }
    let update = ThresholdUpdate::from_name(&model.update).ok_or_else(|| {
        bad(
            "update",
            format!(
                "must be \"perfect\", \"timing_aware\" or \"none\" (got \"{}\")",
                model.update
            ),
        )
    })?;
    for (i, l) in model.thresholds.levels_rad.iter().enumerate() {
        if !l.is_finite() {
            return Err(bad(
                "thresholds.levels_rad",
                format!("level {i} must be finite (got {l})"),
            ));
        }
    }
    let [x, v] = model.initial.state;
    if !(x.is_finite() && v.is_finite()) {
        return Err(bad("initial.state", "must be finite".to_owned()));
    }
    let c = model.initial.covariance;
    if c[0][1] != c[1][0] {
        return Err(bad(
            "initial.covariance",
            "must be exactly symmetric".to_owned(),
        ));
    }
    let p = SMatrix::<f64, 2, 2>::new(c[0][0], c[0][1], c[1][0], c[1][1]);
    let initial = Gaussian {
        x: Vector2::new(x, v),
        p,
    };
    let rejected = |key: &'static str, rule: &'static str| {
        let (file, line) = (path.to_owned(), crate::scene::validate::locate(&src, key));
        move |source| LabError::ModelRejected {
            file,
            key: key.to_owned(),
            line,
            rule,
            source: Box::new(source),
        }
    };
    twin_estimation::kalman::check(&initial, "initial estimate").map_err(rejected(
        "initial.covariance",
        "must be finite, symmetric PSD: ",
    ))?;
    let cont = ContinuousModel::second_order(
        model.natural_freq_hz,
        model.damping_ratio,
        model.gain_rad_per_v,
        model.input_noise_psd_v2_s,
    )
    .map_err(rejected("natural_freq_hz", ""))?;
    // Same expression as `Timing::tick_s`, so a scene's export is bit-exact.
    let tick_s = model.sample_period_s / f64::from(model.ticks_per_sample);
    let config = AxisFilterConfig {
        model: cont,
        tick_s,
        ticks_per_sample: model.ticks_per_sample,
        c_analog: Row::<2>::new(1.0, 0.0),
        r_analog: model.analog_noise_std_rad.powi(2),
        c_threshold: Row::<2>::new(1.0, 0.0),
        update,
    };
    let time = TimeBase {
        tick_s,
        tolerance_ticks: model.time_tolerance_ticks,
    };
    let states = offset_states(&model, &bad)?;
    Ok(LoadedModel {
        model,
        config,
        initial,
        time,
        states,
    })
}

/// The states of `model` beyond `[θ, θ̇]` (`[input_bias]`, `[hysteresis]`),
/// validated; `bad` makes the error of a key.
fn offset_states(
    model: &LabModel,
    bad: &impl Fn(&str, String) -> LabError,
) -> Result<LabStates, LabError> {
    for (o, table) in [
        (&model.input_bias, "input_bias"),
        (&model.hysteresis, "hysteresis"),
    ] {
        let Some(o) = o else { continue };
        for (v, key) in [
            (o.walk_psd_v2_per_s, "walk_psd_v2_per_s"),
            (o.initial_std_v, "initial_std_v"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(
                    &format!("{table}.{key}"),
                    format!("must be finite and >= 0 (got {v})"),
                ));
            }
        }
    }
    Ok(match (model.input_bias, model.hysteresis) {
        (None, None) => LabStates::Axis,
        (Some(bias), None) => LabStates::InputBias(bias),
        (Some(bias), Some(hysteresis)) => LabStates::Hysteresis { bias, hysteresis },
        (None, Some(_)) => {
            return Err(bad(
                "hysteresis",
                "needs [input_bias] as well: the hysteresis filter's state is \
                 [θ, θ̇, b, z] (add [input_bias] with walk_psd_v2_per_s and initial_std_v)"
                    .to_owned(),
            ));
        }
    })
}

/// `model.toml` text (floats in Rust's shortest round-trip `Debug` form, a
/// valid TOML float that parses back to the same bits).
pub fn model_toml(m: &LabModel) -> String {
    let levels: Vec<String> = m
        .thresholds
        .levels_rad
        .iter()
        .map(|l| format!("{l:?}"))
        .collect();
    let c = m.initial.covariance;
    format!(
        "# twin lab model of one axis (see twin/src/lab/formats.rs)\n\
         natural_freq_hz = {:?}\n\
         damping_ratio = {:?}\n\
         gain_rad_per_v = {:?}\n\
         sample_period_s = {:?}\n\
         ticks_per_sample = {}\n\
         analog_noise_std_rad = {:?}\n\
         input_noise_psd_v2_s = {:?}\n\
         update = \"{}\"\n\
         time_tolerance_ticks = {:?}\n\
         \n\
         [thresholds]\n\
         levels_rad = [{}]\n\
         \n\
         [initial]\n\
         state = [{:?}, {:?}]\n\
         covariance = [[{:?}, {:?}], [{:?}, {:?}]]\n",
        m.natural_freq_hz,
        m.damping_ratio,
        m.gain_rad_per_v,
        m.sample_period_s,
        m.ticks_per_sample,
        m.analog_noise_std_rad,
        m.input_noise_psd_v2_s,
        m.update,
        m.time_tolerance_ticks,
        levels.join(", "),
        m.initial.state[0],
        m.initial.state[1],
        c[0][0],
        c[0][1],
        c[1][0],
        c[1][1],
    ) + &offset_tables(m)
}

/// The `[input_bias]` and `[hysteresis]` tables of `m` (empty without).
fn offset_tables(m: &LabModel) -> String {
    let mut out = String::new();
    for (o, table) in [(&m.input_bias, "input_bias"), (&m.hysteresis, "hysteresis")] {
        if let Some(o) = o {
            out += &format!(
                "\n[{table}]\nwalk_psd_v2_per_s = {:?}\ninitial_std_v = {:?}\n",
                o.walk_psd_v2_per_s, o.initial_std_v
            );
        }
    }
    out
}
