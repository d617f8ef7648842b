//! Linearisation of the rapier model about its equilibrium, and the exactly
//! discretised 12-state linear plant built from it.
//!
//! # Method (Guyan / static condensation, read off the rapier model)
//! For each platform DOF `j` and each sign, the platform is made a
//! kinematic body held at `q = ±δ_j e_j` and the legs are relaxed to static
//! equilibrium by rapier itself (joint damping temporarily raised to
//! `c = k h`, which makes every joint relax by a factor ½ per substep).
//! Central differences of the settled configuration give, per body `b`,
//! the shape `T_b = ∂[com_b; rotvec_b]/∂q` and, per joint, `S = ∂θ/∂q`. Then
//!
//! ```text
//! M = Σ_b T_bᵀ diag(m_b I, I_b) T_b      (kinetic energy with static leg shapes, Rayleigh–Ritz)
//! K = Σ_j S_jᵀ diag(k_j) S_j             (strain energy; exact static condensation)
//! C = Σ_j S_jᵀ diag(c_j) S_j             (dissipation function, physical c only)
//! B = Σ_b T_b,rotᵀ τ_b                   (virtual work of the piezo torques per volt)
//! ```
//!
//! # Step sizes
//! `δ = 1e-4` rad for rotations and `1e-4 · platform_x_m` for translations.
//! Central differences cancel the quadratic (geometric) terms, leaving a
//! relative truncation error `O(δ²) ≈ 1e-8`; rounding of positions of
//! O(1 mm) at ε ≈ 2e-16 gives `ε L/δ ≈ 1e-11`; the settle is iterated until
//! the configuration changes by less than `1e-7 δ` per step and then 100
//! steps more (rapier's own dither floor is ≈ 5e-9 δ per step), so its
//! residual enters the shapes at ≲ 1e-7 and the energies quadratically.
//!
//! # The linear plant
//! `x = [q; q̇]`, `ẋ = A x + B_c u` with `A = [[0, I], [−M⁻¹K, −M⁻¹C]]`,
//! `B_c = [[0], [M⁻¹B]]`, `u` the four leg voltages held over a tick (ZOH):
//! `[Φ Γ; 0 I] = exp([[A, B_c], [0, 0]] T_t)` (Van Loan), evaluated once,
//! in energy units (`x_b = D x`, `D = diag(√K_ii, √M_ii)`, so that every
//! state entry is in √J): in SI the entries of `A` span ~1e7 (`√K_zz` vs
//! `√I_z`) and the Padé exponential's rounding, relative to the largest
//! entry, was measured at 1.9e-11 per tick in energy units (balanced:
//! 5.6e-16, `tests/stage.rs` `modal_linear_plant_matches_dense_plant`).

use nalgebra::{DMatrix, Matrix6, SMatrix, SVector};
use rapier3d_f64::prelude::*;

use super::MultiAxisPlant;
use super::build::{INERTIA, JointHandle, LEN, MASS, RapierConfig, RapierStage, TIME, TORQUE};
use super::params::StageParams;
use crate::{MechanicsError, Result, require_positive};

/// 6×4 actuation matrix type (generalised force per volt).
pub type Mat6x4 = SMatrix<f64, 6, 4>;

/// The linearised 6-DOF platform model (SI; `q = [x y z θx θy θz]` at the
/// platform's geometric centre).
#[derive(Debug, Clone)]
pub struct Linearisation {
    /// Mass matrix `M` \[kg, kg·m, kg·m²\].
    pub mass: Matrix6<f64>,
    /// Stiffness matrix `K` \[N/m, N/rad, N·m/rad\].
    pub stiffness: Matrix6<f64>,
    /// Damping matrix `C` \[N·s/m, …\] (physical damping only).
    pub damping: Matrix6<f64>,
    /// Actuation matrix `B`: generalised force per leg volt \[N/V, N·m/V\].
    pub actuation: Mat6x4,
    /// Largest locked-translation violation of the condensed shapes,
    /// `max |J_c T|` \[m per unit q\] (rounding level when all is well).
    pub settle_residual: f64,
    /// Per body (platform first, then the leg bodies in build order) the
    /// shape `∂[origin; rotvec]/∂q` (SI).
    pub(crate) body_shapes: Vec<Matrix6<f64>>,
}

