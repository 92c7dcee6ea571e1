//! Grip actions and the finger motion they stand for.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use robocraft_geom::collider::finger_axis;
use robocraft_geom::{ColliderShape, Pose};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::scene::{FingerSpec, GripperSpec, Scene};

/// One grip (DESIGN.md): the fingers close about a centre to a minimum gap, then open.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grip {
    /// Grip centre x (midpoint of the fingers' axes), world, m.
    pub x: f32,
    /// Grip centre y, world, m.
    pub y: f32,
    /// Height of the fingertips above the table, m.
    pub z: f32,
    /// Rotation about world z, rad; at 0 the fingers close along world x.
    pub rz: f32,
    /// Smallest distance between the fingers' surfaces during the grip, m.
    pub d: f32,
    /// Tilt about the grip frame's x axis, rad (the 7-DoF task).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rx: f32,
    /// Tilt about the grip frame's y axis, rad (the 7-DoF task).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub ry: f32,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

/// The file format of a grip sequence: `{"grips": [...]}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripList {
    /// Grips in execution order.
    pub grips: Vec<Grip>,
}

impl GripList {
    /// Reads a grip file.
    pub fn load(path: &Path) -> Result<GripList> {
        let file_err = |reason: String| SimError::File {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| file_err(format!("not a grip list: {e}")))
    }
}

impl Grip {
    /// An upright grip (no tilt).
    pub fn new(x: f32, y: f32, z: f32, rz: f32, d: f32) -> Grip {
        Grip {
            x,
            y,
            z,
            rz,
            d,
            rx: 0.0,
            ry: 0.0,
        }
    }

    /// Rejects a grip the gripper cannot execute in `scene`; `index` names it in the message.
    pub fn validate(&self, index: usize, scene: &Scene) -> Result<()> {
        let err = |field: &'static str, reason: String| {
            Err(SimError::Grip {
                index,
                field,
                reason,
            })
        };
        let fields = [
            ("x", self.x),
            ("y", self.y),
            ("z", self.z),
            ("rz", self.rz),
            ("d", self.d),
            ("rx", self.rx),
            ("ry", self.ry),
        ];
        for (name, v) in fields {
            if !v.is_finite() {
                return err(name, format!("is {v}, not a finite number"));
            }
        }
        let opening = scene.gripper.opening;
        if self.d < 0.0 || self.d > opening {
            return err(
                "d",
                format!(
                    "= {} m must lie between 0 and the opening {opening} m",
                    self.d
                ),
            );
        }
        let (lo, hi) = scene.domain.interior();
        if self.x < lo[0] || self.x > hi[0] {
            return err(
                "x",
                format!(
                    "= {} m is outside the domain [{}, {}] m",
                    self.x, lo[0], hi[0]
                ),
            );
        }
        if self.y < lo[1] || self.y > hi[1] {
            return err(
                "y",
                format!(
                    "= {} m is outside the domain [{}, {}] m",
                    self.y, lo[1], hi[1]
                ),
            );
        }
        if self.z < 0.0 || self.z > hi[2] {
            return err(
                "z",
                format!("= {} m is outside [0, {}] m above the table", self.z, hi[2]),
            );
        }
        for (name, v) in [("rx", self.rx), ("ry", self.ry)] {
            if v.abs() > std::f32::consts::FRAC_PI_4 {
                return err(name, format!("= {v} rad tilts the fingers more than π/4"));
            }
        }
        // The open fingers must fit inside the walls.
        let traj = GripperTrajectory::new(self, scene);
        for (i, pose) in traj.finger_poses(opening).iter().enumerate() {
            let r = scene.fingers[i].radius;
            for end in finger_ends(pose, &scene.fingers[i]) {
                let outside = end.x - r < lo[0]
                    || end.x + r > hi[0]
                    || end.y - r < lo[1]
                    || end.y + r > hi[1];
                if outside {
                    return err(
                        "x",
                        format!(
                            "and y = ({}, {}) m put an open finger through the domain's walls",
                            self.x, self.y
                        ),
                    );
                }
            }
        }
        Ok(())
    }
}

