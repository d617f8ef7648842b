//! One seed of the six-axis study: the plant once (once per update model in
//! closed loop), then every update model × filter kind on the same samples.

use twin_estimation::metrics::PhaseClock;
use twin_estimation::{Node, NodeKind, ThresholdUpdate};
use twin_mechanics::stage::{LinearPlant, RapierPlant};

use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::plan::{Plan, coupled_input};
use crate::model::stage::StageModel;
use crate::scene::{ControlKind, PlantKind, Scene, UpdateModel};
use crate::sim::six_axis::{Recording, kept, simulate};
use crate::study::estimator::Estimator;
use crate::study::sixaxis::calibrate3::{Cal3Seed, CalInput};
use crate::study::sixaxis::filters::{CoupledRun, coupled_filter, per_axis_filter};
use crate::study::sixaxis::metrics::{Item, SixAxisFilter, VariantStats, phase_stats};

/// One seed's output.
#[derive(Debug, Clone)]
pub struct SeedOut {
    /// Phase statistics per update model (in the scene's order).
    pub stats: Vec<VariantStats>,
    /// Peak-to-peak motion per axis over the averaged cycles (of the first
    /// recording) [axis units].
    pub motion_pp_rad: [f64; 6],
    /// The gyro calibrations (empty without `[gyro] enabled`).
    pub calibration: Vec<Cal3Seed>,
    /// RMS tracking error per update model and axis [axis units].
    pub tracking_rms_rad: Vec<[f64; 6]>,
}

/// The true rate of axis `j` at `tick` (NaN past the recording).
fn truth_at(rec: &Recording, tick: u64, j: usize) -> f64 {
    rec.truth.get(tick as usize).map_or(f64::NAN, |t| t[j])
}

/// The node key of the phase statistics: `None` for a sample.
fn event_key(nd: &Node<2>) -> Option<(u32, i8)> {
    match nd.kind {
        NodeKind::Sample => None,
        NodeKind::Event { sensor, direction } => Some((sensor, direction)),
    }
}

/// Simulates the plant of `m` (closed by the per-axis filters of `closed`).
fn record(
    s: &Scene,
    m: &StageModel,
    plan: &Plan,
    seed: u64,
    closed: Option<ThresholdUpdate>,
) -> Result<Recording, SixAxisError> {
    match m.kind {
        PlantKind::Rapier => {
            let mut p = RapierPlant::new(&m.params, &m.config)?;
            simulate(s, plan, &mut p, seed, closed)
        }
        _ => {
            let mut p = LinearPlant::new(&m.lin, m.tick_s)?;
            simulate(s, plan, &mut p, seed, closed)
        }
    }
}

/// The gyro calibration on the true rates (with its leak figures).
fn truth_calibration(s: &Scene, c: &CalInput, rec: &Recording) -> Result<Cal3Seed, SixAxisError> {
    let regs: Vec<Vec<f64>> = c
        .excited
        .iter()
        .map(|&j| c.truth_at(&|k| truth_at(rec, k, j)))
        .collect();
    let mut row = c.fit("truth", None, &regs)?;
    row.leak = Some(c.leak(s, &|t, j| truth_at(rec, t, j))?);
    Ok(row)
}

/// What the estimators of one update model share within a seed.
struct VariantRun<'a> {
    plan: &'a Plan,
    rec: &'a Recording,
    v: UpdateModel,
    seed: u64,
    /// Per axis: the phase clock, first kept cycle and cycle count.
    ranges: &'a [(PhaseClock, u64, u64)],
    cal: Option<&'a CalInput>,
}

