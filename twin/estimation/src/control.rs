//! Controllers of the paper's section IV-C: PD on the estimate, proportional
//! ILC over the reference period (eq. 20 corrected), and the ILC gain search.

use crate::EstimationError;

/// PD on the estimate: `u = u_ff + K_p (r − θ̂) + K_d (ṙ − θ̂̇)`.
///
/// Units: `K_p` in V/rad, `K_d` in V·s/rad (the paper's 1200 and 0.15 read in
/// these units give, on a 79 mdeg/V stage near 1.2 kHz, a closed-loop damping
/// ratio near 0.5: the paper says PD "improves both the settling time and the
/// damping ratio").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pd {
    /// Proportional gain [V/rad].
    pub kp_v_per_rad: f64,
    /// Derivative gain [V·s/rad].
    pub kd_v_s_per_rad: f64,
}

impl Pd {
    /// The input \[V\].
    #[inline]
    pub fn input_v(
        &self,
        feedforward_v: f64,
        reference_rad: f64,
        reference_rate_rad_s: f64,
        angle_est_rad: f64,
        rate_est_rad_s: f64,
    ) -> f64 {
        feedforward_v
            + self.kp_v_per_rad * (reference_rad - angle_est_rad)
            + self.kd_v_s_per_rad * (reference_rate_rad_s - rate_est_rad_s)
    }
}

/// Proportional ILC (eq. 20 corrected): `u_{j+1}(k) = u_j(k) + G (r(k+1) − x̂(k+1))`
/// over a period of `N_s` slow samples, with `x̂` the a priori estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Ilc {
    /// Learning gain `G` [V/rad].
    pub gain_v_per_rad: f64,
    input_v: Vec<f64>,
    error_rad: Vec<f64>,
    iteration: u64,
    /// The learning filter: `None` learns every harmonic (eq. 20 as printed).
    harmonics: Option<HarmonicProjection>,
}

/// A zero-phase learning filter (a "Q-filter" of the ILC literature): the
/// projection of one period's error onto harmonics `0..=H` of the period, by
/// its discrete Fourier series.
///
/// Why it exists (docs/design.md, "ILC stability"): with the one-sample lead of
/// eq. 20, plain proportional ILC on an underdamped axis driven below its
/// resonance is unstable at every gain `G > 0`. Above the resonance the lead
/// plant `z P(z)` has a phase near −157° (Table I's axis at 2 kHz), where
/// `|1 − G z P(z)| > 1` for any positive `G`; the error at that harmonic grows
/// by that factor each iteration. Learning only the harmonics where the phase
/// stays within ±90° makes the learned part converge for
/// `0 < G < 2 cos φ_m / |z P(z)|_m` at each kept harmonic `m`; the rest keeps
/// the input it started with.
#[derive(Debug, Clone, PartialEq)]
struct HarmonicProjection {
    /// `cos(2π m k / N_s)` and `sin(2π m k / N_s)`, harmonic-major, `m = 1..=H`.
    cos: Vec<f64>,
    sin: Vec<f64>,
    harmonics: usize,
}

impl HarmonicProjection {
    fn new(period_samples: usize, harmonics: usize) -> Self {
        let n = period_samples as f64;
        let mut cos = Vec::with_capacity(harmonics * period_samples);
        let mut sin = Vec::with_capacity(harmonics * period_samples);
        for m in 1..=harmonics {
            for k in 0..period_samples {
                let phase = std::f64::consts::TAU * (m * k) as f64 / n;
                cos.push(phase.cos());
                sin.push(phase.sin());
            }
        }
        Self {
            cos,
            sin,
            harmonics,
        }
    }

    /// Replace `e` by its projection onto harmonics `0..=H`.
    fn project(&self, e: &mut [f64]) {
        let ns = e.len();
        let n = ns as f64;
        let mean = e.iter().sum::<f64>() / n;
        let mut coeffs = Vec::with_capacity(self.harmonics);
        for m in 0..self.harmonics {
            let (c, s) = (
                &self.cos[m * ns..(m + 1) * ns],
                &self.sin[m * ns..(m + 1) * ns],
            );
            let a: f64 = e.iter().zip(c).map(|(x, c)| x * c).sum();
            let b: f64 = e.iter().zip(s).map(|(x, s)| x * s).sum();
            // The Nyquist harmonic (2m = N_s) is its own image: weight 1, not 2.
            let w = if 2 * (m + 1) == ns { 1.0 } else { 2.0 } / n;
            coeffs.push((w * a, w * b));
        }
        for (k, x) in e.iter_mut().enumerate() {
            let mut v = mean;
            for (m, (a, b)) in coeffs.iter().enumerate() {
                v += a * self.cos[m * ns + k] + b * self.sin[m * ns + k];
            }
            *x = v;
        }
    }
}

