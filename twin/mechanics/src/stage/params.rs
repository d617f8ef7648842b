//! Geometry, materials, damping and drive of the six-axis crab-leg stage.
//!
//! Everything here is SI (metres, kilograms, pascals, volts). The layout:
//! a rectangular platform centred on the origin in the `z = 0` plane, and
//! four crab legs, one per quadrant `(sx, sy) ∈ {±1}²`, ordered
//! `[(+,+), (−,+), (−,−), (+,−)]`. Leg `k` starts at the platform corner
//! `A = (sx·a_x/2, sy·a_y/2, 0)`; its *shin* runs outward along `sx·x̂` for
//! `shin_length_m` to the knee `B`; its *thigh* runs outward along `sy·ŷ` for
//! `thigh_length_m` to the anchor `F` on the fixed frame. The legs are
//! mirror images in the `x = 0` and `y = 0` planes, and the leg axes and
//! the platform centre of mass lie in `z = 0`, so the symmetric stage has
//! the symmetry group of a rectangle extruded symmetrically: every one of
//! the six platform DOF lies in its own irreducible representation and the
//! six modes are exactly uncoupled (see `stage` module docs).

use serde::{Deserialize, Serialize};

use crate::{MechanicsError, Result, require_finite, require_non_negative, require_positive};

/// One homogeneous layer of a leg beam.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// Layer thickness \[m\].
    pub thickness_m: f64,
    /// Young's modulus along the beam \[Pa\].
    pub youngs_modulus_pa: f64,
    /// Shear modulus \[Pa\].
    pub shear_modulus_pa: f64,
    /// Density \[kg/m³\].
    pub density_kg_m3: f64,
}

impl Layer {
    /// ⟨110⟩ single-crystal silicon: E = 169 GPa, G = 50.9 GPa (Hopcroft
    /// et al., J. MEMS 2010, the ⟨110⟩ beam direction of a (100) wafer),
    /// ρ = 2329 kg/m³.
    pub fn silicon(thickness_m: f64) -> Self {
        Self {
            thickness_m,
            youngs_modulus_pa: 169.0e9,
            shear_modulus_pa: 50.9e9,
            density_kg_m3: 2329.0,
        }
    }

    /// Bulk PZT-5A thinned to a layer: E = 1/s11ᴱ = 61 GPa, G = E/(2(1+ν))
    /// with ν = 0.31 → 23.3 GPa, ρ = 7750 kg/m³ (manufacturer data sheets).
    pub fn pzt(thickness_m: f64) -> Self {
        Self {
            thickness_m,
            youngs_modulus_pa: 61.0e9,
            shear_modulus_pa: 23.3e9,
            density_kg_m3: 7750.0,
        }
    }

    fn validate(&self, prefix: &'static [&'static str; 4]) -> Result<()> {
        require_positive(prefix[0], self.thickness_m)?;
        require_positive(prefix[1], self.youngs_modulus_pa)?;
        require_positive(prefix[2], self.shear_modulus_pa)?;
        require_positive(prefix[3], self.density_kg_m3)
    }
}

/// Cross-section of every leg beam: a silicon layer with a PZT layer bonded
/// on top (unimorph), both of width `width_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BeamSection {
    /// In-plane beam width \[m\].
    pub width_m: f64,
    /// The structural silicon layer (bottom).
    pub silicon: Layer,
    /// The PZT layer (top).
    pub pzt: Layer,
    /// Effective transverse piezoelectric stress coefficient e₃₁,f \[C/m²\]
    /// of the PZT layer (thinned bulk PZT-5A: about −5 C/m², Aktakka 2013).
    /// The sign only sets the direction of motion per volt.
    pub e31_c_m2: f64,
}

/// Knobs that break the stage's symmetry and create cross-axis coupling.
/// All zero / one = the symmetric stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Asymmetry {
    /// Per-leg multiplier on every joint stiffness and damping of that leg
    /// (a leg-width or thickness mismatch), dimensionless, `> 0`; default 1.
    pub leg_stiffness_scale: [f64; 4],
    /// Offset of the platform's centre of mass from its geometric centre
    /// \[m\] (a payload glued off-centre or on top); default 0.
    pub com_offset_m: [f64; 3],
    /// In-plane misalignment of each leg \[rad\]: the whole leg is rotated
    /// about the vertical axis through its platform attachment point `A`;
    /// default 0.
    pub leg_misalignment_rad: [f64; 4],
}

