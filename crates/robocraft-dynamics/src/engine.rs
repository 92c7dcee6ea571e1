//! Which code runs a model's rollouts without gradients: the hand-written host path
//! ([`DirectModel`]) where it covers the network, burn's otherwise. Chosen once per set of
//! weights; both predict the same states.

use burn::prelude::*;

use crate::direct::{host_points, supports, DirectModel};
use crate::model::DynamicsModel;

/// The engine of forward rollouts.
#[derive(Clone, Debug)]
pub enum Engine {
    /// The host path, with the weights copied to host buffers.
    Host(Box<DirectModel>),
    /// burn's tensors (networks the host path does not cover, or for comparison).
    Burn,
}

impl Engine {
    /// The fastest engine for `model`'s network, with its current weights.
    pub fn for_model(model: &DynamicsModel) -> Engine {
        if supports(&model.config) {
            Engine::Host(Box::new(DirectModel::from_model(model)))
        } else {
            Engine::Burn
        }
    }

    /// The host path's model, where this engine is it.
    pub fn host(&self) -> Option<&DirectModel> {
        match self {
            Engine::Host(d) => Some(d),
            Engine::Burn => None,
        }
    }

    /// `model`'s rollout of `past` `[B, n_his, N, 3]` with `tool` `[B, n_his + steps, M, 3]`:
    /// the states `[B, N, 3]` after each of `steps` steps, without gradients. `model` must be the
    /// one this engine was made for.
    pub fn rollout(
        &self,
        model: &DynamicsModel,
        past: &Tensor<4>,
        tool: &Tensor<4>,
        steps: usize,
    ) -> Vec<Tensor<3>> {
        match self {
            Engine::Host(d) => d.rollout_tensors(past, tool, steps),
            Engine::Burn => model.rollout(past.clone(), tool.clone(), steps).0,
        }
    }

    /// The same as host points: `steps` sets of `B·N` points.
    pub fn rollout_points(
        &self,
        model: &DynamicsModel,
        past: &Tensor<4>,
        tool: &Tensor<4>,
        steps: usize,
    ) -> Vec<Vec<[f32; 3]>> {
        match self {
            Engine::Host(d) => {
                let b = past.dims()[0];
                d.predict(b, &host_points(past), &host_points(tool), steps)
            }
            Engine::Burn => self
                .rollout(model, past, tool, steps)
                .iter()
                .map(crate::model::to_points)
                .collect(),
        }
    }
}
