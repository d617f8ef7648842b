//! The sections of a scene file, each a plain struct with `Default`: every
//! field's doc gives its unit, its default and why that default.

use serde::{Deserialize, Serialize};

use crate::scene::{
    ControlKind, CouplingKnob, InputScale, PlantKind, StagePreset, ThresholdSensor, UpdateModel,
};

/// The time base (eq. 4): `T_t = T_s / N`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Slow (analog, control) sample period `T_s` [s]. Default 50 µs: 20 kHz,
    /// the piezo-sensing rate of the paper's experiment; the paper does not
    /// state the simulation's.
    pub sample_period_s: f64,
    /// Fast-clock ticks per slow sample `N`. Default 50 (a 1 MHz threshold
    /// clock): the paper gives no value; Fig. 5 sweeps it.
    pub ticks_per_sample: u32,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            sample_period_s: 50e-6,
            ticks_per_sample: 50,
        }
    }
}

impl Timing {
    /// `T_t` [s].
    pub fn tick_s(&self) -> f64 {
        self.sample_period_s / f64::from(self.ticks_per_sample)
    }
}

/// The second-order axis of section II.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Natural frequency [Hz]. Default 1200 (paper, section IV).
    pub natural_freq_hz: f64,
    /// Damping ratio. Default 0.05 (paper, section IV).
    pub damping_ratio: f64,
    /// Static gain [rad/V]. Default 1.3788e-3 (79 mdeg/V, the prototype of
    /// section V; the simulation's gain is not given).
    pub gain_rad_per_v: f64,
    /// Input hysteresis offset `δu` of eq. 2 as a fraction of the peak
    /// feedforward input. Default 0.01 ("mild").
    pub hysteresis_fraction: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            natural_freq_hz: 1200.0,
            damping_ratio: 0.05,
            gain_rad_per_v: 79e-3_f64.to_radians(),
            hysteresis_fraction: 0.01,
        }
    }
}

/// A raised-cosine reference `r = c − a cos(2π k / N_s)` between `min_rad`
/// and `max_rad` (the paper's motion between 0 and 1°).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// Lowest angle [rad]. Default 0.
    pub min_rad: f64,
    /// Highest angle [rad]. Default 1° = 0.01745 rad.
    pub max_rad: f64,
    /// Slow samples per period `N_s` (eq. 19). Default 20: a 1 kHz drive at
    /// T_s = 50 µs, 0.83 of f_n ("near resonance", section IV-B).
    pub samples_per_cycle: u32,
}

impl Default for Reference {
    fn default() -> Self {
        Self {
            min_rad: 0.0,
            max_rad: 1.0_f64.to_radians(),
            samples_per_cycle: 20,
        }
    }
}

/// Disturbances on the input (eq. 1, `B_w = B_p`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    /// Random disturbance `w`: continuous white noise whose RMS, held over one
    /// slow sample, is this fraction of the peak input (PSD `(f·u_peak)² T_s`).
    /// Default 0.01.
    pub random_fraction: f64,
    /// Periodic disturbance `d`: a sum of tones whose amplitudes add up to this
    /// fraction of the peak input. Default 0.05 (paper: up to 5 %).
    pub periodic_fraction: f64,
    /// Number of tones of `d`. Default 3.
    pub periodic_tones: u32,
    /// Band of the tones [Hz], log-uniform. Default [5, 5000] (paper).
    pub periodic_band_hz: [f64; 2],
    /// What the fractions of the disturbance and of the hysteresis
    /// (`plant.hysteresis_fraction`) are fractions of: `"peak_input"` (default,
    /// `max |u_ff|`) or `"drive_amplitude"` (the AC half peak-to-peak of `u_ff`).
    /// The filter's `Q` (`filter.input_noise_fraction`) stays on the peak input.
    pub fraction_of: InputScale,
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            random_fraction: 0.01,
            periodic_fraction: 0.05,
            periodic_tones: 3,
            periodic_band_hz: [5.0, 5000.0],
            fraction_of: InputScale::PeakInput,
        }
    }
}

