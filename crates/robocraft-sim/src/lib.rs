//! MLS-MPM simulation of elasto-plastic plasticine handled by a two-finger gripper.
//!
//! [`Scene`] describes the world (domain, material, object, fingers, gripper timing),
//! [`Simulator`] fills the object with particles and executes [`Grip`]s, reporting recorded
//! frames; [`solver::Mpm`] is the solver underneath.
#![warn(missing_docs)]
// Index loops over 3×3 matrices and lanes read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

pub mod error;
pub mod grip;
pub mod lanes;
pub mod objects;
pub mod params;
pub mod scene;
pub mod simulator;
pub mod solver;
pub mod svd;

pub use error::{Result, SimError};
pub use grip::{Grip, GripList, GripPhase, GripperTrajectory};
pub use params::MpmParams;
pub use scene::{FingerShape, FingerSpec, GripperSpec, ObjectShape, ObjectSpec, Scene};
pub use simulator::{Event, FrameInfo, Simulator};
pub use solver::{Collider, ColliderShape, GridSpec, Mpm, TableContact};
