//! Convergence of the rapier free decays to the linearisation, per mode,
//! against the rapier step, substeps and PGS iterations, with the physical
//! damping on and off; and the numerical damping per mode before and after
//! the `c − k h` compensation.
//!
//! `cargo run -p twin-mechanics --release --example mode_convergence -- [sim|proto]`
//!
//! Every number is a free decay of one linear mode (legs on their static
//! shapes, 1e-5 amplitude, 8 cycles or until the amplitude fell by 1e3)
//! fitted by second-order linear prediction (`stage::modes::fit_decay`),
//! against the linearisation of the same joints.
#![allow(clippy::print_stdout)]

use std::time::Instant;

use twin_mechanics::stage::modes::{AXIS_NAMES, rapier_free_decay};
use twin_mechanics::stage::{
    Linearisation, MultiAxisPlant, RapierConfig, RapierPlant, StageParams, modal_analysis,
};

/// Simulated seconds per wall second of `cfg` over 2000 driven ticks.
fn rate(params: &StageParams, cfg: &RapierConfig) -> Result<f64, Box<dyn std::error::Error>> {
    let mut plant = RapierPlant::new(params, cfg)?;
    let t0 = Instant::now();
    for k in 0..2000 {
        let v = if k % 100 < 50 { 1.0 } else { -1.0 };
        plant.advance_tick(&[v, v, -v, -v]);
    }
    Ok(2000.0 * cfg.tick_s() / t0.elapsed().as_secs_f64())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let params = if args.iter().any(|a| a == "proto") {
        StageParams::prototype()
    } else {
        StageParams::paper_simulation()
    };
    let base = RapierConfig::default();
    let lin = Linearisation::new(&params, &base)?;
    let modes = modal_analysis(&lin)?;
    println!(
        "modes: {}",
        modes
            .iter()
            .map(|m| format!(
                "{} {:.1} Hz ζ {:.4}",
                AXIS_NAMES[m.axis], m.freq_hz, m.damping_ratio
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );

    println!("\n## Δf/f and Δζ/ζ (rapier free decay / linearisation − 1), physical damping on");
    println!(
        "| dt µs | sub | h µs | PGS | comp | Δf/f x y z rx ry rz | Δζ/ζ x y z rx ry rz | max | × real time |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let runs: &[(f64, usize, usize, bool)] = &[
        (10e-6, 1, 8, true),
        (10e-6, 1, 32, true),
        (10e-6, 1, 128, true),
        (10e-6, 2, 8, true),
        (5e-6, 1, 32, true),
        (2e-6, 1, 4, true),
        (2e-6, 1, 8, true),
        (2e-6, 1, 32, true),
        (2e-6, 2, 8, true),
        (1e-6, 1, 8, true),
        (1e-6, 1, 32, true),
        (10e-6, 1, 8, false),
        (1e-6, 1, 32, false),
    ];
    for &(dt, sub, pgs, comp) in runs {
        let cfg = RapierConfig {
            step_s: dt,
            substeps: sub,
            pgs_iterations: pgs,
            compensate_numerical_damping: comp,
            ..base
        };
        let mut df = Vec::with_capacity(6);
        let mut dz = Vec::with_capacity(6);
        let mut worst: f64 = 0.0;
        for m in &modes {
            let fit = rapier_free_decay(&params, &cfg, &lin, m, 8.0)?;
            let (f, z) = (
                fit.freq_hz / m.freq_hz - 1.0,
                fit.damping_ratio / m.damping_ratio - 1.0,
            );
            worst = worst.max(f.abs());
            if comp {
                worst = worst.max(z.abs());
            }
            df.push(format!("{f:+.2e}"));
            dz.push(format!("{z:+.2e}"));
        }
        println!(
            "| {:.0} | {sub} | {:.1} | {pgs} | {} | {} | {} | {:.2e} | {:.3} |",
            dt * 1e6,
            cfg.substep_s() * 1e6,
            if comp { "c − kh" } else { "c" },
            df.join(" "),
            dz.join(" "),
            worst,
            rate(&params, &cfg)?
        );
    }

    println!(
        "\n## Physical damping off, uncompensated: Δf/f and numerical ζ / (ωh/2) \
         (backward-Euler theory: 1)"
    );
    println!("| dt µs | PGS | Δf/f x y z rx ry rz | ζ_num/(ωh/2) x y z rx ry rz |");
    println!("|---|---|---|---|");
    for &(dt, pgs) in &[(10e-6, 32), (2e-6, 32), (1e-6, 32)] {
        let cfg = RapierConfig {
            step_s: dt,
            pgs_iterations: pgs,
            compensate_numerical_damping: false,
            physical_damping: false,
            ..base
        };
        let mut df = Vec::with_capacity(6);
        let mut dz = Vec::with_capacity(6);
        for m in &modes {
            let fit = rapier_free_decay(&params, &cfg, &lin, m, 8.0)?;
            let w_h = std::f64::consts::TAU * m.freq_hz * cfg.substep_s();
            df.push(format!("{:+.2e}", fit.freq_hz / m.freq_hz - 1.0));
            dz.push(format!("{:.3}", fit.damping_ratio / (0.5 * w_h)));
        }
        println!(
            "| {:.0} | {pgs} | {} | {} |",
            dt * 1e6,
            df.join(" "),
            dz.join(" ")
        );
    }
    Ok(())
}
