//! The linear plant of [`super::LinearPlant`] in real modal coordinates:
//! the same physics (the exact ZOH solution of `ẋ = A x + B_c u`), stepped
//! as six independent 2×2 rotations instead of a dense 12×12 product, and
//! advanced over any number of ticks with the input held in one step.
//!
//! # Real modal form (done once)
//! The six complex-conjugate eigenpairs `A v = λ v`, `λ = σ + iω` (all
//! modes underdamped), give the real basis `a = Re v`, `b = Im v` with
//! `A a = σ a − ω b`, `A b = ω a + σ b`. In `x = Σ (a z₁ + b z₂)` each mode
//! obeys `ż₁ = σ z₁ + ω z₂`, `ż₂ = −ω z₁ + σ z₂`, whose flow over `t` is
//! `P(t) = e^{σt} [[cos ωt, sin ωt], [−sin ωt, cos ωt]]`. Eigenvalues come
//! from the real Schur form of `A` (balanced to energy units: `q_i √K_ii`,
//! `q̇_i √M_ii`), eigenvectors by complex inverse iteration (normalised so
//! the largest position entry is real), both refined by two Newton steps.
//!
//! # Held input (ZOH), exact for any duration
//! With `u` held, the state relaxes to the static equilibrium
//! `x_eq = −A⁻¹ B_c u = [K⁻¹ B u; 0]` ([`super::Linearisation::static_gain`]):
//! `x(t) = x_eq + e^{At} (x(0) − x_eq)`, i.e. per mode
//! `z(t) = z_eq + P(t) (z(0) − z_eq)`. This is the same map as Van Loan's
//! `x⁺ = Φ x + Γ u` (`Φ = e^{AT}`, `Γ = (I − Φ)(−A⁻¹ B_c)`), evaluated per
//! block. `I − P` is formed as `1 − e^{σt} cos ωt = 2 sin²(ωt/2) −
//! expm1(σt) cos ωt`, so short ticks (`ωT ≈ 3e-3`) lose no digits.
//!
//! One tick costs `E u` (12×4) plus six 2×2 blocks; `n` ticks with the
//! input held cost the same once the blocks for `n` ticks are formed (cached
//! for the last `n` used); the state at any tick inside a held interval is
//! one `exp`/`sin_cos` per mode ([`ModalLinearPlant::component_after`]), for
//! threshold-crossing searches.

use nalgebra::{Complex, DMatrix, DVector, SMatrix, SVector};

use super::MultiAxisPlant;
use super::linear::{Linearisation, energy_scale};
use crate::{MechanicsError, Result, require_positive};

/// `(1 − e^{σt} cos ωt, e^{σt} sin ωt)` per mode: `P(t) = I − [[c, −s], [s, c]]`.
type Blocks = [[f64; 2]; 6];

/// The exactly discretised 12-state linear plant in real modal coordinates
/// (module docs). Same physics as [`super::LinearPlant`] (agreement to
/// rounding is tested), faster per tick and with multi-tick steps.
#[derive(Debug, Clone)]
pub struct ModalLinearPlant {
    /// Per mode `(σ, ω)` of `λ = σ + iω` \[1/s, rad/s\].
    poles: [(f64, f64); 6],
    /// Blocks over one tick.
    tick_blocks: Blocks,
    /// Cached blocks for `cached_n` ticks.
    cached_n: u64,
    cached_blocks: Blocks,
    /// Modal equilibrium per volt, `T⁻¹ [K⁻¹B; 0]`.
    eq_per_v: SMatrix<f64, 12, 4>,
    /// Reconstruction `x = T z` (SI state `[q; q̇]`).
    basis: SMatrix<f64, 12, 12>,
    /// `z = T⁻¹ x`.
    inv_basis: SMatrix<f64, 12, 12>,
    z: SVector<f64, 12>,
    tick: u64,
    tick_s: f64,
}

