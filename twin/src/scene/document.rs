//! The whole scene document and what follows from it alone.

use serde::{Deserialize, Serialize};

use crate::scene::six_axis::SixAxisSection;
use crate::scene::{
    Analog, Case, Control, CouplingSection, Disturbance, Fault, FilterParams, GyroParams, Metrics,
    PlantParams, RecordParams, Reference, StageSection, Thresholds, Timing, UpdateModel,
};

/// A whole scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Scene name (used for the default output folder).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Number of Monte-Carlo seeds `S` (the paper's Fig. 5 averages 15). The
    /// selection-free figures use a second, independent set of `S` seeds.
    #[serde(default = "default_seeds")]
    pub seeds: u32,
    /// Base seed of all random streams.
    #[serde(default = "default_base_seed")]
    pub base_seed: u64,
    /// Time base.
    #[serde(default)]
    pub timing: Timing,
    /// The modal axis.
    #[serde(default)]
    pub plant: PlantParams,
    /// The periodic reference.
    #[serde(default)]
    pub reference: Reference,
    /// Disturbances acting on the plant input.
    #[serde(default)]
    pub disturbance: Disturbance,
    /// The analog sensor.
    #[serde(default)]
    pub analog: Analog,
    /// Threshold sensors.
    #[serde(default)]
    pub thresholds: Thresholds,
    /// What the filter believes.
    #[serde(default)]
    pub filter: FilterParams,
    /// Controllers.
    #[serde(default)]
    pub control: Control,
    /// Accuracy metrics.
    #[serde(default)]
    pub metrics: Metrics,
    /// Per-phase error profiles written as CSV (Fig. 4).
    #[serde(default)]
    pub profile: bool,
    /// How the Rerun recording draws the run (display only).
    #[serde(default)]
    pub record: RecordParams,
    /// The gyro payload and its calibration.
    #[serde(default)]
    pub gyro: GyroParams,
    /// The six-axis stage (geometry preset, asymmetry, rapier settings) and
    /// which true plant the run loop steps. Absent: the modal plant of
    /// `[plant]`.
    #[serde(default)]
    pub stage: Option<StageSection>,
    /// A sweep of one asymmetry knob of the stage (`twin run` runs the
    /// scene's cases once per value and summarises the cross-axis motion).
    #[serde(default)]
    pub coupling: Option<CouplingSection>,
    /// The cases (rows of Table I).
    #[serde(rename = "case")]
    pub cases: Vec<Case>,
    /// The six-axis estimation study (`crate::study::sixaxis`). Default: off.
    #[serde(default)]
    pub six_axis: SixAxisSection,
    /// The one-axis gyro calibration's options.
    #[serde(default)]
    pub calibration: crate::scene::CalibrationParams,
    /// Deliberate defects for testing `twin check` (`[fault]`, hidden).
    #[serde(default, skip_serializing_if = "Fault::is_off")]
    pub fault: Fault,
}

impl Scene {
    /// The update models the scene runs: without thresholds, then each
    /// listed update.
    pub fn update_models(&self) -> Vec<UpdateModel> {
        let mut v = vec![UpdateModel::None];
        if !self.thresholds.levels_rad.is_empty() {
            v.extend(
                self.thresholds
                    .updates
                    .iter()
                    .copied()
                    .filter(|u| *u != UpdateModel::None),
            );
        }
        v
    }

    /// The update model whose run is traced and shown first: the first
    /// listed threshold update, or the analog-only run without thresholds.
    pub fn primary_update(&self) -> UpdateModel {
        self.update_models()
            .get(1)
            .copied()
            .unwrap_or(UpdateModel::None)
    }

    /// Slow samples of the stage's 3D motion kept for the recording: the
    /// last averaged cycles, at most [`MAX_STAGE_FRAMES`].
    pub fn stage_window(&self) -> usize {
        (u64::from(self.metrics.averaged_cycles) * u64::from(self.reference.samples_per_cycle))
            .min(MAX_STAGE_FRAMES as u64) as usize
    }
}

/// Most slow samples of the stage's 3D motion recorded (per body).
pub const MAX_STAGE_FRAMES: usize = 4096;

fn default_seeds() -> u32 {
    15
}

fn default_base_seed() -> u64 {
    2015
}