/// The analog sensor (eq. 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Analog {
    /// Noise standard deviation as a fraction of the signal amplitude (half
    /// the reference range). Default 0.17 (paper, section IV).
    pub noise_fraction: f64,
}

impl Default for Analog {
    fn default() -> Self {
        Self {
            noise_fraction: 0.17,
        }
    }
}

/// Threshold sensors (eqs. 5–6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Thresholds {
    /// Levels `y_t0` [rad]. Default 0.2° and 0.65° (paper, Fig. 4).
    pub levels_rad: Vec<f64>,
    /// Update models to run with thresholds. Default both.
    pub updates: Vec<UpdateModel>,
    /// What produces the events. Default `"ideal"` (eq. 6 on the true angle).
    pub sensor: ThresholdSensor,
    /// The capacitive electrodes and their readout (`sensor = "capacitive"`).
    pub capacitive: Capacitive,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            levels_rad: vec![0.2_f64.to_radians(), 0.65_f64.to_radians()],
            updates: vec![UpdateModel::Perfect, UpdateModel::TimingAware],
            sensor: ThresholdSensor::Ideal,
            capacitive: Capacitive::default(),
        }
    }
}

/// Capacitive threshold sensors (paper Fig. 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Capacitive {
    /// Readout SNR: the peak's modulation depth `C(θp) − C(θp + w)` over the
    /// noise σ of one fast-clock sample. Default 1000 (sub-tick timing, see
    /// the twin-sensors timing study).
    pub readout_snr: f64,
    /// Late events are accepted up to this many slow periods after their
    /// own. Default 200 (10 ms at 20 kHz): at full speed the detector is ~63
    /// ticks late, but a slow pass (e.g. ILC starting from rest) takes longer.
    pub late_horizon_periods: u32,
    /// Sectors per array. Default 8.
    pub sector_count: u32,
    /// Sector width [rad]. Default 1°.
    pub sector_width_rad: f64,
    /// Inner radius [m]. Default 0.5 mm.
    pub inner_radius_m: f64,
    /// Outer radius [m]. Default 1.5 mm.
    pub outer_radius_m: f64,
    /// Electrode gap [m]. Default 5 µm.
    pub gap_m: f64,
    /// Fault injection (issue 16): the fraction of detected pulses lost.
    /// Default 0 (a perfect detector). Drawn from a stream of its own, so
    /// with every fault rate 0 the run is bit-identical to one without.
    pub fault_drop_fraction: f64,
    /// Fault injection: the fraction of detected pulses delivered twice (at
    /// the same tick). Default 0.
    pub fault_double_fraction: f64,
    /// Fault injection: spurious pulses (a noise peak taken for a crossing)
    /// per second, at uniformly random ticks, each on a random array with a
    /// random direction. Default 0.
    pub fault_spurious_per_s: f64,
    /// The filter's event gate, for the capacitive sensor only (the ideal
    /// detector's events are never faulty, and are never gated): an event
    /// whose normalised innovation squared exceeds this is skipped (no
    /// update), as is one with no innovation variance (a doubled pulse).
    /// Default 100 (10 σ): a real sensor's doubled or spurious pulse is
    /// gated, never an abort, and no genuine event of
    /// scenes/twin/calibrate.toml comes near it (its outputs are
    /// byte-identical with it off). 0: off (every event is taken, and a
    /// doubled pulse is a singular-innovation error).
    pub event_gate_nis: f64,
    /// Degree of the peak detector's vertex fit (twin-sensors `peak`, step
    /// 3): 2, 3 or 5. Default 5: the cubic leaves a level bias of the events
    /// (≈ 7 µrad at 0.2° on the default sweep; +1,700 ppm of interval
    /// calibration on scenes/twin/calibrate.toml), the quintic 0.04 of it,
    /// at ≈ 1.5× the vertex noise. 3 reproduces results before the change.
    pub peak_fit_degree: u32,
}

