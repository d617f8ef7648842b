//! The random streams of a run, seeded from the scene's base seed and the
//! seed index only (so every case and update model of a seed sees the same
//! noise, whatever the thread count).
//!
//! Both simulated paths seed the same way: a per-seed base
//! `b = mix(base_seed ^ mix(seed_index ^ salt))` ([`StreamSeed`]), then
//! stream `k` from `mix(b ^ k)`. The one-axis run uses salt 0 and five
//! streams ([`Streams`]); the six-axis simulation salt
//! [`SIX_AXIS_SALT`] and four (its own numbering, kept so that its
//! recordings stay what they were).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The six-axis simulation's salt: its seeds never meet the one-axis run's.
pub const SIX_AXIS_SALT: u64 = 0x5158_0000;

/// The per-seed base of a family of streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamSeed(u64);

impl StreamSeed {
    /// The base of seed `seed_index` under `base_seed`, for the path salted
    /// with `salt`.
    pub fn salted(base_seed: u64, seed_index: u64, salt: u64) -> Self {
        Self(mix(base_seed ^ mix(seed_index ^ salt)))
    }

    /// Stream `k` of this seed.
    pub fn stream(self, k: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(mix(self.0 ^ k))
    }
}

/// Random streams of a run. They depend only on the base seed and the seed
/// index, so every case and update model of a seed sees the same noise.
#[derive(Debug)]
pub struct Streams {
    /// The plant's input noise.
    pub plant: ChaCha8Rng,
    /// The analog sensor's noise.
    pub analog: ChaCha8Rng,
    /// The periodic disturbance's tones.
    pub disturbance: ChaCha8Rng,
    /// The capacitive readout's noise.
    pub readout: ChaCha8Rng,
    /// The gyro's noise.
    pub gyro: ChaCha8Rng,
    /// The threshold sensor's pulse faults (`[thresholds.capacitive]
    /// fault_*`).
    pub faults: ChaCha8Rng,
}

/// SplitMix64 finaliser: decorrelates seeds built from small integers.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Streams {
    /// The one-axis run's streams of seed `seed_index` under `base_seed`
    /// (salt 0).
    pub fn new(base_seed: u64, seed_index: u64) -> Self {
        let s = StreamSeed::salted(base_seed, seed_index, 0);
        Self {
            plant: s.stream(1),
            analog: s.stream(2),
            disturbance: s.stream(3),
            readout: s.stream(4),
            gyro: s.stream(5),
            faults: s.stream(6),
        }
    }
}

/// The six-axis simulation's streams (salt [`SIX_AXIS_SALT`]).
#[derive(Debug)]
pub struct SixAxisStreams {
    /// The plant's input noise, every driven axis in turn.
    pub plant: ChaCha8Rng,
    /// The analog sensors' noise.
    pub analog: ChaCha8Rng,
    /// The periodic disturbances' tones.
    pub disturbance: ChaCha8Rng,
    /// The gyro's noise.
    pub gyro: ChaCha8Rng,
}

impl SixAxisStreams {
    /// The streams of seed `seed_index` under `base_seed`.
    pub fn new(base_seed: u64, seed_index: u64) -> Self {
        let s = StreamSeed::salted(base_seed, seed_index, SIX_AXIS_SALT);
        Self {
            plant: s.stream(1),
            analog: s.stream(2),
            disturbance: s.stream(3),
            gyro: s.stream(4),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    /// The salted constructor reproduces the seeding both paths had before
    /// it existed (one-axis: `mix(base ^ mix(seed))`, six-axis:
    /// `mix(base ^ mix(seed ^ 0x5158_0000))`).
    #[test]
    fn salted_seeds_match_the_former_seeding() {
        let (base, seed) = (0xDEAD_BEEF_u64, 7_u64);
        let one = mix(base ^ mix(seed));
        let six = mix(base ^ mix(seed ^ 0x5158_0000));
        let mut a = Streams::new(base, seed);
        let mut b = ChaCha8Rng::seed_from_u64(mix(one ^ 5));
        assert_eq!(a.gyro.next_u64(), b.next_u64());
        let mut c = SixAxisStreams::new(base, seed);
        let mut d = ChaCha8Rng::seed_from_u64(mix(six ^ 4));
        assert_eq!(c.gyro.next_u64(), d.next_u64());
    }
}
