//! The rapier3d model of the stage: a fixed frame, the rigid platform, and
//! four crab legs, each a chain of rigid segments joined by compliant joints.
//!
//! # Internal units
//! Rapier runs in millimetres, milligrams and milliseconds ([`LEN`], [`MASS`],
//! [`TIME`]), so that the platform's mass (≈ 10 mg), size (≈ 3 mm) and
//! period (≈ 1 ms) are O(1) numbers for rapier's tolerances. A quantity of
//! dimension `M^a L^b T^c` is multiplied by `MASS^a LEN^b TIME^c` on the way
//! in and divided on the way out; every public function takes and returns SI.
//!
//! # The leg chain (rigid finite elements, Gauss-lumped)
//! Each beam of length `L` carries `n` compliant joints at its Gauss–Legendre
//! nodes `s_i = (1 + ξ_i) L/2`, with lumped lengths `l_i = w_i L/2` (see
//! [`super::beam`]: this makes the chain's statics exact for `n ≥ 2`, so the
//! default is `n = 2`). The rigid bodies span from one joint to the next
//! (the knee body is L-shaped: the thigh's last piece and the shin's
//! first). The piece between the anchor and the first joint belongs to the
//! fixed frame; the piece between the last joint and the platform
//! (`0.21 L_shin` at `n = 2`, mass < 5e-4 of the platform's) is neglected.
//! Each joint locks the three relative translations (inextensible,
//! shear-rigid beam) and carries three angular springs-dampers in the beam
//! frame (axis, width, normal):
//!
//! ```text
//! k_i = [GJ, EI_op, EI_ip] / l_i · s_leg          c_i = β k_i        (β = 2ζ_rx/ω_rx, see beam::damping_beta_s)
//! ```
//!
//! # How rapier solves the chain ([`LegJoints`])
//! * [`LegJoints::Multibody`] (default): each leg is a reduced-coordinate
//!   rapier multibody rooted at its own fixed anchor body; the first
//!   `2n − 1` joints are spherical multibody joints whose springs
//!   ([`MultibodyJoint::set_spring`]) and dampers (the multibody's per-DOF
//!   damping) rapier integrates implicitly in generalized coordinates
//!   (`(M + h c + h² k) Δv = h (f − c v − k (q + h v))`, one dense solve per
//!   leg and substep: exact, no iteration). The last joint of each leg, at
//!   the platform, closes the loop: an impulse joint (three locked
//!   translations, three `MotorModel::ForceBased` motor springs), solved by
//!   PGS against the free platform. The four closures couple only through
//!   the platform's inverse mass, which is ~1e-4 of a leg's `1/(h² k)`, so
//!   PGS converges in a few warm-started iterations.
//! * [`LegJoints::Impulse`]: every joint is an impulse joint between free
//!   rigid bodies (the original model). PGS has to propagate through the
//!   light-segment chains (segments ~1e-3 of the platform's mass) and does
//!   not converge: the legs come out far too compliant (report in
//!   `examples/stage_damping.rs`).
//!
//! # Numerical damping and its compensation
//! Both spring paths are backward Euler over the substep `h = dt /
//! substeps`: the spring force is `−k (q + h v⁺)`, which adds a damper `k h`
//! to every joint. Every joint already has `c = β k`, so the added damping
//! is stiffness-proportional too: every mode gets `ζ_num = ω_n h / 2`,
//! i.e. `ζ_num / ζ_phys = h / β` for all modes alike. With
//! [`RapierConfig::compensate_numerical_damping`] the solver is given
//! `c − k h`, so the update becomes `(M + h c) Δv = h (f − c v⁺' − k q)`:
//! symplectic Euler with implicit damping. Per mode (`D = β K` diagonalises
//! with `M`, `K`): `|λ|² = 1 / (1 + 2 ζ ω h)`, so `σ = ln(1 + 2ζωh)/(2h)`,
//! exact to a relative `ζ ω h`, and the frequency is high by `(ωh)²/24`.
//! The explicit spring is stable for every mode, however stiff (the light
//! leg segments' own modes), if and only if `h ≤ 2β`: then
//! `h (h − 2β) ω² ≤ 4` for all `ω`. [`RapierStage::new`] refuses a
//! compensated model that violates it.
//!
//! # Measured against the linearisation (`examples/mode_convergence.rs`)
//! * Physical damping off, uncompensated: the fitted ζ is `ω_n h / 2` to
//!   0.1 % for all six modes at `h ≤ 2 µs` (to 4 % at 10 µs for rz, ωh =
//!   0.38) and the frequency error is second order, backward Euler's
//!   `−(5/24)(ωh)²` (rz: −2.8 % at 10 µs, −0.12 % at 2 µs, −0.03 % at 1 µs).
//! * Physical damping on, compensated, PGS converged: the error is first
//!   order, ≈ −(0.4…0.5) ζ ω h in both frequency and ζ for every mode
//!   (the compensated scheme alone would give `O((ωh)²)` in frequency and
//!   `−ζωh` in ζ), so it is the damped loop closures split from the
//!   multibody solve, and it matters where ζ ω is large: the stiff in-plane
//!   modes (stiffness-proportional damping makes ζ ∝ ω; rz: ζ = 0.25).
//!   Simulation preset, rz: −3.9 % at 10 µs, −2.2 % at 5 µs, −0.92 % at
//!   2 µs, −0.47 % at 1 µs. All six modes of both presets are within 1 %
//!   in frequency and ζ at `h = 1 µs` (test
//!   `all_six_modes_within_one_percent_at_1us_substep`), at ≈ 0.03× real
//!   time.
//! * PGS: at 10 µs, 8 iterations leave the in-plane closures unconverged
//!   (x, y, rz: −1.4 %, −3.6 %, −5.2 % in frequency; 32 iterations:
//!   −0.44 %, −0.88 %, −3.9 %, the same as 128).
//!
//! # Piezo actuation
//! A PZT layer on a beam under voltage `V` is a uniform internal bending
//! moment `M_p V` about the width axis `e₂`. On the chain it is a
//! natural (pre-)strain of every joint; its equivalent loads are a torque
//! `+M_p V e₂` on the beam's distal body and `−M_p V e₂` on its proximal
//! body (the internal bodies' contributions cancel): the knee body gets
//! `M_p V (e₂_thigh − e₂_shin)`, the platform `M_p V e₂_shin`.