impl Ilc {
    /// ILC over `period_samples` samples, its input initiated at `initial_v`
    /// (the paper initiates it at zero).
    /// `None` for an empty period, an initial input of another length, or a
    /// non-finite gain or initial input.
    pub fn new(period_samples: usize, gain_v_per_rad: f64, initial_v: Vec<f64>) -> Option<Self> {
        if period_samples == 0
            || initial_v.len() != period_samples
            || !gain_v_per_rad.is_finite()
            || initial_v.iter().any(|v| !v.is_finite())
        {
            return None;
        }
        Some(Self {
            gain_v_per_rad,
            input_v: initial_v,
            error_rad: vec![0.0; period_samples],
            iteration: 0,
            harmonics: None,
        })
    }

    /// Learn only harmonics `0..=harmonics` of the period (a zero-phase
    /// Q-filter on the learning increment; see [`Ilc`] and docs/design.md, "ILC
    /// stability"). `None` when `2 · harmonics > N_s` (beyond Nyquist).
    pub fn with_learned_harmonics(mut self, harmonics: usize) -> Option<Self> {
        let ns = self.error_rad.len();
        if 2 * harmonics > ns {
            return None;
        }
        self.harmonics = Some(HarmonicProjection::new(ns, harmonics));
        Some(self)
    }

    /// The learned harmonics `H`, or `None` when every harmonic is learned.
    pub fn learned_harmonics(&self) -> Option<usize> {
        self.harmonics.as_ref().map(|h| h.harmonics)
    }

    /// The input of this iteration at phase `k` \[V\].
    #[inline]
    pub fn input_v(&self, k: usize) -> f64 {
        self.input_v[k % self.input_v.len()]
    }

    /// Record `r(k+1) − x̂(k+1)` for phase `k` of the current iteration.
    ///
    /// # Errors
    /// A non-finite reference or estimate ([`EstimationError::NonFinite`]),
    /// which would otherwise enter every later input; nothing is recorded.
    #[inline]
    pub fn record(
        &mut self,
        k: usize,
        reference_next_rad: f64,
        prior_next_rad: f64,
    ) -> Result<(), EstimationError> {
        let e = reference_next_rad - prior_next_rad;
        if !e.is_finite() {
            return Err(EstimationError::NonFinite {
                what: "ILC tracking error",
            });
        }
        let n = self.error_rad.len();
        self.error_rad[k % n] = e;
        Ok(())
    }

    /// End the iteration: `u_{j+1} = u_j + G Q(e_j)`, `Q` the identity
    /// (eq. 20) or the harmonic projection of [`Ilc::with_learned_harmonics`].
    pub fn end_iteration(&mut self) {
        if let Some(q) = &self.harmonics {
            q.project(&mut self.error_rad);
        }
        for (u, e) in self.input_v.iter_mut().zip(&self.error_rad) {
            *u += self.gain_v_per_rad * e;
        }
        self.iteration += 1;
    }

    /// Completed iterations `j`.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// The current input over the period \[V\].
    pub fn inputs_v(&self) -> &[f64] {
        &self.input_v
    }
}

/// One evaluated gain of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainCost {
    /// Gain [V/rad].
    pub gain_v_per_rad: f64,
    /// Steady-state tracking error (RMS, rad); infinite if the run diverged.
    pub cost_rad: f64,
}

/// The result of the ILC gain search of section IV-C.
#[derive(Debug, Clone, PartialEq)]
pub struct GainSearch {
    /// The wide grid.
    pub coarse: Vec<GainCost>,
    /// The refined search inside the stable region.
    pub fine: Vec<GainCost>,
    /// The gain with the smallest steady-state tracking error of the fine search.
    pub chosen_v_per_rad: f64,
}

/// Section IV-C: evaluate `cost` on a wide `coarse` grid, then on the `fine`
/// grid (the paper: 10–200) and choose the gain with minimum steady-state
/// tracking error. Non-finite costs (diverged runs) count as infinite.
/// `None` when no fine gain gives a finite cost.
pub fn search_ilc_gain<E>(
    coarse: &[f64],
    fine: &[f64],
    mut cost: impl FnMut(f64) -> Result<f64, E>,
) -> Result<Option<GainSearch>, E> {
    let mut eval = |gs: &[f64]| -> Result<Vec<GainCost>, E> {
        gs.iter()
            .map(|&g| {
                let c = cost(g)?;
                Ok(GainCost {
                    gain_v_per_rad: g,
                    cost_rad: if c.is_finite() { c } else { f64::INFINITY },
                })
            })
            .collect()
    };
    let coarse = eval(coarse)?;
    let fine = eval(fine)?;
    let best = fine
        .iter()
        .filter(|c| c.cost_rad.is_finite())
        .min_by(|a, b| a.cost_rad.total_cmp(&b.cost_rad))
        .map(|c| c.gain_v_per_rad);
    Ok(best.map(|chosen_v_per_rad| GainSearch {
        coarse,
        fine,
        chosen_v_per_rad,
    }))
}