fn all_bodies(stage: &RapierStage) -> Vec<RigidBodyHandle> {
    let mut v = Vec::with_capacity(stage.leg_bodies.len() + 1);
    v.push(stage.platform);
    v.extend_from_slice(&stage.leg_bodies);
    v
}

/// Finite-difference step on body poses, internal units (1 nm, 1 µrad).
const FD_STEP: f64 = 1.0e-6;

/// Per joint, the six constraint quantities rapier works with, from body
/// poses: the three angles (`2 asin` of the relative quaternion per axis of
/// the joint frame) and the three locked relative translations in joint
/// frame 1 \[m\].
fn joint_quantities(
    stage: &RapierStage,
    poses: &[Pose],
    index_of: &dyn Fn(RigidBodyHandle) -> Option<usize>,
    j: usize,
) -> [f64; 6] {
    let rec = &stage.joints[j];
    let pose_of = |h: RigidBodyHandle| match index_of(h) {
        Some(i) => poses[i],
        None => stage
            .world
            .bodies
            .get(h)
            .map_or(Pose::IDENTITY, |rb| *rb.position()),
    };
    let f1 = pose_of(rec.body1) * rec.frame1;
    let f2 = pose_of(rec.body2) * rec.frame2;
    let mut q = f1.rotation.inverse() * f2.rotation;
    if q.w < 0.0 {
        q = -q;
    }
    let d = f1.rotation.inverse() * (f2.translation - f1.translation) / LEN;
    let a = [q.x, q.y, q.z].map(|c| 2.0 * c.clamp(-1.0, 1.0).asin());
    [a[0], a[1], a[2], d.x, d.y, d.z]
}

/// Cross-product matrix `[v]ₓ` with `[v]ₓ u = v × u`, in rapier's types
/// (the beam-theory twin is `beam::cross_matrix`).
fn cross_matrix(v: Vector) -> Matrix {
    Matrix::from_cols(
        Vector::new(0.0, v.z, -v.y),
        Vector::new(-v.z, 0.0, v.x),
        Vector::new(v.y, -v.x, 0.0),
    )
}

/// `pose` moved by `dof` (0..3: origin translation, 3..6: rotation about
/// the origin, world axes) by `step` internal units.
fn perturb(pose: &Pose, dof: usize, step: f64) -> Pose {
    let mut p = *pose;
    let mut v = [0.0; 3];
    v[dof % 3] = step;
    let v = Vector::new(v[0], v[1], v[2]);
    if dof < 3 {
        p.translation += v;
    } else {
        p.rotation = (Rotation::from_scaled_axis(v) * p.rotation).normalize();
    }
    p
}

