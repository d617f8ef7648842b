//! The cases of a scene: every case × threshold update model × seed, run on
//! a fixed number of threads with results gathered in job order
//! (bit-identical output for any thread count), then reduced to the rows of
//! Table I.

use std::sync::Arc;

use twin_estimation::control::{GainSearch, search_ilc_gain};
use twin_estimation::metrics::{PhaseStat, Selection};

use crate::model::capacitive::CapacitiveSetup;
use crate::model::derived::Derived;
use crate::scene::{Case, ControlKind, Scene, ThresholdSensor, UpdateModel};
use crate::sim::run::{FilterKind, RunError, RunOutput, RunSpec, run_one, run_with};
use crate::study::calibrate::{CalibrationRow, CalibrationRuns, calibrate};
use crate::study::error::StudyError;
use crate::study::estimator::Estimator;
use crate::study::reduce::{RowInput, gain_row, profile, reduce};
use crate::study::summary::{IlcSearchReport, Profile, Row, Summary};

/// Run options that do not change results.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Worker threads (results do not depend on it).
    pub threads: usize,
    /// Override of the scene's seed count.
    pub seeds: Option<u32>,
    /// The seed whose runs are kept for recording (`None`: the first).
    pub record_seed: Option<u64>,
}

/// Everything a scene run produces.
#[derive(Debug)]
pub struct SceneResult {
    /// The summary.
    pub summary: Summary,
    /// First-seed runs with traces, per case and update.
    pub traces: Vec<(usize, UpdateModel, RunOutput)>,
    /// Runs of the recorded seed with traces, per case and update.
    pub recorded: Vec<(usize, UpdateModel, RunOutput)>,
    /// The recorded seed.
    pub recorded_seed: u64,
    /// Per-phase profiles.
    pub profiles: Vec<Profile>,
    /// Chosen ILC gain per case index.
    pub ilc_gains: Vec<Option<f64>>,
}

fn search_seed() -> u64 {
    1 << 40
}

/// ILC gain search of section IV-C for a case, on the nominal plant (its
/// analog gain error removed) with the analog-only filter.
pub fn ilc_search(s: &Scene, d: &Derived, case: &Case) -> Result<Option<GainSearch>, RunError> {
    let nominal = Case {
        analog_gain_error: 0.0,
        ..case.clone()
    };
    search_ilc_gain(
        &s.control.ilc.search_coarse,
        &s.control.ilc.search_fine,
        |g| match run_one(
            s,
            d,
            &nominal,
            &RunSpec {
                update: UpdateModel::None,
                seed_index: search_seed(),
                ilc_gain_v_per_rad: Some(g),
                keep_trace: false,
                capacitive: None,
            },
        ) {
            Ok(r) => Ok(r.tracking_rms_rad),
            Err(RunError::Diverged { .. } | RunError::Estimation { .. }) => Ok(f64::INFINITY),
            Err(e) => Err(e),
        },
    )
}

/// The ILC gain of every case (`None` for other controllers): the scene's,
/// or searched (with the search's report).
fn ilc_gains(
    s: &Scene,
    d: &Derived,
) -> Result<(Vec<Option<f64>>, Vec<IlcSearchReport>), StudyError> {
    let mut gains = Vec::new();
    let mut reports = Vec::new();
    for case in &s.cases {
        let gain = match (case.control, s.control.ilc.gain_v_per_rad) {
            (ControlKind::Ilc, Some(g)) => Some(g),
            (ControlKind::Ilc, None) => {
                let found = ilc_search(s, d, case)?.ok_or_else(|| StudyError::IlcSearch {
                    case: case.id.clone(),
                })?;
                let points = |c: &[twin_estimation::control::GainCost]| {
                    c.iter().map(|c| (c.gain_v_per_rad, c.cost_rad)).collect()
                };
                reports.push(IlcSearchReport {
                    case: case.id.clone(),
                    coarse: points(&found.coarse),
                    fine: points(&found.fine),
                    chosen_v_per_rad: found.chosen_v_per_rad,
                });
                Some(found.chosen_v_per_rad)
            }
            _ => None,
        };
        gains.push(gain);
    }
    Ok((gains, reports))
}

/// The tabulated electrodes when the scene's thresholds are capacitive.
fn capacitive_setup(s: &Scene) -> Result<Option<Arc<CapacitiveSetup>>, StudyError> {
    if s.thresholds.sensor == ThresholdSensor::Capacitive && !s.thresholds.levels_rad.is_empty() {
        Ok(Some(
            CapacitiveSetup::new(s).map_err(|e| StudyError::Electrodes(e.into()))?,
        ))
    } else {
        Ok(None)
    }
}

/// One run of the scene.
#[derive(Debug, Clone, Copy)]
struct Job {
    /// Case index.
    case: usize,
    /// Index into the scene's update models.
    variant: usize,
    /// Seed index (main `0..S`, held-out `S..2S`).
    seed: u64,
    /// The filter.
    kind: FilterKind,
}

