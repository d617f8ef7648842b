//! The filter in the one-axis loop ([`RunFilter`]): the paper's 2-state
//! filter or the gain-augmented one, each with late-event support, and the
//! RTS smoothing that ends a run.

use nalgebra::SVector;
use twin_estimation::augmented::{AugmentedKalman, NA};
use twin_estimation::hysteresis::{HysteresisKalman, NH};
use twin_estimation::kalman::Gaussian;
use twin_estimation::late::{LateEventFilter, PeriodFilter};
use twin_estimation::{EstimationError, Node, ThresholdEvent, ThresholdKalman};

use crate::sim::run::output::AnalogGainEstimate;

/// The angle–rate part of an augmented, input-bias or hysteresis estimate.
pub(crate) fn head<const NX: usize>(g: &Gaussian<NX>) -> Gaussian<2> {
    Gaussian {
        x: g.x.fixed_rows::<2>(0).into_owned(),
        p: g.p.fixed_view::<2, 2>(0, 0).into_owned(),
    }
}

/// A node projected on `[θ, θ̇]` (its prior and posterior by [`head`]).
pub(crate) fn head_node<const NX: usize>(n: &Node<NX>) -> Node<2> {
    Node {
        tick: n.tick,
        kind: n.kind,
        interval_ticks: n.interval_ticks,
        y: n.y,
        prior: head(&n.prior),
        posterior: head(&n.posterior),
        innovation: n.innovation,
    }
}

/// A smoothed run: nodes (projected on `[θ, θ̇]`), their smoothed
/// estimates, and the augmented filter's gain estimate.
pub(super) struct Smoothed {
    pub(super) nodes: Vec<Node<2>>,
    pub(super) smoothed: Vec<Gaussian<2>>,
    pub(super) analog_gain: Option<AnalogGainEstimate>,
}

/// What the run loop needs of its filter: the paper's 2-state filter and
/// the gain-augmented one, each with late-event support. The run is generic
/// over it, so the 2-state filter of every paper scene is called inline.
pub(super) trait RunFilter {
    /// `(θ̂, θ̂̇)` of the current posterior and its tick.
    fn estimate(&self) -> (f64, f64, u64);
    /// One slow period: its events in time order, then the analog sample.
    fn step(&mut self, u: f64, events: &[ThresholdEvent], y: f64) -> Result<(), EstimationError>;
    /// A late (capacitive) event.
    fn late_event(&mut self, e: ThresholdEvent) -> Result<(), EstimationError>;
    /// The a priori angle of the last node (the ILC's measurement).
    fn last_prior_angle(&self) -> Option<f64>;
    /// Smooth the run (RTS over all nodes, eqs. 17–18).
    /// `gain_scale` multiplies every smoother gain (1 but for the `[fault]`
    /// `smoother_gain_scale`, testing `twin check`).
    fn finish(self, true_gain: f64, gain_scale: f64) -> Result<Smoothed, EstimationError>;
}

/// Every filter of the run loop is a [`LateEventFilter`] around a
/// [`PeriodFilter`]; what differs between them is how a run is smoothed
/// ([`Finish`]).
impl<const NX: usize, F: PeriodFilter<NX, 1> + Finish<NX>> RunFilter for LateEventFilter<NX, 1, F> {
    #[inline]
    fn estimate(&self) -> (f64, f64, u64) {
        let (g, t) = self.filter().posterior();
        (g.x[0], g.x[1], t)
    }
    #[inline]
    fn step(&mut self, u: f64, events: &[ThresholdEvent], y: f64) -> Result<(), EstimationError> {
        LateEventFilter::step(self, &SVector::<f64, 1>::new(u), events, y)
    }
    fn late_event(&mut self, e: ThresholdEvent) -> Result<(), EstimationError> {
        LateEventFilter::late_event(self, e)
    }
    fn last_prior_angle(&self) -> Option<f64> {
        self.nodes().last().map(|n| n.prior.x[0])
    }
    fn finish(self, true_gain: f64, gain_scale: f64) -> Result<Smoothed, EstimationError> {
        F::finish(self, true_gain, gain_scale)
    }
}

/// How a run of one kind of filter is smoothed and reported.
pub(super) trait Finish<const NX: usize>: Sized {
    /// Smooth the run of `lef` (RTS over all nodes, eqs. 17–18), its gains
    /// scaled by `gain_scale` (see [`RunFilter::finish`]).
    fn finish(
        lef: LateEventFilter<NX, 1, Self>,
        true_gain: f64,
        gain_scale: f64,
    ) -> Result<Smoothed, EstimationError>;
}

/// The paper's 2-state filter (`NX = 2`) and the input-bias filter
/// (`NX = 3`): the run sees their `[θ, θ̇]` part.
impl<const NX: usize> Finish<NX> for ThresholdKalman<NX, 1> {
    fn finish(
        lef: LateEventFilter<NX, 1, Self>,
        _true_gain: f64,
        gain_scale: f64,
    ) -> Result<Smoothed, EstimationError> {
        let cache = lef.filter().cache().clone();
        let nodes = lef.into_nodes();
        let smoothed = crate::sim::fault::smooth(&nodes, &cache, gain_scale)?;
        Ok(project(&nodes, &smoothed))
    }
}

/// The hysteresis filter (`NX = 4`): the run sees its `[θ, θ̇]` part; its
/// smoother runs through the sign changes of `z`.
impl Finish<NH> for HysteresisKalman {
    fn finish(
        lef: LateEventFilter<NH, 1, Self>,
        _true_gain: f64,
        gain_scale: f64,
    ) -> Result<Smoothed, EstimationError> {
        let kf = lef.filter();
        let nodes = lef.nodes();
        let smoothed = crate::sim::fault::smooth_mapped(
            nodes,
            kf.cache(),
            gain_scale,
            kf.sign_changes(nodes),
        )?;
        Ok(project(nodes, &smoothed))
    }
}

/// The gain-augmented filter: also the final estimate of the analog gain
/// and offset (= the smoothed value: the end of the run has seen all the
/// data).
impl Finish<NA> for AugmentedKalman {
    fn finish(
        lef: LateEventFilter<NA, 1, Self>,
        true_gain: f64,
        gain_scale: f64,
    ) -> Result<Smoothed, EstimationError> {
        let cache = lef.filter().cache().clone();
        let end = *lef.filter().posterior().0;
        let nodes = lef.into_nodes();
        let smoothed = crate::sim::fault::smooth(&nodes, &cache, gain_scale)?;
        let gain = AnalogGainEstimate {
            true_gain,
            gain: end.x[2],
            gain_std: end.p[(2, 2)].max(0.0).sqrt(),
            offset_rad: end.x[3],
            offset_std_rad: end.p[(3, 3)].max(0.0).sqrt(),
        };
        Ok(Smoothed {
            analog_gain: Some(gain),
            ..project(&nodes, &smoothed)
        })
    }
}

/// The nodes and smoothed estimates of a run projected on `[θ, θ̇]`.
fn project<const NX: usize>(nodes: &[Node<NX>], smoothed: &[Gaussian<NX>]) -> Smoothed {
    Smoothed {
        nodes: nodes.iter().map(head_node).collect(),
        smoothed: smoothed.iter().map(head).collect(),
        analog_gain: None,
    }
}