fn blocks(poles: &[(f64, f64); 6], t_s: f64) -> Blocks {
    poles.map(|(sigma, omega)| {
        let em1 = (sigma * t_s).exp_m1();
        let (sn, cs) = (omega * t_s).sin_cos();
        let half = (0.5 * omega * t_s).sin();
        [2.0 * half * half - em1 * cs, (1.0 + em1) * sn]
    })
}

/// `z + (P − I)(z − z_eq)` per mode (module docs).
#[inline]
fn relax(z: &mut SVector<f64, 12>, z_eq: &SVector<f64, 12>, b: &Blocks) {
    for (m, [c, s]) in b.iter().enumerate() {
        let d1 = z[2 * m] - z_eq[2 * m];
        let d2 = z[2 * m + 1] - z_eq[2 * m + 1];
        z[2 * m] += s * d2 - c * d1;
        z[2 * m + 1] -= s * d1 + c * d2;
    }
}

impl ModalLinearPlant {
    /// Builds the modal form of `lin` with tick `tick_s` \[s\], at rest.
    ///
    /// # Errors
    /// An invalid tick; a mass matrix that is not positive definite; a
    /// singular stiffness matrix; [`MechanicsError::NotConverged`] if `A`
    /// does not have six underdamped modes or their basis is singular.
    pub fn new(lin: &Linearisation, tick_s: f64) -> Result<Self> {
        require_positive("tick_s", tick_s)?;
        let (a, _) = lin.state_space()?;
        let gain = lin.static_gain()?;
        let not_modal = |what, residual| MechanicsError::NotConverged { what, residual };
        // Balance to energy units (linear::energy_scale): rounding is then
        // relative to the state's energy, not to its largest SI entry.
        let scale = energy_scale(lin);
        let dscale = |i: usize| scale[i];
        let a_s = SMatrix::<f64, 12, 12>::from_fn(|r, c| a[(r, c)] * dscale(r) / dscale(c));
        let mut lambdas: Vec<Complex<f64>> = a_s
            .complex_eigenvalues()
            .iter()
            .copied()
            .filter(|z| z.im > 0.0)
            .collect();
        if lambdas.len() != 6 {
            return Err(not_modal(
                "six underdamped modes (complex eigenvalue pairs) of A",
                lambdas.len() as f64,
            ));
        }
        lambdas.sort_by(|x, y| x.im.total_cmp(&y.im));
        let a_c: DMatrix<Complex<f64>> =
            DMatrix::from_fn(12, 12, |r, c| Complex::new(a_s[(r, c)], 0.0));
        let mut t = SMatrix::<f64, 12, 12>::zeros();
        let mut poles = [(0.0, 0.0); 6];
        for (m, lam) in lambdas.iter().enumerate() {
            // Inverse iteration at a shift a hair off λ (keeps the LU regular).
            let shift = lam * Complex::new(1.0 + 1e-12, 1e-12);
            let mut shifted = a_c.clone();
            for i in 0..12 {
                shifted[(i, i)] -= shift;
            }
            let lu = shifted.lu();
            let mut v = DVector::<Complex<f64>>::from_fn(12, |i, _| {
                Complex::new(1.0 + 0.1 * i as f64, 0.3 - 0.05 * i as f64)
            });
            for _ in 0..3 {
                v = lu.solve(&v).ok_or(MechanicsError::Singular {
                    what: "shifted state matrix (modal inverse iteration)",
                })?;
                let n = v.norm();
                if !(n.is_finite() && n > 0.0) {
                    return Err(not_modal("modal inverse iteration", n));
                }
                v /= Complex::new(n, 0.0);
            }
            // Largest position entry real.
            let k = (0..6)
                .max_by(|&i, &j| v[i].norm().total_cmp(&v[j].norm()))
                .unwrap_or(0);
            let phase = v[k] / Complex::new(v[k].norm(), 0.0);
            v /= phase;
            // Newton on (v, λ) with v_k fixed: [A − λI, −v; e_kᵀ, 0]
            // [δv; δλ] = [−(A v − λ v); 0]. The Schur eigenvalue is good to
            // ~1e-14 |λ|; a drift σ error of that size breaks energy
            // conservation at 1e-10 over a second, so two steps are taken.
            let mut lam = *lam;
            for _ in 0..2 {
                let r = &a_c * &v - &v * lam;
                let mut jac = DMatrix::<Complex<f64>>::zeros(13, 13);
                let mut rhs = DVector::<Complex<f64>>::zeros(13);
                for i in 0..12 {
                    for j in 0..12 {
                        jac[(i, j)] = a_c[(i, j)];
                    }
                    jac[(i, i)] -= lam;
                    jac[(i, 12)] = -v[i];
                    rhs[i] = -r[i];
                }
                jac[(12, k)] = Complex::new(1.0, 0.0);
                let d = jac.lu().solve(&rhs).ok_or(MechanicsError::Singular {
                    what: "modal Newton refinement",
                })?;
                for i in 0..12 {
                    v[i] += d[i];
                }
                lam += d[12];
            }
            let lam = &lam;
            // Residual of the eigenpair, relative to ‖A‖‖v‖.
            let res = (&a_c * &v - &v * *lam).norm() / a_s.norm();
            if res.is_nan() || res >= 1e-9 {
                return Err(not_modal("modal eigenvector residual", res));
            }
            for i in 0..12 {
                t[(i, 2 * m)] = v[i].re;
                t[(i, 2 * m + 1)] = v[i].im;
            }
            poles[m] = (lam.re, lam.im);
        }
        let t_inv = t.try_inverse().ok_or(MechanicsError::Singular {
            what: "real modal basis",
        })?;
        let basis = SMatrix::<f64, 12, 12>::from_fn(|r, c| t[(r, c)] / dscale(r));
        let inv_basis = SMatrix::<f64, 12, 12>::from_fn(|r, c| t_inv[(r, c)] * dscale(c));
        let mut x_eq = SMatrix::<f64, 12, 4>::zeros();
        for i in 0..6 {
            for j in 0..4 {
                x_eq[(i, j)] = gain[(i, j)];
            }
        }
        let eq_per_v = inv_basis * x_eq;
        let tick_blocks = blocks(&poles, tick_s);
        let all_finite = basis
            .iter()
            .chain(inv_basis.iter())
            .chain(eq_per_v.iter())
            .chain(tick_blocks.iter().flatten())
            .all(|v| v.is_finite());
        if !all_finite {
            return Err(not_modal("real modal form", f64::NAN));
        }
        Ok(Self {
            poles,
            tick_blocks,
            cached_n: 1,
            cached_blocks: tick_blocks,
            eq_per_v,
            basis,
            inv_basis,
            z: SVector::zeros(),
            tick: 0,
            tick_s,
        })
    }

