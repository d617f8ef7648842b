//! The interval calibration against record length (`calibration.record_s`):
//! `calibration_record.csv` and a log-log figure `calibration_record.png`
//! drawn here (no plotting dependency: an RGB raster written as a PNG by a
//! minimal fixed-Huffman deflate).
//!
//! The figure: abscissa record length, 0.03 … 10 s; ordinate RMS true gain
//! error, 1 … 10⁴ ppm; both logarithmic, grey lines at every decade (and at
//! 0.1, 0.3, 1, 3 s). One line per (case, update, method) on the detected
//! crossings: intervals in blue, recursive in orange; the true-crossing
//! (`true_rates`) rows in light blue / light orange; the method's own stated
//! σ as dots of the row's colour; and in black the line `∝ 1/√T` through the
//! intervals rows' mean at their shortest record.

use std::fmt::Write as _;
use std::path::Path;

use crate::io::output::write_atomic;
use crate::scene::Scene;
use crate::study::calibrate::{CalibrationMethod, CalibrationRow, CalibrationSource};

/// Writes `calibration_record.csv` and `.png` in `dir` when the rows hold any
/// `calibration.record_s` prefix (nothing otherwise).
///
/// # Errors
/// The file system's.
pub fn write(dir: &Path, s: &Scene, rows: &[CalibrationRow]) -> std::io::Result<()> {
    let rec: Vec<&CalibrationRow> = rows
        .iter()
        .filter(|r| r.requested_record_s.is_some())
        .collect();
    if rec.is_empty() {
        return Ok(());
    }
    let all: Vec<&CalibrationRow> = rows.iter().collect();
    write_atomic(&dir.join("calibration_record.csv"), csv(s, &all).as_bytes())?;
    write_atomic(&dir.join("calibration_record.png"), &figure(&rec))
}

/// The CSV: one line per calibration row (the whole-run rows with an empty
/// `requested_s`, `record_s` = the run for two-point and WLS), with the
/// scene settings the README table varies.
fn csv(s: &Scene, rows: &[&CalibrationRow]) -> String {
    let mut t = String::from(
        "scene,plant,sensor,clock_hz,levels_deg,disturbance,hysteresis_fraction,case,update,method,source,requested_s,record_s,seeds,gain_error_ppm,gain_mean_error_ppm,gain_stated_std_ppm\n",
    );
    let plant = s.stage.as_ref().map_or_else(
        || "modal".to_owned(),
        |st| format!("{:?}", st.plant).to_lowercase(),
    );
    let levels: Vec<String> = s
        .thresholds
        .levels_rad
        .iter()
        .map(|l| format!("{:.3}", l.to_degrees()))
        .collect();
    let dist = s.disturbance.random_fraction > 0.0 || s.disturbance.periodic_fraction > 0.0;
    for r in rows {
        let _ = writeln!(
            t,
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.6},{},{:.3},{:.3},{}",
            s.name,
            plant,
            format!("{:?}", s.thresholds.sensor).to_lowercase(),
            1.0 / s.timing.tick_s(),
            levels.join(" "),
            if dist { "on" } else { "off" },
            s.plant.hysteresis_fraction,
            r.case,
            r.update.name(),
            r.method.name(),
            r.source.name(),
            r.requested_record_s
                .map_or_else(String::new, |v| v.to_string()),
            r.record_s,
            r.seeds,
            r.gain_error_ppm,
            r.gain_mean_error_ppm,
            r.gain_stated_std_ppm
                .map_or_else(String::new, |v| format!("{v:.3}")),
        );
    }
    t
}

/// Figure width [px] (also the sweep figures', [`crate::io::sweep::figure`]).
pub(crate) const W: usize = 640;
/// Figure height [px].
pub(crate) const H: usize = 480;
const X0: f64 = 0.03;
const X1: f64 = 10.0;
const Y0: f64 = 1.0;
const Y1: f64 = 1.0e4;
const MARGIN: f64 = 40.0;

