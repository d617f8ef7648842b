//! The true plant of a one-axis run: the modal axis, or the rx drive of the
//! stage. The run is generic over it ([`AxisPlant`]), so the modal plant, the
//! hot path of every paper scene, is stepped inline with no per-tick
//! dispatch, and the stage's drive needs no enum padded to the modal
//! plant's size.

use rand::Rng;
use twin_mechanics::stage::BodyPose;
use twin_mechanics::{ModalPlant, Plant};

use crate::model::stage::StageDrive;

/// What the run loop needs of its true plant.
pub(crate) trait AxisPlant {
    /// Whether [`stage_pose`](Self::stage_pose) can be `Some` (the run
    /// skips the kept-cycle test per tick otherwise).
    const HAS_POSE: bool;
    /// Applies hysteresis to a nominal input (once per control update).
    fn apply_hysteresis(&mut self, u: f64) -> f64;
    /// Advances one tick with the input `u` held.
    fn advance_tick_with<R: Rng + ?Sized>(&mut self, u: f64, rng: &mut R);
    /// The driven (rx) angle [rad].
    fn angle_rad(&self) -> f64;
    /// Its rate [rad/s].
    fn rate_rad_s(&self) -> f64;
    /// Ticks advanced.
    fn tick(&self) -> u64;
    /// Angular rates `[ωx, ωy, ωz]` the gyro sees (modal: rx only).
    fn gyro_rates(&self) -> [f64; 3];
    /// Stage plants: the platform's pose `[x, y, z, rx, ry, rz]` [m, rad];
    /// `None` for the modal plant.
    fn stage_pose(&self) -> Option<[f64; 6]>;
    /// The rapier plant: every body's true pose; `None` otherwise.
    fn body_poses(&self) -> Option<Vec<BodyPose>>;
}

impl AxisPlant for ModalPlant {
    const HAS_POSE: bool = false;
    #[inline]
    fn apply_hysteresis(&mut self, u: f64) -> f64 {
        ModalPlant::apply_hysteresis(self, u)
    }
    #[inline]
    fn advance_tick_with<R: Rng + ?Sized>(&mut self, u: f64, rng: &mut R) {
        ModalPlant::advance_tick_with(self, u, rng);
    }
    #[inline]
    fn angle_rad(&self) -> f64 {
        Plant::angle_rad(self)
    }
    #[inline]
    fn rate_rad_s(&self) -> f64 {
        Plant::rate_rad_s(self)
    }
    #[inline]
    fn tick(&self) -> u64 {
        Plant::tick(self)
    }
    #[inline]
    fn gyro_rates(&self) -> [f64; 3] {
        [Plant::rate_rad_s(self), 0.0, 0.0]
    }
    #[inline]
    fn stage_pose(&self) -> Option<[f64; 6]> {
        None
    }
    fn body_poses(&self) -> Option<Vec<BodyPose>> {
        None
    }
}

impl AxisPlant for StageDrive {
    const HAS_POSE: bool = true;
    #[inline]
    fn apply_hysteresis(&mut self, u: f64) -> f64 {
        StageDrive::apply_hysteresis(self, u)
    }
    #[inline]
    fn advance_tick_with<R: Rng + ?Sized>(&mut self, u: f64, rng: &mut R) {
        self.advance(u, rng);
    }
    #[inline]
    fn angle_rad(&self) -> f64 {
        self.pose()[3]
    }
    #[inline]
    fn rate_rad_s(&self) -> f64 {
        self.velocity()[3]
    }
    #[inline]
    fn tick(&self) -> u64 {
        StageDrive::tick(self)
    }
    #[inline]
    fn gyro_rates(&self) -> [f64; 3] {
        let v = self.velocity();
        [v[3], v[4], v[5]]
    }
    #[inline]
    fn stage_pose(&self) -> Option<[f64; 6]> {
        Some(self.pose())
    }
    fn body_poses(&self) -> Option<Vec<BodyPose>> {
        StageDrive::body_poses(self)
    }
}
