//! The closed loop: the gain rule and the wider search through the fixture model, the rise
//! rule, and a loop on an environment that is not a simulation.

mod common;

use common::{block_particles, block_spacing, fixture_model};
use robocraft_planner::{
    grip_of, ActionSpace, Mpc, MpcConfig, MpcResult, PlanWith, PlannerConfig, PlannerKind,
    PlanningModel, Result, Scores,
};
use robocraft_sim::{Scene, Simulator};
use robocraft_world::{Observe, World};

/// One grip of the closed loop toward the `C` from the default block, planned by random shooting
/// and L-BFGS with a budget of 4 rollouts through the fixture model; the gain rule and the wider
/// search as given.
fn one_grip_toward_c(model: &PlanningModel, min_gain: f64, wider_budget: f64) -> MpcResult {
    let target = robocraft_shapes::build_target("C", &robocraft_shapes::TargetParams::default())
        .unwrap()
        .points;
    let mpc = Mpc {
        config: MpcConfig {
            horizon: 1,
            max_grips: 1,
            min_gain,
            wider_budget,
            ..MpcConfig::default()
        },
        planner: PlannerConfig {
            kind: PlannerKind::RsLbfgs,
            budget: 4.0,
            ..PlannerConfig::default()
        },
        plan_with: PlanWith::Model(model),
        spacing: block_spacing(),
    };
    let mut world = World::new(&Scene::default(), Observe::Gt, 300, 0).unwrap();
    mpc.run(&mut world, &target, &mut |_| {}).unwrap()
}

/// The message the loop refuses `config` with, before it plans anything.
fn refusal(model: &PlanningModel, config: MpcConfig) -> String {
    let target = robocraft_shapes::build_target("C", &robocraft_shapes::TargetParams::default())
        .unwrap()
        .points;
    let mpc = Mpc {
        config,
        planner: PlannerConfig::default(),
        plan_with: PlanWith::Model(model),
        spacing: block_spacing(),
    };
    let mut world = World::new(&Scene::default(), Observe::Gt, 300, 0).unwrap();
    mpc.run(&mut world, &target, &mut |_| {})
        .unwrap_err()
        .to_string()
}

/// The closed loop grips only where the model predicts the gain asked for: no plan can lower
/// the cost by 99 %, while with no gain asked it grips, and the step records both costs.
#[test]
fn the_loop_grips_only_where_the_model_predicts_a_gain() {
    let model = fixture_model();
    let run = |min_gain: f64| one_grip_toward_c(&model, min_gain, 1.0);
    let held = run(0.99);
    assert!(held.steps.is_empty());
    assert!(
        held.stopped.starts_with("no plan is predicted"),
        "{}",
        held.stopped
    );
    assert_eq!(held.final_scores(), held.initial_scores);
    let gripped = run(0.0);
    assert_eq!(gripped.steps.len(), 1, "{}", gripped.stopped);
    let step = &gripped.steps[0];
    assert!(step.planned_cost.is_finite() && step.observed_cost > 0.0);
    assert!(step.planned_cost > 0.01 * step.observed_cost);
    let err = refusal(
        &model,
        MpcConfig {
            min_gain: 1.0,
            ..MpcConfig::default()
        },
    );
    assert!(err.contains("minimum gain"), "{err}");
}

