//! Controllers of section IV-C against closed forms: the ILC gain search on a
//! known convex cost, proportional ILC on a static plant (contraction factor
//! `1 − G g` per iteration) and the PD law.
#![allow(clippy::unwrap_used)]

use nalgebra::{DMatrix, SMatrix};
use twin_estimation::control::{Ilc, Pd, search_ilc_gain};
use twin_estimation::discretise::{ContinuousModel, discretise};

#[test]
fn gain_search_picks_the_argmin_and_ignores_non_finite_costs() {
    let coarse = [1.0, 10.0, 100.0, 1000.0, 1e4];
    let fine: Vec<f64> = (10..=200).map(f64::from).collect();
    let mut calls = 0;
    // Convex with its minimum at 73.4: the grid argmin is 73. Poisoned gains
    // report NaN, −NaN, −∞ (would win any naive comparison) and +∞ (diverged).
    let cost = |g: f64| -> Result<f64, String> {
        calls += 1;
        Ok(match g as i64 {
            50 => f64::NAN,
            60 => -f64::NAN,
            120 => f64::NEG_INFINITY,
            g if g > 150 => f64::INFINITY,
            _ => ((g - 73.4) / 10.0).powi(2) + 0.5,
        })
    };
    let s = search_ilc_gain(&coarse, &fine, cost).unwrap().unwrap();
    assert_eq!(
        calls,
        coarse.len() + fine.len(),
        "every gain evaluated once"
    );
    assert_eq!(
        s.chosen_v_per_rad, 73.0,
        "argmin of ((g − 73.4)/10)² + 0.5 on the integer grid"
    );
    for gc in s
        .fine
        .iter()
        .filter(|c| [50.0, 60.0, 120.0, 151.0].contains(&c.gain_v_per_rad))
    {
        assert_eq!(
            gc.cost_rad,
            f64::INFINITY,
            "non-finite cost at {} counts as +∞",
            gc.gain_v_per_rad
        );
    }
    assert_eq!(s.coarse.len(), coarse.len());

    let none = search_ilc_gain(&coarse, &fine, |_| Ok::<f64, String>(f64::NAN)).unwrap();
    assert_eq!(none, None, "no finite fine cost: no choice");
    let err = search_ilc_gain(
        &coarse,
        &fine,
        |g| if g > 500.0 { Err("boom") } else { Ok(g) },
    );
    assert_eq!(err, Err("boom"), "a failing cost evaluation is passed on");
}

/// Run `iters` ILC iterations on `y(k+1) = g u(k)` and return the error
/// `r(k+1) − y(k+1)` of every iteration (the first at the initial input).
fn ilc_errors(g: f64, gain: f64, iters: usize) -> Vec<Vec<f64>> {
    const NS: usize = 18;
    let r_next: Vec<f64> = (0..NS)
        .map(|k| 0.005 + 0.01 * (2.0 * std::f64::consts::PI * (k + 1) as f64 / NS as f64).sin())
        .collect();
    let mut ilc = Ilc::new(NS, gain, vec![0.0; NS]).unwrap();
    let mut out = Vec::new();
    for j in 0..=iters {
        let mut e = Vec::with_capacity(NS);
        for (k, r) in r_next.iter().enumerate() {
            let y = g * ilc.input_v(k);
            ilc.record(k, *r, y).unwrap();
            e.push(r - y);
        }
        out.push(e);
        if j < iters {
            ilc.end_iteration();
        }
    }
    assert_eq!(ilc.iteration(), iters as u64);
    out
}

#[test]
fn ilc_contracts_by_one_minus_gain_times_plant_gain() {
    let g = 0.02; // rad/V
    for (gain, iters) in [(30.0, 40), (80.0, 40), (125.0, 12)] {
        let factor: f64 = 1.0 - gain * g; // 0.4, −0.6, −1.5 (divergent)
        let errs = ilc_errors(g, gain, iters);
        let e0 = &errs[0];
        let scale = e0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (j, e) in errs.iter().enumerate() {
            let f = factor.powi(j as i32);
            for (k, (ej, e0k)) in e.iter().zip(e0).enumerate() {
                // Each iteration adds ~1e-16·scale rounding, amplified at most |f|^j.
                let tol = 1e-13 * scale * f.abs().max(1.0);
                assert!(
                    (ej - f * e0k).abs() <= tol,
                    "G = {gain}: iteration {j}, phase {k}: error must be (1 − G g)^j e₀ = \
                     {:e} (closed form, tolerance {tol:e}): got {ej:e}",
                    f * e0k
                );
            }
        }
    }
    // Convergence to u = r/g for a contracting gain.
    let errs = ilc_errors(g, 30.0, 60);
    assert!(
        errs[60].iter().all(|e| e.abs() <= 1e-15),
        "0.4^60 e₀ is below 1e-15 rad"
    );
}

