//! Peak detection on the capacitance readout → threshold events.
//!
//! The readout samples one electrode array's capacitance once per fast-clock
//! tick, `c(n) = C(θ(n T_t)) + noise`. A pass of the stage through the
//! array's peak angle `θp` makes `c` rise to a maximum and fall again; the
//! maximum's time is the threshold crossing time. It is only known once the
//! signal has fallen, so every event is *late*: it carries the tick of the
//! peak and the (later) tick at which it was detected.
//!
//! # Algorithm (one [`PeakDetector`] per array)
//! 1. Smoothing: a centred moving average of `M` samples (`M` odd,
//!    `D = (M − 1)/2` ticks of delay), `y(n − D) = mean(c(n−M+1..=n))`, of
//!    the capacitance and of the auxiliary signal `s` (below).
//! 2. Hysteresis state machine on `y`: while seeking a peak it tracks the
//!    running maximum `y_max` at tick `n_max`; when `y < y_max − h` the
//!    maximum is declared (detection tick = the current raw tick) and the
//!    detector seeks a valley (running minimum; a rise by `h` re-arms it).
//! 3. Peak time: least-squares quintic `c ≈ Σ_{j≤5} c_j z^j` (`z = τ/P`;
//!    or cubic or quadratic, `fit_degree`) to the *raw* samples at
//!    `τ = n − n_c ∈ [−P, P]`; the vertex is the root of the derivative
//!    nearest 0: for the cubic `3d z² + 2a z + b = 0`,
//!    `z = b/(−a + √(a² − 3bd))` (`= −b/(2a)` for `d = 0`); for the quintic
//!    Newton's method from `−c₁/(2c₂)`. Why the quintic: the capacitance is
//!    an even function `G(e)` of `e = θ − θp`, but `e(τ)` is not linear in
//!    time, so `c(τ)` has odd terms. The `τ³` term (`∝ θ̇ θ̈`) is absorbed by
//!    a cubic; the `τ⁵` term (from the motion's jerk and snap with `G''`,
//!    and from `G⁗` with `θ̈`) is not, and in a least-squares cubic it leaks
//!    into the linear coefficient: a deterministic vertex shift
//!    `∝ (θ̈/θ̇) P⁴`, of opposite sign rising and falling, i.e. of the same
//!    sign in angle, a level bias no averaging removes. On the default sweep
//!    it is 0.166 ticks (7 µrad) at 0.2° with the cubic, 0.006 with the
//!    quintic, whose vertex noise is ≈ 1.6× the cubic's (issue 11:
//!    ≈ +1,700 ppm of interval-calibration bias with the cubic). First with `n_c = n_max`, then re-centred
//!    on the rounded vertex (twice), which removes the bias of an
//!    off-centre window on a non-polynomial peak. Falls back to `n_max` if
//!    the fit has no maximum inside the window. The vertex's standard
//!    deviation is stated with it (`PeakEvent::peak_time_std_ticks`): the
//!    fit's linearised covariance, `σ_τ = P σ̂ √(ψᵀ G⁻¹ ψ) / |c''(z*)|`
//!    (`G` the normal matrix, `ψ = φ'(z*)` the basis' derivative at the
//!    vertex, `σ̂²` the residual variance of the fit: the readout noise as
//!    the samples show it), since a vertex error `δz = −ψᵀδc / c''(z*)`.
//!    The fit waits until the raw
//!    samples up to `n_max + P + 3` are in, so that the window is never cut
//!    short on the falling side (a cut window biases the vertex late): an
//!    event is emitted at the later of the hysteresis fall and that tick.
//! 4. Pass or turnaround. A pass through a symmetric peak and a turnaround
//!    short of it (the stage stops at `θ < θp` and comes back) both give a
//!    maximum that is symmetric in time, and neither reveals the direction:
//!    **one symmetric capacitance cannot tell them apart**. The caller
//!    therefore supplies, every tick, an auxiliary signal `s` that increases
//!    with `θ` across the peak's window: the analog sensor's angle, the
//!    estimator's predicted angle, or the capacitance of a neighbouring
//!    array on a monotone flank (negated if it falls with `θ`). Let
//!    `n_r < n_max` be the last tick on the rising side with `y ≤ y_max − h`
//!    and `n_f` the detection (centre) tick. A pass moves the stage from
//!    `θp − Δθ_h` to `θp + Δθ_h` between them, so `Δs = s(n_f) − s(n_r)` is
//!    `≈ ±2 Δθ_h · ds/dθ`; a turnaround brings it back, `Δs ≈ 0`. A maximum
//!    with `|Δs| < min_aux_change` is rejected as a turnaround, otherwise its
//!    direction is `sign(Δs)` ([`Direction::Rising`] = `θ` increasing).
//!
//! Two real crossings closer together than the hysteresis window (the
//! stage passes `θp`, turns round before the signal has fallen by `h` and
//! passes back) merge into one maximum with `Δs ≈ 0` and are dropped as a
//! turnaround: such a pair cannot be resolved from the capacitance.
//!
//! The tick sequence must be consecutive; a gap or a non-finite sample
//! clears the history (the detector re-arms from scratch).

