//! Capacitive threshold electrodes: arrays of annular-sector electrodes on
//! the platform's underside facing matching sectors on the substrate (paper
//! §II.A and Fig. 2: "symmetric about the center of the microstage in
//! rotation"). The capacitance peaks when the sectors overlap fully, at the
//! array's *peak angle* `θp`; that angle is the threshold level `y_t0`.
//!
//! # Geometry
//! Substrate frame: origin at the stage centre, `z` from the substrate
//! towards the platform. The sensed motion is the in-plane rotation `θ`
//! about `z`. An array has `N` sectors of angular width `w` between radii
//! `r_in` and `r_out`, centred at azimuths `β_k = β₀ + 2πk/N`. Substrate
//! sector `k` spans `φ ∈ β_k + θp + [−w/2, w/2]`; platform sector `k`, at
//! rotation `θ`, spans `φ ∈ β_k + θ + [−w/2, w/2]`. Several arrays with
//! different `θp` (e.g. 0.2° and 0.65°) and interleaved `β₀` give several
//! thresholds. With `e = θ − θp` the geometric overlap of one sector pair is
//!
//! ```text
//! A_k(θ) = ½ (r_out² − r_in²) · max(0, w − |e|)          (triangle, peak at e = 0)
//! ```
//!
//! # Gap under tilt
//! The platform plane, tilted by `α` about `x` and `β` about `y`
//! (right-hand rule, small angles, second-order terms in the tilt neglected:
//! `≤ r·tilt²/2 ≈ 2 nm` laterally for 0.1° at 1.5 mm), has the local gap
//!
//! ```text
//! g(r, φ) = g₀ + r sin φ · sin α − r cos φ · sin β
//! ```
//!
//! and is required to stay positive over the electrodes
//! ([`SensorError::ElectrodesTouch`]).
//!
//! # Capacitance
//! [`FringeModel::None`]: pure parallel plate, `C = ε₀ ∬_overlap dA / g(r, φ)`
//! (`= ε₀ A(θ) / g₀` without tilt).
//!
//! [`FringeModel::PalmerSoftEdge`] (default): at radius `r` with local gap
//! `g`, in arc length `u = r ψ` measured from the substrate sector's centre,
//! the platform electrode acts through a softened, widened footprint
//!
//! ```text
//! f(u) = Φ((u − a)/λ) − Φ((u − b)/λ),   a = r(e − w/2) − δ,   b = r(e + w/2) + δ
//! δ = g/(2π) · (1 + max(0, ln(2π r w / g)))   (half of Palmer's 1937 width extension)
//! λ = κ g                                 (edge softening: fringe field reaches ≈ κ gaps)
//! C = F_r · ε₀ Σ_k ∫_{r_in}^{r_out} ∫_{−w/2−δ₀/r}^{w/2+δ₀/r} f(rψ) / g(r, φ) · r dψ dr
//! F_r = 1 + g₀/(π ΔR) · (1 + ln(2π ΔR / g₀)),   ΔR = r_out − r_in   (Palmer, radial edges)
//! ```
//!
//! `Φ` is the standard normal cdf; `δ₀` is `δ` at the centre gap `g₀`: the
//! substrate electrode is widened by Palmer's extension too (sharply), so
//! that for `κ → 0` at full overlap each ring contributes `rw + 2δ`, which
//! is exactly Palmer's factor `1 + g/(π rw) (1 + ln(2π rw/g))` for a strip
//! of width `rw`. The Palmer terms add the excess capacitance of the edges;
//! the softening rounds the triangle's corner
//! over `≈ λ/r` (the paper: fringe fields "reduce capacitance sensitivity"),
//! so that the maximum is smooth and a detector can interpolate it. The
//! softening is phenomenological: `κ` would be fitted to an FEA of the real
//! stack. As `κ → 0` and `δ → 0` the model tends to the parallel plate.
//!
//! Without tilt `g ≡ g₀` and the inner integral is closed-form, with
//! `I(x) = xΦ(x) + ϕ(x)` and `u± = ±(rw/2 + δ₀)`:
//! `∫ f du = λ [I((u₊−a)/λ) − I((u₋−a)/λ) − I((u₊−b)/λ) + I((u₋−b)/λ)]`;
//! the radial integral uses Gauss–Legendre. With tilt both integrals use
//! Gauss–Legendre, the `ψ` range split at the platform's edge centres
//! (`ψ = a/r, b/r`, nominal gap) so that each panel is smooth.
//!
//! # Why the peak stays put
//! Without tilt every sector's curve is mirror-symmetric in `e` for any
//! `g₀`, so the maximum is at `e = 0` exactly while its value scales
//! roughly as `1/g₀`. A tilt makes `1/g` vary along each sector's arc and
//! skews each sector's curve, but the skews of evenly spaced sectors cancel:
//! the Fourier harmonic `m` of `1/g(φ)` survives the sum over `k` only if
//! `N | m`, and it enters at order `tilt^m`. The peak therefore moves only at
//! order `tilt^N` (`N = 8` by default) whereas a lone sector (`N = 1`) moves
//! at first order — see [`ElectrodeArray::sensitivity`] and the tests.
//!
//! Not modelled: in-plane translation of the platform (it breaks the
//! annular symmetry), dielectric layers, electrode thickness, parasitics.

