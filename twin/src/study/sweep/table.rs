//! The tidy table of a sweep (one line per point × seed × row, a row being
//! one case × update × estimator, a calibration or a six-axis result) and
//! its summary per point: mean, standard error over seeds and count.
//!
//! Both are functions of the item results in item order only, so a merged
//! set of shards and an unsharded run give the same table.

use std::collections::BTreeSet;

use serde::Serialize;

use crate::study::stats::mean;
use crate::study::sweep::run::ItemResult;

/// One line of the tidy table.
#[derive(Debug, Clone, PartialEq)]
pub struct TidyLine {
    /// Point index.
    pub point: usize,
    /// Seed index within the point.
    pub seed: u32,
    /// The row's key (`rows/<case>/<update>/<estimator>`, …).
    pub row: String,
    /// One value per [`Tidy::metrics`] entry.
    pub values: Vec<Option<f64>>,
}

/// The tidy table.
#[derive(Debug, Clone, PartialEq)]
pub struct Tidy {
    /// Metric columns: every metric any row reports, sorted by name.
    pub metrics: Vec<String>,
    /// Lines in item order, rows in their run order.
    pub lines: Vec<TidyLine>,
}

/// The tidy table of `results` (in item order).
pub fn tidy(results: &[ItemResult]) -> Tidy {
    let metrics: Vec<String> = results
        .iter()
        .flat_map(|r| r.rows.iter())
        .flat_map(|r| r.metrics.iter().map(|m| m.metric.clone()))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let lines = results
        .iter()
        .flat_map(|r| {
            let metrics = &metrics;
            r.rows.iter().map(move |row| TidyLine {
                point: r.point,
                seed: r.seed,
                row: row.row.clone(),
                values: metrics
                    .iter()
                    .map(|m| {
                        row.metrics
                            .iter()
                            .find(|x| x.metric == *m)
                            .and_then(|x| x.bits.map(f64::from_bits))
                    })
                    .collect(),
            })
        })
        .collect();
    Tidy { metrics, lines }
}

/// The summary of one metric of one row at one point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryLine {
    /// Point index.
    pub point: usize,
    /// The row's key.
    pub row: String,
    /// The metric.
    pub metric: String,
    /// Seeds with a value.
    pub n: u32,
    /// Mean over those seeds (`None` when `n = 0`).
    pub mean: Option<f64>,
    /// Standard error of the mean, `s/√n` with the `n − 1` sample standard
    /// deviation (`None` when `n < 2`).
    pub se: Option<f64>,
}

/// Mean, standard error and count of `v` (in order).
pub fn mean_se(v: &[f64]) -> (Option<f64>, Option<f64>) {
    if v.is_empty() {
        return (None, None);
    }
    let m = mean(v.iter().copied());
    if v.len() < 2 {
        return (Some(m), None);
    }
    let n = v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (Some(m), Some((var / n).sqrt()))
}

/// The summary of `t`: per point (ascending), per row (in first-seen
/// order), per metric (column order); a metric without a value at the
/// point (one the row does not report) has no line.
pub fn summarise(t: &Tidy) -> Vec<SummaryLine> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < t.lines.len() {
        let point = t.lines[start].point;
        let end = t.lines[start..]
            .iter()
            .position(|l| l.point != point)
            .map_or(t.lines.len(), |e| start + e);
        let at = &t.lines[start..end];
        let mut rows: Vec<&str> = Vec::new();
        for l in at {
            if !rows.contains(&l.row.as_str()) {
                rows.push(&l.row);
            }
        }
        for row in rows {
            for (j, metric) in t.metrics.iter().enumerate() {
                let v: Vec<f64> = at
                    .iter()
                    .filter(|l| l.row == row)
                    .filter_map(|l| l.values[j])
                    .collect();
                if v.is_empty() {
                    continue;
                }
                let (mean, se) = mean_se(&v);
                out.push(SummaryLine {
                    point,
                    row: row.to_owned(),
                    metric: metric.clone(),
                    n: v.len() as u32,
                    mean,
                    se,
                });
            }
        }
        start = end;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::sweep::run::{ItemRow, MetricBits};

    fn item(i: u64, point: usize, seed: u32, v: f64) -> ItemResult {
        ItemResult {
            item: i,
            point,
            seed,
            rows: vec![ItemRow {
                row: "rows/a/none/filter".into(),
                metrics: vec![
                    MetricBits {
                        metric: "z".into(),
                        bits: Some(v.to_bits()),
                    },
                    MetricBits {
                        metric: "b".into(),
                        bits: None,
                    },
                ],
            }],
        }
    }

    /// The standard error against its closed form for 1, 2, 3 (s = 1,
    /// s/√3), metric columns sorted, absent values counted out.
    #[test]
    fn summary_is_mean_and_standard_error() {
        let r = vec![
            item(0, 0, 0, 1.0),
            item(1, 0, 1, 2.0),
            item(2, 0, 2, 3.0),
            item(3, 1, 0, 5.0),
        ];
        let t = tidy(&r);
        assert_eq!(t.metrics, ["b", "z"]);
        let s = summarise(&t);
        assert_eq!(s.len(), 2, "metric b has no value: no line");
        let z0 = &s[0];
        assert_eq!((z0.point, z0.n, z0.mean), (0, 3, Some(2.0)));
        let se = z0.se.expect("three values");
        assert!((se - 1.0 / 3f64.sqrt()).abs() < 1e-15, "{se}");
        assert_eq!((s[1].n, s[1].mean, s[1].se), (1, Some(5.0), None));
    }
}