/// The two ends of a finger's axis, world, m: the tip first.
fn finger_ends(world_from_finger: &Pose, spec: &FingerSpec) -> [Vector3<f32>; 2] {
    finger_axis(world_from_finger, spec.length)
}

/// The collision shape of a finger at a pose.
pub fn finger_shape(world_from_finger: &Pose, spec: &FingerSpec) -> ColliderShape {
    ColliderShape::finger(world_from_finger, spec.shape, spec.radius, spec.length)
}

/// What part of a grip a frame shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripPhase {
    /// Fingers open at the grip pose, before closing.
    Start,
    /// Closing.
    Close,
    /// Opening.
    Open,
}

/// The finger motion of one grip, as a function of frame index.
///
/// A finger's pose has its origin at the middle of its axis and its z axis along the axis,
/// pointing up (away from the tip). Frame 0 is the open gripper at the grip pose; frames
/// `1..=close_frames` close at constant speed until the surfaces are `d` apart; the next
/// `open_frames` open at the same speed.
#[derive(Clone, Debug, PartialEq)]
pub struct GripperTrajectory {
    /// The grip frame: origin at the fingertips' midpoint, x the closing axis, z the fingers'.
    pub world_from_grip: Pose,
    /// Surface gap at frame 0, m.
    pub opening: f32,
    /// Smallest surface gap, m.
    pub closed: f32,
    /// Frames while closing.
    pub close_frames: usize,
    /// Frames while opening.
    pub open_frames: usize,
    /// Frame interval, s.
    pub frame_dt: f32,
    /// Radii of the two fingers, m.
    pub radii: [f32; 2],
    /// Half lengths of the two fingers, m.
    pub half_lengths: [f32; 2],
}

impl GripperTrajectory {
    /// The motion of `grip` with `scene`'s gripper.
    pub fn new(grip: &Grip, scene: &Scene) -> GripperTrajectory {
        GripperTrajectory::with_gripper(grip, &scene.gripper, &scene.fingers)
    }

