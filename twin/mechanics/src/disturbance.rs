//! Input disturbances of the piezo actuator: hysteresis as a
//! direction-dependent offset (paper eq. 2) and a multi-tone periodic
//! disturbance.

use rand::{Rng, RngCore};

use crate::{MechanicsError, Result, require_finite, require_non_negative, require_positive};

/// Actuator hysteresis modelled as a direction-dependent input offset,
/// paper eq. 2:
///
/// ```text
/// u(k) = u_nom(k) + sign(u̇_nom(k)) · δu
/// ```
///
/// The sign of the derivative is taken from the change of `u_nom` since the
/// previous call to [`Hysteresis::apply`]. If `u_nom` did not change, the
/// previous sign is kept. The sign starts at 0 (no offset) and the very
/// first call has no previous value, so it only records `u_nom` and applies
/// no offset. Call it once per *control update*, not once per fast tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Hysteresis {
    /// Offset magnitude `δu` \[V\] (finite, `>= 0`).
    offset_v: f64,
    /// Previous nominal input \[V\], `None` before the first call.
    previous_v: Option<f64>,
    /// Current derivative sign: −1, 0 or +1.
    sign: f64,
}

impl Hysteresis {
    /// Creates a hysteresis model with offset `offset_v` = δu \[V\] (eq. 2).
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] unless `offset_v` is finite and `>= 0`.
    pub fn new(offset_v: f64) -> Result<Self> {
        require_non_negative("offset_v", offset_v)?;
        Ok(Self {
            offset_v,
            previous_v: None,
            sign: 0.0,
        })
    }

    /// Offset magnitude δu \[V\].
    pub fn offset_v(&self) -> f64 {
        self.offset_v
    }

    /// Current sign of `u̇_nom` used by eq. 2: −1, 0 or +1.
    pub fn sign(&self) -> f64 {
        self.sign
    }

    /// Applies eq. 2 to the nominal input `u_nom_v` \[V\] and returns the
    /// actual input \[V\]. A non-finite `u_nom_v` is returned unchanged and
    /// does not alter the internal state.
    pub fn apply(&mut self, u_nom_v: f64) -> f64 {
        if !u_nom_v.is_finite() {
            return u_nom_v;
        }
        if let Some(prev) = self.previous_v {
            if u_nom_v > prev {
                self.sign = 1.0;
            } else if u_nom_v < prev {
                self.sign = -1.0;
            }
        }
        self.previous_v = Some(u_nom_v);
        u_nom_v + self.sign * self.offset_v
    }

    /// Forgets the input history: sign 0, no previous input.
    pub fn reset(&mut self) {
        self.previous_v = None;
        self.sign = 0.0;
    }
}

/// One sinusoidal component `a · sin(2π f t + φ)` of a periodic disturbance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tone {
    /// Frequency `f` \[Hz\] (finite, `> 0`).
    pub freq_hz: f64,
    /// Amplitude `a` \[V\] (finite, `>= 0`), referred to the actuator input.
    pub amplitude_v: f64,
    /// Phase `φ` \[rad\] at `t = 0` (finite).
    pub phase_rad: f64,
}

/// Periodic input disturbance `d(t) = Σᵢ aᵢ sin(2π fᵢ t + φᵢ)` \[V\], added to
/// the actuator input.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PeriodicDisturbance {
    /// The sinusoidal components (may be empty: no disturbance).
    pub tones: Vec<Tone>,
}

impl PeriodicDisturbance {
    /// No disturbance (`d(t) ≡ 0`).
    pub fn none() -> Self {
        Self { tones: Vec::new() }
    }

    /// Builds a disturbance from explicit tones after validating them.
    ///
    /// # Errors
    /// See [`Self::validate`].
    pub fn new(tones: Vec<Tone>) -> Result<Self> {
        let d = Self { tones };
        d.validate()?;
        Ok(d)
    }

