//! Recording a scene run for the Rerun viewer.
//!
//! Entity paths (one scheme, documented in docs/rerun.md):
//! * `stage/platform` — modal plant: the platform as a box, rotated about x
//!   by the true angle of the primary run (Transform3D is f32 in Rerun: for
//!   display only);
//! * stage plants instead: `stage/geometry/frame` (the fixed anchors),
//!   `stage/geometry/platform` (platform, payload, leg stubs) and
//!   `stage/geometry/leg<k>/segment<i>` (the rapier leg bodies) as static
//!   boxes at rest [m], each moving body with a Transform3D per slow sample
//!   of the primary run's last averaged cycles (at most
//!   [`crate::scene::MAX_STAGE_FRAMES`]): the platform from its pose, the leg segments
//!   from the linearisation's static shapes times that pose (linearised
//!   plant) or from rapier's true body poses (rapier plant,
//!   [`true_body_motion`]: each body's displacement and rotation relative
//!   to its rest pose exaggerated), all displacements and rotations
//!   multiplied by `[record] motion_scale`;
//!   `stage/geometry` itself carries a static scale of 1000 (the viewer
//!   shows millimetres; every logged value is in metres);
//! * `cases/<case>/<update>/axis/rx/{truth,estimate,smoothed}/{angle,rate}` —
//!   f64 scalars at every filter node (slow samples and threshold events);
//! * `cases/<case>/<update>/axis/rx/error/rate` (filter − truth),
//!   `.../error/rate_smoothed`, `.../sigma/rate` (two series: ±√p22);
//! * `cases/<case>/<update>/sensors/analog/rx` — the analog samples;
//! * `cases/<case>/<update>/events/threshold` — one point per event at its
//!   own tick (value: the level), `.../events/log` with sensor and direction;
//! * `cases/<case>/<update>/control/rx/u`, `.../control/ilc/iteration`;
//! * `cases/<case>/<update>/gyro/{x,y,z}/vout` — every sample of the virtual
//!   gyro on its own clock (`[gyro] enabled`), sim_time from its own time,
//!   `tick` = the last stage tick at or before it;
//! * `cases/<case>/<update>/sensors/electrodes/<i>/capacitance` — capacitive
//!   thresholds: the noisy readout of array `i` (level `i`) at every tick of
//!   the averaged cycles [F];
//! * `cases/<case>/<update>/stage/pose/{x,y,z,rx,ry,rz}` — stage plants: the
//!   platform pose at every slow sample [m, rad];
//! * `results/table` — the printed table as a markdown document.
//!
//! Timelines: `sim_time` (duration, from the integer tick: exact whenever the
//! tick is a whole number of nanoseconds) and `tick` (sequence). Bulk series
//! go through `send_columns` in chunks, so recording cost is linear and
//! bounded per chunk.

use rerun::RecordingStream;
use rerun::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial3DView, Tabs, TextDocumentView, TimePanel,
    TimeSeriesView, Vertical, components::PlayState,
};
use twin_estimation::NodeKind;

use twin_mechanics::stage::{BodyMotion, BodyPose, DisplayBox, body_motion, display_geometry};

use crate::model::stage::StageModel;
use crate::scene::{ControlKind, Scene, UpdateModel};
use crate::sim::run::{RunOutput, TraceRow};
use crate::study::runner::SceneResult;

/// Rows per `send_columns` call.
const CHUNK_ROWS: usize = 16_384;

/// A recording failure.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The SDK refused the data.
    #[error("rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    /// A component could not be serialised.
    #[error("rerun serialisation: {0}")]
    Serialise(#[from] rerun::SerializationError),
}

/// What was recorded.
#[derive(Debug, Clone, Copy, Default)]
pub struct RecordStats {
    /// Scalar values sent.
    pub scalars: u64,
}

/// The entity prefix of one run.
pub fn run_prefix(case: &str, u: UpdateModel) -> String {
    format!("cases/{case}/{}", u.name())
}

