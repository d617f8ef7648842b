//! A whole scene: every case × threshold update model × seed, run on a fixed
//! number of threads with results gathered in job order (bit-identical output
//! for any thread count), then reduced to the rows of Table I.

use serde::Serialize;
use twin_estimation::control::{GainSearch, search_ilc_gain};
use twin_estimation::metrics::{PhaseKey, PhaseStat, Selection, best_two, evaluate, select_phases};

use crate::model::capacitive::CapacitiveSetup;
use crate::model::derived::Derived;
use crate::scene::{Case, ControlKind, Scene, ThresholdSensor, UpdateModel};
use crate::sim::run::{FilterKind, RunError, RunOutput, RunSpec, run_one, run_with};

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

/// One row of the results table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Case id.
    pub case: String,
    /// Case label.
    pub label: String,
    /// Threshold sensing used.
    pub thresholds: bool,
    /// "filter" or "smoother".
    pub estimator: &'static str,
    /// Threshold update model.
    pub update: UpdateModel,
    /// Mean over seeds of the per-seed best relative velocity error [ppm].
    pub best_ppm: f64,
    /// Mean over seeds of the per-seed second best [ppm].
    pub second_ppm: f64,
    /// Mean over seeds of the implied scale error (eq. 23) [ppm].
    pub implied_scale_ppm: f64,
    /// Mean over seeds of `√(best² + second²)` of the relative errors [ppm]:
    /// every "implied scale error" of the paper's Table I equals this
    /// combination of its two columns (e.g. √(326² + 681²) = 755), not eq. 23
    /// evaluated with absolute errors; reported for comparison.
    pub quadrature_ppm: f64,
    /// Selection-free best: phases chosen on the main seeds, error measured on
    /// an independent set of as many seeds [ppm].
    pub heldout_best_ppm: f64,
    /// Selection-free second [ppm].
    pub heldout_second_ppm: f64,
    /// Selection-free implied scale error [ppm].
    pub heldout_implied_scale_ppm: f64,
    /// Standard deviation over seeds of the per-seed best [ppm].
    pub best_std_ppm: f64,
    /// Seeds for which no two eligible phases existed.
    pub seeds_without_selection: u32,
    /// The phases chosen on the main seeds.
    pub selected_phases: Vec<String>,
    /// Stage plants: mean over the main seeds of the peak-to-peak motion of
    /// each axis over the averaged cycles (see
    /// [`RunOutput::cross_axis_amplitude_rad`]) [rad].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cross_axis_amplitude_rad: Option<[f64; 6]>,
    /// Mean over seeds of the relative error at each threshold event phase [ppm].
    pub threshold_phase_ppm: Vec<PhaseError>,
    /// Mean RMS tracking error `θ − r` over the averaged cycles [rad].
    pub tracking_rms_rad: f64,
    /// Capacitive thresholds: mean events per run.
    pub capacitive_events_per_run: f64,
    /// Capacitive thresholds: mean maxima rejected (turnarounds) per run.
    pub capacitive_rejected_per_run: f64,
    /// Augmented-filter rows (`filter.estimate_analog_gain`): the online
    /// estimate of the analog sensor's gain and offset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub analog_gain: Option<GainRow>,
}

/// The augmented filter's final gain and offset estimates of one (case,
/// update), over all `2S` seeds (main and held-out: no phase is selected, so
/// there is no selection bias to guard against).
#[derive(Debug, Clone, Serialize)]
pub struct GainRow {
    /// Runs summarised.
    pub runs: u32,
    /// The true analog gain `1 + analog_gain_error`.
    pub true_gain: f64,
    /// Mean final `γ̂`.
    pub mean_gain: f64,
    /// Mean of `γ̂ − γ` [ppm].
    pub mean_gain_error_ppm: f64,
    /// RMS over runs of `γ̂ − γ` [ppm].
    pub rms_gain_error_ppm: f64,
    /// Mean of the filter's `σ_γ` [ppm].
    pub mean_gain_std_ppm: f64,
    /// Mean of `((γ̂ − γ)/σ_γ)²`: 1 for a consistent filter.
    pub gain_nees: f64,
    /// Runs with `|γ̂ − γ| < 3 σ_γ`.
    pub gain_within_3sigma: u32,
    /// RMS over runs of `β̂` (the true offset is 0) [rad].
    pub rms_offset_rad: f64,
    /// Mean of the filter's `σ_β` [rad].
    pub mean_offset_std_rad: f64,
    /// Mean of `(β̂/σ_β)²`.
    pub offset_nees: f64,
}