    /// Per mode `(σ, ω)` of the continuous poles `λ = σ ± iω` \[1/s, rad/s\],
    /// by increasing `ω`.
    pub fn poles(&self) -> [(f64, f64); 6] {
        self.poles
    }

    /// The dense transition over `n` ticks with the input held, `(Φⁿ, Γₙ)`
    /// with `x ← Φⁿ x + Γₙ u`, reconstructed from the modal form (for
    /// comparison with [`super::LinearPlant::transition`] at `n = 1`).
    pub fn transition(&self, n: u64) -> (SMatrix<f64, 12, 12>, SMatrix<f64, 12, 4>) {
        let b = blocks(&self.poles, n as f64 * self.tick_s);
        // I − P per block: [[c, −s], [s, c]].
        let mut i_minus_p = SMatrix::<f64, 12, 12>::zeros();
        for (m, [c, s]) in b.iter().enumerate() {
            i_minus_p[(2 * m, 2 * m)] = *c;
            i_minus_p[(2 * m, 2 * m + 1)] = -s;
            i_minus_p[(2 * m + 1, 2 * m)] = *s;
            i_minus_p[(2 * m + 1, 2 * m + 1)] = *c;
        }
        let p = SMatrix::<f64, 12, 12>::identity() - i_minus_p;
        (
            self.basis * p * self.inv_basis,
            self.basis * i_minus_p * self.eq_per_v,
        )
    }

