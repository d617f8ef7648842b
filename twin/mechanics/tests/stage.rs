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

/// `RapierPlant::settle` leaves the plant at rest on the linearisation's
/// static pose `K⁻¹Bu` of the held voltages (a second computation: the
/// finite-difference statics), with the tick still at 0.
#[test]
fn rapier_plant_settles_to_static_pose_without_ticking() {
    let params = StageParams::paper_simulation();
    let cfg = RapierConfig::default();
    let lin = Linearisation::new(&params, &cfg).expect("lin");
    let mut plant = RapierPlant::new(&params, &cfg).expect("plant");
    let u = [1.0, 1.0, -1.0, -1.0];
    // rx: ζω ≈ 0.05·2π·1190 ≈ 370/s; z (barely excited by this pattern):
    // ≈ 40/s. 20 ms ramp + 80 ms hold ≫ 1/(ζω) of rx.
    plant.settle(&u, 2_000, 8_000);
    assert_eq!(plant.tick(), 0);
    let g = lin.static_gain().expect("gain");
    let expected = g * nalgebra::Vector4::from_column_slice(&u);
    let scale = expected.amax();
    let (q, v) = (plant.pose(), plant.velocity());
    for i in 0..6 {
        println!(
            "axis {i}: {:+.6e} vs K⁻¹Bu {:+.6e}, rate {:+.3e}",
            q[i], expected[i], v[i]
        );
        assert!(
            (q[i] - expected[i]).abs() < 2e-3 * scale,
            "axis {i}: {} vs K⁻¹Bu {}",
            q[i],
            expected[i]
        );
        // At rest: rate below 1e-3 of the static pose per rx period.
        assert!(
            v[i].abs() < 1e-3 * scale * 2.0 * std::f64::consts::PI * 1190.0,
            "axis {i} rate {}",
            v[i]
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
/// Jacobians + exact static condensation + a symmetric eigensolve), at the
/// default config (10 µs step, 1 substep, 8 PGS iterations). rx (the
/// paper's axis), z and ry — the out-of-plane modes — within 1 % in
/// frequency and damping ratio. The in-plane modes x, y, rz are off by
/// −1.4 %, −3.6 %, −5.2 % in frequency and −0.8 %, −4.0 %, −7.2 % in ζ at
/// this config, for two measured reasons (`examples/mode_convergence.rs`):
/// 8 PGS iterations do not converge their loop closures (32 do: −0.44 %,
/// −0.88 %, −3.9 %; 128 give the same), and the remaining error is first
/// order in the substep, ≈ −0.4…0.5 ζ ω h in both f and ζ (rz: ζ = 0.25,
/// ωh = 0.38), present only with the physical damping on (off, the error
/// is the backward-Euler `−(5/24)(ωh)²`). Held to 10 % here;
/// [`all_six_modes_within_one_percent_at_1us_substep`] checks all six at
/// 1 %.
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

/// All six modes of both presets, rapier free decay against the
/// linearisation, within 1 % in frequency and damping ratio at a 1 µs
/// substep (2 µs steps, 2 substeps, 8 PGS iterations; 0.03× real time).
/// The first-order error ≈ −0.5 ζ ω h (see above) predicts ≤ 0.5 % for rz
/// of the simulation preset (ζ ω h = 9.7e-3); measured worst −0.52 % (rz
/// frequency), prototype −0.19 %.
#[test]
fn all_six_modes_within_one_percent_at_1us_substep() {
    let cfg = RapierConfig {
        step_s: 2.0e-6,
        substeps: 2,
        pgs_iterations: 8,
        ..RapierConfig::default()
    };
    for params in [StageParams::paper_simulation(), StageParams::prototype()] {
        let lin = Linearisation::new(&params, &cfg).expect("lin");
        for m in &modal_analysis(&lin).expect("modes") {
            let fit = rapier_free_decay(&params, &cfg, &lin, m, 8.0).expect("fit");
            let df = fit.freq_hz / m.freq_hz - 1.0;
            let dz = fit.damping_ratio / m.damping_ratio - 1.0;
            println!(
                "{}: linear {:.2} Hz ζ {:.5}, rapier {:.2} Hz ζ {:.5} ({df:+.2e}, {dz:+.2e})",
                AXIS_NAMES[m.axis], m.freq_hz, m.damping_ratio, fit.freq_hz, fit.damping_ratio
            );
            assert!(
                df.abs() < 0.01 && dz.abs() < 0.01,
                "{}: Δf/f {df:e}, Δζ/ζ {dz:e} at h = 1 µs",
                AXIS_NAMES[m.axis]
            );
        }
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

/// The modal form against the dense Van Loan plant and against a third
/// computation, the Padé exponential of the balanced `D A D⁻¹` (per tick and
/// once over a whole free run), all compared in energy units (`linear`
/// module docs; in SI the dense plant was 1.9e-11 off per tick, 4e-10 over
/// the forced run below, before its exponential was balanced).
#[test]
fn modal_linear_plant_matches_dense_plant() {
    use twin_mechanics::stage::ModalLinearPlant;
    let lin = Linearisation::new(&asymmetric(), &RapierConfig::default()).expect("lin");
    let tick_s = 1.0e-6;
    let (a, _) = lin.state_space().expect("A");
    let mut dense = LinearPlant::new(&lin, tick_s).expect("dense");
    let mut modal = ModalLinearPlant::new(&lin, tick_s).expect("modal");
    // Per-tick maps in energy-balanced units (q_i·√K_ii, q̇_i·√M_ii, each
    // √J), so that metres, radians and their rates compare.
    let (phi_d, gam_d) = dense.transition();
    let (phi_m, gam_m) = modal.transition(1);
    let sc = |i: usize| {
        if i < 6 {
            lin.stiffness[(i, i)].sqrt()
        } else {
            lin.mass[(i - 6, i - 6)].sqrt()
        }
    };
    // Third computation: Padé exponential of the balanced D A D⁻¹ T.
    let a_bal = nalgebra::SMatrix::<f64, 12, 12>::from_fn(|r, c| a[(r, c)] * sc(r) / sc(c));
    let phi_ref = (a_bal * tick_s).exp();
    let balanced_diff = |phi: &nalgebra::SMatrix<f64, 12, 12>| {
        let mut d = 0.0_f64;
        for r in 0..12 {
            for c in 0..12 {
                d = d.max((phi[(r, c)] * sc(r) / sc(c) - phi_ref[(r, c)]).abs());
            }
        }
        d
    };
    let (d_modal, d_dense) = (balanced_diff(&phi_m), balanced_diff(phi_d));
    let d_gam = (gam_d - gam_m).amax() / gam_d.amax();
    println!(
        "one tick, max |ΔΦ| in energy units vs e^(DAD⁻¹T): modal {d_modal:.2e}, dense {d_dense:.2e}; \
         |Γ_modal − Γ_dense|/|Γ| {d_gam:.2e}"
    );
    assert!(
        d_modal < 1e-13 && d_gam < 1e-13,
        "modal ΔΦ {d_modal:e}, ΔΓ {d_gam:e}: both maps O(1) in energy units, rounding ~1e-15"
    );
    assert!(
        d_dense < 1e-13,
        "dense ΔΦ {d_dense:e}: the same balanced Padé exponential"
    );

    // Free run against one exponential over the whole run.
    let x0 = [1e-7, -2e-7, 3e-7, 1e-5, -2e-5, 3e-6];
    let v0 = [1e-3, 0.0, -2e-3, 0.1, 0.05, -0.2];
    dense.set_state(&x0, &v0);
    modal.set_state(&x0, &v0);
    let ticks = 200_000_u64;
    for _ in 0..ticks {
        dense.advance_tick(&[0.0; 4]);
        modal.advance_tick(&[0.0; 4]);
    }
    let x0v = nalgebra::SVector::<f64, 12>::from_fn(|i, _| if i < 6 { x0[i] } else { v0[i - 6] });
    // Reference in energy units: one balanced exponential over the whole run.
    let exact_bal = (a_bal * (ticks as f64 * tick_s)).exp()
        * nalgebra::SVector::<f64, 12>::from_fn(|i, _| x0v[i] * sc(i));
    let exact = nalgebra::SVector::<f64, 12>::from_fn(|i, _| exact_bal[i] / sc(i));
    let rel = |x: [f64; 12]| {
        (0..12)
            .map(|i| (x[i] - exact[i]).abs() * sc(i))
            .fold(0.0_f64, f64::max)
            / (0..12)
                .map(|i| exact[i].abs() * sc(i))
                .fold(0.0_f64, f64::max)
    };
    let dense_x: [f64; 12] = std::array::from_fn(|i| {
        if i < 6 {
            dense.pose()[i]
        } else {
            dense.velocity()[i - 6]
        }
    });
    let (e_dense, e_modal) = (rel(dense_x), rel(modal.state()));
    println!(
        "free run of {ticks} ticks vs e^(DAD⁻¹t), energy units: dense {e_dense:.2e}, modal {e_modal:.2e}"
    );
    assert!(
        e_modal < 1e-12,
        "modal free run {e_modal:e} off e^(At): closed-form blocks, rounding ~1e-16 per tick"
    );
    assert!(
        e_dense < 1e-10,
        "dense free run {e_dense:e} off e^(At): at most ~ε per tick over 2e5 ticks (4e-11)"
    );

    // Forced run: per tick, and 50-tick held intervals with a mid-interval probe.
    let mut per_tick = ModalLinearPlant::new(&lin, tick_s).expect("modal");
    let mut interval = per_tick.clone();
    let mut dense = LinearPlant::new(&lin, tick_s).expect("dense");
    let drive = |k: u64| {
        let s = ((k / 50).wrapping_mul(2_654_435_761) % 1000) as f64 / 500.0 - 1.0;
        [s, -0.5 * s, 0.3, -s]
    };
    // Errors in energy units relative to the run's largest energy-unit state.
    let mut peak = 0.0_f64;
    let (mut worst_interval, mut worst_dense, mut worst_probe) = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut probes = Vec::new();
    for k in 0..ticks {
        let u = drive(k);
        if k % 50 == 0 {
            probes.push((k + 17, interval.component_after(3, 17, &u)));
            interval.advance_ticks(50, &u);
        }
        per_tick.advance_tick(&u);
        dense.advance_tick(&u);
        let x = per_tick.state();
        for (i, xi) in x.iter().enumerate() {
            peak = peak.max(xi.abs() * sc(i));
        }
        if probes.last().is_some_and(|p| p.0 == k + 1) {
            let (_, y) = probes[probes.len() - 1];
            worst_probe = worst_probe.max((y - x[3]).abs() * sc(3) / peak);
        }
        let xd: Vec<f64> = dense.pose().into_iter().chain(dense.velocity()).collect();
        for i in 0..12 {
            worst_dense = worst_dense.max((xd[i] - x[i]).abs() * sc(i) / peak);
        }
        if k % 50 == 49 {
            let xi = interval.state();
            for i in 0..12 {
                worst_interval = worst_interval.max((xi[i] - x[i]).abs() * sc(i) / peak);
            }
        }
    }
    println!(
        "forced run, energy units relative to the peak: 50-tick intervals {worst_interval:.2e}, \
         mid-interval probe {worst_probe:.2e}, dense plant {worst_dense:.2e}"
    );
    assert_eq!(interval.tick(), ticks);
    assert!(
        worst_interval < 1e-12 && worst_probe < 1e-12,
        "intervals {worst_interval:e}, probe {worst_probe:e}: the same closed form over 50 ticks"
    );
    assert!(
        worst_dense < 1e-12,
        "dense {worst_dense:e}: two exact discretisations, rounding only"
    );
}

/// The modal form of an undamped model is a product of exact rotations:
/// E = ½q̇ᵀMq̇ + ½qᵀKq stays constant to rounding, per tick and over long
/// multi-tick steps.
#[test]
fn undamped_modal_plant_conserves_energy() {
    use twin_mechanics::stage::ModalLinearPlant;
    let lin = Linearisation::new(&asymmetric(), &RapierConfig::default()).expect("lin");
    let undamped = Linearisation::from_matrices(
        lin.mass,
        lin.stiffness,
        nalgebra::Matrix6::zeros(),
        lin.actuation,
    );
    let energy = |p: &ModalLinearPlant| {
        let q = nalgebra::Vector6::from_column_slice(&p.pose());
        let v = nalgebra::Vector6::from_column_slice(&p.velocity());
        0.5 * (v.dot(&(undamped.mass * v)) + q.dot(&(undamped.stiffness * q)))
    };
    let mut per_tick = ModalLinearPlant::new(&undamped, 1.0e-5).expect("plant");
    let mut jumps = per_tick.clone();
    for p in [&mut per_tick, &mut jumps] {
        p.set_state(&[1e-7, -2e-7, 3e-7, 1e-5, -2e-5, 3e-6], &[0.0; 6]);
    }
    let e0 = energy(&per_tick);
    for _ in 0..100_000 {
        per_tick.advance_tick(&[0.0; 4]);
    }
    for _ in 0..1000 {
        jumps.advance_ticks(997, &[0.0; 4]);
    }
    let d_tick = (energy(&per_tick) / e0 - 1.0).abs();
    let d_jump = (energy(&jumps) / e0 - 1.0).abs();
    println!("energy drift: 1e5 ticks {d_tick:.2e}, 1e3 × 997-tick steps {d_jump:.2e}");
    assert!(
        d_tick < 1e-9 && d_jump < 1e-9,
        "drift {d_tick:e} / {d_jump:e}: each block is a rotation to ~1e-16"
    );
}
