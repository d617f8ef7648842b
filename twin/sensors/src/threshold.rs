//! Ideal threshold (level-crossing) detectors on the fast clock, paper eq. 6.
//!
//! Sensor `i` has a level `y0_i` \[rad\]. Each sample is classified as
//! *above* (`y > y0`) or *at-or-below* (`y ≤ y0`); a crossing is a change of
//! class between consecutive fast-clock ticks `n − 1` and `n`:
//!
//! ```text
//! Rising  at tick n:  y(n−1) ≤ y0 < y(n)     (eq. 6)
//! Falling at tick n:  y(n−1) > y0 ≥ y(n)     (mirror of eq. 6)
//! ```
//!
//! The level itself belongs to the lower side. Consequences of this choice:
//! crossings of one sensor always alternate in direction; a monotone pass
//! that lands exactly on the level is counted once (on the tick that leaves
//! the lower side when rising, on the tick that reaches the level when
//! falling); a turnaround that touches the level from below produces
//! nothing, whereas one that touches it exactly from above produces a
//! Falling/Rising pair on consecutive ticks.

use crate::{Result, SensorError};

/// Direction of a threshold crossing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// The angle went from `≤ y0` to `> y0`.
    Rising,
    /// The angle went from `> y0` to `≤ y0`.
    Falling,
}

impl Direction {
    /// `+1.0` for [`Direction::Rising`], `−1.0` for [`Direction::Falling`].
    pub fn sign(self) -> f64 {
        match self {
            Direction::Rising => 1.0,
            Direction::Falling => -1.0,
        }
    }

    /// `+1` for [`Direction::Rising`], `−1` for [`Direction::Falling`] (the
    /// event files' and the estimator's direction code).
    pub fn code(self) -> i8 {
        match self {
            Direction::Rising => 1,
            Direction::Falling => -1,
        }
    }
}

/// One detected threshold crossing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Fast-clock tick `n` at which the crossing is reported: the first
    /// tick past the level.
    pub tick: u64,
    /// Index of the threshold sensor (position in the level list).
    pub sensor: usize,
    /// The sensor's threshold level `y0` \[rad\].
    pub level_rad: f64,
    /// Crossing direction.
    pub direction: Direction,
}

/// A bank of ideal threshold detectors observing the true angle once per
/// fast-clock tick (paper eq. 6, both directions).
#[derive(Debug, Clone, PartialEq)]
pub struct ThresholdDetector {
    /// Threshold levels \[rad\], one per sensor.
    levels_rad: Vec<f64>,
    /// Angle \[rad\] at the previous observed tick, `None` before the first.
    previous_rad: Option<f64>,
}

impl ThresholdDetector {
    /// Creates a detector bank with one sensor per level `levels_rad` \[rad\]
    /// (any order; the index in this list is the sensor id). An empty list
    /// is allowed and never reports crossings.
    ///
    /// # Errors
    /// [`SensorError::NonFiniteLevel`] for a NaN/infinite level,
    /// [`SensorError::DuplicateLevel`] if two levels are equal.
    pub fn new(levels_rad: Vec<f64>) -> Result<Self> {
        for (index, &level_rad) in levels_rad.iter().enumerate() {
            if !level_rad.is_finite() {
                return Err(SensorError::NonFiniteLevel { index, level_rad });
            }
            if let Some(first) = levels_rad[..index].iter().position(|&l| l == level_rad) {
                return Err(SensorError::DuplicateLevel {
                    first,
                    second: index,
                    level_rad,
                });
            }
        }
        Ok(Self {
            levels_rad,
            previous_rad: None,
        })
    }

    /// Threshold levels \[rad\], indexed by sensor.
    pub fn levels_rad(&self) -> &[f64] {
        &self.levels_rad
    }

    /// Number of threshold sensors.
    pub fn len(&self) -> usize {
        self.levels_rad.len()
    }

    /// `true` if there are no threshold sensors.
    pub fn is_empty(&self) -> bool {
        self.levels_rad.is_empty()
    }

