//! What a planner minimises: the shape cost of a plan's predicted result.
//!
//! [`ModelObjective`] predicts with the learned dynamics, batched and differentiable to the grip
//! parameters; [`SimObjective`] runs the MPM simulator itself (the expensive sim-in-the-loop
//! baseline, no gradients).

use burn::module::Module;
use burn::prelude::*;
use rayon::prelude::*;
use robocraft_dynamics::burn;
use robocraft_dynamics::direct::{DirectModel, Taping};
use robocraft_dynamics::loss::set_losses;
use robocraft_dynamics::{
    every_time_step, from_points, grip_tool_trajectory, to_points, DynamicsModel, Engine,
    GripField, ModelConfig, ToolPoints,
};
use robocraft_geom::{chamfer, EmdWorkspace};
use robocraft_sim::{FingerSpec, GripperSpec};
use serde::{Deserialize, Serialize};

use crate::action::Plan;
use crate::error::{PlannerError, Result};

mod ensemble;
mod sim;
pub use ensemble::{Combine, EnsembleObjective};
pub use sim::SimObjective;

/// Weights of the shape cost (the paper's: 0.9·EMD + 0.1·CD).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostWeights {
    /// Weight of the Earth Mover's distance.
    pub emd: f64,
    /// Weight of the Chamfer distance.
    pub cd: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights { emd: 0.9, cd: 0.1 }
    }
}