use rapier3d_f64::prelude::*;

use super::beam::{LegGeom, SectionProps, damping_beta_s, gauss_legendre};
use super::params::StageParams;
use crate::{MechanicsError, Result, require_positive};

/// Internal length unit per metre (millimetres).
pub const LEN: f64 = 1.0e3;
/// Internal mass unit per kilogram (milligrams).
pub const MASS: f64 = 1.0e6;
/// Internal time unit per second (milliseconds).
pub const TIME: f64 = 1.0e3;
/// Internal torque (and angular stiffness) per N·m: `MASS·LEN²/TIME²`.
pub(crate) const TORQUE: f64 = MASS * LEN * LEN / (TIME * TIME);
/// Internal inertia per kg·m²: `MASS·LEN²`.
pub(crate) const INERTIA: f64 = MASS * LEN * LEN;

/// How the leg joints are handed to rapier (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum LegJoints {
    /// Reduced-coordinate multibody legs, closed onto the platform by one
    /// impulse joint each (default; converges).
    Multibody,
    /// Every joint an impulse joint (the original model; does not converge,
    /// kept to measure it).
    Impulse,
}

/// How rapier integrates the stage.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RapierConfig {
    /// Rapier time step `dt` \[s\]. Default 10 µs (1 substep, so
    /// `h = 10 µs`): the compensated scheme is stable for `h ≤ 2β` (27 µs
    /// for the simulation preset, 17 µs for the prototype); the out-of-plane
    /// free decays (z, rx, ry) are within 0.35 % of the linearisation in
    /// frequency and ζ, the in-plane ones (x, y, rz) within 1.4 %, 4.0 %,
    /// 7.2 % (the error grows ∝ ζωh, module docs: a 1 µs substep puts all
    /// six within 1 %); the rate is ≈ 0.2–0.29× real time
    /// (`benches/stage.rs`).
    pub step_s: f64,
    /// Rapier steps per fast-clock tick of the [`super::MultiAxisPlant`]
    /// interface (`tick = steps_per_tick · step_s`); default 1.
    pub steps_per_tick: u32,
    /// Solver substeps per step (`num_solver_iterations`); default 1: the
    /// multibody legs need no iterations, and the four loop closures
    /// converge through `pgs_iterations`.
    pub substeps: usize,
    /// PGS iterations per substep (`num_internal_pgs_iterations`) for the
    /// loop-closing impulse joints; default 8 (rx frequency error at 8 µs steps:
    /// −4.0 % with 1, −0.36 % with 4, −0.14 % with 8, −0.14 % with 32;
    /// `examples/stage_damping.rs`). The in-plane closures need more at
    /// 10 µs (x, y, rz: −1.4 %, −3.6 %, −5.2 % with 8; −0.44 %, −0.88 %,
    /// −3.9 % with 32, converged; 0.29× → 0.23× real time), fewer at
    /// smaller steps (8 suffice at h = 1 µs; `examples/mode_convergence.rs`).
    pub pgs_iterations: usize,
    /// Unbiased (stabilisation) PGS passes per substep
    /// (`num_internal_stabilization_iterations`); default 1.
    pub stabilization_iterations: usize,
    /// Warm-start the impulse joints with the previous step's impulses
    /// (`IntegrationParameters::warmstart_joints`); default true. (It helps
    /// the all-impulse legs; closures onto multibodies are not warm-started
    /// by rapier 0.36, so it changes nothing there: measured bit-identical.)
    pub warmstart_joints: bool,
    /// Multibody or all-impulse legs; default [`LegJoints::Multibody`].
    pub leg_joints: LegJoints,
    /// Pass `c − k h` as joint damping (see the module docs); default true.
    pub compensate_numerical_damping: bool,
    /// Include the physical (stiffness-proportional) damping; default true.
    /// `false` leaves only the solver's numerical damping, to measure it
    /// (needs `compensate_numerical_damping = false`: module docs).
    pub physical_damping: bool,
}

