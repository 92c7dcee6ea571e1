//! `robocraft-planner`: RoboCraft's "shape" stage.
//!
//! Grips `{x, y, z, rz, d}` are searched within bounds set by the object ([`ActionSpace`]); a
//! plan's cost is 0.9·EMD + 0.1·CD between the particles it is predicted to leave and the target
//! ([`objective`]). The planners ([`PlannerConfig`] behind the [`Planner`] trait) spend a budget
//! of rollouts; [`Mpc`] executes the first grip of each plan in the simulator, observes the
//! result through the cameras and perception, and plans again.
#![warn(missing_docs)]

pub mod action;
pub mod benchmark;
pub mod environment;
pub mod error;
pub mod mpc;
pub mod objective;
pub mod planners;

pub use action::{grip_of, ActionSpace, Bounds, GripParams, Plan, Walls};
pub use environment::Environment;
pub use error::{PlannerError, Result};
pub use mpc::{Mpc, MpcConfig, MpcResult, MpcStep, PlanWith, Scores, Verified};
pub use objective::{
    shape_cost, Combine, CostWeights, EnsembleObjective, ModelObjective, Objective, PlanningModel,
    SimObjective,
};
pub use planners::{PlanOutcome, Planner, PlannerConfig, PlannerKind, TracePoint};
