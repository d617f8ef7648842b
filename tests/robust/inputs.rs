//! A small seeded input generator for the fuzz tests: case `i` draws from
//! `ChaCha8Rng::seed_from_u64(i)`, so a failing case is re-made from its
//! number alone. (proptest would bring shrinking, but its dependencies
//! change feature sets of crates the binary builds, which the artifact guard
//! of `.ci/run` forbids: the test build would rebuild the Rerun SDK.)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The generator of one case.
#[derive(Debug)]
pub(crate) struct Gen(ChaCha8Rng);

impl Gen {
    pub(crate) fn case(i: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(i))
    }

    /// Uniform in `0..n` (`n ≥ 1`).
    pub(crate) fn below(&mut self, n: usize) -> usize {
        self.0.random_range(0..n.max(1))
    }

    /// `true` with probability `p`.
    pub(crate) fn chance(&mut self, p: f64) -> bool {
        self.0.random_bool(p)
    }

    pub(crate) fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    /// Index `i` with probability `weights[i] / Σ weights`.
    pub(crate) fn weighted(&mut self, weights: &[u32]) -> usize {
        let total: u32 = weights.iter().sum();
        let mut r = self.0.random_range(0..total);
        for (i, &w) in weights.iter().enumerate() {
            if r < w {
                return i;
            }
            r -= w;
        }
        weights.len() - 1
    }

    pub(crate) fn u64_below(&mut self, n: u64) -> u64 {
        self.0.random_range(0..n)
    }

    pub(crate) fn i64(&mut self) -> i64 {
        self.0.random()
    }

    /// Any f64 bit pattern (NaNs, infinities, subnormals included).
    pub(crate) fn any_f64(&mut self) -> f64 {
        f64::from_bits(self.0.random())
    }

    pub(crate) fn unit(&mut self) -> f64 {
        self.0.random()
    }

    /// Printable ASCII, up to `max` characters.
    pub(crate) fn ascii(&mut self, max: usize) -> String {
        let n = self.below(max + 1);
        (0..n)
            .map(|_| char::from(self.0.random_range(b' '..=b'~')))
            .collect()
    }

    /// Characters of `alphabet`, `min..=max` of them.
    pub(crate) fn word(&mut self, alphabet: &str, min: usize, max: usize) -> String {
        let chars: Vec<char> = alphabet.chars().collect();
        let n = min + self.below(max - min + 1);
        (0..n).map(|_| *self.pick(&chars)).collect()
    }

    /// Raw bytes, up to `max`.
    pub(crate) fn bytes(&mut self, max: usize) -> Vec<u8> {
        let n = self.below(max + 1);
        (0..n).map(|_| self.0.random()).collect()
    }
}