impl Linearisation {
    /// Linearises the rapier model of `params` (module docs).
    ///
    /// # Errors
    /// Invalid parameters, a singular static problem, or a mass matrix
    /// that is not positive definite.
    pub fn new(params: &StageParams, config: &RapierConfig) -> Result<Self> {
        let mut reference = RapierStage::new(params, config)?;
        // A zero-length step applies the user changes (mass properties).
        let dt = reference.world.integration_parameters.dt;
        reference.world.integration_parameters.dt = 0.0;
        reference.step();
        reference.world.integration_parameters.dt = dt;
        let stage = &reference;
        let bodies = all_bodies(stage);
        let nb = bodies.len();
        let nj = stage.joints.len();
        let n = 6 * nb;
        let index_of = |h: RigidBodyHandle| bodies.iter().position(|x| *x == h);
        let poses: Vec<Pose> = bodies
            .iter()
            .map(|h| {
                stage
                    .world
                    .bodies
                    .get(*h)
                    .map_or(Pose::IDENTITY, |rb| *rb.position())
            })
            .collect();
        // Joint Jacobians by central differences, SI columns (m, rad).
        let mut j_theta = DMatrix::<f64>::zeros(3 * nj, n);
        let mut j_c = DMatrix::<f64>::zeros(3 * nj, n);
        let mut scratch = poses.clone();
        for (j, rec) in stage.joints.iter().enumerate() {
            for h in [rec.body1, rec.body2] {
                let Some(b) = index_of(h) else { continue };
                for dof in 0..6 {
                    scratch[b] = perturb(&poses[b], dof, FD_STEP);
                    let gp = joint_quantities(stage, &scratch, &index_of, j);
                    scratch[b] = perturb(&poses[b], dof, -FD_STEP);
                    let gm = joint_quantities(stage, &scratch, &index_of, j);
                    scratch[b] = poses[b];
                    let step_si = if dof < 3 { FD_STEP / LEN } else { FD_STEP };
                    for i in 0..3 {
                        j_theta[(3 * j + i, 6 * b + dof)] = (gp[i] - gm[i]) / (2.0 * step_si);
                        j_c[(3 * j + i, 6 * b + dof)] = (gp[3 + i] - gm[3 + i]) / (2.0 * step_si);
                    }
                }
            }
        }
        let k_diag: Vec<f64> = stage
            .joints
            .iter()
            .flat_map(|r| r.stiffness.map(|v| v / TORQUE))
            .collect();
        let c_diag: Vec<f64> = stage
            .joints
            .iter()
            .flat_map(|r| r.damping.map(|v| v / (TORQUE * TIME)))
            .collect();
        let kd = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(k_diag));
        let cd = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(c_diag));
        let k_full = j_theta.transpose() * &kd * &j_theta;
        // Static condensation onto the platform DOF (the first 6): solve
        // [K_ll J_clᵀ; J_cl 0] [x_l; λ] = −[K_lp; J_cp] q_p, constraint rows
        // scaled by the largest stiffness for conditioning.
        let nl = n - 6;
        let nc = 3 * nj;
        let kscale = k_full
            .diagonal()
            .iter()
            .fold(0.0_f64, |a, v| a.max(v.abs()))
            .max(1e-300);
        let mut kkt = DMatrix::<f64>::zeros(nl + nc, nl + nc);
        let mut rhs = DMatrix::<f64>::zeros(nl + nc, 6);
        for r in 0..nl {
            for c in 0..nl {
                kkt[(r, c)] = k_full[(6 + r, 6 + c)];
            }
            for c in 0..6 {
                rhs[(r, c)] = -k_full[(6 + r, c)];
            }
        }
        for r in 0..nc {
            for c in 0..nl {
                let v = j_c[(r, 6 + c)] * kscale;
                kkt[(nl + r, c)] = v;
                kkt[(c, nl + r)] = v;
            }
            for c in 0..6 {
                rhs[(nl + r, c)] = -j_c[(r, c)] * kscale;
            }
        }
        let sol = kkt.lu().solve(&rhs).ok_or(MechanicsError::Singular {
            what: "static condensation (KKT) matrix",
        })?;
        let mut t = DMatrix::<f64>::zeros(n, 6);
        for i in 0..6 {
            t[(i, i)] = 1.0;
        }
        for r in 0..nl {
            for c in 0..6 {
                t[(6 + r, c)] = sol[(r, c)];
            }
        }
        let residual = (&j_c * &t).amax();
        // Mass: per body, the rigid-body mass matrix of its origin DOF.
        let mut m_full = DMatrix::<f64>::zeros(n, n);
        let mut f_full = DMatrix::<f64>::zeros(n, 4);
        for (b, h) in bodies.iter().enumerate() {
            let rb = stage.world.bodies.get(*h).ok_or(MechanicsError::Singular {
                what: "missing body",
            })?;
            let m = rb.mass() / MASS;
            let i_local = rb
                .mass_properties()
                .local_mprops
                .reconstruct_inertia_matrix();
            let rot = Matrix::from_quat(*rb.rotation());
            let i_c = rot * i_local * rot.transpose() / INERTIA;
            let c = (rb.center_of_mass() - rb.position().translation) / LEN;
            let cx = cross_matrix(c);
            let blocks = [
                (0, 0, Matrix::IDENTITY * m),
                (0, 3, -cx * m),
                (3, 0, cx * m),
                (3, 3, i_c - cx * cx * m),
            ];
            for (r0, c0, blk) in blocks {
                for cc in 0..3 {
                    let col = blk.col(cc);
                    for r in 0..3 {
                        m_full[(6 * b + r0 + r, 6 * b + c0 + cc)] = col[r];
                    }
                }
            }
        }
        for (h, per_volt) in &stage.piezo {
            let Some(b) = index_of(*h) else { continue };
            for (leg, tv) in per_volt.iter().enumerate() {
                let tau = [tv.x, tv.y, tv.z];
                for i in 0..3 {
                    f_full[(6 * b + 3 + i, leg)] += tau[i] / TORQUE;
                }
            }
        }
        let to6 = |d: DMatrix<f64>| Matrix6::from_fn(|r, c| d[(r, c)]);
        let s = &j_theta * &t;
        let mass = to6(t.transpose() * &m_full * &t);
        let stiffness = to6(s.transpose() * &kd * &s);
        let damping = to6(s.transpose() * &cd * &s);
        let fb = t.transpose() * &f_full;
        let actuation = Mat6x4::from_fn(|r, c| fb[(r, c)]);
        let body_shapes = (0..nb)
            .map(|b| Matrix6::from_fn(|r, c| t[(6 * b + r, c)]))
            .collect();
        let sym = |m: Matrix6<f64>| 0.5 * (m + m.transpose());
        let lin = Self {
            mass: sym(mass),
            stiffness: sym(stiffness),
            damping: sym(damping),
            actuation,
            settle_residual: residual,
            body_shapes,
        };
        lin.mass
            .cholesky()
            .ok_or(MechanicsError::NotPositiveDefinite {
                what: "mass matrix",
            })?;
        Ok(lin)
    }

    /// A linearisation given directly by its matrices (no rapier model),
    /// e.g. from beam theory.
    pub fn from_matrices(
        mass: Matrix6<f64>,
        stiffness: Matrix6<f64>,
        damping: Matrix6<f64>,
        actuation: Mat6x4,
    ) -> Self {
        Self {
            mass,
            stiffness,
            damping,
            actuation,
            settle_residual: 0.0,
            body_shapes: Vec::new(),
        }
    }

    /// Continuous-time `(A, B_c)` of the 12-state model (module docs).
    ///
    /// # Errors
    /// [`MechanicsError::NotPositiveDefinite`] if `M` is not.
    pub fn state_space(&self) -> Result<(SMatrix<f64, 12, 12>, SMatrix<f64, 12, 4>)> {
        let chol = self
            .mass
            .cholesky()
            .ok_or(MechanicsError::NotPositiveDefinite {
                what: "mass matrix",
            })?;
        let mk = chol.solve(&self.stiffness);
        let mc = chol.solve(&self.damping);
        let mb = chol.solve(&self.actuation);
        let mut a = SMatrix::<f64, 12, 12>::zeros();
        let mut b = SMatrix::<f64, 12, 4>::zeros();
        for i in 0..6 {
            a[(i, 6 + i)] = 1.0;
            for j in 0..6 {
                a[(6 + i, j)] = -mk[(i, j)];
                a[(6 + i, 6 + j)] = -mc[(i, j)];
            }
            for j in 0..4 {
                b[(6 + i, j)] = mb[(i, j)];
            }
        }
        Ok((a, b))
    }

    /// Static platform displacement per leg volt `K⁻¹ B` \[m/V, rad/V\].
    ///
    /// # Errors
    /// [`MechanicsError::Singular`] if `K` is singular.
    pub fn static_gain(&self) -> Result<Mat6x4> {
        self.stiffness
            .lu()
            .solve(&self.actuation)
            .ok_or(MechanicsError::Singular {
                what: "stiffness matrix",
            })
    }
}

