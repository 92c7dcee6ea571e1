//! Geometry core of robocraft: point clouds and their files, poses and cameras, signed distance
//! primitives, cloud-to-cloud metrics (Chamfer, exact EMD, Hausdorff) and the point-cloud
//! operations perception and the dynamics model are built on.
//!
//! Units are SI (metres); frames follow DESIGN.md (world z up, OpenCV cameras).
#![warn(missing_docs)]

pub mod camera;
pub mod collider;
pub mod cpu;
pub mod error;
pub mod io;
pub mod lap;
pub mod metrics;
pub mod ops;
pub mod points;
pub mod pose;
pub mod sdf;
pub mod spatial;

/// The object's particle count of the paper (perceived, tracked, modelled and targeted alike).
pub const PARTICLES: usize = 300;

pub use camera::{BackProjection, Camera, Intrinsics, Projection};
pub use collider::{ColliderShape, FingerShape};
pub use error::{GeomError, Result};
pub use metrics::{chamfer, emd, hausdorff, Emd, EmdWorkspace, Scores};
pub use points::Points;
pub use pose::Pose;
pub use sdf::{Capsule, Cuboid, Cylinder, Plane, Sdf};
pub use spatial::KdTree;
