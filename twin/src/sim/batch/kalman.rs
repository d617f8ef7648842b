//! The 2-state filter's steps on plain `f64` (eqs. 9, 11–16 and 17–18
//! corrected), in the operation order of `twin_estimation::kalman` and
//! `smoother` (`predict`, the Joseph-form `update`, `rts_step`), so the
//! batched lanes and the WGSL kernel reproduce `twin run`'s filter to
//! rounding. `P` is stored as its lower triangle `[p₀₀, p₁₀, p₁₁]`.

use twin_mechanics::modal::Mat2;

/// A 2-state estimate: mean and covariance `[p₀₀, p₁₀, p₁₁]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Est {
    /// `[θ̂, θ̂̇]`.
    pub x: [f64; 2],
    /// Lower triangle of `P`.
    pub p: [f64; 3],
}

/// `M P Mᵀ` on the lower triangle (kalman::congruence).
#[inline]
fn congruence(m: &Mat2, p: &[f64; 3]) -> [f64; 3] {
    let (p00, p10, p11) = (p[0], p[1], p[2]);
    let t00 = m[0][0] * p00 + m[0][1] * p10;
    let t01 = m[0][0] * p10 + m[0][1] * p11;
    let t10 = m[1][0] * p00 + m[1][1] * p10;
    let t11 = m[1][0] * p10 + m[1][1] * p11;
    [
        t00 * m[0][0] + t01 * m[0][1],
        t10 * m[0][0] + t11 * m[0][1],
        t10 * m[1][0] + t11 * m[1][1],
    ]
}

/// `x = A x + B u`, `P = A Z Aᵀ + Q` (eqs. 11–12, 15–16 corrected).
#[inline]
pub fn predict(g: &Est, a: &Mat2, b: &[f64; 2], q: &Mat2, u: f64) -> Est {
    let x = [
        a[0][0] * g.x[0] + a[0][1] * g.x[1] + b[0] * u,
        a[1][0] * g.x[0] + a[1][1] * g.x[1] + b[1] * u,
    ];
    let p = congruence(a, &g.p);
    Est {
        x,
        p: [p[0] + q[0][0], p[1] + q[1][0], p[2] + q[1][1]],
    }
}

/// Whether the event gate `gate` (`0`: off) skips the measurement `y = c x
/// + v`, `v ~ N(0, r)`, at prior `g`: its normalised innovation squared
/// `ν²/S` exceeds the gate, or `S` is not positive (`twin run`'s
/// `ThresholdKalman` event gate, `thresholds.capacitive.event_gate_nis`).
pub fn gated(g: &Est, c: [f64; 2], y: f64, r: f64, gate: f64) -> bool {
    if gate <= 0.0 {
        return false;
    }
    let (p00, p10, p11) = (g.p[0], g.p[1], g.p[2]);
    let pct = [p00 * c[0] + p10 * c[1], p10 * c[0] + p11 * c[1]];
    let s = c[0] * pct[0] + c[1] * pct[1] + r;
    let residual = y - (c[0] * g.x[0] + c[1] * g.x[1]);
    !(s > 0.0 && residual * residual / s <= gate)
}

/// Scalar update `y = c x + v`, `var v = r`, Joseph form (eq. 9; `r = 0`:
/// the perfect threshold update, eqs. 13–14 corrected). `None` for a
/// non-positive innovation variance or a non-finite result.
#[inline]
pub fn update(g: &Est, c: [f64; 2], y: f64, r: f64) -> Option<Est> {
    let (p00, p10, p11) = (g.p[0], g.p[1], g.p[2]);
    let pct = [p00 * c[0] + p10 * c[1], p10 * c[0] + p11 * c[1]];
    let s = c[0] * pct[0] + c[1] * pct[1] + r;
    if !(s.is_finite() && s > 0.0) {
        return None;
    }
    let residual = y - (c[0] * g.x[0] + c[1] * g.x[1]);
    let k = [pct[0] / s, pct[1] / s];
    let x = [g.x[0] + k[0] * residual, g.x[1] + k[1] * residual];
    let i_kc = [
        [1.0 - k[0] * c[0], -(k[0] * c[1])],
        [-(k[1] * c[0]), 1.0 - k[1] * c[1]],
    ];
    let mut p = congruence(&i_kc, &g.p);
    if r != 0.0 {
        p = [
            p[0] + k[0] * k[0] * r,
            p[1] + k[1] * k[0] * r,
            p[2] + k[1] * k[1] * r,
        ];
    }
    let out = Est { x, p };
    (out.x[0] + out.x[1] + out.p[0] + out.p[1] + out.p[2])
        .is_finite()
        .then_some(out)
}

/// The smoother gain `J = Z Aᵀ P⁻¹` by solving `P Jᵀ = A Z` (Cholesky;
/// where `P` is singular, a coincident event and sample after a perfect
/// update, the minimum-norm solution through the pseudo-inverse of the
/// symmetric `P` with the same cut-off `1e-12 max|P|` as `smoother_gain`).
#[inline]
pub fn smoother_gain(z: &[f64; 3], a: &Mat2, p: &[f64; 3]) -> Option<Mat2> {
    let zf = [[z[0], z[1]], [z[1], z[2]]];
    let rhs = crate::sim::batch::plan::mat_mul(a, &zf);
    let (p00, p10, p11) = (p[0], p[1], p[2]);
    if p00 > 0.0 {
        let l00 = p00.sqrt();
        let l10 = p10 / l00;
        let d = p11 - l10 * l10;
        if d > 0.0 {
            let l11 = d.sqrt();
            let mut jt = [[0.0; 2]; 2];
            for col in 0..2 {
                let y0 = rhs[0][col] / l00;
                let y1 = (rhs[1][col] - l10 * y0) / l11;
                let x1 = y1 / l11;
                let x0 = (y0 - l10 * x1) / l00;
                jt[0][col] = x0;
                jt[1][col] = x1;
            }
            let j = [[jt[0][0], jt[1][0]], [jt[0][1], jt[1][1]]];
            if j.iter().flatten().all(|v| v.is_finite()) {
                return Some(j);
            }
        }
    }
    let pinv = pinv_sym(p00, p10, p11)?;
    let jt = crate::sim::batch::plan::mat_mul(&pinv, &rhs);
    Some([[jt[0][0], jt[1][0]], [jt[0][1], jt[1][1]]])
}

