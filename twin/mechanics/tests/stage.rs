//! Checks of the six-axis stage against independent references.

use twin_mechanics::stage::beam::{Discretisation, platform_mass_matrix, platform_stiffness};
use twin_mechanics::stage::modes::{max_cross_participation, rapier_free_decay};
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
/// frequency of the linearisation within 1 % of beam theory (discretisation
/// error 1/(8n²) ≈ 0.35 % in frequency, leg mass ≈ 2 % of the platform's).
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

/// KNOWN FAILURE (see the crate report): the rapier free decay of the
/// x-rotation mode should agree with the linearisation within 1 %. It does
/// not: with leg segments ~3000× lighter than the platform, rapier's
/// projected Gauss–Seidel does not converge through the 12-joint chains in
/// the available iterations, and the legs behave ~80× too compliant.
#[test]
#[ignore = "rapier PGS does not converge on light-segment leg chains; see report"]
fn rapier_rotation_mode_matches_linearisation() {
    let params = StageParams::paper_simulation();
    let cfg = RapierConfig::default();
    let lin = Linearisation::new(&params, &cfg).expect("lin");
    let modes = modal_analysis(&lin).expect("modes");
    let fit = rapier_free_decay(&params, &cfg, &lin, &modes[3], 8.0).expect("fit");
    let rel = fit.freq_hz / modes[3].freq_hz - 1.0;
    assert!(
        rel.abs() < 0.01,
        "rapier {} Hz vs linear {} Hz",
        fit.freq_hz,
        modes[3].freq_hz
    );
}
