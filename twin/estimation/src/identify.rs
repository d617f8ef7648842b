//! Identification of one axis's second-order model
//! `H(s) = g ω_n² / (s² + 2ζω_n s + ω_n²)` (angle per volt) from a recorded
//! frequency response or a free decay — how the paper's section V obtained
//! `f_n = 678 Hz`, `ζ = 1.8 %` and the gain of its stage (modal analysis).
//!
//! Three estimators, each with a jackknife uncertainty (leave one point, one
//! group of points, or one block of a decay out; `σ² = (n−1)/n Σ (θ_(i) − θ̄_(·))²`), which
//! reflects the actual residual scatter rather than an assumed noise model:
//!
//! * [`circle_fit`]: the circle fit of modal analysis (Ewins, *Modal Testing*,
//!   §4.3). For viscous damping the *mobility* `Y = jω H` is an exact circle
//!   through the origin: with `t = (ω² − ω_n²)/(2ζω_nω)`,
//!   `Y = D/(1 + jt)`, `D = g ω_n/(2ζ)`, so around the centre `c = D/2` the
//!   point sits at angle `ψ = ψ_0 − 2 atan t`. The points near resonance
//!   (`|Y| ≥ |Y|_max/2`, i.e. within ±120° of arc) are fitted with a circle
//!   (Kåsa's algebraic least squares); then the angle-spacing relation
//!   `ω_i² = ω_n² + 2ζω_n · ω_i tan((ψ_0 − ψ_i)/2)` — the half-power /
//!   angle-spacing method written for every point, not one pair — is solved by
//!   linear least squares for `ω_n², 2ζω_n`, with the resonance angle `ψ_0`
//!   found by a 1-D search. The modal constant (the diameter `D`) gives the
//!   static gain `g = 2ζ D / ω_n`.
//! * [`least_squares_frf`]: the cross-check, a linear least-squares fit of
//!   `H (ω_n² − ω² + j 2ζω_n ω) = g ω_n²` over every point (Levy), reweighted
//!   by `1/|ω_n² − ω² + j2ζω_nω|` from the previous iterate
//!   (Sanathanan–Koerner), which converges to the output-error fit.
//! * [`free_decay`]: Prony's method (`y_k = α₁ y_{k−1} + α₂ y_{k−2} + β` by
//!   least squares; the discrete poles `z = e^{sT}` give `ω_n = |s|`,
//!   `ζ = −Re s/|s|`) as the start of a nonlinear least-squares fit
//!   (Gauss–Newton with step halving) of the damped sinusoid
//!   `e^{−ζω_n t}(c₁ cos ω_d t + c₂ sin ω_d t) + b`, which removes Prony's
//!   noise bias and its ill-conditioning at many samples per cycle. The
//!   jackknife leaves out one of ten contiguous blocks. A decay carries no
//!   input, so no gain.

use nalgebra::{Complex, DMatrix, DVector};

use crate::{EstimationError, Result};

/// One point of a measured receptance `H(jω) = θ/u` [rad/V].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrfPoint {
    /// Excitation frequency \[Hz\].
    pub freq_hz: f64,
    /// Complex receptance [rad/V].
    pub h_rad_per_v: Complex<f64>,
}

/// A parameter estimate with its standard uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The estimate on all the data.
    pub value: f64,
    /// Jackknife standard deviation.
    pub std: f64,
}

/// A second-order model of one axis, identified.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisIdentification {
    /// Which estimator.
    pub method: &'static str,
    /// Natural frequency `f_n` \[Hz\].
    pub natural_freq_hz: Estimate,
    /// Damping ratio `ζ`.
    pub damping_ratio: Estimate,
    /// Static gain `g` [rad/V] (`None` from a free decay).
    pub gain_rad_per_v: Option<Estimate>,
    /// Points (or equations) the estimate used.
    pub points_used: usize,
    /// RMS of the model's residual over the points used, in the data's units
    /// (rad/V for a response, rad for a decay).
    pub residual_rms: f64,
}