use std::collections::VecDeque;

use crate::threshold::Direction;
use crate::{Result, SensorError};

/// Tuning of a [`PeakDetector`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakDetectorConfig {
    /// Moving-average length `M` \[ticks\] (odd, `≥ 1`). Default 9: cuts
    /// the noise seen by the hysteresis by 3 for a 4-tick delay.
    pub smoothing_ticks: usize,
    /// Hysteresis `h` \[F\] (finite, `> 0`): drop below the running maximum
    /// that declares a peak. Must exceed the smoothed noise by a wide margin
    /// (`≳ 8 σ/√M`) and stay well below the modulation depth. Default
    /// 3.4 fF ≈ 1.8 % of the default array's modulation (190 fF), reached
    /// ≈ 0.1° past the peak.
    pub hysteresis_f: f64,
    /// Half-width `P` of the quadratic fit window \[ticks\] (`≥ 1`). Choose
    /// it so that `±P` ticks stay inside the rounded top (≈ ±0.15° for the
    /// default array). Larger `P` averages more noise (vertex noise
    /// `∝ P^{−5/2}`) but lets the higher-order asymmetry from the stage's
    /// acceleration in. Default 60: ±0.15° at the paper-like 44 rad/s
    /// (timing table in the crate's `peak_timing` example).
    pub fit_half_width_ticks: usize,
    /// Degree of the least-squares polynomial, 2, 3 or 5. Default 5: the
    /// stage's acceleration makes `c(t)` asymmetric about the peak even
    /// though `C(θ)` is symmetric, and a parabola's vertex then moves by
    /// `∝ P²` (2.4 ticks for the default sweep); the cubic term absorbs
    /// that asymmetry at ≈ 2.5× the noise of the parabola's vertex, but
    /// leaves the `τ⁵` part (0.17 ticks, a level bias: module docs, step
    /// 3), which the quintic absorbs at ≈ 1.6× the cubic's noise.
    pub fit_degree: usize,
    /// Smallest `|Δs|` of the auxiliary signal between the two flanks that
    /// counts as a pass (units of `s`; finite, `> 0`). Default
    /// 0.05° = 8.7e-4 (for `s` an angle in rad: a pass moves it by
    /// `2 Δθ_h ≈ 0.2°`).
    pub min_aux_change: f64,
    /// Most filtered samples kept for one peak (`≥ 2P + M`); a rising flank
    /// longer than this loses its oldest samples. Default 65 536.
    pub history_capacity_ticks: usize,
}

impl Default for PeakDetectorConfig {
    fn default() -> Self {
        Self {
            smoothing_ticks: 9,
            hysteresis_f: 3.4e-15,
            fit_half_width_ticks: 60,
            fit_degree: 5,
            min_aux_change: 0.05_f64.to_radians(),
            history_capacity_ticks: 1 << 16,
        }
    }
}

