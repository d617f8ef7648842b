//! The threshold-event Kalman filter (strategy 2 of the paper, eqs. 10–16
//! corrected) for one axis, processing one slow period at a time.
//!
//! Within a period `(k⁻, k⁺]` of `N` ticks, every threshold event at tick
//! `k⁻ + n_t` inserts a node: predict with `A⁻, B⁻, Q⁻` over `n_t` ticks
//! (eqs. 11–12), apply the threshold update (eqs. 13–14), continue with
//! `A⁺, B⁺, Q⁺` (eqs. 15–16) to the next event or to the slow sample, where the
//! analog update (eq. 9) follows. Several events are taken in time order. All
//! matrices come from a [`TickCache`], so an event costs no matrix exponential.

use nalgebra::{SMatrix, SVector};

use crate::discretise::{ContinuousModel, Discrete, TickCache, discretise};
use crate::kalman::{Gaussian, Innovation, Row, predict, update};
use crate::{EstimationError, Result};

/// How a threshold event updates the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ThresholdUpdate {
    /// Threshold events are ignored (strategy 1).
    None,
    /// The paper's update: `C_t x(k_t) = y_t0` exactly (R = 0) at the recorded
    /// tick (eqs. 13–14 corrected).
    Perfect,
    /// Accounts for the clock resolution. By eq. 6 the level was crossed at an
    /// unknown time in the last tick `(k_t − T_t, k_t]`, uniform to first order.
    /// The update measures the state at the interval's midpoint,
    /// `C_t x(k_t − T_t/2) = y_t0`, i.e. `C_t A_h⁻¹ (x(k_t) − B_h u) = y_t0` with
    /// `A_h, B_h` over `T_t/2`, with variance `ẏ_t² T_t² / 12` where `ẏ_t` is the
    /// predicted crossing speed `C_t (A_c x̂ + B_c u)`.
    TimingAware,
}

/// A threshold crossing as the filter sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThresholdEvent {
    /// Fast-clock tick at which the crossing was recorded (eq. 6).
    pub tick: u64,
    /// Sensor index.
    pub sensor: u32,
    /// Threshold level `y_t0` in the units of `C_t x`.
    pub level: f64,
    /// +1 rising, −1 falling.
    pub direction: i8,
}

/// What a stored node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum NodeKind {
    /// A slow sample with an analog measurement.
    Sample,
    /// A threshold event.
    Event {
        /// Sensor index.
        sensor: u32,
        /// +1 rising, −1 falling.
        direction: i8,
    },
}

/// One filter node, stored for the smoother and the metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Node<const NX: usize> {
    /// Tick of the node.
    pub tick: u64,
    /// Sample or event.
    pub kind: NodeKind,
    /// Ticks since the previous node (the interval of the `A` into this node).
    pub interval_ticks: u64,
    /// The measurement: analog sample `y_p`, or the level `y_t0` of an event.
    pub y: f64,
    /// A priori estimate at the node (`x̂`, `P`).
    pub prior: Gaussian<NX>,
    /// A posteriori estimate at the node (`x̂_c`, `Z`).
    pub posterior: Gaussian<NX>,
    /// Innovation of the node's update (zero variance when no update was made).
    pub innovation: Innovation,
}

/// Configuration of a threshold filter for one axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisFilterConfig<const NX: usize, const NU: usize> {
    /// Continuous model the filter believes.
    pub model: ContinuousModel<NX, NU>,
    /// Fast-clock tick `T_t` \[s\].
    pub tick_s: f64,
    /// Ticks per slow sample `N` (eq. 4).
    pub ticks_per_sample: u32,
    /// Analog sensor row `C_p` as the filter believes it (eq. 3).
    pub c_analog: Row<NX>,
    /// Analog noise variance `R`.
    pub r_analog: f64,
    /// Threshold sensor row `C_t` (eq. 5), exact.
    pub c_threshold: Row<NX>,
    /// Threshold update model.
    pub update: ThresholdUpdate,
}