/// The error at one named phase.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseError {
    /// Phase name.
    pub phase: String,
    /// Mean true rate there [rad/s].
    pub rate_rad_s: f64,
    /// Mean relative error [ppm].
    pub error_ppm: f64,
}

/// The ILC gain search of one case.
#[derive(Debug, Clone, Serialize)]
pub struct IlcSearchReport {
    /// Case id.
    pub case: String,
    /// `(gain [V/rad], steady-state RMS tracking error [rad])`, wide grid.
    pub coarse: Vec<(f64, f64)>,
    /// The same for the refined search.
    pub fine: Vec<(f64, f64)>,
    /// Chosen gain [V/rad].
    pub chosen_v_per_rad: f64,
}

/// The whole result of a scene.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// Seeds `S` in the main set (the held-out set has as many).
    pub seeds: u32,
    /// Rows of the table.
    pub rows: Vec<Row>,
    /// ILC gain searches.
    pub ilc_search: Vec<IlcSearchReport>,
    /// Gyro calibrations (scenes with `[gyro] enabled = true`).
    pub calibration: Vec<crate::study::calibrate::CalibrationRow>,
    /// Selection rules used.
    pub min_speed_fraction: f64,
    /// Selection rules used.
    pub min_separation_fraction: f64,
    /// Drive frequency [Hz].
    pub drive_freq_hz: f64,
    /// Peak reference rate [rad/s].
    pub peak_rate_rad_s: f64,
    /// Stage plants: the rx model identified from the twin.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub identified: Option<crate::model::stage::Identified>,
    /// `[coupling]` scenes: one entry per knob value.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub coupling: Vec<CouplingRow>,
    /// `[six_axis]` scenes: the six-axis estimation study.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub six_axis: Option<crate::study::sixaxis::summary::SixAxisSummary>,
}

/// One stage variant of a `[coupling]` sweep: the driven axis's accuracy
/// (first case, primary update model, filter) and the cross-axis motion.
#[derive(Debug, Clone, Serialize)]
pub struct CouplingRow {
    /// The knob swept.
    pub knob: crate::scene::CouplingKnob,
    /// Its value.
    pub value: f64,
    /// Case reported.
    pub case: String,
    /// Update model reported.
    pub update: UpdateModel,
    /// Estimator reported.
    pub estimator: &'static str,
    /// Mean per-seed best velocity error of rx [ppm].
    pub best_ppm: f64,
    /// Held-out (selection-free) best velocity error of rx [ppm].
    pub heldout_best_ppm: f64,
    /// Peak-to-peak motion of `[x, y, z, rx, ry, rz]` over the averaged
    /// cycles, mean over the main seeds; translations divided by half the
    /// platform's x side [rad].
    pub cross_axis_amplitude_rad: [f64; 6],
    /// Largest non-rx entry over the rx entry.
    pub cross_axis_ratio: f64,
    /// The identified rx natural frequency of this variant [Hz].
    pub identified_hz: f64,
    /// The identified rx damping ratio.
    pub identified_zeta: f64,
}

