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

impl ThresholdUpdate {
    /// Every update, in the order of the paper's strategies.
    pub const ALL: [Self; 3] = [Self::None, Self::Perfect, Self::TimingAware];

    /// The serialised name, as written in scene files, `model.toml`, output
    /// paths and summaries: `"none"`, `"perfect"`, `"timing_aware"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Perfect => "perfect",
            Self::TimingAware => "timing_aware",
        }
    }

    /// The update of a serialised name ([`Self::name`]); `None` for any other
    /// text.
    ///
    /// ```
    /// use twin_estimation::ThresholdUpdate;
    /// for u in ThresholdUpdate::ALL {
    ///     assert_eq!(ThresholdUpdate::from_name(u.name()), Some(u));
    /// }
    /// assert_eq!(ThresholdUpdate::from_name("ideal"), None);
    /// ```
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|u| u.name() == name)
    }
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

/// The half-tick discretisation behind the timing-aware update: `A_h, B_h`
/// over `T_t / 2` and `A_h⁻¹`, computed once per filter and shared by all of
/// its threshold rows.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HalfTick<const NX: usize, const NU: usize> {
    /// `A_h, B_h, Q_h` over half a tick.
    half: Discrete<NX, NU>,
    /// `A_h⁻¹`.
    a_inv: SMatrix<f64, NX, NX>,
}

impl<const NX: usize, const NU: usize> HalfTick<NX, NU> {
    /// Discretise `model` over `tick_s / 2` and invert its transition.
    ///
    /// # Errors
    /// A half-tick transition that cannot be discretised or inverted.
    pub(crate) fn new(model: &ContinuousModel<NX, NU>, tick_s: f64) -> Result<Self> {
        let half = discretise(model, 0.5 * tick_s)?;
        let a_inv = half
            .a
            .try_inverse()
            .ok_or(EstimationError::InvalidParameter {
                name: "model",
                reason: "half-tick transition is singular".to_owned(),
            })?;
        Ok(Self { half, a_inv })
    }
}

/// One threshold sensor's output row `C_t` (eq. 5) and the rows of its
/// timing-aware update: the level was crossed at mid-tick, so the event
/// measures `C_t A_h⁻¹ (x − B_h u)` (`A_h, B_h` over `T_t / 2`), kept as the
/// row `C_t A_h⁻¹` and input row `C_t A_h⁻¹ B_h`; the crossing speed
/// `C_t (A_c x + B_c u)` as the rows `C_t A_c`, `C_t B_c`. Shared by the
/// 2-state, the augmented and the multi-row filters, so all of them take a
/// threshold event through the same arithmetic.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ThresholdRow<const NX: usize, const NU: usize> {
    /// `C_t`.
    pub(crate) c: Row<NX>,
    /// `C_t A_h⁻¹`.
    pub(crate) half_row: Row<NX>,
    /// `C_t A_h⁻¹ B_h`.
    pub(crate) half_input: SMatrix<f64, 1, NU>,
    /// `C_t A_c`.
    pub(crate) rate_row: Row<NX>,
    /// `C_t B_c`.
    pub(crate) rate_input: SMatrix<f64, 1, NU>,
    /// `T_t` [s].
    tick_s: f64,
}

impl<const NX: usize, const NU: usize> ThresholdRow<NX, NU> {
    /// The rows of `c` for `model` whose half-tick discretisation is `half`
    /// (computed by [`HalfTick::new`] over the same `tick_s`).
    pub(crate) fn new(
        model: &ContinuousModel<NX, NU>,
        half: &HalfTick<NX, NU>,
        c: &Row<NX>,
        tick_s: f64,
    ) -> Self {
        let half_row = c * half.a_inv;
        Self {
            c: *c,
            half_row,
            half_input: half_row * half.half.b,
            rate_row: c * model.a,
            rate_input: c * model.b,
            tick_s,
        }
    }