impl Default for Asymmetry {
    fn default() -> Self {
        Self::symmetric()
    }
}

impl Asymmetry {
    /// No asymmetry.
    pub fn symmetric() -> Self {
        Self {
            leg_stiffness_scale: [1.0; 4],
            com_offset_m: [0.0; 3],
            leg_misalignment_rad: [0.0; 4],
        }
    }

    /// Whether every knob is at its symmetric value.
    pub fn is_symmetric(&self) -> bool {
        *self == Self::symmetric()
    }
}

/// Parameters of the six-axis stage. See the module docs for the layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageParams {
    /// Platform side along x \[m\].
    pub platform_x_m: f64,
    /// Platform side along y \[m\]; differs from x so that the x- and
    /// y-tilt modes are not degenerate.
    pub platform_y_m: f64,
    /// Platform (silicon) thickness \[m\].
    pub platform_thickness_m: f64,
    /// Platform density \[kg/m³\] (silicon).
    pub platform_density_kg_m3: f64,
    /// Payload (gyroscope die) mass \[kg\], a uniform box of
    /// `payload_size_m` centred on the platform's centre of mass.
    pub payload_mass_kg: f64,
    /// Payload box edges `[x, y, z]` \[m\].
    pub payload_size_m: [f64; 3],
    /// Shin length (platform corner → knee, along x) \[m\].
    pub shin_length_m: f64,
    /// Thigh length (knee → anchor, along y) \[m\].
    pub thigh_length_m: f64,
    /// Leg cross-section (shared by shin and thigh).
    pub section: BeamSection,
    /// Compliant joints per beam (at its Gauss–Legendre nodes), `>= 2`;
    /// default 2. With Gauss lumping the chain's static compliance equals
    /// the continuous beam's for any `n >= 2` (see [`crate::stage::beam`]);
    /// `n` only refines the legs' mass distribution (legs are ~2 % of the
    /// moving mass), and every extra joint costs rapier time.
    pub segments_per_beam: usize,
    /// Target damping ratio of the x-rotation mode. Damping is stiffness-
    /// proportional per joint, `c = β k` with `β = 2ζ/ω_rx` from the
    /// beam-theory x-rotation frequency, so mode n has `ζ_n = β ω_n / 2`.
    pub damping_ratio_rx: f64,
    /// Symmetry-breaking knobs.
    pub asymmetry: Asymmetry,
}

impl StageParams {
    /// The simulation study's stage (paper §IV): x-rotation mode ≈ 1.2 kHz,
    /// ζ = 0.05.
    ///
    /// Sized like Aktakka et al.'s bulk-PZT/Si crab-leg stage: a 3.0 × 2.6 mm
    /// silicon platform 300 µm thick (5.45 mg) carrying a 2 × 2 × 0.5 mm
    /// gyroscope die of 4.7 mg (ρ ≈ 2329 kg/m³); legs 100 µm wide of
    /// 24.77 µm silicon under 8 µm PZT, shins 1.5 mm and thighs 2.0 mm long.
    /// The silicon thickness was bisected (continuous beam theory,
    /// [`crate::stage::beam`], `examples/tune.rs`) to put the x-rotation mode
    /// at 1200 Hz; the other beam-theory modes are then z 394 Hz, ry 1444 Hz,
    /// x 1989 Hz, y 2811 Hz, rz 6141 Hz.
    pub fn paper_simulation() -> Self {
        Self {
            platform_x_m: 3.0e-3,
            platform_y_m: 2.6e-3,
            platform_thickness_m: 300.0e-6,
            platform_density_kg_m3: 2329.0,
            payload_mass_kg: 4.7e-6,
            payload_size_m: [2.0e-3, 2.0e-3, 0.5e-3],
            shin_length_m: 1.5e-3,
            thigh_length_m: 2.0e-3,
            section: BeamSection {
                width_m: 100.0e-6,
                silicon: Layer::silicon(SIM_SILICON_M),
                pzt: Layer::pzt(8.0e-6),
                e31_c_m2: -5.0,
            },
            segments_per_beam: 2,
            damping_ratio_rx: 0.05,
            asymmetry: Asymmetry::symmetric(),
        }
    }