/// Per-phase mean profile of one (case, update, estimator) over the main seeds.
#[derive(Debug, Clone)]
pub struct Profile {
    /// Case id.
    pub case: String,
    /// Update.
    pub update: UpdateModel,
    /// "filter" or "smoother".
    pub estimator: &'static str,
    /// `(phase, mean angle, mean rate, mean error, mean relative error)`.
    pub phases: Vec<(PhaseKey, f64, f64, f64, f64)>,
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

/// A readable phase name.
pub fn phase_name(k: &PhaseKey) -> String {
    match k {
        PhaseKey::Sample { index } => format!("sample {index}"),
        PhaseKey::Event {
            sensor,
            direction,
            occurrence,
        } => format!(
            "threshold {sensor} {}{}",
            if *direction > 0 { "rising" } else { "falling" },
            if *occurrence > 0 {
                format!(" #{occurrence}")
            } else {
                String::new()
            }
        ),
    }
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

/// Run a whole scene.
pub fn run_scene(s: &Scene, opts: &RunOptions) -> Result<SceneResult, RunError> {
    let d = Derived::new(s).map_err(|e| RunError::Setup {
        case: String::new(),
        message: e.to_string(),
    })?;
    run_scene_with(s, &d, opts)
}

/// Run a whole scene with its constants already derived (`d` from
/// [`Derived::new`] of `s`: a stage is identified once), then its
/// `[coupling]` sweep if any.
pub fn run_scene_with(s: &Scene, d: &Derived, opts: &RunOptions) -> Result<SceneResult, RunError> {
    let mut result = run_cases(s, d, opts)?;
    if let (true, Some(m)) = (s.six_axis.enabled, &d.stage) {
        let seeds = opts.seeds.unwrap_or(s.seeds).max(1);
        result.summary.six_axis = Some(
            crate::study::sixaxis::run(s, m, seeds, opts.threads).map_err(|e| RunError::Setup {
                case: String::new(),
                message: e.to_string(),
            })?,
        );
    }
    if let (Some(c), Some(st)) = (&s.coupling, &s.stage) {
        for &value in &c.values {
            let variant = Scene {
                stage: Some(crate::scene::stage::with_knob(st, c.knob, value)),
                coupling: None,
                ..s.clone()
            };
            let dv = Derived::new(&variant).map_err(|e| RunError::Setup {
                case: String::new(),
                message: format!("coupling {} = {value}: {e}", c.knob.name()),
            })?;
            let r = run_cases(&variant, &dv, opts)?;
            let primary = variant.primary_update();
            let row = r
                .summary
                .rows
                .iter()
                .find(|row| row.update == primary && row.estimator == "filter")
                .ok_or_else(|| RunError::Setup {
                    case: String::new(),
                    message: "coupling: no row for the primary update".into(),
                })?;
            let amp = row.cross_axis_amplitude_rad.unwrap_or([f64::NAN; 6]);
            let off = amp
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != 3)
                .fold(0.0_f64, |m, (_, a)| m.max(*a));
            let (fn_hz, zeta) = dv.identified.as_ref().map_or((f64::NAN, f64::NAN), |i| {
                (i.natural_freq_hz, i.damping_ratio)
            });
            result.summary.coupling.push(CouplingRow {
                knob: c.knob,
                value,
                case: row.case.clone(),
                update: row.update,
                estimator: row.estimator,
                best_ppm: row.best_ppm,
                heldout_best_ppm: row.heldout_best_ppm,
                cross_axis_amplitude_rad: amp,
                cross_axis_ratio: off / amp[3],
                identified_hz: fn_hz,
                identified_zeta: zeta,
            });
        }
    }
    Ok(result)
}

/// The coupling sweep as a text table.
pub fn coupling_table(rows: &[CouplingRow]) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    if rows.is_empty() {
        return t;
    }
    let _ = writeln!(
        t,
        "coupling sweep (case {}, update {}, filter; peak-to-peak over the averaged cycles [rad], translations / half the platform's x side):",
        rows[0].case,
        rows[0].update.name()
    );
    let _ = writeln!(
        t,
        "{:>24} {:>10} {:>10} {:>11} | {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} | {:>9}",
        rows[0].knob.name(),
        "best ppm",
        "held ppm",
        "f_n id Hz",
        "x",
        "y",
        "z",
        "rx",
        "ry",
        "rz",
        "max/rx"
    );
    for r in rows {
        let a = r.cross_axis_amplitude_rad;
        let _ = writeln!(
            t,
            "{:>24} {:>10.0} {:>10.0} {:>11.3} | {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} | {:>9.2e}",
            r.value,
            r.best_ppm,
            r.heldout_best_ppm,
            r.identified_hz,
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
            a[5],
            r.cross_axis_ratio
        );
    }
    t
}

