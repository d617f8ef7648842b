//! Beyond the paper: estimating the analog sensor's gain and offset online.
//!
//! The paper notes that with one threshold sensor the analog gain error
//! cannot be corrected. With two or more, the events pin the angle at known
//! levels and known times, so the analog sensor's gain `γ` and offset `β`
//! become observable. The state is augmented to `x = [θ, θ̇, γ, β]` with
//! `γ, β` slow random walks; the analog measurement `y = γ θ + β + v` is
//! nonlinear and enters by an extended-Kalman update linearised at the prior
//! (`H = [γ̂, 0, θ̂, 1]`, innovation `y − (γ̂ θ̂ + β̂)`), in Joseph form through
//! [`kalman::update`](crate::kalman::update) with the pseudo-measurement
//! `y − h(x̂) + H x̂`. Threshold events are the same perfect or timing-aware
//! updates as in [`threshold`](crate::threshold), on `C_t = [1, 0, 0, 0]`.

use nalgebra::{SMatrix, SVector};

use crate::discretise::{ContinuousModel, TickCache};
use crate::kalman::{Gaussian, Innovation, Row, predict, update};
use crate::threshold::{HalfTick, Node, NodeKind, ThresholdEvent, ThresholdRow, ThresholdUpdate};
use crate::{EstimationError, Result};

/// The augmented state's size.
pub const NA: usize = 4;

/// Configuration of the gain-augmented filter.
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentedConfig {
    /// The 2-state axis model (as for [`crate::threshold::ThresholdKalman`]).
    pub axis: ContinuousModel<2, 1>,
    /// Random-walk PSD of the gain `γ` [1/s].
    pub gain_walk_psd_per_s: f64,
    /// Random-walk PSD of the offset `β` [rad²/s].
    pub offset_walk_psd_rad2_per_s: f64,
    /// Fast-clock tick `T_t` \[s\].
    pub tick_s: f64,
    /// Ticks per slow sample `N`.
    pub ticks_per_sample: u32,
    /// Analog noise variance `R` \[rad²\].
    pub r_analog: f64,
    /// Threshold update model.
    pub update: ThresholdUpdate,
}

/// A threshold filter whose analog sensor gain and offset are states.
#[derive(Debug, Clone)]
pub struct AugmentedKalman {
    cfg: AugmentedConfig,
    cache: TickCache<NA, 1>,
    half_row: Row<NA>,
    half_input: f64,
    rate_row: Row<NA>,
    rate_input: f64,
    posterior: Gaussian<NA>,
    tick: u64,
    /// The event gate ([`set_event_gate`](Self::set_event_gate)).
    gate: Option<f64>,
}

/// The augmented continuous model: `diag(A_c, 0, 0)`, `[B_c; 0; 0]`,
/// `diag(Q_c, q_γ, q_β)`.
pub fn augmented_model(cfg: &AugmentedConfig) -> ContinuousModel<NA, 1> {
    let mut a = SMatrix::<f64, NA, NA>::zeros();
    a.fixed_view_mut::<2, 2>(0, 0).copy_from(&cfg.axis.a);
    let mut b = SMatrix::<f64, NA, 1>::zeros();
    b.fixed_view_mut::<2, 1>(0, 0).copy_from(&cfg.axis.b);
    let mut q = SMatrix::<f64, NA, NA>::zeros();
    q.fixed_view_mut::<2, 2>(0, 0).copy_from(&cfg.axis.q_psd);
    q[(2, 2)] = cfg.gain_walk_psd_per_s;
    q[(3, 3)] = cfg.offset_walk_psd_rad2_per_s;
    ContinuousModel { a, b, q_psd: q }
}

