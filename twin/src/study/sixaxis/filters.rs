//! The estimators of the six-axis study on one recording: six per-axis
//! 2-state threshold filters and the coupled 12-state filter, each RTS
//! smoothed.

use nalgebra::{SMatrix, SVector};
use twin_estimation::discretise::{TickCache, discretise};
use twin_estimation::kalman::{Gaussian, Innovation, Row, predict, update as kalman_update};
use twin_estimation::{Node, NodeKind, ThresholdEvent, ThresholdUpdate};

use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::plan::AxisPlan;
use crate::model::six_axis::plan::Plan;
use crate::sim::six_axis::Recording;
use crate::sim::six_axis::per_axis_kalman;

/// The events of axis `j` within `(start, end]`.
pub fn period_events(ev: &[ThresholdEvent], start: u64, end: u64) -> &[ThresholdEvent] {
    let a = ev.partition_point(|e| e.tick <= start);
    let b = ev.partition_point(|e| e.tick <= end);
    &ev[a..b]
}

pub fn per_axis_filter(
    plan: &Plan,
    ap: &AxisPlan,
    rec: &Recording,
    update: ThresholdUpdate,
    seed: u64,
) -> Result<(Vec<Node<2>>, Vec<Gaussian<2>>), SixAxisError> {
    let est = |source| SixAxisError::Estimation { seed, source };
    let j = ap.axis;
    let mut kf = per_axis_kalman(plan, ap, update).map_err(est)?;
    let n = plan.ticks_per_sample;
    let mut nodes = Vec::with_capacity(rec.analog.len() * 2);
    for (m, y) in rec.analog.iter().enumerate() {
        let start = m as u64 * n;
        // The applied input (the feedforward in open loop).
        let u = if ap.driven { rec.inputs[m][j] } else { 0.0 };
        let ev = if update == ThresholdUpdate::None {
            &[][..]
        } else {
            period_events(&rec.events[j], start, start + n)
        };
        kf.step(&SVector::<f64, 1>::new(u), ev, y[j], &mut nodes)
            .map_err(est)?;
    }
    let smoothed = twin_estimation::smoother::rts_smooth(&nodes, kf.cache()).map_err(est)?;
    Ok((nodes, smoothed))
}

