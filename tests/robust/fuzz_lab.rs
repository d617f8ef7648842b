//! Generated lab CSV files (issue 16) through the streamed readers of
//! `twin::lab::formats` (`analog.csv`, `events.csv`): rows that are valid,
//! nearly valid (a bad number, NaN, a negative or huge tick, a missing or
//! extra column, time going back, an unknown sensor, a wrong level) and raw
//! bytes (invalid UTF-8 included), with `\n` or `\r\n` endings. No input may
//! panic; every error names the file and a line (`file:N:`, N between 1 and
//! the file's line count), and the reader stops at the first error.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use twin::lab::formats::{AnalogReader, EventReader, LabError, TimeBase};

use crate::robust::inputs::Gen;

/// Generated files per reader.
pub(crate) const CSV_CASES_PER_READER: u64 = 30_000;

const BASE: TimeBase = TimeBase {
    tick_s: 2.5e-6,
    tolerance_ticks: 0.01,
};
const LEVELS: [f64; 2] = [0.0035, 0.0113];

/// Which column a field is for.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Tick,
    Seconds,
    Sensor,
    Level,
    Direction,
    Float,
}

const BROKEN: &[&str] = &[
    "",
    " ",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "-1",
    "+5",
    "1e309",
    "0x1",
    "1.5",
    "18446744073709551616",
    "9e15",
    " 7 ",
    "\"3\"",
    "é",
    "1,2",
];

/// A field: a plausible value (30 in 32) or a broken one. Times mostly
/// increase from `*tick`, so that many files are read deep.
fn field(g: &mut Gen, kind: Kind, tick: &mut u64) -> Vec<u8> {
    match g.weighted(&[30, 1, 1]) {
        0 => match kind {
            Kind::Tick | Kind::Seconds if g.chance(0.9) => {
                *tick += g.u64_below(400);
                if matches!(kind, Kind::Tick) {
                    tick.to_string()
                } else {
                    // On the tick grid, or off it.
                    let off = if g.chance(0.95) { 0.0 } else { 1e-6 };
                    format!("{:?}", *tick as f64 * 2.5e-6 + off)
                }
            }
            Kind::Tick => g.u64_below(2_000_000).to_string(),
            Kind::Seconds => format!("{:?}", g.u64_below(200_000) as f64 * 2.5e-6),
            Kind::Sensor => {
                let known = g.chance(0.9);
                g.u64_below(if known { 2 } else { 4 }).to_string()
            }
            Kind::Level => (*g.pick(&[
                "0.0035",
                "0.0113",
                "0.0035",
                "0.0113",
                "0.0035000001",
                "0.005",
            ]))
            .to_owned(),
            Kind::Direction => (*g.pick(&["1", "-1", "1", "-1", "+1", "0"])).to_owned(),
            Kind::Float => format!("{:?}", g.any_f64()),
        }
        .into_bytes(),
        1 => g.pick(BROKEN).as_bytes().to_vec(),
        _ => g.bytes(6),
    }
}

/// A file: a header (usually right), rows of a time column and `kinds`
/// columns, line endings.
fn file(g: &mut Gen, kinds: &[Kind], headers: &[&str]) -> Vec<u8> {
    let mut out = match g.weighted(&[8, 1, 1]) {
        0 => (*g.pick(headers)).as_bytes().to_vec(),
        1 => b"tick , y_rad,u_v ".to_vec(),
        _ => g.bytes(16),
    };
    const ENDINGS: [&[u8]; 3] = [b"\n", b"\r\n", b"\n\n"];
    let nl = ENDINGS[g.below(ENDINGS.len())];
    let time = if g.chance(0.5) {
        Kind::Tick
    } else {
        Kind::Seconds
    };
    let mut tick = 0;
    for _ in 0..g.below(12) {
        out.extend_from_slice(nl);
        let row: Vec<Vec<u8>> = match g.weighted(&[40, 1, 1]) {
            0 => {
                let mut f = vec![field(g, time, &mut tick)];
                f.extend(kinds.iter().map(|&k| field(g, k, &mut tick)));
                f
            }
            1 => (0..1 + g.below(5))
                .map(|_| field(g, Kind::Float, &mut tick))
                .collect(),
            _ => vec![g.bytes(24)],
        };
        out.extend_from_slice(&row.join(&b","[..]));
    }
    if g.chance(0.5) {
        out.extend_from_slice(nl);
    }
    out
}

/// The error names the file and a line of it.
fn check_error(e: &LabError, path: &Path, bytes: &[u8]) {
    let text = e.to_string();
    let file = path.display().to_string();
    let rest = text
        .strip_prefix(&file)
        .unwrap_or_else(|| panic!("error does not start with the file: {text}"));
    let lines = bytes.split(|&c| c == b'\n').count() as u64;
    let line: Option<u64> = rest
        .strip_prefix(':')
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.parse().ok());
    match line {
        Some(n) => assert!(n >= 1 && n <= lines, "line {n} of {lines}: {text}"),
        None => panic!("no line in: {text}"),
    }
}

fn run_reader(
    name: &str,
    salt: u64,
    kinds: &[Kind],
    headers: &[&str],
    read: impl Fn(&Path) -> Result<usize, LabError>,
) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let (mut ok, mut err, mut rows) = (0u64, 0u64, 0usize);
    for case in 0..CSV_CASES_PER_READER {
        let mut g = Gen::case(salt << 40 | case);
        let bytes = file(&mut g, kinds, headers);
        std::fs::write(&path, &bytes).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| read(&path))).unwrap_or_else(|_| {
            panic!(
                "{name} case {case} panicked on {:?}",
                String::from_utf8_lossy(&bytes)
            )
        });
        match r {
            Ok(n) => {
                ok += 1;
                rows += n;
            }
            Err(e) => {
                check_error(&e, &path, &bytes);
                err += 1;
            }
        }
    }
    eprintln!(
        "{name}: {} files generated, {ok} read to the end ({rows} rows), {err} rejected",
        ok + err
    );
    assert_eq!(ok + err, CSV_CASES_PER_READER);
    assert!(ok > 0 && err > 0 && rows > 0, "{ok} read, {err} rejected");
}

#[test]
fn generated_analog_files_never_panic_and_every_error_names_file_and_line() {
    run_reader(
        "analog.csv",
        2,
        &[Kind::Float, Kind::Float],
        &["tick,y_rad,u_v", "time_s,y_rad,u_v"],
        |path| {
            let mut r = AnalogReader::open(path, BASE)?;
            let mut n = 0;
            while let Some(row) = r.next_row()? {
                assert!(row.y_rad.is_finite() && row.u_v.is_finite());
                n += 1;
            }
            Ok(n)
        },
    );
}

#[test]
fn generated_event_files_never_panic_and_every_error_names_file_and_line() {
    run_reader(
        "events.csv",
        3,
        &[Kind::Sensor, Kind::Level, Kind::Direction],
        &[
            "tick,sensor,level_rad,direction",
            "time_s,sensor,level_rad,direction",
        ],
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

// Issue 16 asks for at least 100,000 generated inputs in all.
const _: () = assert!(
    crate::robust::fuzz_scene::TEXT_CASES
        + crate::robust::fuzz_scene::OVERRIDE_CASES
        + 2 * CSV_CASES_PER_READER
        + 2 * crate::robust::fuzz_parquet::PARQUET_CASES_PER_READER
        >= 100_000
);
