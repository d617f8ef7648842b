//! The node log of `twin estimate`: fixed-size binary records of the
//! forward pass's filter nodes (exact bits), and of the smoother's
//! estimates, read back chunk by chunk by the backward and output passes;
//! and [`LabFilter`], what those passes need of the filter.
//!
//! A node record of an `NX`-state filter is [`rec_words`]`(NX)`
//! little-endian words: tick, kind code, analog line, `y`, `u`, innovation
//! residual and variance, posterior `x̂` and `P` (row-major); a smoothed
//! record is [`sm_words`]`(NX)`: `x̂_T`, `P_T`.

use nalgebra::{SMatrix, SVector};
use twin_estimation::discretise::{Discrete, TickCache, discretise};
use twin_estimation::hysteresis::{HysteresisKalman, NH, flip, flip_matrix};
use twin_estimation::kalman::{Gaussian, Innovation, predict};
use twin_estimation::threshold::AxisFilterConfig;
use twin_estimation::{EstimationError, Node, NodeKind, ThresholdEvent, ThresholdKalman};

/// What `twin estimate` runs: a threshold filter over irregular sample
/// intervals (`step_interval`), with what its passes need to recompute
/// priors and smooth from the log: its configuration, its discretisation
/// cache and a known state map between two nodes.
pub(super) trait LabFilter<const NX: usize>: Sync {
    /// The interval from the posterior's tick to `end_tick`, input `u_v` held.
    fn step_interval(
        &mut self,
        u_v: f64,
        events: &[ThresholdEvent],
        y: f64,
        end_tick: u64,
        nodes: &mut Vec<Node<NX>>,
    ) -> Result<(), EstimationError>;
    /// The configuration.
    fn config(&self) -> &AxisFilterConfig<NX, 1>;
    /// The discretisation cache (every interval the forward pass met).
    fn cache(&self) -> &TickCache<NX, 1>;
    /// The map `M` applied to the posterior of a node at `from` before the
    /// interval to the next node at `to`, and `M g` (exact), if any: the
    /// transition of that interval is then `A M`
    /// ([`twin_estimation::smoother::rts_smooth_mapped`]).
    fn mapped(
        &self,
        _g: &Gaussian<NX>,
        _from: u64,
        _to: u64,
    ) -> Option<(Gaussian<NX>, SMatrix<f64, NX, NX>)> {
        None
    }
}

/// The 2-state filter, and the input-bias filter (`NX = 3`): no state map.
impl<const NX: usize> LabFilter<NX> for ThresholdKalman<NX, 1> {
    fn step_interval(
        &mut self,
        u_v: f64,
        events: &[ThresholdEvent],
        y: f64,
        end_tick: u64,
        nodes: &mut Vec<Node<NX>>,
    ) -> Result<(), EstimationError> {
        let u = SVector::<f64, 1>::new(u_v);
        ThresholdKalman::step_interval(self, &u, events, y, end_tick, nodes)
    }
    fn config(&self) -> &AxisFilterConfig<NX, 1> {
        ThresholdKalman::config(self)
    }
    fn cache(&self) -> &TickCache<NX, 1> {
        ThresholdKalman::cache(self)
    }
}

/// The hysteresis filter: `J` where `z` changed sign.
impl LabFilter<NH> for HysteresisKalman {
    fn step_interval(
        &mut self,
        u_v: f64,
        events: &[ThresholdEvent],
        y: f64,
        end_tick: u64,
        nodes: &mut Vec<Node<NH>>,
    ) -> Result<(), EstimationError> {
        let u = SVector::<f64, 1>::new(u_v);
        HysteresisKalman::step_interval(self, &u, events, y, end_tick, nodes)
    }
    fn config(&self) -> &AxisFilterConfig<NH, 1> {
        self.inner().config()
    }
    fn cache(&self) -> &TickCache<NH, 1> {
        HysteresisKalman::cache(self)
    }
    fn mapped(
        &self,
        g: &Gaussian<NH>,
        from: u64,
        to: u64,
    ) -> Option<(Gaussian<NH>, SMatrix<f64, NH, NH>)> {
        self.flipped_between(from, to)
            .then(|| (flip(g), flip_matrix()))
    }
}

/// One node of the log: the filter node, its input and its analog line.
/// The log does not store the node's prior and interval: they are
/// recomputed from the previous node ([`with_prior`]) with the filter's own
/// arithmetic (`predict` over the exact discretisation), giving the same
/// bits, so a 2-state record is 13 words instead of 20.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rec<const NX: usize> {
    pub(super) node: Node<NX>,
    pub(super) u_v: f64,
    pub(super) line: u64,
}

/// Words of a node record of an `nx`-state filter.
pub(super) const fn rec_words(nx: usize) -> usize {
    7 + nx + nx * nx
}