    /// Random disturbance with `n_tones` components: frequencies log-uniform
    /// in `band_hz = (lo, hi)` \[Hz\], phases uniform in `[0, 2π)` \[rad\],
    /// amplitudes random positive weights normalised so that they sum to
    /// `total_amplitude_v` \[V\]; hence `|d(t)| ≤ total_amplitude_v` always.
    ///
    /// Per tone the draws are, in order: frequency, phase, weight.
    ///
    /// # Errors
    /// * [`MechanicsError::InvalidBand`] unless `0 < lo < hi`, both finite;
    /// * [`MechanicsError::InvalidParameter`] unless `total_amplitude_v` is
    ///   finite and `>= 0`;
    /// * [`MechanicsError::NoTones`] if `n_tones == 0` and
    ///   `total_amplitude_v > 0`.
    pub fn random(
        rng: &mut dyn RngCore,
        n_tones: usize,
        band_hz: (f64, f64),
        total_amplitude_v: f64,
    ) -> Result<Self> {
        let (lo_hz, hi_hz) = band_hz;
        if !(lo_hz.is_finite() && hi_hz.is_finite() && lo_hz > 0.0 && lo_hz < hi_hz) {
            return Err(MechanicsError::InvalidBand { lo_hz, hi_hz });
        }
        require_non_negative("total_amplitude_v", total_amplitude_v)?;
        if n_tones == 0 && total_amplitude_v > 0.0 {
            return Err(MechanicsError::NoTones { total_amplitude_v });
        }
        let log_ratio = (hi_hz / lo_hz).ln();
        let mut tones = Vec::with_capacity(n_tones);
        let mut weights = Vec::with_capacity(n_tones);
        for _ in 0..n_tones {
            let u_f: f64 = rng.random();
            let u_p: f64 = rng.random();
            // 1 − U with U ∈ [0, 1) gives a weight in (0, 1]: strictly positive.
            let weight = 1.0 - rng.random::<f64>();
            tones.push(Tone {
                freq_hz: lo_hz * (u_f * log_ratio).exp(),
                amplitude_v: 0.0,
                phase_rad: std::f64::consts::TAU * u_p,
            });
            weights.push(weight);
        }
        let sum: f64 = weights.iter().sum();
        if sum > 0.0 {
            for (tone, w) in tones.iter_mut().zip(weights) {
                tone.amplitude_v = total_amplitude_v * w / sum;
            }
        }
        Ok(Self { tones })
    }

    /// Checks every tone: frequency finite `> 0`, amplitude finite `>= 0`,
    /// phase finite.
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<()> {
        for t in &self.tones {
            require_positive("freq_hz", t.freq_hz)?;
            require_non_negative("amplitude_v", t.amplitude_v)?;
            require_finite("phase_rad", t.phase_rad)?;
        }
        Ok(())
    }

    /// Disturbance value `d(t)` \[V\] at time `t_s` \[s\].
    pub fn value_v(&self, t_s: f64) -> f64 {
        self.tones
            .iter()
            .map(|t| t.amplitude_v * (std::f64::consts::TAU * t.freq_hz * t_s + t.phase_rad).sin())
            .sum()
    }

