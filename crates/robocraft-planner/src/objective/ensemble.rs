//! Several models as one objective: their costs combined by mean or worst case.

use serde::{Deserialize, Serialize};

use super::{CostWeights, ModelObjective, Objective, PlanningModel};
use crate::action::Plan;
use crate::error::{PlannerError, Result};

/// How an ensemble turns its members' costs of a plan into one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Combine {
    /// The mean cost and the mean gradient.
    #[default]
    Mean,
    /// The highest cost and that member's gradient: a plan looks good only if every member
    /// predicts it does.
    Worst,
}

impl Combine {
    /// `mean` or `worst`.
    pub fn parse(s: &str) -> Option<Combine> {
        match s {
            "mean" => Some(Combine::Mean),
            "worst" => Some(Combine::Worst),
            _ => None,
        }
    }
}

/// Several learned models' predictions of a plan: its cost is their mean (or highest) cost, its
/// gradient the matching combination of theirs, and its predicted particles the mean of theirs
/// (the models move the same particles, so they correspond). Budgets count plan evaluations as
/// for one model, so planning takes about as many times as long as there are models.
pub struct EnsembleObjective<'a> {
    members: Vec<ModelObjective<'a>>,
    combine: Combine,
}

impl<'a> EnsembleObjective<'a> {
    /// Plans of `horizon` grips from `start` toward `target`, scored by every one of `models`.
    pub fn new(
        models: &'a [PlanningModel],
        start: &[[f32; 3]],
        target: &[[f32; 3]],
        horizon: usize,
        weights: CostWeights,
        combine: Combine,
    ) -> Result<EnsembleObjective<'a>> {
        if models.is_empty() {
            return Err(PlannerError::Config("an ensemble needs a model".into()));
        }
        let members = models
            .iter()
            .map(|m| ModelObjective::new(m, start, target, horizon, weights))
            .collect::<Result<Vec<_>>>()?;
        Ok(EnsembleObjective { members, combine })
    }

    fn share(&self) -> f64 {
        1.0 / self.members.len() as f64
    }

    /// Each plan's combined cost and, per member, the weight of its gradient.
    fn combined(&self, each: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
        let plans = each[0].len();
        let mut costs = Vec::with_capacity(plans);
        let mut weights = vec![vec![0.0; plans]; each.len()];
        for k in 0..plans {
            match self.combine {
                Combine::Mean => {
                    let share = self.share();
                    costs.push(each.iter().map(|c| c[k] * share).sum());
                    weights.iter_mut().for_each(|w| w[k] = share);
                }
                Combine::Worst => {
                    let (arg, worst) = each
                        .iter()
                        .enumerate()
                        .map(|(m, c)| (m, c[k]))
                        .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
                    costs.push(worst);
                    weights[arg][k] = 1.0;
                }
            }
        }
        (costs, weights)
    }
}

impl Objective for EnsembleObjective<'_> {
    fn horizon(&self) -> usize {
        self.members[0].horizon
    }

    fn costs(&mut self, plans: &[Plan]) -> Result<Vec<f64>> {
        let each = self
            .members
            .iter_mut()
            .map(|m| m.costs(plans))
            .collect::<Result<Vec<_>>>()?;
        Ok(self.combined(&each).0)
    }

    fn costs_and_gradients(&mut self, plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>> {
        let mut each = Vec::with_capacity(self.members.len());
        let mut member_grads = Vec::with_capacity(self.members.len());
        for member in &mut self.members {
            let Some((c, g)) = member.costs_and_gradients(plans)? else {
                return Ok(None);
            };
            each.push(c);
            member_grads.push(g);
        }
        let (costs, weights) = self.combined(&each);
        let mut grads: Vec<Plan> = plans.iter().map(|p| vec![[0.0f32; 5]; p.len()]).collect();
        for (g, w) in member_grads.iter().zip(&weights) {
            for ((plan, g), &w) in grads.iter_mut().zip(g).zip(w) {
                for (grip, g) in plan.iter_mut().zip(g) {
                    for (x, y) in grip.iter_mut().zip(g) {
                        *x += y * w as f32;
                    }
                }
            }
        }
        Ok(Some((costs, grads)))
    }

    fn gradient_cost(&self) -> f64 {
        self.members[0].gradient_cost()
    }

    fn spent(&self) -> f64 {
        self.members.iter().map(|m| m.spent()).sum::<f64>() * self.share()
    }

    fn predict(&mut self, plan: &Plan) -> Result<Vec<[f32; 3]>> {
        let share = self.share() as f32;
        let mut mean: Vec<[f32; 3]> = Vec::new();
        for member in &mut self.members {
            let p = member.predict(plan)?;
            mean.resize(p.len(), [0.0; 3]);
            for (m, q) in mean.iter_mut().zip(p) {
                for k in 0..3 {
                    m[k] += q[k] * share;
                }
            }
        }
        Ok(mean)
    }

    /// The first member's screen: the screen only ranks candidates for the ensemble to score.
    fn screen(&mut self, plans: &[Plan]) -> Result<Option<Vec<f64>>> {
        self.members[0].screen(plans)
    }
}
