//! `[six_axis]`: the six-axis estimation study's scene section (its range
//! checks are in `validate`; the study itself is `crate::study::sixaxis`).

use serde::{Deserialize, Serialize};

use crate::scene::ControlKind;

/// An axis of the platform, as spelled in scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisName {
    /// Translation x.
    X,
    /// Translation y.
    Y,
    /// Translation z.
    Z,
    /// Rotation about x.
    Rx,
    /// Rotation about y.
    Ry,
    /// Rotation about z.
    Rz,
}

impl AxisName {
    /// Index in `[x, y, z, rx, ry, rz]`.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// `[six_axis]`: the six-axis estimation study (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SixAxisSection {
    /// Run the study (needs `stage.plant = "linearised"` or `"rapier"`).
    /// Default false.
    pub enabled: bool,
    /// The drives, one per drivable axis (at least one when enabled).
    pub drive: Vec<SixAxisDrive>,
    /// Threshold levels of every axis, as fractions of its range
    /// `[−a, a]`: level `−a + 2a f` (each `f` in (0, 1), distinct). Default
    /// `[0.2, 0.65]`, the paper's (Fig. 4: 0.2 and 0.65 of its range).
    pub threshold_fractions: Vec<f64>,
    /// Analog gain error of every axis's sensor (finite, > −1). Default 0.01.
    pub analog_gain_error: f64,
    /// Scale floor of an undriven axis, as a fraction of the smallest drive
    /// amplitude (in (0, 1]). Default 1e-3.
    pub undriven_floor_fraction: f64,
    /// Also run the coupled 12-state filter. Default true.
    pub coupled: bool,
    /// Control of the driven axes (module docs, "Closed loop"): `"none"`
    /// (open loop: the feedforward) or `"pd"` (per driven axis, a PD on that
    /// axis's own per-axis filter estimate). Absent (the default): open loop,
    /// and the summary has no tracking fields (the output of scenes written
    /// before the key). `"ilc"` is not implemented here and is rejected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlKind>,
}

impl Default for SixAxisSection {
    fn default() -> Self {
        Self {
            enabled: false,
            drive: Vec::new(),
            threshold_fractions: vec![0.2, 0.65],
            analog_gain_error: 0.01,
            undriven_floor_fraction: 1e-3,
            coupled: true,
            control: None,
        }
    }
}

/// `[[six_axis.drive]]`: one driven axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SixAxisDrive {
    /// `"x"`, `"y"`, `"z"`, `"rx"`, `"ry"` or `"rz"` (a drivable one).
    pub axis: AxisName,
    /// Motion amplitude `a` (the axis moves in `[−a, a]`) in axis units
    /// (module docs) [rad].
    pub amplitude_rad: f64,
    /// Slow samples per drive period (drive frequency `1 / (N_s T_s)`).
    /// Default `reference.samples_per_cycle`.
    #[serde(default)]
    pub samples_per_cycle: Option<u32>,
    /// PD proportional gain `K_p` of this axis [V per axis unit] (finite
    /// and at least 0). Default: `control.pd.kp_v_per_rad` scaled by
    /// `plant.gain_rad_per_v / g` (`g`: this axis's identified static gain
    /// along its pattern), the same loop gain as the one-axis PD, as
    /// `scenes/twin/stage.toml` scales the paper's gains.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp_v_per_rad: Option<f64>,
    /// PD derivative gain `K_d` [V·s per axis unit] (finite, >= 0). Default:
    /// `control.pd.kd_v_s_per_rad` scaled as `kp_v_per_rad`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd_v_s_per_rad: Option<f64>,
}
