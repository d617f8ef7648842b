//! Beam formulas of the crab legs, and the closed-form (beam-theory)
//! platform stiffness and mass used as the independent check on the rapier
//! model.
//!
//! Section (unimorph: silicon layer `1` at the bottom, PZT layer `2` on top,
//! both of width `w`; `z` measured from the bottom face, layer centres
//! `z_i`, thicknesses `t_i`, total `t`):
//!
//! ```text
//! neutral axis      z̄     = Σ E_i t_i z_i / Σ E_i t_i
//! out-of-plane      EI_op = Σ E_i w (t_i³/12 + t_i (z_i − z̄)²)      (transformed section)
//! in-plane          EI_ip = Σ E_i t_i w³ / 12
//! torsion           GJ    = G_eq · w t³ [1/3 − 0.21 (t/w)(1 − (t/w)⁴/12)],
//!                   G_eq  = Σ G_i t_i / t                          (Roark, rectangle, w ≥ t)
//! mass per length   μ     = Σ ρ_i w t_i
//! piezo moment      M_p   = e₃₁ w (z_2 − z̄) · V                    (blocked stress e₃₁V/t_2 on area w t_2)
//! ```
//!
//! Euler–Bernoulli, axially and in shear rigid (slender legs: `EA/L` exceeds
//! `12 EI/L³` by `(L/t)² ≳ 400`).
//!
//! Leg compliance at the platform attachment `A`, clamped at the anchor
//! (unit-load method): a wrench `W = [F; M]` at `A` gives the internal
//! moment `m(s) = M + (A − p(s)) × F`; with `G(s) = Rᵀ [ [A−p]ₓ  I ]` (R the
//! beam frame: axis, width, normal) and `D = diag(1/GJ, 1/EI_op, 1/EI_ip)`,
//!
//! ```text
//! C_A = Σ_beams ∫₀ᴸ G(s)ᵀ D G(s) ds        (continuous: Simpson, exact for the quadratic integrand)
//! C_A = Σ_joints l_i · G(p_i)ᵀ D G(p_i)    (rigid-finite-element chain, n joints per beam)
//! ```
//!
//! The chain's joints sit at the `n` Gauss–Legendre nodes of each beam,
//! `p_i = start + (1 + ξ_i) L/2`, each with the lumped length
//! `l_i = w_i L/2` (`w_i` the Gauss weight), i.e. joint stiffness `EI/l_i`,
//! `GJ/l_i`. The sum is then the static compliance of the rapier chain, and
//! since `G` is affine in `s` the integrand is quadratic: `n ≥ 2` Gauss
//! points integrate it exactly, so the chain's statics equal the continuous
//! beam's to rounding. (The earlier midpoint placement, `l = L/n`, was
//! short by `1/(4n²)` in tip compliance: 6 % at `n = 2`, which is what forced
//! 6 segments per beam.) The leg stiffness `K_A = C_A⁻¹` moves to the
//! platform origin with `T_A = [[I, −[a]ₓ], [0, I]]`: `K = Σ_legs T_Aᵀ K_A T_A`.

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};

use super::params::{BeamSection, StageParams};
use crate::{MechanicsError, Result};

/// Properties of the leg cross-section (see the module docs for formulas).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionProps {
    /// Out-of-plane bending stiffness `EI_op` \[N·m²\].
    pub ei_out_n_m2: f64,
    /// In-plane bending stiffness `EI_ip` \[N·m²\].
    pub ei_in_n_m2: f64,
    /// Torsional stiffness `GJ` \[N·m²\].
    pub gj_n_m2: f64,
    /// Mass per unit length `μ` \[kg/m\].
    pub mass_per_length_kg_m: f64,
    /// Total thickness `t` \[m\].
    pub thickness_m: f64,
    /// Piezoelectric bending moment per volt `M_p/V` \[N·m/V\].
    pub piezo_moment_n_m_per_v: f64,
}