impl PeakDetectorConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SensorError::InvalidCount`] / [`SensorError::InvalidParameter`]
    /// naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.smoothing_ticks == 0 || self.smoothing_ticks.is_multiple_of(2) {
            return Err(SensorError::InvalidCount {
                name: "smoothing_ticks",
                value: self.smoothing_ticks,
                requirement: "odd and >= 1",
            });
        }
        if self.fit_half_width_ticks == 0 {
            return Err(SensorError::InvalidCount {
                name: "fit_half_width_ticks",
                value: 0,
                requirement: ">= 1",
            });
        }
        if !matches!(self.fit_degree, 2 | 3 | 5) {
            return Err(SensorError::InvalidCount {
                name: "fit_degree",
                value: self.fit_degree,
                requirement: "2, 3 or 5",
            });
        }
        let need = 2 * self.fit_half_width_ticks + self.smoothing_ticks;
        if self.history_capacity_ticks < need {
            return Err(SensorError::InvalidCount {
                name: "history_capacity_ticks",
                value: self.history_capacity_ticks,
                requirement: ">= 2 fit_half_width_ticks + smoothing_ticks",
            });
        }
        for (name, value) in [
            ("hysteresis_f", self.hysteresis_f),
            ("min_aux_change", self.min_aux_change),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SensorError::InvalidParameter {
                    name,
                    value,
                    requirement: "finite and > 0",
                });
            }
        }
        Ok(())
    }
}

/// One accepted pass through an array's peak: a (late) threshold event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakEvent {
    /// Fast-clock tick nearest to the estimated peak time.
    pub peak_tick: u64,
    /// Estimated peak time \[ticks\] (sub-tick, from the quadratic fit).
    pub peak_time_ticks: f64,
    /// Its standard deviation from the fit \[ticks\] (module docs, step 3);
    /// `P/√3` (a vertex anywhere in the window) when the fit fell back to
    /// the sampled maximum.
    pub peak_time_std_ticks: f64,
    /// Raw tick at which the event is emitted (`> peak_tick`): the later of
    /// the tick at which `y` fell by `h` and the tick at which the fit
    /// window `n_max + P + 3` is complete.
    pub detected_tick: u64,
    /// Sensor (array) index given to [`PeakDetector::new`].
    pub sensor: usize,
    /// The array's peak angle `θp` \[rad\]: the threshold level.
    pub level_rad: f64,
    /// Direction of motion through the peak, from the auxiliary signal.
    pub direction: Direction,
    /// Fitted peak capacitance \[F\] (varies with gap and tilt; a monitor,
    /// not a level).
    pub peak_capacitance_f: f64,
}

/// Why a maximum produced no event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RejectReason {
    /// `|Δs| < min_aux_change`: the stage came back (module docs).
    Turnaround {
        /// The auxiliary signal's change between the flanks.
        aux_change: f64,
    },
    /// No sample on the rising side below `y_max − h` is in the history
    /// (the detector started, or was reset, near the peak).
    NoRisingFlank,
}

/// What a declared maximum turned into.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PeakOutcome {
    /// A pass: a threshold event.
    Event(PeakEvent),
    /// A maximum that is not a crossing.
    Rejected {
        /// Tick of the smoothed maximum.
        max_tick: u64,
        /// Raw tick at which it was declared.
        detected_tick: u64,
        /// Sensor index.
        sensor: usize,
        /// Why.
        reason: RejectReason,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    tick: u64,
    c: f64,
    s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    SeekPeak { max: f64, tick: u64 },
    SeekValley { min: f64 },
}

/// Peak detector for one electrode array (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PeakDetector {
    sensor: usize,
    level_rad: f64,
    config: PeakDetectorConfig,
    /// Raw samples (for the moving average and the fit).
    raw: VecDeque<Sample>,
    /// Smoothed samples, tick = centre tick.
    smooth: VecDeque<Sample>,
    mode: Option<Mode>,
    /// An accepted pass waiting for the right half of its fit window.
    pending: Option<Pending>,
}

/// Extra raw ticks beyond `P` kept after a peak so that the re-centred fit
/// window is still complete.
const RECENTRE_MARGIN_TICKS: u64 = 3;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    max: f64,
    max_tick: u64,
    direction: Direction,
}

impl PeakDetector {
    /// A detector for array `sensor` whose peak angle is `level_rad`.
    ///
    /// # Errors
    /// [`PeakDetectorConfig::validate`]; [`SensorError::NonFiniteLevel`].
    pub fn new(sensor: usize, level_rad: f64, config: PeakDetectorConfig) -> Result<Self> {
        config.validate()?;
        if !level_rad.is_finite() {
            return Err(SensorError::NonFiniteLevel {
                index: sensor,
                level_rad,
            });
        }
        Ok(Self {
            sensor,
            level_rad,
            config,
            raw: VecDeque::new(),
            smooth: VecDeque::new(),
            mode: None,
            pending: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PeakDetectorConfig {
        &self.config
    }

    /// Forgets all history (and a pass still waiting for its fit window);
    /// the next samples re-arm the detector.
    pub fn reset(&mut self) {
        self.raw.clear();
        self.smooth.clear();
        self.mode = None;
        self.pending = None;
    }

    /// Observes the capacitance sample `capacitance_f` \[F\] and the
    /// auxiliary signal `aux` (increasing with `θ`, module docs) at tick
    /// `tick`, and appends what a declared maximum turned into to `out`
    /// (usually at most one outcome per call; two if a pass still waiting
    /// for its fit window is flushed by the next maximum).
    pub fn observe(&mut self, tick: u64, capacitance_f: f64, aux: f64, out: &mut Vec<PeakOutcome>) {
        if !(capacitance_f.is_finite() && aux.is_finite()) {
            self.reset();
            return;
        }
        if self
            .raw
            .back()
            .is_some_and(|last| last.tick.checked_add(1) != Some(tick))
        {
            self.reset();
        }
        self.raw.push_back(Sample {
            tick,
            c: capacitance_f,
            s: aux,
        });
        if let Some(p) = self
            .pending
            .filter(|p| tick >= self.fit_complete_tick(p.max_tick))
        {
            self.pending = None;
            out.push(self.emit(p, tick));
        }
        let m = self.config.smoothing_ticks;
        if self.raw.len() < m {
            return;
        }
        let window = self.raw.iter().rev().take(m);
        let (sum_c, sum_s) = window.fold((0.0, 0.0), |(a, b), x| (a + x.c, b + x.s));
        let y = Sample {
            tick: tick - (m as u64 - 1) / 2,
            c: sum_c / m as f64,
            s: sum_s / m as f64,
        };
        self.smooth.push_back(y);
        self.trim_to_capacity();
        match self.mode {
            None => self.mode = Some(Mode::SeekValley { min: y.c }),
            Some(Mode::SeekValley { min }) => {
                if y.c < min {
                    self.mode = Some(Mode::SeekValley { min: y.c });
                    self.drop_before(y.tick);
                } else if y.c > min + self.config.hysteresis_f {
                    self.mode = Some(Mode::SeekPeak {
                        max: y.c,
                        tick: y.tick,
                    });
                }
            }
            Some(Mode::SeekPeak {
                max,
                tick: max_tick,
            }) => {
                if y.c > max {
                    self.mode = Some(Mode::SeekPeak {
                        max: y.c,
                        tick: y.tick,
                    });
                } else if y.c < max - self.config.hysteresis_f {
                    if let Some(p) = self.pending.take() {
                        out.push(self.emit(p, tick));
                    }
                    match self.classify(max, max_tick, y, tick) {
                        Ok(p) if tick >= self.fit_complete_tick(p.max_tick) => {
                            out.push(self.emit(p, tick))
                        }
                        Ok(p) => self.pending = Some(p),
                        Err(rejection) => out.push(rejection),
                    }
                    self.mode = Some(Mode::SeekValley { min: y.c });
                    self.drop_before(y.tick);
                }
            }
        }
    }

    /// Classifies the maximum `(max, max_tick)` declared at raw tick
    /// `detected_tick`, smoothed sample `fall` on the falling flank: a
    /// rejection, or a pass whose fit waits for its window ([`Pending`]).
    fn classify(
        &self,
        max: f64,
        max_tick: u64,
        fall: Sample,
        detected_tick: u64,
    ) -> std::result::Result<Pending, PeakOutcome> {
        let level = max - self.config.hysteresis_f;
        let rise = self
            .smooth
            .iter()
            .rev()
            .filter(|x| x.tick < max_tick)
            .find(|x| x.c <= level);
        let rejected = |reason| PeakOutcome::Rejected {
            max_tick,
            detected_tick,
            sensor: self.sensor,
            reason,
        };
        let Some(rise) = rise else {
            return Err(rejected(RejectReason::NoRisingFlank));
        };
        let aux_change = fall.s - rise.s;
        if aux_change.is_nan() || aux_change.abs() < self.config.min_aux_change {
            return Err(rejected(RejectReason::Turnaround { aux_change }));
        }
        Ok(Pending {
            max,
            max_tick,
            direction: if aux_change > 0.0 {
                Direction::Rising
            } else {
                Direction::Falling
            },
        })
    }

    /// Fits and emits the pending pass at raw tick `tick`.
    fn emit(&self, pending: Pending, tick: u64) -> PeakOutcome {
        let (peak_time_ticks, peak_capacitance_f, peak_time_std_ticks) =
            self.fit_vertex(pending.max_tick, pending.max);
        PeakOutcome::Event(PeakEvent {
            peak_tick: peak_time_ticks.round().max(0.0) as u64,
            peak_time_ticks,
            peak_time_std_ticks,
            detected_tick: tick,
            sensor: self.sensor,
            level_rad: self.level_rad,
            direction: pending.direction,
            peak_capacitance_f,
        })
    }

    /// Last raw tick the fit of a peak at `max_tick` needs: `P` plus a
    /// margin of [`RECENTRE_MARGIN_TICKS`] for re-centring.
    fn fit_complete_tick(&self, max_tick: u64) -> u64 {
        max_tick + self.config.fit_half_width_ticks as u64 + RECENTRE_MARGIN_TICKS
    }

    /// Vertex of the least-squares quadratic through the raw samples within
    /// `±P` of the centre, re-centred twice; `(time [ticks], value [F],
    /// time std [ticks])`.
    fn fit_vertex(&self, max_tick: u64, max: f64) -> (f64, f64, f64) {
        let p = self.config.fit_half_width_ticks as i64;
        let mut centre = max_tick as i64;
        let mut best = (max_tick as f64, max, p as f64 / 3f64.sqrt());
        for _ in 0..3 {
            let Some((offset, value, std)) = self.quadratic_vertex(centre, p) else {
                break;
            };
            best = (centre as f64 + offset, value, std);
            let next = best.0.round() as i64;
            if next == centre {
                break;
            }
            centre = next;
        }
        best
    }

    /// The least-squares normal equations `(Σ φφᵀ, Σ φ c/s)` of the raw
    /// samples at `τ = n − centre ∈ [−p, p]` for the basis `φ(z)`, `z = τ/p`
    /// (O(1) entries), with `c` scaled by the first sample's `s`; also `s`
    /// and the number of samples. `None` if the window holds no sample.
    fn normal_equations<const D: usize>(
        &self,
        centre: i64,
        p: i64,
        basis: impl Fn(f64) -> nalgebra::SVector<f64, D>,
    ) -> Option<(
        nalgebra::SMatrix<f64, D, D>,
        nalgebra::SVector<f64, D>,
        f64,
        usize,
    )> {
        let mut g = nalgebra::SMatrix::<f64, D, D>::zeros();
        let mut t = nalgebra::SVector::<f64, D>::zeros();
        let mut scale = None;
        let mut count = 0_usize;
        let pf = p as f64;
        for x in &self.raw {
            let tau = x.tick as i64 - centre;
            if tau.abs() > p {
                continue;
            }
            let sc = *scale.get_or_insert(x.c.abs().max(f64::MIN_POSITIVE));
            let phi = basis(tau as f64 / pf);
            g += phi * phi.transpose();
            t += phi * (x.c / sc);
            count += 1;
        }
        Some((g, t, scale?, count))
    }

    /// The vertex's standard deviation [ticks] (module docs, step 3) of a
    /// fit of `coef` (normal matrix `g`, `dof` residual degrees of freedom)
    /// to the raw samples around `centre` scaled by `sc`: `psi` the basis'
    /// derivative at the vertex `z`, `curve` the fit's second derivative there.
    fn vertex_std<const D: usize>(
        &self,
        (centre, p, sc): (i64, i64, f64),
        basis: impl Fn(f64) -> nalgebra::SVector<f64, D>,
        (g, coef, dof): (
            &nalgebra::SMatrix<f64, D, D>,
            &nalgebra::SVector<f64, D>,
            usize,
        ),
        psi: &nalgebra::SVector<f64, D>,
        curve: f64,
    ) -> f64 {
        let pf = p as f64;
        let rss: f64 = self
            .raw
            .iter()
            .filter(|x| (x.tick as i64 - centre).abs() <= p)
            .map(|x| {
                let z = (x.tick as i64 - centre) as f64 / pf;
                (x.c / sc - basis(z).dot(coef)).powi(2)
            })
            .sum();
        let var = rss / dof.max(1) as f64;
        let q = g
            .cholesky()
            .map_or(f64::INFINITY, |ch| psi.dot(&ch.solve(psi)));
        pf * (var * q).sqrt() / curve.abs()
    }

    /// Least-squares polynomial (degree 2 or 3; 5 in [`Self::quintic_vertex`]) around `centre` over `±p`
    /// ticks of raw samples; `(vertex offset [ticks], vertex value [F],
    /// vertex std [ticks])` if it has a maximum inside the window, else `None`.
    fn quadratic_vertex(&self, centre: i64, p: i64) -> Option<(f64, f64, f64)> {
        if self.config.fit_degree == 5 {
            return self.quintic_vertex(centre, p);
        }
        let cubic = self.config.fit_degree == 3;
        let pf = p as f64;
        let basis =
            |z: f64| nalgebra::Vector4::new(1.0, z, z * z, if cubic { z * z * z } else { 0.0 });
        let (mut g, t, sc, count) = self.normal_equations(centre, p, basis)?;
        if count < 3 + usize::from(cubic) {
            return None;
        }
        if !cubic {
            g[(3, 3)] = 1.0;
        }
        let coef = g.lu().solve(&t)?;
        let (k, b, a, d) = (coef[0], coef[1], coef[2], coef[3]);
        // Stationary point of k + b z + a z² + d z³ nearest z = 0 that is a
        // maximum: 3d z² + 2a z + b = 0, stable root form.
        let disc = a * a - 3.0 * d * b;
        if a.is_nan() || a >= 0.0 || disc.is_nan() || disc < 0.0 {
            return None;
        }
        let z = b / (-a + disc.sqrt());
        if z.is_nan() || z.abs() > 1.0 || 2.0 * a + 6.0 * d * z >= 0.0 {
            return None;
        }
        let psi = nalgebra::Vector4::new(0.0, 1.0, 2.0 * z, if cubic { 3.0 * z * z } else { 0.0 });
        let dof = count - 3 - usize::from(cubic);
        let std = self.vertex_std(
            (centre, p, sc),
            basis,
            (&g, &coef, dof),
            &psi,
            2.0 * a + 6.0 * d * z,
        );
        Some((z * pf, sc * (k + z * (b + z * (a + z * d))), std))
    }

    /// As [`Self::quadratic_vertex`], for the quintic (module docs, step 3):
    /// the derivative's root nearest 0 by Newton's method from the
    /// parabola's vertex `−c₁/(2c₂)`; `None` unless it is a maximum inside
    /// the window.
    fn quintic_vertex(&self, centre: i64, p: i64) -> Option<(f64, f64, f64)> {
        let pf = p as f64;
        let basis = |z: f64| {
            let z2 = z * z;
            nalgebra::SVector::<f64, 6>::from([1.0, z, z2, z2 * z, z2 * z2, z2 * z2 * z])
        };
        let (g, t, sc, count) = self.normal_equations(centre, p, basis)?;
        if count < 6 {
            return None;
        }
        let c = g.lu().solve(&t)?;
        if c[2].is_nan() || c[2] >= 0.0 {
            return None;
        }
        let value = |z: f64| c[0] + z * (c[1] + z * (c[2] + z * (c[3] + z * (c[4] + z * c[5]))));
        let slope =
            |z: f64| c[1] + z * (2.0 * c[2] + z * (3.0 * c[3] + z * (4.0 * c[4] + z * 5.0 * c[5])));
        let curve = |z: f64| 2.0 * c[2] + z * (6.0 * c[3] + z * (12.0 * c[4] + z * 20.0 * c[5]));
        let mut z = -c[1] / (2.0 * c[2]);
        for _ in 0..6 {
            let k = curve(z);
            if k.is_nan() || k >= 0.0 {
                return None;
            }
            z -= slope(z) / k;
        }
        if !z.is_finite() || z.abs() > 1.0 || curve(z) >= 0.0 {
            return None;
        }
        let z2 = z * z;
        let psi = nalgebra::SVector::<f64, 6>::from([
            0.0,
            1.0,
            2.0 * z,
            3.0 * z2,
            4.0 * z2 * z,
            5.0 * z2 * z2,
        ]);
        let std = self.vertex_std((centre, p, sc), basis, (&g, &c, count - 6), &psi, curve(z));
        Some((z * pf, sc * value(z), std))
    }

    /// Drops history before `tick` (keeping `P` raw samples before it for
    /// the fit window).
    fn drop_before(&mut self, tick: u64) {
        while self.smooth.front().is_some_and(|x| x.tick < tick) {
            self.smooth.pop_front();
        }
        let oldest = self.pending.map_or(tick, |p| p.max_tick.min(tick));
        let keep_from =
            oldest.saturating_sub(self.config.fit_half_width_ticks as u64 + RECENTRE_MARGIN_TICKS);
        let m = self.config.smoothing_ticks;
        while self.raw.len() > m && self.raw.front().is_some_and(|x| x.tick < keep_from) {
            self.raw.pop_front();
        }
    }

    fn trim_to_capacity(&mut self) {
        let cap = self.config.history_capacity_ticks;
        while self.smooth.len() > cap {
            self.smooth.pop_front();
        }
        while self.raw.len() > cap + self.config.smoothing_ticks {
            self.raw.pop_front();
        }
    }
}
