//! Electrode arrays: overlap area, parallel-plate and tilt integrals against
//! closed forms, and the peak-invariance property (issue: peak moves by
//! < 1 µrad for a 10 % gap change and a 0.1° tilt, its value changes).

use std::f64::consts::{PI, TAU};

use twin_sensors::electrode::{
    EPSILON_0_F_PER_M, annular_sector_overlap_area_m2, palmer_half_extension_m,
};
use twin_sensors::{ElectrodeArray, FringeModel, Perturbation, Pose, SensorError, analyse_arrays};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn overlap_area_is_the_piecewise_linear_closed_form() {
    let arr = ElectrodeArray::default();
    let w = arr.sector_width_rad;
    let ring = 0.5 * (arr.outer_radius_m.powi(2) - arr.inner_radius_m.powi(2));
    for frac in [-1.5, -1.0, -0.7, -0.5, 0.0, 0.25, 0.5, 0.999, 1.0, 2.0] {
        let theta = arr.peak_angle_rad + frac * w;
        let want = 8.0 * ring * (w - (frac * w).abs()).max(0.0);
        let got = arr.overlap_area_m2(theta);
        assert!(
            (got - want).abs() <= 1e-15 * ring * w,
            "e = {frac} w: {got} vs {want}"
        );
    }
    // Full annulus against itself, half-overlapping sectors, radial nesting.
    let full = annular_sector_overlap_area_m2([1.0, 2.0], [0.0, TAU], [1.0, 2.0], [0.0, TAU]);
    assert!(rel(full, PI * 3.0) < 1e-15);
    let half = annular_sector_overlap_area_m2([1.0, 2.0], [0.0, 0.2], [1.0, 2.0], [0.1, 0.3]);
    assert!(rel(half, 0.5 * 3.0 * 0.1) < 1e-14);
    let nested = annular_sector_overlap_area_m2([1.0, 3.0], [0.0, 1.0], [1.5, 2.0], [0.5, 2.0]);
    assert!(rel(nested, 0.5 * (4.0 - 2.25) * 0.5) < 1e-14);
    assert_eq!(
        annular_sector_overlap_area_m2([1.0, 2.0], [0.0, 0.1], [1.0, 2.0], [0.2, 0.3]),
        0.0
    );
    assert_eq!(
        annular_sector_overlap_area_m2([1.0, 2.0], [0.0, 1.0], [2.5, 3.0], [0.0, 1.0]),
        0.0
    );
}

#[test]
fn overlap_area_matches_a_cartesian_cell_count() {
    // Independent method: count midpoints of an h-grid inside both sectors.
    // Each grid cell cut by the boundary errs by at most h²; there are at
    // most ≈ 2·perimeter/h of them → |error| ≤ 2·perimeter·h.
    let (r_in, r_out) = (0.5e-3, 1.5e-3);
    let (s1, s2) = ([0.2, 1.3], [0.7, 2.4]);
    let want = annular_sector_overlap_area_m2([r_in, r_out], s1, [r_in, r_out], s2);
    let h = 1.5e-6;
    let n = (2.0 * r_out / h) as i64;
    let mut count = 0_u64;
    for i in 0..n {
        let x = -r_out + (i as f64 + 0.5) * h;
        for j in 0..n {
            let y = -r_out + (j as f64 + 0.5) * h;
            let r = x.hypot(y);
            let phi = y.atan2(x);
            if r >= r_in && r <= r_out && phi >= s2[0] && phi <= s1[1] {
                count += 1;
            }
        }
    }
    let got = count as f64 * h * h;
    let d_phi = s1[1] - s2[0];
    let perimeter = 2.0 * (r_out - r_in) + (r_in + r_out) * d_phi;
    assert!(
        (got - want).abs() <= 2.0 * perimeter * h,
        "cell count {got} vs closed form {want}, bound {}",
        2.0 * perimeter * h
    );
}

#[test]
fn parallel_plate_limit_is_eps0_area_over_gap_on_both_paths() {
    let arr = ElectrodeArray {
        fringe: FringeModel::None,
        ..ElectrodeArray::default()
    };
    for frac in [-1.2, -0.6, -0.1, 0.0, 0.3, 0.9] {
        let pose = arr.nominal_pose(arr.peak_angle_rad + frac * arr.sector_width_rad);
        let want = EPSILON_0_F_PER_M * arr.overlap_area_m2(pose.angle_rad) / arr.gap_m;
        let fast = arr.capacitance_f(&pose).expect("valid");
        let quad = arr.capacitance_quadrature_f(&pose).expect("valid");
        // Gauss–Legendre integrates r (degree 1) exactly; only rounding.
        let scale = EPSILON_0_F_PER_M * arr.overlap_area_m2(arr.peak_angle_rad) / arr.gap_m;
        assert!(
            (fast - want).abs() < 1e-13 * scale,
            "closed-form path, e = {frac} w"
        );
        assert!(
            (quad - want).abs() < 1e-13 * scale,
            "quadrature path, e = {frac} w"
        );
    }
}

