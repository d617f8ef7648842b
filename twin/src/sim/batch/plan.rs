//! What a batched run of one case and one update model needs, computed once
//! per scene ([`Plan`]) and once per seed ([`SeedPlan`]), as plain numbers
//! the CPU lanes and the GPU kernel read alike (docs/design.md, "Batched
//! engine").
//!
//! Conventions: `Mat2` is row-major `[[a₀₀, a₀₁], [a₁₀, a₁₁]]`; the plant is
//! the `[plant]` modal axis `x = [θ, θ̇]` (paper eq. 1) with its exact ZOH
//! transition over one tick `Φ₁, Γ₁` and over one slow period `Φ_N, Γ_N`;
//! the filter's `A_τ, B_τ, Q_τ` for `τ = 0 … N` ticks are the 2-state
//! filter's own `TickCache` entries (eqs. 11–12, 15–16 corrected).

use twin_estimation::ThresholdUpdate;
use twin_estimation::discretise::{TickCache, discretise};
use twin_mechanics::ModalAxis;
use twin_mechanics::modal::Mat2;

use crate::model::axis::periodic_disturbance;
use crate::model::derived::Derived;
use crate::model::filter::{filter_config, initial_estimate};
use crate::scene::{Case, ControlKind, Scene, ThresholdSensor, UpdateModel};
use crate::sim::batch::error::BatchError;
use crate::sim::streams::Streams;

/// At most this many crossings of one level in one direction per cycle
/// (the per-phase slots of the metrics; Table I has one).
pub const MAX_OCCURRENCES: usize = 4;

/// The control law of the batched run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BatchControl {
    /// The feedforward alone.
    None,
    /// PD on the filter's posterior (section IV-C): `u = w u_ff + K_p (r − θ̂)
    /// + K_d (ṙ − θ̂̇)`.
    Pd {
        /// `K_p` [V/rad].
        kp_v_per_rad: f64,
        /// `K_d` [V·s/rad].
        kd_v_s_per_rad: f64,
        /// `w`: 1 with `control.pd.feedforward`, else 0.
        feedforward_weight: f64,
    },
}

/// One scene's constants for one case and update model.
#[derive(Debug, Clone)]
pub struct Plan {
    /// `N`, ticks per slow period.
    pub ticks_per_sample: u32,
    /// `N_s`, slow periods per cycle.
    pub samples_per_cycle: u32,
    /// Slow periods in the run (`cycles · N_s`).
    pub total_samples: u32,
    /// First kept cycle (metrics over `[first, cycles)`).
    pub first_kept_cycle: u32,
    /// Cycles in the run.
    pub cycles: u32,
    /// `T_t` [s].
    pub tick_s: f64,
    /// Plant `Φ₁, Γ₁` over one tick.
    pub phi_tick: Mat2,
    /// See `phi_tick`.
    pub gamma_tick: [f64; 2],
    /// Plant `Φ_N, Γ_N` over one slow period.
    pub phi_period: Mat2,
    /// See `phi_period`.
    pub gamma_period: [f64; 2],
    /// Lower factor `L` of the plant's period noise `Q_d(N T_t)` (zero
    /// without noise).
    pub noise_chol: Mat2,
    /// `B_j = Q_j Φ_{N−j}ᵀ Q_N⁻¹`, `j = 0 … N`: the mean noise at tick `j`
    /// of a period given its end value (the crossing search's path).
    pub bridge: Vec<Mat2>,
    /// `Φ₁ʲ`, `j = 0 … N`: the free response at tick `j` of a period (the
    /// crossing search's closed form, [`SeedPlan::tick_response`]).
    pub tick_phi: Vec<Mat2>,
    /// `Σ_{i=1}^{j} Φ₁^{j−i} Γ₁`, `j = 0 … N`: the response at tick `j` to the
    /// input held from the period's start.
    pub tick_gamma: Vec<[f64; 2]>,
    /// The angle rows of `tick_phi`, `tick_gamma` and `bridge` as columns
    /// over `j = 0 … N` (`Φ₀₀, Φ₀₁, S₀, B₀₀, B₀₁`): the search's closed form
    /// over all ticks as five vector operations.
    pub tick_angle_rows: [Vec<f64>; 5],
    /// `ω²`, `2ζω`, `g ω²` of the true axis (the crossing search's bound on
    /// the angular acceleration).
    pub accel: [f64; 3],
    /// Hysteresis offset δu [V] (eq. 2).
    pub hysteresis_v: f64,
    /// True analog gain `1 + ε`.
    pub analog_gain: f64,
    /// True analog noise σ [rad].
    pub analog_noise_std_rad: f64,
    /// Threshold levels [rad] (empty: no threshold sensing).
    pub levels_rad: Vec<f64>,
    /// The threshold update model.
    pub update: ThresholdUpdate,
    /// Filter `A_τ`, `τ = 0 … N`.
    pub fa: Vec<Mat2>,
    /// Filter `B_τ`.
    pub fb: Vec<[f64; 2]>,
    /// Filter `Q_τ`.
    pub fq: Vec<Mat2>,
    /// Analog `R = σ_f²`.
    pub r_analog: f64,
    /// Timing-aware rows: `C_t A_h⁻¹`, `C_t A_h⁻¹ B_h`, `C_t A_c`, `C_t B_c`.
    pub half_row: [f64; 2],
    /// See `half_row`.
    pub half_input: f64,
    /// See `half_row`.
    pub rate_row: [f64; 2],
    /// See `half_row`.
    pub rate_input: f64,
    /// Initial estimate `x̂₀` and `P₀`.
    pub x0: [f64; 2],
    /// See `x0`.
    pub p0: Mat2,
    /// The true initial state `[r(0), 0]`.
    pub plant_x0: [f64; 2],
    /// Control law.
    pub control: BatchControl,
    /// `u_ff(k)` [V], `r(k)` [rad], `ṙ(k)` [rad/s], `k = 0 … N_s − 1`.
    pub feedforward_v: Vec<f64>,
    /// See `feedforward_v`.
    pub reference_rad: Vec<f64>,
    /// See `feedforward_v`.
    pub reference_rate_rad_s: Vec<f64>,
    /// Divergence limit [rad].
    pub limit_rad: f64,
    /// Whether the plant has white input noise.
    pub plant_noise: bool,
    /// The threshold filter's event gate on `ν²/S` (`0`: off), as `twin
    /// run` applies it (`thresholds.capacitive.event_gate_nis`, capacitive
    /// sensor only, so `0` for every scene the engine covers today).
    pub event_gate_nis: f64,
}