use std::f64::consts::{PI, TAU};

use crate::special::{gauss_legendre, normal_cdf, normal_cdf_integral};
use crate::{Result, SensorError};

/// Vacuum permittivity ε₀ \[F/m\] (CODATA 2018).
pub const EPSILON_0_F_PER_M: f64 = 8.854_187_812_8e-12;

/// How the capacitance accounts for fringe fields (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FringeModel {
    /// Parallel plate only: `C = ε₀ ∬ dA / g` over the geometric overlap.
    None,
    /// Palmer edge extension plus an edge softening of `softening_gaps · g`.
    PalmerSoftEdge {
        /// `κ` \[gaps\] (finite, `> 0`): softening length `λ = κ g`.
        softening_gaps: f64,
    },
}

impl Default for FringeModel {
    /// `PalmerSoftEdge { softening_gaps: 1.0 }`: a fringe field reaches
    /// about one gap beyond an edge.
    fn default() -> Self {
        Self::PalmerSoftEdge {
            softening_gaps: 1.0,
        }
    }
}

/// Pose of the platform relative to the substrate as far as the electrodes
/// see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// In-plane rotation `θ` about `z` \[rad\] (the sensed angle).
    pub angle_rad: f64,
    /// Gap `g₀` at the stage centre \[m\] (finite, `> 0`).
    pub gap_m: f64,
    /// Tilt `α` about `x` \[rad\] (right-hand rule).
    pub tilt_x_rad: f64,
    /// Tilt `β` about `y` \[rad\] (right-hand rule).
    pub tilt_y_rad: f64,
}

/// The maximum of a capacitance curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Angle of the maximum \[rad\].
    pub angle_rad: f64,
    /// Capacitance at the maximum \[F\].
    pub capacitance_f: f64,
}

/// Off-axis perturbations for [`ElectrodeArray::sensitivity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Relative gap change `Δg/g₀` \[1\]. Default 0.1 (the issue's 10 %).
    pub gap_fraction: f64,
    /// Tilt applied about `x`, then (separately) about `y` \[rad\].
    /// Default 0.1° (the issue's value).
    pub tilt_rad: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            gap_fraction: 0.1,
            tilt_rad: 0.1_f64.to_radians(),
        }
    }
}

