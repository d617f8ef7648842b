//! The multi-row threshold-event Kalman filter: one state of any size `NX`
//! (the 12-state coupled six-axis stage, say) watched by several threshold
//! sensors, each through its own output row `C_t` (eq. 5), and by several
//! analog outputs `C_p` (eq. 3). It is strategy 2 of the paper (eqs. 10–16
//! corrected) for a state that the one-axis filter
//! [`ThresholdKalman`](crate::threshold::ThresholdKalman) cannot hold, built
//! on the same interval prediction and the same threshold updates (perfect and
//! timing-aware), so both take an event through the same arithmetic.
//!
//! Within a period `(k⁻, k⁺]` the events of all rows are taken in time order.
//! The events at one tick form one node: predict over the interval from the
//! previous node (`A⁻, B⁻, Q⁻`, eqs. 11–12; `A⁺, B⁺, Q⁺`, eqs. 15–16), then one
//! scalar threshold update per event in the order given (eqs. 13–14 corrected
//! with the event's own row, or the timing-aware update of
//! [`ThresholdUpdate::TimingAware`]). The sample node follows at `k⁺`: predict
//! over the rest of the period, then the analog outputs as sequential scalar
//! updates (eq. 9 corrected), which equal the joint vector update because
//! their noises are independent. The RTS smoother
//! ([`rts_smooth`](crate::smoother::rts_smooth), eqs. 17–18 corrected) runs
//! over [`MultiRun::nodes`] with [`MultiRowKalman::cache`].
//!
//! With one threshold row, one analog row and no two events at one tick this
//! is [`ThresholdKalman`](crate::threshold::ThresholdKalman), bit for bit. With
//! events at one tick the one-axis filter makes a node per event (a zero-tick
//! prediction between them, `A = I`, `Q = 0`); this filter makes one node
//! whose posterior is the same.

use std::ops::Range;

use nalgebra::SVector;

use crate::discretise::{ContinuousModel, TickCache};
use crate::kalman::{Gaussian, Innovation, Row, update};
use crate::threshold::{
    HalfTick, IntervalStep, Node, NodeKind, ThresholdEvent, ThresholdRow, ThresholdUpdate,
    check_event_tick,
};
use crate::{EstimationError, Result};

/// A threshold event and the output row that saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowEvent {
    /// Index into [`MultiRowConfig::c_threshold`] (the axis, for the stage).
    pub row: usize,
    /// The crossing; its `level` is `y_t0` in the units of that row's `C_t x`.
    pub event: ThresholdEvent,
}

/// Merges per-row event lists into `out` (cleared first): `rows[j]` are the
/// events of row `j`, each in time order. The result is ordered by tick, then
/// by row, and keeps each row's order among its events at one tick, which is
/// the order [`MultiRowKalman::step`] takes them in.
pub fn merge_events<'a>(
    rows: impl IntoIterator<Item = &'a [ThresholdEvent]>,
    out: &mut Vec<RowEvent>,
) {
    out.clear();
    for (row, events) in rows.into_iter().enumerate() {
        out.extend(events.iter().map(|&event| RowEvent { row, event }));
    }
    // A stable sort: same-tick events of one row keep their order.
    out.sort_by(|a, b| a.event.tick.cmp(&b.event.tick).then(a.row.cmp(&b.row)));
}

/// One analog output: `y_p = C_p x + v`, `var(v) = R` (eq. 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalogRow<const NX: usize> {
    /// `C_p` as the filter believes it.
    pub c_analog: Row<NX>,
    /// `R`, finite and > 0.
    pub r_analog: f64,
}

/// Configuration of a [`MultiRowKalman`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiRowConfig<const NX: usize, const NU: usize> {
    /// Continuous model the filter believes.
    pub model: ContinuousModel<NX, NU>,
    /// Fast-clock tick `T_t` \[s\].
    pub tick_s: f64,
    /// Ticks per slow sample `N` (eq. 4).
    pub ticks_per_sample: u32,
    /// The analog outputs, updated in this order at every slow sample (at
    /// least one).
    pub analog: Vec<AnalogRow<NX>>,
    /// Threshold rows `C_t` (eq. 5), exact; [`RowEvent::row`] indexes them.
    pub c_threshold: Vec<Row<NX>>,
    /// Threshold update model.
    pub update: ThresholdUpdate,
}