impl VariantRun<'_> {
    /// A numerical failure of this seed's estimators.
    fn estimation(&self, source: twin_estimation::EstimationError) -> SixAxisError {
        SixAxisError::Estimation {
            seed: self.seed,
            source,
        }
    }

    /// The per-axis filters: their statistics, and their gyro calibration
    /// (with `[gyro] enabled`).
    fn per_axis(&self, per: &mut VariantStats) -> Result<Option<Cal3Seed>, SixAxisError> {
        let update = self.v.threshold_update();
        let mut cal_regs: Vec<(usize, Vec<f64>)> = Vec::new();
        for ap in &self.plan.axes {
            let j = ap.axis;
            let (clock, first, cycles) = self.ranges[j];
            let (nodes, smoothed) = per_axis_filter(self.plan, ap, self.rec, update, self.seed)?;
            if let Some(c) = self.cal.filter(|c| c.excited.contains(&j)) {
                let ticks: Vec<u64> = nodes.iter().map(|nd| nd.tick).collect();
                let (a, b) = (ap.model.a, ap.model.b);
                let deriv = |i: usize, period: u64| {
                    let x = smoothed[i].x;
                    let u = ap.feedforward_v[(period % ap.samples_per_cycle as u64) as usize];
                    a[(1, 0)] * x[0] + a[(1, 1)] * x[1] + b[(1, 0)] * u
                };
                cal_regs.push((j, c.estimates_at(&ticks, &|i| smoothed[i].x[1], &deriv)));
            }
            let truth = |nd: &Node<2>| truth_at(self.rec, nd.tick, j);
            per.get_mut(SixAxisFilter::PerAxis, Estimator::Filter)[j] = phase_stats(
                clock,
                first,
                cycles,
                nodes
                    .iter()
                    .map(|nd| (nd.tick, event_key(nd), nd.posterior.x[1], truth(nd))),
            )
            .map_err(|e| self.estimation(e))?;
            per.get_mut(SixAxisFilter::PerAxis, Estimator::Smoother)[j] = phase_stats(
                clock,
                first,
                cycles,
                nodes
                    .iter()
                    .zip(&smoothed)
                    .map(|(nd, sm)| (nd.tick, event_key(nd), sm.x[1], truth(nd))),
            )
            .map_err(|e| self.estimation(e))?;
        }
        let Some(c) = self.cal else {
            return Ok(None);
        };
        let regs: Vec<Vec<f64>> = c
            .excited
            .iter()
            .map(|j| {
                cal_regs
                    .iter()
                    .find(|r| r.0 == *j)
                    .map(|r| r.1.clone())
                    .unwrap_or_default()
            })
            .collect();
        let name = if self.v == UpdateModel::None {
            "analog"
        } else {
            "per_axis"
        };
        Ok(Some(c.fit(name, Some(self.v), &regs)?))
    }

    /// The coupled 12-state filter's gyro calibration on its smoothed rates.
    fn coupled_calibration(
        &self,
        c: &CalInput,
        run: &CoupledRun,
    ) -> Result<Cal3Seed, SixAxisError> {
        let CoupledRun {
            nodes, smoothed, ..
        } = run;
        let ticks: Vec<u64> = nodes.iter().map(|nd| nd.tick).collect();
        let model = &self.plan.coupled_model;
        let regs: Vec<Vec<f64>> = c
            .excited
            .iter()
            .map(|&j| {
                let deriv = |i: usize, period: u64| {
                    let x = smoothed[i].x;
                    let u = coupled_input(self.plan, period);
                    (0..12).map(|c| model.a[(6 + j, c)] * x[c]).sum::<f64>()
                        + (0..4).map(|k| model.b[(6 + j, k)] * u[k]).sum::<f64>()
                };
                c.estimates_at(&ticks, &|i| smoothed[i].x[6 + j], &deriv)
            })
            .collect();
        let name = if self.v == UpdateModel::None {
            "analog_coupled"
        } else {
            "coupled"
        };
        c.fit(name, Some(self.v), &regs)
    }

    /// The coupled filter's items of axis `j`: a sample node once, an event
    /// node once per event of that axis it merges.
    fn coupled_items<'r>(
        &self,
        run: &'r CoupledRun,
        j: usize,
        smooth: bool,
    ) -> impl Iterator<Item = Item> + use<'r, '_> {
        let rec = self.rec;
        run.nodes
            .iter()
            .zip(&run.tags)
            .enumerate()
            .flat_map(move |(i, (nd, tag))| {
                let est = if smooth {
                    run.smoothed[i].x[6 + j]
                } else {
                    nd.posterior.x[6 + j]
                };
                let t = truth_at(rec, nd.tick, j);
                let evs: Vec<Item> = if matches!(nd.kind, NodeKind::Sample) {
                    vec![(nd.tick, None, est, t)]
                } else {
                    tag.iter()
                        .filter(|(a, _, _)| *a == j)
                        .map(|(_, sn, d)| (nd.tick, Some((*sn, *d)), est, t))
                        .collect()
                };
                evs
            })
    }

    /// The coupled filter: its statistics and its gyro calibration (with
    /// `[gyro] enabled`).
    fn coupled(&self, per: &mut VariantStats) -> Result<Option<Cal3Seed>, SixAxisError> {
        let run = coupled_filter(self.plan, self.rec, self.v.threshold_update(), self.seed)?;
        let cal = match self.cal {
            Some(c) => Some(self.coupled_calibration(c, &run)?),
            None => None,
        };
        for j in 0..6 {
            let (clock, first, cycles) = self.ranges[j];
            per.get_mut(SixAxisFilter::Coupled, Estimator::Filter)[j] =
                phase_stats(clock, first, cycles, self.coupled_items(&run, j, false))
                    .map_err(|e| self.estimation(e))?;
            per.get_mut(SixAxisFilter::Coupled, Estimator::Smoother)[j] =
                phase_stats(clock, first, cycles, self.coupled_items(&run, j, true))
                    .map_err(|e| self.estimation(e))?;
        }
        Ok(cal)
    }
}

