//! A finger's collision shape: what the simulator pushes material with, the renderer draws and
//! perception carves out of the object.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::pose::Pose;
use crate::sdf::{Capsule, Cylinder, Sdf};

/// The geometry of a finger's tip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FingerShape {
    /// Flat-ended cylinder (a parallel gripper's finger pad).
    Cylinder,
    /// Round-ended capsule (PlasticineLab's primitive); `length` is its axis segment.
    Capsule,
}

/// The shape of a collider, world frame.
#[derive(Clone, Copy, Debug)]
pub enum ColliderShape {
    /// Round-ended finger.
    Capsule(Capsule),
    /// Flat-ended finger.
    Cylinder(Cylinder),
}

impl ColliderShape {
    /// A finger of `shape`, `radius` and `length` (m) at `world_from_finger`: the pose's origin
    /// is the axis midpoint and its z axis runs along the finger. A capsule's segment is lifted
    /// by its radius so that its lowest point is the fingertip, as a cylinder's is.
    pub fn finger(
        world_from_finger: &Pose,
        shape: FingerShape,
        radius: f32,
        length: f32,
    ) -> ColliderShape {
        let [a, b] = finger_axis(world_from_finger, length);
        match shape {
            FingerShape::Cylinder => ColliderShape::Cylinder(Cylinder { a, b, radius }),
            FingerShape::Capsule => {
                let up = (b - a).normalize() * radius;
                ColliderShape::Capsule(Capsule {
                    a: a + up,
                    b: b + up,
                    radius,
                })
            }
        }
    }

    /// Signed distance, m, and its gradient (the outward normal).
    #[inline(always)]
    pub fn distance_and_gradient(&self, p: &Vector3<f32>) -> (f32, Vector3<f32>) {
        match self {
            ColliderShape::Capsule(c) => c.distance_and_gradient(p),
            ColliderShape::Cylinder(c) => c.distance_and_gradient(p),
        }
    }

    /// The shape's axis-aligned bounds grown by `grow`, m.
    pub fn bounds(&self, grow: f32) -> ([f32; 3], [f32; 3]) {
        // A cylinder lies inside the capsule of its axis and radius.
        let (a, b, r) = match self {
            ColliderShape::Capsule(c) => (c.a, c.b, c.radius),
            ColliderShape::Cylinder(c) => (c.a, c.b, c.radius),
        };
        let grow = r + grow;
        (
            [0, 1, 2].map(|i| a[i].min(b[i]) - grow),
            [0, 1, 2].map(|i| a[i].max(b[i]) + grow),
        )
    }

    /// Signed distance, m.
    pub fn distance(&self, p: &[f32; 3]) -> f32 {
        let p = Vector3::from(*p);
        match self {
            ColliderShape::Capsule(c) => c.distance(&p),
            ColliderShape::Cylinder(c) => c.distance(&p),
        }
    }
}

/// The two ends of a finger's axis of `length` (m) at `world_from_finger`, world frame.
pub fn finger_axis(world_from_finger: &Pose, length: f32) -> [Vector3<f32>; 2] {
    let half = 0.5 * length;
    [
        world_from_finger.transform_point(&Vector3::new(0.0, 0.0, -half)),
        world_from_finger.transform_point(&Vector3::new(0.0, 0.0, half)),
    ]
}