    /// Observes the angle `angle_rad` \[rad\] at fast-clock tick `tick` and
    /// appends the crossings between the previous observation and this one
    /// to `out` (in sensor order), per eq. 6 (see the module docs for the
    /// exact rule). Call once per tick. The first call after construction or
    /// [`Self::reset`] only stores the angle. A non-finite angle emits
    /// nothing and clears the stored angle (the next call only stores).
    pub fn observe(&mut self, tick: u64, angle_rad: f64, out: &mut Vec<Crossing>) {
        if !angle_rad.is_finite() {
            self.previous_rad = None;
            return;
        }
        if let Some(prev) = self.previous_rad {
            for (sensor, &level_rad) in self.levels_rad.iter().enumerate() {
                let direction = if prev <= level_rad && level_rad < angle_rad {
                    Some(Direction::Rising)
                } else if prev > level_rad && level_rad >= angle_rad {
                    Some(Direction::Falling)
                } else {
                    None
                };
                if let Some(direction) = direction {
                    out.push(Crossing {
                        tick,
                        sensor,
                        level_rad,
                        direction,
                    });
                }
            }
        }
        self.previous_rad = Some(angle_rad);
    }

    /// Forgets the stored previous angle (the next call only stores).
    pub fn reset(&mut self) {
        self.previous_rad = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

    fn run(levels: &[f64], ys: &[f64]) -> Vec<Crossing> {
        let mut det = ThresholdDetector::new(levels.to_vec()).expect("valid");
        let mut out = Vec::new();
        for (n, &y) in ys.iter().enumerate() {
            det.observe(n as u64, y, &mut out);
        }
        out
    }

    #[test]
    fn constructor_validates_levels() {
        assert!(ThresholdDetector::new(vec![]).is_ok());
        assert!(ThresholdDetector::new(vec![0.1, -0.2, 0.3]).is_ok());
        assert!(matches!(
            ThresholdDetector::new(vec![0.1, f64::NAN]),
            Err(SensorError::NonFiniteLevel { index: 1, .. })
        ));
        assert!(matches!(
            ThresholdDetector::new(vec![0.1, f64::INFINITY]),
            Err(SensorError::NonFiniteLevel { index: 1, .. })
        ));
        assert_eq!(
            ThresholdDetector::new(vec![0.1, 0.2, 0.1]),
            Err(SensorError::DuplicateLevel {
                first: 0,
                second: 2,
                level_rad: 0.1
            })
        );
    }

    #[test]
    fn direction_sign() {
        assert_eq!(Direction::Rising.sign(), 1.0);
        assert_eq!(Direction::Falling.sign(), -1.0);
    }

    #[test]
    fn sine_gives_two_alternating_crossings_per_period_at_first_tick_past_level() {
        // y(t) = A sin(2π f t + φ0), period = 250 ticks exactly.
        let amp_rad = 0.01;
        let freq_hz = 4.0;
        let phase0_rad = 0.1;
        let dt_s = 1.0e-3;
        let periods = 4;
        let last_tick = 250 * periods;
        let fractions = [-0.95, -0.5, 0.0, 0.3, 0.999];
        let levels: Vec<f64> = fractions.iter().map(|f| f * amp_rad).collect();
        let t_of = |n: u64| n as f64 * dt_s;
        let ys: Vec<f64> = (0..=last_tick)
            .map(|n| amp_rad * (TAU * freq_hz * t_of(n) + phase0_rad).sin())
            .collect();
        let out = run(&levels, &ys);
        // Ticks are non-decreasing and, within a tick, sensors are in order.
        for w in out.windows(2) {
            assert!((w[0].tick, w[0].sensor) < (w[1].tick, w[1].sensor));
        }
        for (i, &level) in levels.iter().enumerate() {
            let mine: Vec<&Crossing> = out.iter().filter(|c| c.sensor == i).collect();
            assert_eq!(mine.len(), 2 * periods as usize, "level {level}");
            for w in mine.windows(2) {
                assert_ne!(
                    w[0].direction, w[1].direction,
                    "alternation at level {level}"
                );
            }
            // Analytic crossing times: phase = asin(s) (rising) or π − asin(s)
            // (falling), modulo 2π.
            let a = (level / amp_rad).asin();
            for c in &mine {
                assert_eq!(c.level_rad, level);
                let target = match c.direction {
                    Direction::Rising => a,
                    Direction::Falling => PI - a,
                };
                let t_prev = t_of(c.tick - 1);
                let phase_prev = TAU * freq_hz * t_prev + phase0_rad;
                // First crossing time after t_prev with this direction.
                let mut dphi = (target - phase_prev).rem_euclid(TAU);
                if dphi == 0.0 {
                    dphi = TAU;
                }
                let t_cross = t_prev + dphi / (TAU * freq_hz);
                assert!(
                    t_prev < t_cross && t_cross <= t_of(c.tick),
                    "level {level}: crossing at {t_cross} s not in ({t_prev}, {}] s",
                    t_of(c.tick)
                );
            }
        }
    }

    #[test]
    fn touches_and_near_misses_produce_nothing() {
        // Touch exactly from below and turn back.
        assert!(run(&[1.0], &[0.5, 0.8, 1.0, 0.8, 0.5]).is_empty());
        // Touch, dwell on the level, turn back.
        assert!(run(&[1.0], &[0.5, 1.0, 1.0, 1.0, 0.5]).is_empty());
        // Approach from above without reaching the level.
        assert!(run(&[1.0], &[2.0, 1.5, 1.000_001, 1.5, 2.0]).is_empty());
        // Approach from below without reaching the level.
        assert!(run(&[1.0], &[0.0, 0.5, 0.999_999, 0.5]).is_empty());
        // Constant signal on the level.
        assert!(run(&[1.0], &[1.0; 10]).is_empty());
    }

    #[test]
    fn exact_touch_from_above_is_a_falling_rising_pair() {
        let out = run(&[1.0], &[2.0, 1.0, 2.0]);
        let dirs: Vec<(u64, Direction)> = out.iter().map(|c| (c.tick, c.direction)).collect();
        assert_eq!(dirs, vec![(1, Direction::Falling), (2, Direction::Rising)]);
    }

    #[test]
    fn monotone_ramps() {
        // Exact binary steps: 0.125 n. Levels 0.25 and 0.5 are hit exactly,
        // 0.3 lies between samples. Sensor order differs from level order.
        let levels = [0.5, 0.3, 0.25];
        let up: Vec<f64> = (0..=8).map(|n| 0.125 * n as f64).collect();
        let out = run(&levels, &up);
        let got: Vec<(u64, usize, Direction)> = out
            .iter()
            .map(|c| (c.tick, c.sensor, c.direction))
            .collect();
        // Rising: y(n−1) ≤ y0 < y(n). 0.25 = y(2) → tick 3; 0.3 → tick 3;
        // 0.5 = y(4) → tick 5. Same tick → sensor order.
        assert_eq!(
            got,
            vec![
                (3, 1, Direction::Rising),
                (3, 2, Direction::Rising),
                (5, 0, Direction::Rising)
            ]
        );
        let down: Vec<f64> = up.iter().rev().copied().collect();
        let out = run(&levels, &down);
        let got: Vec<(u64, usize, Direction)> = out
            .iter()
            .map(|c| (c.tick, c.sensor, c.direction))
            .collect();
        // Falling: y(n−1) > y0 ≥ y(n). y(n) = 1 − 0.125 n: 0.5 = y(4) → tick 4;
        // 0.3 → tick 6 (y(6) = 0.25); 0.25 = y(6) → tick 6.
        assert_eq!(
            got,
            vec![
                (4, 0, Direction::Falling),
                (6, 1, Direction::Falling),
                (6, 2, Direction::Falling)
            ]
        );
    }

    #[test]
    fn jump_over_several_levels_in_one_tick_reports_all_in_sensor_order() {
        let out = run(&[0.3, -0.2, 0.1], &[-1.0, 1.0]);
        let got: Vec<(u64, usize)> = out.iter().map(|c| (c.tick, c.sensor)).collect();
        assert_eq!(got, vec![(1, 0), (1, 1), (1, 2)]);
        assert!(out.iter().all(|c| c.direction == Direction::Rising));
    }

    #[test]
    fn first_call_and_reset_only_store() {
        let mut det = ThresholdDetector::new(vec![0.0]).expect("valid");
        let mut out = Vec::new();
        det.observe(0, 1.0, &mut out);
        assert!(out.is_empty());
        det.reset();
        det.observe(1, -1.0, &mut out);
        assert!(out.is_empty());
        det.observe(2, 1.0, &mut out);
        assert_eq!(
            out,
            vec![Crossing {
                tick: 2,
                sensor: 0,
                level_rad: 0.0,
                direction: Direction::Rising
            }]
        );
        // Non-finite sample clears the history.
        out.clear();
        det.observe(3, f64::NAN, &mut out);
        det.observe(4, -1.0, &mut out);
        assert!(out.is_empty());
        det.observe(5, 1.0, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(det.len(), 1);
        assert!(!det.is_empty());
    }
}