impl SectionProps {
    /// Evaluates the section formulas of the module docs.
    pub fn new(s: &BeamSection) -> Self {
        let w = s.width_m;
        let layers = [
            (s.silicon, 0.5 * s.silicon.thickness_m),
            (s.pzt, s.silicon.thickness_m + 0.5 * s.pzt.thickness_m),
        ];
        let ea: f64 = layers
            .iter()
            .map(|(l, _)| l.youngs_modulus_pa * l.thickness_m)
            .sum();
        let z_bar = layers
            .iter()
            .map(|(l, z)| l.youngs_modulus_pa * l.thickness_m * z)
            .sum::<f64>()
            / ea;
        let ei_out = layers
            .iter()
            .map(|(l, z)| {
                let t = l.thickness_m;
                l.youngs_modulus_pa * w * (t.powi(3) / 12.0 + t * (z - z_bar).powi(2))
            })
            .sum();
        let ei_in = layers
            .iter()
            .map(|(l, _)| l.youngs_modulus_pa * l.thickness_m * w.powi(3) / 12.0)
            .sum();
        let t = s.silicon.thickness_m + s.pzt.thickness_m;
        let g_eq = layers
            .iter()
            .map(|(l, _)| l.shear_modulus_pa * l.thickness_m)
            .sum::<f64>()
            / t;
        let (a, b) = if w >= t { (w, t) } else { (t, w) };
        let r = b / a;
        let j = a * b.powi(3) * (1.0 / 3.0 - 0.21 * r * (1.0 - r.powi(4) / 12.0));
        let mu = layers
            .iter()
            .map(|(l, _)| l.density_kg_m3 * w * l.thickness_m)
            .sum();
        let z_pzt = layers[1].1;
        Self {
            ei_out_n_m2: ei_out,
            ei_in_n_m2: ei_in,
            gj_n_m2: g_eq * j,
            mass_per_length_kg_m: mu,
            thickness_m: t,
            piezo_moment_n_m_per_v: s.e31_c_m2 * w * (z_pzt - z_bar),
        }
    }

    /// `D = diag(1/GJ, 1/EI_op, 1/EI_ip)` \[1/(N·m²)\] in the beam frame
    /// (axis, width, normal).
    fn compliance_density(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(
            1.0 / self.gj_n_m2,
            1.0 / self.ei_out_n_m2,
            1.0 / self.ei_in_n_m2,
        ))
    }
}

/// One straight beam of a leg, oriented from the frame towards the
/// platform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamGeom {
    /// Proximal end (frame side) \[m\].
    pub start_m: Vector3<f64>,
    /// Distal end (platform side) \[m\].
    pub end_m: Vector3<f64>,
}

impl BeamGeom {
    /// Length \[m\].
    pub fn length_m(&self) -> f64 {
        (self.end_m - self.start_m).norm()
    }

    /// Beam frame `R = [e₁ e₂ e₃]`: e₁ along the beam (towards the
    /// platform), e₃ = ẑ, e₂ = e₃ × e₁ (the width axis, about which the
    /// out-of-plane bending and the piezo moment act).
    pub fn frame(&self) -> Matrix3<f64> {
        let e1 = (self.end_m - self.start_m) / self.length_m();
        let e3 = Vector3::z();
        let e2 = e3.cross(&e1);
        Matrix3::from_columns(&[e1, e2, e3])
    }
}

/// Geometry of one crab leg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeom {
    /// Attachment point on the platform `A` \[m\].
    pub attach_m: Vector3<f64>,
    /// Thigh (anchor `F` → knee `B`) then shin (knee `B` → `A`).
    pub beams: [BeamGeom; 2],
}

