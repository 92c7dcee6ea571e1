//! Model-predictive control: plan a few grips ahead, execute the first in the simulator,
//! observe, re-plan.

use std::time::Instant;

use robocraft_dynamics::{GripField, Rebuilt};
pub use robocraft_geom::metrics::Scores;
use robocraft_geom::{EmdWorkspace, Points};
use serde::{Deserialize, Serialize};

use crate::action::{grip_of, ActionSpace, Bounds, GripParams, Plan, Walls};
use crate::environment::Environment;
use crate::error::{PlannerError, Result};
use crate::objective::{
    shape_cost, Combine, CostWeights, EnsembleObjective, ModelObjective, Objective, PlanningModel,
    SimObjective,
};
use crate::planners::{PlanOutcome, Planner, PlannerConfig};

/// Mixed into the plan's seed for the wider search, so that it samples other plans.
const WIDER_SEED: u64 = 0x5769_6465_7253_6561;

/// Settings of the closed loop: at most 10 grips (the paper's 5), each planned one grip ahead
/// (the paper looks 2 ahead).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcConfig {
    /// Grips planned ahead each time. 1: with the shipped model a plan of one grip closes more
    /// of the paper's five targets' gap than one of two (the paper's), over three planner seeds,
    /// in two thirds of the time: the budget searches 5 dimensions instead of 10, and no
    /// second grip's prediction error enters the choice of the first.
    pub horizon: usize,
    /// Grips executed at most: 10, where the paper's is 5. Over the 31 targets the grips past
    /// the fifth close more of the gap than they lose, and on the paper's five much more
    /// (BENCHMARKS.md).
    pub max_grips: usize,
    /// Stop once the observed cost is under this many particle spacings. Two independent
    /// 300-particle samplings of one target shape already score 0.63 (0.9·EMD 0.59 + 0.1·CD
    /// 1.02, the mean over the 31 targets), so a threshold under that never stops. Lower
    /// thresholds, down to none, close more of the gap by EMD and less by CD, on the 31 and
    /// on held-out glyphs alike (BENCHMARKS.md).
    pub stop_cost_spacings: f64,
    /// Grip only when the best plan's predicted cost is at least this fraction under the
    /// observed cost; 0 turns the rule off (the loop always grips, as the paper's does). The
    /// two compare because the model leaves an untouched object as it is. On the 31-target
    /// benchmark, 1 % skipped a third of the grips, and the scores came out a little better
    /// (BENCHMARKS.md).
    pub min_gain: f64,
    /// Stop once a grip raised the observed cost by more than this fraction of the cost before
    /// it: the model mispredicted this object there, and the next plan would come from the
    /// same model. `None` (the default) grips on regardless: on the benchmark runs of up to
    /// 10 grips, 2 % moved the share of the gap closed by at most 0.03, down more often than
    /// up (BENCHMARKS.md); on a rig, where a spoiled object costs more than a grip, it is a
    /// guard.
    pub stop_rise: Option<f64>,
    /// Before the gain rule stops the loop, plan once more with this many times the budget
    /// (and another seed), and stop only if that plan gains no more; 1 stops at once.
    pub wider_budget: f64,
    /// Finalists the learned model's planner hands to physics: the simulator, rebuilt around
    /// the observed particles ([`Rebuilt`]), runs each one's first grip, and the one it leaves
    /// nearest the target is executed. 0 or 1 executes the model's best (the default);
    /// about 9 s a finalist on 2 cores. The finalists lie apart
    /// ([`PlannerConfig::finalist_separation`]).
    pub verify: usize,
    /// The shape cost.
    pub weights: CostWeights,
    /// Where grips may go.
    pub action_space: ActionSpace,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            horizon: 1,
            max_grips: 10,
            stop_cost_spacings: 0.75,
            min_gain: 0.01,
            stop_rise: None,
            wider_budget: 4.0,
            verify: 0,
            weights: CostWeights::default(),
            action_space: ActionSpace::default(),
        }
    }
}