/// Parameters of one fit, before the jackknife.
#[derive(Debug, Clone, Copy)]
struct Fit {
    wn: f64,
    zeta: f64,
    gain: Option<f64>,
}

fn bad(name: &'static str, reason: &str) -> EstimationError {
    EstimationError::InvalidParameter {
        name,
        reason: reason.to_owned(),
    }
}

fn omega(p: &FrfPoint) -> f64 {
    2.0 * std::f64::consts::PI * p.freq_hz
}

/// The receptance of the model at `ω`.
pub fn receptance(wn: f64, zeta: f64, gain: f64, w: f64) -> Complex<f64> {
    Complex::new(gain * wn * wn, 0.0) / Complex::new(wn * wn - w * w, 2.0 * zeta * wn * w)
}

fn check_points(points: &[FrfPoint], min: usize) -> Result<()> {
    if points.len() < min {
        return Err(bad(
            "points",
            &format!("need at least {min} response points, got {}", points.len()),
        ));
    }
    for w in points.windows(2) {
        if w[1].freq_hz.partial_cmp(&w[0].freq_hz) != Some(std::cmp::Ordering::Greater) {
            return Err(bad("points", "frequencies must be strictly increasing"));
        }
    }
    if points.iter().any(|p| {
        !(p.freq_hz.is_finite()
            && p.freq_hz > 0.0
            && p.h_rad_per_v.re.is_finite()
            && p.h_rad_per_v.im.is_finite())
    }) {
        return Err(bad(
            "points",
            "frequencies must be finite and > 0, responses finite",
        ));
    }
    Ok(())
}

/// Least squares `min ‖M θ − r‖` by SVD with unit-norm columns (the unknowns
/// differ by many orders of magnitude).
fn lstsq(m: DMatrix<f64>, r: DVector<f64>) -> Result<DVector<f64>> {
    let mut m = m;
    let mut scale = DVector::<f64>::zeros(m.ncols());
    for (j, mut col) in m.column_iter_mut().enumerate() {
        let n = col.norm();
        if !(n.is_finite() && n > 0.0) {
            return Err(EstimationError::NonFinite {
                what: "identification: degenerate least-squares column",
            });
        }
        col /= n;
        scale[j] = n;
    }
    let sol = m
        .svd(true, true)
        .solve(&r, 1e-12)
        .map_err(|_| EstimationError::NonFinite {
            what: "identification least squares",
        })?;
    Ok(sol.component_div(&scale))
}

/// `(n−1)/n Σ (θ_i − θ̄)²`, square-rooted.
fn jackknife_std(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    if values.len() < 2 {
        return f64::NAN;
    }
    let mean = values.iter().sum::<f64>() / n;
    ((n - 1.0) / n * values.iter().map(|v| (v - mean).powi(2)).sum::<f64>()).sqrt()
}

fn finish(
    method: &'static str,
    full: Fit,
    leave_out: &[Fit],
    points_used: usize,
    residual_rms: f64,
) -> AxisIdentification {
    let two_pi = 2.0 * std::f64::consts::PI;
    let f: Vec<f64> = leave_out.iter().map(|x| x.wn / two_pi).collect();
    let z: Vec<f64> = leave_out.iter().map(|x| x.zeta).collect();
    let g: Vec<f64> = leave_out.iter().filter_map(|x| x.gain).collect();
    AxisIdentification {
        method,
        natural_freq_hz: Estimate {
            value: full.wn / two_pi,
            std: jackknife_std(&f),
        },
        damping_ratio: Estimate {
            value: full.zeta,
            std: jackknife_std(&z),
        },
        gain_rad_per_v: full.gain.map(|value| Estimate {
            value,
            std: jackknife_std(&g),
        }),
        points_used,
        residual_rms,
    }
}