    /// The motion of `grip` for an explicit gripper and fingers.
    pub fn with_gripper(
        grip: &Grip,
        gripper: &GripperSpec,
        fingers: &[FingerSpec; 2],
    ) -> GripperTrajectory {
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), grip.rz)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), grip.ry)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), grip.rx);
        GripperTrajectory {
            world_from_grip: Pose::new(rotation, Vector3::new(grip.x, grip.y, grip.z)),
            opening: gripper.opening,
            closed: grip.d,
            close_frames: gripper.close_frames,
            open_frames: gripper.open_frames,
            frame_dt: gripper.frame_dt,
            radii: [fingers[0].radius, fingers[1].radius],
            half_lengths: [0.5 * fingers[0].length, 0.5 * fingers[1].length],
        }
    }

    /// Recorded frames after frame 0.
    pub fn frames(&self) -> usize {
        self.close_frames + self.open_frames
    }

    /// Speed of each finger along the closing axis, m/s.
    pub fn finger_speed(&self) -> f32 {
        0.5 * (self.opening - self.closed) / (self.close_frames as f32 * self.frame_dt)
    }

    /// Surface gap at time `t` s after frame 0.
    pub fn gap_at(&self, t: f32) -> f32 {
        let t_close = self.close_frames as f32 * self.frame_dt;
        let v = self.finger_speed();
        if t <= t_close {
            self.opening - 2.0 * v * t.max(0.0)
        } else {
            (self.closed + 2.0 * v * (t - t_close)).min(self.opening)
        }
    }

    /// Phase of frame `j`.
    pub fn phase(&self, j: usize) -> GripPhase {
        match j {
            0 => GripPhase::Start,
            j if j <= self.close_frames => GripPhase::Close,
            _ => GripPhase::Open,
        }
    }

    /// Poses of both fingers when their surfaces are `gap` apart.
    pub fn finger_poses(&self, gap: f32) -> [Pose; 2] {
        let offsets = [-(0.5 * gap + self.radii[0]), 0.5 * gap + self.radii[1]];
        [0, 1].map(|i| {
            let centre = Vector3::new(offsets[i], 0.0, self.half_lengths[i]);
            Pose::new(
                self.world_from_grip.rotation,
                self.world_from_grip.transform_point(&centre),
            )
        })
    }

    /// Finger poses at time `t` s after frame 0.
    pub fn poses_at(&self, t: f32) -> [Pose; 2] {
        self.finger_poses(self.gap_at(t))
    }

    /// World velocity of each finger at time `t` (the closing phase ends at its boundary).
    pub fn velocities_at(&self, t: f32) -> [[f32; 3]; 2] {
        let t_close = self.close_frames as f32 * self.frame_dt;
        let t_end = t_close + self.open_frames as f32 * self.frame_dt;
        let v = self.finger_speed();
        let inward = if t < t_close {
            v
        } else if t < t_end {
            -v
        } else {
            0.0
        };
        let axis = self.world_from_grip.transform_vector(&Vector3::x());
        [(axis * inward).into(), (axis * -inward).into()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingers_close_to_d_and_reopen() {
        let scene = Scene::default();
        let grip = Grip::new(0.01, -0.005, 0.002, 0.3, 0.02);
        grip.validate(0, &scene).unwrap();
        let t = GripperTrajectory::new(&grip, &scene);
        let dt = t.frame_dt;
        let gap = |poses: [Pose; 2]| (poses[1].translation - poses[0].translation).norm() - 0.02;
        assert!((gap(t.poses_at(0.0)) - 0.08).abs() < 1e-6);
        assert!((gap(t.poses_at(30.0 * dt)) - 0.02).abs() < 1e-6);
        // Ten opening frames at the closing speed reopen a third of the travel.
        assert!((gap(t.poses_at(40.0 * dt)) - 0.04).abs() < 1e-5);
        // The midpoint of the fingertips is the grip point.
        let [a, b] = t.poses_at(10.0 * dt);
        let mid = (a.translation + b.translation) * 0.5 - Vector3::new(0.0, 0.0, 0.04);
        assert!((mid - Vector3::new(0.01, -0.005, 0.002)).norm() < 1e-6);
        // The closing axis is rotated by rz.
        let axis = (b.translation - a.translation).normalize();
        assert!((axis - Vector3::new(0.3f32.cos(), 0.3f32.sin(), 0.0)).norm() < 1e-6);
        // Velocity integrates to the pose change.
        let v = t.velocities_at(5.0 * dt);
        let p0 = t.poses_at(5.0 * dt)[0].translation;
        let p1 = t.poses_at(6.0 * dt)[0].translation;
        assert!(((p1 - p0) / dt - Vector3::from(v[0])).norm() < 1e-3);
    }

    #[test]
    fn bad_grips_name_index_and_field() {
        let scene = Scene::default();
        let ok = Grip::new(0.0, 0.0, 0.002, 0.0, 0.02);
        let cases = [
            (Grip { d: f32::NAN, ..ok }, "grip 3: d is NaN"),
            (Grip { d: -0.01, ..ok }, "grip 3: d = -0.01"),
            (Grip { d: 0.09, ..ok }, "grip 3: d = 0.09"),
            (Grip { x: 0.5, ..ok }, "grip 3: x = 0.5"),
            (Grip { z: -0.01, ..ok }, "grip 3: z = -0.01"),
            (Grip { x: 0.1, ..ok }, "grip 3: x and y"),
        ];
        for (g, want) in cases {
            let msg = g.validate(3, &scene).unwrap_err().to_string();
            assert!(msg.starts_with(want), "{msg}");
        }
    }
}
