//! Prints the stage's modal table, participation and numerical damping.
//!
//! `cargo run -p twin-mechanics --release --example stage_report -- [sim|proto] [asym]`
#![allow(clippy::print_stdout)]

use std::time::Instant;

use twin_mechanics::stage::beam::{Discretisation, SectionProps, platform_stiffness};
use twin_mechanics::stage::modes::{AXIS_NAMES, beam_theory_hz, max_cross_participation};
use twin_mechanics::stage::{
    Linearisation, RapierConfig, StageParams, modal_analysis, modal_table,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mut params = if args.iter().any(|a| a == "proto") {
        StageParams::prototype()
    } else {
        StageParams::paper_simulation()
    };
    if args.iter().any(|a| a == "asym") {
        params.asymmetry.leg_stiffness_scale = [1.03, 1.0, 0.98, 1.0];
        params.asymmetry.com_offset_m = [20e-6, -10e-6, 50e-6];
        params.asymmetry.leg_misalignment_rad = [0.01, 0.0, -0.005, 0.0];
    }
    let config = RapierConfig::default();
    let sec = SectionProps::new(&params.section);
    println!("section: {sec:?}");
    let kc = platform_stiffness(&params, Discretisation::Continuous)?;
    println!(
        "K_beam diag: {:?}",
        (0..6).map(|i| kc[(i, i)]).collect::<Vec<_>>()
    );
    println!("beam-theory hz: {:?}", beam_theory_hz(&params)?);
    let t0 = Instant::now();
    let lin = Linearisation::new(&params, &config)?;
    println!(
        "linearise: {:.2} s, settle residual {:.2e}",
        t0.elapsed().as_secs_f64(),
        lin.settle_residual
    );
    println!(
        "K diag: {:?}",
        (0..6).map(|i| lin.stiffness[(i, i)]).collect::<Vec<_>>()
    );
    println!("static gain rad/V: {:?}", lin.static_gain()?);
    let modes = modal_analysis(&lin)?;
    println!("participation (row = mode, col = axis):");
    for m in &modes {
        println!(
            "  {:>2} {:8.2} Hz  {}",
            AXIS_NAMES[m.axis],
            m.freq_hz,
            m.participation
                .iter()
                .map(|p| format!("{p:9.2e}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    println!(
        "max cross participation {:.3e}",
        max_cross_participation(&modes)
    );
    let t0 = Instant::now();
    let rows = modal_table(&params, &config, &lin, 12.0)?;
    println!("modal table ({:.1} s):", t0.elapsed().as_secs_f64());
    println!(
        "(numerical ζ before compensation: free decay with physical damping and compensation \
         off; after: sim_zeta − linear_zeta under the config, compensation {})",
        if config.compensate_numerical_damping {
            "on"
        } else {
            "off"
        }
    );
    println!(
        "axis  linear_hz  linear_zeta  sim_hz  sim_zeta  num_zeta_uncomp  num_zeta_left  (sim/lin-1)"
    );
    for r in rows {
        println!(
            "{:>4} {:10.3} {:10.5} {:10.3} {:10.5} {:10.5} {:+10.5} {:+.2e}",
            AXIS_NAMES[r.axis],
            r.linear_hz,
            r.linear_zeta,
            r.sim_hz,
            r.sim_zeta,
            r.numerical_zeta,
            r.residual_numerical_zeta,
            r.sim_hz / r.linear_hz - 1.0
        );
    }
    // Speed: simulated seconds per wall second.
    let mut rp = twin_mechanics::stage::RapierPlant::new(&params, &config)?;
    let ticks = 5_000;
    let t0 = Instant::now();
    for k in 0..ticks {
        let v = if k % 100 < 50 { 1.0 } else { -1.0 };
        twin_mechanics::stage::MultiAxisPlant::advance_tick(&mut rp, &[v, v, -v, -v]);
    }
    let rapier_rate = ticks as f64 * config.tick_s() / t0.elapsed().as_secs_f64();
    let mut lp = twin_mechanics::stage::LinearPlant::new(&lin, config.tick_s())?;
    let ticks = 2_000_000;
    let t0 = Instant::now();
    for k in 0..ticks {
        let v = if k % 100 < 50 { 1.0 } else { -1.0 };
        twin_mechanics::stage::MultiAxisPlant::advance_tick(&mut lp, &[v, v, -v, -v]);
    }
    let lin_rate = ticks as f64 * config.tick_s() / t0.elapsed().as_secs_f64();
    println!(
        "speed (tick {:.1e} s): rapier {rapier_rate:.4}x real time, linear {lin_rate:.0}x real time (final rx {:.3e})",
        config.tick_s(),
        twin_mechanics::stage::MultiAxisPlant::pose(&lp)[3]
    );
    Ok(())
}
