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
//! One tick costs six 2×2 blocks (as 6-wide vector operations) plus `E u`
//! (6×4 twice) when the input changed; the pose is reconstructed on demand
//! (6×12), one component in 12 products ([`ModalLinearPlant::component`]).
//! `n` ticks with the input held cost the same as one once the blocks for
//! `n` ticks are formed (cached for the last `n` used); the state at any
//! tick inside a held interval costs one `exp_m1`/`sin_cos` per mode
//! ([`ModalLinearPlant::component_after`]), for threshold-crossing
//! searches. Measured (`benches/stage.rs`, 2-core machine under load): at a
//! 1 µs tick 31 ns per tick with the pose (dense [`super::LinearPlant`]:
//! 47 ns), 16 ns with one component, 24 ns per 50-tick interval (≈ 2100×
//! real time), 160 ns per probe.

use nalgebra::{Complex, DMatrix, DVector, SMatrix, SVector};

use super::MultiAxisPlant;
use super::linear::{Linearisation, energy_scale};
use crate::{MechanicsError, Result, require_positive};

type V6 = SVector<f64, 6>;
type M6 = SMatrix<f64, 6, 6>;
type M6x4 = SMatrix<f64, 6, 4>;

/// Per mode `c = 1 − e^{σt} cos ωt`, `s = e^{σt} sin ωt`:
/// `P(t) = I − [[c, −s], [s, c]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Blocks {
    c: V6,
    s: V6,
}

/// The exactly discretised 12-state linear plant in real modal coordinates
/// (module docs). Same physics as [`super::LinearPlant`] (agreement to
/// rounding is tested), with exact multi-tick steps. The modal coordinates
/// are kept as two 6-vectors (`z₁`, `z₂` of every mode) so that the block
/// update and the reconstruction are plain 6-wide vector operations.
#[derive(Debug, Clone)]
pub struct ModalLinearPlant {
    /// Per mode `(σ, ω)` of `λ = σ + iω` \[1/s, rad/s\].
    poles: [(f64, f64); 6],
    /// Blocks over one tick.
    tick_blocks: Blocks,
    /// Cached blocks for `cached_n` ticks.
    cached_n: u64,
    cached_blocks: Blocks,
    /// Modal equilibrium per volt, `T⁻¹ [K⁻¹B; 0]`, `z₁` and `z₂` rows.
    eq1: M6x4,
    eq2: M6x4,
    /// Equilibrium of the last input, and that input.
    last_u: [f64; 4],
    z_eq1: V6,
    z_eq2: V6,
    /// Reconstruction `[q; q̇] = T z`, split by rows (q, q̇) and by the
    /// modal coordinate (`z₁`, `z₂`).
    q1: M6,
    q2: M6,
    v1: M6,
    v2: M6,
    /// `z = T⁻¹ x`.
    inv_basis: SMatrix<f64, 12, 12>,
    z1: V6,
    z2: V6,
    tick: u64,
    tick_s: f64,
}

fn blocks(poles: &[(f64, f64); 6], t_s: f64) -> Blocks {
    let mut b = Blocks {
        c: V6::zeros(),
        s: V6::zeros(),
    };
    for (m, (sigma, omega)) in poles.iter().enumerate() {
        let em1 = (sigma * t_s).exp_m1();
        let (sn, cs) = (omega * t_s).sin_cos();
        let half = (0.5 * omega * t_s).sin();
        b.c[m] = 2.0 * half * half - em1 * cs;
        b.s[m] = (1.0 + em1) * sn;
    }
    b
}

