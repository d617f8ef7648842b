//! The sweep's figures: for each swept key, `figure_<key>.png`, the plan's
//! metric (mean over seeds, ± one standard error as a vertical bar) against
//! the key's value, one line per figure row and per combination of the
//! other keys' values (a grid; one line per row for an axes design, one
//! scatter per row for random and Latin-hypercube designs); `figures.json` gives each figure's axes and each
//! line's row, other keys and colour (the PNGs carry no text).
//!
//! Drawn with the raster of [`crate::io::calibration_record`]. An axis is
//! logarithmic when the key is `log = true` (x) or every mean is positive
//! (y), with grey lines at every decade; a linear axis has grey lines at
//! tenths of its range. A key with a non-numeric value has no figure.

use std::path::Path;

use serde::Serialize;

use crate::io::calibration_record::{Canvas, H, W, png_rgb};
use crate::io::output::write_atomic;
use crate::study::sweep::design::DesignKind;
use crate::study::sweep::spec::Plan;
use crate::study::sweep::table::SummaryLine;

const MARGIN: f64 = 40.0;

/// Line colours, in line order (cycled).
const PALETTE: [[u8; 3]; 8] = [
    [0, 90, 200],
    [230, 120, 0],
    [0, 150, 70],
    [200, 30, 40],
    [130, 60, 180],
    [120, 80, 40],
    [220, 80, 160],
    [90, 90, 90],
];

/// One axis: range and scale.
#[derive(Debug, Clone, Copy, Serialize)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Axis {
    /// The axis over `v` (finite values): decades for a log axis, the
    /// range padded by 5 % for a linear one.
    fn over(v: &[f64], log: bool) -> Self {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if log {
            let (a, b) = (lo.log10().floor(), hi.log10().ceil());
            let b = if b <= a { a + 1.0 } else { b };
            return Self {
                lo: 10f64.powf(a),
                hi: 10f64.powf(b),
                log,
            };
        }
        let pad = if hi > lo {
            0.05 * (hi - lo)
        } else {
            0.5 * lo.abs().max(1.0)
        };
        Self {
            lo: lo - pad,
            hi: hi + pad,
            log,
        }
    }

    /// The fraction of the axis at `x`.
    fn frac(&self, x: f64) -> f64 {
        if self.log {
            (x.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (x - self.lo) / (self.hi - self.lo)
        }
    }

    /// Grid line positions.
    fn grid(&self) -> Vec<f64> {
        if self.log {
            let (a, b) = (
                self.lo.log10().round() as i32,
                self.hi.log10().round() as i32,
            );
            (a..=b).map(|e| 10f64.powi(e)).collect()
        } else {
            (0..=10)
                .map(|i| self.lo + f64::from(i) / 10.0 * (self.hi - self.lo))
                .collect()
        }
    }
}

/// One line of a figure.
#[derive(Debug, Clone, Serialize)]
struct Line {
    row: String,
    /// The other keys' values along this line (`key=value`).
    others: Vec<String>,
    color: [u8; 3],
    /// Points not joined (random and Latin-hypercube designs: the other
    /// keys differ at every point, so the figure is a scatter per row).
    scatter: bool,
    /// `(x, mean, se)` in ascending x.
    points: Vec<(f64, f64, Option<f64>)>,
}

/// One figure's description in `figures.json`.
#[derive(Debug, Clone, Serialize)]
struct Figure {
    key: String,
    file: String,
    metric: String,
    x: Axis,
    y: Axis,
    lines: Vec<Line>,
}

/// The file name of key `k`'s figure.
fn file_name(k: &str) -> String {
    let slug: String = k
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("figure_{slug}.png")
}