impl LegGeom {
    /// Leg `k` of `params` (layout in [`super::params`]), including its
    /// misalignment knob: the leg rotated about ẑ through `A`.
    pub fn new(params: &StageParams, k: usize) -> Self {
        let (sx, sy) = StageParams::leg_signs(k);
        let a = Vector3::new(
            sx * 0.5 * params.platform_x_m,
            sy * 0.5 * params.platform_y_m,
            0.0,
        );
        let alpha = params.asymmetry.leg_misalignment_rad[k % 4];
        let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), alpha);
        let b = a + rot * Vector3::new(sx * params.shin_length_m, 0.0, 0.0);
        let f = b + rot * Vector3::new(0.0, sy * params.thigh_length_m, 0.0);
        Self {
            attach_m: a,
            beams: [
                BeamGeom {
                    start_m: f,
                    end_m: b,
                },
                BeamGeom {
                    start_m: b,
                    end_m: a,
                },
            ],
        }
    }
}

/// Cross-product matrix `[v]ₓ` with `[v]ₓ u = v × u`.
fn cross_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `G(p)ᵀ D G(p)` for the section at `p` of a beam with frame `r` (module docs).
fn compliance_integrand(
    attach: &Vector3<f64>,
    p: &Vector3<f64>,
    r: &Matrix3<f64>,
    d: &Matrix3<f64>,
) -> Matrix6<f64> {
    let mut g = SMatrix::<f64, 3, 6>::zeros();
    g.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(r.transpose() * cross_matrix(&(attach - p))));
    g.fixed_view_mut::<3, 3>(0, 3).copy_from(&r.transpose());
    g.transpose() * d * g
}

/// How a beam's compliance integral is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretisation {
    /// Continuous Euler–Bernoulli beam (Simpson's rule, exact here).
    Continuous,
    /// Rigid-finite-element chain with `n` joints per beam at the Gauss–
    /// Legendre nodes (the rapier model's statics; exact for `n ≥ 2`).
    Chain(usize),
}

/// Compliance `C_A` \[m/N, 1/N, rad/(N·m)\] of leg `leg` at its attachment
/// point, ordered `[F; M]` → `[u; θ]` (module docs).
pub fn leg_compliance(leg: &LegGeom, sec: &SectionProps, disc: Discretisation) -> Matrix6<f64> {
    let d = sec.compliance_density();
    let mut c = Matrix6::zeros();
    for beam in &leg.beams {
        let r = beam.frame();
        let len = beam.length_m();
        let at = |s: f64| beam.start_m + (beam.end_m - beam.start_m) * (s / len);
        match disc {
            Discretisation::Continuous => {
                let f0 = compliance_integrand(&leg.attach_m, &at(0.0), &r, &d);
                let f1 = compliance_integrand(&leg.attach_m, &at(0.5 * len), &r, &d);
                let f2 = compliance_integrand(&leg.attach_m, &at(len), &r, &d);
                c += (f0 + f1 * 4.0 + f2) * (len / 6.0);
            }
            Discretisation::Chain(n) => {
                for (xi, w) in gauss_legendre(n) {
                    let s = 0.5 * (1.0 + xi) * len;
                    c += compliance_integrand(&leg.attach_m, &at(s), &r, &d) * (0.5 * w * len);
                }
            }
        }
    }
    c
}

/// Gauss–Legendre nodes `ξ_i ∈ (−1, 1)` (ascending) and weights `w_i`
/// (`Σ w_i = 2`) of the `n`-point rule, exact for polynomials of degree
/// `2n − 1`. Newton iteration on the Legendre recurrence from the
/// Tricomi initial guess `cos(π(i + 3/4)/(n + 1/2))`, to rounding.
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    let nf = n as f64;
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            // P_n(x) and P_n'(x) by the three-term recurrence.
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let kf = k as f64;
                let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
                p0 = p1;
                p1 = p2;
            }
            dp = nf * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out.reverse();
    out
}

/// `T_A = [[I, −[a]ₓ], [0, I]]`: platform DOF at the origin → motion of the
/// point `a`.
pub(crate) fn point_transform(a: &Vector3<f64>) -> Matrix6<f64> {
    let mut t = Matrix6::identity();
    t.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-cross_matrix(a)));
    t
}

