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
//! # The leg chain (rigid finite elements)
//! Each beam of length `L` is cut into `n` elements of length `l = L/n`; one
//! joint sits at each element midpoint, and the rigid bodies span from one
//! joint to the next (the knee body is L-shaped: the thigh's last half
//! element and the shin's first). The half element at the anchor belongs to
//! the fixed frame; the half element at the platform is neglected (its mass
//! `μ l / 2` is < 1e-3 of the platform's). Each joint locks the three
//! relative translations (inextensible, shear-rigid beam) and carries three
//! angular spring-dampers as `MotorModel::ForceBased` motors in the beam frame
//! (axis, width, normal):
//!
//! ```text
//! k = [GJ/l, EI_op/l, EI_ip/l] · s_leg          c = β k        (β = 2ζ_rx/ω_rx, see beam::damping_beta_s)
//! ```
//!
//! # Numerical damping and its compensation
//! Rapier solves each motor spring implicitly over the substep `h = dt /
//! substeps`, which adds a damper `k h` (modal `ζ_num ≈ ω h / 2`). With
//! [`RapierConfig::compensate_numerical_damping`] the motor is given the
//! damping `c − k h` instead, so that the solver's total is `c` (to first
//! order in `ωh`; the residual is measured in [`super::modes`]).
//!
//! # Piezo actuation
//! A PZT layer on a beam under voltage `V` is a uniform internal bending
//! moment `M_p V` about the width axis `e₂`. On the chain it is a
//! natural (pre-)strain of every joint; its equivalent loads are a torque
//! `+M_p V e₂` on the beam's distal body and `−M_p V e₂` on its proximal
//! body (the internal bodies' contributions cancel): the knee body gets
//! `M_p V (e₂_thigh − e₂_shin)`, the platform `M_p V e₂_shin`.

use nalgebra::{Matrix3, Vector3};
use rapier3d_f64::prelude::*;

use super::beam::{LegGeom, SectionProps, damping_beta_s};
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

/// How rapier integrates the stage.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RapierConfig {
    /// Rapier time step `dt` \[s\]. Default 8 µs: with 8 substeps, `h = 1 µs`,
    /// `ω h ≈ 0.0075` at 1.2 kHz, so the uncompensated numerical damping is
    /// `ζ_num ≈ 0.004` (7.5 % of ζ = 0.05) and compensation leaves a residual
    /// below 1 % of it (measured, see the crate's modal report).
    pub step_s: f64,
    /// Rapier steps per fast-clock tick of the [`super::MultiAxisPlant`]
    /// interface (`tick = steps_per_tick · step_s`); default 1.
    pub steps_per_tick: u32,
    /// Solver substeps per step (`num_solver_iterations`); default 8: chains
    /// of light segments need ≥ 8 for < 1 % frequency error.
    pub substeps: usize,
    /// PGS iterations per substep (`num_internal_pgs_iterations`); default 1.
    pub pgs_iterations: usize,
    /// Pass `c − k h` as motor damping (see the module docs); default true.
    pub compensate_numerical_damping: bool,
    /// Include the physical (stiffness-proportional) damping; default true.
    /// `false` leaves only the solver's numerical damping, to measure it.
    pub physical_damping: bool,
}