impl Default for Capacitive {
    fn default() -> Self {
        Self {
            readout_snr: 1000.0,
            late_horizon_periods: 200,
            sector_count: 8,
            sector_width_rad: 1.0_f64.to_radians(),
            inner_radius_m: 0.5e-3,
            outer_radius_m: 1.5e-3,
            gap_m: 5e-6,
            fault_drop_fraction: 0.0,
            fault_double_fraction: 0.0,
            fault_spurious_per_s: 0.0,
            event_gate_nis: 100.0,
            peak_fit_degree: 5,
        }
    }
}

/// How the Rerun recording draws a run (`[record]`). Display only: results,
/// traces and the recorded f64 scalars do not depend on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordParams {
    /// Stage plants: factor on every displacement and rotation of the 3D
    /// stage (`stage/geometry/**` transforms), so that the stage's ~1e-3 rad
    /// and ~µm motion is visible; `stage/pose/*` stays the true f64 pose.
    /// Default 100 (0.1° of rx drawn as 10°). A finite number > 0; 1 draws
    /// the true linearised motion.
    pub motion_scale: f64,
}

impl Default for RecordParams {
    fn default() -> Self {
        Self {
            motion_scale: 100.0,
        }
    }
}

/// The virtual gyro payload (ISZ-505-like, one sensitive axis along x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GyroParams {
    /// Simulate the gyro and calibrate it. Default false.
    pub enabled: bool,
    /// Scale factor `K` [V/(rad/s)]. Default 0.091 (paper).
    pub scale_v_per_rad_s: f64,
    /// Bias `V_b` [V]. Default 1.35 (paper).
    pub bias_v: f64,
    /// Output noise density [V/√Hz]. Default 2.2e-5.
    pub noise_density_v_per_sqrt_hz: f64,
    /// First-order bandwidth [Hz]. Default 20 000: a wide-band output, so the
    /// 1 kHz drive is not delayed; a 2 kHz part lags 27° and needs its
    /// response modelled in the calibration. `inf`: no low-pass (ideal
    /// anti-aliasing at Nyquist: noise `N √(f_s/2)`, no lag).
    pub bandwidth_hz: f64,
    /// Its own sample rate [Hz]. Default 40 000.
    pub sample_rate_hz: f64,
    /// Its clock error [ppm]. Default 0.
    pub clock_ppm: f64,
    /// Cross-axis sensitivities `S_ij`: output `i`'s response to the rate
    /// about `j` as a fraction of `K` (rows x, y, z; the diagonal must be 0).
    /// Default 0. On a stage plant the payload sees all three platform rates,
    /// so `S_xy`, `S_xz` let the stage's cross-axis motion into the
    /// calibrated x output.
    pub cross_axis: [[f64; 3]; 3],
    /// Misalignment of the gyro's sensing frame from the platform's [rad]
    /// (axis-angle vector). Default 0.
    pub misalignment_rad: [f64; 3],
    /// How a sample relates to the output. Default `"integrating"`: each
    /// sample is the mean over its window (an anti-aliasing integrating ADC,
    /// noise `N √(f_s/2)`); `"point"`: the point value of the low-passed
    /// output (noise band-limited by `bandwidth_hz` only; with a wide band
    /// it aliases, and a phase-locked rate aliases the held input's kinks).
    pub output: GyroOutput,
}

/// `gyro.output`: what a gyro sample is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GyroOutput {
    /// The mean over the sample's window (integrating ADC).
    #[default]
    Integrating,
    /// The point value at the sample time.
    Point,
}

impl Default for GyroParams {
    fn default() -> Self {
        Self {
            enabled: false,
            scale_v_per_rad_s: 0.091,
            bias_v: 1.35,
            noise_density_v_per_sqrt_hz: 2.2e-5,
            bandwidth_hz: 20_000.0,
            sample_rate_hz: 40_000.0,
            clock_ppm: 0.0,
            cross_axis: [[0.0; 3]; 3],
            misalignment_rad: [0.0; 3],
            output: GyroOutput::default(),
        }
    }
}

