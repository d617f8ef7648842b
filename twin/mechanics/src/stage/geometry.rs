//! Display geometry of the stage for viewers (the Rerun recording of `twin
//! run`): boxes for the fixed frame, the platform and every leg body of the
//! rapier model, in the rest configuration, plus the per-body motion of the
//! linearisation (the rapier model's true body poses:
//! [`super::RapierStage::body_poses`], same order). Nothing here feeds the
//! physics.
//!
//! The bodies are those of [`super::RapierStage`] in its order (platform
//! first, then the leg bodies leg-major from the frame to the platform), so
//! `bodies[b]` moves with [`Linearisation::body_shapes`]`()[b]`. Each leg
//! body is drawn as the beam pieces it spans (the knee body: the thigh's
//! last piece and the shin's first, an L); the anchor piece of each thigh
//! (anchor to first joint) is drawn with the frame; the short piece between
//! the last joint and the platform, which the model neglects (module docs of
//! [`super::build`]), is drawn with the platform so the leg looks closed.

use nalgebra::{Matrix6, Vector3, Vector6};

use super::beam::{LegGeom, SectionProps, gauss_legendre};
use super::linear::Linearisation;
use super::params::StageParams;

/// One box of the display geometry, in world coordinates at rest (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplayBox {
    /// Centre \[m\].
    pub centre_m: [f64; 3],
    /// Half edges along the box's own axes \[m\].
    pub half_size_m: [f64; 3],
    /// Rotation of the box's axes about world z \[rad\] (every beam lies in
    /// the `z = 0` plane, its frame `[e₁ e₂ ẑ]`).
    pub yaw_rad: f64,
}

/// A rigid body of the model as drawn: its origin (the rapier body origin,
/// to which [`Linearisation::body_shapes`] refers) and its boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct DisplayBody {
    /// Body origin at rest \[m\] (platform: its geometric centre; a leg
    /// body: its centre of mass).
    pub origin_m: [f64; 3],
    /// The body's boxes at rest.
    pub boxes: Vec<DisplayBox>,
}

/// The whole stage as drawn at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct DisplayGeometry {
    /// Fixed boxes: per leg, a square anchor pad and the thigh's anchor piece.
    pub frame: Vec<DisplayBox>,
    /// Platform, then the leg bodies in [`super::RapierStage`]'s order.
    pub bodies: Vec<DisplayBody>,
    /// Compliant joints per leg beam (`segments_per_beam`): leg `k`'s
    /// bodies are `bodies[1 + k (2n − 1) ..][..2n − 1]`.
    pub segments_per_beam: usize,
}

/// A beam piece `a → b` of width `w` and thickness `t` as a box.
fn piece_box(a: &Vector3<f64>, b: &Vector3<f64>, w: f64, t: f64) -> DisplayBox {
    let d = b - a;
    let c = 0.5 * (a + b);
    DisplayBox {
        centre_m: [c.x, c.y, c.z],
        half_size_m: [0.5 * d.norm(), 0.5 * w, 0.5 * t],
        yaw_rad: d.y.atan2(d.x),
    }
}

