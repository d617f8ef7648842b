//! `twin run SCENE --export-recording DIR`: a scene's sensor streams as a lab
//! would record them, in exactly the input formats of `twin estimate`
//! ([`super::formats`]): for the first seed of every case and update model,
//! `DIR/<case>/<update>/{analog.csv, events.csv, model.toml}`.
//!
//! From the trace rows: the first analog row is the filter's start (tick 0,
//! `y_rad` the initial angle estimate — not a measurement — and the input of
//! the first period); each sample node becomes a row with its tick, its analog
//! measurement and the input held until the next sample (the last row repeats
//! its own); each event node becomes an event row. `model.toml` holds the
//! filter's beliefs as `model.json` does (the analog gain error of case 2 stays
//! unknown to the filter). Floats are printed in shortest round-trip form, so
//! `twin estimate` on the export reproduces the scene's estimates bit for bit.
//!
//! A scene with `filter.estimate_input_bias` (`filter.estimate_hysteresis`)
//! also gets `model_input_bias.toml` (`model_hysteresis.toml`): the same
//! beliefs with the offset states as the scene sets them. The streams are
//! the 2-state filter's run: without control they are also the richer
//! filter's, with control the loop is closed through the filter, so the
//! scene's run of that filter saw other inputs. On the streams of that
//! filter's own run `twin estimate` reproduces the scene's estimates bit
//! for bit (tests/lab.rs).

use std::fmt::Write as _;
use std::path::Path;

use twin_estimation::NodeKind;

use super::formats::{LabInitial, LabModel, LabOffset, LabThresholds, model_toml};
use crate::io::output::write_atomic;
use crate::model::derived::Derived;
use crate::model::filter::initial_estimate;
use crate::scene::{Scene, UpdateModel};
use crate::sim::run::{FilterKind, TraceRow};
use crate::study::runner::SceneResult;

/// The lab model of a scene for one update model and filter: the 2-state
/// filter's beliefs, with `[input_bias]` (and `[hysteresis]`) as the scene's
/// `filter.*` keys set them for the input-bias (hysteresis) filter. The
/// gain-augmented filter has no lab model: it gets the 2-state one.
pub fn lab_model(s: &Scene, d: &Derived, update: UpdateModel, kind: FilterKind) -> LabModel {
    let f = &s.filter;
    let bias = LabOffset {
        walk_psd_v2_per_s: f.input_bias_walk_psd_v2_per_s,
        initial_std_v: f.initial_input_bias_std_fraction * d.peak_input_v,
    };
    let hysteresis = LabOffset {
        walk_psd_v2_per_s: f.hysteresis_walk_psd_v2_per_s,
        initial_std_v: f.initial_hysteresis_std_fraction * d.peak_input_v,
    };
    let (input_bias, hysteresis) = match kind {
        FilterKind::TwoState | FilterKind::AugmentedGain => (None, None),
        FilterKind::InputBias => (Some(bias), None),
        FilterKind::Hysteresis => (Some(bias), Some(hysteresis)),
    };
    let x0 = initial_estimate(d);
    let (natural_freq_hz, damping_ratio, gain_rad_per_v) = d.believed_axis(s);
    LabModel {
        natural_freq_hz,
        damping_ratio,
        gain_rad_per_v,
        sample_period_s: s.timing.sample_period_s,
        ticks_per_sample: s.timing.ticks_per_sample,
        analog_noise_std_rad: d.analog_noise_std_rad,
        input_noise_psd_v2_s: d.filter_input_psd_v2_s,
        update: update.name().to_owned(),
        time_tolerance_ticks: 0.01,
        thresholds: LabThresholds {
            levels_rad: s.thresholds.levels_rad.clone(),
        },
        initial: LabInitial {
            state: [x0.x[0], x0.x[1]],
            covariance: [[x0.p[(0, 0)], x0.p[(0, 1)]], [x0.p[(1, 0)], x0.p[(1, 1)]]],
        },
        input_bias,
        hysteresis,
    }
}

/// `analog.csv` and `events.csv` of a trace.
pub fn streams(rows: &[TraceRow], initial_angle_rad: f64) -> (String, String) {
    let mut analog = String::from("tick,y_rad,u_v\n");
    let mut events = String::from("tick,sensor,level_rad,direction\n");
    if let Some(first) = rows.first() {
        let _ = writeln!(analog, "0,{initial_angle_rad},{}", first.input_v);
    }
    for (i, r) in rows.iter().enumerate() {
        let n = &r.node;
        match n.kind {
            NodeKind::Sample => {
                let u_next = rows.get(i + 1).map_or(r.input_v, |next| next.input_v);
                let _ = writeln!(analog, "{},{},{u_next}", n.tick, n.y);
            }
            NodeKind::Event { sensor, direction } => {
                let _ = writeln!(events, "{},{sensor},{},{direction}", n.tick, n.y);
            }
        }
    }
    (analog, events)
}

/// Write the recordings of every first-seed trace of a scene result under `dir`.
pub fn export_recording(
    dir: &Path,
    s: &Scene,
    d: &Derived,
    r: &SceneResult,
) -> std::io::Result<()> {
    for (ci, update, run) in &r.traces {
        let Some(rows) = &run.trace else { continue };
        let sub = dir.join(&s.cases[*ci].id).join(update.name());
        let (analog, events) = streams(rows, initial_estimate(d).x[0]);
        write_atomic(&sub.join("analog.csv"), analog.as_bytes())?;
        write_atomic(&sub.join("events.csv"), events.as_bytes())?;
        write_atomic(
            &sub.join("model.toml"),
            model_toml(&lab_model(s, d, *update, FilterKind::TwoState)).as_bytes(),
        )?;
        for (on, kind, name) in [
            (
                s.filter.estimate_input_bias,
                FilterKind::InputBias,
                "model_input_bias.toml",
            ),
            (
                s.filter.estimate_hysteresis,
                FilterKind::Hysteresis,
                "model_hysteresis.toml",
            ),
        ] {
            if on {
                let m = lab_model(s, d, *update, kind);
                write_atomic(&sub.join(name), model_toml(&m).as_bytes())?;
            }
        }
    }
    Ok(())
}
