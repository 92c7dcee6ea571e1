//! `RIG.json`: what a recording's topics are, where each camera and the robot stand in the
//! table frame, the fingers' geometry and the robot's workspace.

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use robocraft_geom::{FingerShape, Pose};
use serde::{Deserialize, Serialize};

use crate::error::{Result, RigError};

/// A rig (`RIG.json`). Poses are `[x, y, z, qw, qx, qy, qz]` or a row-major 4 × 4 matrix, m;
/// the table frame is the world frame of DESIGN.md (z up, the table top at z = 0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// The cameras, each a depth and a colour stream aligned to one intrinsic calibration.
    pub cameras: Vec<RigCamera>,
    /// Where the gripper's pose and opening are published.
    pub gripper: GripperTopics,
    /// The robot base in the table frame (the lab's calibration).
    pub table_from_base: PoseSpec,
    /// The grip frame (the fingertips' midpoint; x the closing axis, z up along the fingers)
    /// in the end-effector frame whose poses are recorded and commanded.
    pub ee_from_grip: PoseSpec,
    /// The fingers.
    pub fingers: FingerGeometry,
    /// The surface gap of the open gripper, m.
    pub opening: f32,
    /// Where the end effector may go, robot base frame; plans outside it are refused.
    pub workspace: Workspace,
    /// Messages further apart than this are not one frame set, s.
    #[serde(default = "default_tolerance")]
    pub tolerance_s: f64,
    /// A grip is under way while the gap is this far below the open gap, m.
    #[serde(default = "default_grip_threshold")]
    pub grip_threshold: f32,
    /// Height of a plan's approach and retreat above the grip, m.
    #[serde(default = "default_approach")]
    pub approach: f64,
    /// End-effector speed between a plan's waypoints, m/s.
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// Rate at which the gap closes and opens, m/s.
    #[serde(default = "default_gap_speed")]
    pub gap_speed: f64,
}

fn default_tolerance() -> f64 {
    0.02
}
fn default_grip_threshold() -> f32 {
    0.0005
}
fn default_approach() -> f64 {
    0.05
}
fn default_speed() -> f64 {
    0.05
}
fn default_gap_speed() -> f64 {
    0.02
}

/// One camera of the rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigCamera {
    /// Name in the frame sets (`<name>_depth.png`).
    pub name: String,
    /// `sensor_msgs/Image` depth aligned to the colour image (`16UC1`).
    #[serde(default)]
    pub depth_topic: String,
    /// `sensor_msgs/Image` colour (`rgb8` or `bgr8`).
    #[serde(default)]
    pub color_topic: String,
    /// Instead of the two images: a coloured `sensor_msgs/PointCloud2` in the camera's optical
    /// frame (fields `x`, `y`, `z` and `rgb`), as RealSense's point-cloud filter publishes it;
    /// its points are projected through `info_topic`'s intrinsics into the frame set's images.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points_topic: Option<String>,
    /// `sensor_msgs/CameraInfo` of the aligned images.
    pub info_topic: String,
    /// The camera's optical frame (x right, y down, z forward) in the table frame.
    pub table_from_camera: PoseSpec,
    /// Depth units per metre (1000: millimetres, as RealSense publishes).
    #[serde(default = "default_depth_scale")]
    pub depth_scale: f32,
}

fn default_depth_scale() -> f32 {
    1000.0
}

impl RigCamera {
    /// The camera's image streams: `(0, depth)` and `(1, colour)`, or `(0, points)`.
    pub fn streams(&self) -> Vec<(usize, &str)> {
        match &self.points_topic {
            Some(p) => vec![(0, p.as_str())],
            None => vec![
                (0, self.depth_topic.as_str()),
                (1, self.color_topic.as_str()),
            ],
        }
    }
}

/// The gripper's topics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperTopics {
    /// The end effector's pose in the robot base frame: `geometry_msgs/PoseStamped`, or
    /// `tf2_msgs/TFMessage` (see `tf_child_frame`).
    pub pose_topic: String,
    /// With a TF topic, the end effector's frame (the transform from the base to it is used).
    #[serde(default)]
    pub tf_child_frame: Option<String>,
    /// The opening: `sensor_msgs/JointState` (the gap is the sum of `opening_joints`) or
    /// `std_msgs/Float64` (the gap itself), m.
    pub opening_topic: String,
    /// With a joint-state topic, the finger joints whose positions add up to the gap.
    #[serde(default)]
    pub opening_joints: Vec<String>,
}