#[test]
fn ilc_rejects_bad_sizes_and_wraps_phases() {
    assert_eq!(Ilc::new(0, 1.0, vec![]), None);
    assert_eq!(Ilc::new(3, 1.0, vec![0.0; 2]), None);
    let ilc = Ilc::new(3, 1.0, vec![1.0, 2.0, 3.0]).unwrap();
    assert_eq!(
        (ilc.input_v(4), ilc.input_v(5)),
        (2.0, 3.0),
        "phase k mod N_s"
    );
    assert_eq!(ilc.inputs_v(), &[1.0, 2.0, 3.0]);
}

#[test]
fn pd_is_the_textbook_law() {
    let pd = Pd {
        kp_v_per_rad: 1200.0,
        kd_v_s_per_rad: 0.15,
    };
    // 0.1 + 1200 (0.010 − 0.009) + 0.15 (5 − 4) = 1.45 V.
    let u = pd.input_v(0.1, 0.010, 5.0, 0.009, 4.0);
    assert!(
        (u - 1.45).abs() <= 1e-12,
        "PD input must be 1.45 V (by hand): {u}"
    );
}

/// Table I's axis (1.2 kHz, ζ = 0.05, 79 mdeg/V) over one 50 µs slow sample,
/// held input: `x⁺ = A x + B u`, `θ = x₀`.
fn table1_axis() -> (SMatrix<f64, 2, 2>, SMatrix<f64, 2, 1>) {
    let m = ContinuousModel::second_order(1200.0, 0.05, 1.3788e-3, 0.0).unwrap();
    let d = discretise(&m, 50e-6).unwrap();
    (d.a, d.b)
}

const NS_T1: usize = 20;

/// The projection onto harmonics `0..=h` of an `NS_T1`-sample period, built
/// independently of the code under test: `F F⁺` for the real Fourier basis `F`.
fn fourier_projection(h: usize) -> DMatrix<f64> {
    let mut f = DMatrix::<f64>::zeros(NS_T1, 1 + 2 * h);
    for k in 0..NS_T1 {
        f[(k, 0)] = 1.0;
        for m in 1..=h {
            let ph = std::f64::consts::TAU * (m * k) as f64 / NS_T1 as f64;
            f[(k, 2 * m - 1)] = ph.cos();
            f[(k, 2 * m)] = ph.sin();
        }
    }
    let pinv = f.clone().pseudo_inverse(1e-12).unwrap();
    &f * pinv
}

/// The exact one-iteration map of ILC with the plant state carried over from
/// one period to the next (no reset between iterations, as on the stage):
/// `[x₀; u] ↦ [A^N x₀ + R u; u − G Q (O x₀ + T u)]`, reference set to zero.
/// Returns its spectral radius over the modes that learning moves (the modes
/// of `u` outside the range of `Q` keep eigenvalue 1: their input never changes).
fn iteration_map_radius(gain: f64, q: &DMatrix<f64>) -> f64 {
    let (a, b) = table1_axis();
    let n = NS_T1;
    let pow = |k: usize| (0..k).fold(SMatrix::<f64, 2, 2>::identity(), |p, _| a * p);
    let mut o = DMatrix::<f64>::zeros(n, 2);
    let mut t = DMatrix::<f64>::zeros(n, n);
    let mut r = DMatrix::<f64>::zeros(2, n);
    for k in 0..n {
        let ak1 = pow(k + 1);
        o[(k, 0)] = ak1[(0, 0)];
        o[(k, 1)] = ak1[(0, 1)];
        for i in 0..=k {
            t[(k, i)] = (pow(k - i) * b)[(0, 0)];
        }
        let ri = pow(n - 1 - k) * b;
        r[(0, k)] = ri[(0, 0)];
        r[(1, k)] = ri[(1, 0)];
    }
    let an = pow(n);
    let mut m = DMatrix::<f64>::zeros(2 + n, 2 + n);
    m.view_mut((0, 0), (2, 2)).copy_from(&an);
    m.view_mut((0, 2), (2, n)).copy_from(&r);
    m.view_mut((2, 0), (n, 2)).copy_from(&(-gain * q * &o));
    m.view_mut((2, 2), (n, n))
        .copy_from(&(DMatrix::<f64>::identity(n, n) - gain * q * &t));
    // nalgebra's plain `complex_eigenvalues` iterates without bound; a capped
    // Schur decomposition fails loudly instead of hanging.
    m.try_schur(1e-15, 100_000)
        .expect("Schur decomposition converges")
        .complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .filter(|l| (l - 1.0).abs() > 1e-9)
        .fold(0.0, f64::max)
}

/// Run ILC on Table I's axis, state carried over, from `ilc`'s input,
/// reference zero: the size `‖u_{j+1} − u_j‖` of each iteration's learning step.
fn carried_over_steps(ilc: &mut Ilc, iters: usize) -> Vec<f64> {
    let (a, b) = table1_axis();
    let mut x = SMatrix::<f64, 2, 1>::zeros();
    let mut out = Vec::with_capacity(iters);
    for _ in 0..iters {
        let before = ilc.inputs_v().to_vec();
        for k in 0..NS_T1 {
            x = a * x + b * ilc.input_v(k);
            ilc.record(k, 0.0, x[0]).unwrap();
        }
        ilc.end_iteration();
        let step: f64 = before
            .iter()
            .zip(ilc.inputs_v())
            .map(|(u0, u1)| (u1 - u0).powi(2))
            .sum();
        out.push(step.sqrt());
    }
    out
}

