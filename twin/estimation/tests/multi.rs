//! The multi-row threshold filter against three things it must agree with:
//! the one-axis filter it generalises (bit for bit on one axis), each axis's
//! one-axis filter when the model is block diagonal (the axes are then
//! independent problems), and batch Gaussian conditioning of a coupled run
//! through the RTS smoother (eqs. 17–18 corrected), same-tick events on two
//! rows and several analog rows included.
#![allow(clippy::unwrap_used)]

mod common;

use common::{LEVELS, R_ANALOG, TS, model, row};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use twin_estimation::discretise::{ContinuousModel, TickCache};
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::multi::{
    AnalogRow, MultiRowConfig, MultiRowKalman, MultiRun, RowEvent, merge_events,
};
use twin_estimation::smoother::rts_smooth;
use twin_estimation::threshold::{
    AxisFilterConfig, Node, NodeKind, ThresholdEvent, ThresholdKalman, ThresholdUpdate,
};
use twin_estimation::{EstimationError, Result};

const N: u32 = 20;
const Q: f64 = 1e-4;
const UPDATES: [ThresholdUpdate; 3] = [
    ThresholdUpdate::None,
    ThresholdUpdate::Perfect,
    ThresholdUpdate::TimingAware,
];

fn bits<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

/// Every float of two nodes, compared by bit pattern.
fn assert_same_bits<const NX: usize>(a: &Node<NX>, b: &Node<NX>, what: &str) {
    assert_eq!(
        (a.tick, a.kind, a.interval_ticks),
        (b.tick, b.kind, b.interval_ticks),
        "{what}"
    );
    let floats = |n: &Node<NX>| {
        let mut v = vec![
            n.y.to_bits(),
            n.innovation.residual.to_bits(),
            n.innovation.variance.to_bits(),
        ];
        for g in [&n.prior, &n.posterior] {
            v.extend(bits(&g.x));
            v.extend(bits(&g.p));
        }
        v
    };
    assert_eq!(
        floats(a),
        floats(b),
        "{what}: the multi-row filter must take the one-axis filter's arithmetic \
         (tick {})",
        a.tick
    );
}

/// One axis, one threshold row, one analog row: the multi-row filter is the
/// one-axis filter, bit for bit, also over intervals longer than the cache
/// (two or three periods merged), which grow it.
#[test]
fn one_row_equals_the_one_axis_filter_bit_for_bit() {
    for (seed, update) in (40..).zip(UPDATES) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let periods = common::simulate(
            &mut rng,
            &model(Q),
            N,
            &row(1.0, 0.0),
            &LEVELS,
            300,
            SVector::<f64, 2>::new(5e-3, 0.0),
            common::drive_v,
        );
        let cfg = common::config(Q, N, row(1.0, 0.0), update);
        let init = Gaussian {
            x: SVector::<f64, 2>::new(5e-3, 0.0),
            p: SMatrix::<f64, 2, 2>::new(1e-6, 0.0, 0.0, 100.0),
        };
        let multi_cfg = MultiRowConfig {
            model: cfg.model,
            tick_s: cfg.tick_s,
            ticks_per_sample: cfg.ticks_per_sample,
            analog: vec![AnalogRow {
                c_analog: cfg.c_analog,
                r_analog: cfg.r_analog,
            }],
            c_threshold: vec![cfg.c_threshold],
            update,
        };
        let mut one = ThresholdKalman::new(cfg, init, 0).unwrap();
        let mut multi = MultiRowKalman::new(multi_cfg, init, 0).unwrap();
        let (mut nodes, mut run) = (Vec::new(), MultiRun::default());
        let mut merged = Vec::new();
        let mut p = 0;
        while p < periods.len() {
            // Intervals of 1, 2 or 3 periods: the input of the first, the
            // events of all, the sample of the last.
            let len = rng.random_range(1..=3).min(periods.len() - p);
            let chunk = &periods[p..p + len];
            let events: Vec<ThresholdEvent> = chunk.iter().flat_map(|c| c.events.clone()).collect();
            assert!(
                events.windows(2).all(|w| w[0].tick < w[1].tick),
                "the stream must have no two events at one tick (the one-axis filter \
                 makes a node per event, this one a node per tick)"
            );
            let u = SVector::<f64, 1>::new(chunk[0].u);
            let y = chunk[len - 1].y;
            let end = ((p + len) as u64) * u64::from(N);
            one.step_interval(&u, &events, y, end, &mut nodes).unwrap();
            merge_events([&events[..]], &mut merged);
            multi
                .step_interval(&u, &merged, &[y], end, &mut run)
                .unwrap();
            p += len;
        }
        let events = nodes.iter().filter(|n| n.kind != NodeKind::Sample).count();
        if update != ThresholdUpdate::None {
            assert!(events >= 20, "the run must contain events: {events}");
        }
        assert_eq!(nodes.len(), run.nodes().len(), "{update:?}: node count");
        for (i, (a, b)) in nodes.iter().zip(run.nodes()).enumerate() {
            assert_same_bits(a, b, &format!("{update:?}, node {i}"));
        }
        assert_eq!(
            rts_smooth(&nodes, one.cache()).unwrap(),
            rts_smooth(run.nodes(), multi.cache()).unwrap(),
            "{update:?}: same nodes and cache, same smoother"
        );
    }
}