/// The filter's beliefs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterParams {
    /// Input-referred white noise the filter assumes, RMS over one slow sample
    /// as a fraction of the peak input (its `Q`). Default 0.02: above the true
    /// random disturbance, to cover part of the unmodelled periodic one.
    pub input_noise_fraction: f64,
    /// Initial angle standard deviation as a fraction of the amplitude. Default 1.
    pub initial_angle_std_fraction: f64,
    /// Initial rate standard deviation as a fraction of the peak reference rate. Default 1.
    pub initial_rate_std_fraction: f64,
    /// Optional zero-phase low-pass of the rate estimates before the metrics
    /// (paper section V: "a low-pass filter is used to filter out some of the
    /// high-frequency noise") [Hz]. Default none.
    pub lowpass_hz: Option<f64>,
    /// Relative error of the natural frequency the filter and feedforward
    /// believe (an identified model is never exact). Default 0.
    pub model_freq_error_fraction: f64,
    /// Relative error of the believed damping ratio. Default 0.
    pub model_damping_error_fraction: f64,
    /// Relative error of the believed static gain. Default 0.
    pub model_gain_error_fraction: f64,
    /// Beyond the paper: also run every threshold update with the
    /// gain-augmented filter (state `[θ, θ̇, γ, β]`, the analog sensor's gain
    /// and offset estimated online from the threshold events; see
    /// `twin_estimation::augmented`), reported as the extra estimators
    /// `augmented_filter` / `augmented_smoother` next to the 2-state rows on
    /// the same seeds. Needs at least two threshold levels. Default false.
    pub estimate_analog_gain: bool,
    /// Augmented filter: initial standard deviation of the gain `γ` around
    /// its nominal 1. Default 0.05 (five times the 1 % of Table I's
    /// perturbed cases).
    pub initial_gain_std: f64,
    /// Augmented filter: initial standard deviation of the offset `β` around
    /// 0, as a fraction of the amplitude. Default 0.1.
    pub initial_offset_std_fraction: f64,
    /// Augmented filter: random-walk PSD of `γ` [1/s]. Default 0 (the twin's
    /// analog gain is constant; set it for a drifting sensor).
    pub gain_walk_psd_per_s: f64,
    /// Augmented filter: random-walk PSD of `β` [rad²/s]. Default 0.
    pub offset_walk_psd_rad2_per_s: f64,
    /// Error of the filter's initial angle, as a fraction of the amplitude
    /// (the filter starts at `r(0) + this × amplitude`; the stage at `r(0)`).
    /// Default 0: the filter starts at the true state.
    pub initial_angle_error_fraction: f64,
    /// Error of the filter's initial rate, as a fraction of the peak reference
    /// rate. Default 0.
    pub initial_rate_error_fraction: f64,
    /// The analog noise σ the filter assumes over the true one (its `R` is
    /// this squared times the true `R`). Default 1: the true `R`.
    pub analog_noise_scale: f64,
    /// Beyond the paper: also run every case with the input-bias filter
    /// (state `[θ, θ̇, b]`, an input-referred bias `b` that absorbs the slow
    /// periodic tones; docs/design.md, "An input-bias state"), reported as the
    /// estimators `bias_filter` / `bias_smoother` next to the 2-state rows on
    /// the same seeds. Default false.
    pub estimate_input_bias: bool,
    /// Input-bias filter: random-walk PSD of `b` [V²/s]. Default 100.
    pub input_bias_walk_psd_v2_per_s: f64,
    /// Input-bias filter: initial standard deviation of `b` as a fraction of
    /// the peak input. Default 0.1.
    pub initial_input_bias_std_fraction: f64,
    /// Beyond the paper: also run every case with the hysteresis filter
    /// (state `[θ, θ̇, b, z]`: the input bias `b` of `estimate_input_bias`,
    /// with its keys, and eq. 2's offset `z = s δu`, its sign known from the
    /// input's direction, its amplitude estimated; docs/design.md, "A
    /// hysteresis-amplitude state"), reported as the estimators
    /// `hyst_filter` / `hyst_smoother` next to the 2-state rows on the same
    /// seeds. Default false.
    pub estimate_hysteresis: bool,
    /// Hysteresis filter: random-walk PSD of `z` [V²/s]. Default 0 (eq. 2's
    /// amplitude is a constant).
    pub hysteresis_walk_psd_v2_per_s: f64,
    /// Hysteresis filter: initial standard deviation of `δu` (mean 0) as a
    /// fraction of the peak input. Default 0.05 (five times Table I's 1 %).
    pub initial_hysteresis_std_fraction: f64,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            input_noise_fraction: 0.02,
            initial_angle_std_fraction: 1.0,
            initial_rate_std_fraction: 1.0,
            lowpass_hz: None,
            model_freq_error_fraction: 0.0,
            model_damping_error_fraction: 0.0,
            model_gain_error_fraction: 0.0,
            estimate_analog_gain: false,
            initial_gain_std: 0.05,
            initial_offset_std_fraction: 0.1,
            gain_walk_psd_per_s: 0.0,
            offset_walk_psd_rad2_per_s: 0.0,
            initial_angle_error_fraction: 0.0,
            initial_rate_error_fraction: 0.0,
            analog_noise_scale: 1.0,
            estimate_input_bias: false,
            input_bias_walk_psd_v2_per_s: 100.0,
            initial_input_bias_std_fraction: 0.1,
            estimate_hysteresis: false,
            hysteresis_walk_psd_v2_per_s: 0.0,
            initial_hysteresis_std_fraction: 0.05,
        }
    }
}

