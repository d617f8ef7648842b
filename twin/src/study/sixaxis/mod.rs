//! Six-axis estimation (`[six_axis] enabled = true`): the stage driven on its
//! drivable axes at once, an analog sensor and threshold sensors on every one
//! of its six axes, and two estimators on the SAME recorded samples:
//!
//! * six per-axis threshold filters (the spine's 2-state [`ThresholdKalman`]),
//!   each with a second-order model identified from the twin per axis (a tap
//!   free decay for `f_n, ζ`, a settled 1 V step along the axis's drive
//!   pattern for the gain), and
//! * one coupled 12-state threshold filter on the linearisation
//!   (`Linearisation::state_space`), the paper's future work one step further.
//!
//! # Which axes can be driven
//! The stage has four leg voltages, so at most four independent drive
//! patterns. In modal coordinates (M-normalised shapes `φ_n`, `ω_n`) the
//! static response of mode `n` per leg volt is `H_nk = s_n φ_n,n (φ_nᵀ B)_k / ω_n²`
//! (`s_n = 1` for rotations, `1 / (platform_x / 2)` for translations: the
//! tilt-equivalent angle at the platform edge, rad per V). With `H⁺` its
//! pseudo-inverse (singular values below `1e-6 σ_max` dropped), the
//! least-squares pattern for mode `n` is `p_n = H⁺ e_n` (scaled so the largest
//! leg voltage is 1 V per volt of axis input) and its *reach* is
//! `(H H⁺)_nn ∈ [0, 1]`: the fraction of a pure mode-`n` motion the four legs
//! can produce. An axis is drivable if its reach is at least
//! [`MIN_REACH`]. (On the symmetric stage this generalises `rx_pattern`: the
//! rx pattern is `±1` per leg.)
//!
//! # Units
//! Every axis works in "axis units": rad for rotations, metres divided by
//! half the platform's x side for translations (as the coupling sweep).
//!
//! # Undriven axes
//! An axis with no drive of its own has a per-axis filter with zero input:
//! its motion (cross-coupling from the driven axes) is, to that filter,
//! process noise. Its scale `a_j` (for the analog noise and threshold levels)
//! is the steady-state amplitude the linearisation predicts for the nominal
//! drive, floored at `undriven_floor_fraction` times the smallest drive
//! amplitude; its filter's process noise is the same input-noise fraction of
//! an equivalent gain `a_j / U` (`U`: the largest peak drive voltage).
//! The coupled filter models the coupling, so it needs no such stand-in, but
//! it gets the same process noise on every axis (same disturbance model).
//!
//! # Closed loop
//! `six_axis.control = "pd"` closes, per driven axis `j`, a PD on that
//! axis's own per-axis filter: at the start of slow period `k` (the filter's
//! posterior at that tick, as the one-axis run loop `sim::run_one`)
//! `u_j = u_ff,j(k) + K_p,j (r_j(k) − θ̂_j) + K_d,j (ṙ_j(k) − θ̂̇_j)` (section
//! IV-C; `u_ff` only with `control.pd.feedforward`), held over the period and
//! applied through the axis's leg pattern. `r_j(k) = −a cos(2π k / N_s)` is the
//! feedforward's nominal response. The loop is closed by the per-axis filter
//! of each threshold update model in turn, so the plant runs once per update
//! model (open loop: once for all). The coupled 12-state filter does NOT close
//! the loop: it runs on the same recording (the same samples, events and
//! applied inputs), open-loop-on-the-same-data, so the per-axis vs coupled
//! comparison stays on identical samples. Gains per drive
//! (`kp_v_per_rad`, `kd_v_s_per_rad`) default to `control.pd`'s scaled by
//! `plant.gain_rad_per_v / g_j`: the one-axis PD's loop gain `K g`. The
//! summary's `tracking` is the RMS of `θ_j − r_j` at the slow samples of the
//! averaged cycles (the one-axis run's tracking metric), present whenever
//! `six_axis.control` is given (`"none"` gives the open-loop figure). ILC is
//! not implemented here; the scene's `[[case]]` `control` still selects the
//! one-axis run's controller only (the six-axis study runs once per scene).
//!
//! # Three-axis gyro
//! With `[gyro] enabled = true` the gyro samples the plant's true body rates
//! (rx, ry, rz) on its own clock and its sensitivity matrix and biases are
//! calibrated from each estimator's rates: [`Calibration3`].