/// Three independent axes (f_n, ζ, gain, noise of their own) in one 6-state
/// model laid out as the stage's, `[θ₀ θ₁ θ₂ θ̇₀ θ̇₁ θ̇₂]`.
struct Axes {
    models: [ContinuousModel<2, 1>; 3],
}

impl Axes {
    fn new() -> Self {
        let m = |f, z, g, q| ContinuousModel::second_order(f, z, g, q).unwrap();
        Self {
            models: [
                m(1200.0, 0.05, 1.379e-3, 1e-4),
                m(1150.0, 0.04, 1.45e-3, 2e-4),
                m(1260.0, 0.06, 1.3e-3, 5e-5),
            ],
        }
    }

    /// Index of state `s` (0 angle, 1 rate) of axis `j` in the 6-state.
    fn at(j: usize, s: usize) -> usize {
        j + 3 * s
    }

    fn block_model(&self) -> ContinuousModel<6, 3> {
        let mut a = SMatrix::<f64, 6, 6>::zeros();
        let mut b = SMatrix::<f64, 6, 3>::zeros();
        let mut q = SMatrix::<f64, 6, 6>::zeros();
        for (j, m) in self.models.iter().enumerate() {
            for r in 0..2 {
                b[(Self::at(j, r), j)] = m.b[(r, 0)];
                for c in 0..2 {
                    a[(Self::at(j, r), Self::at(j, c))] = m.a[(r, c)];
                    q[(Self::at(j, r), Self::at(j, c))] = m.q_psd[(r, c)];
                }
            }
        }
        ContinuousModel { a, b, q_psd: q }
    }

    fn unit(j: usize) -> Row<6> {
        let mut r = Row::<6>::zeros();
        r[(0, j)] = 1.0;
        r
    }
}

