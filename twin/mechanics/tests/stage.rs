//! Checks of the six-axis stage against independent references.
// The tests print the per-mode numbers they check (see them with `--nocapture`).
#![allow(clippy::print_stdout)]

use twin_mechanics::stage::beam::{
    Discretisation, LegGeom, SectionProps, damping_beta_s, leg_compliance, platform_mass_matrix,
    platform_stiffness,
};
use twin_mechanics::stage::modes::{AXIS_NAMES, max_cross_participation, rapier_free_decay};
use twin_mechanics::stage::{
    LinearPlant, Linearisation, MultiAxisPlant, RapierConfig, RapierPlant, StageParams,
    modal_analysis,
};

fn asymmetric() -> StageParams {
    let mut p = StageParams::paper_simulation();
    p.asymmetry.leg_stiffness_scale = [1.03, 1.0, 0.98, 1.0];
    p.asymmetry.com_offset_m = [20e-6, -10e-6, 50e-6];
    p.asymmetry.leg_misalignment_rad = [0.01, 0.0, -0.005, 0.0];
    p
}

/// The rapier model's statics (FD Jacobians of rapier's joint measures +
/// exact static condensation) against the closed-form unit-load compliance
/// of the same rigid-element chain: two independent computations.
#[test]
fn linearised_stiffness_matches_unit_load_chain() {
    for params in [StageParams::paper_simulation(), asymmetric()] {
        let lin = Linearisation::new(&params, &RapierConfig::default()).expect("linearises");
        let k_beam = platform_stiffness(&params, Discretisation::Chain(params.segments_per_beam))
            .expect("beam stiffness");
        for i in 0..6 {
            for j in 0..6 {
                let scale = (k_beam[(i, i)] * k_beam[(j, j)]).sqrt();
                let err = (lin.stiffness[(i, j)] - k_beam[(i, j)]).abs() / scale;
                assert!(
                    err < 1e-6,
                    "K[{i}][{j}] = {} vs unit-load {}: FD step 1 nm / 1 µrad gives \
                     truncation ~1e-10 and rounding ~1e-9, so 1e-6 is generous",
                    lin.stiffness[(i, j)],
                    k_beam[(i, j)]
                );
            }
        }
    }
}

/// Rigid-element chain vs continuous Euler–Bernoulli beams: the x-rotation
/// frequency of the linearisation within 1 % of beam theory (the Gauss-
/// lumped chain's statics are exact; the legs' mass, ≈ 2 % of the
/// platform's and absent from the massless-leg beam model, lowers it by
/// ≈ 0.7 %).
#[test]
fn rotation_mode_matches_beam_theory() {
    for params in [StageParams::paper_simulation(), StageParams::prototype()] {
        let lin = Linearisation::new(&params, &RapierConfig::default()).expect("linearises");
        let modes = modal_analysis(&lin).expect("modes");
        let k = platform_stiffness(&params, Discretisation::Continuous).expect("beam");
        let m = platform_mass_matrix(&params);
        let f_beam = (k[(3, 3)] / m[(3, 3)]).sqrt() / std::f64::consts::TAU;
        let rel = modes[3].freq_hz / f_beam - 1.0;
        assert!(
            rel.abs() < 0.01,
            "rx {} Hz vs beam {} Hz",
            modes[3].freq_hz,
            f_beam
        );
        let zeta_rel = modes[3].damping_ratio / params.damping_ratio_rx - 1.0;
        assert!(
            zeta_rel.abs() < 0.01,
            "ζ_rx {} vs target {}: β was set from the chain's own ω_rx, leg mass shifts ω by < 1 %",
            modes[3].damping_ratio,
            params.damping_ratio_rx
        );
    }
}

