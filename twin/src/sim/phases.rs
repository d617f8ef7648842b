//! Phase keys of threshold events within a cycle.

use twin_estimation::metrics::PhaseKey;

/// Phase keys of threshold events: the `k`-th crossing of a sensor in one
/// direction within a cycle is the same phase in every cycle.
#[derive(Debug, Default)]
pub struct EventPhases {
    /// `(cycle, sensor, direction, occurrences so far − 1)`.
    seen: Vec<(u64, u32, i8, u32)>,
}

impl EventPhases {
    /// The phase key of the next event of `sensor` in `direction` in `cycle`.
    pub fn key(&mut self, cycle: u64, sensor: u32, direction: i8) -> PhaseKey {
        let count = match self
            .seen
            .iter_mut()
            .find(|o| o.0 == cycle && o.1 == sensor && o.2 == direction)
        {
            Some(o) => {
                o.3 += 1;
                o.3
            }
            None => {
                self.seen.push((cycle, sensor, direction, 0));
                0
            }
        };
        PhaseKey::Event {
            sensor,
            direction,
            occurrence: count,
        }
    }
}
