//! The virtual gyro payload a scene describes (`[gyro]`).

use twin_sensors::Gyro3;

use crate::scene::Scene;

/// The three-axis gyro of `s` (`[gyro]`, the same for all three axes).
pub fn gyro3(s: &Scene) -> Gyro3 {
    let g = &s.gyro;
    Gyro3 {
        scale_v_per_rad_s: [g.scale_v_per_rad_s; 3],
        bias_v: [g.bias_v; 3],
        noise_density_v_per_sqrt_hz: [g.noise_density_v_per_sqrt_hz; 3],
        bandwidth_hz: g.bandwidth_hz,
        sample_rate_hz: g.sample_rate_hz,
        clock_ppm: g.clock_ppm,
        cross_axis: g.cross_axis,
        misalignment_rad: g.misalignment_rad,
        ..Gyro3::default()
    }
}