pub mod calibrate3;
pub mod filters;
pub mod metrics;
pub mod summary;

use twin_estimation::metrics::{
    PhaseClock, PhaseStat, Selection, best_two, evaluate, select_phases,
};
use twin_estimation::{Node, NodeKind, ThresholdUpdate};
use twin_mechanics::stage::modes::AXIS_NAMES;
use twin_mechanics::stage::{LinearPlant, RapierPlant};

use crate::model::six_axis::MIN_REACH;
use crate::model::six_axis::SixAxisError;
use crate::model::six_axis::plan::Plan;
use crate::model::six_axis::plan::coupled_input;
use crate::model::six_axis::plan::plan;
use crate::model::stage::StageModel;
use crate::scene::{ControlKind, PlantKind, Scene, UpdateModel};
use crate::sim::six_axis::Recording;
use crate::sim::six_axis::kept;
use crate::sim::six_axis::simulate;
use crate::study::sixaxis::calibrate3::*;
use crate::study::sixaxis::filters::per_axis_filter;
use crate::study::sixaxis::filters::{CoupledRun, coupled_filter};
use crate::study::sixaxis::metrics::AxisStats;
use crate::study::sixaxis::metrics::ESTIMATORS;
use crate::study::sixaxis::metrics::Item;
use crate::study::sixaxis::metrics::KINDS;
use crate::study::sixaxis::metrics::SeedStats;
use crate::study::sixaxis::metrics::phase_stats;
use crate::study::sixaxis::summary::AxisResult;
use crate::study::sixaxis::summary::AxisSummary;
use crate::study::sixaxis::summary::SixAxisSummary;
use crate::study::sixaxis::summary::Tracking;