/// The default layout: one tab per case (its first threshold update, or the
/// analog-only run), each with the 3D stage, truth vs estimate rate, the
/// velocity error with its ±σ band and the events, the analog sensor and
/// the input; and the results table.
pub fn blueprint(s: &Scene, primary: UpdateModel) -> Blueprint {
    let mut tabs: Vec<ContainerLike> = Vec::new();
    for case in &s.cases {
        let p = run_prefix(&case.id, primary);
        let rate = TimeSeriesView::new("rate: truth, estimate, smoothed [rad/s]").with_contents([
            format!("{p}/axis/rx/truth/rate"),
            format!("{p}/axis/rx/estimate/rate"),
            format!("{p}/axis/rx/smoothed/rate"),
        ]);
        let error = TimeSeriesView::new("velocity error ± σ [rad/s], threshold events")
            .with_contents([
                format!("{p}/axis/rx/error/rate"),
                format!("{p}/axis/rx/error/rate_smoothed"),
                format!("{p}/axis/rx/sigma/rate"),
                format!("{p}/events/threshold"),
            ]);
        let sensors = TimeSeriesView::new("analog sensor and truth [rad]").with_contents([
            format!("{p}/sensors/analog/rx"),
            format!("{p}/axis/rx/truth/angle"),
            format!("{p}/axis/rx/estimate/angle"),
        ]);
        let input = TimeSeriesView::new("input [V]").with_contents([format!("{p}/control/**")]);
        let stage = match s.stage.as_ref() {
            Some(st) if st.plant != crate::scene::PlantKind::Modal => {
                Spatial3DView::new(format!("stage (motion × {})", s.record.motion_scale))
            }
            _ => Spatial3DView::new("stage"),
        }
        .with_origin("stage");
        let mut rows = vec![
            ContainerLike::from(Horizontal::new([stage.into(), rate.into()])),
            ContainerLike::from(Horizontal::new([
                error.into(),
                sensors.into(),
                input.into(),
            ])),
        ];
        let mut more: Vec<ContainerLike> = Vec::new();
        if s.gyro.enabled {
            more.push(
                TimeSeriesView::new("gyro output [V]")
                    .with_contents([format!("{p}/gyro/**")])
                    .into(),
            );
        }
        if s.thresholds.sensor == crate::scene::ThresholdSensor::Capacitive {
            more.push(
                TimeSeriesView::new("electrode capacitance [F]")
                    .with_contents([format!("{p}/sensors/electrodes/**")])
                    .into(),
            );
        }
        if s.stage
            .as_ref()
            .is_some_and(|st| st.plant != crate::scene::PlantKind::Modal)
        {
            more.push(
                TimeSeriesView::new("platform pose [m, rad]")
                    .with_contents([format!("{p}/stage/pose/**")])
                    .into(),
            );
        }
        if !more.is_empty() {
            rows.push(Horizontal::new(more).into());
        }
        let tab = Vertical::new(rows).with_name(format!("case {}: {}", case.id, case.label));
        tabs.push(tab.into());
    }
    tabs.push(
        TextDocumentView::new("results")
            .with_origin("results/table")
            .into(),
    );
    // Open at the end of the run (steady state), on the simulated-time axis.
    Blueprint::new(Tabs::new(tabs)).with_time_panel(
        TimePanel::new()
            .with_timeline("sim_time")
            .with_play_state(PlayState::Following),
    )
}

fn time_columns(rows: &[&TraceRow], tick_s: f64) -> [rerun::TimeColumn; 2] {
    let ns_per_tick = tick_s * 1e9;
    let exact = ns_per_tick.fract() == 0.0 && ns_per_tick < i64::MAX as f64;
    let nanos: Vec<i64> = rows
        .iter()
        .map(|r| {
            if exact {
                (r.node.tick as i64).saturating_mul(ns_per_tick as i64)
            } else {
                (r.node.tick as f64 * ns_per_tick).round() as i64
            }
        })
        .collect();
    [
        rerun::TimeColumn::new_duration_nanos("sim_time", nanos),
        rerun::TimeColumn::new_sequence("tick", rows.iter().map(|r| r.node.tick as i64)),
    ]
}