/// The rows of the timing-aware update of a level seen through `c`: the
/// level was crossed at mid-tick, so the event measures
/// `c A_h⁻¹ (x − B_h u)` (A_h, B_h over `tick_s / 2`), returned as the row
/// `c A_h⁻¹` and input row `c A_h⁻¹ B_h`; and the crossing speed
/// `c (A x + B u)` as the rows `c A`, `c B`.
///
/// # Errors
/// A half-tick transition that cannot be discretised or inverted.
#[allow(clippy::type_complexity)]
pub(crate) fn timing_rows<const NX: usize, const NU: usize>(
    model: &ContinuousModel<NX, NU>,
    c: &Row<NX>,
    tick_s: f64,
) -> Result<(Row<NX>, SMatrix<f64, 1, NU>, Row<NX>, SMatrix<f64, 1, NU>)> {
    let half = discretise(model, 0.5 * tick_s)?;
    let a_inv = half
        .a
        .try_inverse()
        .ok_or(EstimationError::InvalidParameter {
            name: "model",
            reason: "half-tick transition is singular".to_owned(),
        })?;
    let half_row = c * a_inv;
    Ok((half_row, half_row * half.b, c * model.a, c * model.b))
}

/// The threshold-event Kalman filter of one axis.
#[derive(Debug, Clone)]
pub struct ThresholdKalman<const NX: usize, const NU: usize> {
    cfg: AxisFilterConfig<NX, NU>,
    cache: TickCache<NX, NU>,
    /// `C_t A_h⁻¹` and `C_t A_h⁻¹ B_h` over half a tick (timing-aware update).
    half_tick_row: Row<NX>,
    half_tick_input: SMatrix<f64, 1, NU>,
    /// `C_t A_c` and `C_t B_c`: the predicted crossing speed.
    rate_row: Row<NX>,
    rate_input: SMatrix<f64, 1, NU>,
    posterior: Gaussian<NX>,
    tick: u64,
}

