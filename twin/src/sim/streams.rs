//! The random streams of a run, seeded from the scene's base seed and the
//! seed index only (so every case and update model of a seed sees the same
//! noise, whatever the thread count).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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
}

/// SplitMix64 finaliser: decorrelates seeds built from small integers.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Streams {
    /// The streams of seed `seed_index` under `base_seed`.
    pub fn new(base_seed: u64, seed_index: u64) -> Self {
        let s = mix(base_seed ^ mix(seed_index));
        Self {
            plant: ChaCha8Rng::seed_from_u64(mix(s ^ 1)),
            analog: ChaCha8Rng::seed_from_u64(mix(s ^ 2)),
            disturbance: ChaCha8Rng::seed_from_u64(mix(s ^ 3)),
            readout: ChaCha8Rng::seed_from_u64(mix(s ^ 4)),
            gyro: ChaCha8Rng::seed_from_u64(mix(s ^ 5)),
        }
    }
}