/// Energy-unit scaling of the state `[q; q̇]`: `√K_ii` for `q_i`, `√M_ii`
/// for `q̇_i` (each scaled entry is in √J, so metres, radians and their
/// rates compare); 1 where a diagonal entry is not positive.
pub(crate) fn energy_scale(lin: &Linearisation) -> [f64; 12] {
    std::array::from_fn(|i| {
        let v = if i < 6 {
            lin.stiffness[(i, i)]
        } else {
            lin.mass[(i - 6, i - 6)]
        };
        if v.is_finite() && v > 0.0 {
            v.sqrt()
        } else {
            1.0
        }
    })
}

/// The exactly discretised (ZOH) 12-state linear plant: the fast path for
/// Monte Carlo, with the rapier model's coupling.
#[derive(Debug, Clone)]
pub struct LinearPlant {
    phi: SMatrix<f64, 12, 12>,
    gamma: SMatrix<f64, 12, 4>,
    x: SVector<f64, 12>,
    tick: u64,
    tick_s: f64,
}

impl LinearPlant {
    /// Discretises `lin` over one tick `tick_s` \[s\] (Van Loan, module docs).
    ///
    /// # Errors
    /// An invalid tick or a mass matrix that is not positive definite.
    pub fn new(lin: &Linearisation, tick_s: f64) -> Result<Self> {
        require_positive("tick_s", tick_s)?;
        let (a, b) = lin.state_space()?;
        // Balanced (module docs): x_b = D x.
        let d = energy_scale(lin);
        let mut aug = DMatrix::<f64>::zeros(16, 16);
        for i in 0..12 {
            for j in 0..12 {
                aug[(i, j)] = a[(i, j)] * tick_s * d[i] / d[j];
            }
            for j in 0..4 {
                aug[(i, 12 + j)] = b[(i, j)] * tick_s * d[i];
            }
        }
        let e = aug.exp();
        let mut phi = SMatrix::<f64, 12, 12>::zeros();
        let mut gamma = SMatrix::<f64, 12, 4>::zeros();
        for i in 0..12 {
            for j in 0..12 {
                phi[(i, j)] = e[(i, j)] * d[j] / d[i];
            }
            for j in 0..4 {
                gamma[(i, j)] = e[(i, 12 + j)] / d[i];
            }
        }
        if !phi.iter().chain(gamma.iter()).all(|v| v.is_finite()) {
            return Err(MechanicsError::NotConverged {
                what: "matrix exponential",
                residual: f64::NAN,
            });
        }
        Ok(Self {
            phi,
            gamma,
            x: SVector::zeros(),
            tick: 0,
            tick_s,
        })
    }

