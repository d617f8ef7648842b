//! The node log of `twin estimate`: fixed-size binary records of the
//! forward pass's filter nodes (exact bits), and of the smoother's
//! estimates, read back chunk by chunk by the backward and output passes.
//!
//! A node record is [`REC_WORDS`] little-endian words: tick, kind code,
//! analog line, `y`, `u`, innovation residual and variance, posterior `x̂`
//! and `P` (row-major); a smoothed record is [`SM_WORDS`]: `x̂_T`, `P_T`.

use nalgebra::{SMatrix, SVector, Vector2};
use twin_estimation::discretise::{Discrete, discretise};
use twin_estimation::kalman::{Gaussian, Innovation, predict};
use twin_estimation::{EstimationError, Node, NodeKind, ThresholdKalman};

/// One node of the log: the filter node, its input and its analog line.
/// The log does not store the node's prior and interval: they are
/// recomputed from the previous node ([`with_prior`]) with the filter's own
/// arithmetic (`predict` over the exact discretisation), giving the same
/// bits, so a record is 13 words instead of 20.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rec {
    pub(super) node: Node<2>,
    pub(super) u_v: f64,
    pub(super) line: u64,
}

pub(super) const REC_WORDS: usize = 13;
pub(super) const REC_BYTES: usize = 8 * REC_WORDS;
pub(super) const SM_WORDS: usize = 6;
pub(super) const SM_BYTES: usize = 8 * SM_WORDS;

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

pub(super) fn put_gauss(out: &mut Vec<u8>, g: &Gaussian<2>) {
    for v in [
        g.x[0],
        g.x[1],
        g.p[(0, 0)],
        g.p[(0, 1)],
        g.p[(1, 0)],
        g.p[(1, 1)],
    ] {
        out.extend_from_slice(&v.to_le_bytes());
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

pub(super) fn get_gauss(b: &[u8], i: usize) -> Gaussian<2> {
    Gaussian {
        x: Vector2::new(fword(b, i), fword(b, i + 1)),
        p: SMatrix::<f64, 2, 2>::new(
            fword(b, i + 2),
            fword(b, i + 3),
            fword(b, i + 4),
            fword(b, i + 5),
        ),
    }
}

pub(super) fn encode(out: &mut Vec<u8>, r: &Rec) {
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
pub(super) fn decode(b: &[u8]) -> Rec {
    let zero = Gaussian {
        x: Vector2::zeros(),
        p: SMatrix::<f64, 2, 2>::zeros(),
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
fn discrete(f: &ThresholdKalman<2, 1>, ticks: u64) -> Result<Discrete<2, 1>, EstimationError> {
    match f.cache().get(ticks) {
        Ok(d) => Ok(*d),
        Err(_) => discretise(&f.config().model, ticks as f64 * f.config().tick_s),
    }
}

/// Fill in `r`'s interval and prior from the previous node's posterior and
/// tick (the filter's start for the first node): `predict` over the
/// interval, exactly as `step_interval` made it. Returns the discretisation.
pub(super) fn with_prior(
    r: &mut Rec,
    previous: &Gaussian<2>,
    previous_tick: u64,
    f: &ThresholdKalman<2, 1>,
) -> Result<Discrete<2, 1>, EstimationError> {
    let interval = r.node.tick - previous_tick;
    let d = discrete(f, interval)?;
    r.node.interval_ticks = interval;
    r.node.prior = predict(previous, &d, &SVector::<f64, 1>::new(r.u_v));
    Ok(d)
}