/// The lines of key `k`'s figure; `None` when a value of the key is not a number.
fn lines(plan: &Plan, k: usize, s: &[SummaryLine]) -> Option<Vec<Line>> {
    let mut rows: Vec<&str> = Vec::new();
    for l in s.iter().filter(|l| l.metric == plan.metric) {
        let shown = if plan.figure_rows.is_empty() {
            l.row.starts_with("rows/")
        } else {
            plan.figure_rows.contains(&l.row)
        };
        if shown && !rows.contains(&l.row.as_str()) {
            rows.push(&l.row);
        }
    }
    let scatter = matches!(plan.design, DesignKind::Random | DesignKind::Lhs);
    let mut out: Vec<Line> = Vec::new();
    for row in rows {
        for l in s.iter().filter(|l| l.metric == plan.metric && l.row == row) {
            let pt = plan.points.get(l.point)?;
            let Some(x) = &pt[k] else { continue };
            let x: f64 = x.parse().ok()?;
            let Some(mean) = l.mean.filter(|m| m.is_finite()) else {
                continue;
            };
            let others: Vec<String> = plan
                .keys
                .iter()
                .zip(pt)
                .enumerate()
                .filter(|(j, _)| *j != k && !scatter)
                .map(|(_, (key, v))| format!("{key}={}", v.as_deref().unwrap_or("(scene)")))
                .collect();
            match out.iter_mut().find(|c| c.row == row && c.others == others) {
                Some(c) => c.points.push((x, mean, l.se)),
                None => out.push(Line {
                    row: row.to_owned(),
                    others,
                    color: PALETTE[out.len() % PALETTE.len()],
                    scatter,
                    points: vec![(x, mean, l.se)],
                }),
            }
        }
    }
    for c in &mut out {
        c.points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    Some(out)
}

/// Draw one figure.
fn draw(f: &Figure) -> Vec<u8> {
    let mut c = Canvas(vec![255; 3 * W * H]);
    let px = |x: f64, y: f64| {
        (
            MARGIN + f.x.frac(x) * (W as f64 - 2.0 * MARGIN),
            H as f64 - MARGIN - f.y.frac(y) * (H as f64 - 2.0 * MARGIN),
        )
    };
    let grey = [200, 200, 200];
    for gx in f.x.grid() {
        c.line(px(gx, f.y.lo), px(gx, f.y.hi), grey, false);
    }
    for gy in f.y.grid() {
        c.line(px(f.x.lo, gy), px(f.x.hi, gy), grey, false);
    }
    let clamp = |y: f64| y.clamp(f.y.lo, f.y.hi);
    for l in &f.lines {
        let pts: Vec<(f64, f64)> = l.points.iter().map(|p| px(p.0, clamp(p.1))).collect();
        if !l.scatter {
            for w in pts.windows(2) {
                c.line(w[0], w[1], l.color, false);
            }
        }
        for (p, (x, m, se)) in pts.iter().zip(&l.points) {
            c.dot(p.0, p.1, l.color, 2);
            if let Some(se) = se.filter(|v| *v > 0.0) {
                let lo = if f.y.log {
                    (m - se).max(f.y.lo)
                } else {
                    m - se
                };
                c.line(px(*x, clamp(lo)), px(*x, clamp(m + se)), l.color, false);
            }
        }
    }
    png_rgb(W, H, &c.0)
}

/// Write every key's figure and `figures.json` into `dir`.
pub fn write(dir: &Path, plan: &Plan, s: &[SummaryLine]) -> std::io::Result<()> {
    let mut figures = Vec::new();
    for (k, key) in plan.keys.iter().enumerate() {
        let Some(lines) = lines(plan, k, s) else {
            continue;
        };
        let xs: Vec<f64> = lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.0))
            .collect();
        let ys: Vec<f64> = lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1))
            .collect();
        if xs.is_empty() {
            continue;
        }
        let x_log = plan.log_keys.get(k).copied().unwrap_or(false) && xs.iter().all(|x| *x > 0.0);
        let f = Figure {
            key: key.clone(),
            file: file_name(key),
            metric: plan.metric.clone(),
            x: Axis::over(&xs, x_log),
            y: Axis::over(&ys, ys.iter().all(|y| *y > 0.0)),
            lines,
        };
        write_atomic(&dir.join(&f.file), &draw(&f))?;
        figures.push(f);
    }
    let text = serde_json::to_string_pretty(&figures).map_err(std::io::Error::other)?;
    write_atomic(&dir.join("figures.json"), text.as_bytes())
}