/// One tone of a seed's periodic disturbance as the interval stepping uses
/// it: `d(t) = a sin(ω t + φ)` held per tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchTone {
    /// `a` [V].
    pub amplitude_v: f64,
    /// `e^{iφ}` as `(cos, sin)`: the phasor at tick 0.
    pub start: [f64; 2],
    /// `e^{iωT_t}`: one tick's rotation.
    pub per_tick: [f64; 2],
    /// `e^{iωN T_t}`: one period's rotation.
    pub per_period: [f64; 2],
    /// `G = Σ_{j<N} Φ₁^{N−1−j} Γ₁ e^{iωT_t j}` (complex, per state): the
    /// period's response to the unit phasor, `[re θ, im θ, re θ̇, im θ̇]`.
    pub response: [f64; 4],
}

/// One seed's own data: its tones (drawn from `twin run`'s disturbance
/// stream, so both engines see the same periodic disturbance).
#[derive(Debug, Clone, PartialEq)]
pub struct SeedPlan {
    /// The `base_seed` its streams are keyed by (the scene's, or a lane's
    /// own: [`SeedPlan::new_at`]).
    pub base_seed: u64,
    /// The seed index.
    pub seed_index: u64,
    /// The tones.
    pub tones: Vec<BatchTone>,
    /// Sum of the tone amplitudes [V] (bound of `|d|`).
    pub tone_bound_v: f64,
    /// Per tone, `H_j = Σ_{i=1}^{j} Φ₁^{j−i} Γ₁ e^{iωT_t (i−1)}`, `j = 0 … N`
    /// (`[re θ, im θ, re θ̇, im θ̇]`, tone `t` at `t (N + 1) + j`): the state
    /// at tick `j` of a period is `Φ₁ʲ x + (Σ Φ₁^{j−i} Γ₁) u + Σ_t a_t
    /// Im(z_t H_j)` plus the bridge noise, for the phasor `z_t` at the
    /// period's start (`H_N` is the tone's `response`).
    pub tick_response: Vec<[f64; 4]>,
    /// The angle parts of `tick_response` as columns over `j = 0 … N`: tone
    /// `t`'s `re θ` at `2t (N + 1) + j`, its `im θ` at `(2t + 1)(N + 1) + j`.
    pub tick_angle_response: Vec<f64>,
}