/// `sim_time` and `tick` columns of explicit ticks.
fn tick_columns(ticks: &[u64], tick_s: f64) -> [rerun::TimeColumn; 2] {
    let ns_per_tick = tick_s * 1e9;
    let exact = ns_per_tick.fract() == 0.0 && ns_per_tick < i64::MAX as f64;
    let nanos: Vec<i64> = ticks
        .iter()
        .map(|&t| {
            if exact {
                (t as i64).saturating_mul(ns_per_tick as i64)
            } else {
                (t as f64 * ns_per_tick).round() as i64
            }
        })
        .collect();
    [
        rerun::TimeColumn::new_duration_nanos("sim_time", nanos),
        rerun::TimeColumn::new_sequence("tick", ticks.iter().map(|&t| t as i64)),
    ]
}

/// Send one scalar series at explicit ticks, in chunks.
fn send_at_ticks(
    rec: &RecordingStream,
    path: &str,
    ticks: &[u64],
    values: &[f64],
    tick_s: f64,
    stats: &mut RecordStats,
) -> Result<(), RecordError> {
    for (t, v) in ticks.chunks(CHUNK_ROWS).zip(values.chunks(CHUNK_ROWS)) {
        stats.scalars += v.len() as u64;
        rec.send_columns(
            path,
            tick_columns(t, tick_s),
            rerun::Scalars::new(v.iter().copied()).columns_of_unit_batches()?,
        )?;
    }
    Ok(())
}

/// The gyro's samples, capacitance readouts and stage pose of a run.
fn record_sensors(
    rec: &RecordingStream,
    prefix: &str,
    log: &crate::sim::run::SensorLog,
    tick_s: f64,
    stats: &mut RecordStats,
) -> Result<(), RecordError> {
    const AXES: [&str; 3] = ["x", "y", "z"];
    const COLOURS: [[u8; 3]; 3] = [[214, 39, 40], [44, 160, 44], [31, 119, 180]];
    for (j, axis) in AXES.iter().enumerate() {
        if log.gyro.is_empty() {
            break;
        }
        let p = format!("{prefix}/gyro/{axis}/vout");
        style(rec, &p, &format!("gyro {axis} [V]"), COLOURS[j])?;
        for chunk in log.gyro.chunks(CHUNK_ROWS) {
            let values: Vec<f64> = chunk.iter().map(|g| g.vout_v[j]).collect();
            stats.scalars += values.len() as u64;
            rec.send_columns(
                p.as_str(),
                [
                    rerun::TimeColumn::new_duration_nanos(
                        "sim_time",
                        chunk.iter().map(|g| (g.time_s * 1e9).round() as i64),
                    ),
                    rerun::TimeColumn::new_sequence(
                        "tick",
                        chunk.iter().map(|g| g.last_tick as i64),
                    ),
                ],
                rerun::Scalars::new(values).columns_of_unit_batches()?,
            )?;
        }
    }
    if let Some(c) = &log.capacitance {
        for (i, values) in c.values_f.iter().enumerate() {
            let p = format!("{prefix}/sensors/electrodes/{i}/capacitance");
            style(rec, &p, &format!("electrode array {i} [F]"), [23, 190, 207])?;
            let ticks: Vec<u64> = (0..values.len() as u64).map(|k| c.first_tick + k).collect();
            send_at_ticks(rec, &p, &ticks, values, tick_s, stats)?;
        }
    }
    if !log.pose.is_empty() {
        let ticks: Vec<u64> = log.pose.iter().map(|(t, _)| *t).collect();
        for (j, axis) in ["x", "y", "z", "rx", "ry", "rz"].iter().enumerate() {
            let p = format!("{prefix}/stage/pose/{axis}");
            style(rec, &p, axis, [127, 127, 127])?;
            let values: Vec<f64> = log.pose.iter().map(|(_, q)| q[j]).collect();
            send_at_ticks(rec, &p, &ticks, &values, tick_s, stats)?;
        }
    }
    Ok(())
}