/// How an array's peak responds to off-axis perturbations.
///
/// Shifts are `θ*(perturbed) − θ*(nominal)`; the "per" figures are secant
/// ratios (shift / perturbation). Tilt shifts are of order `tilt^N`, so the
/// per-radian figure is only meaningful at the stated `tilt_rad`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakSensitivity {
    /// Peak at the nominal pose (no tilt, design gap).
    pub nominal: Peak,
    /// `C(θp) − C(θp + w)` at the nominal pose \[F\]: the modulation depth
    /// a readout sees when the stage passes the peak.
    pub modulation_f: f64,
    /// The perturbations used.
    pub perturbation: Perturbation,
    /// Peak shift for the gap change `g₀ → g₀ (1 + gap_fraction)` \[rad\].
    pub peak_shift_rad_for_gap: f64,
    /// `peak_shift_rad_for_gap / gap_fraction` \[rad per unit Δg/g₀\].
    pub peak_shift_rad_per_gap_fraction: f64,
    /// Relative change of the peak capacitance for that gap change \[1\].
    pub peak_capacitance_change_for_gap: f64,
    /// Peak shift for a tilt `tilt_rad` about `[x, y]` \[rad\].
    pub peak_shift_rad_for_tilt: [f64; 2],
    /// `peak_shift_rad_for_tilt / tilt_rad` \[rad/rad\].
    pub peak_shift_rad_per_tilt_rad: [f64; 2],
    /// Relative change of the peak capacitance for the tilts \[1\].
    pub peak_capacitance_change_for_tilt: [f64; 2],
}

/// Result of [`analyse_arrays`]: one entry per array, in input order.
#[derive(Debug, Clone, PartialEq)]
pub struct ElectrodeAnalysis {
    /// Angles at which the curves are evaluated \[rad\].
    pub angles_rad: Vec<f64>,
    /// `curves_f[i][j]`: capacitance of array `i` at `angles_rad[j]`,
    /// nominal pose \[F\].
    pub curves_f: Vec<Vec<f64>>,
    /// Angle of each array's maximum at the nominal pose \[rad\].
    pub peak_angles_rad: Vec<f64>,
    /// Peak shift per unit relative gap change \[rad\].
    pub peak_shift_rad_per_gap_fraction: Vec<f64>,
    /// Peak shift per radian of tilt about `[x, y]` \[rad/rad\].
    pub peak_shift_rad_per_tilt_rad: Vec<[f64; 2]>,
    /// Full sensitivity records.
    pub sensitivities: Vec<PeakSensitivity>,
}

/// One array of `N` identical annular-sector electrode pairs (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElectrodeArray {
    /// Number of sectors `N` (`≥ 1`). Default 8: an even count pairs each
    /// sector with the opposite one, and 8 pushes the first surviving tilt
    /// harmonic to order `tilt⁸`.
    pub sector_count: usize,
    /// Angular width `w` of each sector \[rad\] (`0 < w`, `N w ≤ 2π`).
    /// Default 1°: the arc is 8.7–26 µm, wider than the gap, and the
    /// triangle (base `2w`) is sharp against the 1° motion range.
    pub sector_width_rad: f64,
    /// Inner radius `r_in` \[m\] (`≥ 0`). Default 0.5 mm.
    pub inner_radius_m: f64,
    /// Outer radius `r_out` \[m\] (`> r_in`). Default 1.5 mm (a few-mm
    /// platform, as the paper's stage).
    pub outer_radius_m: f64,
    /// Design gap `g₀` \[m\] (`> 0`). Default 5 µm: large enough that a
    /// 0.1° tilt (2.6 µm at `r_out`) leaves a positive gap.
    pub gap_m: f64,
    /// Peak angle `θp` \[rad\] where the sectors overlap fully. Default 0.2°
    /// (the paper's first threshold).
    pub peak_angle_rad: f64,
    /// Azimuth `β₀` of sector 0 \[rad\]. Default 0; interleave arrays by
    /// offsetting it.
    pub first_sector_azimuth_rad: f64,
    /// Fringe-field model. Default [`FringeModel::PalmerSoftEdge`], `κ = 1`.
    pub fringe: FringeModel,
    /// Gauss–Legendre points over the radius (`2..=64`). Default 16.
    pub radial_nodes: usize,
    /// Gauss–Legendre points per azimuthal panel, tilted poses only
    /// (`2..=64`). Default 24.
    pub azimuthal_nodes: usize,
}

