//! `robocraft-dynamics`: the learned dynamics of RoboCraft's "simulate" stage.
//!
//! Object particles and tool particles on the fingers form a graph, rebuilt at every step from
//! the positions; a DPI-Net style network predicts each object particle's motion. It trains on
//! unordered particle sets (perceived ones, as the paper does) with Chamfer and exact EMD losses
//! through the matched pairs, and rolls out differentiably for planning.
//!
//! - [`config`]: [`GnnConfig`], [`TrainConfig`] and the model folder's [`ModelConfig`].
//! - [`tools`]: tool particles, placed on recorded finger poses or, differentiably, on a grip.
//! - [`graph`]: relations by radius.
//! - [`model`]: the network and [`DynamicsModel::rollout`].
//! - [`direct`]: the same network's forward and backward on host buffers, for fast training.
//! - [`engine`]: which of the two runs forward rollouts, chosen once per set of weights.
//! - [`loss`]: CD, EMD and HD as differentiable losses.
//! - [`resim`]: the simulator rebuilt before each grip from a state, the physics reference.
//! - [`frame`]: a grip's own frame, where a grip-frame model predicts.
//! - [`field`]: a grip-level displacement field, the planner's cheap screen of candidate grips.
//! - [`data`], [`train`](mod@train), [`eval`], [`store`]: samples, training, evaluation, model folders.
#![warn(missing_docs)]

pub mod config;
pub mod data;
pub mod direct;
pub mod engine;
pub mod error;
pub mod eval;
pub mod field;
pub mod frame;
pub mod graph;
pub mod loss;
pub mod model;
pub mod resim;
pub mod store;
pub mod tools;
pub mod train;

pub use config::{GnnConfig, LossKind, ModelConfig, Normalization, Source, TrainConfig};
pub use data::DynamicsData;
pub use engine::Engine;
pub use error::{DynamicsError, Result};
pub use eval::{evaluate, evaluate_ensemble, evaluate_predictions, EvalReport, GripScore};
pub use field::{FieldGrid, GripField};
pub use frame::GripFrame;
pub use model::{from_points, to_points, DynamicsModel, Gnn};
pub use resim::{Rebuilt, Reseed, Resimulator};
pub use store::{load_model, save_model};
pub use tools::{every_time_step, grip_tool_trajectory, ToolPoints};
pub use train::{train, TrainEvent, TrainRun, TrainState};

/// Re-exported so callers build tensors for [`DynamicsModel`] without naming burn themselves.
pub use burn;