/// Beam-theory platform stiffness `K` (6×6, `[x y z θx θy θz]` at the
/// platform's geometric centre) \[N/m, N/rad, N·m/rad\]: the sum of the four
/// leg stiffnesses moved to the origin, each times its stiffness knob.
///
/// # Errors
/// [`MechanicsError::Singular`] if a leg compliance cannot be inverted.
pub fn platform_stiffness(params: &StageParams, disc: Discretisation) -> Result<Matrix6<f64>> {
    let sec = SectionProps::new(&params.section);
    let mut k = Matrix6::zeros();
    for leg_index in 0..4 {
        let leg = LegGeom::new(params, leg_index);
        let c = leg_compliance(&leg, &sec, disc);
        let k_leg = c.try_inverse().ok_or(MechanicsError::Singular {
            what: "leg compliance",
        })?;
        let t = point_transform(&leg.attach_m);
        k += t.transpose() * k_leg * t * params.asymmetry.leg_stiffness_scale[leg_index];
    }
    Ok(0.5 * (k + k.transpose()))
}

/// Platform mass and inertia about its centre of mass: a silicon plate plus
/// the payload box, both taken as centred on the centre of mass (the
/// offset knob moves the centre of mass, not the inertia about it).
/// Returns `(mass_kg, inertia_kg_m2)`.
pub fn platform_mass_props(params: &StageParams) -> (f64, Matrix3<f64>) {
    let box_inertia = |m: f64, a: f64, b: f64, c: f64| {
        Matrix3::from_diagonal(&Vector3::new(
            m * (b * b + c * c) / 12.0,
            m * (a * a + c * c) / 12.0,
            m * (a * a + b * b) / 12.0,
        ))
    };
    let m_plate = params.platform_density_kg_m3
        * params.platform_x_m
        * params.platform_y_m
        * params.platform_thickness_m;
    let [px, py, pz] = params.payload_size_m;
    let inertia = box_inertia(
        m_plate,
        params.platform_x_m,
        params.platform_y_m,
        params.platform_thickness_m,
    ) + box_inertia(params.payload_mass_kg, px, py, pz);
    (m_plate + params.payload_mass_kg, inertia)
}

/// Rigid-body mass matrix of the platform at its geometric centre
/// (`[x y z θx θy θz]`), with centre-of-mass offset `c`:
/// `[[m I, −m[c]ₓ], [m[c]ₓ, I_c − m[c]ₓ²]]` \[kg, kg·m, kg·m²\].
pub fn platform_mass_matrix(params: &StageParams) -> Matrix6<f64> {
    let (m, i_c) = platform_mass_props(params);
    let c = Vector3::from(params.asymmetry.com_offset_m);
    let cx = cross_matrix(&c);
    let mut mm = Matrix6::zeros();
    mm.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * m));
    mm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-cx * m));
    mm.fixed_view_mut::<3, 3>(3, 0).copy_from(&(cx * m));
    mm.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(i_c - cx * cx * m));
    mm
}

/// Beam-theory x-rotation natural frequency `√(K_θxθx / M_θxθx)` \[rad/s\] of
/// the *symmetric* version of `params` (where that axis is uncoupled), with
/// the given discretisation. It sets the stiffness-proportional damping
/// `β = 2ζ/ω_rx`, so β does not move with the asymmetry knobs.
///
/// # Errors
/// As [`platform_stiffness`].
pub fn rotation_x_rad_s(params: &StageParams, disc: Discretisation) -> Result<f64> {
    let mut sym = params.clone();
    sym.asymmetry = super::params::Asymmetry::symmetric();
    let k = platform_stiffness(&sym, disc)?;
    let m = platform_mass_matrix(&sym);
    Ok((k[(3, 3)] / m[(3, 3)]).sqrt())
}

/// Stiffness-proportional damping coefficient `β = 2ζ_rx/ω_rx` \[s\]
/// (chain discretisation, i.e. the rapier model's statics).
///
/// # Errors
/// As [`platform_stiffness`].
pub fn damping_beta_s(params: &StageParams) -> Result<f64> {
    let w = rotation_x_rad_s(params, Discretisation::Chain(params.segments_per_beam))?;
    Ok(2.0 * params.damping_ratio_rx / w)
}