impl Default for ElectrodeArray {
    fn default() -> Self {
        Self {
            sector_count: 8,
            sector_width_rad: 1.0_f64.to_radians(),
            inner_radius_m: 0.5e-3,
            outer_radius_m: 1.5e-3,
            gap_m: 5.0e-6,
            peak_angle_rad: 0.2_f64.to_radians(),
            first_sector_azimuth_rad: 0.0,
            fringe: FringeModel::default(),
            radial_nodes: 16,
            azimuthal_nodes: 24,
        }
    }
}

/// Overlap area \[m²\] of two annular sectors about the same centre,
/// `[r1_in, r1_out] × [φ1_start, φ1_end]` and `[r2_in, r2_out] × [φ2_start,
/// φ2_end]` (angles in rad, each interval of length `≤ 2π`, no wrap-around):
/// `½ (ρ_out² − ρ_in²) · Δφ` with `ρ_in = max r_in`, `ρ_out = min r_out` and
/// `Δφ = min φ_end − max φ_start`, or 0 if either is empty.
pub fn annular_sector_overlap_area_m2(
    radii1_m: [f64; 2],
    angles1_rad: [f64; 2],
    radii2_m: [f64; 2],
    angles2_rad: [f64; 2],
) -> f64 {
    let rho_in = radii1_m[0].max(radii2_m[0]);
    let rho_out = radii1_m[1].min(radii2_m[1]);
    let d_phi = angles1_rad[1].min(angles2_rad[1]) - angles1_rad[0].max(angles2_rad[0]);
    if rho_out <= rho_in || d_phi <= 0.0 {
        return 0.0;
    }
    0.5 * (rho_out * rho_out - rho_in * rho_in) * d_phi
}

impl ElectrodeArray {
    /// The paper's two thresholds, 0.2° and 0.65°, as two default arrays
    /// interleaved in azimuth (the second rotated by `π/N`).
    pub fn paper_pair() -> [Self; 2] {
        let a = Self::default();
        let b = Self {
            peak_angle_rad: 0.65_f64.to_radians(),
            first_sector_azimuth_rad: PI / a.sector_count as f64,
            ..a
        };
        [a, b]
    }

    /// Checks the geometry and quadrature settings.
    ///
    /// # Errors
    /// [`SensorError::InvalidParameter`] or [`SensorError::InvalidCount`]
    /// naming the offending field.
    pub fn validate(&self) -> Result<()> {
        let count = |name, value: usize, lo: usize, hi: usize, requirement| {
            if value < lo || value > hi {
                Err(SensorError::InvalidCount {
                    name,
                    value,
                    requirement,
                })
            } else {
                Ok(())
            }
        };
        count("sector_count", self.sector_count, 1, 1 << 20, ">= 1")?;
        count("radial_nodes", self.radial_nodes, 2, 64, "in 2..=64")?;
        count("azimuthal_nodes", self.azimuthal_nodes, 2, 64, "in 2..=64")?;
        let w = self.sector_width_rad;
        if !(w.is_finite() && w > 0.0 && w * self.sector_count as f64 <= TAU) {
            return Err(SensorError::InvalidParameter {
                name: "sector_width_rad",
                value: w,
                requirement: "finite, > 0 and sector_count * width <= 2 pi",
            });
        }
        if !(self.inner_radius_m.is_finite() && self.inner_radius_m >= 0.0) {
            return Err(SensorError::InvalidParameter {
                name: "inner_radius_m",
                value: self.inner_radius_m,
                requirement: "finite and >= 0",
            });
        }
        if !(self.outer_radius_m.is_finite() && self.outer_radius_m > self.inner_radius_m) {
            return Err(SensorError::InvalidParameter {
                name: "outer_radius_m",
                value: self.outer_radius_m,
                requirement: "finite and > inner_radius_m",
            });
        }
        positive("gap_m", self.gap_m)?;
        finite("peak_angle_rad", self.peak_angle_rad)?;
        finite("first_sector_azimuth_rad", self.first_sector_azimuth_rad)?;
        if let FringeModel::PalmerSoftEdge { softening_gaps } = self.fringe {
            positive("softening_gaps", softening_gaps)?;
        }
        Ok(())
    }

