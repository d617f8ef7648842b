//! Generated lab Parquet files (issue 16) through the same streamed readers
//! as the CSV ones (`twin::lab::formats`, `analog.parquet`, `events.parquet`):
//! tables that are valid or nearly valid (a wrong, missing, extra or
//! reordered column; a type that cannot hold the values; nulls; NaN, inf, a
//! negative or huge tick; time going back; an unknown sensor; a wrong level;
//! several row groups), written by the arrow writer, then, one file in three,
//! damaged as a disk or a transfer would damage it (cut short, bytes flipped,
//! a block overwritten). No input may panic; every error names the file
//! first, and where it has a row (`file:N:`), N lies in 1..=rows+1.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    ArrayRef, BooleanArray, Float32Array, Float64Array, Int8Array, Int32Array, Int64Array,
    RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::file::properties::WriterProperties;
use twin::lab::formats::{AnalogReader, EventReader, LabError, TimeBase};

use crate::robust::inputs::Gen;

/// Generated files per reader.
pub(crate) const PARQUET_CASES_PER_READER: u64 = 10_000;

const BASE: TimeBase = TimeBase {
    tick_s: 2.5e-6,
    tolerance_ticks: 0.01,
};
const LEVELS: [f64; 2] = [0.0035, 0.0113];

/// What a column is for (its right name and values).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Tick,
    Seconds,
    Sensor,
    Level,
    Direction,
    /// The analog file's `y_rad`.
    Angle,
    /// The analog file's `u_v`.
    Input,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Self::Tick => "tick",
            Self::Seconds => "time_s",
            Self::Sensor => "sensor",
            Self::Level => "level_rad",
            Self::Direction => "direction",
            Self::Angle => "y_rad",
            Self::Input => "u_v",
        }
    }
}

/// A value before it is given a column type.
#[derive(Debug, Clone, Copy)]
enum Value {
    Null,
    Int(i64),
    Float(f64),
}

/// A plausible value (60 in 61), or a broken one.
fn value(g: &mut Gen, kind: Kind, tick: &mut u64) -> Value {
    if g.weighted(&[60, 1]) == 1 {
        return match g.below(7) {
            0 => Value::Null,
            1 => Value::Float(f64::NAN),
            2 => Value::Float(*g.pick(&[f64::INFINITY, f64::NEG_INFINITY])),
            3 => Value::Int(-1 - g.u64_below(1000) as i64),
            4 => Value::Int(g.i64()),
            5 => Value::Float(g.any_f64()),
            _ => Value::Float(1.5),
        };
    }
    match kind {
        Kind::Tick | Kind::Seconds => {
            if g.chance(0.95) {
                *tick += g.u64_below(400);
            } else {
                *tick = tick.saturating_sub(g.u64_below(50));
            }
            if kind == Kind::Tick {
                Value::Int(*tick as i64)
            } else {
                let off = if g.chance(0.95) { 0.0 } else { 1e-6 };
                Value::Float(*tick as f64 * 2.5e-6 + off)
            }
        }
        // Wrong ones one row in 30 or so per column, so that many files are
        // read to the end.
        Kind::Sensor => {
            let known = g.chance(0.97);
            Value::Int(g.below(if known { 2 } else { 4 }) as i64)
        }
        Kind::Level if g.chance(0.97) => Value::Float(*g.pick(&[0.0035, 0.0113, 0.0035000001])),
        Kind::Level => Value::Float(*g.pick(&[0.005, 0.0035001])),
        Kind::Direction if g.chance(0.97) => Value::Int(*g.pick(&[1, -1])),
        Kind::Direction => Value::Int(*g.pick(&[0, 2])),
        Kind::Angle | Kind::Input => Value::Float(g.unit() * 0.02 - 0.01),
    }
}

