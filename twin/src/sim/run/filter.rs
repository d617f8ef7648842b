//! The filter in the one-axis loop: the paper's 2-state filter or the
//! gain-augmented one, each with late-event support, and the RTS smoothing
//! that ends a run.

use nalgebra::SVector;
use twin_estimation::augmented::{AugmentedKalman, NA};
use twin_estimation::kalman::Gaussian;
use twin_estimation::late::LateEventFilter;
use twin_estimation::smoother::rts_smooth;
use twin_estimation::{EstimationError, Node, ThresholdEvent};

use crate::sim::run::output::AnalogGainEstimate;

/// The filter in the loop. The 2-state filter, the hot path of every paper
/// scene, stays inline; the larger augmented one is boxed (one indirection
/// per slow period).
pub(super) enum RunFilter {
    Two(LateEventFilter<2, 1>),
    Aug(Box<LateEventFilter<NA, 1, AugmentedKalman>>),
}

/// The angle–rate part of an augmented estimate.
fn head(g: &Gaussian<NA>) -> Gaussian<2> {
    Gaussian {
        x: g.x.fixed_rows::<2>(0).into_owned(),
        p: g.p.fixed_view::<2, 2>(0, 0).into_owned(),
    }
}

/// A smoothed run: nodes (projected on `[θ, θ̇]`), their smoothed
/// estimates, and the augmented filter's gain estimate.
pub(super) struct Smoothed {
    pub(super) nodes: Vec<Node<2>>,
    pub(super) smoothed: Vec<Gaussian<2>>,
    pub(super) analog_gain: Option<AnalogGainEstimate>,
}

impl RunFilter {
    /// `(θ̂, θ̂̇)` of the current posterior and its tick.
    #[inline]
    pub(super) fn estimate(&self) -> (f64, f64, u64) {
        match self {
            Self::Two(f) => {
                let (g, t) = f.filter().posterior();
                (g.x[0], g.x[1], t)
            }
            Self::Aug(f) => {
                let (g, t) = f.filter().posterior();
                (g.x[0], g.x[1], t)
            }
        }
    }
    #[inline]
    pub(super) fn step(
        &mut self,
        u: f64,
        events: &[ThresholdEvent],
        y: f64,
    ) -> Result<(), EstimationError> {
        let u = SVector::<f64, 1>::new(u);
        match self {
            Self::Two(f) => f.step(&u, events, y),
            Self::Aug(f) => f.step(&u, events, y),
        }
    }
    pub(super) fn late_event(&mut self, e: ThresholdEvent) -> Result<(), EstimationError> {
        match self {
            Self::Two(f) => f.late_event(e),
            Self::Aug(f) => f.late_event(e),
        }
    }
    /// The a priori angle of the last node (the ILC's measurement).
    pub(super) fn last_prior_angle(&self) -> Option<f64> {
        match self {
            Self::Two(f) => f.nodes().last().map(|n| n.prior.x[0]),
            Self::Aug(f) => f.nodes().last().map(|n| n.prior.x[0]),
        }
    }
    /// Smooth the run (RTS over all nodes, eqs. 17–18).
    pub(super) fn finish(self, true_gain: f64) -> Result<Smoothed, EstimationError> {
        match self {
            Self::Two(f) => {
                let cache = f.filter().cache().clone();
                let nodes = f.into_nodes();
                let smoothed = rts_smooth(&nodes, &cache)?;
                Ok(Smoothed {
                    nodes,
                    smoothed,
                    analog_gain: None,
                })
            }
            Self::Aug(f) => {
                let cache = f.filter().cache().clone();
                let end = *f.filter().posterior().0;
                let nodes = f.into_nodes();
                let smoothed = rts_smooth(&nodes, &cache)?;
                let gain = AnalogGainEstimate {
                    true_gain,
                    gain: end.x[2],
                    gain_std: end.p[(2, 2)].max(0.0).sqrt(),
                    offset_rad: end.x[3],
                    offset_std_rad: end.p[(3, 3)].max(0.0).sqrt(),
                };
                let nodes = nodes
                    .iter()
                    .map(|n| Node {
                        tick: n.tick,
                        kind: n.kind,
                        interval_ticks: n.interval_ticks,
                        y: n.y,
                        prior: head(&n.prior),
                        posterior: head(&n.posterior),
                        innovation: n.innovation,
                    })
                    .collect();
                Ok(Smoothed {
                    nodes,
                    smoothed: smoothed.iter().map(head).collect(),
                    analog_gain: Some(gain),
                })
            }
        }
    }
}