impl<const NX: usize, const NU: usize> ThresholdKalman<NX, NU> {
    /// A filter whose posterior at `start_tick` is `initial`.
    pub fn new(
        cfg: AxisFilterConfig<NX, NU>,
        initial: Gaussian<NX>,
        start_tick: u64,
    ) -> Result<Self> {
        if cfg.ticks_per_sample == 0 {
            return Err(EstimationError::InvalidParameter {
                name: "ticks_per_sample",
                reason: "must be >= 1".to_owned(),
            });
        }
        if !(cfg.r_analog.is_finite() && cfg.r_analog > 0.0) {
            return Err(EstimationError::InvalidParameter {
                name: "r_analog",
                reason: "must be finite and > 0".to_owned(),
            });
        }
        crate::kalman::check(&initial, "initial state")?;
        let cache = TickCache::new(&cfg.model, cfg.tick_s, cfg.ticks_per_sample as usize)?;
        let (half_tick_row, half_tick_input, rate_row, rate_input) =
            timing_rows(&cfg.model, &cfg.c_threshold, cfg.tick_s)?;
        Ok(Self {
            cfg,
            cache,
            half_tick_row,
            half_tick_input,
            rate_row,
            rate_input,
            posterior: initial,
            tick: start_tick,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AxisFilterConfig<NX, NU> {
        &self.cfg
    }

    /// The discretisation cache (`A`, `B`, `Q` for 0..=N ticks).
    pub fn cache(&self) -> &TickCache<NX, NU> {
        &self.cache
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

    /// Process one slow period: the input `u` held over it, the threshold events
    /// inside it (ticks in `(k⁻, k⁻ + N]`, in time order) and the analog sample
    /// `y_analog` at its end. Appends one node per event and one for the sample.
    pub fn step(
        &mut self,
        u: &SVector<f64, NU>,
        events: &[ThresholdEvent],
        y_analog: f64,
        nodes: &mut Vec<Node<NX>>,
    ) -> Result<()> {
        let end = self.tick + u64::from(self.cfg.ticks_per_sample);
        self.step_interval(u, events, y_analog, end, nodes)
    }

    /// Process one interval of arbitrary length ending at `end_tick` (a lab
    /// recording whose ADC jitters): like [`step`](Self::step), but the period
    /// is `(k⁻, end_tick]` with `k⁻` the current posterior's tick, not `N` ticks.
    /// Every prediction is the exact discretisation over the true number of
    /// ticks. The cache grows lazily (by at least half its size, so a jittery
    /// recording triggers a few rebuilds, not one per row) up to
    /// `max(64 N, 4096)` ticks; a longer interval (a gap in the recording) is
    /// discretised on the spot without caching. Results are bit-identical to
    /// [`step`](Self::step) when `end_tick − k⁻ = N`.
    pub fn step_interval(
        &mut self,
        u: &SVector<f64, NU>,
        events: &[ThresholdEvent],
        y_analog: f64,
        end_tick: u64,
        nodes: &mut Vec<Node<NX>>,
    ) -> Result<()> {
        let start = self.tick;
        if end_tick <= start {
            return Err(EstimationError::InvalidRun {
                reason: format!("sample tick {end_tick} is not after the posterior's tick {start}"),
            });
        }
        let mut cur = start;
        let mut g = self.posterior;
        if self.cfg.update != ThresholdUpdate::None {
            for e in events {
                if e.tick <= start || e.tick > end_tick || e.tick < cur {
                    return Err(EstimationError::EventOutOfPeriod {
                        tick: e.tick,
                        start,
                        end: end_tick,
                    });
                }
                let interval = e.tick - cur;
                let d = self.discrete_over(interval)?;
                let prior = predict(&g, &d, u);
                let (post, innovation) = self.threshold_update(&prior, e, u)?;
                nodes.push(Node {
                    tick: e.tick,
                    kind: NodeKind::Event {
                        sensor: e.sensor,
                        direction: e.direction,
                    },
                    interval_ticks: interval,
                    y: e.level,
                    prior,
                    posterior: post,
                    innovation,
                });
                g = post;
                cur = e.tick;
            }
        }
        let interval = end_tick - cur;
        let d = self.discrete_over(interval)?;
        let prior = predict(&g, &d, u);
        let (post, innovation) = update(
            &prior,
            &self.cfg.c_analog,
            y_analog,
            self.cfg.r_analog,
            "analog update (eq. 9)",
        )?;
        nodes.push(Node {
            tick: end_tick,
            kind: NodeKind::Sample,
            interval_ticks: interval,
            y: y_analog,
            prior,
            posterior: post,
            innovation,
        });
        self.posterior = post;
        self.tick = end_tick;
        Ok(())
    }

    /// `A, B, Q` over `ticks` ticks: from the cache, growing it when needed
    /// (see [`step_interval`](Self::step_interval)). The cached entry for `n`
    /// ticks is `discretise(model, n T_t)` whatever the cache size, so growing
    /// never changes a result.
    pub fn discrete_over(&mut self, ticks: u64) -> Result<Discrete<NX, NU>> {
        let max = self.cache.max_ticks() as u64;
        if ticks <= max {
            return self.cache.get(ticks).copied();
        }
        let cap = (64 * u64::from(self.cfg.ticks_per_sample)).max(4096);
        if ticks > cap {
            return discretise(&self.cfg.model, ticks as f64 * self.cfg.tick_s);
        }
        let new_max = ticks.max(max + max / 2).min(cap);
        self.cache = TickCache::new(&self.cfg.model, self.cfg.tick_s, new_max as usize)?;
        self.cache.get(ticks).copied()
    }

    /// The threshold update of one event (eqs. 13–14 corrected, or timing-aware).
    fn threshold_update(
        &self,
        prior: &Gaussian<NX>,
        e: &ThresholdEvent,
        u: &SVector<f64, NU>,
    ) -> Result<(Gaussian<NX>, Innovation)> {
        match self.cfg.update {
            ThresholdUpdate::TimingAware => {
                let speed = (self.rate_row * prior.x + self.rate_input * u)[(0, 0)];
                let r = speed * speed * self.cfg.tick_s * self.cfg.tick_s / 12.0;
                let y = e.level + (self.half_tick_input * u)[(0, 0)];
                update(
                    prior,
                    &self.half_tick_row,
                    y,
                    r,
                    "timing-aware threshold update",
                )
            }
            _ => update(
                prior,
                &self.cfg.c_threshold,
                e.level,
                0.0,
                "perfect threshold update (eqs. 13-14)",
            ),
        }
    }
}
