//! Timing error of capacitive peak events vs readout SNR (both paper
//! arrays, default sweep: 0–1° at 1 kHz, 1 MHz fast clock).
//!
//! `cargo run -p twin-sensors --release --example peak_timing [trials] [fit_half_width_ticks]`
//! The study itself is in `study.rs` (module docs there).
#![allow(clippy::print_stdout)]

mod study;

use rand::SeedableRng;
use study::{SweepScenario, timing_error_vs_snr};
use twin_sensors::{ElectrodeArray, PeakDetectorConfig};

fn main() -> Result<(), twin_sensors::SensorError> {
    let trials: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let snrs = [
        f64::INFINITY,
        10_000.0,
        3000.0,
        1000.0,
        300.0,
        100.0,
        30.0,
        10.0,
    ];
    let scenario = SweepScenario::default();
    let mut config = PeakDetectorConfig::default();
    if let Some(p) = std::env::args().nth(2).and_then(|s| s.parse().ok()) {
        config.fit_half_width_ticks = p;
    }
    println!(
        "sweep {:.2}°±{:.2}° at {} Hz, T_t = {} µs, {} cycles × {trials} trials; M = {}, P = {}",
        scenario.centre_rad.to_degrees(),
        scenario.amplitude_rad.to_degrees(),
        scenario.frequency_hz,
        scenario.tick_s * 1e6,
        scenario.cycles,
        config.smoothing_ticks,
        config.fit_half_width_ticks
    );
    for array in ElectrodeArray::paper_pair() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2015);
        let rows = timing_error_vs_snr(&array, &config, &scenario, &snrs, trials, &mut rng)?;
        println!("\narray θp = {:.2}°", array.peak_angle_rad.to_degrees());
        println!(
            "{:>8} {:>9} {:>8} {:>6} {:>6} {:>6} {:>5} {:>4} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "SNR",
            "σ [aF]",
            "h [aF]",
            "true",
            "events",
            "match",
            "rej",
            "dir",
            "mean[tk]",
            "rms[tk]",
            "stated",
            "rmsInt",
            "max[tk]",
            "late[tk]"
        );
        for r in rows {
            println!(
                "{:>8.0} {:>9.1} {:>8.0} {:>6} {:>6} {:>6} {:>5} {:>4} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.2} {:>9.1}",
                r.snr,
                r.noise_std_f * 1e18,
                r.hysteresis_f * 1e18,
                r.true_crossings,
                r.events,
                r.matched,
                r.rejected,
                r.wrong_direction,
                r.mean_error_ticks,
                r.rms_error_ticks,
                r.rms_stated_std_ticks,
                r.rms_tick_error_ticks,
                r.max_abs_error_ticks,
                r.mean_latency_ticks
            );
        }
    }
    Ok(())
}