/// A block-diagonal model makes the axes independent: the multi-row filter's
/// block of each axis equals that axis's one-axis filter at every sample,
/// though it predicts in more pieces (the other axes' event ticks split the
/// period) and discretises a 6×6 model.
#[test]
fn block_diagonal_model_gives_each_axis_its_one_axis_result() {
    let axes = Axes::new();
    for (seed, update) in (60..).zip(UPDATES) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let runs: Vec<Vec<common::Period>> = (0..3)
            .map(|j| {
                let x0 = SVector::<f64, 2>::new(3e-3 * (j + 1) as f64, 0.0);
                let phase = j as f64;
                common::simulate(
                    &mut rng,
                    &axes.models[j],
                    N,
                    &row(1.0, 0.0),
                    &LEVELS,
                    200,
                    x0,
                    move |p| {
                        let t = p as f64 * TS;
                        6.3 + 1.1 * (2.0 * std::f64::consts::PI * 1100.0 * t + phase).sin()
                    },
                )
            })
            .collect();
        let init2 = |j: usize| Gaussian {
            x: SVector::<f64, 2>::new(3e-3 * (j + 1) as f64, 0.0),
            p: SMatrix::<f64, 2, 2>::new(1e-6, 0.0, 0.0, 100.0),
        };
        let mut singles: Vec<ThresholdKalman<2, 1>> = (0..3)
            .map(|j| {
                let cfg = AxisFilterConfig {
                    model: axes.models[j],
                    tick_s: TS / f64::from(N),
                    ticks_per_sample: N,
                    c_analog: row(1.0, 0.0),
                    r_analog: R_ANALOG,
                    c_threshold: row(1.0, 0.0),
                    update,
                };
                ThresholdKalman::new(cfg, init2(j), 0).unwrap()
            })
            .collect();
        let mut init = Gaussian {
            x: SVector::<f64, 6>::zeros(),
            p: SMatrix::<f64, 6, 6>::zeros(),
        };
        for j in 0..3 {
            for r in 0..2 {
                init.x[Axes::at(j, r)] = init2(j).x[r];
                for c in 0..2 {
                    init.p[(Axes::at(j, r), Axes::at(j, c))] = init2(j).p[(r, c)];
                }
            }
        }
        let cfg = MultiRowConfig {
            model: axes.block_model(),
            tick_s: TS / f64::from(N),
            ticks_per_sample: N,
            analog: (0..3)
                .map(|j| AnalogRow {
                    c_analog: Axes::unit(j),
                    r_analog: R_ANALOG,
                })
                .collect(),
            c_threshold: (0..3).map(Axes::unit).collect(),
            update,
        };
        let mut multi = MultiRowKalman::new(cfg, init, 0).unwrap();
        let mut run = MultiRun::default();
        let mut merged = Vec::new();
        let (mut worst_x, mut worst_p, mut events) = (0.0_f64, 0.0_f64, 0);
        for p in 0..200 {
            let mut u = SVector::<f64, 3>::zeros();
            let mut y = [0.0; 3];
            let mut single_nodes = Vec::new();
            for j in 0..3 {
                let per = &runs[j][p];
                u[j] = per.u;
                y[j] = per.y;
                singles[j]
                    .step(
                        &SVector::<f64, 1>::new(per.u),
                        &per.events,
                        per.y,
                        &mut single_nodes,
                    )
                    .unwrap();
            }
            merge_events(runs.iter().map(|r| &r[p].events[..]), &mut merged);
            events += merged.len();
            multi.step(&u, &merged, &y, &mut run).unwrap();
            let (g, _) = multi.posterior();
            for (j, single) in singles.iter().enumerate() {
                let (s, _) = single.posterior();
                for r in 0..2 {
                    let spread = s.p[(r, r)].sqrt();
                    worst_x = worst_x.max((g.x[Axes::at(j, r)] - s.x[r]).abs() / spread);
                    for c in 0..2 {
                        let scale = (s.p[(r, r)] * s.p[(c, c)]).sqrt();
                        let d = g.p[(Axes::at(j, r), Axes::at(j, c))] - s.p[(r, c)];
                        worst_p = worst_p.max(d.abs() / scale);
                    }
                }
                // No covariance between independent axes.
                for k in (0..3).filter(|&k| k != j) {
                    for (r, c) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                        let (a, b) = (Axes::at(j, r), Axes::at(k, c));
                        let v = g.p[(a, b)];
                        assert!(
                            v.abs() <= 1e-12 * (g.p[(a, a)] * g.p[(b, b)]).sqrt(),
                            "{update:?} period {p}: axes {j} and {k} must stay uncorrelated \
                             (1e-12 of the correlation scale: a block-diagonal model never \
                             mixes them; only rounding in the 6×6 exponential could): {v:e}"
                        );
                    }
                }
            }
        }
        if update != ThresholdUpdate::None {
            assert!(
                events >= 30,
                "{update:?}: the run must contain events: {events}"
            );
        }
        assert!(
            worst_x <= 1e-8 && worst_p <= 1e-8,
            "{update:?}: each axis's block must equal its one-axis filter (1e-8 of the \
             posterior spread: the same filter up to rounding of a 6×6 against a 2×2 \
             exponential and of predictions split at other axes' events, ~1e-15, \
             amplified by the perfect updates' near-singular covariances): \
             mean {worst_x:e}, cov {worst_p:e}"
        );
    }
}

