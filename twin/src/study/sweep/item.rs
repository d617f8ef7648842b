//! What an item of a sweep produces ([`ItemResult`]: its rows and their
//! metrics as bits), and the model of a point both engines run.

use serde::{Deserialize, Serialize};

use crate::model::derived::Derived;
use crate::scene::Scene;

/// One metric value of one row, its float as IEEE-754 bits so that a
/// shard's file gives the merge the value bit for bit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MetricBits {
    /// The metric's name (as in `seeds.json`).
    pub metric: String,
    /// `f64::to_bits` of the value; `None` where the seed has none.
    pub bits: Option<u64>,
}

/// One row (`rows/<case>/<update>/<estimator>`, `calibration/…`,
/// `six_axis/…`) of one item.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ItemRow {
    /// The row's key, as in `seeds.json`.
    pub row: String,
    /// Its metrics, in `seeds.json` order.
    pub metrics: Vec<MetricBits>,
}

/// What one item produced.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ItemResult {
    /// Item index.
    pub item: u64,
    /// Point index.
    pub point: usize,
    /// Seed index within the point.
    pub seed: u32,
    /// Its rows.
    pub rows: Vec<ItemRow>,
}

/// A point's scene and derived model.
#[derive(Debug)]
pub struct PointModel {
    /// The scene with the point's overrides.
    pub scene: Scene,
    /// Its derived constants.
    pub derived: Derived,
}