impl Default for RapierConfig {
    fn default() -> Self {
        Self {
            step_s: 8.0e-6,
            steps_per_tick: 1,
            substeps: 8,
            pgs_iterations: 1,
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

/// One compliant joint of a leg chain (internal units).
#[derive(Debug, Clone, Copy)]
pub(crate) struct JointRec {
    pub handle: ImpulseJointHandle,
    pub body1: RigidBodyHandle,
    pub body2: RigidBodyHandle,
    /// Angular stiffness per axis (beam frame) \[internal torque/rad\].
    pub stiffness: [f64; 3],
    /// Physical damping per axis \[internal torque·time/rad\].
    pub damping: [f64; 3],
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

fn vec3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn mat3(m: &Matrix3<f64>) -> Matrix {
    Matrix::from_cols(
        Vector::new(m[(0, 0)], m[(1, 0)], m[(2, 0)]),
        Vector::new(m[(0, 1)], m[(1, 1)], m[(2, 1)]),
        Vector::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]),
    )
}

/// Mass, centre of mass and world-axis inertia (about the centre of mass)
/// of a set of straight beam pieces `(start, end, frame)`, SI.
fn pieces_mass_props(
    pieces: &[(Vector3<f64>, Vector3<f64>, Matrix3<f64>)],
    sec: &SectionProps,
    width_m: f64,
) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let t = sec.thickness_m;
    let w = width_m;
    let mut m_tot = 0.0;
    let mut first = Vector3::zeros();
    let parts: Vec<(f64, Vector3<f64>, Matrix3<f64>)> = pieces
        .iter()
        .map(|(a, b, r)| {
            let len = (b - a).norm();
            let m = sec.mass_per_length_kg_m * len;
            let local = Matrix3::from_diagonal(&Vector3::new(
                m * (w * w + t * t) / 12.0,
                m * (len * len + t * t) / 12.0,
                m * (len * len + w * w) / 12.0,
            ));
            (m, 0.5 * (a + b), r * local * r.transpose())
        })
        .collect();
    for (m, c, _) in &parts {
        m_tot += m;
        first += c * *m;
    }
    let com = first / m_tot;
    let mut inertia = Matrix3::zeros();
    for (m, c, i) in &parts {
        let d = c - com;
        inertia += i + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
    }
    (m_tot, com, inertia)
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
    /// [`MechanicsError::InvalidParameter`] for invalid parameters, or as
    /// [`super::beam::platform_stiffness`].
    pub fn new(params: &StageParams, config: &RapierConfig) -> Result<Self> {
        Self::build(params, config, false)
    }

    /// Builds the model; with `kinematic_platform` the platform is a
    /// position-driven kinematic body (used to find static leg shapes).
    pub(crate) fn build(
        params: &StageParams,
        config: &RapierConfig,
        kinematic_platform: bool,
    ) -> Result<Self> {
        params.validate()?;
        config.validate()?;
        let sec = SectionProps::new(&params.section);
        let beta_s = if config.physical_damping {
            damping_beta_s(params)?
        } else {
            0.0
        };
        let h_int = config.substep_s() * TIME;

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        {
            let ip = &mut world.integration_parameters;
            ip.dt = config.step_s * TIME;
            ip.num_solver_iterations = config.substeps;
            ip.num_internal_pgs_iterations = config.pgs_iterations;
            ip.max_ccd_substeps = 0;
        }
        let frame = world.insert_body(RigidBodyBuilder::fixed());

        let (m_p, i_p) = super::beam::platform_mass_props(params);
        let com = Vector3::from(params.asymmetry.com_offset_m) * LEN;
        let platform_builder = if kinematic_platform {
            RigidBodyBuilder::kinematic_position_based()
        } else {
            RigidBodyBuilder::dynamic()
        };
        let platform = world.insert_body(
            platform_builder
                .can_sleep(false)
                .additional_mass_properties(MassProperties::with_inertia_matrix(
                    vec3(&com),
                    m_p * MASS,
                    mat3(&(i_p * INERTIA)),
                )),
        );

        let n = params.segments_per_beam;
        let mut leg_bodies = Vec::with_capacity(4 * (2 * n - 1));
        let mut joints = Vec::with_capacity(8 * n);
        let mut piezo = vec![(platform, [Vector::ZERO; 4])];
        let m_p_v = sec.piezo_moment_n_m_per_v * TORQUE;
        for k in 0..4 {
            let leg = LegGeom::new(params, k);
            let scale = params.asymmetry.leg_stiffness_scale[k];
            // Joint points (SI) with their beam frame and element length.
            let mut jpts: Vec<(Vector3<f64>, Matrix3<f64>, f64)> = Vec::with_capacity(2 * n);
            for beam in &leg.beams {
                let r = beam.frame();
                let len = beam.length_m();
                let l = len / n as f64;
                for i in 0..n {
                    let s = (i as f64 + 0.5) / n as f64;
                    jpts.push((beam.start_m + (beam.end_m - beam.start_m) * s, r, l));
                }
            }
            let knee = leg.beams[0].end_m;
            let mut bodies_k: Vec<(RigidBodyHandle, Vector3<f64>)> = Vec::with_capacity(2 * n - 1);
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
                        .translation(vec3(&(c * LEN)))
                        .can_sleep(false)
                        .additional_mass_properties(MassProperties::with_inertia_matrix(
                            Vector::ZERO,
                            m * MASS,
                            mat3(&(inertia * INERTIA)),
                        )),
                );
                bodies_k.push((h, c * LEN));
                leg_bodies.push(h);
            }
            for (i, (p, r, l)) in jpts.iter().enumerate() {
                let (b1, c1) = if i == 0 {
                    (frame, Vector3::zeros())
                } else {
                    bodies_k[i - 1]
                };
                let (b2, c2) = if i == 2 * n - 1 {
                    (platform, Vector3::zeros())
                } else {
                    bodies_k[i]
                };
                let rot = Rotation::from_mat3(&mat3(r));
                let p_int = p * LEN;
                let f1 = Pose::from_parts(vec3(&(p_int - c1)), rot);
                let f2 = Pose::from_parts(vec3(&(p_int - c2)), rot);
                let stiff_si = [
                    sec.gj_n_m2 / l * scale,
                    sec.ei_out_n_m2 / l * scale,
                    sec.ei_in_n_m2 / l * scale,
                ];
                let stiffness = stiff_si.map(|s| s * TORQUE);
                let damping = stiffness.map(|s| s * beta_s * TIME);
                let mut jb = GenericJointBuilder::new(JointAxesMask::LIN_AXES)
                    .local_frame1(f1)
                    .local_frame2(f2)
                    .contacts_enabled(false);
                for (axis, idx) in [
                    (JointAxis::AngX, 0),
                    (JointAxis::AngY, 1),
                    (JointAxis::AngZ, 2),
                ] {
                    let c_solver = if config.compensate_numerical_damping {
                        damping[idx] - stiffness[idx] * h_int
                    } else {
                        damping[idx]
                    };
                    jb = jb.motor_model(axis, MotorModel::ForceBased).motor_position(
                        axis,
                        0.0,
                        stiffness[idx],
                        c_solver,
                    );
                }
                let handle = world.insert_impulse_joint(b1, b2, jb);
                joints.push(JointRec {
                    handle,
                    body1: b1,
                    body2: b2,
                    stiffness,
                    damping,
                });
            }
            // Piezo loads (module docs).
            let e2_thigh = leg.beams[0].frame().column(1).into_owned();
            let e2_shin = leg.beams[1].frame().column(1).into_owned();
            let knee_body = bodies_k[n - 1].0;
            let mut knee_t = [Vector::ZERO; 4];
            knee_t[k] = vec3(&((e2_thigh - e2_shin) * m_p_v));
            piezo.push((knee_body, knee_t));
            piezo[0].1[k] = vec3(&(e2_shin * m_p_v));
        }
        Ok(Self {
            world,
            platform,
            leg_bodies,
            joints,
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