/// The nodes of a multi-row run and the events each node took.
#[derive(Debug, Clone, Default)]
pub struct MultiRun<const NX: usize> {
    nodes: Vec<Node<NX>>,
    events: Vec<RowEvent>,
    spans: Vec<Range<usize>>,
}

impl<const NX: usize> MultiRun<NX> {
    /// An empty run with room for `nodes` nodes.
    pub fn with_capacity(nodes: usize) -> Self {
        Self {
            nodes: Vec::with_capacity(nodes),
            events: Vec::new(),
            spans: Vec::with_capacity(nodes),
        }
    }

    /// The nodes in time order, for the smoother and the metrics. A node's
    /// `kind`, `y` and `innovation` are those of its last update (an event
    /// node's other events are in [`node_events`](Self::node_events)).
    pub fn nodes(&self) -> &[Node<NX>] {
        &self.nodes
    }

    /// The events node `i` took, in the order taken (empty for a sample node
    /// or an `i` past the end).
    pub fn node_events(&self, i: usize) -> &[RowEvent] {
        self.spans
            .get(i)
            .and_then(|s| self.events.get(s.clone()))
            .unwrap_or(&[])
    }

    /// The nodes, without the events.
    pub fn into_nodes(self) -> Vec<Node<NX>> {
        self.nodes
    }

    fn push(&mut self, node: Node<NX>, events: &[RowEvent]) {
        let first = self.events.len();
        self.events.extend_from_slice(events);
        self.spans.push(first..self.events.len());
        self.nodes.push(node);
    }
}

/// The threshold-event Kalman filter of a state watched through several
/// threshold rows and several analog rows (module docs).
#[derive(Debug, Clone)]
pub struct MultiRowKalman<const NX: usize, const NU: usize> {
    cfg: MultiRowConfig<NX, NU>,
    step: IntervalStep<NX, NU>,
    /// Per threshold row: `C_t` and the rows of its timing-aware update.
    thresholds: Vec<ThresholdRow<NX, NU>>,
    posterior: Gaussian<NX>,
    tick: u64,
}