/// Mirror symmetry makes the six DOF distinct representations: the only
/// coupling left is rounding. The asymmetric knobs must create coupling.
#[test]
fn participation_symmetric_vs_asymmetric() {
    let cfg = RapierConfig::default();
    let sym =
        modal_analysis(&Linearisation::new(&StageParams::paper_simulation(), &cfg).expect("lin"))
            .expect("modes");
    let c_sym = max_cross_participation(&sym);
    assert!(
        c_sym < 1e-6,
        "symmetric stage cross participation {c_sym:e}"
    );
    let asym =
        modal_analysis(&Linearisation::new(&asymmetric(), &cfg).expect("lin")).expect("modes");
    let c_asym = max_cross_participation(&asym);
    assert!(
        c_asym > 1e-6,
        "asymmetric stage must couple axes (3 % stiffness mismatch, 50 µm CoM offset): {c_asym:e}"
    );
}

/// The exact discretisation of an undamped model is a symplectic, energy-
/// preserving map: E = ½q̇ᵀMq̇ + ½qᵀKq stays constant up to rounding.
#[test]
fn undamped_linear_plant_conserves_energy() {
    let params = StageParams::paper_simulation();
    let lin = Linearisation::new(&params, &RapierConfig::default()).expect("lin");
    let undamped = Linearisation::from_matrices(
        lin.mass,
        lin.stiffness,
        nalgebra::Matrix6::zeros(),
        lin.actuation,
    );
    let mut plant = LinearPlant::new(&undamped, 1.0e-5).expect("plant");
    plant.set_state(&[1e-7, -2e-7, 3e-7, 1e-5, -2e-5, 3e-6], &[0.0; 6]);
    let energy = |p: &LinearPlant| {
        let q = nalgebra::Vector6::from_column_slice(&p.pose());
        let v = nalgebra::Vector6::from_column_slice(&p.velocity());
        0.5 * (v.dot(&(undamped.mass * v)) + q.dot(&(undamped.stiffness * q)))
    };
    let e0 = energy(&plant);
    for _ in 0..100_000 {
        plant.advance_tick(&[0.0; 4]);
    }
    let drift = (energy(&plant) / e0 - 1.0).abs();
    assert!(
        drift < 1e-9,
        "energy drift {drift:e} over 1e5 ticks: Φ is exact to ~1e-15 per tick, rounding accumulates ~√n"
    );
}

/// A constant drive settles to the static gain K⁻¹B u (closed form).
#[test]
fn linear_plant_settles_to_static_gain() {
    let params = StageParams::prototype();
    let lin = Linearisation::new(&params, &RapierConfig::default()).expect("lin");
    let mut plant = LinearPlant::new(&lin, 1.0e-5).expect("plant");
    let u = [1.0, 0.5, -1.0, -0.25];
    // Slowest decay: z mode, ζω ≈ 0.006·2π·220 ≈ 8/s... use 2 s ≫ 1/(ζω).
    for _ in 0..200_000 {
        plant.advance_tick(&u);
    }
    let g = lin.static_gain().expect("gain");
    let expected = g * nalgebra::Vector4::from_column_slice(&u);
    for i in 0..6 {
        let scale = expected.amax();
        assert!(
            (plant.pose()[i] - expected[i]).abs() < 1e-6 * scale,
            "axis {i}: {} vs K⁻¹Bu {}",
            plant.pose()[i],
            expected[i]
        );
    }
}