/// The display geometry of `params` (module docs). The leg bodies' origins
/// are the centres of mass of their pieces, as [`super::RapierStage::new`]
/// places them (uniform beams: the length-weighted mean of the midpoints).
pub fn display_geometry(params: &StageParams) -> DisplayGeometry {
    let sec = SectionProps::new(&params.section);
    let w = params.section.width_m;
    let t = sec.thickness_m;
    let n = params.segments_per_beam;
    let gauss = gauss_legendre(n);
    let mut platform = vec![
        DisplayBox {
            centre_m: [0.0; 3],
            half_size_m: [
                0.5 * params.platform_x_m,
                0.5 * params.platform_y_m,
                0.5 * params.platform_thickness_m,
            ],
            yaw_rad: 0.0,
        },
        DisplayBox {
            centre_m: params.asymmetry.com_offset_m,
            half_size_m: params.payload_size_m.map(|v| 0.5 * v),
            yaw_rad: 0.0,
        },
    ];
    let mut frame = Vec::with_capacity(8);
    let mut legs = Vec::with_capacity(4 * (2 * n).saturating_sub(1));
    for k in 0..4 {
        let leg = LegGeom::new(params, k);
        let mut jpts: Vec<Vector3<f64>> = Vec::with_capacity(2 * n);
        for beam in &leg.beams {
            for (xi, _) in &gauss {
                let s = 0.5 * (1.0 + xi);
                jpts.push(beam.start_m + (beam.end_m - beam.start_m) * s);
            }
        }
        let anchor = leg.beams[0].start_m;
        let knee = leg.beams[0].end_m;
        frame.push(DisplayBox {
            centre_m: [anchor.x, anchor.y, anchor.z],
            half_size_m: [2.0 * w, 2.0 * w, 0.5 * params.platform_thickness_m],
            yaw_rad: 0.0,
        });
        if let Some(first) = jpts.first() {
            frame.push(piece_box(&anchor, first, w, t));
        }
        if let Some(last) = jpts.last() {
            platform.push(piece_box(last, &leg.attach_m, w, t));
        }
        for i in 0..(2 * n).saturating_sub(1) {
            let (a, b) = (jpts[i], jpts[i + 1]);
            let pieces = if i + 1 == n {
                vec![(a, knee), (knee, b)]
            } else {
                vec![(a, b)]
            };
            let mut len = 0.0;
            let mut first = Vector3::zeros();
            for (p, q) in &pieces {
                let l = (q - p).norm();
                len += l;
                first += 0.5 * (p + q) * l;
            }
            let c = first / len;
            legs.push(DisplayBody {
                origin_m: [c.x, c.y, c.z],
                boxes: pieces.iter().map(|(p, q)| piece_box(p, q, w, t)).collect(),
            });
        }
    }
    let mut bodies = Vec::with_capacity(1 + legs.len());
    bodies.push(DisplayBody {
        origin_m: [0.0; 3],
        boxes: platform,
    });
    bodies.extend(legs);
    DisplayGeometry {
        frame,
        bodies,
        segments_per_beam: n,
    }
}

/// The rigid displacement of a body, as a map of world points
/// `p ↦ R p + t` (the form of a viewer's parent-from-child transform).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMotion {
    /// `t = o + d − R o` for origin `o`, origin displacement `d` \[m\].
    pub translation_m: [f64; 3],
    /// The rotation `R` as a rotation vector \[rad\].
    pub rotation_vector_rad: [f64; 3],
    /// `R` as a unit quaternion `[x, y, z, w]`.
    pub quaternion_xyzw: [f64; 4],
}

/// The motion of a body with rest origin `origin_m` displaced by `d` and
/// rotated by the rotation vector `r`: world points of the body at rest map
/// to `o + d + R(r) (p − o)`.
pub fn body_motion(origin_m: [f64; 3], d: [f64; 3], r: [f64; 3]) -> BodyMotion {
    let rv = Vector3::from(r);
    let angle = rv.norm();
    let (s, c) = (0.5 * angle).sin_cos();
    // sin(θ/2)/θ, continuous at 0.
    let k = if angle > 1e-8 {
        s / angle
    } else {
        0.5 - angle * angle / 48.0
    };
    let q = [k * rv.x, k * rv.y, k * rv.z, c];
    let rot = nalgebra::Rotation3::new(rv);
    let o = Vector3::from(origin_m);
    let t = o + Vector3::from(d) - rot * o;
    BodyMotion {
        translation_m: [t.x, t.y, t.z],
        rotation_vector_rad: r,
        quaternion_xyzw: q,
    }
}

impl Linearisation {
    /// Per body (platform first, then the leg bodies of
    /// [`super::RapierStage`] in build order) the static shape
    /// `∂[origin; rotvec]/∂q` (SI): at platform pose `q` the linearised
    /// body's origin is displaced by the first three rows times `q` and
    /// rotated by the last three.
    pub fn body_shapes(&self) -> &[Matrix6<f64>] {
        &self.body_shapes
    }