/// The coupled 12-state threshold filter: per slow period, the events of all
/// axes in time order (those at one tick form one node: prediction over the
/// interval, eqs. 11–12 and 15–16 corrected, then one scalar update per event,
/// eqs. 13–14 corrected with `C_t = e_jᵀ`, or the timing-aware update of
/// [`ThresholdUpdate::TimingAware`] with `C_t A_h⁻¹` and the predicted speed
/// `x̂[6 + j]`), then the six analog samples as sequential scalar updates
/// (eq. 9 corrected, one node). The RTS smoother (eqs. 17–18 corrected) runs
/// over the nodes. Returns the nodes, the `(axis, sensor, direction)` events
/// of each node, and the smoothed states.
#[allow(clippy::type_complexity)]
pub fn coupled_filter(
    plan: &Plan,
    rec: &Recording,
    update: ThresholdUpdate,
    seed: u64,
) -> Result<(Vec<Node<12>>, Vec<Vec<(usize, u32, i8)>>, Vec<Gaussian<12>>), SixAxisError> {
    let est = |source| SixAxisError::Estimation { seed, source };
    let model = &plan.coupled_model;
    let n = plan.ticks_per_sample;
    let cache = TickCache::new(model, plan.tick_s, n as usize).map_err(est)?;
    let half = discretise(model, 0.5 * plan.tick_s).map_err(est)?;
    let a_inv = half.a.try_inverse().ok_or(SixAxisError::Setup(
        "coupled filter: half-tick transition is singular".into(),
    ))?;
    let rows: Vec<Row<12>> = (0..6)
        .map(|j| {
            let mut r = Row::<12>::zeros();
            r[(0, j)] = 1.0;
            r
        })
        .collect();
    let half_rows: Vec<Row<12>> = rows.iter().map(|r| r * a_inv).collect();
    let mut p0 = SMatrix::<f64, 12, 12>::zeros();
    for ap in &plan.axes {
        p0[(ap.axis, ap.axis)] = ap.initial_cov[(0, 0)];
        p0[(6 + ap.axis, 6 + ap.axis)] = ap.initial_cov[(1, 1)];
    }
    let mut g = Gaussian {
        x: SVector::<f64, 12>::zeros(),
        p: p0,
    };
    let mut nodes: Vec<Node<12>> = Vec::with_capacity(rec.analog.len() * 2);
    let mut tags: Vec<Vec<(usize, u32, i8)>> = Vec::with_capacity(rec.analog.len() * 2);
    let mut merged: Vec<(usize, ThresholdEvent)> = Vec::new();
    for (m, y) in rec.analog.iter().enumerate() {
        let start = m as u64 * n;
        let end = start + n;
        let mut u = SVector::<f64, 4>::zeros();
        for ap in plan.axes.iter().filter(|a| a.driven) {
            let uj = rec.inputs[m][ap.axis];
            for k in 0..4 {
                u[k] += ap.pattern[k] * uj;
            }
        }
        merged.clear();
        if update != ThresholdUpdate::None {
            for j in 0..6 {
                merged.extend(
                    period_events(&rec.events[j], start, end)
                        .iter()
                        .map(|e| (j, *e)),
                );
            }
            merged.sort_by(|a, b| a.1.tick.cmp(&b.1.tick).then(a.0.cmp(&b.0)));
        }
        let mut cur = start;
        let mut i = 0;
        while i < merged.len() {
            let tick = merged[i].1.tick;
            let prior = predict(&g, cache.get(tick - cur).map_err(est)?, &u);
            let mut post = prior;
            let mut innovation = Innovation::default();
            let mut tag = Vec::new();
            while i < merged.len() && merged[i].1.tick == tick {
                let (j, e) = merged[i];
                let (p, inn) = match update {
                    ThresholdUpdate::TimingAware => {
                        let speed = post.x[6 + j];
                        let r = speed * speed * plan.tick_s * plan.tick_s / 12.0;
                        let yv = e.level + (half_rows[j] * half.b * u)[(0, 0)];
                        kalman_update(&post, &half_rows[j], yv, r, "coupled timing-aware update")
                    }
                    _ => kalman_update(&post, &rows[j], e.level, 0.0, "coupled perfect update"),
                }
                .map_err(est)?;
                post = p;
                innovation = inn;
                tag.push((j, e.sensor, e.direction));
                i += 1;
            }
            let first = tag.first().copied().unwrap_or((0, 0, 1));
            nodes.push(Node {
                tick,
                kind: NodeKind::Event {
                    sensor: first.1,
                    direction: first.2,
                },
                interval_ticks: tick - cur,
                y: merged[i - 1].1.level,
                prior,
                posterior: post,
                innovation,
            });
            tags.push(tag);
            g = post;
            cur = tick;
        }
        let prior = predict(&g, cache.get(end - cur).map_err(est)?, &u);
        let mut post = prior;
        let mut innovation = Innovation::default();
        for ap in &plan.axes {
            let (p, inn) = kalman_update(
                &post,
                &rows[ap.axis],
                y[ap.axis],
                ap.noise_std_rad.powi(2),
                "coupled analog update",
            )
            .map_err(est)?;
            post = p;
            innovation = inn;
        }
        nodes.push(Node {
            tick: end,
            kind: NodeKind::Sample,
            interval_ticks: end - cur,
            y: y[0],
            prior,
            posterior: post,
            innovation,
        });
        tags.push(Vec::new());
        g = post;
    }
    let smoothed = twin_estimation::smoother::rts_smooth(&nodes, &cache).map_err(est)?;
    Ok((nodes, tags, smoothed))
}