/// Two axes coupled by a spring, state `[θ₀ θ₁ θ̇₀ θ̇₁]`, an input each.
fn coupled_model() -> ContinuousModel<4, 2> {
    let w = [
        2.0 * std::f64::consts::PI * 1200.0,
        2.0 * std::f64::consts::PI * 1350.0,
    ];
    let kappa = 0.3 * w[0] * w[1];
    let (gain, zeta) = (1.379e-3, 0.05);
    let mut a = SMatrix::<f64, 4, 4>::zeros();
    let mut b = SMatrix::<f64, 4, 2>::zeros();
    for j in 0..2 {
        a[(j, 2 + j)] = 1.0;
        a[(2 + j, j)] = -w[j] * w[j];
        a[(2 + j, 1 - j)] = kappa;
        a[(2 + j, 2 + j)] = -2.0 * zeta * w[j];
        b[(2 + j, j)] = gain * w[j] * w[j];
    }
    let q = SMatrix::<f64, 2, 2>::new(Q, 0.0, 0.0, 0.5 * Q);
    ContinuousModel {
        a,
        b,
        q_psd: b * q * b.transpose(),
    }
}

/// `L` with `L L' = C` for a symmetric PSD `C` (eigen-decomposition: works
/// at any rank).
fn sqrt_psd(c: &SMatrix<f64, 4, 4>) -> SMatrix<f64, 4, 4> {
    let e = DMatrix::from_column_slice(4, 4, c.as_slice()).symmetric_eigen();
    let d = DMatrix::from_diagonal(&e.eigenvalues.map(|v| v.max(0.0).sqrt()));
    let l = &e.eigenvectors * d;
    SMatrix::<f64, 4, 4>::from_column_slice(l.as_slice())
}

/// A coupled run with measurements taken from a simulated truth: analog
/// samples on three rows (two axes and a mix), and events on two rows at
/// random ticks before the sample tick with the true output as level, both rows at one tick in
/// about a third of the periods that have events.
struct CoupledRun {
    us: Vec<SVector<f64, 2>>,
    events: Vec<Vec<RowEvent>>,
    samples: Vec<[f64; 3]>,
}

const ANALOG_ROWS: [[f64; 4]; 3] = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.3, 0.7, 0.0, 0.0],
];
const ANALOG_R: [f64; 3] = [R_ANALOG, 2.0 * R_ANALOG, 0.5 * R_ANALOG];

fn simulate_coupled(rng: &mut ChaCha8Rng, periods: usize, x0: SVector<f64, 4>) -> CoupledRun {
    let m = coupled_model();
    let cache = TickCache::new(&m, TS / f64::from(N), 1).unwrap();
    let d1 = *cache.get(1).unwrap();
    let l1 = sqrt_psd(&d1.q);
    let mut x = x0;
    let mut out = CoupledRun {
        us: Vec::new(),
        events: Vec::new(),
        samples: Vec::new(),
    };
    for p in 0..periods {
        let t = p as f64 * TS;
        let w = 2.0 * std::f64::consts::PI * 1100.0 * t;
        let u = SVector::<f64, 2>::new(1.1 * w.sin(), 0.8 * w.cos());
        // Never on the sample tick: a sample node at the tick of a perfect
        // event has P(k+1) = Z(k) singular, where the smoother's gain is
        // only as accurate as a nearly singular Cholesky (~1e-7 here), a
        // limit of `rts_smooth`, not of the nodes under test.
        let chosen = rng.random_range(1..2 * N);
        let rows: &[usize] = match rng.random_range(0..3) {
            0 => &[0],
            1 => &[1],
            _ => &[0, 1],
        };
        let mut events = Vec::new();
        for n in 1..=N {
            let z = SVector::<f64, 4>::from_fn(|_, _| common::normal(rng));
            x = d1.a * x + d1.b * u + l1 * z;
            if n == chosen {
                for &r in rows {
                    events.push(RowEvent {
                        row: r,
                        event: ThresholdEvent {
                            tick: p as u64 * u64::from(N) + u64::from(n),
                            sensor: r as u32,
                            level: x[r],
                            direction: 1,
                        },
                    });
                }
            }
        }
        let sample = std::array::from_fn(|i| {
            let c = Row::<4>::from_row_slice(&ANALOG_ROWS[i]);
            (c * x)[(0, 0)] + ANALOG_R[i].sqrt() * common::normal(rng)
        });
        out.us.push(u);
        out.events.push(events);
        out.samples.push(sample);
    }
    out
}

