//! Beyond the paper: eq. 2's hysteresis offset as a filter state
//! (docs/design.md, "A hysteresis-amplitude state").
//!
//! Eq. 2 adds `s δu` to the input, `s = ±1` the direction of the nominal
//! input's last change, `δu` an unknown amplitude. No filter of the paper
//! models it, and it is a bias common to every cycle (the largest one of
//! Table I's smoothed errors, scenes/paper/README.md). The sign structure is
//! known to the filter, which computes the input itself; only `δu` is not.
//! [`HysteresisKalman`] carries `z = s δu` as a fourth state beside the input
//! bias `b` (state `[θ, θ̇, b, z]`,
//! [`ContinuousModel::<4, 1>::with_input_bias_and_hysteresis`]): between
//! direction changes `z` is a constant entering where the input does, so the
//! model is linear and time-invariant; where the input changes direction `z`
//! changes sign, the known jump `J = diag(1, 1, 1, −1)` applied to the
//! posterior at the start of that period. The smoother then runs through
//! `A J` on those intervals ([`crate::smoother::rts_smooth_mapped`]).
//!
//! Before the input's first change eq. 2's sign is 0 (no offset); the filter
//! takes `s = +1` from the start, so the first period of a run, whose input
//! has no direction yet, is modelled with an offset `z` that the plant does
//! not apply (a transient of one period, documented rather than modelled).

use std::collections::VecDeque;

use nalgebra::{SMatrix, SVector};

use crate::Result;
use crate::discretise::TickCache;
use crate::kalman::Gaussian;
use crate::late::PeriodFilter;
use crate::threshold::{AxisFilterConfig, Node, ThresholdEvent, ThresholdKalman};

/// The state's size: `[θ, θ̇, b, z]`.
pub const NH: usize = 4;

/// The index of `z` in the state.
pub const Z_INDEX: usize = 3;

/// Periods of sign history kept for roll-backs ([`PeriodFilter::restore`]):
/// far more than any late-event horizon.
const SIGN_HISTORY: usize = 4096;

/// `J = diag(1, 1, 1, −1)`: the sign change of `z`.
pub fn flip_matrix() -> SMatrix<f64, NH, NH> {
    let mut j = SMatrix::<f64, NH, NH>::identity();
    j[(Z_INDEX, Z_INDEX)] = -1.0;
    j
}

/// `J g`: the mean's `z` negated, the covariance `J P J` (the cross terms
/// of `z` negated, its variance kept). Exact (sign changes only).
pub fn flip(g: &Gaussian<NH>) -> Gaussian<NH> {
    let mut out = *g;
    out.x[Z_INDEX] = -g.x[Z_INDEX];
    for i in 0..NH {
        if i != Z_INDEX {
            out.p[(i, Z_INDEX)] = -g.p[(i, Z_INDEX)];
            out.p[(Z_INDEX, i)] = -g.p[(Z_INDEX, i)];
        }
    }
    out
}

/// Eq. 2's sign rule, as the plant applies it: the sign becomes +1 when the
/// input rises, −1 when it falls, and stays when it holds; 0 before the
/// first change.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HysteresisSign {
    prev_u: Option<f64>,
    sign: f64,
}

impl HysteresisSign {
    /// Before any input.
    pub fn new() -> Self {
        Self::default()
    }

    /// The sign after input `u`.
    pub fn next(&mut self, u: f64) -> f64 {
        if let Some(prev) = self.prev_u {
            if u > prev {
                self.sign = 1.0;
            } else if u < prev {
                self.sign = -1.0;
            }
        }
        self.prev_u = Some(u);
        self.sign
    }

    /// The filter's sign of `z`: eq. 2's, with +1 before the first change.
    pub fn model_sign(&self) -> f64 {
        if self.sign < 0.0 { -1.0 } else { 1.0 }
    }
}

/// The threshold filter with the input-bias and hysteresis-offset states
/// (module doc). Wrapped by [`crate::late::LateEventFilter`] like the others.
#[derive(Debug, Clone)]
pub struct HysteresisKalman {
    kf: ThresholdKalman<NH, 1>,
    sign: HysteresisSign,
    /// `(period start tick, sign before the period)`, for roll-backs.
    history: VecDeque<(u64, HysteresisSign)>,
    /// The period-start ticks at which `z` changed sign, increasing.
    flips: Vec<u64>,
}

impl HysteresisKalman {
    /// A filter whose posterior at `start_tick` is `initial`; `cfg.model` is
    /// normally [`crate::ContinuousModel::<4, 1>::with_input_bias_and_hysteresis`].
    ///
    /// # Errors
    /// As [`ThresholdKalman::new`].
    pub fn new(
        cfg: AxisFilterConfig<NH, 1>,
        initial: Gaussian<NH>,
        start_tick: u64,
    ) -> Result<Self> {
        Ok(Self {
            kf: ThresholdKalman::new(cfg, initial, start_tick)?,
            sign: HysteresisSign::new(),
            history: VecDeque::with_capacity(SIGN_HISTORY),
            flips: Vec::new(),
        })
    }