/// Send one scalar series (one value per row) in chunks.
fn send_series(
    rec: &RecordingStream,
    path: &str,
    rows: &[&TraceRow],
    tick_s: f64,
    value: impl Fn(&TraceRow) -> f64,
    stats: &mut RecordStats,
) -> Result<(), RecordError> {
    for chunk in rows.chunks(CHUNK_ROWS) {
        let values: Vec<f64> = chunk.iter().map(|r| value(r)).collect();
        stats.scalars += values.len() as u64;
        rec.send_columns(
            path,
            time_columns(chunk, tick_s),
            rerun::Scalars::new(values).columns_of_unit_batches()?,
        )?;
    }
    Ok(())
}

fn style(rec: &RecordingStream, path: &str, name: &str, rgb: [u8; 3]) -> Result<(), RecordError> {
    rec.log_static(
        path,
        &rerun::SeriesLines::new()
            .with_names([name])
            .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])]),
    )?;
    Ok(())
}

/// Timing and control facts of a run that the recording needs.
#[derive(Debug, Clone, Copy)]
pub struct RunMeta {
    /// `T_t` [s].
    pub tick_s: f64,
    /// The case's control law.
    pub control: ControlKind,
    /// `N_s`.
    pub samples_per_cycle: u64,
    /// `N`.
    pub ticks_per_sample: u64,
}

/// A styled scalar series: path below the axis, legend name, colour, value.
type Series = (&'static str, &'static str, [u8; 3], fn(&TraceRow) -> f64);

/// Record one run (one case, one update model, one seed).
pub fn record_run(
    rec: &RecordingStream,
    prefix: &str,
    run: &RunOutput,
    meta: &RunMeta,
    stats: &mut RecordStats,
) -> Result<(), RecordError> {
    let tick_s = meta.tick_s;
    let Some(trace) = &run.trace else {
        return Ok(());
    };
    let all: Vec<&TraceRow> = trace.iter().collect();
    let samples: Vec<&TraceRow> = trace
        .iter()
        .filter(|r| r.node.kind == NodeKind::Sample)
        .collect();
    let events: Vec<&TraceRow> = trace
        .iter()
        .filter(|r| matches!(r.node.kind, NodeKind::Event { .. }))
        .collect();
    let a = format!("{prefix}/axis/rx");
    let series: [Series; 8] = [
        ("truth/angle", "truth", [40, 40, 40], |r| r.truth[0]),
        ("truth/rate", "truth", [40, 40, 40], |r| r.truth[1]),
        ("estimate/angle", "filter", [31, 119, 180], |r| {
            r.node.posterior.x[0]
        }),
        ("estimate/rate", "filter", [31, 119, 180], |r| {
            r.node.posterior.x[1]
        }),
        ("smoothed/angle", "smoother", [44, 160, 44], |r| {
            r.smoothed.x[0]
        }),
        ("smoothed/rate", "smoother", [44, 160, 44], |r| {
            r.smoothed.x[1]
        }),
        ("error/rate", "filter − truth", [31, 119, 180], |r| {
            r.node.posterior.x[1] - r.truth[1]
        }),
        (
            "error/rate_smoothed",
            "smoother − truth",
            [44, 160, 44],
            |r| r.smoothed.x[1] - r.truth[1],
        ),
    ];
    for (path, name, rgb, f) in series {
        let p = format!("{a}/{path}");
        style(rec, &p, name, rgb)?;
        send_series(rec, &p, &all, tick_s, f, stats)?;
    }
    // ±σ band of the filter's rate: two values per row.
    let p = format!("{a}/sigma/rate");
    rec.log_static(
        p.as_str(),
        &rerun::SeriesLines::new()
            .with_names(["+σ filter", "−σ filter"])
            .with_colors([rerun::Color::from_rgb(150, 150, 220); 2]),
    )?;
    for chunk in all.chunks(CHUNK_ROWS) {
        let mut v = Vec::with_capacity(2 * chunk.len());
        for r in chunk {
            let s = r.node.posterior.p[(1, 1)].max(0.0).sqrt();
            v.push(s);
            v.push(-s);
        }
        stats.scalars += v.len() as u64;
        rec.send_columns(
            p.as_str(),
            time_columns(chunk, tick_s),
            rerun::Scalars::new(v).columns(std::iter::repeat_n(2, chunk.len()))?,
        )?;
    }
    let p = format!("{prefix}/sensors/analog/rx");
    style(rec, &p, "analog y_p", [255, 127, 14])?;
    send_series(rec, &p, &samples, tick_s, |r| r.node.y, stats)?;
    let p = format!("{prefix}/control/rx/u");
    style(rec, &p, "u [V]", [148, 103, 189])?;
    send_series(rec, &p, &samples, tick_s, |r| r.input_v, stats)?;
    if meta.control == ControlKind::Ilc {
        let p = format!("{prefix}/control/ilc/iteration");
        style(rec, &p, "ILC iteration", [140, 86, 75])?;
        let per_cycle = meta.samples_per_cycle * meta.ticks_per_sample;
        let starts: Vec<&TraceRow> = samples
            .iter()
            .copied()
            .filter(|r| r.node.tick % per_cycle == 0)
            .collect();
        send_series(
            rec,
            &p,
            &starts,
            tick_s,
            |r| (r.node.tick / per_cycle) as f64,
            stats,
        )?;
    }
    let p = format!("{prefix}/events/threshold");
    rec.log_static(
        p.as_str(),
        &rerun::SeriesPoints::new()
            .with_names(["threshold event (level)"])
            .with_colors([rerun::Color::from_rgb(214, 39, 40)]),
    )?;
    send_series(rec, &p, &events, tick_s, |r| r.node.y, stats)?;
    if let Some(sensors) = &run.sensor_log {
        record_sensors(rec, prefix, sensors, tick_s, stats)?;
    }
    let log = format!("{prefix}/events/log");
    for r in &events {
        if let NodeKind::Event { sensor, direction } = r.node.kind {
            rec.set_time_sequence("tick", r.node.tick as i64);
            rec.set_duration_secs("sim_time", r.node.tick as f64 * tick_s);
            rec.log(
                log.as_str(),
                &rerun::TextLog::new(format!(
                    "sensor {sensor} {} level {} rad",
                    if direction > 0 { "rising" } else { "falling" },
                    r.node.y
                )),
            )?;
        }
    }
    Ok(())
}

