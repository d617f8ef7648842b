//! Measures how rapier integrates the stage: modal frequencies and damping
//! from free decay against the linearisation, the numerical damping per
//! mode against step size and substeps with and without the `c − k h`
//! compensation, and the loop-closure convergence against PGS iterations.
//!
//! `cargo run -p twin-mechanics --release --example stage_damping -- [sim|proto] [quick]`
//!
//! Every number is a free decay of one linear mode (legs on their static
//! shapes, 1e-5 amplitude) fitted by second-order linear prediction
//! (`stage::modes::fit_decay`); the reference is the linearisation of the
//! same rapier joints (`Linearisation`, independent of rapier's solver).
#![allow(clippy::print_stdout)]

use std::time::Instant;

use twin_mechanics::stage::build::LegJoints;
use twin_mechanics::stage::modes::{AXIS_NAMES, rapier_free_decay};
use twin_mechanics::stage::{
    Linearisation, MultiAxisPlant, RapierConfig, RapierPlant, StageParams, modal_analysis,
};

/// Simulated seconds per wall second of `cfg`, over `steps` driven steps.
fn rate(
    params: &StageParams,
    cfg: &RapierConfig,
    steps: usize,
) -> Result<f64, Box<dyn std::error::Error>> {
    let mut plant = RapierPlant::new(params, cfg)?;
    let t0 = Instant::now();
    for k in 0..steps {
        let v = if k % 100 < 50 { 1.0 } else { -1.0 };
        plant.advance_tick(&[v, v, -v, -v]);
    }
    Ok(steps as f64 * cfg.tick_s() / t0.elapsed().as_secs_f64())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let proto = args.iter().any(|a| a == "proto");
    let quick = args.iter().any(|a| a == "quick");
    let params = if proto {
        StageParams::prototype()
    } else {
        StageParams::paper_simulation()
    };
    let base = RapierConfig::default();
    let lin = Linearisation::new(&params, &base)?;
    let modes = modal_analysis(&lin)?;
    let beta = twin_mechanics::stage::beam::damping_beta_s(&params)?;
    println!(
        "preset {}, {} joints per beam, β = {:.3} µs (compensated scheme stable for h ≤ 2β)",
        if proto {
            "prototype"
        } else {
            "paper_simulation"
        },
        params.segments_per_beam,
        beta * 1e6
    );

    println!(
        "\n## Modal table, default config (dt {:.0} µs, {} substep, {} PGS)",
        base.step_s * 1e6,
        base.substeps,
        base.pgs_iterations
    );
    println!("| mode | linear Hz | rapier Hz | Δf/f | linear ζ | rapier ζ | Δζ/ζ |");
    println!("|---|---|---|---|---|---|---|");
    for m in &modes {
        let fit = rapier_free_decay(&params, &base, &lin, m, 12.0)?;
        println!(
            "| {} | {:.2} | {:.2} | {:+.2e} | {:.5} | {:.5} | {:+.2e} |",
            AXIS_NAMES[m.axis],
            m.freq_hz,
            fit.freq_hz,
            fit.freq_hz / m.freq_hz - 1.0,
            m.damping_ratio,
            fit.damping_ratio,
            fit.damping_ratio / m.damping_ratio - 1.0
        );
    }

    println!(
        "\n## Numerical damping: (ζ_sim − ζ_linear)/ζ_linear per mode, % (uncompensated theory: h/β)"
    );
    println!("| dt µs | substeps | h µs | comp | h/β % | x | y | z | rx | ry | rz | rx Δf/f |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let steps: &[(f64, usize)] = if quick {
        &[(10e-6, 1)]
    } else {
        &[
            (2e-6, 1),
            (4e-6, 1),
            (8e-6, 1),
            (8e-6, 2),
            (16e-6, 1),
            (16e-6, 2),
        ]
    };
    for &(dt, sub) in steps {
        for comp in [false, true] {
            let cfg = RapierConfig {
                step_s: dt,
                substeps: sub,
                compensate_numerical_damping: comp,
                ..base
            };
            let h = cfg.substep_s();
            let mut cells = Vec::with_capacity(6);
            let mut rx_df = f64::NAN;
            for m in &modes {
                match rapier_free_decay(&params, &cfg, &lin, m, 12.0) {
                    Ok(fit) => {
                        cells.push(format!(
                            "{:+.2}",
                            100.0 * (fit.damping_ratio / m.damping_ratio - 1.0)
                        ));
                        if m.axis == 3 {
                            rx_df = fit.freq_hz / m.freq_hz - 1.0;
                        }
                    }
                    Err(e) => cells.push(format!("({e})")),
                }
            }
            println!(
                "| {:.0} | {sub} | {:.0} | {} | {:.1} | {} | {:+.2e} |",
                dt * 1e6,
                h * 1e6,
                if comp { "c − kh" } else { "c" },
                100.0 * h / beta,
                cells.join(" | "),
                rx_df
            );
        }
    }

    println!("\n## Leg solver convergence (rx free decay, Δf/f) and speed (× real time)");
    println!("| legs | joints/beam | dt µs | substeps | PGS | rx Hz | Δf/f | × real time |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut runs: Vec<(LegJoints, usize, f64, usize, usize)> = vec![
        (LegJoints::Multibody, 2, 8e-6, 1, 1),
        (LegJoints::Multibody, 2, 8e-6, 1, 2),
        (LegJoints::Multibody, 2, 8e-6, 1, 4),
        (LegJoints::Multibody, 2, 8e-6, 1, 8),
        (LegJoints::Multibody, 2, 8e-6, 1, 32),
        (LegJoints::Multibody, 2, 4e-6, 1, 8),
        (LegJoints::Multibody, 4, 8e-6, 1, 8),
    ];
    if !quick {
        runs.extend([
            (LegJoints::Impulse, 2, 8e-6, 8, 1),
            (LegJoints::Impulse, 2, 8e-6, 32, 1),
            (LegJoints::Impulse, 6, 8e-6, 8, 1),
            (LegJoints::Impulse, 6, 8e-6, 8, 4),
        ]);
    }
    for (legs, n, dt, sub, pgs) in runs {
        let mut p = params.clone();
        p.segments_per_beam = n;
        let cfg = RapierConfig {
            step_s: dt,
            substeps: sub,
            pgs_iterations: pgs,
            leg_joints: legs,
            ..base
        };
        let lin_n = Linearisation::new(&p, &cfg)?;
        let modes_n = modal_analysis(&lin_n)?;
        let fit = rapier_free_decay(&p, &cfg, &lin_n, &modes_n[3], 12.0);
        let (hz, df) = match fit {
            Ok(f) => (
                format!("{:.2}", f.freq_hz),
                format!("{:+.2e}", f.freq_hz / modes_n[3].freq_hz - 1.0),
            ),
            Err(e) => (format!("({e})"), "-".to_owned()),
        };
        println!(
            "| {legs:?} | {n} | {:.0} | {sub} | {pgs} | {hz} | {df} | {:.3} |",
            dt * 1e6,
            rate(&p, &cfg, 5_000)?
        );
    }
    Ok(())
}