    /// The event gate ([`ThresholdKalman::set_event_gate`]).
    ///
    /// # Errors
    /// As [`ThresholdKalman::set_event_gate`].
    pub fn set_event_gate(&mut self, nis_max: f64) -> Result<()> {
        self.kf.set_event_gate(nis_max)
    }

    /// The current posterior and its tick.
    pub fn posterior(&self) -> (&Gaussian<NH>, u64) {
        self.kf.posterior()
    }

    /// The inner threshold filter.
    pub fn inner(&self) -> &ThresholdKalman<NH, 1> {
        &self.kf
    }

    /// The discretisation cache.
    pub fn cache(&self) -> &TickCache<NH, 1> {
        self.kf.cache()
    }

    /// The period-start ticks at which `z` changed sign.
    pub fn flips(&self) -> &[u64] {
        &self.flips
    }

    /// RTS over `nodes` (this filter's, in order) through `A J` on every
    /// interval that starts with a sign change.
    ///
    /// # Errors
    /// As [`crate::smoother::rts_smooth`].
    pub fn smooth(&self, nodes: &[Node<NH>]) -> Result<Vec<Gaussian<NH>>> {
        crate::smoother::rts_smooth_mapped(nodes, self.kf.cache(), self.sign_changes(nodes))
    }

    /// The state map of [`crate::smoother::rts_smooth_mapped`] for `nodes`
    /// (this filter's, in order): `J` into node `k` when `z` changed sign on
    /// the interval from node `k − 1`.
    pub fn sign_changes<'a>(
        &'a self,
        nodes: &'a [Node<NH>],
    ) -> impl Fn(usize) -> Option<SMatrix<f64, NH, NH>> + 'a {
        let j = flip_matrix();
        move |k| {
            self.flipped_between(nodes[k - 1].tick, nodes[k].tick)
                .then_some(j)
        }
    }

    /// [`ThresholdKalman::step_interval`] with eq. 2's sign rule: the
    /// interval from the posterior's tick to `end_tick` (any length, the
    /// input `u` held over it) starts with `J` when the input changed
    /// direction. For recordings whose sample intervals jitter (`twin
    /// estimate`); over `N` ticks it is [`PeriodFilter::step`], bit for bit.
    ///
    /// # Errors
    /// As [`ThresholdKalman::step_interval`].
    pub fn step_interval(
        &mut self,
        u: &SVector<f64, 1>,
        events: &[ThresholdEvent],
        y: f64,
        end_tick: u64,
        nodes: &mut Vec<Node<NH>>,
    ) -> Result<()> {
        self.begin_period(u[0]);
        self.kf.step_interval(u, events, y, end_tick, nodes)
    }

    /// The start of a period with input `u`: the sign history for
    /// roll-backs, then `J` on the posterior if the sign of `z` changes.
    fn begin_period(&mut self, u: f64) {
        let (g, tick) = self.kf.posterior();
        if self.history.len() == SIGN_HISTORY {
            self.history.pop_front();
        }
        self.history.push_back((tick, self.sign));
        let before = self.sign.model_sign();
        self.sign.next(u);
        if self.sign.model_sign() != before {
            let flipped = flip(g);
            self.kf.restore(flipped, tick);
            self.flips.push(tick);
        }
    }

    /// The sign of `z` now (`+1` before the input's first change): the
    /// amplitude is `δu = s z`.
    pub fn model_sign(&self) -> f64 {
        self.sign.model_sign()
    }

    /// Whether `z` changed sign at a period start in `[from, to)`: on the
    /// interval from a node at `from` to the next node at `to`.
    pub fn flipped_between(&self, from: u64, to: u64) -> bool {
        let i = self.flips.partition_point(|&f| f < from);
        self.flips.get(i).is_some_and(|&f| f < to)
    }
}

impl PeriodFilter<NH, 1> for HysteresisKalman {
    fn ticks_per_sample(&self) -> u32 {
        self.kf.config().ticks_per_sample
    }
    fn posterior(&self) -> (&Gaussian<NH>, u64) {
        self.kf.posterior()
    }
    fn restore(&mut self, posterior: Gaussian<NH>, tick: u64) {
        self.kf.restore(posterior, tick);
        // The sign as it was before the period starting at `tick`, and no
        // sign change from then on (the re-run applies them again).
        while let Some(&(t, s)) = self.history.back() {
            if t < tick {
                break;
            }
            self.sign = s;
            self.history.pop_back();
        }
        let keep = self.flips.partition_point(|&f| f < tick);
        self.flips.truncate(keep);
    }
    fn step(
        &mut self,
        u: &SVector<f64, 1>,
        events: &[ThresholdEvent],
        y: f64,
        nodes: &mut Vec<Node<NH>>,
    ) -> Result<()> {
        self.begin_period(u[0]);
        self.kf.step(u, events, y, nodes)
    }
}