/// Where the budget finds no plan with the gain asked for, a search four times wider runs
/// before the loop stops; with the factor 1 it stops at once.
#[test]
fn the_loop_searches_wider_before_it_stops() {
    let model = fixture_model();
    let run = |min_gain: f64, wider_budget: f64| one_grip_toward_c(&model, min_gain, wider_budget);
    // The gain the budget's best plan just misses.
    let plain = run(0.0, 1.0);
    let step = &plain.steps[0];
    assert!(step.spent <= 4.0 + 1e-9, "{}", step.spent);
    let missed = (1.0 - step.planned_cost / step.observed_cost + 1e-4).max(1e-3);
    assert!(missed < 1.0, "{missed}");
    let stopped = run(missed, 1.0);
    assert!(stopped.steps.is_empty(), "{}", stopped.stopped);
    assert!(stopped.stopped.starts_with("no plan is predicted"));
    let wider = run(missed, 4.0);
    assert_eq!(wider.steps.len(), 1, "{}", wider.stopped);
    let step = &wider.steps[0];
    assert!(step.spent > 4.0, "the wider search spent {}", step.spent);
    assert!(step.planned_cost <= (1.0 - missed) * step.observed_cost);
    let err = refusal(
        &model,
        MpcConfig {
            wider_budget: 0.5,
            ..MpcConfig::default()
        },
    );
    assert!(err.contains("wider_budget"), "{err}");
}

/// An environment that is not a simulation: it records the grips it is sent and shows an
/// object that each grip moves by `drift` (m), as a rig between two of its frames would.
struct Rig {
    scene: Scene,
    seen: Vec<[f32; 3]>,
    drift: [f32; 3],
    executed: Vec<robocraft_sim::Grip>,
}

impl robocraft_planner::Environment for Rig {
    fn scene(&self) -> &Scene {
        &self.scene
    }
    fn execute(&mut self, grip: &robocraft_sim::Grip) -> Result<()> {
        self.executed.push(*grip);
        for p in &mut self.seen {
            for (c, d) in p.iter_mut().zip(self.drift) {
                *c += d;
            }
        }
        Ok(())
    }
    fn observe(&mut self) -> Result<Vec<[f32; 3]>> {
        Ok(self.seen.clone())
    }
    fn truth(&self) -> Result<Option<Vec<[f32; 3]>>> {
        Ok(None)
    }
    fn simulator(&self) -> Option<&Simulator> {
        None
    }
}

/// A rig showing the default block that each grip moves by `drift` (m), the block, and a
/// target: the block moved 1 cm along x.
fn block_rig(drift: [f32; 3]) -> (Rig, Vec<[f32; 3]>, robocraft_geom::Points) {
    let scene = Scene::default();
    let start = block_particles(&Simulator::new(&scene).unwrap());
    let target = start.iter().map(|p| [p[0] + 0.01, p[1], p[2]]).collect();
    let rig = Rig {
        scene,
        seen: start.clone(),
        drift,
        executed: Vec::new(),
    };
    (rig, start, target)
}

/// The closed loop of uniform random grips (no model) under `config`.
fn random_grip_loop(config: MpcConfig) -> Mpc<'static> {
    Mpc {
        config,
        planner: PlannerConfig {
            kind: PlannerKind::Random,
            ..PlannerConfig::default()
        },
        plan_with: PlanWith::Nothing,
        spacing: block_spacing(),
    }
}

/// A grip that moves the object away from the target raises the observed cost, and the rise
/// rule stops the loop there; with the rule off it grips on, and a negative rise is refused.
#[test]
fn the_loop_stops_once_a_grip_raised_the_observed_cost() {
    let run = |stop_rise: Option<f64>| {
        let (mut rig, _, target) = block_rig([-0.01, 0.0, 0.0]);
        let mpc = random_grip_loop(MpcConfig {
            max_grips: 3,
            min_gain: 0.0,
            stop_rise,
            ..MpcConfig::default()
        });
        let result = mpc.run(&mut rig, &target, &mut |_| {});
        (result, rig.executed.len())
    };
    let (stopped, executed) = run(Some(0.02));
    let stopped = stopped.unwrap();
    assert_eq!(
        (stopped.steps.len(), executed),
        (1, 1),
        "{}",
        stopped.stopped
    );
    assert!(
        stopped
            .stopped
            .starts_with("grip 1 raised the observed cost"),
        "{}",
        stopped.stopped
    );
    let (on, executed) = run(None);
    let on = on.unwrap();
    assert_eq!((on.steps.len(), executed), (3, 3), "{}", on.stopped);
    // Each grip moved the object 1 cm further from the target.
    assert!(on.steps[1].observed_cost > 1.02 * on.steps[0].observed_cost);
    let err = run(Some(-0.1)).0.unwrap_err().to_string();
    assert!(err.contains("stop_rise"), "{err}");
}