    /// Per-tick transition `(Φ, Γ)`.
    pub fn transition(&self) -> (&SMatrix<f64, 12, 12>, &SMatrix<f64, 12, 4>) {
        (&self.phi, &self.gamma)
    }

    /// Sets the state `[q; q̇]` (SI) and keeps the tick.
    pub fn set_state(&mut self, pose: &[f64; 6], velocity: &[f64; 6]) {
        for i in 0..6 {
            self.x[i] = pose[i];
            self.x[6 + i] = velocity[i];
        }
    }

    /// Fast-clock tick \[s\].
    pub fn tick_s(&self) -> f64 {
        self.tick_s
    }
}

impl MultiAxisPlant for LinearPlant {
    fn advance_tick(&mut self, leg_voltages_v: &[f64; 4]) {
        let u = SVector::<f64, 4>::from_column_slice(leg_voltages_v);
        self.x = self.phi * self.x + self.gamma * u;
        self.tick += 1;
    }

    fn pose(&self) -> [f64; 6] {
        [
            self.x[0], self.x[1], self.x[2], self.x[3], self.x[4], self.x[5],
        ]
    }

    fn velocity(&self) -> [f64; 6] {
        [
            self.x[6], self.x[7], self.x[8], self.x[9], self.x[10], self.x[11],
        ]
    }

    fn tick(&self) -> u64 {
        self.tick
    }
}

/// The rapier model as a [`MultiAxisPlant`]: `steps_per_tick` rapier steps
/// per tick with the leg voltages held.
#[derive(Debug)]
pub struct RapierPlant {
    stage: RapierStage,
}

impl RapierPlant {
    /// Builds the plant at rest.
    ///
    /// # Errors
    /// As [`RapierStage::new`].
    pub fn new(params: &StageParams, config: &RapierConfig) -> Result<Self> {
        Ok(Self {
            stage: RapierStage::new(params, config)?,
        })
    }

    /// The underlying rapier model.
    pub fn stage(&self) -> &RapierStage {
        &self.stage
    }

    /// Every body's true pose, in [`super::display_geometry`]'s body order
    /// ([`RapierStage::body_poses`]).
    pub fn body_poses(&self) -> Vec<super::build::BodyPose> {
        self.stage.body_poses()
    }