/// Pixel of `(record_s, ppm)`.
fn px(x: f64, y: f64) -> (f64, f64) {
    let fx = (x.ln() - X0.ln()) / (X1.ln() - X0.ln());
    let fy = (y.ln() - Y0.ln()) / (Y1.ln() - Y0.ln());
    (
        MARGIN + fx * (W as f64 - 2.0 * MARGIN),
        H as f64 - MARGIN - fy * (H as f64 - 2.0 * MARGIN),
    )
}

/// An RGB8 raster of `W × H` pixels on which the figures are drawn.
pub(crate) struct Canvas(pub(crate) Vec<u8>);

impl Canvas {
    /// A square dot of half-width `r` pixels.
    pub(crate) fn dot(&mut self, x: f64, y: f64, c: [u8; 3], r: i64) {
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                let (u, v) = (cx + dx, cy + dy);
                if u >= 0 && v >= 0 && (u as usize) < W && (v as usize) < H {
                    let i = 3 * (v as usize * W + u as usize);
                    self.0[i..i + 3].copy_from_slice(&c);
                }
            }
        }
    }

    /// A line from `a` to `b`, dashed or solid.
    pub(crate) fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3], dash: bool) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            if dash && (k / 6) % 2 == 1 {
                continue;
            }
            let f = k as f64 / n as f64;
            self.dot(a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1), c, 0);
        }
    }
}

/// The figure of the module doc, PNG-encoded.
fn figure(rows: &[&CalibrationRow]) -> Vec<u8> {
    let mut c = Canvas(vec![255; 3 * W * H]);
    let grey = [200, 200, 200];
    for d in [0.03, 0.1, 0.3, 1.0, 3.0, 10.0] {
        c.line(px(d, Y0), px(d, Y1), grey, false);
    }
    for e in 0..=4 {
        let y = 10f64.powi(e);
        c.line(px(X0, y), px(X1, y), grey, false);
    }
    let mut groups: Vec<(String, Vec<&CalibrationRow>)> = Vec::new();
    for r in rows {
        let key = format!(
            "{} {} {} {}",
            r.case,
            r.update.name(),
            r.method.name(),
            r.source.name()
        );
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    for (_, g) in &mut groups {
        g.sort_by(|a, b| a.record_s.total_cmp(&b.record_s));
        let color = match (g[0].method, g[0].source) {
            (CalibrationMethod::Recursive, CalibrationSource::Estimate) => [230, 120, 0],
            (CalibrationMethod::Recursive, CalibrationSource::TrueRates) => [250, 200, 140],
            (_, CalibrationSource::Estimate) => [0, 90, 200],
            (_, CalibrationSource::TrueRates) => [140, 190, 250],
        };
        let ok = |r: &&&CalibrationRow| r.record_s > 0.0 && r.gain_error_ppm > 0.0;
        let pts: Vec<(f64, f64)> = g
            .iter()
            .filter(ok)
            .map(|r| px(r.record_s, r.gain_error_ppm.clamp(Y0, Y1)))
            .collect();
        for w in pts.windows(2) {
            c.line(w[0], w[1], color, false);
        }
        for p in &pts {
            c.dot(p.0, p.1, color, 2);
        }
        for r in g.iter().filter(|r| ok(r)) {
            if let Some(sd) = r.gain_stated_std_ppm.filter(|v| *v > 0.0) {
                let p = px(r.record_s, sd.clamp(Y0, Y1));
                c.dot(p.0 + 4.0, p.1, color, 1);
            }
        }
    }
    let first: Vec<&&CalibrationRow> = rows
        .iter()
        .filter(|r| {
            r.method == CalibrationMethod::Intervals && r.source == CalibrationSource::Estimate
        })
        .collect();
    if let Some(t0) = first
        .iter()
        .map(|r| r.record_s)
        .filter(|t| *t > 0.0)
        .reduce(f64::min)
    {
        let at: Vec<f64> = first
            .iter()
            .filter(|r| r.record_s == t0)
            .map(|r| r.gain_error_ppm)
            .collect();
        let e0 = at.iter().sum::<f64>() / at.len().max(1) as f64;
        if e0 > 0.0 {
            let y = |t: f64| (e0 * (t0 / t).sqrt()).clamp(Y0, Y1);
            c.line(px(X0, y(X0)), px(X1, y(X1)), [0, 0, 0], true);
        }
    }
    png_rgb(W, H, &c.0)
}

/// An RGB8 image as a PNG: one fixed-Huffman deflate block whose only
/// matches repeat the previous pixel or the row above (RFC 1951), enough for
/// a plot on a white ground.
pub(crate) fn png_rgb(w: usize, h: usize, rgb: &[u8]) -> Vec<u8> {
    let mut raw = Vec::with_capacity(h * (3 * w + 1));
    for row in rgb.chunks(3 * w) {
        raw.push(0);
        raw.extend_from_slice(row);
    }
    let mut z = vec![0x78, 0x01];
    z.extend_from_slice(&deflate_fixed(&raw, &[3, 3 * w + 1]));
    let (mut a, mut bb) = (1u32, 0u32);
    for &x in &raw {
        a = (a + u32::from(x)) % 65_521;
        bb = (bb + a) % 65_521;
    }
    z.extend_from_slice(&((bb << 16) | a).to_be_bytes());
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&(w as u32).to_be_bytes());
    ihdr.extend_from_slice(&(h as u32).to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &z);
    chunk(&mut out, b"IEND", &[]);
    out
}