/// The contiguous run of points around the mobility peak with
/// `|Y| ≥ |Y|_max / 2`, widened to at least `min` points.
fn resonance_band(points: &[FrfPoint], min: usize) -> (usize, usize) {
    let mag: Vec<f64> = points
        .iter()
        .map(|p| p.h_rad_per_v.norm() * omega(p))
        .collect();
    let (peak, max) = mag
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::MIN), |b, (i, m)| if m > b.1 { (i, m) } else { b });
    let (mut lo, mut hi) = (peak, peak + 1);
    while lo > 0 && mag[lo - 1] >= 0.5 * max {
        lo -= 1;
    }
    while hi < points.len() && mag[hi] >= 0.5 * max {
        hi += 1;
    }
    while hi - lo < min && (lo > 0 || hi < points.len()) {
        if lo > 0 && (hi == points.len() || mag[lo - 1] >= mag[hi]) {
            lo -= 1;
        } else {
            hi += 1;
        }
    }
    (lo, hi)
}

/// One circle fit on the mobility points `(ω_i, Y_i)`.
fn circle_once(w: &[f64], y: &[Complex<f64>]) -> Result<(Fit, f64)> {
    let n = w.len();
    // Kåsa: x² + y² + D x + E y + F = 0, linear in D, E, F.
    let m = DMatrix::from_fn(n, 3, |i, j| match j {
        0 => y[i].re,
        1 => y[i].im,
        _ => 1.0,
    });
    let r = DVector::from_fn(n, |i, _| -y[i].norm_sqr());
    let s = lstsq(m, r)?;
    let c = Complex::new(-0.5 * s[0], -0.5 * s[1]);
    let radius2 = c.norm_sqr() - s[2];
    if !(radius2.is_finite() && radius2 > 0.0) {
        return Err(EstimationError::NonFinite {
            what: "circle fit: no real circle",
        });
    }
    let radius = radius2.sqrt();
    // Angles around the centre, unwrapped in frequency order.
    let mut psi = Vec::with_capacity(n);
    for (i, yi) in y.iter().enumerate() {
        let a = (yi - c).arg();
        let a = match psi.last() {
            Some(&prev) if i > 0 => {
                let mut a = a;
                while a - prev > std::f64::consts::PI {
                    a -= 2.0 * std::f64::consts::PI;
                }
                while a - prev < -std::f64::consts::PI {
                    a += 2.0 * std::f64::consts::PI;
                }
                a
            }
            _ => a,
        };
        psi.push(a);
    }
    // Angle spacing: ω_i² = a + b ω_i tan((ψ_0 − ψ_i)/2), a = ω_n², b = 2ζω_n.
    let solve = |psi0: f64| -> Option<(f64, f64, f64)> {
        let m = DMatrix::from_fn(n, 2, |i, j| match j {
            0 => 1.0,
            _ => w[i] * (0.5 * (psi0 - psi[i])).tan(),
        });
        let r = DVector::from_fn(n, |i, _| w[i] * w[i]);
        let s = lstsq(m.clone(), r.clone()).ok()?;
        let res = (m * &s - r).norm_squared();
        res.is_finite().then_some((s[0], s[1], res))
    };
    // ψ_0 starts at the direction of the centre seen from the origin (the
    // resonance point of an ideal mobility circle is the origin's antipode).
    // Brought to the branch of the unwrapped angles.
    let mid = psi[n / 2];
    let mut psi0 = c.arg();
    while psi0 - mid > std::f64::consts::PI {
        psi0 -= 2.0 * std::f64::consts::PI;
    }
    while psi0 - mid < -std::f64::consts::PI {
        psi0 += 2.0 * std::f64::consts::PI;
    }
    let cost = |p: f64| solve(p).map_or(f64::INFINITY, |s| s.2);
    let (mut lo, mut hi) = (psi0 - 0.6, psi0 + 0.6);
    let g = 0.5 * (5.0_f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut f1, mut f2) = (cost(x1), cost(x2));
    for _ in 0..80 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = cost(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = cost(x2);
        }
    }
    let psi0 = 0.5 * (lo + hi);
    let (a, b, _) = solve(psi0).ok_or(EstimationError::NonFinite {
        what: "circle fit: angle spacing",
    })?;
    if !(a > 0.0 && b > 0.0) {
        return Err(EstimationError::NonFinite {
            what: "circle fit: angle spacing gives no damped resonance",
        });
    }
    let wn = a.sqrt();
    let zeta = b / (2.0 * wn);
    let resonance = c + Complex::from_polar(radius, psi0);
    let gain = (2.0 * zeta * 2.0 * radius / wn).copysign(resonance.re);
    // Residual in receptance units: the mobility divided by jω.
    let h = w.iter().zip(y).map(|(&wi, yi)| yi / Complex::new(0.0, wi));
    Ok(with_residual(wn, zeta, gain, w, h))
}