    /// The innovation the update of an event at `level` would have on `g`
    /// (the same rows and variance as [`update`](Self::update)), for the
    /// event gate.
    #[inline]
    pub(crate) fn innovation(
        &self,
        g: &Gaussian<NX>,
        level: f64,
        u: &SVector<f64, NU>,
        mode: ThresholdUpdate,
    ) -> Innovation {
        let (row, y, r) = match mode {
            ThresholdUpdate::TimingAware => {
                let speed = (self.rate_row * g.x + self.rate_input * u)[(0, 0)];
                let r = speed * speed * self.tick_s * self.tick_s / 12.0;
                (&self.half_row, level + (self.half_input * u)[(0, 0)], r)
            }
            _ => (&self.c, level, 0.0),
        };
        innovation(g, row, y, r)
    }

    /// The threshold update of an event at `level` on the estimate `g` at
    /// the event's tick, under the input `u` held over the period.
    ///
    /// * [`ThresholdUpdate::TimingAware`]: `C_t A_h⁻¹ x = y_t0 + C_t A_h⁻¹ B_h u`
    ///   with variance `ẏ_t² T_t² / 12`, `ẏ_t = C_t (A_c x̂ + B_c u)` the
    ///   crossing speed predicted from `g`.
    /// * otherwise the perfect update `C_t x = y_t0`, R = 0 (eqs. 13–14
    ///   corrected).
    ///
    /// # Errors
    /// A singular innovation variance or a non-PSD result
    /// ([`kalman::update`](crate::kalman::update)).
    #[inline]
    pub(crate) fn update(
        &self,
        g: &Gaussian<NX>,
        level: f64,
        u: &SVector<f64, NU>,
        mode: ThresholdUpdate,
    ) -> Result<(Gaussian<NX>, Innovation)> {
        match mode {
            ThresholdUpdate::TimingAware => {
                let speed = (self.rate_row * g.x + self.rate_input * u)[(0, 0)];
                let r = speed * speed * self.tick_s * self.tick_s / 12.0;
                let y = level + (self.half_input * u)[(0, 0)];
                update(g, &self.half_row, y, r, "timing-aware threshold update")
            }
            _ => update(
                g,
                &self.c,
                level,
                0.0,
                "perfect threshold update (eqs. 13-14)",
            ),
        }
    }
}

/// The interval prediction shared by the threshold filters (eqs. 11–12 and
/// 15–16 corrected): `A, B, Q` over any whole number of ticks from a
/// [`TickCache`] of at least one slow period, grown on demand.
#[derive(Debug, Clone)]
pub(crate) struct IntervalStep<const NX: usize, const NU: usize> {
    model: ContinuousModel<NX, NU>,
    tick_s: f64,
    ticks_per_sample: u32,
    cache: TickCache<NX, NU>,
}

impl<const NX: usize, const NU: usize> IntervalStep<NX, NU> {
    /// A cache of `0..=ticks_per_sample` ticks of `tick_s` for `model`.
    ///
    /// # Errors
    /// `ticks_per_sample == 0`, a bad `tick_s` or a failed discretisation.
    pub(crate) fn new(
        model: &ContinuousModel<NX, NU>,
        tick_s: f64,
        ticks_per_sample: u32,
    ) -> Result<Self> {
        if ticks_per_sample == 0 {
            return Err(EstimationError::InvalidParameter {
                name: "ticks_per_sample",
                reason: "must be >= 1".to_owned(),
            });
        }
        let cache = TickCache::new(model, tick_s, ticks_per_sample as usize)?;
        Ok(Self {
            model: *model,
            tick_s,
            ticks_per_sample,
            cache,
        })
    }

    /// The discretisation cache.
    pub(crate) fn cache(&self) -> &TickCache<NX, NU> {
        &self.cache
    }