fn coupled_initial() -> Gaussian<4> {
    Gaussian {
        x: SVector::<f64, 4>::new(4e-3, -2e-3, 0.0, 0.0),
        p: SMatrix::<f64, 4, 4>::from_diagonal(&SVector::<f64, 4>::new(4e-6, 4e-6, 400.0, 400.0)),
    }
}

fn coupled_filter(data: &CoupledRun) -> (MultiRowKalman<4, 2>, MultiRun<4>) {
    let cfg = MultiRowConfig {
        model: coupled_model(),
        tick_s: TS / f64::from(N),
        ticks_per_sample: N,
        analog: ANALOG_ROWS
            .iter()
            .zip(ANALOG_R)
            .map(|(c, r)| AnalogRow {
                c_analog: Row::<4>::from_row_slice(c),
                r_analog: r,
            })
            .collect(),
        c_threshold: vec![
            Row::<4>::new(1.0, 0.0, 0.0, 0.0),
            Row::<4>::new(0.0, 1.0, 0.0, 0.0),
        ],
        update: ThresholdUpdate::Perfect,
    };
    let mut kf = MultiRowKalman::new(cfg, coupled_initial(), 0).unwrap();
    let mut run = MultiRun::default();
    for ((u, ev), y) in data.us.iter().zip(&data.events).zip(&data.samples) {
        kf.step(u, ev, y, &mut run).unwrap();
    }
    (kf, run)
}

/// Each node's measurements: `(C, y, R)` of its events (R = 0) or of its
/// analog rows.
fn measurements(
    run: &MultiRun<4>,
    data: &CoupledRun,
    kf: &MultiRowKalman<4, 2>,
    i: usize,
) -> Vec<(Row<4>, f64, f64)> {
    let cfg = kf.config();
    let node = &run.nodes()[i];
    match node.kind {
        NodeKind::Sample => {
            let m = ((node.tick - 1) / u64::from(N)) as usize;
            cfg.analog
                .iter()
                .zip(data.samples[m])
                .map(|(a, y)| (a.c_analog, y, a.r_analog))
                .collect()
        }
        NodeKind::Event { .. } => run
            .node_events(i)
            .iter()
            .map(|e| (cfg.c_threshold[e.row], e.event.level, 0.0))
            .collect(),
    }
}

/// A textbook sequential Kalman filter over the same nodes, written here:
/// `x = A x + B u`, `P = A P A' + Q`, then per measurement
/// `K = P C' / S`, `x += K (y − C x)`, `P −= K S K'` (standard form).
fn plain_filter(
    run: &MultiRun<4>,
    data: &CoupledRun,
    kf: &MultiRowKalman<4, 2>,
) -> Vec<Gaussian<4>> {
    let mut g = coupled_initial();
    let mut out = Vec::new();
    for (i, node) in run.nodes().iter().enumerate() {
        let d = kf.cache().get(node.interval_ticks).unwrap();
        let u = data.us[((node.tick - 1) / u64::from(N)) as usize];
        g.x = d.a * g.x + d.b * u;
        g.p = d.a * g.p * d.a.transpose() + d.q;
        for (c, y, r) in measurements(run, data, kf, i) {
            let pc = g.p * c.transpose();
            let s = (c * pc)[(0, 0)] + r;
            let k = pc / s;
            g.x += k * (y - (c * g.x)[(0, 0)]);
            g.p -= k * k.transpose() * s;
            g.p = (g.p + g.p.transpose()) * 0.5;
        }
        out.push(g);
    }
    out
}