impl CostWeights {
    /// Refuses weights that are negative, not finite, or both zero.
    pub fn validate(&self) -> Result<()> {
        for (name, w) in [("emd", self.emd), ("cd", self.cd)] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(PlannerError::Config(format!(
                    "cost weight {name} = {w} must be finite and not negative"
                )));
            }
        }
        if self.emd == 0.0 && self.cd == 0.0 {
            return Err(PlannerError::Config(
                "cost weights emd and cd are both 0: the planner would have nothing to lower"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// The cost of particles `points` against `target` (equal counts), m.
pub fn shape_cost(
    points: &[[f32; 3]],
    target: &[[f32; 3]],
    weights: CostWeights,
    work: &mut EmdWorkspace,
) -> Result<f64> {
    let emd = if weights.emd != 0.0 {
        work.emd(points, target)?.distance
    } else {
        0.0
    };
    let cd = if weights.cd != 0.0 {
        chamfer(points, target)?
    } else {
        0.0
    };
    Ok(weights.emd * emd + weights.cd * cd)
}

/// A plan's cost, evaluated in batches. Spending is counted in rollouts: a forward evaluation of
/// one plan is 1, one with gradients [`Objective::gradient_cost`].
pub trait Objective {
    /// Grips per plan.
    fn horizon(&self) -> usize;
    /// Costs of `plans`, m.
    fn costs(&mut self, plans: &[Plan]) -> Result<Vec<f64>>;
    /// Costs and their gradients with respect to every grip parameter (m per unit of the
    /// parameter), or `None` where the objective has no gradients.
    fn costs_and_gradients(&mut self, plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>>;
    /// What one gradient evaluation counts as, in rollouts.
    fn gradient_cost(&self) -> f64;
    /// Rollouts spent so far.
    fn spent(&self) -> f64;
    /// The particles `plan` is predicted to leave.
    fn predict(&mut self, plan: &Plan) -> Result<Vec<[f32; 3]>>;
    /// Cheap, coarse costs of `plans` for ranking candidates before [`Objective::costs`] scores
    /// the best of them, or `None` where the objective has no such screen. Not counted in
    /// [`Objective::spent`].
    fn screen(&mut self, _plans: &[Plan]) -> Result<Option<Vec<f64>>> {
        Ok(None)
    }
}

/// The cost of each plan by the grip field: every grip of the plan moves the particles of `start`
/// by the field's whole-grip motion, and the end state is scored against `target`.
pub(crate) fn field_costs(
    field: &GripField,
    start: &[[f32; 3]],
    target: &[[f32; 3]],
    weights: CostWeights,
    plans: &[Plan],
) -> Result<Vec<f64>> {
    plans
        .par_iter()
        .map_init(EmdWorkspace::new, |work, plan| {
            let mut state = start.to_vec();
            for grip in plan {
                state = field.apply(grip, &state);
            }
            shape_cost(&state, target, weights, work)
        })
        .collect()
}

/// A dynamics model ready to plan with: its weights on an autodiff device (frozen: only the grip
/// parameters get gradients) and without gradient tracking, and the tool particles.
#[derive(Clone, Debug)]
pub struct PlanningModel {
    /// The model on an autodiff device.
    pub autodiff: DynamicsModel,
    /// The same weights without gradient tracking.
    pub plain: DynamicsModel,
    /// What runs the rollouts without burn's autodiff: the host path where it covers the
    /// network (forward rollouts and the plan gradients), burn's otherwise.
    engine: Engine,
    /// The tool particles of the fingers it was trained with.
    pub tools: ToolPoints,
    /// Those fingers.
    pub fingers: [FingerSpec; 2],
    /// The gripper timing the grips are executed with.
    pub gripper: GripperSpec,
    /// The grip field that screens candidate plans, where the model folder has one.
    field: Option<GripField>,
}

impl PlanningModel {
    /// Prepares `model` (on an autodiff device) to plan grips executed with `gripper`. A model
    /// whose `time_step` does not divide a grip's frames cannot roll a grip out.
    pub fn new(
        model: DynamicsModel,
        config: &ModelConfig,
        gripper: GripperSpec,
    ) -> Result<PlanningModel> {
        let frames = gripper.close_frames + gripper.open_frames;
        let step = model.config.time_step.max(1);
        if frames % step != 0 {
            return Err(PlannerError::Config(format!(
                "the model steps {step} frames at a time, which does not divide a grip's {frames} \
                 frames ({} closing + {} opening)",
                gripper.close_frames, gripper.open_frames
            )));
        }
        let mut autodiff = model;
        autodiff.gnn = autodiff.gnn.no_grad();
        let plain = autodiff.valid();
        Ok(PlanningModel {
            engine: Engine::for_model(&plain),
            tools: ToolPoints::new(&autodiff.config, &config.fingers),
            fingers: config.fingers.clone(),
            gripper,
            autodiff,
            plain,
            field: None,
        })
    }

    /// The same model with `field` (or none) to screen candidate plans by.
    pub fn with_field(mut self, field: Option<GripField>) -> PlanningModel {
        self.field = field;
        self
    }

    /// The grip field candidate plans are screened by, if any.
    pub fn field(&self) -> Option<&GripField> {
        self.field.as_ref()
    }

    /// The engine its rollouts run on.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The same model with every rollout and gradient through burn (the reference the host
    /// path is checked and timed against).
    pub fn through_burn(mut self) -> PlanningModel {
        self.engine = Engine::Burn;
        self
    }

    /// The tool particles of grip `h` of each plan in `params` `[B, 5·H]`, preceded by the
    /// still open gripper over the history: `[B, n_his + steps, M, 3]`, as a rollout takes them.
    /// `model` is [`autodiff`](Self::autodiff) or [`plain`](Self::plain), whose device `params`
    /// is on.
    pub fn grip_tool(&self, model: &DynamicsModel, params: &Tensor<2>, h: usize) -> Tensor<4> {
        let [b, _] = params.dims();
        let p = params.clone().slice([0..b, 5 * h..5 * h + 5]);
        let traj = grip_tool_trajectory(p, &self.tools, &self.gripper, &self.fingers);
        let traj = every_time_step(traj, model.config.time_step);
        let m = traj.dims()[2];
        let first = traj.clone().slice([0..b, 0..1, 0..m, 0..3]);
        let mut parts = vec![first; model.config.n_his - 1];
        parts.push(traj);
        Tensor::cat(parts, 1)
    }

    /// The predicted particles after each plan's grips: `params` `[B, 5·H]` on `model`'s device,
    /// `start` the particles now. Returns `[B, N, 3]`; `tracked` when they must carry gradients
    /// to `params` (through burn's autodiff).
    fn final_states(
        &self,
        model: &DynamicsModel,
        tracked: bool,
        start: &[[f32; 3]],
        params: Tensor<2>,
        horizon: usize,
    ) -> Tensor<3> {
        let device = params.device();
        let [b, _] = params.dims();
        let his = model.config.n_his;
        let sets: Vec<&[[f32; 3]]> = vec![start; b];
        let mut state = from_points(&sets, &device);
        for h in 0..horizon {
            let tool = self.grip_tool(model, &params, h);
            let steps = tool.dims()[1] - his;
            let past = Tensor::stack::<4>(vec![state.clone(); his], 1);
            let mut predictions = if tracked {
                model.rollout(past, tool, steps).0
            } else {
                self.engine.rollout(model, &past, &tool, steps)
            };
            state = predictions.pop().expect("a grip has frames");
        }
        state
    }
}

/// The learned model's prediction of a plan, scored against the target.
pub struct ModelObjective<'a> {
    model: &'a PlanningModel,
    start: Vec<[f32; 3]>,
    target: Vec<[f32; 3]>,
    horizon: usize,
    weights: CostWeights,
    /// Plans per forward batch. A batch predicts what its plans predict alone, to the bit; 64
    /// amortises the per-step work over more graphs than 16 (`cargo bench -p robocraft-planner
    /// --bench planning -- forward`).
    pub batch: usize,
    /// Plans per gradient batch (each holds the whole rollout's activations).
    pub gradient_batch: usize,
    /// What a gradient evaluation counts as, in rollouts.
    pub gradient_rollouts: f64,
    spent: f64,
}

/// What a rollout with gradients costs, in forward rollouts of the same plan, by engine
/// (`cargo bench -p robocraft-planner --bench planning`, gradient batch 4 against forward
/// batches 4–16, one and two grips): 2.0–2.6 on the host path, 4.0–4.7 through burn.
fn gradient_rollouts(model: &PlanningModel) -> f64 {
    if model.engine().host().is_some() {
        2.5
    } else {
        4.0
    }
}

impl<'a> ModelObjective<'a> {
    /// Plans of `horizon` grips from `start` toward `target` (equal particle counts).
    pub fn new(
        model: &'a PlanningModel,
        start: &[[f32; 3]],
        target: &[[f32; 3]],
        horizon: usize,
        weights: CostWeights,
    ) -> Result<ModelObjective<'a>> {
        if start.len() != target.len() {
            return Err(PlannerError::Config(format!(
                "the object has {} particles and the target {}; the EMD cost needs equal counts",
                start.len(),
                target.len()
            )));
        }
        if horizon == 0 {
            return Err(PlannerError::Config(
                "the horizon must be at least 1 grip".into(),
            ));
        }
        Ok(ModelObjective {
            model,
            start: start.to_vec(),
            target: target.to_vec(),
            horizon,
            weights,
            batch: 64,
            gradient_batch: 4,
            gradient_rollouts: gradient_rollouts(model),
            spent: 0.0,
        })
    }

    fn params(&self, plans: &[Plan], device: &Device) -> Result<Tensor<2>> {
        let mut flat: Vec<f32> = Vec::with_capacity(plans.len() * 5 * self.horizon);
        for plan in plans {
            if plan.len() != self.horizon {
                return Err(PlannerError::Config(format!(
                    "a plan of {} grips for a horizon of {}",
                    plan.len(),
                    self.horizon
                )));
            }
            flat.extend(plan.iter().flatten());
        }
        Ok(Tensor::<1>::from_floats(flat.as_slice(), device)
            .reshape([plans.len(), 5 * self.horizon]))
    }

    /// The summed costs of `states` `[B, N, 3]` as a differentiable scalar: the batch mean times
    /// its size, so that each plan's gradient is that of its own cost.
    fn cost_loss(&self, states: Tensor<3>) -> Result<Tensor<1>> {
        let b = states.dims()[0];
        let sets: Vec<&[[f32; 3]]> = vec![&self.target; b];
        let target = from_points(&sets, &states.device());
        let losses = set_losses(states, target, self.weights.emd != 0.0)?;
        Ok((losses.emd.mul_scalar(self.weights.emd as f32)
            + losses.cd.mul_scalar(self.weights.cd as f32))
        .mul_scalar(b as f32))
    }

    /// Costs of the plans in `params` `[B, 5·H]` (tracked) and their gradient, with the network's
    /// forward and backward passes on the host ([`DirectModel`]): the tool trajectories come from
    /// burn, each grip is rolled out and differentiated to its start state and tool particles, and
    /// the tool gradients return to the grip parameters through burn as `Σ ⟨tool, ∂cost/∂tool⟩`.
    fn direct_gradients(
        &self,
        direct: &DirectModel,
        params: &Tensor<2>,
    ) -> Result<(Vec<f64>, Option<Tensor<2>>)> {
        let model = &self.model.autodiff;
        let device = params.device();
        let [b, _] = params.dims();
        let (his, n) = (model.config.n_his, self.start.len());
        let mut state: Vec<[f32; 3]> = (0..b).flat_map(|_| self.start.iter().copied()).collect();
        let mut tools = Vec::with_capacity(self.horizon);
        let mut tapes = Vec::with_capacity(self.horizon);
        for h in 0..self.horizon {
            let tool = self.model.grip_tool(model, params, h);
            let [_, frames, m, _] = tool.dims();
            let tool_points = to_points(&tool.clone().reshape([b * frames, m, 3]));
            let past: Vec<[f32; 3]> = state
                .chunks_exact(n)
                .flat_map(|s| std::iter::repeat_n(s, his).flatten().copied())
                .collect();
            let tape = direct.rollout_taping(b, &past, &tool_points, frames - his, Taping::Inputs);
            state = tape.predictions.last().expect("a grip has frames").clone();
            tools.push(tool);
            tapes.push(tape);
        }
        let flat: Vec<f32> = state.iter().flatten().copied().collect();
        let last = Tensor::<1>::from_floats(flat.as_slice(), &device)
            .reshape([b, n, 3])
            .require_grad();
        let costs = self.host_costs(&last)?;
        let g_last = last.grad(&self.cost_loss(last.clone())?.backward());
        let Some(g_last) = g_last else {
            return Ok((costs, None));
        };
        let mut g_state = to_points(&g_last);
        let mut surrogate = Tensor::<1>::zeros([1], &device);
        for (tool, tape) in tools.into_iter().zip(&tapes).rev() {
            let steps = tape.predictions.len();
            let mut g_predictions = vec![vec![[0.0f32; 3]; b * n]; steps];
            g_predictions[steps - 1] = g_state;
            let inputs = direct.rollout_input_gradients(tape, &g_predictions);
            // The grip started from one state copied over the history: its gradient is the sum.
            g_state = (0..b * n)
                .map(|r| {
                    let (g, i) = (r / n, r % n);
                    (0..his).fold([0.0f32; 3], |acc, j| {
                        let x = inputs.past[(g * his + j) * n + i];
                        [acc[0] + x[0], acc[1] + x[1], acc[2] + x[2]]
                    })
                })
                .collect();
            let g_tool: Vec<f32> = inputs.tool.iter().flatten().copied().collect();
            let g_tool = Tensor::<1>::from_floats(g_tool.as_slice(), &device).reshape(tool.dims());
            surrogate = surrogate + (tool * g_tool).sum();
        }
        Ok((costs, params.grad(&surrogate.backward())))
    }

    fn host_costs(&self, states: &Tensor<3>) -> Result<Vec<f64>> {
        let n = self.start.len();
        let points = to_points(states);
        points
            .par_chunks(n)
            .map_init(EmdWorkspace::new, |work, p| {
                shape_cost(p, &self.target, self.weights, work)
            })
            .collect()
    }
}

impl Objective for ModelObjective<'_> {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn costs(&mut self, plans: &[Plan]) -> Result<Vec<f64>> {
        let model = &self.model.plain;
        let device = model.device();
        let mut out = Vec::with_capacity(plans.len());
        for chunk in plans.chunks(self.batch.max(1)) {
            let params = self.params(chunk, &device)?;
            let states = self
                .model
                .final_states(model, false, &self.start, params, self.horizon);
            out.extend(self.host_costs(&states)?);
            self.spent += chunk.len() as f64;
        }
        Ok(out)
    }

    fn costs_and_gradients(&mut self, plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>> {
        let model = &self.model.autodiff;
        let device = model.device();
        let mut costs = Vec::with_capacity(plans.len());
        let mut grads = Vec::with_capacity(plans.len());
        for chunk in plans.chunks(self.gradient_batch.max(1)) {
            let b = chunk.len();
            let params = self.params(chunk, &device)?.require_grad();
            let g = match self.model.engine.host() {
                Some(direct) => {
                    let (chunk_costs, g) = self.direct_gradients(direct, &params)?;
                    costs.extend(chunk_costs);
                    g
                }
                None => {
                    let states = self.model.final_states(
                        model,
                        true,
                        &self.start,
                        params.clone(),
                        self.horizon,
                    );
                    costs.extend(self.host_costs(&states)?);
                    let loss = self.cost_loss(states)?;
                    params.grad(&loss.backward())
                }
            };
            let g = g
                .map(|g| g.into_data().try_to_vec::<f32>().unwrap_or_default())
                .unwrap_or_else(|| vec![0.0; b * 5 * self.horizon]);
            for row in g.chunks_exact(5 * self.horizon) {
                grads.push(
                    row.chunks_exact(5)
                        .map(|c| [c[0], c[1], c[2], c[3], c[4]])
                        .collect(),
                );
            }
            self.spent += self.gradient_rollouts * b as f64;
        }
        Ok(Some((costs, grads)))
    }

    fn gradient_cost(&self) -> f64 {
        self.gradient_rollouts
    }

    fn spent(&self) -> f64 {
        self.spent
    }

    fn screen(&mut self, plans: &[Plan]) -> Result<Option<Vec<f64>>> {
        self.model
            .field()
            .map(|field| field_costs(field, &self.start, &self.target, self.weights, plans))
            .transpose()
    }

    fn predict(&mut self, plan: &Plan) -> Result<Vec<[f32; 3]>> {
        let model = &self.model.plain;
        let params = self.params(std::slice::from_ref(plan), &model.device())?;
        let states = self
            .model
            .final_states(model, false, &self.start, params, self.horizon);
        Ok(to_points(&states))
    }
}