/// The fingers' tips, as the simulator's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerGeometry {
    /// Tip geometry.
    pub shape: FingerShape,
    /// Radius, m.
    pub radius: f32,
    /// Length, m.
    pub length: f32,
}

/// An axis-aligned box, m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Workspace {
    /// Whether `p` lies inside.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// A pose as a calibration gives it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PoseSpec {
    /// `[x, y, z, qw, qx, qy, qz]`.
    Quaternion([f64; 7]),
    /// A row-major homogeneous 4 × 4 matrix whose rotation block is a rotation within 1e-3.
    Matrix([f64; 16]),
}

impl PoseSpec {
    /// As the geometry core's `f32` pose, refused naming `field` when it is not a rigid
    /// transform.
    pub fn pose(&self, field: &str) -> Result<Pose> {
        match self {
            PoseSpec::Quaternion(a) => {
                isometry(field, a)?;
                let a = a.map(|v| v as f32);
                let q = Quaternion::new(a[3], a[4], a[5], a[6]);
                // A quaternion already unit to f32 precision is taken as it is, so that a pose
                // written from a `Pose` reads back as that pose bit for bit.
                Ok(if (q.norm() - 1.0).abs() <= 1e-6 {
                    Pose::new(
                        UnitQuaternion::new_unchecked(q),
                        Vector3::new(a[0], a[1], a[2]),
                    )
                } else {
                    Pose::from_array7(&a)?
                })
            }
            PoseSpec::Matrix(m) => Pose::from_matrix_row_major(&m.map(|v| v as f32))
                .map_err(|e| RigError::config(field, format!("not a rotation: {e}"))),
        }
    }

    /// As an isometry.
    pub fn isometry(&self, field: &str) -> Result<Isometry3<f64>> {
        match self {
            PoseSpec::Quaternion(a) => isometry(field, a),
            PoseSpec::Matrix(_) => Ok(from_pose(&self.pose(field)?)),
        }
    }
}