impl AugmentedKalman {
    /// A filter whose posterior at `start_tick` is `initial` (state
    /// `[θ, θ̇, γ, β]`; a nominal sensor has `γ = 1`, `β = 0`).
    pub fn new(cfg: AugmentedConfig, initial: Gaussian<NA>, start_tick: u64) -> Result<Self> {
        if cfg.ticks_per_sample == 0 || !(cfg.r_analog.is_finite() && cfg.r_analog > 0.0) {
            return Err(EstimationError::InvalidParameter {
                name: "augmented filter",
                reason: "ticks_per_sample must be >= 1 and r_analog finite and > 0".to_owned(),
            });
        }
        for (name, v) in [
            ("gain_walk_psd_per_s", cfg.gain_walk_psd_per_s),
            ("offset_walk_psd_rad2_per_s", cfg.offset_walk_psd_rad2_per_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EstimationError::InvalidParameter {
                    name,
                    reason: "must be finite and >= 0".to_owned(),
                });
            }
        }
        crate::kalman::check(&initial, "initial augmented state")?;
        let model = augmented_model(&cfg);
        let cache = TickCache::new(&model, cfg.tick_s, cfg.ticks_per_sample as usize)?;
        let half = HalfTick::new(&cfg.axis, cfg.tick_s)?;
        let axis = ThresholdRow::new(&cfg.axis, &half, &Row::<2>::new(1.0, 0.0), cfg.tick_s);
        Ok(Self {
            half_row: Row::<NA>::new(axis.half_row[(0, 0)], axis.half_row[(0, 1)], 0.0, 0.0),
            half_input: axis.half_input[(0, 0)],
            rate_row: Row::<NA>::new(axis.rate_row[(0, 0)], axis.rate_row[(0, 1)], 0.0, 0.0),
            rate_input: axis.rate_input[(0, 0)],
            cfg,
            cache,
            posterior: initial,
            tick: start_tick,
            gate: None,
        })
    }

    /// Gate threshold events by their innovation, as
    /// [`ThresholdKalman::set_event_gate`](crate::threshold::ThresholdKalman::set_event_gate).
    ///
    /// # Errors
    /// `nis_max` not finite and > 0.
    pub fn set_event_gate(&mut self, nis_max: f64) -> Result<()> {
        self.gate = Some(crate::threshold::check_gate(nis_max)?);
        Ok(())
    }

    /// The current posterior and its tick.
    pub fn posterior(&self) -> (&Gaussian<NA>, u64) {
        (&self.posterior, self.tick)
    }

    /// The configuration.
    pub fn config(&self) -> &AugmentedConfig {
        &self.cfg
    }

    /// Restore a stored posterior (roll back to re-run a period, see
    /// [`crate::late::LateEventFilter`]).
    pub fn restore(&mut self, posterior: Gaussian<NA>, tick: u64) {
        self.posterior = posterior;
        self.tick = tick;
    }

    /// The discretisation cache (for the smoother).
    pub fn cache(&self) -> &TickCache<NA, 1> {
        &self.cache
    }

    /// One slow period: events in time order inside it, then the analog
    /// sample at its end (see [`crate::threshold::ThresholdKalman::step`]).
    pub fn step(
        &mut self,
        u: f64,
        events: &[ThresholdEvent],
        y_analog: f64,
        nodes: &mut Vec<Node<NA>>,
    ) -> Result<()> {
        crate::threshold::check_inputs(&[u], &[y_analog], events)?;
        let uv = SVector::<f64, 1>::new(u);
        let start = self.tick;
        let end = start + u64::from(self.cfg.ticks_per_sample);
        let (mut cur, mut g) = (start, self.posterior);
        if self.cfg.update != ThresholdUpdate::None {
            for e in events {
                if e.tick <= start || e.tick > end || e.tick < cur {
                    return Err(EstimationError::EventOutOfPeriod {
                        tick: e.tick,
                        start,
                        end,
                    });
                }
                let prior = predict(&g, self.cache.get(e.tick - cur)?, &uv);
                let (row, y, r, what) = match self.cfg.update {
                    ThresholdUpdate::TimingAware => {
                        let speed = (self.rate_row * prior.x)[(0, 0)] + self.rate_input * u;
                        let r = speed * speed * self.cfg.tick_s * self.cfg.tick_s / 12.0;
                        (
                            self.half_row,
                            e.level + self.half_input * u,
                            r,
                            "augmented timing-aware update",
                        )
                    }
                    _ => (
                        Row::<NA>::new(1.0, 0.0, 0.0, 0.0),
                        e.level,
                        0.0,
                        "augmented perfect update",
                    ),
                };
                if self.gate.is_some() {
                    let i = crate::threshold::innovation(&prior, &row, y, r);
                    if crate::threshold::gated(self.gate, &i) {
                        continue;
                    }
                }
                let (post, innovation) = update(&prior, &row, y, r, what)?;
                nodes.push(Node {
                    tick: e.tick,
                    kind: NodeKind::Event {
                        sensor: e.sensor,
                        direction: e.direction,
                    },
                    interval_ticks: e.tick - cur,
                    y: e.level,
                    prior,
                    posterior: post,
                    innovation,
                });
                g = post;
                cur = e.tick;
            }
        }
        let prior = predict(&g, self.cache.get(end - cur)?, &uv);
        let (theta, gamma, beta) = (prior.x[0], prior.x[2], prior.x[3]);
        let h = Row::<NA>::new(gamma, 0.0, theta, 1.0);
        // EKF: y − h(x̂) = y' − H x̂ with y' = y − h(x̂) + H x̂.
        let y_lin = y_analog - (gamma * theta + beta) + (h * prior.x)[(0, 0)];
        let (post, innovation): (Gaussian<NA>, Innovation) = update(
            &prior,
            &h,
            y_lin,
            self.cfg.r_analog,
            "augmented analog update (EKF)",
        )?;
        nodes.push(Node {
            tick: end,
            kind: NodeKind::Sample,
            interval_ticks: end - cur,
            y: y_analog,
            prior,
            posterior: post,
            innovation,
        });
        self.posterior = post;
        self.tick = end;
        Ok(())
    }
}