    /// Upper bound `Σ |aᵢ|` \[V\] on `|d(t)|`.
    pub fn amplitude_bound_v(&self) -> f64 {
        self.tones.iter().map(|t| t.amplitude_v.abs()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::SplitMix64;

    #[test]
    fn hysteresis_follows_eq2() {
        let mut h = Hysteresis::new(0.5).expect("valid");
        // First call: no previous input → no offset.
        assert_eq!(h.apply(1.0), 1.0);
        // Rising.
        assert_eq!(h.apply(2.0), 2.5);
        // Unchanged: keep previous sign.
        assert_eq!(h.apply(2.0), 2.5);
        // Falling.
        assert_eq!(h.apply(1.5), 1.0);
        assert_eq!(h.sign(), -1.0);
        assert_eq!(h.apply(1.5), 1.0);
        // Rising again.
        assert_eq!(h.apply(3.0), 3.5);
        h.reset();
        assert_eq!(h.sign(), 0.0);
        assert_eq!(h.apply(-4.0), -4.0);
        assert_eq!(h.apply(-4.0), -4.0);
    }

    #[test]
    fn hysteresis_ignores_non_finite_input() {
        let mut h = Hysteresis::new(0.25).expect("valid");
        h.apply(0.0);
        h.apply(1.0);
        assert!(h.apply(f64::NAN).is_nan());
        assert_eq!(h.apply(1.0), 1.25);
    }

    #[test]
    fn hysteresis_rejects_bad_offset() {
        assert!(Hysteresis::new(-0.1).is_err());
        assert!(Hysteresis::new(f64::NAN).is_err());
        assert!(Hysteresis::new(0.0).is_ok());
    }

    #[test]
    fn random_disturbance_respects_band_and_amplitude() {
        let mut rng = SplitMix64::new(7);
        let d = PeriodicDisturbance::random(&mut rng, 5, (2.0, 50.0), 0.3).expect("valid");
        assert_eq!(d.tones.len(), 5);
        let sum: f64 = d.tones.iter().map(|t| t.amplitude_v).sum();
        assert!((sum - 0.3).abs() < 1e-15);
        for t in &d.tones {
            assert!(t.freq_hz >= 2.0 && t.freq_hz <= 50.0);
            assert!(t.amplitude_v > 0.0);
            assert!((0.0..std::f64::consts::TAU).contains(&t.phase_rad));
        }
        assert!(d.validate().is_ok());
        for k in 0..10_000 {
            let t_s = k as f64 * 1.0e-4;
            assert!(d.value_v(t_s).abs() <= 0.3 + 1e-12);
        }
    }

    #[test]
    fn random_disturbance_is_deterministic_per_seed() {
        let a = PeriodicDisturbance::random(&mut SplitMix64::new(3), 4, (1.0, 10.0), 1.0);
        let b = PeriodicDisturbance::random(&mut SplitMix64::new(3), 4, (1.0, 10.0), 1.0);
        assert_eq!(a, b);
    }

    #[test]
    fn random_disturbance_validates_inputs() {
        let mut rng = SplitMix64::new(1);
        for band in [
            (0.0, 1.0),
            (2.0, 1.0),
            (1.0, 1.0),
            (1.0, f64::INFINITY),
            (-1.0, 1.0),
        ] {
            assert!(matches!(
                PeriodicDisturbance::random(&mut rng, 3, band, 1.0),
                Err(MechanicsError::InvalidBand { .. })
            ));
        }
        assert!(matches!(
            PeriodicDisturbance::random(&mut rng, 0, (1.0, 2.0), 1.0),
            Err(MechanicsError::NoTones { .. })
        ));
        assert!(PeriodicDisturbance::random(&mut rng, 3, (1.0, 2.0), -1.0).is_err());
        let empty = PeriodicDisturbance::random(&mut rng, 0, (1.0, 2.0), 0.0).expect("valid");
        assert_eq!(empty.value_v(0.123), 0.0);
    }

    #[test]
    fn value_is_sum_of_sines() {
        let d = PeriodicDisturbance::new(vec![
            Tone {
                freq_hz: 1.0,
                amplitude_v: 2.0,
                phase_rad: 0.0,
            },
            Tone {
                freq_hz: 3.0,
                amplitude_v: 0.5,
                phase_rad: std::f64::consts::FRAC_PI_2,
            },
        ])
        .expect("valid");
        let t_s = 0.25;
        // 2 sin(π/2) + 0.5 sin(3π/2 + π/2) = 2 + 0.5 · sin(2π) = 2.
        assert!((d.value_v(t_s) - 2.0).abs() < 1e-12);
        assert_eq!(d.amplitude_bound_v(), 2.5);
        assert!(
            PeriodicDisturbance::new(vec![Tone {
                freq_hz: 0.0,
                amplitude_v: 1.0,
                phase_rad: 0.0
            }])
            .is_err()
        );
    }
}
