//! `twin identify --sweep FILE`: the second-order model of one axis from a
//! recorded frequency sweep or free decay (the mathematics is
//! `twin_estimation::identify`).
//!
//! The file is a CSV with a required header, one of:
//! * `freq_hz,h_re_rad_per_v,h_im_rad_per_v`: a measured receptance
//!   `H = θ/u` (e.g. a stepped-sine sweep demodulated by a lock-in), strictly
//!   increasing frequencies, at least 6 points around the resonance. Identified
//!   by the circle fit and, as a cross-check, by least squares;
//! * `time_s,y_rad`: a free decay sampled uniformly (each step within 1 % of
//!   the mean step), at least 34 samples. Identified by Prony + nonlinear least
//!   squares; a decay has no input, hence no gain.

use std::path::Path;

use nalgebra::Complex;
use serde_json::json;
use twin_estimation::identify::{
    AxisIdentification, FrfPoint, circle_fit, free_decay, least_squares_frf,
};

use super::formats::LabError;

const FRF_HEADER: &str = "freq_hz,h_re_rad_per_v,h_im_rad_per_v";
const DECAY_HEADER: &str = "time_s,y_rad";

/// Identify the axis recorded in `path`: one result per method.
pub fn identify(path: &Path) -> Result<Vec<AxisIdentification>, LabError> {
    let src = std::fs::read_to_string(path).map_err(|source| LabError::Io {
        file: path.to_owned(),
        source,
    })?;
    let mut lines = src.lines();
    let header: String = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .collect::<Vec<_>>()
        .join(",");
    let columns: Vec<&str> = header.split(',').collect();
    let k = match header.as_str() {
        FRF_HEADER => 3,
        DECAY_HEADER => 2,
        _ => {
            return Err(LabError::Header {
                file: path.to_owned(),
                found: header,
                expected: format!(
                    "`{FRF_HEADER}` (a frequency response) or `{DECAY_HEADER}` (a free decay)"
                ),
            });
        }
    };
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (i, text) in lines.enumerate() {
        let line = i as u64 + 2;
        let fields: Vec<&str> = text.split(',').map(str::trim).collect();
        if fields.len() != k {
            return Err(LabError::Columns {
                file: path.to_owned(),
                line,
                found: fields.len(),
                expected: k,
                header: header.clone(),
            });
        }
        let mut row = Vec::with_capacity(k);
        for (c, f) in fields.iter().enumerate() {
            let v = f.parse::<f64>().ok().filter(|v| v.is_finite());
            let Some(v) = v else {
                return Err(LabError::Value {
                    file: path.to_owned(),
                    line,
                    column: c + 1,
                    name: columns.get(c).copied().unwrap_or("?").to_owned(),
                    text: (*f).to_owned(),
                    message: "must be a finite number".to_owned(),
                });
            };
            row.push(v);
        }
        if let Some(prev) = rows.last()
            && row[0].partial_cmp(&prev[0]) != Some(std::cmp::Ordering::Greater)
        {
            return Err(LabError::Value {
                file: path.to_owned(),
                line,
                column: 1,
                name: columns[0].to_owned(),
                text: fields[0].to_owned(),
                message: format!("must be strictly increasing (previous row: {})", prev[0]),
            });
        }
        rows.push(row);
    }
    let fail = |e: twin_estimation::EstimationError| LabError::Empty {
        file: path.to_owned(),
        message: format!("identification failed: {e}"),
    };
    if k == 3 {
        let pts: Vec<FrfPoint> = rows
            .iter()
            .map(|r| FrfPoint {
                freq_hz: r[0],
                h_rad_per_v: Complex::new(r[1], r[2]),
            })
            .collect();
        Ok(vec![
            circle_fit(&pts).map_err(fail)?,
            least_squares_frf(&pts).map_err(fail)?,
        ])
    } else {
        let n = rows.len();
        if n < 2 {
            return Err(fail(twin_estimation::EstimationError::InvalidParameter {
                name: "samples",
                reason: "a free decay needs samples".to_owned(),
            }));
        }
        let dt = (rows[n - 1][0] - rows[0][0]) / (n - 1) as f64;
        for (i, w) in rows.windows(2).enumerate() {
            if ((w[1][0] - w[0][0]) - dt).abs() > 0.01 * dt {
                return Err(LabError::Value {
                    file: path.to_owned(),
                    line: i as u64 + 3,
                    column: 1,
                    name: "time_s".to_owned(),
                    text: w[1][0].to_string(),
                    message: format!(
                        "a free decay must be sampled uniformly: step within 1 % of the mean {dt} s"
                    ),
                });
            }
        }
        let y: Vec<f64> = rows.iter().map(|r| r[1]).collect();
        Ok(vec![free_decay(&y, dt).map_err(fail)?])
    }
}

/// The results as JSON.
pub fn to_json(path: &Path, ids: &[AxisIdentification]) -> serde_json::Value {
    let est = |e: &twin_estimation::identify::Estimate| json!({"value": e.value, "std": e.std});
    json!({
        "sweep": path.display().to_string(),
        "uncertainty": "jackknife standard deviation (leave one point / group / block out)",
        "results": ids.iter().map(|i| json!({
            "method": i.method,
            "natural_freq_hz": est(&i.natural_freq_hz),
            "damping_ratio": est(&i.damping_ratio),
            "gain_rad_per_v": i.gain_rad_per_v.as_ref().map(est),
            "points_used": i.points_used,
            "residual_rms": i.residual_rms,
        })).collect::<Vec<_>>(),
    })
}

/// The results as a table.
pub fn table(ids: &[AxisIdentification]) -> String {
    let mut t = format!(
        "{:<14} {:>22} {:>24} {:>28} {:>7}\n",
        "method", "f_n [Hz]", "zeta", "gain [rad/V]", "points"
    );
    for i in ids {
        let g = i.gain_rad_per_v.map_or("-".to_owned(), |g| {
            format!("{:.6e} ± {:.1e}", g.value, g.std)
        });
        t.push_str(&format!(
            "{:<14} {:>22} {:>24} {:>28} {:>7}\n",
            i.method,
            format!(
                "{:.4} ± {:.4}",
                i.natural_freq_hz.value, i.natural_freq_hz.std
            ),
            format!("{:.6} ± {:.6}", i.damping_ratio.value, i.damping_ratio.std),
            g,
            i.points_used
        ));
    }
    t
}