#[test]
fn the_loop_acts_on_any_environment_and_scores_what_it_sees_where_no_truth_is_known() {
    let (mut rig, start, target) = block_rig([0.0; 3]);
    let mpc = random_grip_loop(MpcConfig {
        max_grips: 2,
        min_gain: 0.0,
        ..MpcConfig::default()
    });
    let result = mpc.run(&mut rig, &target, &mut |_| {}).unwrap();
    assert_eq!(result.steps.len(), 2, "{}", result.stopped);
    assert_eq!(rig.executed.len(), 2);
    let bounds = ActionSpace::default().bounds(&start).unwrap();
    for (step, sent) in result.steps.iter().zip(&rig.executed) {
        assert_eq!(grip_of(&step.grip), *sent);
        assert!(bounds.contains(&step.grip, 1e-6));
        // No truth is known: the loop scores the observation.
        assert_eq!(step.truth, step.observed);
    }
    assert_eq!(result.initial, start);
    assert_eq!(result.initial_scores, Scores::of(&start, &target).unwrap());
    // Planning through the simulator needs one.
    let through_sim = Mpc {
        plan_with: PlanWith::Simulator(None),
        ..mpc
    };
    let err = through_sim
        .run(&mut rig, &target, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("simulated environment"), "{err}");
}

/// With `verify`, the simulator rebuilt around the observed particles chooses among the
/// planner's finalists: the one it leaves nearest the target is executed, its model cost is
/// the step's, and its prediction of the grip is nearer the true outcome than the object held
/// still. Without a model there is nothing to verify.
#[test]
fn physics_chooses_among_the_planners_finalists() {
    let model = fixture_model();
    let target = robocraft_shapes::build_target("C", &robocraft_shapes::TargetParams::default())
        .unwrap()
        .points;
    let config = MpcConfig {
        max_grips: 1,
        min_gain: 0.0,
        verify: 3,
        ..MpcConfig::default()
    };
    let mpc = Mpc {
        config: config.clone(),
        planner: PlannerConfig {
            kind: PlannerKind::Rs,
            budget: 8.0,
            ..PlannerConfig::default()
        },
        plan_with: PlanWith::Model(&model),
        spacing: block_spacing(),
    };
    let mut world = World::new(&Scene::default(), Observe::Gt, 300, 0).unwrap();
    let before = robocraft_planner::Environment::observe(&mut world).unwrap();
    let result = mpc.run(&mut world, &target, &mut |_| {}).unwrap();
    let step = &result.steps[0];
    let verified = step.verified.as_ref().expect("verified");
    assert_eq!(verified.costs.len(), 3);
    assert_eq!(verified.model_costs.len(), 3);
    let best = verified
        .costs
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0;
    assert_eq!(verified.chosen, best);
    assert_eq!(step.planned_cost, verified.model_costs[best]);
    assert!(verified.model_costs.windows(2).all(|w| w[0] <= w[1]));
    let emd = |a: &[[f32; 3]], b: &[[f32; 3]]| robocraft_geom::emd(a, b).unwrap().distance;
    assert!(
        emd(&step.predicted, &step.truth) < emd(&before, &step.truth),
        "the rebuilt simulator's prediction is no nearer the outcome than holding still"
    );

    let (mut rig, _, target) = block_rig([0.0; 3]);
    let result = random_grip_loop(MpcConfig {
        max_grips: 1,
        min_gain: 0.0,
        ..config
    })
    .run(&mut rig, &target, &mut |_| {})
    .unwrap();
    assert!(result.steps[0].verified.is_none());
}
