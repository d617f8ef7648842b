//! The named choices of a scene file (serialised in snake_case).

use serde::{Deserialize, Serialize};
use twin_estimation::ThresholdUpdate;

/// Threshold update model, as named in scenes and outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpdateModel {
    /// No threshold sensing.
    None,
    /// The paper's `R = 0` update at the recorded tick.
    Perfect,
    /// Clock-resolution-aware update (mid-tick, `R_t = ẏ² T_t²/12`).
    TimingAware,
}

impl UpdateModel {
    /// The estimation crate's update model of this scene choice.
    pub fn threshold_update(self) -> ThresholdUpdate {
        match self {
            Self::None => ThresholdUpdate::None,
            Self::Perfect => ThresholdUpdate::Perfect,
            Self::TimingAware => ThresholdUpdate::TimingAware,
        }
    }

    /// The name used in scene files, output paths and outputs: the
    /// estimation crate's ([`ThresholdUpdate::name`]), so there is one
    /// spelling of each.
    pub fn name(self) -> &'static str {
        self.threshold_update().name()
    }
}

/// The threshold sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdSensor {
    /// Crossings of the true angle on the fast clock (eq. 6), known at once.
    Ideal,
    /// Symmetric annular-sector electrode arrays with their peaks at the
    /// levels; the capacitance is read on the fast clock with noise and a peak
    /// detector emits late events.
    Capacitive,
}

/// Control law of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlKind {
    /// Open loop: the nominal-model feedforward.
    None,
    /// PD on the estimate.
    Pd,
    /// Proportional ILC.
    Ilc,
}

/// What a disturbance or hysteresis "fraction of the input" is a fraction of
/// (issue 12, question 1; docs/design.md, "Reference, feedforward and control").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputScale {
    /// `max |u_ff|`, the peak of the feedforward including its DC offset
    /// (6.3 V on Table I's axis): the default, as the twin has always read it.
    #[default]
    PeakInput,
    /// Half the feedforward's peak-to-peak, the AC drive amplitude (2.0 V on
    /// Table I's axis): the paper's "5 % of the input" read against the drive.
    DriveAmplitude,
}

/// The true plant the run loop steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The second-order modal axis of `[plant]` (default).
    #[default]
    Modal,
    /// The full rapier simulation of the stage, driven along rx.
    Rapier,
    /// The exactly discretised linearisation of the rapier model (12 states).
    Linearised,
}

/// A stage geometry preset of `twin_mechanics::stage::StageParams`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StagePreset {
    /// The simulation study's stage (rx ≈ 1.2 kHz, ζ = 0.05).
    #[default]
    PaperSimulation,
    /// The experimental prototype (rx ≈ 678 Hz, ζ = 0.018).
    Prototype,
}

/// An asymmetry knob swept by `[coupling]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CouplingKnob {
    /// Stiffness multiplier of leg 0 (the (+,+) leg); 1 = symmetric.
    LegStiffnessScale,
    /// Centre-of-mass offset along x [m]; 0 = symmetric.
    ComOffsetXM,
    /// Centre-of-mass offset along z [m]; 0 = symmetric.
    ComOffsetZM,
    /// In-plane misalignment of leg 0 [rad]; 0 = symmetric.
    LegMisalignmentRad,
}

impl CouplingKnob {
    /// The knob's name as spelled in scenes.
    pub fn name(self) -> &'static str {
        match self {
            Self::LegStiffnessScale => "leg_stiffness_scale",
            Self::ComOffsetXM => "com_offset_x_m",
            Self::ComOffsetZM => "com_offset_z_m",
            Self::LegMisalignmentRad => "leg_misalignment_rad",
        }
    }
}