/// Jobs: case × variant × seed (main seeds 0..S, held-out S..2S), then with
/// `filter.estimate_analog_gain` the same for the augmented filter and
/// every threshold variant.
fn jobs(s: &Scene, vars: &[UpdateModel], seeds: u32) -> Vec<Job> {
    let mut jobs = Vec::new();
    // Every case × variant × seed of one filter kind, the variants `keep` admits.
    let mut push = |kind: FilterKind, keep: &dyn Fn(UpdateModel) -> bool| {
        for case in 0..s.cases.len() {
            for (variant, u) in vars.iter().enumerate() {
                if !keep(*u) {
                    continue;
                }
                for seed in 0..2 * u64::from(seeds) {
                    jobs.push(Job {
                        case,
                        variant,
                        seed,
                        kind,
                    });
                }
            }
        }
    };
    push(FilterKind::TwoState, &|_| true);
    if s.filter.estimate_analog_gain {
        push(FilterKind::AugmentedGain, &|u| u != UpdateModel::None);
    }
    // The input-bias filter: every update model, the analog-only one included
    // (its bias is observable from the analog samples alone).
    if s.filter.estimate_input_bias {
        push(FilterKind::InputBias, &|_| true);
    }
    // The hysteresis filter: every update model, as the input-bias one.
    if s.filter.estimate_hysteresis {
        push(FilterKind::Hysteresis, &|_| true);
    }
    jobs
}

/// What every job of a scene shares.
#[derive(Debug)]
struct JobContext<'a> {
    vars: &'a [UpdateModel],
    ilc_gains: &'a [Option<f64>],
    capacitive: Option<Arc<CapacitiveSetup>>,
    record_seed: u64,
}

/// Runs the jobs on `threads` workers, results in job order.
fn run_jobs(
    s: &Scene,
    d: &Derived,
    jobs: &[Job],
    ctx: &JobContext<'_>,
    threads: usize,
) -> Result<Vec<RunOutput>, RunError> {
    crate::study::jobs::map_in_order(jobs, threads, |_, job| {
        let two = job.kind == FilterKind::TwoState;
        let spec = RunSpec {
            update: ctx.vars[job.variant],
            seed_index: job.seed,
            ilc_gain_v_per_rad: ctx.ilc_gains[job.case],
            keep_trace: two && (job.seed == 0 || job.seed == ctx.record_seed),
            capacitive: ctx.capacitive.clone(),
        };
        run_with(s, d, &s.cases[job.case], &spec, job.kind)
    })
    .into_iter()
    .collect()
}

/// The runs of one estimator of one (case, update) over all `2S` seeds.
#[derive(Debug, Clone, Copy)]
struct EstimatorRuns<'a> {
    case: &'a Case,
    update: UpdateModel,
    estimator: Estimator,
    runs: &'a [RunOutput],
    main_seeds: usize,
}

/// The reduced runs of a scene's cases.
#[derive(Debug, Default)]
struct Reduced {
    rows: Vec<Row>,
    profiles: Vec<Profile>,
    calibration: Vec<CalibrationRow>,
    traces: Vec<(usize, UpdateModel, RunOutput)>,
    recorded: Vec<(usize, UpdateModel, RunOutput)>,
}

impl Reduced {
    /// The row, profile and (with `[gyro] enabled`) calibrations of one
    /// estimator.
    fn add_estimator(&mut self, s: &Scene, e: &EstimatorRuns<'_>, sel: &Selection) {
        let stats: Vec<Vec<PhaseStat>> = e
            .runs
            .iter()
            .map(|r| {
                if e.estimator.is_filter() {
                    r.filter_phases.clone()
                } else {
                    r.smoother_phases.clone()
                }
            })
            .collect();
        let (main, held) = stats.split_at(e.main_seeds);
        if s.gyro.enabled {
            let (m, h) = e.runs.split_at(e.main_seeds);
            let runs = CalibrationRuns {
                case: &e.case.id,
                update: e.update,
                estimator: e.estimator,
                main: m,
                held: h,
            };
            self.calibration.extend(calibrate(s, &runs, sel));
        }
        let input = RowInput {
            case: e.case,
            update: e.update,
            estimator: e.estimator,
            main,
            held,
            main_runs: &e.runs[..e.main_seeds],
        };
        let mut row = reduce(&input, sel);
        if e.estimator.is_augmented() {
            row.analog_gain = gain_row(e.runs);
        }
        self.rows.push(row);
        self.profiles.push(profile(&input));
    }

    /// Keeps the first seed's and the recorded seed's runs (with traces).
    fn keep_traces(
        &mut self,
        ci: usize,
        update: UpdateModel,
        mut runs: Vec<RunOutput>,
        record_seed: u64,
    ) {
        if record_seed != 0 {
            self.recorded
                .push((ci, update, runs.swap_remove(record_seed as usize)));
        }
        let first = runs.swap_remove(0);
        if record_seed == 0 {
            self.recorded.push((ci, update, first.clone()));
        }
        self.traces.push((ci, update, first));
    }
}

