//! Late threshold events (docs/design.md, "One slow period, as data flows",
//! step 3): a peak detector only knows a
//! crossing after the peak has passed, so its event can arrive one or more
//! slow periods after the period it belongs to. [`LateEventFilter`] keeps the
//! posterior at the start of each recent period with that period's input,
//! events and analog sample; a late event rolls the filter back to the stored
//! posterior of its period and re-runs every period since, with the event
//! inserted in time order. Nothing is dropped: an event older than the kept
//! horizon is an error, not a silent loss.
//!
//! Any filter that processes one slow period at a time and can be rolled back
//! ([`PeriodFilter`]) can be wrapped: the 2-state [`ThresholdKalman`] and the
//! gain-augmented [`AugmentedKalman`].

use std::collections::VecDeque;

use nalgebra::SVector;

use crate::augmented::{AugmentedKalman, NA};
use crate::kalman::Gaussian;
use crate::threshold::{Node, ThresholdEvent, ThresholdKalman};
use crate::{EstimationError, Result};

/// A filter that processes one slow period at a time and can be rolled back
/// to a stored posterior: what [`LateEventFilter`] needs to re-run periods.
pub trait PeriodFilter<const NX: usize, const NU: usize> {
    /// Ticks per slow period `N`.
    fn ticks_per_sample(&self) -> u32;
    /// The current posterior and its tick.
    fn posterior(&self) -> (&Gaussian<NX>, u64);
    /// Restore a stored posterior (roll back to re-run a period).
    fn restore(&mut self, posterior: Gaussian<NX>, tick: u64);
    /// One slow period: the input held over it, its events in time order
    /// and the analog sample at its end; appends one node per event and one
    /// for the sample.
    fn step(
        &mut self,
        u: &SVector<f64, NU>,
        events: &[ThresholdEvent],
        y: f64,
        nodes: &mut Vec<Node<NX>>,
    ) -> Result<()>;
}

impl<const NX: usize, const NU: usize> PeriodFilter<NX, NU> for ThresholdKalman<NX, NU> {
    fn ticks_per_sample(&self) -> u32 {
        self.config().ticks_per_sample
    }
    fn posterior(&self) -> (&Gaussian<NX>, u64) {
        ThresholdKalman::posterior(self)
    }
    fn restore(&mut self, posterior: Gaussian<NX>, tick: u64) {
        ThresholdKalman::restore(self, posterior, tick);
    }
    fn step(
        &mut self,
        u: &SVector<f64, NU>,
        events: &[ThresholdEvent],
        y: f64,
        nodes: &mut Vec<Node<NX>>,
    ) -> Result<()> {
        ThresholdKalman::step(self, u, events, y, nodes)
    }
}

impl PeriodFilter<NA, 1> for AugmentedKalman {
    fn ticks_per_sample(&self) -> u32 {
        self.config().ticks_per_sample
    }
    fn posterior(&self) -> (&Gaussian<NA>, u64) {
        AugmentedKalman::posterior(self)
    }
    fn restore(&mut self, posterior: Gaussian<NA>, tick: u64) {
        AugmentedKalman::restore(self, posterior, tick);
    }
    fn step(
        &mut self,
        u: &SVector<f64, 1>,
        events: &[ThresholdEvent],
        y: f64,
        nodes: &mut Vec<Node<NA>>,
    ) -> Result<()> {
        AugmentedKalman::step(self, u[0], events, y, nodes)
    }
}

/// One processed slow period, enough to re-run it.
#[derive(Debug, Clone)]
struct Period<const NX: usize, const NU: usize> {
    start: Gaussian<NX>,
    start_tick: u64,
    u: SVector<f64, NU>,
    events: Vec<ThresholdEvent>,
    y: f64,
    first_node: usize,
}

/// A threshold filter that accepts events after their period was processed.
#[derive(Debug, Clone)]
pub struct LateEventFilter<const NX: usize, const NU: usize, F = ThresholdKalman<NX, NU>> {
    kf: F,
    history: VecDeque<Period<NX, NU>>,
    horizon_periods: usize,
    nodes: Vec<Node<NX>>,
    rollbacks: u64,
}

impl<const NX: usize, const NU: usize, F: PeriodFilter<NX, NU>> LateEventFilter<NX, NU, F> {
    /// Wrap a filter; events up to `horizon_periods` periods late are accepted.
    pub fn new(kf: F, horizon_periods: usize) -> Result<Self> {
        if horizon_periods == 0 {
            return Err(EstimationError::InvalidParameter {
                name: "horizon_periods",
                reason: "must be >= 1".to_owned(),
            });
        }
        Ok(Self {
            kf,
            history: VecDeque::with_capacity(horizon_periods + 1),
            horizon_periods,
            nodes: Vec::new(),
            rollbacks: 0,
        })
    }

    /// Process one slow period (see [`PeriodFilter::step`]); `events` are
    /// those already known for it.
    pub fn step(&mut self, u: &SVector<f64, NU>, events: &[ThresholdEvent], y: f64) -> Result<()> {
        let (start, start_tick) = self.kf.posterior();
        // Reuse the oldest period's event buffer once the horizon is full:
        // no allocation per period on the hot path.
        let mut buf = if self.history.len() >= self.horizon_periods {
            self.history
                .pop_front()
                .map(|p| p.events)
                .unwrap_or_default()
        } else {
            Vec::new()
        };
        buf.clear();
        buf.extend_from_slice(events);
        let period = Period {
            start: *start,
            start_tick,
            u: *u,
            events: buf,
            y,
            first_node: self.nodes.len(),
        };
        self.kf.step(u, events, y, &mut self.nodes)?;
        self.history.push_back(period);
        Ok(())
    }

    /// Deliver an event whose period may already have been processed: roll
    /// back to that period's stored posterior and re-run to the present.
    pub fn late_event(&mut self, e: ThresholdEvent) -> Result<()> {
        let n = u64::from(self.kf.ticks_per_sample());
        let (_, now) = self.kf.posterior();
        let Some(first) = self.history.front() else {
            return Err(EstimationError::EventOutOfPeriod {
                tick: e.tick,
                start: now,
                end: now,
            });
        };
        // Checked before the event is stored: a bad event must not stay in
        // the history that later roll-backs re-run.
        crate::kalman::check_finite(&[e.level], "threshold event level")?;
        if e.tick <= first.start_tick || e.tick > now {
            return Err(EstimationError::EventOutOfPeriod {
                tick: e.tick,
                start: first.start_tick,
                end: now,
            });
        }
        let idx = ((e.tick - 1 - first.start_tick) / n) as usize;
        let p = &mut self.history[idx];
        let at = p.events.partition_point(|x| x.tick <= e.tick);
        p.events.insert(at, e);
        self.kf.restore(p.start, p.start_tick);
        self.nodes.truncate(p.first_node);
        for i in idx..self.history.len() {
            let p = &mut self.history[i];
            p.start = *self.kf.posterior().0;
            p.first_node = self.nodes.len();
            self.kf.step(&p.u, &p.events, p.y, &mut self.nodes)?;
        }
        self.rollbacks += 1;
        Ok(())
    }

    /// All nodes so far (for the smoother and the metrics).
    pub fn nodes(&self) -> &[Node<NX>] {
        &self.nodes
    }

    /// Take the nodes out.
    pub fn into_nodes(self) -> Vec<Node<NX>> {
        self.nodes
    }

    /// The wrapped filter.
    pub fn filter(&self) -> &F {
        &self.kf
    }

    /// Roll-backs performed.
    pub fn rollbacks(&self) -> u64 {
        self.rollbacks
    }
}