/// A column of `values` as `t` (values that do not fit become nulls or
/// wrap, as a careless converter would make them).
fn array(t: &DataType, values: &[Value]) -> ArrayRef {
    let f = |v: &Value| match *v {
        Value::Null => None,
        Value::Int(i) => Some(i as f64),
        Value::Float(x) => Some(x),
    };
    let i = |v: &Value| match *v {
        Value::Null => None,
        Value::Int(i) => Some(i),
        Value::Float(x) if x.is_finite() => Some(x as i64),
        Value::Float(_) => None,
    };
    match t {
        DataType::Float64 => Arc::new(values.iter().map(f).collect::<Float64Array>()),
        DataType::Float32 => Arc::new(
            values
                .iter()
                .map(|v| f(v).map(|x| x as f32))
                .collect::<Float32Array>(),
        ),
        DataType::Int64 => Arc::new(values.iter().map(i).collect::<Int64Array>()),
        DataType::Int32 => Arc::new(
            values
                .iter()
                .map(|v| i(v).map(|x| x as i32))
                .collect::<Int32Array>(),
        ),
        DataType::Int8 => Arc::new(
            values
                .iter()
                .map(|v| i(v).map(|x| x as i8))
                .collect::<Int8Array>(),
        ),
        DataType::UInt32 => Arc::new(
            values
                .iter()
                .map(|v| i(v).map(|x| x as u32))
                .collect::<UInt32Array>(),
        ),
        DataType::UInt64 => Arc::new(
            values
                .iter()
                .map(|v| i(v).map(|x| x as u64))
                .collect::<UInt64Array>(),
        ),
        DataType::Boolean => Arc::new(
            values
                .iter()
                .map(|v| i(v).map(|x| x != 0))
                .collect::<BooleanArray>(),
        ),
        _ => Arc::new(
            values
                .iter()
                .map(|v| f(v).map(|x| x.to_string()))
                .collect::<StringArray>(),
        ),
    }
}

/// The column type: a right one mostly, else one that cannot hold it.
fn column_type(g: &mut Gen, kind: Kind) -> DataType {
    if g.chance(0.05) {
        return g.pick(&[DataType::Utf8, DataType::Boolean]).clone();
    }
    match kind {
        Kind::Tick | Kind::Sensor | Kind::Direction => g
            .pick(&[
                DataType::UInt64,
                DataType::Int64,
                DataType::Int32,
                DataType::UInt32,
                DataType::Int8,
            ])
            .clone(),
        _ => g
            .pick(&[
                DataType::Float64,
                DataType::Float64,
                DataType::Float64,
                DataType::Float64,
                DataType::Float32,
                DataType::Int64,
            ])
            .clone(),
    }
}

/// A table's file bytes (`rows` set to its row count) and whether they
/// were damaged after writing.
fn file(g: &mut Gen, kinds: &[Kind], rows: &mut usize) -> (Vec<u8>, bool) {
    let time = if g.chance(0.5) {
        Kind::Tick
    } else {
        Kind::Seconds
    };
    let mut cols: Vec<(String, Kind)> = std::iter::once(time)
        .chain(kinds.iter().copied())
        .map(|k| (k.name().to_owned(), k))
        .collect();
    match g.weighted(&[24, 1, 1, 1, 1]) {
        0 => {}
        1 => {
            let i = g.below(cols.len());
            cols.remove(i);
        }
        2 => cols.push(("extra".to_owned(), Kind::Angle)),
        3 => {
            let last = cols.len() - 1;
            cols.swap(0, last);
        }
        _ => {
            let i = g.below(cols.len());
            cols[i].0 = g.ascii(6);
        }
    }
    *rows = g.below(40);
    let mut tick = 0;
    let mut values: Vec<Vec<Value>> = vec![Vec::with_capacity(*rows); cols.len()];
    for _ in 0..*rows {
        let mut sensor = None;
        for (c, (_, k)) in cols.iter().enumerate() {
            let mut v = value(g, *k, &mut tick);
            match (*k, v, sensor) {
                (Kind::Sensor, Value::Int(i @ 0..=1), _) => sensor = Some(i as usize),
                // Mostly the level of the row's sensor.
                (Kind::Level, Value::Float(_), Some(i)) if g.chance(0.97) => {
                    v = Value::Float(LEVELS[i]);
                }
                _ => {}
            }
            values[c].push(v);
        }
    }
    let types: Vec<DataType> = cols.iter().map(|(_, k)| column_type(g, *k)).collect();
    let fields: Vec<Field> = cols
        .iter()
        .zip(&types)
        .map(|((n, _), t)| Field::new(n, t.clone(), true))
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let arrays: Vec<ArrayRef> = types
        .iter()
        .zip(&values)
        .map(|(t, v)| array(t, v))
        .collect();
    let props = WriterProperties::builder()
        .set_max_row_group_row_count(Some(1 + g.below(16)))
        .build();
    let mut bytes = Vec::new();
    let mut w = ArrowWriter::try_new(&mut bytes, schema.clone(), Some(props)).unwrap();
    if !cols.is_empty() {
        w.write(&RecordBatch::try_new(schema, arrays).unwrap())
            .unwrap();
    }
    w.close().unwrap();
    let damaged = g.chance(1.0 / 3.0);
    if damaged {
        let n = bytes.len();
        match g.below(3) {
            0 => bytes.truncate(g.below(n)),
            1 => {
                for _ in 0..1 + g.below(4) {
                    let i = g.below(n);
                    bytes[i] ^= 1 << g.below(8);
                }
            }
            _ => {
                let at = g.below(n);
                let block = g.bytes(32);
                for (i, b) in block.into_iter().enumerate() {
                    if let Some(x) = bytes.get_mut(at + i) {
                        *x = b;
                    }
                }
            }
        }
    }
    (bytes, damaged)
}