/// What each executed grip did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MpcStep {
    /// The grip executed (world frame).
    pub grip: GripParams,
    /// The rest of the plan it came from.
    pub planned: Vec<GripParams>,
    /// The plan's cost under the planning model, m.
    pub planned_cost: f64,
    /// The cost of the observation it was planned from, m.
    pub observed_cost: f64,
    /// The particles the model predicted after this grip alone (empty when the simulator
    /// planned: its prediction is the execution).
    pub predicted: Vec<[f32; 3]>,
    /// The observation after the grip.
    pub observed: Vec<[f32; 3]>,
    /// The true particles after the grip (the observation where the environment knows no truth).
    pub truth: Vec<[f32; 3]>,
    /// The true particles' scores against the target.
    pub scores: Scores,
    /// Planning time, s.
    pub plan_seconds: f64,
    /// Rollouts the planner spent.
    pub spent: f64,
    /// Candidate plans its screen ranked besides (not counted in `spent`).
    #[serde(default)]
    pub screened: usize,
    /// With [`MpcConfig::verify`]: the finalists' costs after their first grip in the
    /// simulator rebuilt around the observation, m, in the planner's order (its best first),
    /// and which was executed. `predicted` is then that simulator's prediction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verified: Option<Verified>,
    /// Execution and observation time, s.
    pub execute_seconds: f64,
}

/// Which of the planner's finalists physics chose ([`MpcStep::verified`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verified {
    /// Each finalist's cost after its first grip in the rebuilt simulator, m, the planner's
    /// best first.
    pub costs: Vec<f64>,
    /// Each finalist's cost under the planning model, m.
    pub model_costs: Vec<f64>,
    /// The finalist executed.
    pub chosen: usize,
}

/// The closed loop's record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MpcResult {
    /// The true particles before the first grip (or the first observation) and their scores.
    pub initial: Vec<[f32; 3]>,
    /// Scores of the initial state.
    pub initial_scores: Scores,
    /// What the controller first saw of it.
    pub initial_observed: Vec<[f32; 3]>,
    /// Each executed grip.
    pub steps: Vec<MpcStep>,
    /// Why it stopped.
    pub stopped: String,
}

impl MpcResult {
    /// Scores of the final true state.
    pub fn final_scores(&self) -> Scores {
        self.steps.last().map_or(self.initial_scores, |s| s.scores)
    }
}