    /// Fast-clock tick \[s\].
    pub fn tick_s(&self) -> f64 {
        self.tick_s
    }

    /// Sets the state `[q; q̇]` (SI) and keeps the tick.
    pub fn set_state(&mut self, pose: &[f64; 6], velocity: &[f64; 6]) {
        let mut x = SVector::<f64, 12>::zeros();
        for i in 0..6 {
            x[i] = pose[i];
            x[6 + i] = velocity[i];
        }
        self.z = self.inv_basis * x;
    }

    /// The state `[q; q̇]` (SI).
    pub fn state(&self) -> [f64; 12] {
        let x = self.basis * self.z;
        std::array::from_fn(|i| x[i])
    }

    /// One state component `[q; q̇][row]` (`row < 12`; 12 products); NaN for
    /// a row out of range.
    pub fn component(&self, row: usize) -> f64 {
        if row >= 12 {
            return f64::NAN;
        }
        self.basis.row(row).dot(&self.z.transpose())
    }

    fn equilibrium(&self, leg_voltages_v: &[f64; 4]) -> SVector<f64, 12> {
        self.eq_per_v * SVector::<f64, 4>::from_column_slice(leg_voltages_v)
    }

    /// Advances `n` ticks with the voltages held: exactly `n` calls of
    /// [`MultiAxisPlant::advance_tick`] (to rounding) at the cost of one once
    /// the blocks for `n` are cached (the last `n` used is cached; a new `n`
    /// costs one `exp_m1`/`sin_cos` per mode).
    pub fn advance_ticks(&mut self, n: u64, leg_voltages_v: &[f64; 4]) {
        if n == 0 {
            return;
        }
        let z_eq = self.equilibrium(leg_voltages_v);
        if n == 1 {
            relax(&mut self.z, &z_eq, &self.tick_blocks);
        } else {
            if n != self.cached_n {
                self.cached_blocks = blocks(&self.poles, n as f64 * self.tick_s);
                self.cached_n = n;
            }
            relax(&mut self.z, &z_eq, &self.cached_blocks);
        }
        self.tick += n;
    }

    /// State component `[q; q̇][row]` after `n` more ticks with the voltages
    /// held, without advancing (one `exp_m1`/`sin_cos` per mode; `n` need not
    /// be the cached one): for locating a threshold crossing inside a held
    /// interval. NaN for a row out of range.
    pub fn component_after(&self, row: usize, n: u64, leg_voltages_v: &[f64; 4]) -> f64 {
        if row >= 12 {
            return f64::NAN;
        }
        let z_eq = self.equilibrium(leg_voltages_v);
        let mut z = self.z;
        relax(&mut z, &z_eq, &blocks(&self.poles, n as f64 * self.tick_s));
        self.basis.row(row).dot(&z.transpose())
    }
}

impl MultiAxisPlant for ModalLinearPlant {
    fn advance_tick(&mut self, leg_voltages_v: &[f64; 4]) {
        let z_eq = self.equilibrium(leg_voltages_v);
        relax(&mut self.z, &z_eq, &self.tick_blocks);
        self.tick += 1;
    }

    fn pose(&self) -> [f64; 6] {
        let q = self.basis.fixed_rows::<6>(0) * self.z;
        std::array::from_fn(|i| q[i])
    }

    fn velocity(&self) -> [f64; 6] {
        let v = self.basis.fixed_rows::<6>(6) * self.z;
        std::array::from_fn(|i| v[i])
    }

    fn tick(&self) -> u64 {
        self.tick
    }
}
