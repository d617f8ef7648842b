//! Capacitive threshold sensing in the run loop: one symmetric electrode
//! array per threshold level (its capacitance peaks at the level), read on
//! the fast clock with noise, and a peak detector per array that emits late
//! events.
//!
//! The clean capacitance `C(θ)` at the nominal pose is tabulated once per
//! scene on a grid of 1 µrad over the motion range (plus a margin) and
//! interpolated linearly: the curve is smooth on the scale of the grid (its
//! corner is rounded over ~gap/r ≈ 5 mrad), so the table error is far below
//! the readout noise. Tilt and gap changes are not simulated here (the
//! electrode tests show they do not move the peak).

use std::sync::Arc;

use rand::Rng;
use rand_distr::StandardNormal;
use twin_estimation::ThresholdEvent;
use twin_sensors::{
    ElectrodeArray, Fate, PeakDetector, PeakDetectorConfig, PeakOutcome, PulseFaults, SensorError,
};

use crate::scene::Scene;

/// Why the capacitive thresholds of a scene could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum CapacitiveError {
    /// The electrode array of a level is invalid.
    #[error("electrode array of the level {level_rad} rad: {source}")]
    Array {
        /// The threshold level [rad].
        level_rad: f64,
        /// Cause.
        source: SensorError,
    },
    /// The capacitance could not be evaluated while tabulating.
    #[error("tabulating the capacitance: {source}")]
    Table {
        /// Cause.
        source: SensorError,
    },
    /// The fault rates are invalid.
    #[error("fault injection: {source}")]
    Faults {
        /// Cause.
        source: SensorError,
    },
    /// A peak detector could not be built.
    #[error("peak detector of the level {level_rad} rad: {source}")]
    Detector {
        /// The threshold level [rad].
        level_rad: f64,
        /// Cause.
        source: SensorError,
    },
}

/// Grid step of the tabulated capacitance curve [rad].
const TABLE_STEP_RAD: f64 = 1e-6;

/// `C(θ)` of one array on a uniform grid.
#[derive(Debug, Clone)]
pub struct CapacitanceTable {
    start_rad: f64,
    values_f: Vec<f64>,
    /// `C(θp) − C(θp + w)` [F].
    pub modulation_f: f64,
}