/// Run the cases of a scene (no coupling sweep).
fn run_cases(s: &Scene, d: &Derived, opts: &RunOptions) -> Result<SceneResult, RunError> {
    let seeds = opts.seeds.unwrap_or(s.seeds).max(1);
    let record_seed = opts.record_seed.unwrap_or(0);
    if record_seed >= u64::from(seeds) {
        return Err(RunError::Setup {
            case: String::new(),
            message: format!(
                "the recorded seed {record_seed} is not one of the {seeds} seeds (0..{seeds})"
            ),
        });
    }
    let vars = s.update_models();
    let mut ilc_gains = Vec::new();
    let mut ilc_reports = Vec::new();
    for case in &s.cases {
        let gain = match (case.control, s.control.ilc.gain_v_per_rad) {
            (ControlKind::Ilc, Some(g)) => Some(g),
            (ControlKind::Ilc, None) => {
                let found = ilc_search(s, d, case)?.ok_or_else(|| RunError::Setup {
                    case: case.id.clone(),
                    message: "ILC gain search: every gain of control.ilc.search_fine diverged"
                        .into(),
                })?;
                ilc_reports.push(IlcSearchReport {
                    case: case.id.clone(),
                    coarse: found
                        .coarse
                        .iter()
                        .map(|c| (c.gain_v_per_rad, c.cost_rad))
                        .collect(),
                    fine: found
                        .fine
                        .iter()
                        .map(|c| (c.gain_v_per_rad, c.cost_rad))
                        .collect(),
                    chosen_v_per_rad: found.chosen_v_per_rad,
                });
                Some(found.chosen_v_per_rad)
            }
            _ => None,
        };
        ilc_gains.push(gain);
    }
    let cap = if s.thresholds.sensor == ThresholdSensor::Capacitive
        && !s.thresholds.levels_rad.is_empty()
    {
        Some(CapacitiveSetup::new(s).map_err(|message| RunError::Setup {
            case: String::new(),
            message: format!("electrodes: {message}"),
        })?)
    } else {
        None
    };
    // Jobs: case × variant × seed (main seeds 0..S, held-out S..2S), then
    // with `filter.estimate_analog_gain` the same for the augmented filter
    // and every threshold variant.
    let mut jobs = Vec::new();
    for ci in 0..s.cases.len() {
        for (vi, _) in vars.iter().enumerate() {
            for seed in 0..2 * u64::from(seeds) {
                jobs.push((ci, vi, seed, FilterKind::TwoState));
            }
        }
    }
    let augmented = s.filter.estimate_analog_gain;
    if augmented {
        for ci in 0..s.cases.len() {
            for (vi, u) in vars.iter().enumerate() {
                if *u == UpdateModel::None {
                    continue;
                }
                for seed in 0..2 * u64::from(seeds) {
                    jobs.push((ci, vi, seed, FilterKind::AugmentedGain));
                }
            }
        }
    }
    let results =
        crate::study::jobs::map_in_order(&jobs, opts.threads, |_, &(ci, vi, seed, kind)| {
            let two = kind == FilterKind::TwoState;
            let spec = RunSpec {
                update: vars[vi],
                seed_index: seed,
                ilc_gain_v_per_rad: ilc_gains[ci],
                keep_trace: two && (seed == 0 || seed == record_seed),
                capacitive: cap.clone(),
            };
            run_with(s, d, &s.cases[ci], &spec, kind)
        });
    let mut outputs = results
        .into_iter()
        .collect::<Result<Vec<RunOutput>, RunError>>()?;
    let sel = Selection {
        min_speed_fraction: s.metrics.min_speed_fraction,
        min_separation_fraction: s.metrics.min_separation_fraction,
    };
    let per_seed = 2 * seeds as usize;
    let mut rows = Vec::new();
    let mut profiles = Vec::new();
    let mut traces = Vec::new();
    let mut recorded = Vec::new();
    let mut calibration = Vec::new();
    let two_state_runs = s.cases.len() * vars.len() * per_seed;
    let mut aug_outputs = outputs
        .split_off(two_state_runs.min(outputs.len()))
        .into_iter();
    let mut outputs = outputs.into_iter();
    for (ci, case) in s.cases.iter().enumerate() {
        for &update in &vars {
            let runs: Vec<RunOutput> = outputs.by_ref().take(per_seed).collect();
            let aug_runs: Vec<RunOutput> = if augmented && update != UpdateModel::None {
                aug_outputs.by_ref().take(per_seed).collect()
            } else {
                Vec::new()
            };
            // The 2-state filter's rows, then the gain-augmented filter's
            // (same seeds) when it ran.
            let sets: [(&[RunOutput], [&str; 2], bool); 2] = [
                (&runs, ["filter", "smoother"], false),
                (&aug_runs, ["augmented_filter", "augmented_smoother"], true),
            ];
            for (set, names, gain_states) in sets {
                if set.is_empty() {
                    continue;
                }
                for (ei, estimator) in names.into_iter().enumerate() {
                    let stats: Vec<Vec<PhaseStat>> = set
                        .iter()
                        .map(|r| {
                            if ei == 0 {
                                r.filter_phases.clone()
                            } else {
                                r.smoother_phases.clone()
                            }
                        })
                        .collect();
                    let (main, held) = stats.split_at(seeds as usize);
                    if s.gyro.enabled {
                        let (m, h) = set.split_at(seeds as usize);
                        calibration.extend(crate::study::calibrate::calibrate(
                            s, &case.id, update, estimator, m, h, &sel,
                        ));
                    }
                    let mut row = reduce(
                        case,
                        update,
                        estimator,
                        main,
                        held,
                        &set[..seeds as usize],
                        &sel,
                    );
                    if gain_states {
                        row.analog_gain = gain_row(set);
                    }
                    rows.push(row);
                    profiles.push(profile(case, update, estimator, main, &set[0]));
                }
            }
            let mut runs = runs;
            if record_seed != 0 {
                recorded.push((ci, update, runs.swap_remove(record_seed as usize)));
            }
            let first = runs.swap_remove(0);
            if record_seed == 0 {
                recorded.push((ci, update, first.clone()));
            }
            traces.push((ci, update, first));
        }
    }
    Ok(SceneResult {
        summary: Summary {
            scene: s.name.clone(),
            seeds,
            rows,
            ilc_search: ilc_reports,
            calibration,
            min_speed_fraction: sel.min_speed_fraction,
            min_separation_fraction: sel.min_separation_fraction,
            drive_freq_hz: d.drive_freq_hz,
            peak_rate_rad_s: d.peak_rate_rad_s,
            identified: d.identified.clone(),
            coupling: Vec::new(),
            six_axis: None,
        },
        traces,
        recorded,
        recorded_seed: record_seed,
        profiles,
        ilc_gains,
    })
}

fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// The gain and offset estimates of the augmented runs of one (case, update).
fn gain_row(runs: &[RunOutput]) -> Option<GainRow> {
    let g: Vec<_> = runs.iter().filter_map(|r| r.analog_gain).collect();
    let first = g.first()?;
    let err = |e: &crate::sim::run::AnalogGainEstimate| e.gain - e.true_gain;
    Some(GainRow {
        runs: g.len() as u32,
        true_gain: first.true_gain,
        mean_gain: mean(g.iter().map(|e| e.gain)),
        mean_gain_error_ppm: 1e6 * mean(g.iter().map(err)),
        rms_gain_error_ppm: 1e6 * mean(g.iter().map(|e| err(e).powi(2))).sqrt(),
        mean_gain_std_ppm: 1e6 * mean(g.iter().map(|e| e.gain_std)),
        gain_nees: mean(g.iter().map(|e| (err(e) / e.gain_std).powi(2))),
        gain_within_3sigma: g.iter().filter(|e| err(e).abs() < 3.0 * e.gain_std).count() as u32,
        rms_offset_rad: mean(g.iter().map(|e| e.offset_rad.powi(2))).sqrt(),
        mean_offset_std_rad: mean(g.iter().map(|e| e.offset_std_rad)),
        offset_nees: mean(g.iter().map(|e| (e.offset_rad / e.offset_std_rad).powi(2))),
    })
}

