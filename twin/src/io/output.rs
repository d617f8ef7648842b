//! Files a run writes (`summary.json`, `seeds.json` (per-seed values,
//! [`crate::study::seeds`]), `<case>/trace*.csv`, `<case>/model.json`,
//! `<case>/profile.csv`), each written atomically (temporary file, then
//! rename).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use serde_json::json;
use twin_estimation::discretise::discretise;

use crate::io::parquet::TableFormat;
use crate::io::trace::{TRACE_HEADER, TraceLine, push_trace_row};
use crate::model::derived::Derived;
use crate::model::filter::{filter_config, initial_estimate};
use crate::scene::{Scene, UpdateModel};
use crate::sim::run::TraceRow;
use crate::study::reduce::phase_name;
use crate::study::runner::SceneResult;

/// Write `contents` to `path` atomically: a temporary file in the same folder,
/// flushed and renamed over the target, so a reader never sees half a file.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The trace CSV: one row per filter node. Floats are printed in Rust's
/// shortest round-trip form, so they parse back to the same bits.
pub fn trace_csv(rows: &[TraceRow], tick_s: f64) -> String {
    let mut out = Vec::with_capacity(TRACE_HEADER.len() + rows.len() * 400);
    out.extend_from_slice(TRACE_HEADER.as_bytes());
    for r in rows {
        let line = TraceLine {
            node: &r.node,
            truth: Some(r.truth),
            smoothed: &r.smoothed,
            input_v: r.input_v,
        };
        push_trace_row(&mut out, &line, tick_s);
    }
    // The formatter writes ASCII only.
    String::from_utf8(out).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
}

fn mat(m: &nalgebra::SMatrix<f64, 2, 2>) -> serde_json::Value {
    json!([[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]])
}

/// `model.json`: everything needed to re-run the filter from a trace with
/// another library.
pub fn model_json(
    s: &Scene,
    d: &Derived,
    case_index: usize,
    ilc_gain: Option<f64>,
) -> serde_json::Value {
    let case = &s.cases[case_index];
    let cfg = filter_config(s, d, UpdateModel::Perfect);
    let qd = discretise(&cfg.model, s.timing.sample_period_s).map(|q| q.q);
    let x0 = initial_estimate(d);
    let believed = d.believed_axis(s);
    json!({
        "case": case.id,
        "label": case.label,
        "state": ["angle_rad", "rate_rad_s"],
        "input": "u_v",
        "continuous": {
            "a": mat(&cfg.model.a),
            "b": [cfg.model.b[(0, 0)], cfg.model.b[(1, 0)]],
            "q_psd_state": mat(&cfg.model.q_psd),
            "input_noise_psd_v2_s": d.filter_input_psd_v2_s,
            "natural_freq_hz": believed.0,
            "damping_ratio": believed.1,
            "gain_rad_per_v": believed.2,
            "source": if d.identified.is_some() {
                "identified from the stage twin (summary.json \"identified\"), times 1 + filter.model_*_error_fraction"
            } else {
                "[plant], times 1 + filter.model_*_error_fraction"
            },
        },
        "sample_period_s": s.timing.sample_period_s,
        "ticks_per_sample": s.timing.ticks_per_sample,
        "tick_s": d.tick_s,
        "q_discrete_per_sample": qd.as_ref().map(mat).unwrap_or(serde_json::Value::Null),
        "c_analog": [cfg.c_analog[(0, 0)], cfg.c_analog[(0, 1)]],
        "r_analog_rad2": cfg.r_analog,
        "c_threshold": [cfg.c_threshold[(0, 0)], cfg.c_threshold[(0, 1)]],
        "threshold_levels_rad": s.thresholds.levels_rad,
        "threshold_updates": s.thresholds.updates.iter().map(|u| u.name()).collect::<Vec<_>>(),
        "initial_state": [x0.x[0], x0.x[1]],
        "initial_covariance": mat(&x0.p),
        "true_analog_gain": 1.0 + case.analog_gain_error,
        "control": case.control,
        "ilc_gain_v_per_rad": ilc_gain,
        "notes": "Discrete A, B, Q over any interval are the exact ZOH/Van Loan discretisation of `continuous` \
                  (process noise: continuous white, PSD q_psd_state). Trace nodes: kind=sample at multiples of \
                  ticks_per_sample (analog update, R = r_analog_rad2), kind=event at the recorded tick (threshold \
                  update on c_threshold: perfect = R 0 at the tick; timing_aware = state at tick − tick_s/2, \
                  R = (predicted crossing speed · tick_s)² / 12). u is held over each slow period.",
    })
}