impl CapacitanceTable {
    fn new(array: &ElectrodeArray, lo_rad: f64, hi_rad: f64) -> Result<Self, CapacitiveError> {
        let table = |source| CapacitiveError::Table { source };
        let n = ((hi_rad - lo_rad) / TABLE_STEP_RAD).ceil() as usize + 2;
        let values_f = (0..n)
            .map(|i| array.capacitance_f(&array.nominal_pose(lo_rad + i as f64 * TABLE_STEP_RAD)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(table)?;
        let c = |a: f64| array.capacitance_f(&array.nominal_pose(a)).map_err(table);
        let modulation_f =
            c(array.peak_angle_rad)? - c(array.peak_angle_rad + array.sector_width_rad)?;
        Ok(Self {
            start_rad: lo_rad,
            values_f,
            modulation_f,
        })
    }

    /// `C(θ)` [F], clamped to the table's ends outside it.
    #[inline]
    pub fn at(&self, angle_rad: f64) -> f64 {
        let x = ((angle_rad - self.start_rad) / TABLE_STEP_RAD).max(0.0);
        let i = (x as usize).min(self.values_f.len() - 2);
        let f = (x - i as f64).min(1.0);
        self.values_f[i] + f * (self.values_f[i + 1] - self.values_f[i])
    }
}

/// The electrode arrays of a scene: one per threshold level, its peak at
/// the level, geometry from `[thresholds.capacitive]`.
///
/// # Errors
/// [`CapacitiveError::Array`] for an invalid array.
pub fn arrays(s: &Scene) -> Result<Vec<ElectrodeArray>, CapacitiveError> {
    let c = &s.thresholds.capacitive;
    s.thresholds
        .levels_rad
        .iter()
        .map(|&level| {
            let array = ElectrodeArray {
                sector_count: c.sector_count as usize,
                sector_width_rad: c.sector_width_rad,
                inner_radius_m: c.inner_radius_m,
                outer_radius_m: c.outer_radius_m,
                gap_m: c.gap_m,
                peak_angle_rad: level,
                ..ElectrodeArray::default()
            };
            array.validate().map_err(|source| CapacitiveError::Array {
                level_rad: level,
                source,
            })?;
            Ok(array)
        })
        .collect()
}

/// The angles the tables cover: the reference range plus a quarter of it on
/// each side [rad].
pub fn angle_range(s: &Scene) -> (f64, f64) {
    let margin = 0.25 * (s.reference.max_rad - s.reference.min_rad);
    (s.reference.min_rad - margin, s.reference.max_rad + margin)
}

/// Per-scene tables of every array (shared by all runs).
#[derive(Debug, Clone)]
pub struct CapacitiveSetup {
    /// One table per threshold level.
    pub tables: Vec<CapacitanceTable>,
}

impl CapacitiveSetup {
    /// Tabulate the arrays of a scene (one per level, peak at the level).
    ///
    /// # Errors
    /// [`CapacitiveError`] for an invalid array or a failed evaluation.
    pub fn new(s: &Scene) -> Result<Arc<Self>, CapacitiveError> {
        let (lo, hi) = angle_range(s);
        let tables = arrays(s)?
            .iter()
            .map(|array| CapacitanceTable::new(array, lo, hi))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Arc::new(Self { tables }))
    }
}

/// The noisy capacitance readout of every array over a window of
/// consecutive ticks (kept for recording only).
#[derive(Debug, Clone, PartialEq)]
pub struct CapacitanceReadout {
    /// Tick of the first value.
    pub first_tick: u64,
    /// Per array (threshold level), one readout per tick from `first_tick` [F].
    pub values_f: Vec<Vec<f64>>,
    /// Window ticks past the cap that were not kept.
    pub dropped: u64,
}

/// Which ticks to keep.
#[derive(Debug)]
struct ReadoutWindow {
    from_tick: u64,
    to_tick: u64,
    max_samples: usize,
    readout: CapacitanceReadout,
}

/// The readout and detectors of one run.
#[derive(Debug)]
pub struct CapacitiveThresholds {
    setup: Arc<CapacitiveSetup>,
    detectors: Vec<PeakDetector>,
    noise_std_f: Vec<f64>,
    outcomes: Vec<PeakOutcome>,
    /// Maxima rejected as turnarounds (or without a rising flank).
    pub rejected: u64,
    /// Events emitted (with fault injection: the delivered ones, doubles
    /// and spurious pulses included).
    pub emitted: u64,
    window: Option<ReadoutWindow>,
    /// The pulse faults and the level of each array (for spurious pulses).
    faults: PulseFaults,
    levels_rad: Vec<f64>,
    /// Pulses dropped, doubled and spurious pulses fired.
    pub faults_injected: [u64; 3],
    /// `(tick, sensor, peak-time std [ticks])` of every detected event, in
    /// emission order: the vertex fit's stated timing noise
    /// (`PeakEvent::peak_time_std_ticks`), for the interval calibration.
    pub time_std_ticks: Vec<(u64, u32, f64)>,
}

impl CapacitiveThresholds {
    /// Detectors for the levels of `s`, noise from the readout SNR; the
    /// hysteresis grows with the noise (`h = max(h₀, 8σ/√M)`: a false peak of
    /// smoothed Gaussian noise needs an 8σ excursion).
    ///
    /// # Errors
    /// [`CapacitiveError::Detector`] for a detector that cannot be built.
    pub fn new(s: &Scene, setup: Arc<CapacitiveSetup>) -> Result<Self, CapacitiveError> {
        let base = PeakDetectorConfig::default();
        let mut detectors = Vec::new();
        let mut noise_std_f = Vec::new();
        for (i, (&level, t)) in s
            .thresholds
            .levels_rad
            .iter()
            .zip(&setup.tables)
            .enumerate()
        {
            let sigma = t.modulation_f / s.thresholds.capacitive.readout_snr;
            let cfg = PeakDetectorConfig {
                fit_degree: s.thresholds.capacitive.peak_fit_degree as usize,
                hysteresis_f: base
                    .hysteresis_f
                    .max(8.0 * sigma / (base.smoothing_ticks as f64).sqrt()),
                ..base
            };
            detectors.push(PeakDetector::new(i, level, cfg).map_err(|source| {
                CapacitiveError::Detector {
                    level_rad: level,
                    source,
                }
            })?);
            noise_std_f.push(sigma);
        }
        let c = &s.thresholds.capacitive;
        let faults = PulseFaults::new(
            c.fault_drop_fraction,
            c.fault_double_fraction,
            c.fault_spurious_per_s * s.timing.tick_s(),
        )
        .map_err(|source| CapacitiveError::Faults { source })?;
        Ok(Self {
            setup,
            detectors,
            noise_std_f,
            outcomes: Vec::new(),
            rejected: 0,
            emitted: 0,
            window: None,
            faults,
            levels_rad: s.thresholds.levels_rad.clone(),
            faults_injected: [0; 3],
            time_std_ticks: Vec::new(),
        })
    }