impl Default for RapierConfig {
    fn default() -> Self {
        Self {
            step_s: 10.0e-6,
            steps_per_tick: 1,
            substeps: 1,
            pgs_iterations: 8,
            stabilization_iterations: 1,
            warmstart_joints: true,
            leg_joints: LegJoints::Multibody,
            compensate_numerical_damping: true,
            physical_damping: true,
        }
    }
}

impl RapierConfig {
    /// Solver substep `h = step_s / substeps` \[s\].
    pub fn substep_s(&self) -> f64 {
        self.step_s / self.substeps as f64
    }

    /// Fast-clock tick `steps_per_tick · step_s` \[s\].
    pub fn tick_s(&self) -> f64 {
        self.step_s * f64::from(self.steps_per_tick)
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<()> {
        require_positive("step_s", self.step_s)?;
        for (name, v) in [
            ("steps_per_tick", self.steps_per_tick as usize),
            ("substeps", self.substeps),
            ("pgs_iterations", self.pgs_iterations),
        ] {
            if v == 0 {
                return Err(MechanicsError::InvalidParameter {
                    name,
                    value: 0.0,
                    requirement: "an integer >= 1",
                });
            }
        }
        Ok(())
    }
}

/// Which rapier joint realises a compliant joint.
#[derive(Debug, Clone, Copy)]
pub(crate) enum JointHandle {
    /// An impulse joint.
    Impulse,
    /// A multibody joint (its handle is that of `body2`'s link).
    Multibody(MultibodyJointHandle),
}

/// One compliant joint of a leg chain (internal units).
#[derive(Debug, Clone, Copy)]
pub(crate) struct JointRec {
    pub handle: JointHandle,
    pub body1: RigidBodyHandle,
    pub body2: RigidBodyHandle,
    /// Joint frame in `body1`'s and `body2`'s local coordinates.
    pub frame1: Pose,
    pub frame2: Pose,
    /// Angular stiffness per axis (beam frame) \[internal torque/rad\].
    pub stiffness: [f64; 3],
    /// Physical damping per axis \[internal torque·time/rad\].
    pub damping: [f64; 3],
}

/// The pose of one rigid body of the rapier model, world frame, SI: the map
/// of the body's rest points `p ↦ R (p − o) + translation` for rest origin
/// `o` (rotation at rest: the identity).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Position of the body origin \[m\] (the platform: its geometric
    /// centre; a leg body: its centre of mass), the rest origin of
    /// [`super::DisplayBody::origin_m`].
    pub translation_m: [f64; 3],
    /// Rotation from the rest orientation, unit quaternion `[x, y, z, w]`.
    pub quaternion_xyzw: [f64; 4],
}

