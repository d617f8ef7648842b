//! The seed reduction both studies share: means over seeds, and the per-seed
//! and selection-free (held-out) best two phases.

use twin_estimation::metrics::{
    BestTwo, PhaseKey, PhaseStat, Selection, best_two, evaluate, select_phases,
};

/// The mean of `v`, summed in order (NaN when empty).
pub fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// The best two phases of a set of seeds: each main seed's own best two
/// (selected on its own errors, hence optimistic), and the selection-free
/// figure: two phases chosen on the main seeds, evaluated on the held-out
/// seeds.
#[derive(Debug, Clone)]
pub struct SeedReduction {
    /// Per main seed with two eligible phases, its best two.
    pub per_seed: Vec<BestTwo>,
    /// The two phases chosen on the main seeds.
    pub chosen: Option<(PhaseKey, PhaseKey)>,
    /// Per held-out seed, the chosen phases' errors.
    pub heldout: Vec<BestTwo>,
}

impl SeedReduction {
    /// Reduces the phase statistics of the `main` and `held`-out seeds.
    pub fn new(main: &[Vec<PhaseStat>], held: &[Vec<PhaseStat>], sel: &Selection) -> Self {
        let per_seed = main.iter().filter_map(|st| best_two(st, sel)).collect();
        let chosen = select_phases(main, sel);
        let heldout = chosen
            .map(|(k1, k2)| held.iter().filter_map(|st| evaluate(st, k1, k2)).collect())
            .unwrap_or_default();
        Self {
            per_seed,
            chosen,
            heldout,
        }
    }
}