    /// Keep the readout of the ticks `from_tick..to_tick`, at most
    /// `max_samples` per array (the first ones; the rest are counted in
    /// [`CapacitanceReadout::dropped`]), for [`take_readout`](Self::take_readout).
    pub fn keep_readout(&mut self, from_tick: u64, to_tick: u64, max_samples: usize) {
        let n = self.detectors.len();
        let len = usize::try_from(to_tick.saturating_sub(from_tick))
            .unwrap_or(usize::MAX)
            .min(max_samples);
        self.window = Some(ReadoutWindow {
            from_tick,
            to_tick,
            max_samples,
            readout: CapacitanceReadout {
                first_tick: from_tick,
                values_f: (0..n).map(|_| Vec::with_capacity(len)).collect(),
                dropped: 0,
            },
        });
    }

    /// The readout kept since [`keep_readout`](Self::keep_readout).
    pub fn take_readout(&mut self) -> Option<CapacitanceReadout> {
        self.window.take().map(|w| w.readout)
    }

    /// Read every array at `tick` (true angle `angle_rad`; `aux_rad`, an angle
    /// estimate, tells passes from turnarounds and gives the direction) and
    /// append the events detected now. An event's tick is the first tick at
    /// or after the estimated peak time (the convention of eq. 6). The pulse
    /// faults draw from `fault_rng` (nothing when they are off).
    pub fn observe<R: Rng + ?Sized>(
        &mut self,
        tick: u64,
        angle_rad: f64,
        aux_rad: f64,
        rng: &mut R,
        fault_rng: &mut R,
        out: &mut Vec<ThresholdEvent>,
    ) {
        self.observe_arrays(tick, angle_rad, aux_rad, rng, fault_rng, out);
        if self.faults.spurious(fault_rng) {
            let sensor = fault_rng.random_range(0..self.levels_rad.len().max(1));
            let rising = fault_rng.random_bool(0.5);
            if let Some(&level) = self.levels_rad.get(sensor) {
                self.faults_injected[2] += 1;
                self.emitted += 1;
                out.push(ThresholdEvent {
                    tick: tick.max(1),
                    sensor: sensor as u32,
                    level,
                    direction: if rising { 1 } else { -1 },
                });
            }
        }
    }

    fn observe_arrays<R: Rng + ?Sized>(
        &mut self,
        tick: u64,
        angle_rad: f64,
        aux_rad: f64,
        rng: &mut R,
        fault_rng: &mut R,
        out: &mut Vec<ThresholdEvent>,
    ) {
        for (i, det) in self.detectors.iter_mut().enumerate() {
            let xi: f64 = rng.sample(StandardNormal);
            let c = self.setup.tables[i].at(angle_rad) + self.noise_std_f[i] * xi;
            if let Some(w) = self.window.as_mut()
                && tick >= w.from_tick
                && tick < w.to_tick
            {
                let v = &mut w.readout.values_f[i];
                if v.len() < w.max_samples {
                    v.push(c);
                } else if i == 0 {
                    w.readout.dropped += 1;
                }
            }
            self.outcomes.clear();
            det.observe(tick, c, aux_rad, &mut self.outcomes);
            for o in &self.outcomes {
                match o {
                    PeakOutcome::Event(e) => {
                        let event = ThresholdEvent {
                            tick: (e.peak_time_ticks.ceil().max(1.0) as u64).min(tick),
                            sensor: e.sensor as u32,
                            level: e.level_rad,
                            direction: e.direction.code(),
                        };
                        self.time_std_ticks
                            .push((event.tick, event.sensor, e.peak_time_std_ticks));
                        let copies = match self.faults.fate(fault_rng) {
                            Fate::Keep => 1,
                            Fate::Drop => {
                                self.faults_injected[0] += 1;
                                0
                            }
                            Fate::Double => {
                                self.faults_injected[1] += 1;
                                2
                            }
                        };
                        for _ in 0..copies {
                            self.emitted += 1;
                            out.push(event);
                        }
                    }
                    PeakOutcome::Rejected { .. } => self.rejected += 1,
                }
            }
        }
    }
}