/// Same inputs ⇒ bit-identical trajectories (single-threaded rapier).
#[test]
fn rapier_and_linear_plants_are_deterministic() {
    let params = asymmetric();
    let cfg = RapierConfig::default();
    let run_rapier = || {
        let mut p = RapierPlant::new(&params, &cfg).expect("plant");
        let mut out = Vec::new();
        for k in 0..300 {
            let v = if k < 100 { 1.0 } else { -0.5 };
            p.advance_tick(&[v, -v, v, 0.3]);
            out.push((p.pose(), p.velocity()));
        }
        out
    };
    let a = run_rapier();
    let b = run_rapier();
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x.0.map(f64::to_bits) == y.0.map(f64::to_bits)
                && x.1.map(f64::to_bits) == y.1.map(f64::to_bits))
    );
    assert!(
        a.iter().any(|x| x.0[3] != 0.0),
        "the drive must move the platform"
    );
    let lin = Linearisation::new(&params, &cfg).expect("lin");
    let run_lin = || {
        let mut p = LinearPlant::new(&lin, 1e-5).expect("plant");
        (0..300)
            .map(|_| {
                p.advance_tick(&[1.0, 0.0, -1.0, 0.0]);
                p.pose()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run_lin(), run_lin());
}

/// The rapier free decay of every mode against the linearisation of the
/// same joints (two independent computations: rapier's time stepping vs FD
/// Jacobians + exact static condensation + a symmetric eigensolve). rx
/// (the paper's axis), z and ry — the out-of-plane modes — within 1 % in
/// frequency and damping ratio: the compensated scheme's own errors are
/// `(ωh)²/24 ≈ 2.3e-4` and `ζωh ≈ 4e-3` at rx (h = 10 µs), and the
/// loop-closure splitting measured −0.18 % (examples/stage_damping.rs). The
/// in-plane modes x, y, rz load the loop closures in their coupled in-plane
/// rows, which converge more slowly: measured −1.4 %, −3.6 %, −5.2 % in
/// frequency and −0.8 %, −4.0 %, −7.2 % in ζ; held to 10 % here.
#[test]
fn rapier_rotation_mode_matches_linearisation() {
    let params = StageParams::paper_simulation();
    let cfg = RapierConfig::default();
    let lin = Linearisation::new(&params, &cfg).expect("lin");
    let modes = modal_analysis(&lin).expect("modes");
    for m in &modes {
        let fit = rapier_free_decay(&params, &cfg, &lin, m, 8.0).expect("fit");
        let df = fit.freq_hz / m.freq_hz - 1.0;
        let dz = fit.damping_ratio / m.damping_ratio - 1.0;
        println!(
            "{}: linear {:.2} Hz ζ {:.5}, rapier {:.2} Hz ζ {:.5} ({df:+.2e}, {dz:+.2e})",
            AXIS_NAMES[m.axis], m.freq_hz, m.damping_ratio, fit.freq_hz, fit.damping_ratio
        );
        let tol = if matches!(m.axis, 2..=4) { 0.01 } else { 0.10 };
        assert!(
            df.abs() < tol && dz.abs() < tol,
            "{}: rapier {} Hz ζ {} vs linear {} Hz ζ {}: tolerance {tol} \
             (1 % out of plane; in-plane closure convergence measured ≤ 7.2 %)",
            AXIS_NAMES[m.axis],
            fit.freq_hz,
            fit.damping_ratio,
            m.freq_hz,
            m.damping_ratio
        );
    }
}

/// Amplitude and phase of `y` at angular frequency `w` \[rad/s\] sampled at
/// times `t` (least-squares projection onto sin and cos over whole cycles).
fn amplitude_phase(t: &[f64], y: &[f64], w: f64) -> (f64, f64) {
    let (mut s, mut c, mut ss, mut cc, mut sc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (ti, yi) in t.iter().zip(y) {
        let (si, ci) = (w * ti).sin_cos();
        s += yi * si;
        c += yi * ci;
        ss += si * si;
        cc += ci * ci;
        sc += si * ci;
    }
    let det = ss * cc - sc * sc;
    let a = (s * cc - c * sc) / det;
    let b = (c * ss - s * sc) / det;
    (a.hypot(b), b.atan2(a))
}

/// A small sinusoidal leg drive at the rx resonance (the rx voltage
/// pattern `[1, 1, −1, −1]`, 10 mV): the rapier plant and the exactly
/// discretised linear plant, fed the same ZOH samples, agree on the rx
/// amplitude within 3 % and phase within 3°. The phase slope at resonance
/// is `1/(ζ f)` per unit frequency, so rapier's −0.18 % rx frequency error
/// moves the phase by ≲ 2° (measured 0.25°). The amplitude differs by a measured −2.1 %,
/// independent of step (2–10 µs) and PGS count: the piezo moment also loads
/// the knee bodies, which drives the legs' own dynamics (first leg modes at
/// a few kHz), while the linearisation keeps the legs on their static
/// (Guyan) shapes; the effect scales as `(ω/ω_leg)²` — at `0.1 f_rx` the
/// two plants agree to 5e-4. 3 % covers it with margin.
#[test]
fn forced_response_rapier_matches_linear() {
    let params = StageParams::paper_simulation();
    let cfg = RapierConfig::default();
    let lin = Linearisation::new(&params, &cfg).expect("lin");
    let modes = modal_analysis(&lin).expect("modes");
    let w = std::f64::consts::TAU * modes[3].freq_hz;
    let tick_s = cfg.tick_s();
    let mut rapier = RapierPlant::new(&params, &cfg).expect("rapier");
    let mut linear = LinearPlant::new(&lin, tick_s).expect("linear");
    // 8 decay times 1/(ζω) ≈ 2.7 ms settle the transient to e⁻⁸; then
    // 6 whole cycles are fitted.
    let settle = (8.0 / (modes[3].damping_ratio * w) / tick_s).ceil() as u64;
    let cycle_ticks = 1.0 / (modes[3].freq_hz * tick_s);
    let fit_ticks = (6.0 * cycle_ticks).round() as u64;
    let (mut t, mut yr, mut yl) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..settle + fit_ticks {
        let v = 0.01 * (w * k as f64 * tick_s).sin();
        let u = [v, v, -v, -v];
        rapier.advance_tick(&u);
        linear.advance_tick(&u);
        if k >= settle {
            t.push((k + 1) as f64 * tick_s);
            yr.push(rapier.pose()[3]);
            yl.push(linear.pose()[3]);
        }
    }
    let (ar, pr) = amplitude_phase(&t, &yr, w);
    let (al, pl) = amplitude_phase(&t, &yl, w);
    println!(
        "rx at {:.2} Hz: rapier {ar:.4e} rad ∠{pr:.4}, linear {al:.4e} rad ∠{pl:.4}",
        modes[3].freq_hz
    );
    assert!(al > 1e-7, "the drive must move rx: {al:e} rad");
    assert!(
        (ar / al - 1.0).abs() < 0.03,
        "rx amplitude rapier {ar:e} vs linear {al:e}: 3 % (Guyan leg shapes vs leg dynamics, ≈ 2.1 %)"
    );
    let dphi =
        (pr - pl + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    assert!(
        dphi.abs() < 3.0_f64.to_radians(),
        "rx phase rapier {pr} vs linear {pl} rad: 3° (≲ 2° from the 0.18 % frequency error)"
    );
}

/// Gauss-lumped rigid-element chain vs the continuous beam (Simpson's rule,
/// exact for the quadratic integrand): the compliances agree to rounding
/// for any n ≥ 2, which the midpoint chain (error 1/(4n²)) did not.
#[test]
fn gauss_lumped_chain_equals_continuous_beam() {
    let params = StageParams::paper_simulation();
    let sec = SectionProps::new(&params.section);
    for k in 0..4 {
        let leg = LegGeom::new(&params, k);
        let c = leg_compliance(&leg, &sec, Discretisation::Continuous);
        for n in [2, 3, 5] {
            let cn = leg_compliance(&leg, &sec, Discretisation::Chain(n));
            let err = (cn - c).amax() / c.amax();
            assert!(
                err < 1e-12,
                "leg {k}, n = {n}: relative compliance error {err:e}; Gauss–Legendre with n ≥ 2 \
                 is exact for the quadratic integrand, so only rounding (~1e-15) remains"
            );
        }
    }
}

/// A compensated step beyond the stability bound h ≤ 2β is refused.
#[test]
fn compensated_unstable_step_is_refused() {
    let params = StageParams::prototype();
    let beta = damping_beta_s(&params).expect("beta");
    let cfg = RapierConfig {
        step_s: 2.5 * beta,
        ..RapierConfig::default()
    };
    assert!(
        RapierPlant::new(&params, &cfg).is_err(),
        "h = 2.5β > 2β must be refused"
    );
    let ok = RapierConfig {
        compensate_numerical_damping: false,
        ..cfg
    };
    assert!(
        RapierPlant::new(&params, &ok).is_ok(),
        "uncompensated is unconditionally stable"
    );
}