/// The fit `(ω_n, ζ, gain)` and the RMS of its residual against the
/// receptances `h` at the frequencies `w` [rad/s].
fn with_residual(
    wn: f64,
    zeta: f64,
    gain: f64,
    w: &[f64],
    h: impl Iterator<Item = Complex<f64>>,
) -> (Fit, f64) {
    let rms = (w
        .iter()
        .zip(h)
        .map(|(&wi, hi)| (hi - receptance(wn, zeta, gain, wi)).norm_sqr())
        .sum::<f64>()
        / w.len() as f64)
        .sqrt();
    (
        Fit {
            wn,
            zeta,
            gain: Some(gain),
        },
        rms,
    )
}

/// Circle fit of the mobility near resonance (see the module doc). Needs at
/// least 6 points in (or widened around) the resonance band.
pub fn circle_fit(points: &[FrfPoint]) -> Result<AxisIdentification> {
    const MIN: usize = 6;
    check_points(points, MIN)?;
    let (lo, hi) = resonance_band(points, MIN);
    let band = &points[lo..hi];
    let w: Vec<f64> = band.iter().map(omega).collect();
    let y: Vec<Complex<f64>> = band
        .iter()
        .zip(&w)
        .map(|(p, &wi)| Complex::new(0.0, wi) * p.h_rad_per_v)
        .collect();
    let (full, rms) = circle_once(&w, &y)?;
    let mut loo = Vec::with_capacity(w.len());
    for i in 0..w.len() {
        let wi: Vec<f64> = w
            .iter()
            .enumerate()
            .filter(|e| e.0 != i)
            .map(|e| *e.1)
            .collect();
        let yi: Vec<Complex<f64>> = y
            .iter()
            .enumerate()
            .filter(|e| e.0 != i)
            .map(|e| *e.1)
            .collect();
        loo.push(circle_once(&wi, &yi)?.0);
    }
    Ok(finish("circle_fit", full, &loo, w.len(), rms))
}

/// Jackknife groups of the least-squares fit (leave-one-out over hundreds of
/// points costs hundreds of fits for the same answer).
const FRF_GROUPS: usize = 20;

