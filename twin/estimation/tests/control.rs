//! Controllers of section IV-C against closed forms: the ILC gain search on a
//! known convex cost, proportional ILC on a static plant (contraction factor
//! `1 − G g` per iteration) and the PD law.
#![allow(clippy::unwrap_used)]

use twin_estimation::control::{Ilc, Pd, search_ilc_gain};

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