/// The platform: a 2 mm × 2 mm × 0.1 mm box rotated about x by the true angle.
fn record_stage(rec: &RecordingStream, run: &RunOutput, tick_s: f64) -> Result<(), RecordError> {
    let Some(trace) = &run.trace else {
        return Ok(());
    };
    rec.log_static(
        "stage/platform",
        &rerun::Boxes3D::from_half_sizes([[1.0e-3_f32, 1.0e-3, 0.05e-3]])
            .with_colors([rerun::Color::from_rgb(180, 180, 200)]),
    )?;
    let samples: Vec<&TraceRow> = trace
        .iter()
        .filter(|r| r.node.kind == NodeKind::Sample)
        .collect();
    for chunk in samples.chunks(CHUNK_ROWS) {
        let rotations: Vec<rerun::RotationAxisAngle> = chunk
            .iter()
            .map(|r| {
                rerun::RotationAxisAngle::new(
                    [1.0, 0.0, 0.0],
                    rerun::Angle::from_radians(r.truth[0] as f32),
                )
            })
            .collect();
        rec.send_columns(
            "stage/platform",
            time_columns(chunk, tick_s),
            rerun::Transform3D::update_fields()
                .with_many_rotation_axis_angle(rotations)
                .columns_of_unit_batches()?,
        )?;
    }
    Ok(())
}

/// Static scale of `stage/geometry` (viewer units per metre): the stage is
/// drawn in millimetres, its data stay in metres.
pub const DISPLAY_MM_PER_M: f32 = 1000.0;