/// Batch conditioning: stack `[x_init, x_1 … x_K]` (K nodes), build their
/// joint Gaussian from the node intervals, condition on every measurement of
/// every node (each event of an event node: its row, R = 0; each analog row
/// of a sample node) in one solve.
fn batch_posterior(
    run: &MultiRun<4>,
    data: &CoupledRun,
    kf: &MultiRowKalman<4, 2>,
) -> Vec<Gaussian<4>> {
    let nodes = run.nodes();
    let k = nodes.len() + 1;
    let mut mean = DVector::<f64>::zeros(4 * k);
    let mut cov = DMatrix::<f64>::zeros(4 * k, 4 * k);
    let init = coupled_initial();
    mean.fixed_rows_mut::<4>(0).copy_from(&init.x);
    cov.fixed_view_mut::<4, 4>(0, 0).copy_from(&init.p);
    for (i, node) in nodes.iter().enumerate() {
        let d = kf.cache().get(node.interval_ticks).unwrap();
        let u = data.us[((node.tick - 1) / u64::from(N)) as usize];
        let (prev, cur) = (4 * i, 4 * (i + 1));
        let m_prev: SVector<f64, 4> = mean.fixed_rows::<4>(prev).into_owned();
        mean.fixed_rows_mut::<4>(cur)
            .copy_from(&(d.a * m_prev + d.b * u));
        for j in 0..=i {
            let c: SMatrix<f64, 4, 4> = cov.fixed_view::<4, 4>(prev, 4 * j).into_owned();
            let cj = d.a * c;
            cov.fixed_view_mut::<4, 4>(cur, 4 * j).copy_from(&cj);
            cov.fixed_view_mut::<4, 4>(4 * j, cur)
                .copy_from(&cj.transpose());
        }
        let c: SMatrix<f64, 4, 4> = cov.fixed_view::<4, 4>(prev, prev).into_owned();
        let cc = d.a * c * d.a.transpose() + d.q;
        cov.fixed_view_mut::<4, 4>(cur, cur).copy_from(&cc);
    }
    let rows: Vec<(usize, Row<4>, f64, f64)> = (0..nodes.len())
        .flat_map(|i| {
            measurements(run, data, kf, i)
                .into_iter()
                .map(move |(c, y, r)| (i, c, y, r))
        })
        .collect();
    let nm = rows.len();
    let mut h = DMatrix::<f64>::zeros(nm, 4 * k);
    let mut y = DVector::<f64>::zeros(nm);
    let mut r = DVector::<f64>::zeros(nm);
    for (m, (i, c, yi, ri)) in rows.into_iter().enumerate() {
        h.view_mut((m, 4 * (i + 1)), (1, 4)).copy_from(&c);
        y[m] = yi;
        r[m] = ri;
    }
    let sh = &cov * h.transpose();
    let s = &h * &sh + DMatrix::from_diagonal(&r);
    let ch = s.cholesky().unwrap();
    let post_mean = &mean + &sh * ch.solve(&(&y - &h * &mean));
    let post_cov = &cov - &sh * ch.solve(&sh.transpose());
    (0..nodes.len())
        .map(|i| {
            let o = 4 * (i + 1);
            Gaussian {
                x: post_mean.fixed_rows::<4>(o).into_owned(),
                p: post_cov.fixed_view::<4, 4>(o, o).into_owned(),
            }
        })
        .collect()
}

/// The RTS smoother over the multi-row nodes equals batch conditioning on all
/// measurements, and the filter a plain sequential Kalman filter. Both rows updated at
/// one tick and three analog rows per sample exercise the sequential updates.
#[test]
fn rts_over_multi_row_nodes_equals_batch_conditioning() {
    let mut rng = ChaCha8Rng::seed_from_u64(71);
    let data = simulate_coupled(&mut rng, 40, coupled_initial().x);
    let (kf, run) = coupled_filter(&data);
    let pairs = (0..run.nodes().len())
        .filter(|&i| run.node_events(i).len() == 2)
        .count();
    assert!(
        pairs >= 3,
        "the run must hold nodes with two events at one tick: {pairs}"
    );
    let smoothed = rts_smooth(run.nodes(), kf.cache()).unwrap();
    let batch = batch_posterior(&run, &data, &kf);
    let plain = plain_filter(&run, &data, &kf);
    let s = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::<f64, 4>::new(
        1.0,
        1.0,
        1.0 / (2.0 * std::f64::consts::PI * 1200.0),
        1.0 / (2.0 * std::f64::consts::PI * 1200.0),
    ));
    for (i, ((node, sm), b)) in run.nodes().iter().zip(&smoothed).zip(&batch).enumerate() {
        let prior = (s * node.prior.p * s).norm();
        let ex = (s * (sm.x - b.x)).norm() / prior.sqrt();
        let ep = (s * (sm.p - b.p) * s).norm() / prior;
        let fx = (s * (node.posterior.x - plain[i].x)).norm() / prior.sqrt();
        let fp = (s * (node.posterior.p - plain[i].p) * s).norm() / prior;
        assert!(
            fx <= 1e-12 && fp <= 1e-12,
            "node {i} (tick {}): the filter must equal a plain sequential Kalman filter \
             (1e-12 relative: the same updates in standard rather than Joseph form): \
             mean {fx:e}, cov {fp:e}",
            node.tick
        );
        assert!(
            ex <= 1e-9 && ep <= 1e-9,
            "node {i} (tick {}, {} events): RTS must equal batch conditioning (1e-9 \
             relative: both exact; rounding ~1e-15 amplified by the conditioning of the \
             innovation covariance of nodes a few ticks apart and of four states): \
             mean {ex:e}, cov {ep:e}",
            node.tick,
            run.node_events(i).len()
        );
    }
    assert_eq!(
        smoothed.last(),
        run.nodes().last().map(|n| &n.posterior),
        "the last node's smoothed law is its filtered one"
    );
}

