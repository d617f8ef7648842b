//! The estimators of the six-axis study on one recording: six per-axis
//! 2-state threshold filters and the coupled 12-state filter, each RTS
//! smoothed.

use nalgebra::{SMatrix, SVector};
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::multi::{AnalogRow, MultiRowConfig, MultiRowKalman, MultiRun, merge_events};
use twin_estimation::{Node, ThresholdEvent, ThresholdUpdate};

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

/// What the coupled filter produced for one seed.
#[derive(Debug)]
pub struct CoupledRun {
    /// One node per event tick and per slow sample.
    pub nodes: Vec<Node<12>>,
    /// The `(axis, sensor, direction)` events of each node (empty for a sample).
    pub tags: Vec<Vec<(usize, u32, i8)>>,
    /// The RTS-smoothed state at each node.
    pub smoothed: Vec<Gaussian<12>>,
}

/// The coupled 12-state threshold filter, [`MultiRowKalman`] with one
/// threshold row `C_t = e_jᵀ` per axis and the six analog outputs (module
/// docs of [`twin_estimation::multi`]: events of all axes in time order,
/// those at one tick one node, eqs. 11–16 corrected; the analog samples as
/// sequential scalar updates, eq. 9 corrected), then the RTS smoother
/// (eqs. 17–18 corrected) over its nodes.
pub fn coupled_filter(
    plan: &Plan,
    rec: &Recording,
    update: ThresholdUpdate,
    seed: u64,
) -> Result<CoupledRun, SixAxisError> {
    let est = |source| SixAxisError::Estimation { seed, source };
    let unit = |j: usize| {
        let mut r = Row::<12>::zeros();
        r[(0, j)] = 1.0;
        r
    };
    let mut p0 = SMatrix::<f64, 12, 12>::zeros();
    for ap in &plan.axes {
        p0[(ap.axis, ap.axis)] = ap.initial_cov[(0, 0)];
        p0[(6 + ap.axis, 6 + ap.axis)] = ap.initial_cov[(1, 1)];
    }
    let cfg = MultiRowConfig {
        model: plan.coupled_model,
        tick_s: plan.tick_s,
        ticks_per_sample: plan.ticks_per_sample as u32,
        analog: plan
            .axes
            .iter()
            .map(|ap| AnalogRow {
                c_analog: unit(ap.axis),
                r_analog: ap.noise_std_rad.powi(2),
            })
            .collect(),
        c_threshold: (0..6).map(unit).collect(),
        update,
    };
    let initial = Gaussian {
        x: SVector::<f64, 12>::zeros(),
        p: p0,
    };
    let mut kf = MultiRowKalman::new(cfg, initial, 0).map_err(est)?;
    let n = plan.ticks_per_sample;
    let mut run = MultiRun::with_capacity(rec.analog.len() * 2);
    let mut merged = Vec::new();
    let mut y_analog = Vec::with_capacity(plan.axes.len());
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
            merge_events(
                rec.events.iter().map(|ev| period_events(ev, start, end)),
                &mut merged,
            );
        }
        y_analog.clear();
        y_analog.extend(plan.axes.iter().map(|ap| y[ap.axis]));
        kf.step(&u, &merged, &y_analog, &mut run).map_err(est)?;
    }
    let smoothed = twin_estimation::smoother::rts_smooth(run.nodes(), kf.cache()).map_err(est)?;
    let tags = (0..run.nodes().len())
        .map(|i| {
            run.node_events(i)
                .iter()
                .map(|e| (e.row, e.event.sensor, e.event.direction))
                .collect()
        })
        .collect();
    Ok(CoupledRun {
        nodes: run.into_nodes(),
        tags,
        smoothed,
    })
}