/// The error names the file first, and a row in range where it has one.
fn check_error(e: &LabError, path: &Path, rows: usize) {
    let text = e.to_string();
    let file = path.display().to_string();
    let rest = text
        .strip_prefix(&file)
        .unwrap_or_else(|| panic!("error does not start with the file: {text}"));
    assert!(rest.starts_with(':'), "{text}");
    let row: Option<u64> = rest[1..].split(':').next().and_then(|n| n.parse().ok());
    if let Some(n) = row {
        assert!(n >= 1 && n <= rows as u64 + 1, "row {n} of {rows}: {text}");
    }
    if matches!(e, LabError::Value { .. } | LabError::NonMonotonic { .. }) {
        assert!(row.is_some(), "a value error without its row: {text}");
    }
}

/// Counts of how the generated files ended.
#[derive(Debug, Default)]
struct Outcomes {
    read: u64,
    rows: usize,
    rejected_intact: u64,
    rejected_damaged: u64,
    read_damaged: u64,
}

fn run_reader(
    name: &str,
    salt: u64,
    kinds: &[Kind],
    read: impl Fn(&Path) -> Result<usize, LabError>,
) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let mut out = Outcomes::default();
    for case in 0..PARQUET_CASES_PER_READER {
        let mut g = Gen::case(salt << 40 | case);
        let mut rows = 0;
        let (bytes, damaged) = file(&mut g, kinds, &mut rows);
        std::fs::write(&path, &bytes).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| read(&path)))
            .unwrap_or_else(|_| panic!("{name} case {case} panicked (damaged: {damaged})"));
        match r {
            Ok(n) => {
                out.read += 1;
                out.rows += n;
                out.read_damaged += u64::from(damaged);
            }
            Err(e) => {
                check_error(&e, &path, rows);
                if damaged {
                    out.rejected_damaged += 1;
                } else {
                    out.rejected_intact += 1;
                }
            }
        }
    }
    eprintln!("{name}: {PARQUET_CASES_PER_READER} files generated: {out:?}");
    assert!(out.read > 0 && out.rows > 0, "{out:?}");
    assert!(
        out.rejected_intact > 0 && out.rejected_damaged > 0,
        "{out:?}"
    );
}

#[test]
fn generated_analog_parquet_never_panics_and_every_error_names_the_file() {
    run_reader("analog.parquet", 4, &[Kind::Angle, Kind::Input], |path| {
        let mut r = AnalogReader::open(path, BASE)?;
        let mut n = 0;
        while let Some(row) = r.next_row()? {
            assert!(row.y_rad.is_finite() && row.u_v.is_finite());
            n += 1;
        }
        Ok(n)
    });
}

#[test]
fn generated_event_parquet_never_panics_and_every_error_names_the_file() {
    run_reader(
        "events.parquet",
        5,
        &[Kind::Sensor, Kind::Level, Kind::Direction],
        |path| {
            let mut r = EventReader::open(path, BASE, LEVELS.to_vec())?;
            let mut n = 0;
            while let Some(row) = r.next_row()? {
                assert!(LEVELS.contains(&row.level_rad) && row.direction.abs() == 1);
                n += 1;
            }
            Ok(n)
        },
    );
}