    /// Brings the plant to rest at the static pose of `leg_voltages_v`
    /// before a run, without advancing its tick: the voltages are ramped from
    /// their present values by a raised cosine over `ramp_steps` rapier
    /// steps (a smooth ramp excites the modes little), then held for
    /// `hold_steps` steps for the rest to decay. The tick count is
    /// unchanged, so a run started afterwards begins at tick 0 at that pose.
    /// How close to rest it ends is the caller's choice of step counts (a
    /// mode `k` decays as `exp(−ζ_k ω_k t)` over the hold).
    pub fn settle(&mut self, leg_voltages_v: &[f64; 4], ramp_steps: u64, hold_steps: u64) {
        let from = self.stage.voltages_v;
        for i in 1..=ramp_steps {
            let s = 0.5 - 0.5 * (std::f64::consts::PI * i as f64 / ramp_steps as f64).cos();
            let v: [f64; 4] = std::array::from_fn(|k| from[k] + s * (leg_voltages_v[k] - from[k]));
            self.stage.set_leg_voltages(&v);
            self.stage.step();
        }
        self.stage.set_leg_voltages(leg_voltages_v);
        for _ in 0..hold_steps {
            self.stage.step();
        }
    }

    /// Sets the platform velocity `q̇` \[m/s, rad/s\] at rest position, the
    /// legs moving with their static shapes from `lin` (excites the
    /// platform modes, not the legs' own).
    pub fn set_velocity_with_shapes(&mut self, lin: &Linearisation, velocity: &[f64; 6]) {
        let qd = SVector::<f64, 6>::from_column_slice(velocity);
        let bodies = all_bodies(&self.stage);
        // Per body: [v_origin; ω] (SI) of its static shape.
        let vels: Vec<SVector<f64, 6>> = lin.body_shapes.iter().map(|t| t * qd).collect();
        let world = &mut self.stage.world;
        for (h, v) in bodies.iter().zip(&vels) {
            if let Some(rb) = world.bodies.get_mut(*h) {
                // Internal velocity: m/s × LEN/TIME; rad/s / TIME. Rapier's
                // linvel is the centre of mass's: v_o + ω × (com − o).
                let w = Vector::new(v[3], v[4], v[5]);
                let arm = (rb.center_of_mass() - rb.position().translation) / LEN;
                let v_com = Vector::new(v[0], v[1], v[2]) + w.cross(arm);
                rb.set_linvel(v_com * (LEN / TIME), true);
                rb.set_angvel(w / TIME, true);
            }
        }
        // Multibody legs: the generalized velocity of a spherical joint is
        // the relative angular velocity ω₂ − ω₁ in joint frame 1 (world
        // orientation of body 1 times its local frame).
        let omega = |h: RigidBodyHandle| {
            bodies
                .iter()
                .position(|b| *b == h)
                .map_or(Vector::ZERO, |i| {
                    Vector::new(vels[i][3], vels[i][4], vels[i][5])
                })
        };
        for rec in &self.stage.joints {
            let JointHandle::Multibody(handle) = rec.handle else {
                continue;
            };
            let rot1 = world
                .bodies
                .get(rec.body1)
                .map_or(Rotation::IDENTITY, |rb| *rb.rotation())
                * rec.frame1.rotation;
            let w_rel = rot1.inverse() * (omega(rec.body2) - omega(rec.body1)) / TIME;
            if let Some((mb, link_id)) = world.multibody_joints.get_mut(handle) {
                let Some(dof0) = mb.link(link_id).map(|l| l.assembly_id()) else {
                    continue;
                };
                let mut gv = mb.generalized_velocity_mut();
                for (a, w) in [w_rel.x, w_rel.y, w_rel.z].into_iter().enumerate() {
                    gv[dof0 + a] = w;
                }
            }
        }
    }
}

impl MultiAxisPlant for RapierPlant {
    fn advance_tick(&mut self, leg_voltages_v: &[f64; 4]) {
        if *leg_voltages_v != self.stage.voltages_v {
            self.stage.set_leg_voltages(leg_voltages_v);
        }
        for _ in 0..self.stage.config.steps_per_tick {
            self.stage.step();
        }
        self.stage.tick += 1;
    }

    fn pose(&self) -> [f64; 6] {
        self.stage.platform_pose()
    }

    fn velocity(&self) -> [f64; 6] {
        self.stage.platform_velocity()
    }

    fn tick(&self) -> u64 {
        self.stage.tick
    }
}
