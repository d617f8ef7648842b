//! Analog angle sensor: multiplicative gain error plus white Gaussian noise.

use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use crate::{Result, SensorError};

/// Analog angle sensor producing `y = gain · θ + σ · n`, `n ~ N(0, 1)`.
///
/// `gain` is the *true* sensor gain; the estimator assumes 1.0, so e.g.
/// `gain = 1.01` models a +1 % gain error unknown to the filter (case 2 of
/// the paper's Table I).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalogSensor {
    /// True multiplicative gain \[dimensionless\] (finite, `> 0`);
    /// 1.0 = nominal.
    pub gain: f64,
    /// Standard deviation σ of the additive white measurement noise \[rad\]
    /// (finite, `>= 0`).
    pub noise_std_rad: f64,
}

impl AnalogSensor {
    /// Creates a validated sensor.
    ///
    /// # Errors
    /// See [`Self::validate`].
    pub fn new(gain: f64, noise_std_rad: f64) -> Result<Self> {
        let s = Self {
            gain,
            noise_std_rad,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks `gain` finite `> 0` and `noise_std_rad` finite `>= 0`.
    ///
    /// # Errors
    /// [`SensorError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<()> {
        if !(self.gain.is_finite() && self.gain > 0.0) {
            return Err(SensorError::InvalidParameter {
                name: "gain",
                value: self.gain,
                requirement: "finite and > 0",
            });
        }
        if !(self.noise_std_rad.is_finite() && self.noise_std_rad >= 0.0) {
            return Err(SensorError::InvalidParameter {
                name: "noise_std_rad",
                value: self.noise_std_rad,
                requirement: "finite and >= 0",
            });
        }
        Ok(())
    }

    /// One measurement \[rad\] of the true angle `angle_rad` \[rad\]:
    /// `gain · angle_rad + noise_std_rad · n`. Exactly one standard normal is
    /// drawn per call, even when `noise_std_rad == 0`, so the random stream
    /// does not depend on the parameters.
    pub fn sample(&self, angle_rad: f64, rng: &mut dyn RngCore) -> f64 {
        let n: f64 = StandardNormal.sample(rng);
        self.gain * angle_rad + self.noise_std_rad * n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::SplitMix64;

    #[test]
    fn validation() {
        assert!(AnalogSensor::new(1.0, 0.0).is_ok());
        assert!(AnalogSensor::new(1.01, 1e-6).is_ok());
        for (g, s) in [
            (0.0, 0.0),
            (-1.0, 0.0),
            (f64::NAN, 0.0),
            (f64::INFINITY, 0.0),
            (1.0, -1e-9),
            (1.0, f64::NAN),
            (1.0, f64::INFINITY),
        ] {
            assert!(AnalogSensor::new(g, s).is_err(), "gain {g}, noise {s}");
        }
    }

    #[test]
    fn noiseless_sample_is_gain_times_angle_and_draws_one_normal() {
        let sensor = AnalogSensor::new(1.01, 0.0).expect("valid");
        let mut rng = SplitMix64::new(5);
        let mut reference = rng.clone();
        assert_eq!(sensor.sample(0.2, &mut rng), 1.01 * 0.2);
        let _: f64 = StandardNormal.sample(&mut reference);
        assert_eq!(rng.next_u64(), reference.next_u64());
    }

    #[test]
    fn noise_statistics() {
        let sensor = AnalogSensor::new(1.0, 2.0e-3).expect("valid");
        let mut rng = SplitMix64::new(9);
        let m = 20_000;
        let angle_rad = 0.05;
        let ys: Vec<f64> = (0..m).map(|_| sensor.sample(angle_rad, &mut rng)).collect();
        let mean = ys.iter().sum::<f64>() / m as f64;
        let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (m as f64 - 1.0);
        let sigma = sensor.noise_std_rad;
        // 5 standard errors: s.e.(mean) = σ/√M, s.e.(var) ≈ σ²·√(2/(M−1)).
        assert!((mean - angle_rad).abs() < 5.0 * sigma / (m as f64).sqrt());
        assert!(
            (var - sigma * sigma).abs() < 5.0 * sigma * sigma * (2.0 / (m as f64 - 1.0)).sqrt()
        );
    }
}