/// Reduces the job outputs (in job order) to rows, profiles, calibrations
/// and kept traces.
fn reduce_outputs(
    s: &Scene,
    vars: &[UpdateModel],
    seeds: u32,
    record_seed: u64,
    mut outputs: Vec<RunOutput>,
    sel: &Selection,
) -> Reduced {
    let per_seed = 2 * seeds as usize;
    let two_state_runs = s.cases.len() * vars.len() * per_seed;
    let aug_runs_total = if s.filter.estimate_analog_gain {
        let thresholded = vars.iter().filter(|u| **u != UpdateModel::None).count();
        s.cases.len() * thresholded * per_seed
    } else {
        0
    };
    let bias_runs_total = if s.filter.estimate_input_bias {
        s.cases.len() * vars.len() * per_seed
    } else {
        0
    };
    // Job order (see `jobs`): 2-state, then gain-augmented, then input-bias,
    // then hysteresis.
    let mut hyst_outputs = outputs
        .split_off((two_state_runs + aug_runs_total + bias_runs_total).min(outputs.len()))
        .into_iter();
    let mut bias_outputs = outputs
        .split_off((two_state_runs + aug_runs_total).min(outputs.len()))
        .into_iter();
    let mut aug_outputs = outputs
        .split_off(two_state_runs.min(outputs.len()))
        .into_iter();
    let mut outputs = outputs.into_iter();
    let mut reduced = Reduced::default();
    for (ci, case) in s.cases.iter().enumerate() {
        for &update in vars {
            let runs: Vec<RunOutput> = outputs.by_ref().take(per_seed).collect();
            let aug_runs: Vec<RunOutput> =
                if s.filter.estimate_analog_gain && update != UpdateModel::None {
                    aug_outputs.by_ref().take(per_seed).collect()
                } else {
                    Vec::new()
                };
            let bias_runs: Vec<RunOutput> = if s.filter.estimate_input_bias {
                bias_outputs.by_ref().take(per_seed).collect()
            } else {
                Vec::new()
            };
            let hyst_runs: Vec<RunOutput> = if s.filter.estimate_hysteresis {
                hyst_outputs.by_ref().take(per_seed).collect()
            } else {
                Vec::new()
            };
            // The 2-state filter's rows, then the gain-augmented filter's, the
            // input-bias filter's and the hysteresis filter's (same seeds)
            // when they ran.
            for (set, estimators) in [
                (&runs, Estimator::PLAIN),
                (&aug_runs, Estimator::AUGMENTED),
                (&bias_runs, Estimator::BIAS),
                (&hyst_runs, Estimator::HYST),
            ] {
                if set.is_empty() {
                    continue;
                }
                for estimator in estimators {
                    let e = EstimatorRuns {
                        case,
                        update,
                        estimator,
                        runs: set,
                        main_seeds: seeds as usize,
                    };
                    reduced.add_estimator(s, &e, sel);
                }
            }
            reduced.keep_traces(ci, update, runs, record_seed);
        }
    }
    reduced
}

/// Run the cases of a scene (no six-axis study, no coupling sweep).
pub fn run_cases(s: &Scene, d: &Derived, opts: &RunOptions) -> Result<SceneResult, StudyError> {
    let seeds = opts.seeds.unwrap_or(s.seeds).max(1);
    let record_seed = opts.record_seed.unwrap_or(0);
    if record_seed >= u64::from(seeds) {
        return Err(StudyError::RecordSeed { record_seed, seeds });
    }
    let vars = s.update_models();
    let (ilc_gains, ilc_reports) = ilc_gains(s, d)?;
    let ctx = JobContext {
        vars: &vars,
        ilc_gains: &ilc_gains,
        capacitive: capacitive_setup(s)?,
        record_seed,
    };
    let outputs = run_jobs(s, d, &jobs(s, &vars, seeds), &ctx, opts.threads)?;
    let sel = s.metrics.selection();
    let reduced = reduce_outputs(s, &vars, seeds, record_seed, outputs, &sel);
    Ok(SceneResult {
        summary: Summary {
            scene: s.name.clone(),
            seeds,
            rows: reduced.rows,
            ilc_search: ilc_reports,
            calibration: reduced.calibration,
            min_speed_fraction: sel.min_speed_fraction,
            min_separation_fraction: sel.min_separation_fraction,
            drive_freq_hz: d.drive_freq_hz,
            peak_rate_rad_s: d.peak_rate_rad_s,
            identified: d.identified.clone(),
            coupling: Vec::new(),
            six_axis: None,
        },
        traces: reduced.traces,
        recorded: reduced.recorded,
        recorded_seed: record_seed,
        profiles: reduced.profiles,
        ilc_gains,
    })
}