    /// The nominal pose at `angle_rad`: design gap, no tilt.
    pub fn nominal_pose(&self, angle_rad: f64) -> Pose {
        Pose {
            angle_rad,
            gap_m: self.gap_m,
            tilt_x_rad: 0.0,
            tilt_y_rad: 0.0,
        }
    }

    /// Total geometric overlap area \[m²\] at rotation `angle_rad`, closed
    /// form: `N · ½ (r_out² − r_in²) · max(0, w − |θ − θp|)`.
    pub fn overlap_area_m2(&self, angle_rad: f64) -> f64 {
        let e = angle_rad - self.peak_angle_rad;
        let w = self.sector_width_rad;
        self.sector_count as f64
            * annular_sector_overlap_area_m2(
                [self.inner_radius_m, self.outer_radius_m],
                [-0.5 * w, 0.5 * w],
                [self.inner_radius_m, self.outer_radius_m],
                [e - 0.5 * w, e + 0.5 * w],
            )
    }

    /// Capacitance \[F\] of the whole array (all `N` pairs in parallel) at
    /// `pose`. Closed-form inner integral without tilt, 2-D quadrature with
    /// tilt (module docs).
    ///
    /// # Errors
    /// Invalid array ([`Self::validate`]), non-finite pose or non-positive
    /// gap ([`SensorError::InvalidParameter`]), electrodes touching
    /// ([`SensorError::ElectrodesTouch`]).
    pub fn capacitance_f(&self, pose: &Pose) -> Result<f64> {
        self.check_pose(pose)?;
        if pose.tilt_x_rad == 0.0 && pose.tilt_y_rad == 0.0 {
            Ok(self.capacitance_untilted_f(pose))
        } else {
            Ok(self.capacitance_quadrature_unchecked_f(pose))
        }
    }

    /// Capacitance \[F\] by 2-D Gauss–Legendre quadrature whatever the tilt
    /// (the path [`Self::capacitance_f`] takes for tilted poses; exposed so
    /// that it can be checked against the closed form at zero tilt).
    ///
    /// # Errors
    /// As [`Self::capacitance_f`].
    pub fn capacitance_quadrature_f(&self, pose: &Pose) -> Result<f64> {
        self.check_pose(pose)?;
        Ok(self.capacitance_quadrature_unchecked_f(pose))
    }

    /// Capacitance \[F\] at each of `angles_rad`, the other pose components
    /// taken from `pose` (its `angle_rad` is ignored).
    ///
    /// # Errors
    /// As [`Self::capacitance_f`].
    pub fn capacitance_curve_f(&self, pose: &Pose, angles_rad: &[f64]) -> Result<Vec<f64>> {
        angles_rad
            .iter()
            .map(|&angle_rad| self.capacitance_f(&Pose { angle_rad, ..*pose }))
            .collect()
    }