/// Controller parameters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Control {
    /// PD (section IV-C).
    pub pd: PdParams,
    /// ILC (eq. 20, section IV-C).
    pub ilc: IlcParams,
}

/// PD gains: `u = u_ff + K_p (r − θ̂) + K_d (ṙ − θ̂̇)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdParams {
    /// `K_p` [V/rad]. Default 1200 (paper).
    pub kp_v_per_rad: f64,
    /// `K_d` [V·s/rad]. Default 0.15 (paper).
    pub kd_v_s_per_rad: f64,
    /// Add the nominal-model feedforward to the PD input. Default true.
    pub feedforward: bool,
}

impl Default for PdParams {
    fn default() -> Self {
        Self {
            kp_v_per_rad: 1200.0,
            kd_v_s_per_rad: 0.15,
            feedforward: true,
        }
    }
}

/// ILC parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IlcParams {
    /// Fixed learning gain `G` [V/rad]; when absent, the gain is searched
    /// (section IV-C) on the nominal plant.
    pub gain_v_per_rad: Option<f64>,
    /// The wide grid of the search [V/rad]. Default 1, 3, 10, …, 3000.
    pub search_coarse: Vec<f64>,
    /// The refined search [V/rad]. Default 10, 20, …, 200 (paper).
    pub search_fine: Vec<f64>,
    /// Start ILC from the nominal feedforward instead of zero. Default false
    /// (the paper starts at zero).
    pub start_from_feedforward: bool,
    /// Learn only harmonics `0..=H` of the reference period (a zero-phase
    /// Q-filter on the learning step). Absent (the default): every harmonic
    /// is learned, eq. 20 as printed, which is unstable at every gain on an
    /// axis driven below its resonance (docs/design.md, "ILC stability").
    pub learned_harmonics: Option<u32>,
}

impl Default for IlcParams {
    fn default() -> Self {
        Self {
            gain_v_per_rad: None,
            search_coarse: vec![1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0],
            search_fine: (1..=20).map(|i| 10.0 * f64::from(i)).collect(),
            start_from_feedforward: false,
            learned_harmonics: None,
        }
    }
}