/// Words of a smoothed record of an `nx`-state filter.
pub(super) const fn sm_words(nx: usize) -> usize {
    nx + nx * nx
}

/// Bytes of a node record.
pub(super) const fn rec_bytes(nx: usize) -> usize {
    8 * rec_words(nx)
}

/// Bytes of a smoothed record.
pub(super) const fn sm_bytes(nx: usize) -> usize {
    8 * sm_words(nx)
}

fn kind_code(k: NodeKind) -> u64 {
    match k {
        NodeKind::Sample => 0,
        NodeKind::Event { sensor, direction } => {
            1 | (u64::from(direction > 0) << 1) | (u64::from(sensor) << 2)
        }
    }
}

fn kind_of(code: u64) -> NodeKind {
    if code & 1 == 0 {
        NodeKind::Sample
    } else {
        NodeKind::Event {
            sensor: (code >> 2) as u32,
            direction: if code & 2 != 0 { 1 } else { -1 },
        }
    }
}

/// `x̂`, then `P` row by row.
pub(super) fn put_gauss<const NX: usize>(out: &mut Vec<u8>, g: &Gaussian<NX>) {
    for v in g.x.iter() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for r in 0..NX {
        for c in 0..NX {
            out.extend_from_slice(&g.p[(r, c)].to_le_bytes());
        }
    }
}

fn word(b: &[u8], i: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&b[8 * i..8 * i + 8]);
    u64::from_le_bytes(w)
}

fn fword(b: &[u8], i: usize) -> f64 {
    f64::from_bits(word(b, i))
}

/// The Gaussian [`put_gauss`] wrote at word `i` of `b`.
pub(super) fn get_gauss<const NX: usize>(b: &[u8], i: usize) -> Gaussian<NX> {
    Gaussian {
        x: SVector::<f64, NX>::from_fn(|r, _| fword(b, i + r)),
        p: SMatrix::<f64, NX, NX>::from_fn(|r, c| fword(b, i + NX + NX * r + c)),
    }
}

pub(super) fn encode<const NX: usize>(out: &mut Vec<u8>, r: &Rec<NX>) {
    let n = &r.node;
    for w in [n.tick, kind_code(n.kind), r.line] {
        out.extend_from_slice(&w.to_le_bytes());
    }
    for v in [n.y, r.u_v, n.innovation.residual, n.innovation.variance] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    put_gauss(out, &n.posterior);
}

/// A record without its prior and interval (zero until [`with_prior`]).
pub(super) fn decode<const NX: usize>(b: &[u8]) -> Rec<NX> {
    let zero = Gaussian {
        x: SVector::<f64, NX>::zeros(),
        p: SMatrix::<f64, NX, NX>::zeros(),
    };
    Rec {
        node: Node {
            tick: word(b, 0),
            kind: kind_of(word(b, 1)),
            interval_ticks: 0,
            y: fword(b, 3),
            innovation: Innovation {
                residual: fword(b, 5),
                variance: fword(b, 6),
            },
            prior: zero,
            posterior: get_gauss(b, 7),
        },
        line: word(b, 2),
        u_v: fword(b, 4),
    }
}

/// `A, B, Q` over `ticks` ticks as the filter computed them: its cache
/// (grown to every interval the forward pass met), else the same exact
/// discretisation [`ThresholdKalman::discrete_over`] uses beyond the cache.
fn discrete<const NX: usize, F: LabFilter<NX>>(
    f: &F,
    ticks: u64,
) -> Result<Discrete<NX, 1>, EstimationError> {
    match f.cache().get(ticks) {
        Ok(d) => Ok(*d),
        Err(_) => discretise(&f.config().model, ticks as f64 * f.config().tick_s),
    }
}

/// Fill in `r`'s interval and prior from the previous node's posterior and
/// tick (the filter's start for the first node): `predict` over the
/// interval (from the mapped posterior where the filter maps it), exactly
/// as `step_interval` made it. Returns the interval's transition, `A` or
/// `A M`, for the smoother.
pub(super) fn with_prior<const NX: usize, F: LabFilter<NX>>(
    r: &mut Rec<NX>,
    previous: &Gaussian<NX>,
    previous_tick: u64,
    f: &F,
) -> Result<SMatrix<f64, NX, NX>, EstimationError> {
    let interval = r.node.tick - previous_tick;
    let d = discrete(f, interval)?;
    r.node.interval_ticks = interval;
    let u = SVector::<f64, 1>::new(r.u_v);
    Ok(match f.mapped(previous, previous_tick, r.node.tick) {
        None => {
            r.node.prior = predict(previous, &d, &u);
            d.a
        }
        Some((g, m)) => {
            r.node.prior = predict(&g, &d, &u);
            let mut a = d.a;
            a *= m;
            a
        }
    })
}