    /// The maximum of `C(θ)` for the off-axis pose in `pose` (its
    /// `angle_rad` is ignored), by golden-section search over
    /// `θp ± w/2` (the curve is unimodal there) to a bracket of `1e-13` rad,
    /// then a three-point parabolic refinement at ±1 µrad where the maximum
    /// is smooth.
    ///
    /// # Errors
    /// As [`Self::capacitance_f`].
    pub fn peak(&self, pose: &Pose) -> Result<Peak> {
        let c_at = |e: f64| {
            self.capacitance_f(&Pose {
                angle_rad: self.peak_angle_rad + e,
                ..*pose
            })
        };
        let inv_phi = 0.5 * (5.0_f64.sqrt() - 1.0);
        let (mut lo, mut hi) = (-0.5 * self.sector_width_rad, 0.5 * self.sector_width_rad);
        let mut x1 = hi - inv_phi * (hi - lo);
        let mut x2 = lo + inv_phi * (hi - lo);
        let mut f1 = c_at(x1)?;
        let mut f2 = c_at(x2)?;
        for _ in 0..200 {
            if hi - lo < 1.0e-13 {
                break;
            }
            if f1 < f2 {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + inv_phi * (hi - lo);
                f2 = c_at(x2)?;
            } else {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - inv_phi * (hi - lo);
                f1 = c_at(x1)?;
            }
        }
        let (mut e, mut capacitance_f) = if f1 >= f2 { (x1, f1) } else { (x2, f2) };
        // Golden section resolves the vertex only to ≈ σ·√ε (σ the rounding
        // width, ≈ 1e-10 rad here); a three-point parabola at ±h = 1 µrad
        // refines it to ≈ 1e-14 rad where the maximum is smooth. Kept only
        // if concave with its vertex inside ±h (not at a sharp corner).
        let h = 1.0e-6_f64.min(0.25 * self.sector_width_rad);
        let (fm, f0, fp) = (c_at(e - h)?, c_at(e)?, c_at(e + h)?);
        let curvature = fm - 2.0 * f0 + fp;
        if curvature < 0.0 {
            let step = 0.5 * h * (fm - fp) / curvature;
            if step.abs() <= h {
                // No "is it higher" test: within ±σ·√ε of the vertex the
                // values are equal to rounding.
                e += step;
                capacitance_f = c_at(e)?.max(capacitance_f);
            }
        }
        Ok(Peak {
            angle_rad: self.peak_angle_rad + e,
            capacitance_f,
        })
    }

    /// Peak shifts and peak-value changes for a gap change and for tilts
    /// about `x` and `y` (each applied alone, from the nominal pose).
    ///
    /// # Errors
    /// As [`Self::capacitance_f`]; [`SensorError::InvalidParameter`] for a
    /// zero or non-finite perturbation.
    pub fn sensitivity(&self, perturbation: &Perturbation) -> Result<PeakSensitivity> {
        self.validate()?;
        nonzero("gap_fraction", perturbation.gap_fraction)?;
        nonzero("tilt_rad", perturbation.tilt_rad)?;
        let base_pose = self.nominal_pose(self.peak_angle_rad);
        let nominal = self.peak(&base_pose)?;
        let far =
            self.capacitance_f(&self.nominal_pose(self.peak_angle_rad + self.sector_width_rad))?;
        let gap = self.peak(&Pose {
            gap_m: self.gap_m * (1.0 + perturbation.gap_fraction),
            ..base_pose
        })?;
        let tilt_x = self.peak(&Pose {
            tilt_x_rad: perturbation.tilt_rad,
            ..base_pose
        })?;
        let tilt_y = self.peak(&Pose {
            tilt_y_rad: perturbation.tilt_rad,
            ..base_pose
        })?;
        let shift = |p: &Peak| p.angle_rad - nominal.angle_rad;
        let rel = |p: &Peak| p.capacitance_f / nominal.capacitance_f - 1.0;
        let shift_gap = shift(&gap);
        let shift_tilt = [shift(&tilt_x), shift(&tilt_y)];
        Ok(PeakSensitivity {
            nominal,
            modulation_f: nominal.capacitance_f - far,
            perturbation: *perturbation,
            peak_shift_rad_for_gap: shift_gap,
            peak_shift_rad_per_gap_fraction: shift_gap / perturbation.gap_fraction,
            peak_capacitance_change_for_gap: rel(&gap),
            peak_shift_rad_for_tilt: shift_tilt,
            peak_shift_rad_per_tilt_rad: shift_tilt.map(|s| s / perturbation.tilt_rad),
            peak_capacitance_change_for_tilt: [rel(&tilt_x), rel(&tilt_y)],
        })
    }

    fn check_pose(&self, pose: &Pose) -> Result<()> {
        self.validate()?;
        finite("angle_rad", pose.angle_rad)?;
        positive("gap_m", pose.gap_m)?;
        finite("tilt_x_rad", pose.tilt_x_rad)?;
        finite("tilt_y_rad", pose.tilt_y_rad)?;
        let slope = pose.tilt_x_rad.sin().hypot(pose.tilt_y_rad.sin());
        let min_gap_m = pose.gap_m - self.outer_radius_m * slope;
        if min_gap_m <= 0.0 {
            return Err(SensorError::ElectrodesTouch { min_gap_m });
        }
        Ok(())
    }