/// `a b`.
pub(crate) fn mat_mul(a: &Mat2, b: &Mat2) -> Mat2 {
    [
        [
            a[0][0] * b[0][0] + a[0][1] * b[1][0],
            a[0][0] * b[0][1] + a[0][1] * b[1][1],
        ],
        [
            a[1][0] * b[0][0] + a[1][1] * b[1][0],
            a[1][0] * b[0][1] + a[1][1] * b[1][1],
        ],
    ]
}

/// `a v`.
#[inline]
pub(crate) fn mat_vec(a: &Mat2, v: &[f64; 2]) -> [f64; 2] {
    [
        a[0][0] * v[0] + a[0][1] * v[1],
        a[1][0] * v[0] + a[1][1] * v[1],
    ]
}

fn transpose(a: &Mat2) -> Mat2 {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}

/// `L` with `L Lᵀ = Q` for a symmetric PSD `Q` (a zero column where a
/// pivot is not positive: no noise).
fn cholesky(q: &Mat2) -> Mat2 {
    if q[0][0] > 0.0 {
        let l00 = q[0][0].sqrt();
        let l10 = q[1][0] / l00;
        [[l00, 0.0], [l10, (q[1][1] - l10 * l10).max(0.0).sqrt()]]
    } else {
        [[0.0, 0.0], [0.0, q[1][1].max(0.0).sqrt()]]
    }
}