/// Bad input is a typed error, not a panic.
#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(72);
    let data = simulate_coupled(&mut rng, 2, coupled_initial().x);
    let (kf, _) = coupled_filter(&data);
    let u = SVector::<f64, 2>::zeros();
    let ev = |row: usize, tick: u64| RowEvent {
        row,
        event: ThresholdEvent {
            tick,
            sensor: 0,
            level: 0.0,
            direction: 1,
        },
    };
    let try_step = |events: &[RowEvent], y: &[f64]| -> Result<()> {
        let mut f = kf.clone();
        f.step(&u, events, y, &mut MultiRun::default())
    };
    let start = kf.posterior().1;
    let y3 = [0.0; 3];
    assert!(matches!(
        try_step(&[ev(2, start + 1)], &y3),
        Err(EstimationError::InvalidRun { .. })
    ));
    assert!(matches!(
        try_step(&[], &[0.0; 2]),
        Err(EstimationError::InvalidRun { .. })
    ));
    assert!(matches!(
        try_step(&[ev(0, start + 3), ev(1, start + 2)], &y3),
        Err(EstimationError::EventOutOfPeriod { .. })
    ));
    assert!(matches!(
        try_step(&[ev(0, start + u64::from(N) + 1)], &y3),
        Err(EstimationError::EventOutOfPeriod { .. })
    ));
    let mut cfg = kf.config().clone();
    cfg.analog.clear();
    assert!(matches!(
        MultiRowKalman::new(cfg, coupled_initial(), 0),
        Err(EstimationError::InvalidParameter { .. })
    ));
}

/// Roll-back: restoring the posterior stored at a period's start and
/// re-running the periods since gives their nodes again, bit for bit.
#[test]
fn restoring_a_stored_posterior_re_runs_the_same_periods() {
    let mut rng = ChaCha8Rng::seed_from_u64(72);
    let data = simulate_coupled(&mut rng, 30, coupled_initial().x);
    let (_, full) = coupled_filter(&data);
    let (mut kf, _) = coupled_filter(&CoupledRun {
        us: data.us[..10].to_vec(),
        events: data.events[..10].to_vec(),
        samples: data.samples[..10].to_vec(),
    });
    let (start, tick) = kf.posterior();
    let (start, tick) = (*start, tick);
    // Run on past the point, then roll back to it and run again.
    let periods = || data.us.iter().zip(&data.events).zip(&data.samples).skip(10);
    let mut first = MultiRun::default();
    for ((u, ev), y) in periods() {
        kf.step(u, ev, y, &mut first).unwrap();
    }
    kf.restore(start, tick);
    assert_eq!(kf.posterior(), (&start, tick));
    let mut again = MultiRun::default();
    for ((u, ev), y) in periods() {
        kf.step(u, ev, y, &mut again).unwrap();
    }
    assert!(!again.nodes().is_empty());
    assert_eq!(first.nodes(), again.nodes());
    // And they are the nodes of the uninterrupted run.
    let tail = &full.nodes()[full.nodes().len() - again.nodes().len()..];
    assert_eq!(tail, again.nodes());
}