/// A pose `[x, y, z, qw, qx, qy, qz]` as an isometry, refused naming `field` when the
/// quaternion is not a rotation (its norm more than 1e-3 from 1) or a value is not finite.
pub fn isometry(field: &str, a: &[f64; 7]) -> Result<Isometry3<f64>> {
    if !a.iter().all(|v| v.is_finite()) {
        return Err(RigError::config(field, format!("{a:?} is not finite")));
    }
    let q = Quaternion::new(a[3], a[4], a[5], a[6]);
    if (q.norm() - 1.0).abs() > 1e-3 {
        return Err(RigError::config(
            field,
            format!(
                "quaternion {:?} has norm {:.4}: not a rotation",
                &a[3..],
                q.norm()
            ),
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(a[0], a[1], a[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// An isometry as `[x, y, z, qw, qx, qy, qz]`.
pub fn pose_array(p: &Isometry3<f64>) -> [f64; 7] {
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
}

/// An isometry as the geometry core's `f32` pose.
pub fn to_pose(p: &Isometry3<f64>) -> Pose {
    let a = pose_array(p).map(|v| v as f32);
    Pose::from_array7(&a).expect("a unit quaternion")
}

/// A geometry-core pose as an isometry.
pub fn from_pose(p: &Pose) -> Isometry3<f64> {
    let a = p.to_array7().map(|v| v as f64);
    Isometry3::from_parts(
        Translation3::new(a[0], a[1], a[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(a[3], a[4], a[5], a[6])),
    )
}

/// A rig's poses, checked and as isometries.
#[derive(Clone, Debug)]
pub struct Rig {
    /// The configuration as read.
    pub config: RigConfig,
    /// Each camera's optical frame in the table frame.
    pub table_from_camera: Vec<Pose>,
    /// The robot base in the table frame.
    pub table_from_base: Isometry3<f64>,
    /// The grip frame in the end-effector frame.
    pub ee_from_grip: Isometry3<f64>,
}

impl Rig {
    /// Checks `config`: at least one camera, distinct names, rotations, positive sizes.
    pub fn new(config: RigConfig) -> Result<Rig> {
        if config.cameras.is_empty() {
            return Err(RigError::config("cameras", "lists no camera"));
        }
        for (i, c) in config.cameras.iter().enumerate() {
            if config.cameras[..i].iter().any(|o| o.name == c.name) {
                return Err(RigError::config(
                    &format!("cameras[{i}].name"),
                    format!("`{}` names two cameras", c.name),
                ));
            }
            if c.name.is_empty() || c.name.contains(['/', '\\']) {
                return Err(RigError::config(
                    &format!("cameras[{i}].name"),
                    format!("`{}` cannot name image files", c.name),
                ));
            }
            let images = !c.depth_topic.is_empty() && !c.color_topic.is_empty();
            let none = c.depth_topic.is_empty() && c.color_topic.is_empty();
            if !(c.points_topic.is_some() && none || c.points_topic.is_none() && images) {
                return Err(RigError::config(
                    &format!("cameras[{i}]"),
                    "needs depth_topic and color_topic, or points_topic alone",
                ));
            }
            if !(c.depth_scale.is_finite() && c.depth_scale > 0.0) {
                return Err(RigError::config(
                    &format!("cameras[{i}].depth_scale"),
                    format!("{} must be positive", c.depth_scale),
                ));
            }
        }
        let positive = [
            ("fingers.radius", config.fingers.radius as f64),
            ("fingers.length", config.fingers.length as f64),
            ("opening", config.opening as f64),
            ("tolerance_s", config.tolerance_s),
            ("grip_threshold", config.grip_threshold as f64),
            ("speed", config.speed),
            ("gap_speed", config.gap_speed),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(RigError::config(field, format!("{v} must be positive")));
            }
        }
        if !(config.approach.is_finite() && config.approach >= 0.0) {
            return Err(RigError::config(
                "approach",
                format!("{} must not be negative", config.approach),
            ));
        }
        let w = &config.workspace;
        if !(0..3).all(|i| w.min[i].is_finite() && w.max[i].is_finite() && w.min[i] < w.max[i]) {
            return Err(RigError::config(
                "workspace",
                format!("min {:?} must lie below max {:?}", w.min, w.max),
            ));
        }
        let table_from_camera = config
            .cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                c.table_from_camera
                    .pose(&format!("cameras[{i}].table_from_camera"))
            })
            .collect::<Result<_>>()?;
        Ok(Rig {
            table_from_base: config.table_from_base.isometry("table_from_base")?,
            ee_from_grip: config.ee_from_grip.isometry("ee_from_grip")?,
            table_from_camera,
            config,
        })
    }

    /// Reads and checks `RIG.json`.
    pub fn read(path: &Path) -> Result<Rig> {
        let text =
            std::fs::read_to_string(path).map_err(|e| RigError::file(path, e.to_string()))?;
        let config: RigConfig = serde_json::from_str(&text)
            .map_err(|e| RigError::file(path, format!("not a rig: {e}")))?;
        Rig::new(config).map_err(|e| RigError::file(path, e.to_string()))
    }

    /// The finger joints a `JointState` of the opening names: the rig's `opening_joints`, or
    /// two generic ones where it names none.
    pub fn finger_joints(&self) -> Vec<String> {
        let named = &self.config.gripper.opening_joints;
        if named.is_empty() {
            vec!["finger_joint1".into(), "finger_joint2".into()]
        } else {
            named.clone()
        }
    }

    /// The poses of both fingers, table frame, when the grip frame is at `table_from_grip`
    /// and the surfaces are `gap` apart: as the simulator places them.
    pub fn finger_poses(&self, table_from_grip: &Isometry3<f64>, gap: f64) -> [Isometry3<f64>; 2] {
        let f = &self.config.fingers;
        let (r, half) = (f.radius as f64, 0.5 * f.length as f64);
        [-1.0, 1.0].map(|side| {
            let centre = Vector3::new(side * (0.5 * gap + r), 0.0, half);
            Isometry3::from_parts(
                Translation3::from(table_from_grip.transform_point(&centre.into()).coords),
                table_from_grip.rotation,
            )
        })
    }
}