    /// The prediction of `g` over `ticks` ticks under the held input `u`
    /// (eqs. 11–12 and 15–16 corrected, [`kalman::predict`](crate::kalman::predict)),
    /// with `A, B, Q` as [`discrete_over`](Self::discrete_over) gives them.
    ///
    /// # Errors
    /// A failed discretisation.
    #[inline]
    pub(crate) fn predict(
        &mut self,
        g: &Gaussian<NX>,
        ticks: u64,
        u: &SVector<f64, NU>,
    ) -> Result<Gaussian<NX>> {
        if ticks <= self.cache.max_ticks() as u64 {
            return Ok(predict(g, self.cache.get(ticks)?, u));
        }
        let d = self.discrete_over(ticks)?;
        Ok(predict(g, &d, u))
    }

    /// `A, B, Q` over `ticks` ticks (see [`ThresholdKalman::discrete_over`]).
    pub(crate) fn discrete_over(&mut self, ticks: u64) -> Result<Discrete<NX, NU>> {
        let max = self.cache.max_ticks() as u64;
        if ticks <= max {
            return self.cache.get(ticks).copied();
        }
        let cap = (64 * u64::from(self.ticks_per_sample)).max(4096);
        if ticks > cap {
            return discretise(&self.model, ticks as f64 * self.tick_s);
        }
        let new_max = ticks.max(max + max / 2).min(cap);
        self.cache = TickCache::new(&self.model, self.tick_s, new_max as usize)?;
        self.cache.get(ticks).copied()
    }
}

/// The innovation `ν = y − C x̂`, `S = C P C' + R` of a scalar update.
#[inline]
pub(crate) fn innovation<const NX: usize>(
    g: &Gaussian<NX>,
    c: &Row<NX>,
    y: f64,
    r: f64,
) -> Innovation {
    Innovation {
        residual: y - (c * g.x)[(0, 0)],
        variance: (c * g.p * c.transpose())[(0, 0)] + r,
    }
}

/// The event gate (issue 16): a threshold event is taken only when its
/// innovation is consistent with the prediction, `ν²/S ≤ nis_max`. An event
/// with `S ≤ 0` (a second perfect update of the same level at the same tick:
/// a doubled pulse) or a larger NIS (a spurious pulse, or one far off in
/// time) is skipped instead of updating, so a faulty sensor degrades the
/// estimate rather than aborting the run. `None`: every event is taken.
#[inline]
pub(crate) fn gated(gate: Option<f64>, i: &Innovation) -> bool {
    gate.is_some_and(|max| !(i.variance > 0.0 && i.nis() <= max))
}

/// Checks that an event at `tick` lies in the period `(start, end]` and not
/// before `cur`, the tick of the previous node.
pub(crate) fn check_event_tick(tick: u64, start: u64, end: u64, cur: u64) -> Result<()> {
    if tick <= start || tick > end || tick < cur {
        return Err(EstimationError::EventOutOfPeriod { tick, start, end });
    }
    Ok(())
}

/// Checks a period's inputs before anything is predicted or stored: the input
/// `u`, the analog samples and every event's level must be finite
/// ([`EstimationError::NonFinite`] names which is not), so a bad value is
/// reported as the input it was and the filter is left unchanged.
#[inline]
pub(crate) fn check_inputs<'a>(
    u: &[f64],
    y_analog: &[f64],
    events: impl IntoIterator<Item = &'a ThresholdEvent>,
) -> Result<()> {
    crate::kalman::check_finite(u, "input u")?;
    crate::kalman::check_finite(y_analog, "analog sample")?;
    crate::kalman::check_finite(
        events.into_iter().map(|e| &e.level),
        "threshold event level",
    )
}

/// `nis_max` if it is finite and > 0.
pub(crate) fn check_gate(nis_max: f64) -> Result<f64> {
    if nis_max.is_finite() && nis_max > 0.0 {
        Ok(nis_max)
    } else {
        Err(EstimationError::InvalidParameter {
            name: "nis_max",
            reason: format!("the event gate must be finite and > 0, not {nis_max}"),
        })
    }
}