/// The rapier model of the stage (see the module docs).
pub struct RapierStage {
    pub(crate) world: PhysicsWorld,
    pub(crate) platform: RigidBodyHandle,
    /// Dynamic leg bodies in build order (leg-major, frame to platform).
    pub(crate) leg_bodies: Vec<RigidBodyHandle>,
    pub(crate) joints: Vec<JointRec>,
    /// Per body receiving piezo torque: its handle and the torque per volt
    /// of each leg's drive \[internal torque/V\].
    pub(crate) piezo: Vec<(RigidBodyHandle, [Vector; 4])>,
    pub(crate) config: RapierConfig,
    pub(crate) params: StageParams,
    pub(crate) tick: u64,
    pub(crate) voltages_v: [f64; 4],
}

/// Mass, centre of mass and world-axis inertia (about the centre of mass)
/// of a set of straight beam pieces `(start, end, frame)`, SI.
fn pieces_mass_props(
    pieces: &[(Vector, Vector, Matrix)],
    sec: &SectionProps,
    width_m: f64,
) -> (f64, Vector, Matrix) {
    let t = sec.thickness_m;
    let w = width_m;
    let mut m_tot = 0.0;
    let mut first = Vector::ZERO;
    let parts: Vec<(f64, Vector, Matrix)> = pieces
        .iter()
        .map(|&(a, b, r)| {
            let len = (b - a).length();
            let m = sec.mass_per_length_kg_m * len;
            let local = Matrix::from_diagonal(Vector::new(
                m * (w * w + t * t) / 12.0,
                m * (len * len + t * t) / 12.0,
                m * (len * len + w * w) / 12.0,
            ));
            (m, 0.5 * (a + b), r * local * r.transpose())
        })
        .collect();
    for (m, c, _) in &parts {
        m_tot += m;
        first += *c * *m;
    }
    let com = first / m_tot;
    let mut inertia = Matrix::ZERO;
    for (m, c, i) in &parts {
        let d = *c - com;
        inertia += *i + (Matrix::IDENTITY * d.length_squared() - outer(d, d)) * *m;
    }
    (m_tot, com, inertia)
}

/// The outer product `a bᵀ` (column `j` is `a b_j`).
fn outer(a: Vector, b: Vector) -> Matrix {
    Matrix::from_cols(a * b.x, a * b.y, a * b.z)
}

impl std::fmt::Debug for RapierStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RapierStage")
            .field("bodies", &self.body_count())
            .field("joints", &self.joints.len())
            .field("config", &self.config)
            .field("tick", &self.tick)
            .finish_non_exhaustive()
    }
}