/// Write every output of a scene run under `dir`.
pub fn write_all(dir: &Path, s: &Scene, d: &Derived, r: &SceneResult) -> std::io::Result<()> {
    write_all_with(dir, s, d, r, TableFormat::Csv)
}

/// A trace file's bytes in `format`.
fn trace_file(rows: &[TraceRow], tick_s: f64, format: TableFormat) -> std::io::Result<Vec<u8>> {
    match format {
        TableFormat::Csv => Ok(trace_csv(rows, tick_s).into_bytes()),
        TableFormat::Parquet(c) => {
            crate::io::parquet::trace_parquet(rows, tick_s, c).map_err(std::io::Error::other)
        }
    }
}

/// [`write_all`] with the traces in `format` (`twin run --trace-format`):
/// `trace*.csv` or `trace*.parquet` ([`crate::io::parquet`]).
pub fn write_all_with(
    dir: &Path,
    s: &Scene,
    d: &Derived,
    r: &SceneResult,
    format: TableFormat,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let ext = format.extension();
    let json = serde_json::to_string_pretty(&r.summary).map_err(std::io::Error::other)?;
    let primary = s.primary_update();
    for (ci, update, run) in &r.traces {
        let case_dir = dir.join(&s.cases[*ci].id);
        if let Some(rows) = &run.trace {
            let bytes = trace_file(rows, d.tick_s, format)?;
            if *update == primary {
                write_atomic(&case_dir.join(format!("trace.{ext}")), &bytes)?;
            }
            write_atomic(
                &case_dir.join(format!("trace_{}.{ext}", update.name())),
                &bytes,
            )?;
        }
    }
    if r.recorded_seed != 0 {
        for (ci, update, run) in &r.recorded {
            if let Some(rows) = &run.trace {
                let name = format!("trace_{}_seed{}.{ext}", update.name(), r.recorded_seed);
                write_atomic(
                    &dir.join(&s.cases[*ci].id).join(name),
                    &trace_file(rows, d.tick_s, format)?,
                )?;
            }
        }
    }
    for (ci, _) in s.cases.iter().enumerate() {
        let model = model_json(s, d, ci, r.ilc_gains[ci]);
        let text = serde_json::to_string_pretty(&model).map_err(std::io::Error::other)?;
        write_atomic(
            &dir.join(&s.cases[ci].id).join("model.json"),
            text.as_bytes(),
        )?;
    }
    if s.profile {
        for case in &s.cases {
            let mut csv = String::from(
                "update,estimator,phase,angle_rad,rate_rad_s,error_rad_s,relative_error\n",
            );
            for p in r.profiles.iter().filter(|p| p.case == case.id) {
                for (k, angle, rate, err, rel) in &p.phases {
                    let _ = writeln!(
                        csv,
                        "{},{},{},{angle},{rate},{err},{rel}",
                        p.update.name(),
                        p.estimator.name(),
                        phase_name(k)
                    );
                }
            }
            write_atomic(&dir.join(&case.id).join("profile.csv"), csv.as_bytes())?;
        }
    }
    let seeds = serde_json::to_string_pretty(&r.summary.seeds(s.base_seed))
        .map_err(std::io::Error::other)?;
    write_atomic(&dir.join("seeds.json"), seeds.as_bytes())?;
    write_atomic(&dir.join("summary.json"), json.as_bytes())
}