    /// The experimental prototype (paper §V): x-rotation mode 678 Hz,
    /// ζ = 1.8 %. Same layout as [`Self::paper_simulation`] from the earlier
    /// fabrication run: 14.74 µm silicon legs (bisected for 678 Hz like the
    /// simulation preset), otherwise identical, so only the leg stiffness
    /// moves the modes (beam theory: z 220, rx 678, ry 801, x 1588, y 2244,
    /// rz 4903 Hz).
    pub fn prototype() -> Self {
        let mut p = Self::paper_simulation();
        p.section.silicon = Layer::silicon(PROTO_SILICON_M);
        p.damping_ratio_rx = 0.018;
        p
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] naming the offending field.
    pub fn validate(&self) -> Result<()> {
        require_positive("platform_x_m", self.platform_x_m)?;
        require_positive("platform_y_m", self.platform_y_m)?;
        require_positive("platform_thickness_m", self.platform_thickness_m)?;
        require_positive("platform_density_kg_m3", self.platform_density_kg_m3)?;
        require_non_negative("payload_mass_kg", self.payload_mass_kg)?;
        for s in self.payload_size_m {
            require_non_negative("payload_size_m", s)?;
        }
        require_positive("shin_length_m", self.shin_length_m)?;
        require_positive("thigh_length_m", self.thigh_length_m)?;
        require_positive("section.width_m", self.section.width_m)?;
        self.section.silicon.validate(&[
            "section.silicon.thickness_m",
            "section.silicon.youngs_modulus_pa",
            "section.silicon.shear_modulus_pa",
            "section.silicon.density_kg_m3",
        ])?;
        self.section.pzt.validate(&[
            "section.pzt.thickness_m",
            "section.pzt.youngs_modulus_pa",
            "section.pzt.shear_modulus_pa",
            "section.pzt.density_kg_m3",
        ])?;
        require_finite("section.e31_c_m2", self.section.e31_c_m2)?;
        if self.segments_per_beam < 2 || self.segments_per_beam > 64 {
            return Err(MechanicsError::InvalidParameter {
                name: "segments_per_beam",
                value: self.segments_per_beam as f64,
                requirement: "an integer in 2..=64",
            });
        }
        if !(self.damping_ratio_rx.is_finite()
            && self.damping_ratio_rx >= 0.0
            && self.damping_ratio_rx < 1.0)
        {
            return Err(MechanicsError::InvalidParameter {
                name: "damping_ratio_rx",
                value: self.damping_ratio_rx,
                requirement: "finite and in [0, 1)",
            });
        }
        for s in self.asymmetry.leg_stiffness_scale {
            require_positive("asymmetry.leg_stiffness_scale", s)?;
        }
        for c in self.asymmetry.com_offset_m {
            require_finite("asymmetry.com_offset_m", c)?;
        }
        for a in self.asymmetry.leg_misalignment_rad {
            if !(a.is_finite() && a.abs() < 0.5) {
                return Err(MechanicsError::InvalidParameter {
                    name: "asymmetry.leg_misalignment_rad",
                    value: a,
                    requirement: "finite and |α| < 0.5 rad",
                });
            }
        }
        Ok(())
    }

    /// Quadrant signs `(sx, sy)` of leg `k` (`k` in `0..4`).
    pub fn leg_signs(k: usize) -> (f64, f64) {
        match k % 4 {
            0 => (1.0, 1.0),
            1 => (-1.0, 1.0),
            2 => (-1.0, -1.0),
            _ => (1.0, -1.0),
        }
    }
}

/// Silicon thickness of the simulation preset's legs \[m\] (tuned, see
/// [`StageParams::paper_simulation`]).
const SIM_SILICON_M: f64 = 24.77e-6;
/// Silicon thickness of the prototype preset's legs \[m\] (tuned).
const PROTO_SILICON_M: f64 = 14.74e-6;