/// One seed: the plant once, then every update model × filter kind on the
/// same samples.
fn run_seed(
    s: &Scene,
    m: &StageModel,
    plan: &Plan,
    variants: &[UpdateModel],
    seed: u64,
) -> Result<SeedOut, SixAxisError> {
    let sim = |closed: Option<ThresholdUpdate>| -> Result<Recording, SixAxisError> {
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
    };
    // Open loop: one recording shared by every update model. Closed loop:
    // the trajectory depends on the filter closing the loop, so one
    // recording per update model (its per-axis filters in the loop), and
    // the coupled filter runs on that recording's samples and inputs.
    let closed = s.six_axis.control == Some(ControlKind::Pd);
    let rec0 = if closed { None } else { Some(sim(None)?) };
    let ranges: Vec<(PhaseClock, u64, u64)> =
        plan.axes.iter().map(|ap| kept(s, plan, ap)).collect();
    let mut out: SeedStats = Vec::with_capacity(variants.len());
    let mut tracking: Vec<[f64; 6]> = Vec::with_capacity(variants.len());
    let mut motion_pp: Option<[f64; 6]> = rec0.as_ref().map(|r| r.motion_pp);
    let cal = match (&rec0, s.gyro.enabled) {
        (Some(r), true) => Some(CalInput::new(s, plan, r)),
        _ => None,
    };
    let mut cal_out: Vec<Cal3Seed> = Vec::new();
    if let (Some(c), Some(rec)) = (&cal, &rec0) {
        let truth_at =
            |tick: u64, j: usize| rec.truth.get(tick as usize).map_or(f64::NAN, |t| t[j]);
        let regs: Vec<Vec<f64>> = c
            .excited
            .iter()
            .map(|&j| c.truth_at(&|k| truth_at(k, j)))
            .collect();
        let mut row = c.fit("truth", None, &regs)?;
        row.leak = Some(c.leak(s, &|t, j| truth_at(t, j))?);
        cal_out.push(row);
    }
    for &v in variants {
        let update = v.threshold_update();
        let rec_v;
        let rec: &Recording = match &rec0 {
            Some(r) => r,
            None => {
                rec_v = sim(Some(update))?;
                &rec_v
            }
        };
        motion_pp.get_or_insert(rec.motion_pp);
        tracking.push(rec.tracking_rms_rad);
        let truth_at =
            |tick: u64, j: usize| rec.truth.get(tick as usize).map_or(f64::NAN, |t| t[j]);
        let mut per: [[[AxisStats; 6]; 2]; 2] = Default::default();
        let mut cal_regs: Vec<(usize, Vec<f64>)> = Vec::new();
        for ap in &plan.axes {
            let j = ap.axis;
            let (clock, first, cycles) = ranges[j];
            let (nodes, smoothed) = per_axis_filter(plan, ap, rec, update, seed)?;
            if let Some(c) = cal.as_ref().filter(|c| c.excited.contains(&j)) {
                let ticks: Vec<u64> = nodes.iter().map(|nd| nd.tick).collect();
                let (a, b) = (ap.model.a, ap.model.b);
                let deriv = |i: usize, period: u64| {
                    let x = smoothed[i].x;
                    let u = ap.feedforward_v[(period % ap.samples_per_cycle as u64) as usize];
                    a[(1, 0)] * x[0] + a[(1, 1)] * x[1] + b[(1, 0)] * u
                };
                cal_regs.push((j, c.estimates_at(&ticks, &|i| smoothed[i].x[1], &deriv)));
            }
            let key = |nd: &Node<2>| match nd.kind {
                NodeKind::Sample => None,
                NodeKind::Event { sensor, direction } => Some((sensor, direction)),
            };
            per[0][0][j] = phase_stats(
                clock,
                first,
                cycles,
                nodes
                    .iter()
                    .map(|nd| (nd.tick, key(nd), nd.posterior.x[1], truth_at(nd.tick, j))),
            );
            per[0][1][j] = phase_stats(
                clock,
                first,
                cycles,
                nodes
                    .iter()
                    .zip(&smoothed)
                    .map(|(nd, sm)| (nd.tick, key(nd), sm.x[1], truth_at(nd.tick, j))),
            );
        }
        if let Some(c) = &cal {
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
            let name = if v == UpdateModel::None {
                "analog"
            } else {
                "per_axis"
            };
            cal_out.push(c.fit(name, Some(v), &regs)?);
        }
        if s.six_axis.coupled {
            let CoupledRun {
                nodes,
                tags,
                smoothed,
            } = coupled_filter(plan, rec, update, seed)?;
            if let Some(c) = &cal {
                let ticks: Vec<u64> = nodes.iter().map(|nd| nd.tick).collect();
                let regs: Vec<Vec<f64>> = c
                    .excited
                    .iter()
                    .map(|&j| {
                        let model = &plan.coupled_model;
                        let deriv = |i: usize, period: u64| {
                            let x = smoothed[i].x;
                            let u = coupled_input(plan, period);
                            (0..12).map(|c| model.a[(6 + j, c)] * x[c]).sum::<f64>()
                                + (0..4).map(|k| model.b[(6 + j, k)] * u[k]).sum::<f64>()
                        };
                        c.estimates_at(&ticks, &|i| smoothed[i].x[6 + j], &deriv)
                    })
                    .collect();
                let name = if v == UpdateModel::None {
                    "analog_coupled"
                } else {
                    "coupled"
                };
                cal_out.push(c.fit(name, Some(v), &regs)?);
            }
            for j in 0..6 {
                let (clock, first, cycles) = ranges[j];
                let items = |smooth: bool| {
                    let nodes = &nodes;
                    let smoothed = &smoothed;
                    nodes
                        .iter()
                        .zip(&tags)
                        .enumerate()
                        .flat_map(move |(i, (nd, tag))| {
                            let est = if smooth {
                                smoothed[i].x[6 + j]
                            } else {
                                nd.posterior.x[6 + j]
                            };
                            let t = truth_at(nd.tick, j);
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
                };
                per[1][0][j] = phase_stats(clock, first, cycles, items(false));
                per[1][1][j] = phase_stats(clock, first, cycles, items(true));
            }
        }
        out.push(per);
    }
    Ok((out, motion_pp.unwrap_or([f64::NAN; 6]), cal_out, tracking))
}

fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Runs the six-axis study of `s` on the stage `m` with `threads` workers
/// (results do not depend on it) and `seeds` main seeds (as many held out).
///
/// # Errors
/// [`SixAxisError`].
pub fn run(
    s: &Scene,
    m: &StageModel,
    seeds: u32,
    threads: usize,
) -> Result<SixAxisSummary, SixAxisError> {
    let plan = plan(s, m)?;
    let variants = s.update_models();
    let jobs: Vec<u64> = (0..2 * u64::from(seeds)).collect();
    let outs = crate::study::jobs::map_in_order(&jobs, threads, |_, &seed| {
        run_seed(s, m, &plan, &variants, seed)
    })
    .into_iter()
    .collect::<Result<Vec<SeedOut>, SixAxisError>>()?;
    let sel = Selection {
        min_speed_fraction: s.metrics.min_speed_fraction,
        min_separation_fraction: s.metrics.min_separation_fraction,
    };
    let main_n = seeds as usize;
    let mut axes = Vec::with_capacity(6);
    for ap in &plan.axes {
        let j = ap.axis;
        let w_clock =
            std::f64::consts::TAU / (ap.samples_per_cycle as f64 * s.timing.sample_period_s);
        let mut results = Vec::new();
        for (vi, &v) in variants.iter().enumerate() {
            for (ki, kind) in KINDS.iter().enumerate() {
                if ki == 1 && !s.six_axis.coupled {
                    continue;
                }
                for (ei, estimator) in ESTIMATORS.iter().enumerate() {
                    let runs: Vec<&AxisStats> = outs.iter().map(|o| &o.0[vi][ki][ei][j]).collect();
                    // Phases slower than min_speed_fraction of the axis's
                    // scale speed a·ω are not eligible: an undriven axis of
                    // the symmetric stage has no phase to calibrate at.
                    let floor = s.metrics.min_speed_fraction * ap.amplitude_rad * w_clock;
                    let stats: Vec<Vec<PhaseStat>> = runs
                        .iter()
                        .map(|r| {
                            r.phases
                                .iter()
                                .filter(|p| p.mean_rate_rad_s.abs() >= floor)
                                .copied()
                                .collect()
                        })
                        .collect();
                    let (main, held) = stats.split_at(main_n);
                    let per: Vec<_> = main.iter().filter_map(|st| best_two(st, &sel)).collect();
                    let chosen = select_phases(main, &sel);
                    let heldout: Vec<_> = chosen
                        .map(|(k1, k2)| held.iter().filter_map(|st| evaluate(st, k1, k2)).collect())
                        .unwrap_or_default();
                    results.push(AxisResult {
                        filter: kind,
                        update: v,
                        estimator,
                        best_ppm: mean(per.iter().map(|b| b.best.relative_error() * 1e6)),
                        heldout_best_ppm: mean(heldout.iter().map(
                            |b: &twin_estimation::metrics::BestTwo| b.best.relative_error() * 1e6,
                        )),
                        rms_error_rad_s: mean(runs[..main_n].iter().map(|r| r.rms_error_rad_s)),
                        rms_rate_rad_s: mean(runs[..main_n].iter().map(|r| r.rms_rate_rad_s)),
                        seeds_without_selection: (main.len() - per.len()) as u32,
                    });
                }
            }
        }
        axes.push(AxisSummary {
            axis: AXIS_NAMES[j],
            driven: ap.driven,
            reach: plan.drivability.reach[j],
            pattern: plan.drivability.pattern[j],
            identified: ap.identified.clone(),
            linear_hz: ap.linear_mode.0,
            linear_zeta: ap.linear_mode.1,
            amplitude_rad: ap.amplitude_rad,
            predicted_rad: ap.predicted_rad,
            motion_pp_rad: mean(outs[..main_n].iter().map(|o| o.1[j])),
            clock_freq_hz: 1.0 / (ap.samples_per_cycle as f64 * s.timing.sample_period_s),
            levels_rad: ap.levels_rad.clone(),
            analog_noise_std_rad: ap.noise_std_rad,
            results,
            tracking: (s.six_axis.control.is_some() && ap.driven).then(|| {
                variants
                    .iter()
                    .enumerate()
                    .map(|(vi, &v)| Tracking {
                        update: v,
                        rms_rad: mean(outs[..main_n].iter().map(|o| o.3[vi][j])),
                    })
                    .collect()
            }),
        });
    }
    let calibration3 = if s.gyro.enabled {
        let seeds_cal: Vec<&[Cal3Seed]> = outs.iter().map(|o| o.2.as_slice()).collect();
        Some(summarise3(s, &plan, &seeds_cal)?)
    } else {
        None
    };
    Ok(SixAxisSummary {
        calibration3,
        plant: m.kind,
        seeds,
        singular_values_rad_per_v: plan.drivability.singular_values_rad_per_v.clone(),
        rank: plan.drivability.rank,
        control: s.six_axis.control,
        drivable: (0..6)
            .filter(|k| plan.drivability.reach[*k] >= MIN_REACH)
            .map(|k| AXIS_NAMES[k])
            .collect(),
        axes,
    })
}