/// The rate per iteration between two windows of 20 iterations starting at
/// `from` and `to` (the window maximum evens out the beat of a complex pair).
fn rate(steps: &[f64], from: usize, to: usize) -> f64 {
    let peak = |s: usize| steps[s..s + 20].iter().fold(0.0f64, |m, v| m.max(*v));
    (peak(to) / peak(from)).powf(1.0 / (to - from) as f64)
}

fn seeded_input() -> Vec<f64> {
    // A deterministic spread over every harmonic (a fixed LCG, not the code under test).
    let mut s: u64 = 0x2015;
    (0..NS_T1)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-3
        })
        .collect()
}

#[test]
fn plain_ilc_on_the_table1_axis_grows_at_the_iteration_maps_spectral_radius() {
    // docs/design.md, "ILC stability": with the state carried over, eq. 20 as
    // printed is unstable at every positive gain on this axis. The error of
    // the simulated ILC must grow at the rate the exact iteration map predicts.
    let identity = DMatrix::<f64>::identity(NS_T1, NS_T1);
    for gain in [40.0, 110.0, 200.0] {
        let rho = iteration_map_radius(gain, &identity);
        assert!(rho > 1.0, "G = {gain}: spectral radius {rho} must exceed 1");
        let mut ilc = Ilc::new(NS_T1, gain, seeded_input()).unwrap();
        let measured = rate(&carried_over_steps(&mut ilc, 720), 300, 700);
        assert!(
            (measured / rho - 1.0).abs() < 1e-3,
            "G = {gain}: error growth per iteration {measured} against the map's {rho}"
        );
    }
}

#[test]
fn learning_only_the_low_harmonics_is_stable_where_the_map_says_so() {
    // A zero-phase projection of the learning onto harmonics 0..=1: the map's
    // radius over the learned modes is below 1 up to ~90 V/rad on this axis,
    // and the learned error then decays at that rate.
    let q = fourier_projection(1);
    for gain in [20.0, 60.0] {
        let rho = iteration_map_radius(gain, &q);
        assert!(rho < 1.0, "G = {gain}: radius {rho}");
        let mut ilc = Ilc::new(NS_T1, gain, seeded_input())
            .unwrap()
            .with_learned_harmonics(1)
            .unwrap();
        assert_eq!(ilc.learned_harmonics(), Some(1));
        // Early windows: by 300 iterations at 0.92 the step is at rounding level.
        let steps = carried_over_steps(&mut ilc, 300);
        let measured = rate(&steps, 50, 250);
        assert!(
            (measured / rho - 1.0).abs() < 1e-3,
            "G = {gain}: the learning step shrinks per iteration by {measured}, map {rho}"
        );
    }
    // At 200 V/rad the fundamental itself couples with the plant's transient.
    assert!(iteration_map_radius(200.0, &q) > 1.0);
}

#[test]
fn the_projection_learns_the_kept_harmonics_and_leaves_the_others() {
    // Static plant y(k+1) = g u(k): harmonics 0 and 1 of the error contract by
    // (1 − G g) per iteration, harmonic 3 stays as it is (closed form).
    let (g, gain) = (0.02, 30.0);
    let th = |k: usize, m: usize| std::f64::consts::TAU * (m * k) as f64 / NS_T1 as f64;
    let r: Vec<f64> = (0..NS_T1)
        .map(|k| 0.004 + 0.01 * th(k, 1).sin() + 0.002 * th(k, 3).cos())
        .collect();
    let mut ilc = Ilc::new(NS_T1, gain, vec![0.0; NS_T1])
        .unwrap()
        .with_learned_harmonics(1)
        .unwrap();
    let factor: f64 = 1.0 - gain * g;
    for j in 0..30 {
        for (k, rk) in r.iter().enumerate() {
            let y = g * ilc.input_v(k);
            let e = rk - y;
            let want = factor.powi(j) * (0.004 + 0.01 * th(k, 1).sin()) + 0.002 * th(k, 3).cos();
            assert!(
                (e - want).abs() < 1e-14,
                "iteration {j}, phase {k}: {e:e} against {want:e}"
            );
            ilc.record(k, *rk, y).unwrap();
        }
        ilc.end_iteration();
    }
    assert!(
        Ilc::new(NS_T1, 1.0, vec![0.0; NS_T1])
            .unwrap()
            .with_learned_harmonics(11)
            .is_none()
    );
    assert!(
        Ilc::new(NS_T1, 1.0, vec![0.0; NS_T1])
            .unwrap()
            .with_learned_harmonics(10)
            .is_some()
    );
}
