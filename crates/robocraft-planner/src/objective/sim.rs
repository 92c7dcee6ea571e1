//! The MPM simulator as the model (the sim-in-the-loop baseline, no gradients).

use robocraft_dynamics::GripField;
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_geom::EmdWorkspace;
use robocraft_sim::Simulator;

use super::{field_costs, shape_cost, CostWeights, Objective};
use crate::action::{grip_of, Plan};
use crate::error::Result;

/// The MPM simulator as the model: each plan is executed on a copy of the current simulation
/// and its particles sampled down to the target's count. With a grip field, candidate plans are
/// screened by it from those sampled particles before the simulator runs the best.
pub struct SimObjective {
    sim: Simulator,
    target: Vec<[f32; 3]>,
    horizon: usize,
    weights: CostWeights,
    spent: f64,
    /// The screening field and the current particles it moves (sampled to the target's count).
    screen: Option<(GripField, Vec<[f32; 3]>)>,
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
            screen: None,
        }
    }

    /// Screens candidate plans by `field` ([`Objective::screen`]); `None` screens nothing.
    pub fn with_field(mut self, field: Option<GripField>) -> Result<SimObjective> {
        self.screen = match field {
            Some(field) => Some((field, self.sampled(self.sim.mpm().positions())?)),
            None => None,
        };
        Ok(self)
    }

    /// `all` sampled down to the target's count, as the target is.
    fn sampled(&self, all: Vec<[f32; 3]>) -> Result<Vec<[f32; 3]>> {
        let idx = farthest_point_sampling(&all, self.target.len(), 0)?;
        Ok(idx.into_iter().map(|i| all[i]).collect())
    }

    fn run(&self, plan: &Plan) -> Result<Vec<[f32; 3]>> {
        let mut sim = self.sim.clone();
        let grips: Vec<_> = plan.iter().map(grip_of).collect();
        sim.run_grips(&grips, &mut |_| {})?;
        self.sampled(sim.mpm().positions())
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

    fn screen(&mut self, plans: &[Plan]) -> Result<Option<Vec<f64>>> {
        self.screen
            .as_ref()
            .map(|(field, start)| field_costs(field, start, &self.target, self.weights, plans))
            .transpose()
    }
}