/// Metrics of section IV-A.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Metrics {
    /// Cycles simulated `M`. Default 100 (paper).
    pub cycles: u32,
    /// Last cycles averaged `L`. Default 20 (paper).
    pub averaged_cycles: u32,
    /// Eligible phases move at least this fraction of the peak speed. Default 0.1.
    pub min_speed_fraction: f64,
    /// The two chosen phases differ in rate by at least this fraction of the
    /// peak speed. Default 0.1.
    pub min_separation_fraction: f64,
}

impl Metrics {
    /// The phase-selection rules of section IV-A these keys set.
    pub fn selection(&self) -> twin_estimation::metrics::Selection {
        twin_estimation::metrics::Selection {
            min_speed_fraction: self.min_speed_fraction,
            min_separation_fraction: self.min_separation_fraction,
        }
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            cycles: 100,
            averaged_cycles: 20,
            min_speed_fraction: 0.1,
            min_separation_fraction: 0.1,
        }
    }
}

/// One case (a row group of Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Identifier, e.g. "1" (also the output folder name).
    pub id: String,
    /// Human label.
    pub label: String,
    /// Control law.
    pub control: ControlKind,
    /// Relative error of the true analog gain, unknown to the filter (case 2:
    /// perturbed `C_p`). Default 0.
    #[serde(default)]
    pub analog_gain_error: f64,
}

/// `[stage]`: the six-axis stage and the plant selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageSection {
    /// Which plant the run loop steps. Default `"modal"` (the `[plant]`
    /// axis; the stage is then used only by `twin modes`).
    pub plant: PlantKind,
    /// Geometry and materials. Default `"paper_simulation"`.
    pub preset: StagePreset,
    /// Override of the preset's rx damping ratio (in [0, 1)).
    pub damping_ratio_rx: Option<f64>,
    /// Override of the compliant joints per beam (2..=64).
    pub segments_per_beam: Option<usize>,
    /// Per-leg stiffness multipliers (> 0). Default `[1, 1, 1, 1]`.
    pub leg_stiffness_scale: [f64; 4],
    /// Centre-of-mass offset from the platform centre [m]. Default 0.
    pub com_offset_m: [f64; 3],
    /// In-plane leg misalignments [rad] (|α| < 0.5). Default 0.
    pub leg_misalignment_rad: [f64; 4],
    /// How rapier integrates the stage.
    pub rapier: StageRapier,
    /// Free-decay length of `twin modes` [periods of each mode]. Default 12.
    pub modes_cycles: f64,
}

impl Default for StageSection {
    fn default() -> Self {
        Self {
            plant: PlantKind::Modal,
            preset: StagePreset::PaperSimulation,
            damping_ratio_rx: None,
            segments_per_beam: None,
            leg_stiffness_scale: [1.0; 4],
            com_offset_m: [0.0; 3],
            leg_misalignment_rad: [0.0; 4],
            rapier: StageRapier::default(),
            modes_cycles: 12.0,
        }
    }
}

/// `[stage.rapier]`: rapier settings (defaults of `RapierConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageRapier {
    /// Rapier step [s]. Default 10 µs. With `plant = "rapier"` the fast-clock
    /// tick `T_t = T_s / N` must be a whole number of steps.
    pub step_s: f64,
    /// Solver substeps per step. Default 1.
    pub substeps: usize,
    /// PGS iterations per substep. Default 8.
    pub pgs_iterations: usize,
    /// Compensate the solver's numerical damping. Default true.
    pub compensate_numerical_damping: bool,
}

impl Default for StageRapier {
    fn default() -> Self {
        Self {
            step_s: 10.0e-6,
            substeps: 1,
            pgs_iterations: 8,
            compensate_numerical_damping: true,
        }
    }
}

/// `[coupling]`: sweep one asymmetry knob over stage variants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingSection {
    /// The knob, applied on top of `[stage]`.
    pub knob: CouplingKnob,
    /// Its values (at least one).
    pub values: Vec<f64>,
}