/// One Sanathanan–Koerner least-squares fit of the receptance.
fn frf_ls_once(w: &[f64], h: &[Complex<f64>]) -> Result<(Fit, f64)> {
    let n = w.len();
    let mut weight = vec![1.0 / w.iter().fold(0.0_f64, |m, wi| m.max(wi * wi)); n];
    let mut theta = DVector::<f64>::zeros(3);
    for _ in 0..12 {
        // Unknowns a0 = ω_n², a1 = 2ζω_n, b0 = g ω_n²:
        // Re: Re H a0 − Im H ω a1 − b0 = Re H ω²; Im: Im H a0 + Re H ω a1 = Im H ω².
        let m = DMatrix::from_fn(2 * n, 3, |r, j| {
            let i = r / 2;
            let (hr, hi) = (h[i].re, h[i].im);
            let v = match (r % 2, j) {
                (0, 0) => hr,
                (0, 1) => -hi * w[i],
                (0, _) => -1.0,
                (_, 0) => hi,
                (_, 1) => hr * w[i],
                _ => 0.0,
            };
            weight[i] * v
        });
        let rhs = DVector::from_fn(2 * n, |r, _| {
            let i = r / 2;
            let v = if r % 2 == 0 { h[i].re } else { h[i].im };
            weight[i] * v * w[i] * w[i]
        });
        theta = lstsq(m, rhs)?;
        for (wt, &wi) in weight.iter_mut().zip(w) {
            let den = Complex::new(theta[0] - wi * wi, theta[1] * wi).norm();
            *wt = if den > 0.0 { 1.0 / den } else { *wt };
        }
    }
    if !(theta[0] > 0.0 && theta[1] > 0.0) {
        return Err(EstimationError::NonFinite {
            what: "least-squares FRF fit gives no damped resonance",
        });
    }
    let wn = theta[0].sqrt();
    let zeta = theta[1] / (2.0 * wn);
    let gain = theta[2] / theta[0];
    Ok(with_residual(wn, zeta, gain, w, h.iter().copied()))
}

/// Least-squares fit of the second-order receptance over every point (the
/// cross-check of [`circle_fit`]). Needs at least 4 points.
pub fn least_squares_frf(points: &[FrfPoint]) -> Result<AxisIdentification> {
    check_points(points, 4)?;
    let w: Vec<f64> = points.iter().map(omega).collect();
    let h: Vec<Complex<f64>> = points.iter().map(|p| p.h_rad_per_v).collect();
    let (full, rms) = frf_ls_once(&w, &h)?;
    // Delete-a-group jackknife: group `g` is every point `i ≡ g (mod G)`, so
    // each group spans the whole sweep (resonance included).
    let groups = FRF_GROUPS.min(w.len());
    let mut loo = Vec::with_capacity(groups);
    for g in 0..groups {
        let keep = |i: usize| i % groups != g;
        let wi: Vec<f64> = w
            .iter()
            .enumerate()
            .filter(|e| keep(e.0))
            .map(|e| *e.1)
            .collect();
        let hi: Vec<Complex<f64>> = h
            .iter()
            .enumerate()
            .filter(|e| keep(e.0))
            .map(|e| *e.1)
            .collect();
        loo.push(frf_ls_once(&wi, &hi)?.0);
    }
    Ok(finish("least_squares", full, &loo, w.len(), rms))
}

/// Jackknife blocks of a free decay.
const DECAY_BLOCKS: usize = 10;