impl<const NX: usize, const NU: usize> MultiRowKalman<NX, NU> {
    /// A filter whose posterior at `start_tick` is `initial`.
    ///
    /// # Errors
    /// `ticks_per_sample == 0`, no analog row or one whose `r_analog` is not
    /// finite and > 0, an invalid initial state, or a model that cannot be
    /// discretised (or whose half-tick transition is singular).
    pub fn new(
        cfg: MultiRowConfig<NX, NU>,
        initial: Gaussian<NX>,
        start_tick: u64,
    ) -> Result<Self> {
        if cfg.analog.is_empty() {
            return Err(EstimationError::InvalidParameter {
                name: "analog",
                reason: "at least one analog row is needed".to_owned(),
            });
        }
        if let Some(a) = cfg
            .analog
            .iter()
            .find(|a| !(a.r_analog.is_finite() && a.r_analog > 0.0))
        {
            return Err(EstimationError::InvalidParameter {
                name: "r_analog",
                reason: format!("must be finite and > 0, not {:e}", a.r_analog),
            });
        }
        crate::kalman::check(&initial, "initial state")?;
        crate::kalman::check_finite(
            cfg.analog
                .iter()
                .flat_map(|a| a.c_analog.iter())
                .chain(cfg.c_threshold.iter().flat_map(|c| c.iter())),
            "output rows C_p, C_t",
        )?;
        let step = IntervalStep::new(&cfg.model, cfg.tick_s, cfg.ticks_per_sample)?;
        let half = HalfTick::new(&cfg.model, cfg.tick_s)?;
        let thresholds = cfg
            .c_threshold
            .iter()
            .map(|c| ThresholdRow::new(&cfg.model, &half, c, cfg.tick_s))
            .collect();
        Ok(Self {
            cfg,
            step,
            thresholds,
            posterior: initial,
            tick: start_tick,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MultiRowConfig<NX, NU> {
        &self.cfg
    }

    /// The discretisation cache (`A`, `B`, `Q` for 0..=N ticks, or more after
    /// a longer [`step_interval`](Self::step_interval)), for the smoother.
    pub fn cache(&self) -> &TickCache<NX, NU> {
        self.step.cache()
    }

    /// The current posterior and its tick.
    pub fn posterior(&self) -> (&Gaussian<NX>, u64) {
        (&self.posterior, self.tick)
    }

    /// Restore a stored posterior (roll back to re-run a period).
    pub fn restore(&mut self, posterior: Gaussian<NX>, tick: u64) {
        self.posterior = posterior;
        self.tick = tick;
    }

    /// Process one slow period `(k⁻, k⁻ + N]`: the input `u` held over it,
    /// its threshold events in time order (as [`merge_events`] orders them)
    /// and the analog samples at its end, `y_analog[i]` of
    /// [`MultiRowConfig::analog`]`[i]`. Appends one node per event tick and
    /// one for the sample.
    ///
    /// # Errors
    /// As [`step_interval`](Self::step_interval).
    pub fn step(
        &mut self,
        u: &SVector<f64, NU>,
        events: &[RowEvent],
        y_analog: &[f64],
        run: &mut MultiRun<NX>,
    ) -> Result<()> {
        let end = self.tick + u64::from(self.cfg.ticks_per_sample);
        self.step_interval(u, events, y_analog, end, run)
    }

    /// Process the interval `(k⁻, end_tick]`, `k⁻` the current posterior's
    /// tick: like [`step`](Self::step) for a period of any length, with the
    /// cache grown as [`ThresholdKalman::step_interval`] grows it
    /// (bit-identical to [`step`](Self::step) when `end_tick − k⁻ = N`).
    ///
    /// [`ThresholdKalman::step_interval`]: crate::threshold::ThresholdKalman::step_interval
    ///
    /// # Errors
    /// `end_tick` not after the posterior's tick, `y_analog` not one value per
    /// analog row, an event outside the period, out of order or of an unknown
    /// row, or a failed update (a second perfect update of one row at one
    /// tick has a singular innovation).
    pub fn step_interval(
        &mut self,
        u: &SVector<f64, NU>,
        events: &[RowEvent],
        y_analog: &[f64],
        end_tick: u64,
        run: &mut MultiRun<NX>,
    ) -> Result<()> {
        let start = self.tick;
        if end_tick <= start {
            return Err(EstimationError::InvalidRun {
                reason: format!("sample tick {end_tick} is not after the posterior's tick {start}"),
            });
        }
        if y_analog.len() != self.cfg.analog.len() {
            return Err(EstimationError::InvalidRun {
                reason: format!(
                    "{} analog samples for {} analog rows",
                    y_analog.len(),
                    self.cfg.analog.len()
                ),
            });
        }
        crate::threshold::check_inputs(u.as_slice(), y_analog, events.iter().map(|e| &e.event))?;
        let mut cur = start;
        let mut g = self.posterior;
        if self.cfg.update != ThresholdUpdate::None {
            let mut rest = events;
            while let Some(first) = rest.first() {
                let tick = first.event.tick;
                check_event_tick(tick, start, end_tick, cur)?;
                let at_tick = rest.iter().take_while(|e| e.event.tick == tick).count();
                let (group, later) = rest.split_at(at_tick);
                let interval = tick - cur;
                let prior = self.step.predict(&g, interval, u)?;
                let (mut post, mut innovation) = (prior, Innovation::default());
                for e in group {
                    let row =
                        self.thresholds
                            .get(e.row)
                            .ok_or_else(|| EstimationError::InvalidRun {
                                reason: format!(
                                    "event at tick {tick} on row {} of {} threshold rows",
                                    e.row,
                                    self.thresholds.len()
                                ),
                            })?;
                    (post, innovation) = row.update(&post, e.event.level, u, self.cfg.update)?;
                }
                let last = group.last().map_or(first.event, |e| e.event);
                run.push(
                    Node {
                        tick,
                        kind: NodeKind::Event {
                            sensor: last.sensor,
                            direction: last.direction,
                        },
                        interval_ticks: interval,
                        y: last.level,
                        prior,
                        posterior: post,
                        innovation,
                    },
                    group,
                );
                g = post;
                cur = tick;
                rest = later;
            }
        }
        let interval = end_tick - cur;
        let prior = self.step.predict(&g, interval, u)?;
        let (mut post, mut innovation) = (prior, Innovation::default());
        for (a, &y) in self.cfg.analog.iter().zip(y_analog) {
            (post, innovation) =
                update(&post, &a.c_analog, y, a.r_analog, "analog update (eq. 9)")?;
        }
        run.push(
            Node {
                tick: end_tick,
                kind: NodeKind::Sample,
                interval_ticks: interval,
                // `new` checked that there is at least one analog row.
                y: y_analog.last().copied().unwrap_or(f64::NAN),
                prior,
                posterior: post,
                innovation,
            },
            &[],
        );
        self.posterior = post;
        self.tick = end_tick;
        Ok(())
    }
}