fn from_na(m: &nalgebra::Matrix2<f64>) -> Mat2 {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

/// Why case `case` of a scene is outside the batched engine, if it is
/// (what [`Plan::new`] checks first).
///
/// # Errors
/// [`BatchError::Unsupported`] naming the first uncovered scene key.
pub fn coverage(s: &Scene, d: &Derived, case: &Case) -> Result<(), BatchError> {
    let no = |key: &str, why: &str| {
        Err(BatchError::Unsupported {
            key: key.to_owned(),
            why: why.to_owned(),
        })
    };
    if d.stage.is_some() {
        return no(
            "stage.plant",
            "stage plants are stepped by twin run only (modal axis here)",
        );
    }
    if s.thresholds.sensor == ThresholdSensor::Capacitive {
        return no(
            "thresholds.sensor",
            "capacitive thresholds (late events) are not batched",
        );
    }
    if case.control == ControlKind::Ilc {
        return no(
            "case.control",
            "ILC is not batched (its gain search runs in twin run)",
        );
    }
    if s.gyro.enabled {
        return no(
            "gyro.enabled",
            "the gyro and interval calibration are not batched",
        );
    }
    if s.filter.lowpass_hz.is_some() {
        return no("filter.lowpass_hz", "the rate low-pass is not batched");
    }
    if !s.fault.is_off() {
        return no("fault", "injected faults are not batched");
    }
    Ok(())
}

impl Plan {
    /// The constants of case `case` with update model `update`.
    ///
    /// # Errors
    /// [`BatchError::Unsupported`] for a scene outside the engine (naming the
    /// key), [`BatchError::Setup`] for a model that cannot be discretised.
    pub fn new(
        s: &Scene,
        d: &Derived,
        case: &Case,
        update: UpdateModel,
    ) -> Result<Self, BatchError> {
        coverage(s, d, case)?;
        let n = s.timing.ticks_per_sample;
        let axis = ModalAxis {
            natural_freq_hz: s.plant.natural_freq_hz,
            damping_ratio: s.plant.damping_ratio,
            gain_rad_per_v: s.plant.gain_rad_per_v,
        };
        let tick_s = d.tick_s;
        let (phi_tick, gamma_tick) = axis.transition(tick_s);
        let (phi_period, gamma_period) = axis.transition(f64::from(n) * tick_s);
        let psd = d.true_input_psd_v2_s;
        let q_n = axis.process_noise_cov(f64::from(n) * tick_s, psd);
        let plant_noise = psd > 0.0;
        let bridge: Vec<Mat2> = (0..=n)
            .map(|j| bridge_gain(&axis, tick_s, psd, j, n, &q_n))
            .collect();
        let (mut tick_phi, mut tick_gamma) = (vec![[[1.0, 0.0], [0.0, 1.0]]], vec![[0.0; 2]]);
        for j in 1..=n as usize {
            let g = mat_vec(&phi_tick, &tick_gamma[j - 1]);
            tick_phi.push(mat_mul(&phi_tick, &tick_phi[j - 1]));
            tick_gamma.push([g[0] + gamma_tick[0], g[1] + gamma_tick[1]]);
        }
        let w = axis.natural_freq_rad_s();
        let cfg = filter_config(s, d, update);
        let est = |e| BatchError::Setup { source: e };
        let cache = TickCache::new(&cfg.model, tick_s, n as usize).map_err(est)?;
        let (mut fa, mut fb, mut fq) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..=u64::from(n) {
            let e = cache.get(t).map_err(est)?;
            fa.push(from_na(&e.a));
            fb.push([e.b[(0, 0)], e.b[(1, 0)]]);
            fq.push(from_na(&e.q));
        }
        let half = discretise(&cfg.model, 0.5 * tick_s).map_err(est)?;
        let a_inv = half.a.try_inverse().ok_or(BatchError::Setup {
            source: twin_estimation::EstimationError::InvalidParameter {
                name: "model",
                reason: "half-tick transition is singular".to_owned(),
            },
        })?;
        let half_row = cfg.c_threshold * a_inv;
        let half_input = (half_row * half.b)[(0, 0)];
        let rate_row = cfg.c_threshold * cfg.model.a;
        let rate_input = (cfg.c_threshold * cfg.model.b)[(0, 0)];
        let init = initial_estimate(d);
        let levels_rad = if update == UpdateModel::None {
            Vec::new()
        } else {
            s.thresholds.levels_rad.clone()
        };
        let control = match case.control {
            ControlKind::Pd => BatchControl::Pd {
                kp_v_per_rad: s.control.pd.kp_v_per_rad,
                kd_v_s_per_rad: s.control.pd.kd_v_s_per_rad,
                feedforward_weight: if s.control.pd.feedforward { 1.0 } else { 0.0 },
            },
            _ => BatchControl::None,
        };
        let tick_angle_rows: [Vec<f64>; 5] = [
            tick_phi.iter().map(|f| f[0][0]).collect(),
            tick_phi.iter().map(|f| f[0][1]).collect(),
            tick_gamma.iter().map(|g| g[0]).collect(),
            bridge.iter().map(|b: &Mat2| b[0][0]).collect(),
            bridge.iter().map(|b: &Mat2| b[0][1]).collect(),
        ];
        Ok(Self {
            ticks_per_sample: n,
            samples_per_cycle: d.samples_per_cycle as u32,
            total_samples: s.metrics.cycles * d.samples_per_cycle as u32,
            first_kept_cycle: s.metrics.cycles.saturating_sub(s.metrics.averaged_cycles),
            cycles: s.metrics.cycles,
            tick_s,
            phi_tick,
            gamma_tick,
            phi_period,
            gamma_period,
            noise_chol: cholesky(&q_n),
            bridge,
            tick_phi,
            tick_gamma,
            tick_angle_rows,
            accel: [
                w * w,
                2.0 * axis.damping_ratio * w,
                axis.gain_rad_per_v * w * w,
            ],
            hysteresis_v: s.plant.hysteresis_fraction * d.disturbance_scale_v,
            analog_gain: 1.0 + case.analog_gain_error,
            analog_noise_std_rad: d.analog_noise_std_rad,
            levels_rad,
            update: cfg.update,
            fa,
            fb,
            fq,
            r_analog: cfg.r_analog,
            half_row: [half_row[(0, 0)], half_row[(0, 1)]],
            half_input,
            rate_row: [rate_row[(0, 0)], rate_row[(0, 1)]],
            rate_input,
            x0: [init.x[0], init.x[1]],
            p0: from_na(&init.p),
            plant_x0: [d.reference_rad[0], 0.0],
            control,
            feedforward_v: d.feedforward_v.clone(),
            reference_rad: d.reference_rad.clone(),
            reference_rate_rad_s: d.reference_rate_rad_s.clone(),
            limit_rad: crate::model::axis::DivergenceLimit::new(
                d.amplitude_rad.max(s.reference.max_rad.abs()),
            )
            .limit_rad,
            plant_noise,
            event_gate_nis: crate::sim::run::event_gate(s).unwrap_or(0.0),
        })
    }

    /// The metric slots: `N_s` sample phases, then per level and direction
    /// (falling, rising) [`MAX_OCCURRENCES`] occurrences, in
    /// [`PhaseKey`](twin_estimation::metrics::PhaseKey) order.
    pub fn slots(&self) -> usize {
        self.samples_per_cycle as usize + self.levels_rad.len() * 2 * MAX_OCCURRENCES
    }
}

/// `B_j = Q_j Φ(N−j)ᵀ Q_N⁻¹` (zero without noise or at `j = 0`; `I` at `N`).
fn bridge_gain(axis: &ModalAxis, tick_s: f64, psd: f64, j: u32, n: u32, q_n: &Mat2) -> Mat2 {
    let det = q_n[0][0] * q_n[1][1] - q_n[0][1] * q_n[1][0];
    if psd <= 0.0 || j == 0 || det <= 0.0 {
        return [[0.0; 2]; 2];
    }
    let q_j = axis.process_noise_cov(f64::from(j) * tick_s, psd);
    let phi = axis.phi(f64::from(n - j) * tick_s);
    let inv = [
        [q_n[1][1] / det, -q_n[0][1] / det],
        [-q_n[1][0] / det, q_n[0][0] / det],
    ];
    mat_mul(&mat_mul(&q_j, &transpose(&phi)), &inv)
}

impl SeedPlan {
    /// Seed `seed_index`'s tones: `twin run`'s draw from its disturbance
    /// stream ([`Streams`]), and their per-period responses on `plan`.
    ///
    /// # Errors
    /// [`BatchError::Disturbance`] for an invalid band or amplitude.
    pub fn new(s: &Scene, d: &Derived, plan: &Plan, seed_index: u64) -> Result<Self, BatchError> {
        Self::new_at(s, d, plan, s.base_seed, seed_index)
    }

    /// Seed `seed_index` under `base_seed` instead of the scene's own: the
    /// seed `twin run` runs with `--set base_seed=…` (a sweep's seeds, each
    /// with its own base seed, in one batch).
    ///
    /// # Errors
    /// [`BatchError::Disturbance`] for an invalid band or amplitude.
    pub fn new_at(
        s: &Scene,
        d: &Derived,
        plan: &Plan,
        base_seed: u64,
        seed_index: u64,
    ) -> Result<Self, BatchError> {
        let mut rng = Streams::new(base_seed, seed_index);
        let periodic = periodic_disturbance(s, &mut rng.disturbance, d.disturbance_scale_v)
            .map_err(|source| BatchError::Disturbance { source })?;
        let n = plan.ticks_per_sample;
        let mut tick_response = Vec::with_capacity(periodic.tones.len() * (n as usize + 1));
        let tones: Vec<BatchTone> = periodic
            .tones
            .iter()
            .map(|t| {
                let step = std::f64::consts::TAU * t.freq_hz * plan.tick_s;
                let mut g = [0.0; 4];
                tick_response.push(g);
                // Σ_j Φ₁^{N−1−j} Γ₁ e^{iωT j}, by Horner from j = 0; after
                // step j it is H_{j+1}.
                for j in 0..n {
                    let (sj, cj) = (step * f64::from(j)).sin_cos();
                    let re = mat_vec(&plan.phi_tick, &[g[0], g[2]]);
                    let im = mat_vec(&plan.phi_tick, &[g[1], g[3]]);
                    g = [
                        re[0] + plan.gamma_tick[0] * cj,
                        im[0] + plan.gamma_tick[0] * sj,
                        re[1] + plan.gamma_tick[1] * cj,
                        im[1] + plan.gamma_tick[1] * sj,
                    ];
                    tick_response.push(g);
                }
                let (sp, cp) = t.phase_rad.sin_cos();
                let (st, ct) = step.sin_cos();
                let (sn, cn) = (step * f64::from(n)).sin_cos();
                BatchTone {
                    amplitude_v: t.amplitude_v,
                    start: [cp, sp],
                    per_tick: [ct, st],
                    per_period: [cn, sn],
                    response: g,
                }
            })
            .collect();
        let tone_bound_v = tones.iter().map(|t| t.amplitude_v).sum();
        let stride = n as usize + 1;
        let mut tick_angle_response = Vec::with_capacity(2 * tick_response.len());
        for h in tick_response.chunks(stride) {
            tick_angle_response.extend(h.iter().map(|v| v[0]));
            tick_angle_response.extend(h.iter().map(|v| v[1]));
        }
        Ok(Self {
            base_seed,
            seed_index,
            tones,
            tone_bound_v,
            tick_response,
            tick_angle_response,
        })
    }
}