/// The threshold-event Kalman filter of one axis.
#[derive(Debug, Clone)]
pub struct ThresholdKalman<const NX: usize, const NU: usize> {
    cfg: AxisFilterConfig<NX, NU>,
    step: IntervalStep<NX, NU>,
    /// `C_t` and the rows of its timing-aware update.
    threshold: ThresholdRow<NX, NU>,
    posterior: Gaussian<NX>,
    tick: u64,
    /// The event gate ([`set_event_gate`](Self::set_event_gate)).
    gate: Option<f64>,
}

impl<const NX: usize, const NU: usize> ThresholdKalman<NX, NU> {
    /// Gate threshold events by their innovation: an event whose normalised
    /// innovation squared `ν²/S` exceeds `nis_max`, or whose innovation
    /// variance is not positive, is skipped (no node, no update). For a
    /// faulty threshold sensor: doubled, spurious or mistimed pulses. Off by
    /// default.
    ///
    /// # Errors
    /// `nis_max` not finite and > 0.
    pub fn set_event_gate(&mut self, nis_max: f64) -> Result<()> {
        self.gate = Some(check_gate(nis_max)?);
        Ok(())
    }

    /// A filter whose posterior at `start_tick` is `initial`.
    ///
    /// # Errors
    /// `ticks_per_sample == 0`, a non-positive `r_analog`, an invalid initial
    /// state, or a model that cannot be discretised.
    pub fn new(
        cfg: AxisFilterConfig<NX, NU>,
        initial: Gaussian<NX>,
        start_tick: u64,
    ) -> Result<Self> {
        if !(cfg.r_analog.is_finite() && cfg.r_analog > 0.0) {
            return Err(EstimationError::InvalidParameter {
                name: "r_analog",
                reason: "must be finite and > 0".to_owned(),
            });
        }
        crate::kalman::check(&initial, "initial state")?;
        crate::kalman::check_finite(
            cfg.c_analog.iter().chain(cfg.c_threshold.iter()),
            "output rows C_p, C_t",
        )?;
        let step = IntervalStep::new(&cfg.model, cfg.tick_s, cfg.ticks_per_sample)?;
        let half = HalfTick::new(&cfg.model, cfg.tick_s)?;
        let threshold = ThresholdRow::new(&cfg.model, &half, &cfg.c_threshold, cfg.tick_s);
        Ok(Self {
            cfg,
            step,
            threshold,
            posterior: initial,
            tick: start_tick,
            gate: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AxisFilterConfig<NX, NU> {
        &self.cfg
    }

    /// The discretisation cache (`A`, `B`, `Q` for 0..=N ticks).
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

    /// Process one slow period: the input `u` held over it, the threshold events
    /// inside it (ticks in `(k⁻, k⁻ + N]`, in time order) and the analog sample
    /// `y_analog` at its end. Appends one node per event and one for the sample.
    ///
    /// # Errors
    /// As [`step_interval`](Self::step_interval).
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
    ///
    /// # Errors
    /// `end_tick` not after the posterior's tick, an event outside the period
    /// or out of order, or a failed update.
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
        check_inputs(u.as_slice(), std::slice::from_ref(&y_analog), events)?;
        let mut cur = start;
        let mut g = self.posterior;
        if self.cfg.update != ThresholdUpdate::None {
            for e in events {
                check_event_tick(e.tick, start, end_tick, cur)?;
                let interval = e.tick - cur;
                let prior = self.step.predict(&g, interval, u)?;
                if self.gate.is_some() {
                    let i = self
                        .threshold
                        .innovation(&prior, e.level, u, self.cfg.update);
                    if gated(self.gate, &i) {
                        continue;
                    }
                }
                let (post, innovation) =
                    self.threshold.update(&prior, e.level, u, self.cfg.update)?;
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
        let prior = self.step.predict(&g, interval, u)?;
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
    ///
    /// # Errors
    /// A failed discretisation.
    pub fn discrete_over(&mut self, ticks: u64) -> Result<Discrete<NX, NU>> {
        self.step.discrete_over(ticks)
    }
}