    /// The linearised motion of body `b` at platform pose `q` with every
    /// displacement and rotation multiplied by `scale` (a display
    /// exaggeration; `1` for the true linearised motion). `None` for an
    /// index past the bodies.
    pub fn body_motion(
        &self,
        geometry: &DisplayGeometry,
        b: usize,
        q: &[f64; 6],
        scale: f64,
    ) -> Option<BodyMotion> {
        let shape = self.body_shapes.get(b)?;
        let body = geometry.bodies.get(b)?;
        let x = shape * Vector6::from(*q) * scale;
        Some(body_motion(
            body.origin_m,
            [x[0], x[1], x[2]],
            [x[3], x[4], x[5]],
        ))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::super::build::{LEN, RapierConfig, RapierStage};
    use super::*;

    /// The drawn bodies are rapier's: same count, and every origin equals
    /// the rapier body's rest position (independently placed by
    /// `RapierStage::new` from its mass properties).
    #[test]
    fn bodies_match_the_rapier_model() {
        let params = StageParams::paper_simulation();
        let stage = RapierStage::new(&params, &RapierConfig::default()).unwrap();
        let g = display_geometry(&params);
        assert_eq!(g.bodies.len(), stage.body_count());
        let handles: Vec<_> = std::iter::once(stage.platform)
            .chain(stage.leg_bodies.iter().copied())
            .collect();
        let poses = stage.body_poses();
        assert_eq!(poses.len(), g.bodies.len());
        for ((b, h), pose) in g.bodies.iter().zip(handles).zip(&poses) {
            let p = stage.world.bodies.get(h).unwrap().position().translation / LEN;
            let err = (Vector3::new(p.x, p.y, p.z) - Vector3::from(b.origin_m)).norm();
            assert!(err < 1e-15, "origin off by {err} m");
            // The accessor reads the same bodies in the same order, at rest
            // unrotated.
            let err = (Vector3::from(pose.translation_m) - Vector3::from(b.origin_m)).norm();
            assert!(err < 1e-15, "body_poses origin off by {err} m");
            assert_eq!(pose.quaternion_xyzw, [0.0, 0.0, 0.0, 1.0]);
        }
    }

    /// Bound on the leg-to-platform impulse joints' largest gap per their peak
    /// motion (measured 1.10e-3 below, bound with a 2x margin;
    /// `tests/rrd_check.py` uses the same number).
    const RAPIER_CLOSURE_GAP_PER_MOTION: f64 = 2e-3;

    /// Joint points of leg `k` (module docs): `(body 1, body 2, point)` at
    /// rest, read from the boxes — consecutive leg bodies share the end of
    /// the first's last box; the last leg body meets the platform at the
    /// start of the platform's stub box `2 + k`.
    fn joints_of_leg(g: &DisplayGeometry, k: usize) -> Vec<(usize, usize, Vector3<f64>)> {
        let n = g.segments_per_beam;
        let end = |b: &DisplayBox, sign: f64| {
            let (s, c) = b.yaw_rad.sin_cos();
            Vector3::from(b.centre_m) + Vector3::new(c, s, 0.0) * (sign * b.half_size_m[0])
        };
        let first = 1 + k * (2 * n - 1);
        let mut v: Vec<_> = (0..(2 * n - 2))
            .map(|i| {
                let b1 = first + i;
                (b1, b1 + 1, end(g.bodies[b1].boxes.last().unwrap(), 1.0))
            })
            .collect();
        let last = first + 2 * n - 2;
        let j = end(&g.bodies[0].boxes[2 + k], -1.0);
        assert!((end(g.bodies[last].boxes.last().unwrap(), 1.0) - j).norm() < 1e-15);
        v.push((last, 0, j));
        v
    }

    /// Rapier's true body poses keep the legs joined: driven off rest
    /// along rx (20 V per leg, the scale of `scenes/twin/stage.toml`'s
    /// drive, 200 ticks into the transient), every joint point lands at the
    /// same place through both bodies' poses. The multibody leg joints are
    /// exact by construction (reduced coordinates: rounding only); the
    /// leg-to-platform closures are impulse joints whose locked
    /// translations drift by the solver's error, measured here relative to
    /// the joint's motion and printed (the bound `tests/rrd_check.py`'s
    /// rapier check allows on top of f32 rounding).
    #[test]
    fn true_bodies_stay_joined() {
        use super::super::MultiAxisPlant;
        use super::super::linear::RapierPlant;
        let params = StageParams::paper_simulation();
        let mut plant = RapierPlant::new(&params, &RapierConfig::default()).unwrap();
        let g = display_geometry(&params);
        let apply = |pose: &super::super::BodyPose, o: [f64; 3], p: &Vector3<f64>| {
            let [x, y, z, w] = pose.quaternion_xyzw;
            let q =
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            q * (p - Vector3::from(o)) + Vector3::from(pose.translation_m)
        };
        let joints: Vec<_> = (0..4).flat_map(|k| joints_of_leg(&g, k)).collect();
        let mut peak = vec![0.0_f64; joints.len()];
        let (mut chain, mut closure, mut swing): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for _ in 0..200 {
            plant.advance_tick(&[20.0, -20.0, -20.0, 20.0]);
            let poses = plant.body_poses();
            for (n, (b1, b2, j)) in joints.iter().enumerate() {
                let p1 = apply(&poses[*b1], g.bodies[*b1].origin_m, j);
                let p2 = apply(&poses[*b2], g.bodies[*b2].origin_m, j);
                let gap = (p1 - p2).norm();
                let moved = (p1 - j).norm();
                peak[n] = peak[n].max(moved);
                if *b2 == 0 {
                    closure = closure.max(gap);
                    swing = swing.max(moved);
                } else {
                    chain = chain.max(gap);
                }
            }
        }
        let least = peak.iter().copied().fold(f64::INFINITY, f64::min);
        let ratio = closure / swing;
        eprintln!(
            "joint gaps: multibody {chain:.2e} m, closures {closure:.2e} m \
             = {ratio:.2e} x their peak motion {swing:.2e} m); every joint moves >= {least:.2e} m"
        );
        // Every joint moves (peak over the run); a wrong order or origin
        // would part them by as much.
        assert!(least > 1e-8, "a joint barely moves ({least} m)");
        assert!(chain < 1e-15, "multibody joint parted by {chain} m");
        assert!(
            ratio < RAPIER_CLOSURE_GAP_PER_MOTION,
            "closure parted by {ratio} x its motion"
        );
    }

    /// Consecutive leg bodies share their joint point, so the linearised
    /// motion (scale 1) moves it identically from both bodies (the locked
    /// translations), to second order in the pose; the platform's own
    /// shape is the identity.
    #[test]
    fn linearised_bodies_stay_joined() {
        let params = StageParams::paper_simulation();
        let lin = Linearisation::new(&params, &RapierConfig::default()).unwrap();
        let g = display_geometry(&params);
        assert_eq!(lin.body_shapes().len(), g.bodies.len());
        let eye = (lin.body_shapes()[0] - Matrix6::identity()).abs().max();
        assert!(eye < 1e-9, "platform shape differs from I by {eye}");
        let q = [2e-7, -1e-7, 3e-7, 1e-4, -2e-4, 5e-5];
        let n = g.segments_per_beam;
        let apply = |m: &BodyMotion, p: &Vector3<f64>| {
            nalgebra::Rotation3::new(Vector3::from(m.rotation_vector_rad)) * p
                + Vector3::from(m.translation_m)
        };
        let mut worst: f64 = 0.0;
        let mut moved: f64 = f64::INFINITY;
        for k in 0..4 {
            for i in 0..(2 * n - 2) {
                let (b1, b2) = (1 + k * (2 * n - 1) + i, 2 + k * (2 * n - 1) + i);
                // The joint between them: the last box end of b1.
                let last = g.bodies[b1].boxes.last().unwrap();
                let (s, c) = last.yaw_rad.sin_cos();
                let j =
                    Vector3::from(last.centre_m) + Vector3::new(c, s, 0.0) * last.half_size_m[0];
                let first = g.bodies[b2].boxes[0];
                let (s2, c2) = first.yaw_rad.sin_cos();
                let j2 = Vector3::from(first.centre_m)
                    - Vector3::new(c2, s2, 0.0) * first.half_size_m[0];
                assert!((j - j2).norm() < 1e-15);
                let m1 = lin.body_motion(&g, b1, &q, 1.0).unwrap();
                let m2 = lin.body_motion(&g, b2, &q, 1.0).unwrap();
                worst = worst.max((apply(&m1, &j) - apply(&m2, &j)).norm());
                moved = moved.min((apply(&m1, &j) - j).norm());
            }
        }
        // Joints move by >= 1.5e-7 m; a wrong shape or order would part them
        // by as much. The linear map leaves the second-order term of the
        // rotation, |r|² × the lever (< 5 mm): 2.6e-10 m (measured 7.3e-11).
        let r2 = q[3] * q[3] + q[4] * q[4] + q[5] * q[5];
        assert!(moved > 1e-7, "joints barely move ({moved} m)");
        assert!(
            worst < r2 * 5e-3,
            "joint parted by {worst} m (moves {moved} m)"
        );
    }
}
