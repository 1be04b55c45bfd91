//! The target block's output: the desired motion of the tool at one instant.

use nalgebra::{Rotation3, Vector3};

/// Desired tool motion at one instant: position, orientation and their first two derivatives,
/// all in the base frame. For position-only tasks the orientation part is ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetState {
    /// Position `[m]`.
    pub position: Vector3<f64>,
    /// Velocity `[m/s]`.
    pub velocity: Vector3<f64>,
    /// Acceleration `[m/s²]`.
    pub acceleration: Vector3<f64>,
    /// Orientation `world_from_target`.
    pub orientation: Rotation3<f64>,
    /// Angular velocity `[rad/s]`, base axes.
    pub angular_velocity: Vector3<f64>,
    /// Angular acceleration `[rad/s²]`, base axes.
    pub angular_acceleration: Vector3<f64>,
}

impl TargetState {
    /// A target at rest at `position` with identity orientation.
    pub fn at_rest(position: Vector3<f64>) -> TargetState {
        TargetState {
            position,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            orientation: Rotation3::identity(),
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        }
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        finite(self.position.as_slice())
            && finite(self.velocity.as_slice())
            && finite(self.acceleration.as_slice())
            && finite(self.orientation.matrix().as_slice())
            && finite(self.angular_velocity.as_slice())
            && finite(self.angular_acceleration.as_slice())
    }
}
