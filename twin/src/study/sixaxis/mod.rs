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
pub mod seed;
pub mod summary;

use twin_estimation::metrics::{PhaseStat, Selection};
use twin_mechanics::stage::modes::AXIS_NAMES;

use crate::model::six_axis::plan::{AxisPlan, Plan, plan};
use crate::model::six_axis::{MIN_REACH, SixAxisError};
use crate::model::stage::StageModel;
use crate::scene::{Scene, UpdateModel};
use crate::study::sixaxis::calibrate3::{Cal3Seed, summarise3};
use crate::study::sixaxis::metrics::{AxisStats, ESTIMATORS, SixAxisFilter};
use crate::study::sixaxis::seed::{SeedOut, run_seed};
use crate::study::sixaxis::summary::{AxisResult, AxisSummary, SixAxisSummary, Tracking};
use crate::study::stats::{SeedReduction, mean};

/// The seeds' outputs and what reducing them needs.
struct Seeds<'a> {
    s: &'a Scene,
    variants: &'a [UpdateModel],
    /// Every seed's output: the main seeds first, then as many held out.
    outs: &'a [SeedOut],
    /// Main seeds.
    main_n: usize,
    sel: Selection,
}

impl Seeds<'_> {
    /// The results of axis `ap` per update model, filter kind and estimator.
    fn axis_results(&self, ap: &AxisPlan) -> Vec<AxisResult> {
        let s = self.s;
        let j = ap.axis;
        let w_clock =
            std::f64::consts::TAU / (ap.samples_per_cycle as f64 * s.timing.sample_period_s);
        // Phases slower than min_speed_fraction of the axis's scale speed
        // a·ω are not eligible: an undriven axis of the symmetric stage has
        // no phase to calibrate at.
        let floor = s.metrics.min_speed_fraction * ap.amplitude_rad * w_clock;
        let mut results = Vec::new();
        for (vi, &v) in self.variants.iter().enumerate() {
            for kind in SixAxisFilter::ALL {
                if kind == SixAxisFilter::Coupled && !s.six_axis.coupled {
                    continue;
                }
                for estimator in ESTIMATORS {
                    let runs: Vec<&AxisStats> = self
                        .outs
                        .iter()
                        .map(|o| &o.stats[vi].get(kind, estimator)[j])
                        .collect();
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
                    let (main, held) = stats.split_at(self.main_n);
                    let red = SeedReduction::new(main, held, &self.sel);
                    let main_runs = &runs[..self.main_n];
                    results.push(AxisResult {
                        filter: kind,
                        update: v,
                        estimator,
                        best_ppm: mean(red.per_seed.iter().map(|b| b.best.relative_error() * 1e6)),
                        heldout_best_ppm: mean(
                            red.heldout.iter().map(|b| b.best.relative_error() * 1e6),
                        ),
                        rms_error_rad_s: mean(main_runs.iter().map(|r| r.rms_error_rad_s)),
                        rms_rate_rad_s: mean(main_runs.iter().map(|r| r.rms_rate_rad_s)),
                        seeds_without_selection: (main.len() - red.per_seed.len()) as u32,
                        per_seed: axis_series(main, held, main_runs, &self.sel),
                    });
                }
            }
        }
        results
    }

    /// The summary of axis `ap`.
    fn axis_summary(&self, plan: &Plan, ap: &AxisPlan) -> AxisSummary {
        let s = self.s;
        let j = ap.axis;
        let main = &self.outs[..self.main_n];
        AxisSummary {
            axis: AXIS_NAMES[j],
            driven: ap.driven,
            reach: plan.drivability.reach[j],
            pattern: plan.drivability.pattern[j],
            identified: ap.identified.clone(),
            linear_hz: ap.linear_mode.0,
            linear_zeta: ap.linear_mode.1,
            amplitude_rad: ap.amplitude_rad,
            predicted_rad: ap.predicted_rad,
            motion_pp_rad: mean(main.iter().map(|o| o.motion_pp_rad[j])),
            clock_freq_hz: 1.0 / (ap.samples_per_cycle as f64 * s.timing.sample_period_s),
            levels_rad: ap.levels_rad.clone(),
            analog_noise_std_rad: ap.noise_std_rad,
            results: self.axis_results(ap),
            tracking: (s.six_axis.control.is_some() && ap.driven).then(|| {
                self.variants
                    .iter()
                    .enumerate()
                    .map(|(vi, &v)| Tracking {
                        update: v,
                        rms_rad: mean(main.iter().map(|o| o.tracking_rms_rad[vi][j])),
                    })
                    .collect()
            }),
        }
    }
}

/// The per-seed values of one axis result (`seeds.json`): best and
/// held-out best [ppm], RMS velocity error [axis units/s].
fn axis_series(
    main: &[Vec<PhaseStat>],
    held: &[Vec<PhaseStat>],
    main_runs: &[&AxisStats],
    sel: &Selection,
) -> Vec<crate::study::seeds::Series> {
    use crate::study::seeds::{SeedSet, Series, all, best_two_series};
    let mut v: Vec<Series> = best_two_series(main, held, sel, &crate::study::reduce::phase_name)
        .into_iter()
        .filter(|s| s.metric == "best_ppm" || s.metric == "heldout_best_ppm")
        .collect();
    v.push(Series::new(
        "rms_error_rad_s",
        SeedSet::Main,
        all(main_runs.iter().map(|r| r.rms_error_rad_s)),
    ));
    v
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
    let reduction = Seeds {
        s,
        variants: &variants,
        outs: &outs,
        main_n: seeds as usize,
        sel: s.metrics.selection(),
    };
    let axes = plan
        .axes
        .iter()
        .map(|ap| reduction.axis_summary(&plan, ap))
        .collect();
    let calibration3 = if s.gyro.enabled {
        let seeds_cal: Vec<&[Cal3Seed]> = outs.iter().map(|o| o.calibration.as_slice()).collect();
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