impl RapierStage {
    /// Builds the rapier model of `params`, integrated as `config` says.
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] for invalid parameters or a
    /// compensated substep `h > 2β` (unstable, module docs); as
    /// [`super::beam::platform_stiffness`]; [`MechanicsError::Model`] if
    /// rapier refuses a multibody joint.
    pub fn new(params: &StageParams, config: &RapierConfig) -> Result<Self> {
        params.validate()?;
        config.validate()?;
        let sec = SectionProps::new(&params.section);
        let beta_s = if config.physical_damping {
            damping_beta_s(params)?
        } else {
            0.0
        };
        let h_s = config.substep_s();
        if config.compensate_numerical_damping && h_s > 2.0 * beta_s {
            return Err(MechanicsError::InvalidParameter {
                name: "step_s / substeps",
                value: h_s,
                requirement: "<= 2β (twice the stiffness-proportional damping time, \
                              beam::damping_beta_s) when compensate_numerical_damping is \
                              on: the compensated spring is explicit and only the physical \
                              damping keeps the stiff leg modes stable",
            });
        }
        let h_int = h_s * TIME;

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        {
            let ip = &mut world.integration_parameters;
            ip.dt = config.step_s * TIME;
            ip.num_solver_iterations = config.substeps;
            ip.num_internal_pgs_iterations = config.pgs_iterations;
            ip.warmstart_joints = config.warmstart_joints;
            ip.num_internal_stabilization_iterations = config.stabilization_iterations;
            ip.max_ccd_substeps = 0;
        }

        let (m_p, i_p) = super::beam::platform_mass_props(params);
        let com = Vector::from(params.asymmetry.com_offset_m) * LEN;
        let platform = world.insert_body(
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(MassProperties::with_inertia_matrix(
                    com,
                    m_p * MASS,
                    Matrix::from(i_p) * INERTIA,
                )),
        );

        let n = params.segments_per_beam;
        let gauss = gauss_legendre(n);
        let mut leg_bodies = Vec::with_capacity(4 * (2 * n - 1));
        let mut joints = Vec::with_capacity(8 * n);
        let mut piezo = vec![(platform, [Vector::ZERO; 4])];
        let m_p_v = sec.piezo_moment_n_m_per_v * TORQUE;
        for k in 0..4 {
            // Each leg's anchor is its own fixed body (the frame), so each
            // multibody leg is a separate 3(2n − 1)-DOF system.
            let frame = world.insert_body(RigidBodyBuilder::fixed());
            let leg = LegGeom::new(params, k);
            let scale = params.asymmetry.leg_stiffness_scale[k];
            // Joint points (SI) with their beam frame and lumped length. The
            // leg geometry (beam theory, nalgebra) enters rapier's glam
            // vocabulary here, once.
            let mut jpts: Vec<(Vector, Matrix, f64)> = Vec::with_capacity(2 * n);
            for beam in &leg.beams {
                let r = Matrix::from(beam.frame());
                let len = beam.length_m();
                let (start, end) = (Vector::from(beam.start_m), Vector::from(beam.end_m));
                for (xi, w) in &gauss {
                    let s = 0.5 * (1.0 + xi);
                    jpts.push((start + (end - start) * s, r, 0.5 * w * len));
                }
            }
            let knee = Vector::from(leg.beams[0].end_m);
            let mut bodies_k: Vec<(RigidBodyHandle, Vector)> = Vec::with_capacity(2 * n - 1);
            for i in 0..(2 * n - 1) {
                let (a, ra, _) = jpts[i];
                let (b, rb, _) = jpts[i + 1];
                let pieces = if i == n - 1 {
                    vec![(a, knee, ra), (knee, b, rb)]
                } else {
                    vec![(a, b, ra)]
                };
                let (m, c, inertia) = pieces_mass_props(&pieces, &sec, params.section.width_m);
                let h = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .translation(c * LEN)
                        .can_sleep(false)
                        .additional_mass_properties(MassProperties::with_inertia_matrix(
                            Vector::ZERO,
                            m * MASS,
                            inertia * INERTIA,
                        )),
                );
                bodies_k.push((h, c * LEN));
                leg_bodies.push(h);
            }
            for (i, (p, r, l)) in jpts.iter().enumerate() {
                let (b1, c1) = if i == 0 {
                    (frame, Vector::ZERO)
                } else {
                    bodies_k[i - 1]
                };
                let (b2, c2) = if i == 2 * n - 1 {
                    (platform, Vector::ZERO)
                } else {
                    bodies_k[i]
                };
                let rot = Rotation::from_mat3(r);
                let p_int = *p * LEN;
                let frame1 = Pose::from_parts(p_int - c1, rot);
                let frame2 = Pose::from_parts(p_int - c2, rot);
                let stiff_si = [
                    sec.gj_n_m2 / l * scale,
                    sec.ei_out_n_m2 / l * scale,
                    sec.ei_in_n_m2 / l * scale,
                ];
                let stiffness = stiff_si.map(|s| s * TORQUE);
                let damping = stiffness.map(|s| s * beta_s * TIME);
                let solver_damping: [f64; 3] = std::array::from_fn(|a| {
                    if config.compensate_numerical_damping {
                        damping[a] - stiffness[a] * h_int
                    } else {
                        damping[a]
                    }
                });
                let multibody = config.leg_joints == LegJoints::Multibody && b2 != platform;
                let mut jb = GenericJointBuilder::new(JointAxesMask::LIN_AXES)
                    .local_frame1(frame1)
                    .local_frame2(frame2)
                    .contacts_enabled(false);
                let handle = if multibody {
                    let h =
                        world
                            .insert_multibody_joint(b1, b2, jb)
                            .ok_or(MechanicsError::Model {
                                what: "rapier refused a multibody leg joint",
                            })?;
                    JointHandle::Multibody(h)
                } else {
                    // A closure onto a multibody leg goes through rapier's
                    // generic (multibody) joint constraint, which measures a
                    // motor's angle as the quaternion component sin(θ/2)
                    // where the rigid-body path uses 2 asin(·) (rapier
                    // 0.36.1, `motor_angular_generic`). Its impulse is
                    // `−(1/cfm)(J v⁺ + erp·e)` with `erp = k/(hk + c)`,
                    // `1/cfm = h (hk + c)`; passing `k' = 2k`,
                    // `c' = c_s − hk` keeps `hk' + c' = hk + c_s` and gives
                    // `−h (k θ + (hk + c_s) J v⁺)`: the same implicit
                    // spring-damper as the multibody joints (to O(θ³)).
                    let generic = config.leg_joints == LegJoints::Multibody;
                    for (axis, a) in [
                        (JointAxis::AngX, 0),
                        (JointAxis::AngY, 1),
                        (JointAxis::AngZ, 2),
                    ] {
                        let (k_m, c_m) = if generic {
                            (2.0 * stiffness[a], solver_damping[a] - stiffness[a] * h_int)
                        } else {
                            (stiffness[a], solver_damping[a])
                        };
                        jb = jb
                            .motor_model(axis, MotorModel::ForceBased)
                            .motor_position(axis, 0.0, k_m, c_m);
                    }
                    {
                        world.insert_impulse_joint(b1, b2, jb);
                        JointHandle::Impulse
                    }
                };
                joints.push((
                    JointRec {
                        handle,
                        body1: b1,
                        body2: b2,
                        frame1,
                        frame2,
                        stiffness,
                        damping,
                    },
                    solver_damping,
                ));
            }
            // Piezo loads (module docs).
            let e2_thigh = Matrix::from(leg.beams[0].frame()).y_axis;
            let e2_shin = Matrix::from(leg.beams[1].frame()).y_axis;
            let knee_body = bodies_k[n - 1].0;
            let mut knee_t = [Vector::ZERO; 4];
            knee_t[k] = (e2_thigh - e2_shin) * m_p_v;
            piezo.push((knee_body, knee_t));
            piezo[0].1[k] = e2_shin * m_p_v;
        }
        // Multibody springs and dampers, once every link exists (appending a
        // link resets the new DOFs' damping to rapier's default 0.1).
        for (rec, solver_damping) in &joints {
            let JointHandle::Multibody(h) = rec.handle else {
                continue;
            };
            let (mb, link_id) = world
                .multibody_joints
                .get_mut(h)
                .ok_or(MechanicsError::Model {
                    what: "multibody leg joint vanished",
                })?;
            let link = mb.link_mut(link_id).ok_or(MechanicsError::Model {
                what: "multibody link vanished",
            })?;
            let dof0 = link.assembly_id();
            for (a, k) in rec.stiffness.iter().enumerate() {
                link.joint.set_spring(3 + a, *k, 0.0);
            }
            for (a, c) in solver_damping.iter().enumerate() {
                mb.damping_mut()[dof0 + a] = *c;
            }
        }
        Ok(Self {
            world,
            platform,
            leg_bodies,
            joints: joints.into_iter().map(|(r, _)| r).collect(),
            piezo,
            config: *config,
            params: params.clone(),
            tick: 0,
            voltages_v: [0.0; 4],
        })
    }

    /// The parameters this model was built from.
    pub fn params(&self) -> &StageParams {
        &self.params
    }

    /// The integration settings.
    pub fn config(&self) -> &RapierConfig {
        &self.config
    }

    /// Number of rigid bodies simulated (platform and leg segments).
    pub fn body_count(&self) -> usize {
        1 + self.leg_bodies.len()
    }

    /// Number of compliant joints.
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// Sets the four leg drive voltages \[V\], held until changed.
    pub fn set_leg_voltages(&mut self, leg_voltages_v: &[f64; 4]) {
        self.voltages_v = *leg_voltages_v;
        for (h, per_volt) in &self.piezo {
            if let Some(rb) = self.world.bodies.get_mut(*h) {
                let mut t = Vector::ZERO;
                for (tv, v) in per_volt.iter().zip(leg_voltages_v) {
                    t += *tv * *v;
                }
                rb.reset_torques(false);
                rb.add_torque(t, false);
            }
        }
    }

    /// Advances one rapier step `dt` with the held voltages.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// Every body's true pose (module docs of [`BodyPose`]), platform first
    /// and then the leg bodies in build order: the order of
    /// [`super::display_geometry`]'s `bodies`. A body rapier lost (never
    /// happens) reads NaN.
    pub fn body_poses(&self) -> Vec<BodyPose> {
        std::iter::once(self.platform)
            .chain(self.leg_bodies.iter().copied())
            .map(|h| match self.world.bodies.get(h) {
                Some(rb) => {
                    let p = rb.position();
                    let t = p.translation / LEN;
                    let q = p.rotation;
                    BodyPose {
                        translation_m: [t.x, t.y, t.z],
                        quaternion_xyzw: [q.x, q.y, q.z, q.w],
                    }
                }
                None => BodyPose {
                    translation_m: [f64::NAN; 3],
                    quaternion_xyzw: [f64::NAN; 4],
                },
            })
            .collect()
    }

    /// Platform pose `[x, y, z]` \[m\] of its geometric centre and rotation
    /// vector `[θx, θy, θz]` \[rad\] (world frame).
    pub fn platform_pose(&self) -> [f64; 6] {
        match self.world.bodies.get(self.platform) {
            Some(rb) => {
                let p = rb.position();
                let t = p.translation / LEN;
                let r = p.rotation.to_scaled_axis();
                [t.x, t.y, t.z, r.x, r.y, r.z]
            }
            None => [f64::NAN; 6],
        }
    }

    /// Platform velocity `[vx, vy, vz]` \[m/s\] of its geometric centre and
    /// angular velocity `[ωx, ωy, ωz]` \[rad/s\] (world frame).
    pub fn platform_velocity(&self) -> [f64; 6] {
        match self.world.bodies.get(self.platform) {
            Some(rb) => {
                // Internal mm/ms = m/s; rad/ms → rad/s is × TIME.
                let v = rb.velocity_at_point(rb.position().translation) * (TIME / LEN);
                let w = rb.angvel() * TIME;
                [v.x, v.y, v.z, w.x, w.y, w.z]
            }
            None => [f64::NAN; 6],
        }
    }
}