/// The drawn motion of a body with rest origin `origin_m` (rest rotation the
/// identity) at its true pose `pose`, exaggerated by `scale`: displacement
/// `Δt = t − o` and rotation `Δq = q` relative to rest, drawn as
/// translation `o + s·Δt` and rotation `exp(s·log Δq)` (the rotation vector
/// times `s`), so the body's rest points map to
/// `o + s·Δt + R(s·log Δq) (p − o)`; `s = 1` is rapier's pose itself.
pub fn true_body_motion(origin_m: [f64; 3], pose: &BodyPose, scale: f64) -> BodyMotion {
    let [x, y, z, w] = pose.quaternion_xyzw;
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let r = q.scaled_axis() * scale;
    let d: [f64; 3] = std::array::from_fn(|i| (pose.translation_m[i] - origin_m[i]) * scale);
    body_motion(origin_m, d, [r.x, r.y, r.z])
}

fn rgb(c: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(c[0], c[1], c[2])
}

/// Static boxes of one drawn part, at rest [m].
fn log_boxes(
    rec: &RecordingStream,
    path: &str,
    boxes: &[DisplayBox],
    colour: impl Fn(usize) -> [u8; 3],
) -> Result<(), RecordError> {
    let f = |v: [f64; 3]| v.map(|x| x as f32);
    rec.log_static(
        path,
        &rerun::Boxes3D::from_centers_and_half_sizes(
            boxes.iter().map(|b| f(b.centre_m)),
            boxes.iter().map(|b| f(b.half_size_m)),
        )
        .with_quaternions(boxes.iter().map(|b| {
            let (sn, c) = (0.5 * b.yaw_rad).sin_cos();
            rerun::Quaternion::from_xyzw([0.0, 0.0, sn as f32, c as f32])
        }))
        .with_colors((0..boxes.len()).map(|i| rgb(colour(i))))
        .with_fill_mode(rerun::components::FillMode::Solid),
    )?;
    Ok(())
}

/// Per-sample transforms of one body, in chunks.
fn send_motion(
    rec: &RecordingStream,
    path: &str,
    ticks: &[u64],
    motions: &[BodyMotion],
    tick_s: f64,
) -> Result<(), RecordError> {
    for (t, m) in ticks.chunks(CHUNK_ROWS).zip(motions.chunks(CHUNK_ROWS)) {
        rec.send_columns(
            path,
            tick_columns(t, tick_s),
            rerun::Transform3D::update_fields()
                .with_many_translation(m.iter().map(|b| b.translation_m.map(|x| x as f32)))
                .with_many_quaternion(
                    m.iter()
                        .map(|b| rerun::Quaternion::from_xyzw(b.quaternion_xyzw.map(|x| x as f32))),
                )
                .columns_of_unit_batches()?,
        )?;
    }
    Ok(())
}