/// `∫ dψ / (a + b cos ψ)` over `[p1, p2]` (`|b| < a`), from the antiderivative
/// `2/√(a²−b²) · atan(√((a−b)/(a+b)) tan(ψ/2))`, continuous on `(−π, π)`.
fn inverse_gap_integral(a: f64, b: f64, p1: f64, p2: f64) -> f64 {
    let s = (a * a - b * b).sqrt();
    let k = ((a - b) / (a + b)).sqrt();
    let f = |psi: f64| 2.0 / s * (k * (0.5 * psi).tan()).atan();
    // Shift into (−π, π]; split at π if needed.
    let shift = TAU * ((p1 + PI) / TAU).floor();
    let (q1, q2) = (p1 - shift, p2 - shift);
    if q2 <= PI {
        f(q2) - f(q1)
    } else {
        // F(π⁻) = π/s, F(−π⁺) = −π/s.
        (PI / s - f(q1)) + (f(q2 - TAU) + PI / s)
    }
}

#[test]
fn tilt_integration_matches_the_closed_form_azimuthal_integral() {
    // Parallel plate, tilted: C = ε₀ Σ_k ∫ r dr ∫ dφ / (g₀ + r R cos(φ − φ₀)),
    // with the φ integral in closed form and the r integral by a 64-point
    // Gauss–Legendre rule of the (smooth) closed-form ring integral.
    let arr = ElectrodeArray {
        fringe: FringeModel::None,
        ..ElectrodeArray::default()
    };
    for (tx, ty, frac) in [(0.05, 0.0, 0.0), (0.0, 0.08, 0.4), (0.06, -0.07, -0.7)] {
        let pose = Pose {
            tilt_x_rad: f64::to_radians(tx),
            tilt_y_rad: f64::to_radians(ty),
            ..arr.nominal_pose(arr.peak_angle_rad + frac * arr.sector_width_rad)
        };
        let (sa, sb) = (pose.tilt_x_rad.sin(), pose.tilt_y_rad.sin());
        let big_r = sa.hypot(sb);
        let phi0 = sa.atan2(-sb);
        let e = pose.angle_rad - arr.peak_angle_rad;
        let w = arr.sector_width_rad;
        let (lo, hi) = ((-0.5 * w).max(e - 0.5 * w), (0.5 * w).min(e + 0.5 * w));
        // 64-point Gauss–Legendre nodes by the simple Newton iteration.
        let n = 64;
        let mut want = 0.0;
        for i in 0..n {
            let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..50 {
                let (mut p0, mut p1) = (1.0, x);
                for j in 2..=n {
                    let jf = j as f64;
                    let p2 = ((2.0 * jf - 1.0) * x * p1 - (jf - 1.0) * p0) / jf;
                    p0 = p1;
                    p1 = p2;
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                x -= p1 / dp;
            }
            let wgt = 2.0 / ((1.0 - x * x) * dp * dp);
            let half = 0.5 * (arr.outer_radius_m - arr.inner_radius_m);
            let r = 0.5 * (arr.outer_radius_m + arr.inner_radius_m) + half * x;
            let mut ring = 0.0;
            for k in 0..arr.sector_count {
                let c = TAU * k as f64 / arr.sector_count as f64 + arr.peak_angle_rad;
                ring += inverse_gap_integral(pose.gap_m, r * big_r, c + lo - phi0, c + hi - phi0);
            }
            want += half * wgt * r * ring;
        }
        want *= EPSILON_0_F_PER_M;
        let got = arr.capacitance_f(&pose).expect("valid");
        // 24-point panels on an analytic integrand and a 16-point radial
        // rule: truncation ≪ 1e-10 relative.
        assert!(
            rel(got, want) < 1e-10,
            "tilt ({tx}°, {ty}°), e = {frac} w: {got} vs {want}"
        );
    }
}

#[test]
fn fringe_model_closed_form_path_matches_quadrature_and_palmer_limit() {
    let arr = ElectrodeArray::default();
    for frac in [-1.1, -0.5, -0.05, 0.0, 0.2, 0.8] {
        let pose = arr.nominal_pose(arr.peak_angle_rad + frac * arr.sector_width_rad);
        let fast = arr.capacitance_f(&pose).expect("valid");
        let quad = arr.capacitance_quadrature_f(&pose).expect("valid");
        assert!(rel(quad, fast) < 1e-12, "e = {frac} w: {quad} vs {fast}");
    }
    // Nearly sharp edges (κ = 0.01, λ = 50 nm): at full overlap each ring
    // gives rw + 2δ − 2λϕ(0) (the two softened edges each lose λ·ϕ(0),
    // I(0) = ϕ(0)), i.e. Palmer's strip factor minus that loss.
    let sharp = ElectrodeArray {
        fringe: FringeModel::PalmerSoftEdge {
            softening_gaps: 0.01,
        },
        radial_nodes: 32,
        ..arr
    };
    let g = sharp.gap_m;
    let lambda = 0.01 * g;
    let phi0 = 1.0 / TAU.sqrt();
    let ring = |r: f64| {
        r * sharp.sector_width_rad + 2.0 * palmer_half_extension_m(r * sharp.sector_width_rad, g)
            - 2.0 * lambda * phi0
    };
    // Simpson on a smooth integrand, 2000 intervals: error ≪ 1e-10.
    let (a, b) = (sharp.inner_radius_m, sharp.outer_radius_m);
    let m = 2000;
    let hs = (b - a) / m as f64;
    let mut simpson = ring(a) + ring(b);
    for i in 1..m {
        simpson += if i % 2 == 1 { 4.0 } else { 2.0 } * ring(a + i as f64 * hs);
    }
    simpson *= hs / 3.0;
    let dr = b - a;
    let radial = 1.0 + g / (PI * dr) * (1.0 + (TAU * dr / g).ln());
    let want = radial * EPSILON_0_F_PER_M * 8.0 * simpson / g;
    let got = sharp
        .capacitance_f(&sharp.nominal_pose(sharp.peak_angle_rad))
        .expect("valid");
    assert!(rel(got, want) < 1e-9, "{got} vs Palmer {want}");
}

#[test]
fn zero_tilt_curve_is_mirror_symmetric_with_smooth_rounded_top() {
    let arr = ElectrodeArray::default();
    let c = |e: f64| {
        arr.capacitance_f(&arr.nominal_pose(arr.peak_angle_rad + e))
            .expect("valid")
    };
    let c0 = c(0.0);
    for e_deg in [0.01, 0.1, 0.5, 1.3] {
        let e = f64::to_radians(e_deg);
        assert!(rel(c(e), c(-e)) < 1e-14, "symmetry at ±{e_deg}°");
        assert!(c(e) < c0);
    }
    // Smooth top: central second difference is the same at two step sizes
    // (a corner would scale it as 1/h).
    let d2 = |h: f64| (c(h) - 2.0 * c0 + c(-h)) / (h * h);
    let (h1, h2) = (1e-4, 2e-4);
    assert!(
        rel(d2(h1), d2(h2)) < 1e-3,
        "curvature {} vs {}",
        d2(h1),
        d2(h2)
    );
}

#[test]
fn peak_angle_is_invariant_to_gap_and_tilt_while_its_value_changes() {
    for arr in ElectrodeArray::paper_pair() {
        let s = arr.sensitivity(&Perturbation::default()).expect("valid");
        let tol = 1e-6; // the bound: 1 µrad
        assert!(
            (s.nominal.angle_rad - arr.peak_angle_rad).abs() < 1e-12,
            "nominal peak at θp"
        );
        assert!(
            s.peak_shift_rad_for_gap.abs() < tol,
            "gap +10 %: {}",
            s.peak_shift_rad_for_gap
        );
        for (axis, shift) in ["x", "y"].iter().zip(s.peak_shift_rad_for_tilt) {
            assert!(shift.abs() < tol, "tilt 0.1° about {axis}: {shift}");
        }
        // The value is *not* invariant: ∝ ~1/g (−8.6 % for +10 %) and
        // raised by the 1/g convexity under tilt.
        assert!(
            s.peak_capacitance_change_for_gap < -0.05,
            "{}",
            s.peak_capacitance_change_for_gap
        );
        for dc in s.peak_capacitance_change_for_tilt {
            assert!(dc > 0.02, "tilt raises the peak value: {dc}");
        }
        // Gap −10 % and a combined tilt about both axes.
        let base = arr.nominal_pose(arr.peak_angle_rad);
        let tilt = 0.1_f64.to_radians() / 2.0_f64.sqrt();
        for pose in [
            Pose {
                gap_m: 0.9 * arr.gap_m,
                ..base
            },
            Pose {
                tilt_x_rad: tilt,
                tilt_y_rad: -tilt,
                ..base
            },
            Pose {
                gap_m: 1.1 * arr.gap_m,
                tilt_x_rad: tilt,
                tilt_y_rad: tilt,
                ..base
            },
        ] {
            let p = arr.peak(&pose).expect("valid");
            assert!(
                (p.angle_rad - arr.peak_angle_rad).abs() < tol,
                "{pose:?}: {}",
                p.angle_rad
            );
        }
    }
}

#[test]
fn tilt_shift_is_converged_in_the_quadrature() {
    // The tilt shifts are ≈ 1e-9 rad; doubling both rules must agree to far
    // below the 1 µrad bound (here 1e-8 rad).
    let arr = ElectrodeArray::default();
    let fine = ElectrodeArray {
        radial_nodes: 32,
        azimuthal_nodes: 48,
        ..arr
    };
    let pose = Pose {
        tilt_x_rad: 0.1_f64.to_radians(),
        ..arr.nominal_pose(0.0)
    };
    let a = arr.peak(&pose).expect("valid").angle_rad;
    let b = fine.peak(&pose).expect("valid").angle_rad;
    assert!((a - b).abs() < 1e-8, "{a} vs {b}");
}

#[test]
fn a_lone_sector_is_not_tilt_invariant() {
    // The symmetry does the work: one sector (N = 1) at the same tilt moves
    // its peak at first order, far beyond 1 µrad.
    let arr = ElectrodeArray {
        sector_count: 1,
        ..ElectrodeArray::default()
    };
    let s = arr.sensitivity(&Perturbation::default()).expect("valid");
    let worst = s
        .peak_shift_rad_for_tilt
        .iter()
        .fold(0.0_f64, |m, x| m.max(x.abs()));
    assert!(worst > 5e-6, "lone-sector tilt shift {worst}");
    // Its gap invariance still holds (mirror symmetry of each sector).
    assert!(s.peak_shift_rad_for_gap.abs() < 1e-9);
}

#[test]
fn analysis_reports_both_paper_thresholds() {
    let arrays = ElectrodeArray::paper_pair();
    let angles: Vec<f64> = (0..=100)
        .map(|i| f64::to_radians(i as f64 * 0.01))
        .collect();
    let a = analyse_arrays(&arrays, &angles, &Perturbation::default()).expect("valid");
    for (i, want_deg) in [0.2, 0.65].into_iter().enumerate() {
        assert!((a.peak_angles_rad[i] - f64::to_radians(want_deg)).abs() < 1e-12);
        assert!(
            a.peak_shift_rad_per_gap_fraction[i].abs() < 1e-5,
            "< 1 µrad per 10 %"
        );
        let curve = &a.curves_f[i];
        let argmax = (0..curve.len())
            .max_by(|&x, &y| curve[x].total_cmp(&curve[y]))
            .expect("non-empty");
        assert!(
            (angles[argmax] - f64::to_radians(want_deg)).abs() < 1e-9,
            "sampled maximum"
        );
    }
}

#[test]
fn invalid_inputs_are_typed_errors() {
    let arr = ElectrodeArray::default();
    // 0.2° tilt lowers the gap by 5.2 µm at r_out > 5 µm.
    let touching = Pose {
        tilt_x_rad: 0.2_f64.to_radians(),
        ..arr.nominal_pose(0.0)
    };
    assert!(matches!(
        arr.capacitance_f(&touching),
        Err(SensorError::ElectrodesTouch { .. })
    ));
    let bad = [
        ElectrodeArray {
            sector_count: 0,
            ..arr
        },
        ElectrodeArray {
            sector_width_rad: 1.0,
            ..arr
        },
        ElectrodeArray {
            outer_radius_m: 0.4e-3,
            ..arr
        },
        ElectrodeArray { gap_m: 0.0, ..arr },
        ElectrodeArray {
            fringe: FringeModel::PalmerSoftEdge {
                softening_gaps: 0.0,
            },
            ..arr
        },
        ElectrodeArray {
            radial_nodes: 1,
            ..arr
        },
    ];
    for b in bad {
        assert!(b.validate().is_err(), "{b:?}");
    }
    assert!(
        arr.capacitance_f(&Pose {
            gap_m: -1e-6,
            ..arr.nominal_pose(0.0)
        })
        .is_err()
    );
    assert!(
        arr.capacitance_f(&Pose {
            angle_rad: f64::NAN,
            ..arr.nominal_pose(0.0)
        })
        .is_err()
    );
    assert!(
        arr.sensitivity(&Perturbation {
            gap_fraction: 0.0,
            ..Perturbation::default()
        })
        .is_err()
    );
}