/// What plans the grips: the learned model, or the simulator itself (the baseline).
pub enum PlanWith<'a> {
    /// The learned dynamics.
    Model(&'a PlanningModel),
    /// Several learned models, planning by their combined cost ([`EnsembleObjective`]).
    Ensemble(&'a [PlanningModel], Combine),
    /// The MPM simulator, on a copy of the world's state, screening candidates by a grip field
    /// where one is given.
    Simulator(Option<&'a GripField>),
    /// Nothing: for the random-grip baseline, whose planner evaluates no plan.
    Nothing,
}

/// The controller.
pub struct Mpc<'a> {
    /// Loop settings.
    pub config: MpcConfig,
    /// The planner and its budget.
    pub planner: PlannerConfig,
    /// The planning model.
    pub plan_with: PlanWith<'a>,
    /// Particle spacing of the target, m (for the stopping rule).
    pub spacing: f64,
}

impl Mpc<'_> {
    /// Shapes the world's object toward `target`; `hook` sees each step as it is done.
    pub fn run(
        &self,
        world: &mut dyn Environment,
        target: &Points,
        hook: &mut dyn FnMut(&MpcStep),
    ) -> Result<MpcResult> {
        let target: &[[f32; 3]] = target;
        if self.config.horizon == 0 || self.config.max_grips == 0 {
            return Err(PlannerError::Config(
                "the horizon and the number of grips must be at least 1".into(),
            ));
        }
        if !(0.0..1.0).contains(&self.config.min_gain) {
            return Err(PlannerError::Config(format!(
                "min_gain: the minimum gain is a fraction of the cost in [0, 1), not {}",
                self.config.min_gain
            )));
        }
        if let Some(rise) = self.config.stop_rise {
            if !(rise >= 0.0 && rise.is_finite()) {
                return Err(PlannerError::Config(format!(
                    "stop_rise: the rise that stops the loop is a fraction of the cost, at \
                     least 0, not {rise}"
                )));
            }
        }
        if !(self.config.wider_budget >= 1.0 && self.config.wider_budget.is_finite()) {
            return Err(PlannerError::Config(format!(
                "wider_budget: the wider search's factor of the budget is at least 1, not {}",
                self.config.wider_budget
            )));
        }
        self.config.weights.validate()?;
        self.config
            .action_space
            .validate(world.scene().gripper.opening)?;
        let mut observed = world.observe()?;
        let initial_observed = observed.clone();
        let initial = world.truth()?.unwrap_or_else(|| observed.clone());
        if initial.len() != target.len() {
            return Err(PlannerError::Config(format!(
                "the target has {} particles and the observation {}",
                target.len(),
                initial.len()
            )));
        }
        let initial_scores = Scores::of(&initial, target)?;
        let mut steps: Vec<MpcStep> = Vec::new();
        let mut work = EmdWorkspace::new();
        let mut stopped = format!("{} grips done", self.config.max_grips);
        // The volume a solid rebuilt around the observation keeps, for `verify`.
        let volume = match self.config.verify > 1 {
            true => Rebuilt::volume_of(world.scene())?,
            false => 0.0,
        };
        for g in 0..self.config.max_grips {
            let now = shape_cost(&observed, target, self.config.weights, &mut work)?;
            if now < self.config.stop_cost_spacings * self.spacing {
                stopped = format!(
                    "the observed cost {:.2} spacings is under {}",
                    now / self.spacing,
                    self.config.stop_cost_spacings
                );
                break;
            }
            if let (Some(rise), Some(last)) = (self.config.stop_rise, steps.last()) {
                let before = last.observed_cost;
                if now > (1.0 + rise) * before {
                    stopped = format!(
                        "grip {g} raised the observed cost from {:.3} to {:.3} spacings, more \
                         than {} %",
                        before / self.spacing,
                        now / self.spacing,
                        100.0 * rise
                    );
                    break;
                }
            }
            let horizon = self.config.horizon.min(self.config.max_grips - g);
            let mut bounds = self.config.action_space.bounds(&observed)?;
            bounds.walls = Some(Walls::of(world.scene()));
            let verify = self.config.verify > 1
                && !matches!(self.plan_with, PlanWith::Simulator(_) | PlanWith::Nothing);
            let planner = PlannerConfig {
                seed: self.planner.seed.wrapping_add(g as u64),
                finalists: if verify {
                    self.config.verify
                } else {
                    self.planner.finalists
                },
                ..self.planner.clone()
            };
            let t0 = Instant::now();
            let (mut outcome, mut predicted) =
                self.plan(&planner, &*world, &observed, target, &bounds, horizon)?;
            // The random baseline's plans have no cost, and it always grips.
            let gain = self.config.min_gain;
            let no_gain =
                |o: &PlanOutcome| gain > 0.0 && o.cost.is_finite() && o.cost > (1.0 - gain) * now;
            if no_gain(&outcome) && self.config.wider_budget > 1.0 {
                let wider = PlannerConfig {
                    budget: planner.budget * self.config.wider_budget,
                    screen: (planner.screen as f64 * self.config.wider_budget) as usize,
                    seed: planner.seed ^ WIDER_SEED,
                    ..planner.clone()
                };
                let (better, better_predicted) =
                    self.plan(&wider, &*world, &observed, target, &bounds, horizon)?;
                tracing::info!(
                    grip = g,
                    budget = wider.budget,
                    cost_spacings = better.cost / self.spacing,
                    "no gain at the budget; searched wider"
                );
                let spent = outcome.spent + better.spent;
                let screened = outcome.screened + better.screened;
                if better.cost < outcome.cost {
                    (outcome, predicted) = (better, better_predicted);
                }
                outcome.spent = spent;
                outcome.screened = screened;
            }
            let mut verified = None;
            if verify && !no_gain(&outcome) && outcome.finalists.len() > 1 {
                let scene = world.scene();
                let rebuilt = Rebuilt::around(scene, &observed, volume)?;
                let mut costs = Vec::with_capacity(outcome.finalists.len());
                let mut best: Option<(f64, usize, Vec<[f32; 3]>)> = None;
                for (i, (plan, _)) in outcome.finalists.iter().enumerate() {
                    let after = rebuilt.after(&[grip_of(&plan[0])])?;
                    let cost = shape_cost(&after, target, self.config.weights, &mut work)?;
                    costs.push(cost);
                    if best.as_ref().is_none_or(|b| cost < b.0) {
                        best = Some((cost, i, after));
                    }
                }
                let (cost, chosen, after) = best.expect("two finalists or more");
                tracing::info!(
                    grip = g,
                    chosen,
                    cost_spacings = cost / self.spacing,
                    "physics chose among {} finalists",
                    costs.len()
                );
                let model_costs = outcome.finalists.iter().map(|f| f.1).collect();
                (outcome.plan, outcome.cost) = outcome.finalists[chosen].clone();
                predicted = after;
                verified = Some(Verified {
                    costs,
                    model_costs,
                    chosen,
                });
            }
            let plan_seconds = t0.elapsed().as_secs_f64();
            let grip = outcome.plan[0];
            tracing::info!(
                grip = g,
                planner = planner.name(),
                cost_spacings = outcome.cost / self.spacing,
                seconds = plan_seconds,
                "planned {:?}",
                grip
            );
            if no_gain(&outcome) {
                stopped = format!(
                    "no plan is predicted to lower the cost {:.3} spacings by {} % (the best: \
                     {:.3})",
                    now / self.spacing,
                    100.0 * gain,
                    outcome.cost / self.spacing
                );
                break;
            }
            let t1 = Instant::now();
            world.execute(&grip_of(&grip))?;
            observed = world.observe()?;
            let truth = world.truth()?.unwrap_or_else(|| observed.clone());
            let scores = Scores::of(&truth, target)?;
            let step = MpcStep {
                grip,
                planned: outcome.plan.clone(),
                planned_cost: outcome.cost,
                observed_cost: now,
                predicted,
                observed: observed.clone(),
                truth,
                scores,
                plan_seconds,
                spent: outcome.spent,
                screened: outcome.screened,
                verified,
                execute_seconds: t1.elapsed().as_secs_f64(),
            };
            hook(&step);
            steps.push(step);
        }
        Ok(MpcResult {
            initial,
            initial_scores,
            initial_observed,
            steps,
            stopped,
        })
    }
}