/// Stage plants: the stage's boxes (static, at rest) and the motion of the
/// platform and every leg body over the last `window` slow samples of `pose`,
/// exaggerated by `scale` (module docs); the legs from `bodies` (the rapier
/// plant's true poses, [`true_body_motion`]) when it is not empty, else
/// from the linearisation.
fn record_stage_geometry(
    rec: &RecordingStream,
    model: &StageModel,
    pose: &[(u64, [f64; 6])],
    bodies: &[(u64, Vec<BodyPose>)],
    window: usize,
    scale: f64,
    tick_s: f64,
) -> Result<(), RecordError> {
    const FRAME: [u8; 3] = [110, 110, 120];
    const PLATFORM: [[u8; 3]; 3] = [[170, 180, 205], [60, 70, 90], [214, 140, 40]];
    const LEG: [u8; 3] = [214, 140, 40];
    let g = display_geometry(&model.params);
    rec.log_static("stage", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    // The data below stay in metres; the viewer's defaults (near clip plane,
    // grid, camera speed) are made for metre-sized scenes, so the 10 mm stage
    // is shown in millimetres.
    rec.log_static(
        "stage/geometry",
        &rerun::Transform3D::from_scale(DISPLAY_MM_PER_M),
    )?;
    log_boxes(rec, "stage/geometry/frame", &g.frame, |_| FRAME)?;
    let Some((platform, legs)) = g.bodies.split_first() else {
        return Ok(());
    };
    log_boxes(rec, "stage/geometry/platform", &platform.boxes, |i| {
        PLATFORM[i.min(2)]
    })?;
    let per_leg = (2 * g.segments_per_beam).saturating_sub(1).max(1);
    let leg_path = |i: usize| format!("stage/geometry/leg{}/segment{}", i / per_leg, i % per_leg);
    for (i, body) in legs.iter().enumerate() {
        log_boxes(rec, &leg_path(i), &body.boxes, |_| LEG)?;
    }
    let kept = &pose[pose.len().saturating_sub(window)..];
    if kept.is_empty() {
        return Ok(());
    }
    let ticks: Vec<u64> = kept.iter().map(|(t, _)| *t).collect();
    // The platform is its own pose (its shape is the identity).
    let motions: Vec<BodyMotion> = kept
        .iter()
        .map(|(_, q)| {
            body_motion(
                platform.origin_m,
                [q[0], q[1], q[2]].map(|v| v * scale),
                [q[3], q[4], q[5]].map(|v| v * scale),
            )
        })
        .collect();
    send_motion(rec, "stage/geometry/platform", &ticks, &motions, tick_s)?;
    if !bodies.is_empty() {
        // The rapier plant: every leg body from its own true pose.
        let kept = &bodies[bodies.len().saturating_sub(window)..];
        let ticks: Vec<u64> = kept.iter().map(|(t, _)| *t).collect();
        for (i, body) in legs.iter().enumerate() {
            let motions: Vec<BodyMotion> = kept
                .iter()
                .filter_map(|(_, b)| b.get(1 + i))
                .map(|p| true_body_motion(body.origin_m, p, scale))
                .collect();
            // One pose per body (the accessor follows display_geometry's
            // order: twin_mechanics' geometry tests), so this always holds.
            if motions.len() == ticks.len() {
                send_motion(rec, &leg_path(i), &ticks, &motions, tick_s)?;
            }
        }
        return Ok(());
    }
    for i in 0..legs.len() {
        let motions: Vec<BodyMotion> = kept
            .iter()
            .filter_map(|(_, q)| model.lin.body_motion(&g, 1 + i, q, scale))
            .collect();
        // Every body has a shape (the geometry follows RapierStage's body
        // order: twin_mechanics' geometry tests), so this always holds.
        if motions.len() == ticks.len() {
            send_motion(rec, &leg_path(i), &ticks, &motions, tick_s)?;
        }
    }
    Ok(())
}

/// Record everything of a scene run: the runs of the recorded seed, the stage
/// of the primary run (`stage`: the scene's stage model for stage plants,
/// drawn in 3D from its geometry), and the results table.
pub fn record_scene(
    rec: &RecordingStream,
    s: &Scene,
    stage: Option<&StageModel>,
    result: &SceneResult,
    table: &str,
) -> Result<RecordStats, RecordError> {
    let mut stats = RecordStats::default();
    let tick_s = s.timing.tick_s();
    let primary = s.primary_update();
    let mut stage_done = false;
    for (ci, update, run) in &result.recorded {
        let case = &s.cases[*ci];
        let meta = RunMeta {
            tick_s,
            control: case.control,
            samples_per_cycle: u64::from(s.reference.samples_per_cycle),
            ticks_per_sample: u64::from(s.timing.ticks_per_sample),
        };
        record_run(rec, &run_prefix(&case.id, *update), run, &meta, &mut stats)?;
        if !stage_done && *update == primary {
            match (stage, &run.sensor_log) {
                (Some(model), Some(log)) => {
                    record_stage_geometry(
                        rec,
                        model,
                        &log.pose,
                        &log.body_poses,
                        s.stage_window(),
                        s.record.motion_scale,
                        tick_s,
                    )?;
                }
                _ => record_stage(rec, run, tick_s)?,
            }
            stage_done = true;
        }
    }
    rec.log_static(
        "results/table",
        &rerun::TextDocument::new(format!(
            "# {}\n\nrecorded seed {}\n\n```\n{table}```\n",
            s.name, result.recorded_seed
        ))
        .with_media_type(rerun::MediaType::markdown()),
    )?;
    Ok(stats)
}