    /// Palmer radial-edge factor `F_r` (1 without fringe model).
    fn radial_factor(&self, gap_m: f64) -> f64 {
        match self.fringe {
            FringeModel::None => 1.0,
            FringeModel::PalmerSoftEdge { .. } => {
                let dr = self.outer_radius_m - self.inner_radius_m;
                1.0 + gap_m / (PI * dr) * (1.0 + (TAU * dr / gap_m).ln())
            }
        }
    }

    /// Radial Gauss–Legendre nodes `r_i` \[m\] and weights (including the
    /// interval half-length) \[m\].
    fn radial_rule(&self) -> Vec<(f64, f64)> {
        let (x, w) = gauss_legendre(self.radial_nodes);
        let half = 0.5 * (self.outer_radius_m - self.inner_radius_m);
        let mid = 0.5 * (self.outer_radius_m + self.inner_radius_m);
        x.iter()
            .zip(&w)
            .map(|(x, w)| (mid + half * x, half * w))
            .collect()
    }

    /// Palmer extension `δ` \[m\] of the substrate sector at radius `r_m`,
    /// gap `gap_m` (0 without fringe model).
    fn substrate_extension_m(&self, r_m: f64, gap_m: f64) -> f64 {
        match self.fringe {
            FringeModel::None => 0.0,
            FringeModel::PalmerSoftEdge { .. } => {
                palmer_half_extension_m(r_m * self.sector_width_rad, gap_m)
            }
        }
    }

    /// `(a, b, λ)` of the platform footprint at radius `r_m`, local gap
    /// `gap_m`, offset `e = θ − θp` (arc lengths in m); `λ = 0` means a
    /// sharp footprint (no fringe model).
    fn footprint(&self, r_m: f64, gap_m: f64, e: f64) -> (f64, f64, f64) {
        let w = self.sector_width_rad;
        match self.fringe {
            FringeModel::None => (r_m * (e - 0.5 * w), r_m * (e + 0.5 * w), 0.0),
            FringeModel::PalmerSoftEdge { softening_gaps } => {
                let delta_m = palmer_half_extension_m(r_m * w, gap_m);
                (
                    r_m * (e - 0.5 * w) - delta_m,
                    r_m * (e + 0.5 * w) + delta_m,
                    softening_gaps * gap_m,
                )
            }
        }
    }

    /// Closed-form inner integral, untilted: all sectors are identical.
    fn capacitance_untilted_f(&self, pose: &Pose) -> f64 {
        let g = pose.gap_m;
        let e = pose.angle_rad - self.peak_angle_rad;
        let half_w = 0.5 * self.sector_width_rad;
        let mut sum = 0.0;
        for (r, wr) in self.radial_rule() {
            let (a, b, lambda) = self.footprint(r, g, e);
            let ext_m = self.substrate_extension_m(r, g);
            let (u_lo, u_hi) = (-r * half_w - ext_m, r * half_w + ext_m);
            let arc_integral = if lambda == 0.0 {
                (u_hi.min(b) - u_lo.max(a)).max(0.0)
            } else {
                let i = |x: f64| normal_cdf_integral(x / lambda);
                lambda * (i(u_hi - a) - i(u_lo - a) - i(u_hi - b) + i(u_lo - b))
            };
            sum += wr * arc_integral;
        }
        self.radial_factor(g) * EPSILON_0_F_PER_M * self.sector_count as f64 * sum / g
    }

