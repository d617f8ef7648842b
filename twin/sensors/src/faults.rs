//! Faults of a threshold sensor's pulse output (issue 16): a real capacitive
//! threshold sensor drops pulses, doubles them (a noisy flank crosses the
//! detector's hysteresis twice) and fires on noise peaks. [`PulseFaults`]
//! draws, from a seeded stream of its own, the fate of every detected pulse
//! and whether a spurious pulse fires at a tick, at set rates. With every
//! rate zero it draws nothing, so a fault-free run consumes no random number
//! and is bit-identical to a run without fault injection.

use rand::Rng;

use crate::{Result, SensorError};

/// What becomes of one detected pulse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// Delivered once.
    Keep,
    /// Lost.
    Drop,
    /// Delivered twice, at the same tick.
    Double,
}

/// Fault rates of a pulse output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PulseFaults {
    drop_fraction: f64,
    double_fraction: f64,
    spurious_per_tick: f64,
}

fn fraction(name: &'static str, v: f64) -> Result<f64> {
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(SensorError::InvalidParameter {
            name,
            value: v,
            requirement: "in [0, 1]",
        })
    }
}

impl PulseFaults {
    /// Each detected pulse is dropped with probability `drop_fraction` and
    /// doubled with probability `double_fraction` (exclusive events, so their
    /// sum is at most 1); at every tick a spurious pulse fires with
    /// probability `spurious_per_tick`.
    ///
    /// # Errors
    /// A rate outside `[0, 1]` (NaN included), or `drop + double > 1`.
    pub fn new(drop_fraction: f64, double_fraction: f64, spurious_per_tick: f64) -> Result<Self> {
        let f = Self {
            drop_fraction: fraction("drop_fraction", drop_fraction)?,
            double_fraction: fraction("double_fraction", double_fraction)?,
            spurious_per_tick: fraction("spurious_per_tick", spurious_per_tick)?,
        };
        fraction(
            "drop_fraction + double_fraction",
            drop_fraction + double_fraction,
        )?;
        Ok(f)
    }

    /// No fault at all: nothing is drawn.
    pub fn is_none(&self) -> bool {
        self.drop_fraction == 0.0 && self.double_fraction == 0.0 && self.spurious_per_tick == 0.0
    }

    /// The fate of one detected pulse (one uniform draw, none when the
    /// pulse faults are off).
    pub fn fate<R: Rng + ?Sized>(&self, rng: &mut R) -> Fate {
        if self.drop_fraction == 0.0 && self.double_fraction == 0.0 {
            return Fate::Keep;
        }
        let u: f64 = rng.random();
        if u < self.drop_fraction {
            Fate::Drop
        } else if u < self.drop_fraction + self.double_fraction {
            Fate::Double
        } else {
            Fate::Keep
        }
    }

    /// Whether a spurious pulse fires at this tick (one uniform draw, none
    /// when spurious pulses are off).
    pub fn spurious<R: Rng + ?Sized>(&self, rng: &mut R) -> bool {
        self.spurious_per_tick > 0.0 && rng.random::<f64>() < self.spurious_per_tick
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn rates_are_met_within_binomial_scatter() {
        let f = PulseFaults::new(0.1, 0.05, 0.002).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let n = 200_000u32;
        let (mut drop, mut double, mut spurious) = (0u32, 0u32, 0u32);
        for _ in 0..n {
            match f.fate(&mut rng) {
                Fate::Drop => drop += 1,
                Fate::Double => double += 1,
                Fate::Keep => {}
            }
            spurious += u32::from(f.spurious(&mut rng));
        }
        for (count, p) in [(drop, 0.1), (double, 0.05), (spurious, 0.002)] {
            let mean = f64::from(n) * p;
            let sd = (mean * (1.0 - p)).sqrt();
            // 5 sigma of the binomial: a false failure once in ~3.5 million runs.
            assert!(
                (f64::from(count) - mean).abs() < 5.0 * sd,
                "{count} vs {mean} ± {sd}"
            );
        }
    }

    #[test]
    fn no_fault_draws_nothing_and_bad_rates_are_errors() {
        let f = PulseFaults::new(0.0, 0.0, 0.0).unwrap();
        assert!(f.is_none());
        let mut a = ChaCha8Rng::seed_from_u64(1);
        let b = a.clone();
        assert_eq!(f.fate(&mut a), Fate::Keep);
        assert!(!f.spurious(&mut a));
        assert_eq!(a, b, "a fault-free sensor consumed random numbers");
        for (d, x, s) in [
            (f64::NAN, 0.0, 0.0),
            (0.0, -0.1, 0.0),
            (0.0, 0.0, 1.5),
            (0.7, 0.4, 0.0),
            (0.0, 0.0, f64::INFINITY),
        ] {
            assert!(PulseFaults::new(d, x, s).is_err(), "{d} {x} {s}");
        }
    }
}