/// One seed: the plant once, then every update model × filter kind on the
/// same samples.
pub fn run_seed(
    s: &Scene,
    m: &StageModel,
    plan: &Plan,
    variants: &[UpdateModel],
    seed: u64,
) -> Result<SeedOut, SixAxisError> {
    // Open loop: one recording shared by every update model. Closed loop:
    // the trajectory depends on the filter closing the loop, so one
    // recording per update model (its per-axis filters in the loop), and
    // the coupled filter runs on that recording's samples and inputs.
    let closed = s.six_axis.control == Some(ControlKind::Pd);
    let rec0 = if closed {
        None
    } else {
        Some(record(s, m, plan, seed, None)?)
    };
    let ranges: Vec<(PhaseClock, u64, u64)> =
        plan.axes.iter().map(|ap| kept(s, plan, ap)).collect();
    let mut out = SeedOut {
        stats: Vec::with_capacity(variants.len()),
        motion_pp_rad: [f64::NAN; 6],
        calibration: Vec::new(),
        tracking_rms_rad: Vec::with_capacity(variants.len()),
    };
    let mut motion_pp: Option<[f64; 6]> = rec0.as_ref().map(|r| r.motion_pp);
    let cal = match (&rec0, s.gyro.enabled) {
        (Some(r), true) => Some(CalInput::new(s, plan, r)),
        _ => None,
    };
    if let (Some(c), Some(rec)) = (&cal, &rec0) {
        out.calibration.push(truth_calibration(s, c, rec)?);
    }
    for &v in variants {
        let rec_v;
        let rec: &Recording = match &rec0 {
            Some(r) => r,
            None => {
                rec_v = record(s, m, plan, seed, Some(v.threshold_update()))?;
                &rec_v
            }
        };
        motion_pp.get_or_insert(rec.motion_pp);
        out.tracking_rms_rad.push(rec.tracking_rms_rad);
        let run = VariantRun {
            plan,
            rec,
            v,
            seed,
            ranges: &ranges,
            cal: cal.as_ref(),
        };
        let mut per = VariantStats::default();
        out.calibration.extend(run.per_axis(&mut per)?);
        if s.six_axis.coupled {
            out.calibration.extend(run.coupled(&mut per)?);
        }
        out.stats.push(per);
    }
    if let Some(pp) = motion_pp {
        out.motion_pp_rad = pp;
    }
    Ok(out)
}
