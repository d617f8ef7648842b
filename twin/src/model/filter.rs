//! The estimator configurations a scene implies: the 2-state threshold
//! filter, the gain-augmented filter, their initial states, and the
//! translation of detected crossings into the estimator's events.

use nalgebra::{SVector, Vector2};
use twin_estimation::augmented::{AugmentedConfig, NA};
use twin_estimation::kalman::Gaussian;
use twin_estimation::kalman::Row;
use twin_estimation::threshold::AxisFilterConfig;
use twin_estimation::{ContinuousModel, EstimationError, ThresholdEvent};
use twin_sensors::Crossing;

use crate::model::axis::axis_filter_config;
use crate::model::derived::Derived;
use crate::scene::{Scene, UpdateModel};

/// The estimator's event for a detected crossing.
pub fn threshold_event(c: &Crossing) -> ThresholdEvent {
    ThresholdEvent {
        tick: c.tick,
        sensor: c.sensor as u32,
        level: c.level_rad,
        direction: c.direction.code(),
    }
}

/// The filter configuration of a scene.
pub fn filter_config(s: &Scene, d: &Derived, update: UpdateModel) -> AxisFilterConfig<2, 1> {
    let update = faulty_update(s, update);
    axis_filter_config(
        d.filter_model,
        d.tick_s,
        s.timing.ticks_per_sample,
        d.filter_analog_noise_std_rad,
        update.threshold_update(),
    )
}

/// The update the filter runs: `update`, unless `[fault]` replaces the
/// timing-aware one by the perfect one (testing `twin check` only).
fn faulty_update(s: &Scene, update: UpdateModel) -> UpdateModel {
    if s.fault.timing_aware_as_perfect && update == UpdateModel::TimingAware {
        UpdateModel::Perfect
    } else {
        update
    }
}

/// The filter's initial state: at the reference's start, at rest (where the
/// stage starts), plus `filter.initial_*_error_fraction`.
pub fn initial_estimate(d: &Derived) -> Gaussian<2> {
    Gaussian {
        x: Vector2::new(d.reference_rad[0] + d.initial_error[0], d.initial_error[1]),
        p: d.initial_cov,
    }
}

/// The input-bias filter's configuration of a scene (`filter.estimate_input_bias`):
/// the believed axis with the bias `b` as a third state.
///
/// # Errors
/// A walk PSD the model rejects (validation already excludes it).
pub fn input_bias_config(
    s: &Scene,
    d: &Derived,
    update: UpdateModel,
) -> Result<AxisFilterConfig<3, 1>, EstimationError> {
    let model =
        ContinuousModel::with_input_bias(&d.filter_model, s.filter.input_bias_walk_psd_v2_per_s)?;
    Ok(AxisFilterConfig {
        model,
        tick_s: d.tick_s,
        ticks_per_sample: s.timing.ticks_per_sample,
        c_analog: Row::<3>::new(1.0, 0.0, 0.0),
        r_analog: d.filter_analog_noise_std_rad.powi(2),
        c_threshold: Row::<3>::new(1.0, 0.0, 0.0),
        update: update.threshold_update(),
    })
}

/// The input-bias filter's initial state: [`initial_estimate`] with `b = 0`,
/// `σ_b = filter.initial_input_bias_std_fraction` × peak input, uncorrelated.
pub fn initial_input_bias(s: &Scene, d: &Derived) -> Gaussian<3> {
    let two = initial_estimate(d);
    let mut p = nalgebra::SMatrix::<f64, 3, 3>::zeros();
    p.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.p);
    p[(2, 2)] = (s.filter.initial_input_bias_std_fraction * d.peak_input_v).powi(2);
    Gaussian {
        x: nalgebra::Vector3::new(two.x[0], two.x[1], 0.0),
        p,
    }
}

/// The hysteresis filter's configuration of a scene
/// (`filter.estimate_hysteresis`): the believed axis with the input bias `b`
/// and eq. 2's offset `z` as third and fourth states.
///
/// # Errors
/// A walk PSD the model rejects (validation already excludes it).
pub fn hysteresis_config(
    s: &Scene,
    d: &Derived,
    update: UpdateModel,
) -> Result<AxisFilterConfig<4, 1>, EstimationError> {
    let model = ContinuousModel::with_input_bias_and_hysteresis(
        &d.filter_model,
        s.filter.input_bias_walk_psd_v2_per_s,
        s.filter.hysteresis_walk_psd_v2_per_s,
    )?;
    Ok(AxisFilterConfig {
        model,
        tick_s: d.tick_s,
        ticks_per_sample: s.timing.ticks_per_sample,
        c_analog: Row::<4>::new(1.0, 0.0, 0.0, 0.0),
        r_analog: d.filter_analog_noise_std_rad.powi(2),
        c_threshold: Row::<4>::new(1.0, 0.0, 0.0, 0.0),
        update: update.threshold_update(),
    })
}

/// The hysteresis filter's initial state: [`initial_input_bias`] with
/// `z = 0`, `σ_z = filter.initial_hysteresis_std_fraction` × peak input,
/// uncorrelated.
pub fn initial_hysteresis(s: &Scene, d: &Derived) -> Gaussian<4> {
    let three = initial_input_bias(s, d);
    let mut p = nalgebra::SMatrix::<f64, 4, 4>::zeros();
    p.fixed_view_mut::<3, 3>(0, 0).copy_from(&three.p);
    p[(3, 3)] = (s.filter.initial_hysteresis_std_fraction * d.peak_input_v).powi(2);
    Gaussian {
        x: nalgebra::Vector4::new(three.x[0], three.x[1], three.x[2], 0.0),
        p,
    }
}

/// The gain-augmented filter's configuration of a scene.
pub fn augmented_config(s: &Scene, d: &Derived, update: UpdateModel) -> AugmentedConfig {
    let update = faulty_update(s, update);
    AugmentedConfig {
        axis: d.filter_model,
        gain_walk_psd_per_s: s.filter.gain_walk_psd_per_s,
        offset_walk_psd_rad2_per_s: s.filter.offset_walk_psd_rad2_per_s,
        tick_s: d.tick_s,
        ticks_per_sample: s.timing.ticks_per_sample,
        r_analog: d.filter_analog_noise_std_rad.powi(2),
        update: update.threshold_update(),
    }
}

/// The augmented filter's initial state: [`initial_estimate`] with the
/// nominal gain 1 and offset 0, `σ_γ = filter.initial_gain_std`,
/// `σ_β = filter.initial_offset_std_fraction` × amplitude, uncorrelated.
pub fn initial_augmented(s: &Scene, d: &Derived) -> Gaussian<NA> {
    let two = initial_estimate(d);
    let mut x = SVector::<f64, NA>::zeros();
    x[0] = two.x[0];
    x[1] = two.x[1];
    x[2] = 1.0;
    let mut p = nalgebra::SMatrix::<f64, NA, NA>::zeros();
    p.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.p);
    p[(2, 2)] = s.filter.initial_gain_std.powi(2);
    p[(3, 3)] = (s.filter.initial_offset_std_fraction * d.amplitude_rad).powi(2);
    Gaussian { x, p }
}
