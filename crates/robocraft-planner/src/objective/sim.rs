//! The MPM simulator as the model (the sim-in-the-loop baseline, no gradients).

use robocraft_geom::ops::farthest_point_sampling;
use robocraft_geom::EmdWorkspace;
use robocraft_sim::Simulator;

use super::{shape_cost, CostWeights, Objective};
use crate::action::{grip_of, Plan};
use crate::error::Result;

/// The MPM simulator as the model: each plan is executed on a copy of the current simulation
/// and its particles sampled down to the target's count.
pub struct SimObjective {
    sim: Simulator,
    target: Vec<[f32; 3]>,
    horizon: usize,
    weights: CostWeights,
    spent: f64,
}

impl SimObjective {
    /// Plans of `horizon` grips on a copy of `sim`.
    pub fn new(
        sim: &Simulator,
        target: &[[f32; 3]],
        horizon: usize,
        weights: CostWeights,
    ) -> SimObjective {
        SimObjective {
            sim: sim.clone(),
            target: target.to_vec(),
            horizon,
            weights,
            spent: 0.0,
        }
    }

    fn run(&self, plan: &Plan) -> Result<Vec<[f32; 3]>> {
        let mut sim = self.sim.clone();
        let grips: Vec<_> = plan.iter().map(grip_of).collect();
        sim.run_grips(&grips, &mut |_| {})?;
        let all = sim.mpm().positions();
        let idx = farthest_point_sampling(&all, self.target.len(), 0)?;
        Ok(idx.into_iter().map(|i| all[i]).collect())
    }
}

impl Objective for SimObjective {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn costs(&mut self, plans: &[Plan]) -> Result<Vec<f64>> {
        let mut work = EmdWorkspace::new();
        let mut out = Vec::with_capacity(plans.len());
        for plan in plans {
            let points = self.run(plan)?;
            out.push(shape_cost(&points, &self.target, self.weights, &mut work)?);
            self.spent += 1.0;
        }
        Ok(out)
    }

    fn costs_and_gradients(&mut self, _plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>> {
        Ok(None)
    }

    fn gradient_cost(&self) -> f64 {
        f64::INFINITY
    }

    fn spent(&self) -> f64 {
        self.spent
    }

    fn predict(&mut self, plan: &Plan) -> Result<Vec<[f32; 3]>> {
        self.run(plan)
    }
}