/// LSB-first bit writer of deflate.
struct Bits {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl Bits {
    fn put(&mut self, value: u32, bits: u32) {
        self.acc |= u64::from(value) << self.n;
        self.n += bits;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }

    /// A Huffman code, most significant bit first.
    fn code(&mut self, code: u32, bits: u32) {
        let rev = code.reverse_bits() >> (32 - bits);
        self.put(rev, bits);
    }

    fn literal(&mut self, sym: u32) {
        match sym {
            0..=143 => self.code(0x30 + sym, 8),
            144..=255 => self.code(0x190 + sym - 144, 9),
            256..=279 => self.code(sym - 256, 7),
            _ => self.code(0xc0 + sym - 280, 8),
        }
    }
}

/// Length base values of codes 257..=285 (RFC 1951 3.2.5).
const LEN_BASE: [u32; 29] = [
    3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131,
    163, 195, 227, 258,
];
const LEN_EXTRA: [u32; 29] = [
    0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
];
const DIST_BASE: [u32; 30] = [
    1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537,
    2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577,
];
const DIST_EXTRA: [u32; 30] = [
    0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13,
    13,
];

/// One final fixed-Huffman block of `data`, greedy matches at the given
/// distances only (each ≤ 32768).
fn deflate_fixed(data: &[u8], distances: &[usize]) -> Vec<u8> {
    let mut b = Bits {
        out: Vec::new(),
        acc: 0,
        n: 0,
    };
    b.put(1, 1);
    b.put(1, 2);
    let mut i = 0;
    while i < data.len() {
        let mut best = (0usize, 0usize);
        for &d in distances {
            if d <= i {
                let mut l = 0;
                while l < 258 && i + l < data.len() && data[i + l] == data[i + l - d] {
                    l += 1;
                }
                if l > best.0 {
                    best = (l, d);
                }
            }
        }
        if best.0 >= 3 {
            let (len, dist) = (best.0 as u32, best.1 as u32);
            let k = LEN_BASE.iter().rposition(|&v| v <= len).unwrap_or(0);
            b.literal(257 + k as u32);
            b.put(len - LEN_BASE[k], LEN_EXTRA[k]);
            let j = DIST_BASE.iter().rposition(|&v| v <= dist).unwrap_or(0);
            b.code(j as u32, 5);
            b.put(dist - DIST_BASE[j], DIST_EXTRA[j]);
            i += best.0;
        } else {
            b.literal(u32::from(data[i]));
            i += 1;
        }
    }
    b.literal(256);
    if b.n > 0 {
        b.out.push(b.acc as u8);
    }
    b.out
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let mut crc = 0xffff_ffffu32;
    for &b in kind.iter().chain(data) {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    out.extend_from_slice(&(!crc).to_be_bytes());
}