impl Mpc<'_> {
    /// One plan of `horizon` grips from `observed`, and the first grip's predicted result.
    fn plan(
        &self,
        planner: &PlannerConfig,
        world: &dyn Environment,
        observed: &[[f32; 3]],
        target: &[[f32; 3]],
        bounds: &Bounds,
        horizon: usize,
    ) -> Result<(PlanOutcome, Vec<[f32; 3]>)> {
        match &self.plan_with {
            PlanWith::Model(model) => plan_and_predict(planner, bounds, horizon, |h| {
                ModelObjective::new(model, observed, target, h, self.config.weights)
            }),
            PlanWith::Ensemble(models, combine) => {
                plan_and_predict(planner, bounds, horizon, |h| {
                    let w = self.config.weights;
                    EnsembleObjective::new(models, observed, target, h, w, *combine)
                })
            }
            PlanWith::Simulator(field) => {
                let sim = world.simulator().ok_or_else(|| {
                    PlannerError::Config(
                        "planning through the simulator needs a simulated environment".into(),
                    )
                })?;
                let mut objective = SimObjective::new(sim, target, horizon, self.config.weights)
                    .with_field(field.cloned())?;
                // The simulator's prediction is the execution itself: none is stored.
                Ok((planner.plan(&mut objective, bounds)?, Vec::new()))
            }
            PlanWith::Nothing => {
                let mut objective = NoObjective { horizon };
                Ok((planner.plan(&mut objective, bounds)?, Vec::new()))
            }
        }
    }
}

/// Plans `horizon` grips through the objective `make` builds, and predicts the first grip's
/// result alone.
fn plan_and_predict<O: Objective>(
    planner: &PlannerConfig,
    bounds: &Bounds,
    horizon: usize,
    make: impl Fn(usize) -> Result<O>,
) -> Result<(PlanOutcome, Vec<[f32; 3]>)> {
    let outcome = planner.plan(&mut make(horizon)?, bounds)?;
    let predicted = make(1)?.predict(&outcome.plan[..1].to_vec())?;
    Ok((outcome, predicted))
}

/// The objective of [`PlanWith::Nothing`]: it has a horizon and refuses every evaluation.
struct NoObjective {
    horizon: usize,
}

impl NoObjective {
    fn refuse<T>(&self) -> Result<T> {
        Err(PlannerError::Config(
            "this planner evaluates plans; give it a model or the simulator to plan with".into(),
        ))
    }
}

impl Objective for NoObjective {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn costs(&mut self, _plans: &[Plan]) -> Result<Vec<f64>> {
        self.refuse()
    }

    fn costs_and_gradients(&mut self, _plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>> {
        self.refuse()
    }

    fn gradient_cost(&self) -> f64 {
        f64::INFINITY
    }

    fn spent(&self) -> f64 {
        0.0
    }

    fn predict(&mut self, _plan: &Plan) -> Result<Vec<[f32; 3]>> {
        self.refuse()
    }
}