    /// 2-D quadrature over every sector, local gap from the tilt.
    fn capacitance_quadrature_unchecked_f(&self, pose: &Pose) -> f64 {
        let g0 = pose.gap_m;
        let e = pose.angle_rad - self.peak_angle_rad;
        let half_w = 0.5 * self.sector_width_rad;
        let (sa, sb) = (pose.tilt_x_rad.sin(), pose.tilt_y_rad.sin());
        let (xq, wq) = gauss_legendre(self.azimuthal_nodes);
        let radial = self.radial_rule();
        let mut total = 0.0;
        for k in 0..self.sector_count {
            let centre_rad = self.first_sector_azimuth_rad
                + TAU * k as f64 / self.sector_count as f64
                + self.peak_angle_rad;
            for &(r, wr) in &radial {
                // Panels in ψ split where the nominal footprint's edges lie.
                let (a0, b0, _) = self.footprint(r, g0, e);
                let half_span = half_w + self.substrate_extension_m(r, g0) / r;
                let mut cuts = vec![-half_span];
                for c in [a0 / r, b0 / r] {
                    if c > -half_span && c < half_span {
                        cuts.push(c);
                    }
                }
                cuts.push(half_span);
                cuts.sort_by(f64::total_cmp);
                let mut ring = 0.0;
                for pair in cuts.windows(2) {
                    let (lo, hi) = (pair[0], pair[1]);
                    let half = 0.5 * (hi - lo);
                    if half <= 0.0 {
                        continue;
                    }
                    let mid = 0.5 * (hi + lo);
                    for (x, w) in xq.iter().zip(&wq) {
                        let psi = mid + half * x;
                        let phi = centre_rad + psi;
                        let g = g0 + r * (phi.sin() * sa - phi.cos() * sb);
                        let (a, b, lambda) = self.footprint(r, g, e);
                        let u = r * psi;
                        let f = if lambda == 0.0 {
                            if u > a && u < b { 1.0 } else { 0.0 }
                        } else {
                            normal_cdf((u - a) / lambda) - normal_cdf((u - b) / lambda)
                        };
                        ring += half * w * f / g * r;
                    }
                }
                total += wr * ring;
            }
        }
        self.radial_factor(g0) * EPSILON_0_F_PER_M * total
    }
}

/// Curves over `angles_rad` at the nominal pose and the sensitivities of
/// every array in `arrays` (the issue's `peak_angles_rad`,
/// `peak_shift_rad_per_gap_fraction`, `peak_shift_rad_per_tilt_rad`).
///
/// # Errors
/// The first error of [`ElectrodeArray::capacitance_f`] or
/// [`ElectrodeArray::sensitivity`].
pub fn analyse_arrays(
    arrays: &[ElectrodeArray],
    angles_rad: &[f64],
    perturbation: &Perturbation,
) -> Result<ElectrodeAnalysis> {
    let mut curves_f = Vec::with_capacity(arrays.len());
    let mut sensitivities = Vec::with_capacity(arrays.len());
    for array in arrays {
        curves_f.push(array.capacitance_curve_f(&array.nominal_pose(0.0), angles_rad)?);
        sensitivities.push(array.sensitivity(perturbation)?);
    }
    Ok(ElectrodeAnalysis {
        angles_rad: angles_rad.to_vec(),
        curves_f,
        peak_angles_rad: sensitivities.iter().map(|s| s.nominal.angle_rad).collect(),
        peak_shift_rad_per_gap_fraction: sensitivities
            .iter()
            .map(|s| s.peak_shift_rad_per_gap_fraction)
            .collect(),
        peak_shift_rad_per_tilt_rad: sensitivities
            .iter()
            .map(|s| s.peak_shift_rad_per_tilt_rad)
            .collect(),
        sensitivities,
    })
}

/// Half of Palmer's width extension \[m\] for a strip of width `width_m`
/// at gap `gap_m`: `δ = g/(2π) · (1 + max(0, ln(2π width / g)))`.
pub fn palmer_half_extension_m(width_m: f64, gap_m: f64) -> f64 {
    gap_m / TAU * (1.0 + (TAU * width_m / gap_m).ln().max(0.0))
}

fn finite(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SensorError::InvalidParameter {
            name,
            value,
            requirement: "finite",
        })
    }
}

fn positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SensorError::InvalidParameter {
            name,
            value,
            requirement: "finite and > 0",
        })
    }
}

fn nonzero(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value != 0.0 {
        Ok(())
    } else {
        Err(SensorError::InvalidParameter {
            name,
            value,
            requirement: "finite and != 0",
        })
    }
}
