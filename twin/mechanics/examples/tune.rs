//! Bisects the leg silicon thickness for a target x-rotation frequency.
#![allow(clippy::print_stdout)]
use twin_mechanics::stage::StageParams;
use twin_mechanics::stage::beam::{Discretisation, rotation_x_rad_s};
use twin_mechanics::stage::modes::beam_theory_hz;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap_or(0.0))
        .collect();
    let mut p = StageParams::paper_simulation();
    p.section.width_m = a[1];
    p.shin_length_m = a[2];
    p.thigh_length_m = a[3];
    p.section.pzt.thickness_m = a[4];
    let (mut lo, mut hi) = (1e-6, 200e-6);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        p.section.silicon.thickness_m = mid;
        let f = rotation_x_rad_s(&p, Discretisation::Continuous)? / std::f64::consts::TAU;
        if f > a[0] { hi = mid } else { lo = mid }
    }
    println!("t_si = {:.3} um, hz = {:?}", lo * 1e6, beam_theory_hz(&p)?);
    Ok(())
}