fn reduce(
    case: &Case,
    update: UpdateModel,
    estimator: &'static str,
    main: &[Vec<PhaseStat>],
    held: &[Vec<PhaseStat>],
    main_runs: &[RunOutput],
    sel: &Selection,
) -> Row {
    let per: Vec<_> = main.iter().filter_map(|st| best_two(st, sel)).collect();
    let best: Vec<f64> = per.iter().map(|b| b.best.relative_error() * 1e6).collect();
    let best_mean = mean(best.iter().copied());
    let best_std = (mean(best.iter().map(|b| (b - best_mean).powi(2))) * best.len() as f64
        / (best.len().max(2) - 1) as f64)
        .sqrt();
    let chosen = select_phases(main, sel);
    let heldout: Vec<_> = chosen
        .map(|(k1, k2)| held.iter().filter_map(|st| evaluate(st, k1, k2)).collect())
        .unwrap_or_default();
    let mut threshold_keys: Vec<PhaseKey> = main
        .first()
        .map(|st| {
            st.iter()
                .map(|p| p.key)
                .filter(|k| matches!(k, PhaseKey::Event { occurrence: 0, .. }))
                .collect()
        })
        .unwrap_or_default();
    threshold_keys.sort();
    let threshold_phase_ppm = threshold_keys
        .iter()
        .map(|k| {
            let at: Vec<&PhaseStat> = main
                .iter()
                .filter_map(|st| st.iter().find(|p| p.key == *k))
                .collect();
            PhaseError {
                phase: phase_name(k),
                rate_rad_s: mean(at.iter().map(|p| p.mean_rate_rad_s)),
                error_ppm: mean(at.iter().map(|p| p.relative_error() * 1e6)),
            }
        })
        .collect();
    Row {
        case: case.id.clone(),
        label: case.label.clone(),
        thresholds: update != UpdateModel::None,
        estimator,
        update,
        best_ppm: best_mean,
        second_ppm: mean(per.iter().map(|b| b.second.relative_error() * 1e6)),
        implied_scale_ppm: mean(per.iter().map(|b| b.implied_scale * 1e6)),
        quadrature_ppm: mean(
            per.iter()
                .map(|b| b.best.relative_error().hypot(b.second.relative_error()) * 1e6),
        ),
        heldout_best_ppm: mean(heldout.iter().map(|b| b.best.relative_error() * 1e6)),
        heldout_second_ppm: mean(heldout.iter().map(|b| b.second.relative_error() * 1e6)),
        heldout_implied_scale_ppm: mean(heldout.iter().map(|b| b.implied_scale * 1e6)),
        best_std_ppm: best_std,
        seeds_without_selection: (main.len() - per.len()) as u32,
        selected_phases: chosen
            .map(|(a, b)| vec![phase_name(&a), phase_name(&b)])
            .unwrap_or_default(),
        threshold_phase_ppm,
        tracking_rms_rad: mean(main_runs.iter().map(|r| r.tracking_rms_rad)),
        capacitive_events_per_run: mean(main_runs.iter().map(|r| r.capacitive_events as f64)),
        capacitive_rejected_per_run: mean(main_runs.iter().map(|r| r.capacitive_rejected as f64)),
        cross_axis_amplitude_rad: main_runs
            .iter()
            .map(|r| r.cross_axis_amplitude_rad)
            .collect::<Option<Vec<_>>>()
            .filter(|v| !v.is_empty())
            .map(|v| {
                let mut m = [0.0; 6];
                for a in &v {
                    for (mj, aj) in m.iter_mut().zip(a) {
                        *mj += aj / v.len() as f64;
                    }
                }
                m
            }),
        analog_gain: None,
    }
}

fn profile(
    case: &Case,
    update: UpdateModel,
    estimator: &'static str,
    main: &[Vec<PhaseStat>],
    first: &RunOutput,
) -> Profile {
    let phases = main
        .first()
        .map(|st| {
            st.iter()
                .map(|p| {
                    let at: Vec<&PhaseStat> = main
                        .iter()
                        .filter_map(|s| s.iter().find(|q| q.key == p.key))
                        .collect();
                    let angle = first
                        .phase_extra
                        .iter()
                        .find(|(k, _)| *k == p.key)
                        .map_or(f64::NAN, |(_, x)| x.angle_sum);
                    (
                        p.key,
                        angle,
                        mean(at.iter().map(|q| q.mean_rate_rad_s)),
                        mean(at.iter().map(|q| q.mean_error_rad_s)),
                        mean(at.iter().map(|q| q.relative_error())),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    Profile {
        case: case.id.clone(),
        update,
        estimator,
        phases,
    }
}