/// `[calibration]`: the one-axis gyro calibration's options beyond
/// `[metrics]` (docs/calibration.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationParams {
    /// Add the threshold-interval rows (`method = "intervals"` and
    /// `"recursive"`, twin-estimation's `interval`) to every threshold
    /// update model's calibration. Default true.
    pub intervals: bool,
    /// Fit the gyro lag `τ` with `K` and `b` instead of taking it as known
    /// (`1/(2π gyro.bandwidth_hz)`, 0 for `inf`). Default false.
    pub fit_lag: bool,
    /// The recursive method's bias random walk [V/√s]. Default 0 (constant
    /// bias: the recursive form of the batch fit).
    pub bias_walk_v_per_sqrt_s: f64,
    /// Extra record lengths [s]: the interval methods are also fitted on the
    /// crossings of the first `record_s` seconds from the first crossing
    /// (each `> 0` and at most the run's `metrics.cycles` drive periods).
    /// With any, `twin run` writes `calibration_record.csv` and
    /// `calibration_record.png` (error against record length). Default none.
    pub record_s: Vec<f64>,
    /// How the gyro is read at the filter's nodes for `two_point` and `wls`.
    /// Default `"sampling_model"`: the derivative of the cubic antiderivative
    /// of an integrating output, or the 4-point cubic of a point output;
    /// `"lagrange4"`: the 4-point cubic through the point values whatever
    /// `gyro.output` (the behaviour before `gyro.output` existed).
    pub node_interpolation: NodeInterpolation,
    /// Ideal thresholds only: the interval rows read their crossings on a
    /// threshold clock running this many ppm fast against the stage's
    /// (period `T_t / (1 + 10⁻⁶ ppm)`, in phase at t = 0), so the drive
    /// period is not a whole number of its ticks and the crossings dither in
    /// sub-tick phase from cycle to cycle; 0: the stage's ticks (the events
    /// the filter sees). Default 0. The filter still takes the stage-tick
    /// events.
    pub threshold_clock_ppm: f64,
}

impl Default for CalibrationParams {
    fn default() -> Self {
        Self {
            intervals: true,
            fit_lag: false,
            bias_walk_v_per_sqrt_s: 0.0,
            record_s: Vec::new(),
            node_interpolation: NodeInterpolation::default(),
            threshold_clock_ppm: 0.0,
        }
    }
}

/// `calibration.node_interpolation`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeInterpolation {
    /// As the gyro's sampling model says.
    #[default]
    SamplingModel,
    /// The 4-point Lagrange cubic through the samples as point values.
    Lagrange4,
}

/// `[fault]`: deliberate defects for testing `twin check` (docs/regression.md,
/// "Injected faults"); hidden from the scene documentation on purpose: a
/// science scene never sets it. Every key defaults to "no fault", and a scene
/// without the section serialises without it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Fault {
    /// The timing-aware threshold update silently runs the perfect one.
    pub timing_aware_as_perfect: bool,
    /// Every RTS smoother gain `J` multiplied by this (1: no fault).
    pub smoother_gain_scale: f64,
    /// Threshold crossings of this direction never reach the filter.
    pub ignored_direction: IgnoredDirection,
    /// The gyro is read between its samples by linear interpolation
    /// instead of the cubic.
    pub gyro_linear_interpolation: bool,
}

impl Default for Fault {
    fn default() -> Self {
        Self {
            timing_aware_as_perfect: false,
            smoother_gain_scale: 1.0,
            ignored_direction: IgnoredDirection::None,
            gyro_linear_interpolation: false,
        }
    }
}

impl Fault {
    /// No fault at all (the section is then not serialised).
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }
}

/// `fault.ignored_direction`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IgnoredDirection {
    /// Both directions reach the filter.
    None,
    /// Rising crossings are dropped.
    Rising,
    /// Falling crossings are dropped.
    Falling,
}

impl IgnoredDirection {
    /// Whether an event of direction `code` (+1 rising, −1 falling) is kept.
    pub fn keeps(self, code: i8) -> bool {
        match self {
            Self::None => true,
            Self::Rising => code <= 0,
            Self::Falling => code >= 0,
        }
    }
}