/// Pseudo-inverse of a symmetric PSD 2×2 matrix, eigenvalues below
/// `1e-12 max|P|` dropped.
fn pinv_sym(p00: f64, p10: f64, p11: f64) -> Option<Mat2> {
    let amax = p00.abs().max(p10.abs()).max(p11.abs());
    let eps = 1e-12 * amax.max(f64::MIN_POSITIVE);
    let tr = 0.5 * (p00 + p11);
    let h = (0.25 * (p00 - p11) * (p00 - p11) + p10 * p10).sqrt();
    let mut out = [[0.0; 2]; 2];
    for lambda in [tr + h, tr - h] {
        if lambda.abs() <= eps {
            continue;
        }
        // Eigenvector of λ: (p10, λ − p00) or (λ − p11, p10), the longer.
        let (v1, v2) = ([p10, lambda - p00], [lambda - p11, p10]);
        let n1 = v1[0] * v1[0] + v1[1] * v1[1];
        let n2 = v2[0] * v2[0] + v2[1] * v2[1];
        let (v, nn) = if n1 >= n2 { (v1, n1) } else { (v2, n2) };
        let v = if nn > 0.0 {
            [v[0] / nn.sqrt(), v[1] / nn.sqrt()]
        } else if p00 >= p11 {
            [1.0, 0.0]
        } else {
            [0.0, 1.0]
        };
        for i in 0..2 {
            for j in 0..2 {
                out[i][j] += v[i] * v[j] / lambda;
            }
        }
    }
    out.iter().flatten().all(|v| v.is_finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};
    use twin_estimation::discretise::Discrete;
    use twin_estimation::kalman::{Gaussian, Row};

    fn gauss(e: &Est) -> Gaussian<2> {
        Gaussian {
            x: Vector2::new(e.x[0], e.x[1]),
            p: Matrix2::new(e.p[0], e.p[1], e.p[1], e.p[2]),
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-14 * a.abs().max(b.abs()).max(1e-300)
    }

    /// The plain steps against the estimation crate's (a second
    /// implementation): predict, both updates and the smoother gain, the
    /// singular (perfect update, zero interval) case included.
    #[test]
    fn steps_match_the_estimation_crate() {
        let g = Est {
            x: [1.2e-3, -0.7],
            p: [4e-8, 3e-6, 9e-4],
        };
        let a = [[0.99, 4.9e-5], [-0.41, 0.97]];
        let (b, q) = ([2e-6, 0.08], [[1e-12, 2e-11], [2e-11, 3e-9]]);
        let d = Discrete {
            a: Matrix2::new(a[0][0], a[0][1], a[1][0], a[1][1]),
            b: nalgebra::Matrix2x1::new(b[0], b[1]),
            q: Matrix2::new(q[0][0], q[0][1], q[1][0], q[1][1]),
        };
        let u = 3.3;
        let mine = predict(&g, &a, &b, &q, u);
        let theirs = twin_estimation::kalman::predict(&gauss(&g), &d, &nalgebra::Vector1::new(u));
        let m = gauss(&mine);
        assert!(m.x.iter().zip(theirs.x.iter()).all(|(a, b)| close(*a, *b)));
        assert!(m.p.iter().zip(theirs.p.iter()).all(|(a, b)| close(*a, *b)));
        for (c, r) in [([1.0, 0.0], 0.0), ([1.0, 2.5e-8], 1e-9)] {
            let mine = update(&g, c, 1.1e-3, r).expect("update");
            let (theirs, _) = twin_estimation::kalman::update(
                &gauss(&g),
                &Row::<2>::new(c[0], c[1]),
                1.1e-3,
                r,
                "test",
            )
            .expect("update");
            let m = gauss(&mine);
            assert!(m.x.iter().zip(theirs.x.iter()).all(|(a, b)| close(*a, *b)));
            assert!(
                m.p.iter()
                    .zip(theirs.p.iter())
                    .all(|(a, b)| (a - b).abs() <= 1e-14 * g.p[2])
            );
        }
        let post = update(&g, [1.0, 0.0], 1.1e-3, 0.0).expect("perfect");
        let pn = predict(&post, &a, &b, &q, u);
        let zero = [[1.0, 0.0], [0.0, 1.0]];
        for (aa, next) in [(a, pn.p), (zero, post.p)] {
            let j = smoother_gain(&post.p, &aa, &next).expect("gain");
            let theirs = twin_estimation::smoother::smoother_gain(
                &gauss(&post).p,
                &Matrix2::new(aa[0][0], aa[0][1], aa[1][0], aa[1][1]),
                &gauss(&Est {
                    x: [0.0; 2],
                    p: next,
                })
                .p,
            )
            .expect("gain");
            for (i, row) in j.iter().enumerate() {
                for (k, v) in row.iter().enumerate() {
                    assert!(
                        (v - theirs[(i, k)]).abs() <= 1e-12,
                        "J[{i}][{k}] {v} vs {}",
                        theirs[(i, k)]
                    );
                }
            }
        }
    }
}
