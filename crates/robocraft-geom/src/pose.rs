//! Rigid transforms. A `Pose` named `a_from_b` maps a point in frame b to frame a.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{GeomError, Result};

/// A rigid transform: `point_in_a = rotation * point_in_b + translation` for a pose `a_from_b`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation of frame b's axes into frame a.
    pub rotation: UnitQuaternion<f32>,
    /// Origin of frame b in frame a, metres.
    pub translation: Vector3<f32>,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::identity()
    }
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Pose {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// From a rotation and a translation (metres).
    pub fn new(rotation: UnitQuaternion<f32>, translation: Vector3<f32>) -> Self {
        Pose {
            rotation,
            translation,
        }
    }

    /// A rotation by `rz` radians about z followed by a translation.
    pub fn from_rz(rz: f32, translation: Vector3<f32>) -> Self {
        Pose::new(
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rz),
            translation,
        )
    }

    /// From a position and a quaternion `[w, x, y, z]` (DESIGN.md's `tools.npy` layout,
    /// `[x, y, z, qw, qx, qy, qz]`). The quaternion is normalised; a zero one is an error.
    pub fn from_array7(a: &[f32; 7]) -> Result<Self> {
        let q = nalgebra::Quaternion::new(a[3], a[4], a[5], a[6]);
        let norm = q.norm();
        if !(norm.is_finite() && norm > 1e-6 && a[..3].iter().all(|v| v.is_finite())) {
            return Err(GeomError::param(
                "pose",
                format!("not a valid position + quaternion: {a:?}"),
            ));
        }
        Ok(Pose::new(
            UnitQuaternion::from_quaternion(q),
            Vector3::new(a[0], a[1], a[2]),
        ))
    }

    /// As `[x, y, z, qw, qx, qy, qz]`.
    pub fn to_array7(&self) -> [f32; 7] {
        let q = self.rotation.quaternion();
        let t = self.translation;
        [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
    }

    /// From a row-major 4 × 4 homogeneous matrix. The upper-left 3 × 3 block must be a rotation
    /// within 1e-3 (calibration files carry rounding); it is projected onto the nearest rotation.
    pub fn from_matrix_row_major(m: &[f32; 16]) -> Result<Self> {
        if !m.iter().all(|v| v.is_finite()) {
            return Err(GeomError::param(
                "world_from_camera",
                "matrix has non-finite entries",
            ));
        }
        let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
        let orthogonality = (r.transpose() * r - Matrix3::identity()).abs().max();
        if orthogonality > 1e-3 || r.determinant() <= 0.0 {
            return Err(GeomError::param(
                "world_from_camera",
                format!(
                    "the 3x3 block is not a rotation (|RᵀR − I| = {orthogonality:.2e}, det = {:.4})",
                    r.determinant()
                ),
            ));
        }
        let bottom = [m[12], m[13], m[14], m[15]];
        if bottom
            .iter()
            .zip([0.0, 0.0, 0.0, 1.0])
            .any(|(a, b)| (a - b).abs() > 1e-6)
        {
            return Err(GeomError::param(
                "world_from_camera",
                format!("the last row must be 0 0 0 1, found {bottom:?}"),
            ));
        }
        let rotation = Rotation3::from_matrix_eps(&r, 1e-9, 100, Rotation3::identity());
        Ok(Pose::new(
            UnitQuaternion::from_rotation_matrix(&rotation),
            Vector3::new(m[3], m[7], m[11]),
        ))
    }

    /// As a row-major 4 × 4 homogeneous matrix.
    pub fn to_matrix_row_major(&self) -> [f32; 16] {
        let r = self.rotation.to_rotation_matrix();
        let r = r.matrix();
        let t = self.translation;
        [
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            t.x,
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            t.y,
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)],
            t.z,
            0.0,
            0.0,
            0.0,
            1.0,
        ]
    }

    /// A camera pose in the OpenCV convention (x right, y down, z forward) at `eye`, looking at
    /// `target`, with `up` (world) pointing up in the image. Returns `world_from_camera`.
    pub fn look_at(eye: Vector3<f32>, target: Vector3<f32>, up: Vector3<f32>) -> Result<Self> {
        let forward = (target - eye)
            .try_normalize(1e-9)
            .ok_or_else(|| GeomError::param("look_at", "eye and target coincide"))?;
        let right = forward.cross(&up).try_normalize(1e-9).ok_or_else(|| {
            GeomError::param("look_at", "up is parallel to the viewing direction")
        })?;
        let down = forward.cross(&right);
        let r = Matrix3::from_columns(&[right, down, forward]);
        Ok(Pose::new(
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
            eye,
        ))
    }

    /// The inverse transform (`b_from_a` for `a_from_b`).
    pub fn inverse(&self) -> Pose {
        let rotation = self.rotation.inverse();
        Pose::new(rotation, -(rotation * self.translation))
    }

    /// Composition: `a_from_b.then(b_from_c)` is `a_from_c`.
    pub fn compose(&self, b_from_c: &Pose) -> Pose {
        Pose::new(
            self.rotation * b_from_c.rotation,
            self.rotation * b_from_c.translation + self.translation,
        )
    }

    /// Maps a point in frame b to frame a.
    #[inline]
    pub fn transform_point(&self, p: &Vector3<f32>) -> Vector3<f32> {
        self.rotation * p + self.translation
    }

    /// Rotates a direction from frame b to frame a.
    #[inline]
    pub fn transform_vector(&self, v: &Vector3<f32>) -> Vector3<f32> {
        self.rotation * v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_and_array7_round_trip() {
        let pose = Pose::new(
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
            Vector3::new(0.1, -0.2, 0.35),
        );
        let back = Pose::from_matrix_row_major(&pose.to_matrix_row_major()).unwrap();
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-5);
        assert!((back.translation - pose.translation).norm() < 1e-6);
        let back = Pose::from_array7(&pose.to_array7()).unwrap();
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-6);
    }

    #[test]
    fn inverse_and_compose() {
        let a_from_b = Pose::from_rz(0.7, Vector3::new(1.0, 2.0, 3.0));
        let p = Vector3::new(0.3, -0.1, 0.2);
        let q = a_from_b
            .inverse()
            .transform_point(&a_from_b.transform_point(&p));
        assert!((q - p).norm() < 1e-6);
        let id = a_from_b.compose(&a_from_b.inverse());
        assert!(id.translation.norm() < 1e-6 && id.rotation.angle() < 1e-6);
    }

    #[test]
    fn rejects_non_rotation() {
        let mut m = Pose::identity().to_matrix_row_major();
        m[0] = 2.0;
        assert!(Pose::from_matrix_row_major(&m).is_err());
        assert!(Pose::from_array7(&[0.0; 7]).is_err());
    }

    #[test]
    fn look_at_follows_opencv_axes() {
        let world_from_camera =
            Pose::look_at(Vector3::new(0.0, -0.4, 0.3), Vector3::zeros(), Vector3::z()).unwrap();
        let camera_from_world = world_from_camera.inverse();
        let target = camera_from_world.transform_point(&Vector3::zeros());
        assert!(target.x.abs() < 1e-6 && target.y.abs() < 1e-6 && target.z > 0.0);
        // A point above the target appears higher in the image: smaller y.
        let above = camera_from_world.transform_point(&Vector3::new(0.0, 0.0, 0.05));
        assert!(above.y < 0.0);
    }
}