/// `z + (P − I)(z − z_eq)` per mode (module docs).
#[inline]
fn relax(z1: &mut V6, z2: &mut V6, e1: &V6, e2: &V6, b: &Blocks) {
    let d1 = *z1 - e1;
    let d2 = *z2 - e2;
    *z1 += b.s.component_mul(&d2) - b.c.component_mul(&d1);
    *z2 -= b.s.component_mul(&d1) + b.c.component_mul(&d2);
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
            .chain(tick_blocks.c.iter())
            .chain(tick_blocks.s.iter())
            .all(|v| v.is_finite());
        if !all_finite {
            return Err(not_modal("real modal form", f64::NAN));
        }
        let rows = |r0: usize, odd: usize| M6::from_fn(|r, c| basis[(r0 + r, 2 * c + odd)]);
        let eq = |odd: usize| M6x4::from_fn(|r, c| eq_per_v[(2 * r + odd, c)]);
        Ok(Self {
            poles,
            tick_blocks,
            cached_n: 1,
            cached_blocks: tick_blocks,
            eq1: eq(0),
            eq2: eq(1),
            last_u: [0.0; 4],
            z_eq1: V6::zeros(),
            z_eq2: V6::zeros(),
            q1: rows(0, 0),
            q2: rows(0, 1),
            v1: rows(6, 0),
            v2: rows(6, 1),
            inv_basis,
            z1: V6::zeros(),
            z2: V6::zeros(),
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
        for m in 0..6 {
            let (c, s) = (b.c[m], b.s[m]);
            i_minus_p[(2 * m, 2 * m)] = c;
            i_minus_p[(2 * m, 2 * m + 1)] = -s;
            i_minus_p[(2 * m + 1, 2 * m)] = s;
            i_minus_p[(2 * m + 1, 2 * m + 1)] = c;
        }
        let basis = SMatrix::<f64, 12, 12>::from_fn(|r, c| {
            let m = if c % 2 == 0 {
                if r < 6 { &self.q1 } else { &self.v1 }
            } else if r < 6 {
                &self.q2
            } else {
                &self.v2
            };
            m[(r % 6, c / 2)]
        });
        let eq = SMatrix::<f64, 12, 4>::from_fn(|r, c| {
            if r % 2 == 0 {
                self.eq1[(r / 2, c)]
            } else {
                self.eq2[(r / 2, c)]
            }
        });
        let p = SMatrix::<f64, 12, 12>::identity() - i_minus_p;
        (basis * p * self.inv_basis, basis * i_minus_p * eq)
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
        let z = self.inv_basis * x;
        for m in 0..6 {
            self.z1[m] = z[2 * m];
            self.z2[m] = z[2 * m + 1];
        }
    }

    /// The state `[q; q̇]` (SI).
    pub fn state(&self) -> [f64; 12] {
        let (q, v) = (self.pose(), self.velocity());
        std::array::from_fn(|i| if i < 6 { q[i] } else { v[i - 6] })
    }

    /// One state component `[q; q̇][row]` (`row < 12`; 12 products); NaN for
    /// a row out of range.
    pub fn component(&self, row: usize) -> f64 {
        self.component_of(row, &self.z1, &self.z2)
    }

    fn component_of(&self, row: usize, z1: &V6, z2: &V6) -> f64 {
        let (a, b) = match row {
            0..6 => (&self.q1, &self.q2),
            6..12 => (&self.v1, &self.v2),
            _ => return f64::NAN,
        };
        let r = row % 6;
        a.row(r).transpose().dot(z1) + b.row(r).transpose().dot(z2)
    }

    /// The modal equilibrium of `u`, cached for the last input.
    #[inline]
    fn update_equilibrium(&mut self, leg_voltages_v: &[f64; 4]) {
        if *leg_voltages_v != self.last_u {
            let u = SVector::<f64, 4>::from_column_slice(leg_voltages_v);
            self.z_eq1 = self.eq1 * u;
            self.z_eq2 = self.eq2 * u;
            self.last_u = *leg_voltages_v;
        }
    }

    /// Advances `n` ticks with the voltages held: exactly `n` calls of
    /// [`MultiAxisPlant::advance_tick`] (to rounding) at the cost of one once
    /// the blocks for `n` are cached (the last `n` used is cached; a new `n`
    /// costs one `exp_m1`/`sin_cos` per mode).
    pub fn advance_ticks(&mut self, n: u64, leg_voltages_v: &[f64; 4]) {
        if n == 0 {
            return;
        }
        self.update_equilibrium(leg_voltages_v);
        let b = if n == 1 {
            &self.tick_blocks
        } else {
            if n != self.cached_n {
                self.cached_blocks = blocks(&self.poles, n as f64 * self.tick_s);
                self.cached_n = n;
            }
            &self.cached_blocks
        };
        relax(&mut self.z1, &mut self.z2, &self.z_eq1, &self.z_eq2, b);
        self.tick += n;
    }

    /// State component `[q; q̇][row]` after `n` more ticks with the voltages
    /// held, without advancing (one `exp_m1`/`sin_cos` per mode; `n` need not
    /// be the cached one): for locating a threshold crossing inside a held
    /// interval. NaN for a row out of range.
    pub fn component_after(&self, row: usize, n: u64, leg_voltages_v: &[f64; 4]) -> f64 {
        let u = SVector::<f64, 4>::from_column_slice(leg_voltages_v);
        let (e1, e2) = (self.eq1 * u, self.eq2 * u);
        let (mut z1, mut z2) = (self.z1, self.z2);
        let b = blocks(&self.poles, n as f64 * self.tick_s);
        relax(&mut z1, &mut z2, &e1, &e2, &b);
        self.component_of(row, &z1, &z2)
    }
}

impl MultiAxisPlant for ModalLinearPlant {
    fn advance_tick(&mut self, leg_voltages_v: &[f64; 4]) {
        self.update_equilibrium(leg_voltages_v);
        relax(
            &mut self.z1,
            &mut self.z2,
            &self.z_eq1,
            &self.z_eq2,
            &self.tick_blocks,
        );
        self.tick += 1;
    }

    fn pose(&self) -> [f64; 6] {
        let q = self.q1 * self.z1 + self.q2 * self.z2;
        std::array::from_fn(|i| q[i])
    }

    fn velocity(&self) -> [f64; 6] {
        let v = self.v1 * self.z1 + self.v2 * self.z2;
        std::array::from_fn(|i| v[i])
    }

    fn tick(&self) -> u64 {
        self.tick
    }
}