/// Fit of a free decay over the sample indices in `rows`: Prony's linear
/// prediction `y_k = α₁ y_{k−1} + α₂ y_{k−2} + β` for a start, then
/// Gauss–Newton on `y(t) = e^{−σt}(c₁ cos ω_d t + c₂ sin ω_d t) + b`.
fn decay_once(y: &[f64], dt_s: f64, rows: &[usize]) -> Result<(Fit, f64)> {
    let no_pair = EstimationError::NonFinite {
        what: "free decay: the fitted poles are not an underdamped pair",
    };
    let pr: Vec<usize> = rows.iter().copied().filter(|&k| k >= 2).collect();
    let phi = DMatrix::from_fn(pr.len(), 3, |r, j| match j {
        0 => y[pr[r] - 1],
        1 => y[pr[r] - 2],
        _ => 1.0,
    });
    let theta = lstsq(phi, DVector::from_fn(pr.len(), |r, _| y[pr[r]]))?;
    let (a1, a2) = (theta[0], theta[1]);
    // z² − a1 z − a2 = 0: a complex pair needs a1² + 4 a2 < 0.
    if !(a1 * a1 + 4.0 * a2 < 0.0 && a2 < 0.0) {
        return Err(no_pair);
    }
    let rho = (-a2).sqrt();
    let mut sigma = -rho.ln() / dt_s;
    let mut wd = (0.5 * a1 / rho).clamp(-1.0, 1.0).acos() / dt_s;
    let n = rows.len();
    let t: Vec<f64> = rows.iter().map(|&k| k as f64 * dt_s).collect();
    let basis = |sigma: f64, wd: f64| {
        DMatrix::from_fn(n, 3, |r, j| {
            let e = (-sigma * t[r]).exp();
            match j {
                0 => e * (wd * t[r]).cos(),
                1 => e * (wd * t[r]).sin(),
                _ => 1.0,
            }
        })
    };
    let target = DVector::from_fn(n, |r, _| y[rows[r]]);
    let mut c = lstsq(basis(sigma, wd), target.clone())?;
    let cost =
        |sigma: f64, wd: f64, c: &DVector<f64>| (basis(sigma, wd) * c - &target).norm_squared();
    let mut best = cost(sigma, wd, &c);
    for _ in 0..50 {
        let jac = DMatrix::from_fn(n, 5, |r, j| {
            let e = (-sigma * t[r]).exp();
            let (cs, sn) = ((wd * t[r]).cos(), (wd * t[r]).sin());
            match j {
                0 => -t[r] * e * (c[0] * cs + c[1] * sn),
                1 => t[r] * e * (-c[0] * sn + c[1] * cs),
                2 => e * cs,
                3 => e * sn,
                _ => 1.0,
            }
        });
        let resid = &target - basis(sigma, wd) * &c;
        let step = lstsq(jac, resid)?;
        let mut lambda = 1.0;
        let mut improved = false;
        for _ in 0..20 {
            let (s2, w2) = (sigma + lambda * step[0], wd + lambda * step[1]);
            let c2 = DVector::from_vec(vec![
                c[0] + lambda * step[2],
                c[1] + lambda * step[3],
                c[2] + lambda * step[4],
            ]);
            let f = cost(s2, w2, &c2);
            if f.is_finite() && f <= best {
                (sigma, wd, c) = (s2, w2, c2);
                improved = best - f > 1e-14 * best;
                best = f;
                break;
            }
            lambda *= 0.5;
        }
        if !improved {
            break;
        }
    }
    if !(sigma > 0.0 && wd > 0.0) {
        return Err(no_pair);
    }
    let wn = (sigma * sigma + wd * wd).sqrt();
    Ok((
        Fit {
            wn,
            zeta: sigma / wn,
            gain: None,
        },
        (best / n as f64).sqrt(),
    ))
}

/// Prony fit of a free decay `y` sampled every `dt_s` (see the module doc).
/// Needs at least 34 samples (ten jackknife blocks of three, and Prony's
/// start); in practice several cycles at a few samples per cycle or more.
pub fn free_decay(y: &[f64], dt_s: f64) -> Result<AxisIdentification> {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(bad("dt_s", "must be finite and > 0"));
    }
    if y.len() < 4 + 3 * DECAY_BLOCKS {
        return Err(bad(
            "samples",
            &format!(
                "need at least {} decay samples, got {}",
                4 + 3 * DECAY_BLOCKS,
                y.len()
            ),
        ));
    }
    if y.iter().any(|v| !v.is_finite()) {
        return Err(bad("samples", "must be finite"));
    }
    let rows: Vec<usize> = (0..y.len()).collect();
    let (full, rms) = decay_once(y, dt_s, &rows)?;
    let block = rows.len().div_ceil(DECAY_BLOCKS);
    let mut loo = Vec::with_capacity(DECAY_BLOCKS);
    for b in 0..DECAY_BLOCKS {
        let kept: Vec<usize> = rows
            .iter()
            .enumerate()
            .filter(|(i, _)| i / block != b)
            .map(|(_, k)| *k)
            .collect();
        loo.push(decay_once(y, dt_s, &kept)?.0);
    }
    Ok(finish("free_decay", full, &loo, rows.len(), rms))
}
