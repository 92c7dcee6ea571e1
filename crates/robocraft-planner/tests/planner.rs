//! Planners on problems with known optima: an analytic bowl over the grip parameters, and a
//! target made by simulating a known grip, planned through a trained fixture model. The closed
//! loop's tests are in `mpc.rs`.

mod common;

use std::f32::consts::PI;

use common::{block_particles, block_spacing, fixture_dir, fixture_model};
use robocraft_dynamics::burn::prelude::Device;
use robocraft_dynamics::{load_model, FieldGrid, GripField};
use robocraft_planner::{
    grip_of, ActionSpace, Bounds, Combine, CostWeights, EnsembleObjective, ModelObjective,
    Objective, Plan, Planner, PlannerConfig, PlannerError, PlannerKind, PlanningModel, Result,
    Scores, SimObjective, Walls,
};
use robocraft_sim::{Scene, Simulator};
use robocraft_world::{Observe, World};

/// A smooth bowl with its minimum at `optimum`, in metres of cost, with exact gradients;
/// it records every plan it is asked about.
struct Bowl {
    optimum: Plan,
    scale: [f32; 5],
    spent: f64,
    seen: Vec<Plan>,
}

impl Bowl {
    fn new(optimum: Plan) -> Bowl {
        // Scales so every parameter's range matters alike: m for x, y, z, d; rad for rz.
        Bowl {
            optimum,
            scale: [1.0 / 0.03, 1.0 / 0.03, 1.0 / 0.01, 1.0 / PI, 1.0 / 0.02],
            spent: 0.0,
            seen: Vec::new(),
        }
    }

    fn delta(&self, i: usize, a: f32, b: f32) -> f32 {
        let d = a - b;
        if i == 3 {
            // rz is periodic with period π.
            (d + 0.5 * PI).rem_euclid(PI) - 0.5 * PI
        } else {
            d
        }
    }

    fn cost(&self, plan: &Plan) -> f64 {
        plan.iter()
            .zip(&self.optimum)
            .map(|(p, o)| {
                (0..5)
                    .map(|i| ((self.delta(i, p[i], o[i]) * self.scale[i]) as f64).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            * 0.01
    }
}

impl Objective for Bowl {
    fn horizon(&self) -> usize {
        self.optimum.len()
    }

    fn costs(&mut self, plans: &[Plan]) -> Result<Vec<f64>> {
        self.spent += plans.len() as f64;
        self.seen.extend(plans.iter().cloned());
        Ok(plans.iter().map(|p| self.cost(p)).collect())
    }

    fn costs_and_gradients(&mut self, plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>> {
        self.spent += 4.0 * plans.len() as f64;
        self.seen.extend(plans.iter().cloned());
        let grads = plans
            .iter()
            .map(|plan| {
                plan.iter()
                    .zip(&self.optimum)
                    .map(|(p, o)| {
                        std::array::from_fn(|i| {
                            0.02 * self.delta(i, p[i], o[i]) * self.scale[i] * self.scale[i]
                        })
                    })
                    .collect()
            })
            .collect();
        Ok(Some((plans.iter().map(|p| self.cost(p)).collect(), grads)))
    }

    fn gradient_cost(&self) -> f64 {
        4.0
    }

    fn spent(&self) -> f64 {
        self.spent
    }

    fn predict(&mut self, _plan: &Plan) -> Result<Vec<[f32; 3]>> {
        Ok(Vec::new())
    }
}

fn bounds() -> Bounds {
    Bounds {
        lo: [-0.03, -0.03, 0.0, 0.0, 0.012],
        hi: [0.03, 0.03, 0.01, PI, 0.05],
        walls: None,
    }
}

fn optimum() -> Plan {
    vec![
        [0.011, -0.007, 0.004, 2.9, 0.021],
        [-0.015, 0.004, 0.006, 0.4, 0.035],
    ]
}

#[test]
fn every_planner_descends_a_known_bowl_within_its_budget() {
    let b = bounds();
    let mut start = Bowl::new(optimum());
    let centre = b.plan_of(&[0.5; 10]);
    let at_centre = start.costs(&[centre]).unwrap()[0];
    // Reached cost (m) each planner must beat with 400 rollouts; the gradient methods reach
    // the minimum itself, the sampling methods its neighbourhood.
    for (kind, bound) in [
        (PlannerKind::Rs, 0.35),
        (PlannerKind::Cem, 0.05),
        (PlannerKind::Gd, 0.02),
        (PlannerKind::Lbfgs, 1e-4),
        (PlannerKind::RsLbfgs, 1e-4),
    ] {
        let mut bowl = Bowl::new(optimum());
        let config = PlannerConfig {
            kind,
            budget: 400.0,
            starts: 2,
            ..PlannerConfig::default()
        };
        let out = config.plan(&mut bowl, &b).unwrap();
        assert!(
            out.spent <= 400.0 + 1e-9,
            "{kind:?} overspent: {}",
            out.spent
        );
        assert!(
            out.cost < bound && out.cost < at_centre,
            "{kind:?}: reached {} (bound {bound}, the box's centre {at_centre})",
            out.cost
        );
        assert!((bowl.cost(&out.plan) - out.cost).abs() < 1e-12);
        // The trace never gets worse.
        for w in out.trace.windows(2) {
            assert!(w[1].best <= w[0].best);
        }
        // Every plan it asked about lay within the bounds.
        for plan in &bowl.seen {
            for g in plan {
                assert!(
                    b.contains(g, 1e-6),
                    "{kind:?} evaluated {g:?} outside the bounds"
                );
            }
        }
    }
}

#[test]
fn plans_are_deterministic_for_a_seed_and_differ_across_seeds() {
    let b = bounds();
    for kind in [PlannerKind::Rs, PlannerKind::Cem, PlannerKind::RsLbfgs] {
        let run = |seed| {
            let config = PlannerConfig {
                kind,
                budget: 40.0,
                seed,
                ..PlannerConfig::default()
            };
            config.plan(&mut Bowl::new(optimum()), &b).unwrap().plan
        };
        assert_eq!(run(3), run(3), "{kind:?}");
        assert_ne!(run(3), run(4), "{kind:?}");
    }
}

#[test]
fn rz_wraps_around_and_the_others_clamp() {
    let mut u = vec![1.2, -0.3, 0.5, 1.25, 0.7, 0.1, 0.2, 0.3, -0.25, 2.0];
    Bounds::project_unit(&mut u);
    assert_eq!(&u[..3], &[1.0, 0.0, 0.5]);
    assert!((u[3] - 0.25).abs() < 1e-6);
    assert!((u[8] - 0.75).abs() < 1e-6);
    assert_eq!(u[9], 1.0);
    // A bowl whose optimum sits at rz just above 0 is found from rz just below π.
    let mut opt = optimum();
    opt[0][3] = 0.02;
    let mut bowl = Bowl::new(opt.clone());
    let config = PlannerConfig {
        kind: PlannerKind::Lbfgs,
        budget: 200.0,
        ..PlannerConfig::default()
    };
    let out = config.plan(&mut bowl, &bounds()).unwrap();
    let drz = (out.plan[0][3] - opt[0][3] + 0.5 * PI).rem_euclid(PI) - 0.5 * PI;
    assert!(
        drz.abs() < 1e-2,
        "rz {} against {}",
        out.plan[0][3],
        opt[0][3]
    );
}

#[test]
fn action_space_bounds_follow_the_object_and_refuse_bad_ranges() {
    // A long object: along x the reach about the centroid (0.005) binds, along y the footprint.
    let object = vec![[-0.04f32, -0.005, 0.0], [0.05, 0.003, 0.025]];
    let space = ActionSpace::default();
    let b = space.bounds(&object).unwrap();
    assert!((b.lo[0] - (0.005 - space.center_reach)).abs() < 1e-7);
    assert!((b.hi[0] - (0.005 + space.center_reach)).abs() < 1e-7);
    assert!((b.lo[1] - (-0.005 - space.center_margin)).abs() < 1e-7);
    assert!((b.hi[1] - (0.003 + space.center_margin)).abs() < 1e-7);
    assert_eq!((b.lo[3], b.hi[3]), (0.0, PI));
    assert_eq!(b.free(), [true, true, false, true, true]);
    assert!(space.bounds(&[]).is_err());

    // An object spread to the domain's edge: with the walls set, every grip drawn from the box
    // keeps the open fingers inside them at any turn, which the box alone does not; a grip
    // that closes along the wall keeps its centre.
    let scene = Scene::default();
    let spread = vec![[-0.02f32, -0.03, 0.0], [0.03, 0.1, 0.02]];
    let open = ActionSpace::shaping().bounds(&spread).unwrap();
    let walled = Bounds {
        walls: Some(Walls::of(&scene)),
        ..open
    };
    let refused = |b: &Bounds| {
        let mut n = 0;
        for i in 0..=8 {
            for j in 0..=8 {
                for k in 0..8 {
                    let u = [i as f32 / 8.0, j as f32 / 8.0, 0.0, k as f32 / 8.0, 0.0];
                    n += usize::from(grip_of(&b.from_unit(&u)).validate(0, &scene).is_err());
                }
            }
        }
        n
    };
    assert!(refused(&open) > 0, "the test object must reach the walls");
    assert_eq!(refused(&walled), 0);
    // Pressed against a wall at any of many turns, the fingers stay inside even where the
    // simulator's pose arithmetic rounds differently from the projection's.
    for k in 0..4000 {
        for (i, j) in [
            (0.0, 0.0),
            (0.0, 1.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.5, 1.0),
            (1.0, 0.5),
        ] {
            let u = [i, j, 0.0, k as f32 / 4000.0, 0.0];
            let grip = grip_of(&walled.from_unit(&u));
            assert!(grip.validate(0, &scene).is_ok(), "{grip:?} crosses a wall");
        }
    }
    let along_x = walled.from_unit(&[0.5, 0.7, 0.0, 0.0, 0.5]);
    assert_eq!(along_x, open.from_unit(&[0.5, 0.7, 0.0, 0.0, 0.5]));
    assert!(along_x[1] > 0.06, "{along_x:?}");
    let across = walled.from_unit(&[0.5, 0.7, 0.0, 0.5, 0.5]);
    assert!(across[1] < along_x[1], "{across:?}");

    let wide = ActionSpace {
        d: [0.01, 0.09],
        ..ActionSpace::default()
    };
    let err = wide.validate(0.08).unwrap_err().to_string();
    assert!(err.contains("opening"), "{err}");
    let bad = PlannerConfig {
        budget: 0.0,
        ..PlannerConfig::default()
    };
    assert!(bad.validate().is_err());
    assert!(CostWeights::default().validate().is_ok());
    assert!(CostWeights { emd: 0.0, cd: 1.0 }.validate().is_ok());
    for (weights, named) in [
        (CostWeights { emd: -0.1, cd: 1.0 }, "emd"),
        (
            CostWeights {
                emd: 0.9,
                cd: f64::NAN,
            },
            "cd",
        ),
        (CostWeights { emd: 0.0, cd: 0.0 }, "both"),
    ] {
        let err = weights.validate().unwrap_err().to_string();
        assert!(err.contains(named), "{err}");
    }
}

/// The fixture network with its output scale changed: a second model that predicts otherwise.
fn rescaled_model(factor: f32) -> PlanningModel {
    let dir = fixture_dir();
    let (_, mut config) = load_model(&dir, &Device::flex()).expect("the fixture model");
    for s in &mut config.normalization.displacement_std {
        *s *= factor;
    }
    let (model, _) = load_model(&dir, &Device::flex().autodiff()).expect("the fixture model");
    let model = robocraft_dynamics::DynamicsModel::new(
        model.gnn,
        model.config,
        config.normalization.clone(),
    );
    PlanningModel::new(model, &config, Scene::default().gripper).expect("a planning model")
}

/// An ensemble scores a plan by its members' mean cost and gradient, predicts their mean
/// particles, and counts plan evaluations as one model does.
#[test]
fn an_ensemble_plans_by_its_members_mean() {
    let scene = Scene::default();
    let start = block_particles(&Simulator::new(&scene).unwrap());
    let models = [fixture_model(), rescaled_model(1.5)];
    let target = {
        let mut maker =
            ModelObjective::new(&models[0], &start, &start, 1, CostWeights::default()).unwrap();
        maker.predict(&vec![KNOWN]).unwrap()
    };
    let plans: Vec<Plan> = vec![
        vec![KNOWN],
        vec![[0.0, 0.0, 0.002, 0.1, 0.03]],
        vec![[-0.006, 0.004, 0.003, 2.0, 0.015]],
    ];
    let weights = CostWeights::default();
    let mut members: Vec<ModelObjective> = models
        .iter()
        .map(|m| ModelObjective::new(m, &start, &target, 1, weights).unwrap())
        .collect();
    let each: Vec<Vec<f64>> = members
        .iter_mut()
        .map(|m| m.costs(&plans).unwrap())
        .collect();
    assert!(
        each[0]
            .iter()
            .zip(&each[1])
            .any(|(a, b)| (a - b).abs() > 1e-5),
        "the two members must differ: {each:?}"
    );
    let mut ensemble =
        EnsembleObjective::new(&models, &start, &target, 1, weights, Combine::Mean).unwrap();
    let mean = ensemble.costs(&plans).unwrap();
    for (k, m) in mean.iter().enumerate() {
        let want = 0.5 * (each[0][k] + each[1][k]);
        assert!(
            (m - want).abs() <= 1e-12 * want.max(1e-6),
            "{m} against {want}"
        );
    }
    assert_eq!(ensemble.spent(), 3.0);
    let member_grads: Vec<Vec<Plan>> = members
        .iter_mut()
        .map(|m| m.costs_and_gradients(&plans).unwrap().unwrap().1)
        .collect();
    let (costs, grads) = ensemble.costs_and_gradients(&plans).unwrap().unwrap();
    for (k, c) in costs.iter().enumerate() {
        assert!(
            (c - mean[k]).abs() < 1e-6 * mean[k],
            "{c} against {}",
            mean[k]
        );
        for i in 0..5 {
            let want = 0.5 * (member_grads[0][k][0][i] + member_grads[1][k][0][i]);
            let got = grads[k][0][i];
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1e-3),
                "plan {k} parameter {i}: {got} against {want}"
            );
        }
    }
    let a = members[0].predict(&plans[1]).unwrap();
    let b = members[1].predict(&plans[1]).unwrap();
    let p = ensemble.predict(&plans[1]).unwrap();
    for ((x, y), z) in a.iter().zip(&b).zip(&p) {
        for i in 0..3 {
            assert!((0.5 * (x[i] + y[i]) - z[i]).abs() < 1e-7);
        }
    }
    // One member is that model.
    let mut alone =
        EnsembleObjective::new(&models[..1], &start, &target, 1, weights, Combine::Mean).unwrap();
    assert_eq!(alone.costs(&plans).unwrap(), each[0]);
    assert!(EnsembleObjective::new(&[], &start, &target, 1, weights, Combine::Mean).is_err());
    // The worst member's cost, and that member's gradient.
    let mut worst =
        EnsembleObjective::new(&models, &start, &target, 1, weights, Combine::Worst).unwrap();
    let (costs, grads) = worst.costs_and_gradients(&plans).unwrap().unwrap();
    for (k, c) in costs.iter().enumerate() {
        let m = usize::from(each[1][k] > each[0][k]);
        assert!(
            (c - each[m][k]).abs() < 1e-6 * each[m][k],
            "{c} against {each:?}"
        );
        assert_eq!(grads[k], member_grads[m][k], "plan {k}");
    }
}

const KNOWN: [f32; 5] = [0.004, -0.003, 0.002, 0.6, 0.02];

/// The target is what the model makes of a known grip, so the objective's optimum is known
/// (zero at that grip); planning from the untouched block through the network's gradients must
/// come near it.
#[test]
fn planning_through_the_model_recovers_a_known_grip() {
    let scene = Scene::default();
    let start = block_particles(&Simulator::new(&scene).unwrap());
    let model = fixture_model();
    let mut maker = ModelObjective::new(&model, &start, &start, 1, CostWeights::default()).unwrap();
    let target = maker.predict(&vec![KNOWN]).unwrap();
    let spacing = block_spacing();

    let bounds = ActionSpace::default().bounds(&start).unwrap();
    let mut objective =
        ModelObjective::new(&model, &start, &target, 1, CostWeights::default()).unwrap();
    let untouched = objective.costs(&[vec![[KNOWN[0], KNOWN[1], KNOWN[2], KNOWN[3], 0.05]]]);
    let untouched = untouched.unwrap()[0];
    let untouched_state = Scores::of(&start, &target).unwrap();
    // Measured with 40 rollouts, from CD 1.04 spacings untouched: CEM reaches 0.43, RS +
    // L-BFGS 0.70; the bounds leave room for other seeds' luck, not for a broken search.
    for (kind, fraction) in [(PlannerKind::Cem, 0.6), (PlannerKind::RsLbfgs, 0.8)] {
        let bound = fraction * untouched_state.cd / spacing;
        let config = PlannerConfig {
            kind,
            budget: 40.0,
            ..PlannerConfig::default()
        };
        let mut objective =
            ModelObjective::new(&model, &start, &target, 1, CostWeights::default()).unwrap();
        let out = config.plan(&mut objective, &bounds).unwrap();
        assert!(out.spent <= 40.0);
        assert!(bounds.contains(&out.plan[0], 1e-6));
        let predicted = objective.predict(&out.plan).unwrap();
        let cd = Scores::of(&predicted, &target).unwrap().cd / spacing;
        eprintln!("{kind:?}: {:?}, CD {cd:.3} spacings", out.plan[0]);
        assert!(
            cd < bound,
            "{kind:?} recovered {:?} for {KNOWN:?}: CD {cd:.3} spacings (cost {:.3}; untouched CD {:.3}, a light grip's cost {:.3})",
            out.plan[0],
            out.cost / spacing,
            untouched_state.cd / spacing,
            untouched / spacing
        );
        // Gradients and forward costs agree on the same plan.
        let (costs, grads) = objective
            .costs_and_gradients(std::slice::from_ref(&out.plan))
            .unwrap()
            .unwrap();
        assert!((costs[0] - out.cost).abs() < 1e-6 * out.cost.max(1e-3));
        assert!(grads[0][0].iter().all(|g| g.is_finite()));
    }
}

/// A batch of candidate grips rolled out together predicts what each rolled out alone does, to
/// the bit: every row of a layer is the same dot products whatever the other rows are, and a
/// graph's relations are built from its own particles only.
#[test]
fn batched_rollouts_equal_single_ones_to_the_bit() {
    use rand::SeedableRng;
    let scene = Scene::default();
    let start = block_particles(&Simulator::new(&scene).unwrap());
    let model = fixture_model();
    let target = block_particles(&Simulator::new(&scene).unwrap());
    let bounds = ActionSpace::default().bounds(&start).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let horizon = 2;
    let plans: Vec<Plan> = (0..7)
        .map(|_| bounds.plan_of(&Bounds::sample_unit(horizon, &mut rng)))
        .collect();
    let costs_at = |batch: usize| {
        let mut objective =
            ModelObjective::new(&model, &start, &target, horizon, CostWeights::default()).unwrap();
        objective.batch = batch;
        let costs = objective.costs(&plans).unwrap();
        assert_eq!(objective.spent(), plans.len() as f64);
        costs
    };
    let single = costs_at(1);
    assert!(single.iter().all(|c| c.is_finite()));
    // The plans differ, and so do their predictions.
    assert!(single.windows(2).any(|w| w[0] != w[1]));
    for batch in [3, 7, 64] {
        let batched = costs_at(batch);
        for (i, (a, b)) in single.iter().zip(&batched).enumerate() {
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "plan {i}, batch {batch}: {a} against {b}"
            );
        }
    }
}

/// Plan gradients by the direct path (the network's backward pass on the host, the tool's
/// gradient taken back to the grip through burn) against burn's autodiff end to end, over two
/// grips so that the second grip's gradient flows back through the first's rollout.
#[test]
fn direct_plan_gradients_match_burn_over_two_grips() {
    plan_gradients_match_burn(fixture_model());
}

/// The same for a model that predicts in each grip's frame: the frame turns with each grip's
/// `rz`, and its gradient reaches `rz` by another route in each engine.
#[test]
fn direct_plan_gradients_match_burn_in_the_grip_frame() {
    let dir = fixture_dir();
    let (mut model, mut config) =
        load_model(&dir, &Device::flex().autodiff()).expect("the fixture model");
    model.config.grip_frame = true;
    config.gnn.grip_frame = true;
    let turned = PlanningModel::new(model, &config, Scene::default().gripper).unwrap();
    plan_gradients_match_burn(turned);
}

fn plan_gradients_match_burn(direct: PlanningModel) {
    let scene = Scene::default();
    let start = block_particles(&Simulator::new(&scene).unwrap());
    assert!(
        direct.engine().host().is_some(),
        "the fixture model takes the direct path"
    );
    let through_burn = direct.clone().through_burn();
    let mut maker =
        ModelObjective::new(&direct, &start, &start, 1, CostWeights::default()).unwrap();
    let target = maker.predict(&vec![KNOWN]).unwrap();
    let plans: Vec<Plan> = vec![
        vec![[0.0, 0.0, 0.004, 0.3, 0.025], KNOWN],
        vec![
            [0.006, 0.002, 0.003, 1.9, 0.03],
            [-0.004, 0.003, 0.005, 1.0, 0.022],
        ],
    ];
    let mut ours =
        ModelObjective::new(&direct, &start, &target, 2, CostWeights::default()).unwrap();
    let (costs, grads) = ours.costs_and_gradients(&plans).unwrap().unwrap();
    let mut theirs =
        ModelObjective::new(&through_burn, &start, &target, 2, CostWeights::default()).unwrap();
    let (burn_costs, burn_grads) = theirs.costs_and_gradients(&plans).unwrap().unwrap();
    // Each engine counts a gradient at what it costs against its own forward rollout.
    assert_eq!(ours.spent(), 2.0 * ours.gradient_cost());
    assert_eq!(theirs.spent(), 2.0 * theirs.gradient_cost());
    assert!(ours.gradient_cost() < theirs.gradient_cost());
    for (p, plan) in plans.iter().enumerate() {
        assert!(
            (costs[p] - burn_costs[p]).abs() <= 1e-5 * burn_costs[p],
            "plan {p}: cost {} against burn's {}",
            costs[p],
            burn_costs[p]
        );
        let flat = |g: &Plan| g.iter().flatten().map(|x| *x as f64).collect::<Vec<_>>();
        let (a, b) = (flat(&grads[p]), flat(&burn_grads[p]));
        let norm = b.iter().map(|x| x * x).sum::<f64>().sqrt();
        let diff = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        eprintln!("plan {p} {plan:?}: gradient {a:?}, burn's {b:?}");
        // Both grips move the object, so both grips' parameters have gradients.
        for h in 0..2 {
            let part = b[5 * h..5 * h + 5]
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                .sqrt();
            assert!(part > 0.0, "plan {p}: grip {h} has no gradient");
        }
        // Measured: 1e-4 of the norm. Rare ReLU flips move a gradient by up to ~1e-3 of it
        // (see the dynamics tests); a missing term moves it by far more.
        assert!(
            diff <= 3e-3 * norm,
            "plan {p}: gradients differ by {diff} against {norm}"
        );
    }
}

/// The sim-in-the-loop objective on a known simulated grip: only `d` is free, and the best of
/// four simulated gaps is the one nearest the known gap.
#[test]
fn simulator_objective_ranks_a_known_grip_first() {
    let mut scene = Scene::default();
    scene.object.particles = 3000;
    let mut sim = Simulator::new(&scene).unwrap();
    let start = block_particles(&sim);
    let tracked_start = sim.mpm().positions();
    sim.run_grips(&[grip_of(&KNOWN)], &mut |_| {}).unwrap();
    let target = block_particles(&sim);
    let world = World::new(&scene, Observe::Gt, 300, 0).unwrap();
    let mut objective = SimObjective::new(world.sim(), &target, 1, CostWeights::default());
    let plans: Vec<Plan> = [0.045f32, 0.03, 0.021, 0.014]
        .iter()
        .map(|&d| vec![[KNOWN[0], KNOWN[1], KNOWN[2], KNOWN[3], d]])
        .collect();
    assert!(objective.screen(&plans).unwrap().is_none());
    // A field fitted to the known grip's tracked motion screens from the simulation's own
    // particles: it puts the known gap first, and an empty field scores every plan as the
    // untouched state.
    let mut field = GripField::empty(FieldGrid::default()).unwrap();
    field
        .add_grip(&KNOWN, &tracked_start, &sim.mpm().positions())
        .unwrap();
    let mut screened = SimObjective::new(world.sim(), &target, 1, CostWeights::default())
        .with_field(Some(field))
        .unwrap();
    let screen = screened.screen(&plans).unwrap().unwrap();
    let first = (0..4)
        .min_by(|&a, &b| screen[a].total_cmp(&screen[b]))
        .unwrap();
    assert_eq!(first, 2, "screen {screen:?}");
    assert_eq!(screened.spent(), 0.0, "the screen runs no simulation");
    let empty = GripField::empty(FieldGrid::default()).unwrap();
    let mut still = SimObjective::new(world.sim(), &target, 1, CostWeights::default())
        .with_field(Some(empty))
        .unwrap();
    let unmoved = still.screen(&plans).unwrap().unwrap();
    assert!(unmoved.windows(2).all(|w| w[0] == w[1]), "{unmoved:?}");
    assert!(screen[2] < unmoved[2], "{screen:?} against {unmoved:?}");
    let costs = objective.costs(&plans).unwrap();
    assert_eq!(objective.spent(), 4.0);
    let best = (0..4)
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
        .unwrap();
    assert_eq!(best, 2, "costs {costs:?}");
    let untouched = Scores::of(&start, &target).unwrap().emd;
    // Two farthest point samples of nearly the same state differ by about the sampling floor
    // (0.9·EMD + 0.1·CD ≈ 0.6 spacings, 4 mm, for two samplings of one solid), so the nearest
    // gap's cost sits near that floor, not near zero: measured 3.7 mm against 5.5 mm untouched.
    assert!(costs[2] < 0.75 * untouched, "{costs:?} against {untouched}");
    assert!(objective.costs_and_gradients(&plans).unwrap().is_none());
}

#[test]
fn a_model_whose_time_step_does_not_divide_a_grip_is_refused() {
    let dir = fixture_dir();
    let (mut model, config) =
        load_model(&dir, &Device::flex().autodiff()).expect("the fixture model");
    model.config.time_step = 3;
    let err = PlanningModel::new(model.clone(), &config, Scene::default().gripper).unwrap_err();
    assert!(err.to_string().contains("does not divide"), "{err}");
    model.config.time_step = 4;
    assert!(PlanningModel::new(model, &config, Scene::default().gripper).is_ok());
}

/// The bowl with a screen: `exact` ranks as the bowl does, otherwise it ranks in reverse.
struct ScreenedBowl {
    bowl: Bowl,
    exact: bool,
    screened: Vec<Plan>,
}

impl Objective for ScreenedBowl {
    fn horizon(&self) -> usize {
        self.bowl.horizon()
    }
    fn costs(&mut self, plans: &[Plan]) -> Result<Vec<f64>> {
        self.bowl.costs(plans)
    }
    fn costs_and_gradients(&mut self, plans: &[Plan]) -> Result<Option<(Vec<f64>, Vec<Plan>)>> {
        self.bowl.costs_and_gradients(plans)
    }
    fn gradient_cost(&self) -> f64 {
        self.bowl.gradient_cost()
    }
    fn spent(&self) -> f64 {
        self.bowl.spent()
    }
    fn predict(&mut self, plan: &Plan) -> Result<Vec<[f32; 3]>> {
        self.bowl.predict(plan)
    }
    fn screen(&mut self, plans: &[Plan]) -> Result<Option<Vec<f64>>> {
        self.screened.extend(plans.iter().cloned());
        let sign = if self.exact { 1.0 } else { -1.0 };
        Ok(Some(
            plans.iter().map(|p| sign * self.bowl.cost(p)).collect(),
        ))
    }
}

/// Random shooting with a screen rolls out only the screen's best candidates, all within the
/// bounds; with a screen that ranks as the objective does it finds the best of all of them,
/// never worse than the uniform samples alone, and an objective without a screen plans as if
/// there were none.
#[test]
fn random_shooting_rolls_out_the_screens_best_candidates() {
    let b = bounds();
    let config = |screen| PlannerConfig {
        kind: PlannerKind::Rs,
        budget: 16.0,
        seed: 5,
        screen,
        ..PlannerConfig::default()
    };
    let uniform = config(0).plan(&mut Bowl::new(optimum()), &b).unwrap();
    assert_eq!(uniform.screened, 0);
    let ignored = config(512).plan(&mut Bowl::new(optimum()), &b).unwrap();
    assert_eq!(
        ignored.plan, uniform.plan,
        "a screen the objective lacks changes nothing"
    );

    let mut exact = ScreenedBowl {
        bowl: Bowl::new(optimum()),
        exact: true,
        screened: Vec::new(),
    };
    let out = config(512).plan(&mut exact, &b).unwrap();
    assert_eq!(out.screened, 512);
    assert_eq!(exact.screened.len(), 512);
    assert_eq!(exact.bowl.seen.len(), 16, "only the budget is rolled out");
    let best_of_all = exact
        .screened
        .iter()
        .map(|p| exact.bowl.cost(p))
        .fold(f64::INFINITY, f64::min);
    assert!((out.cost - best_of_all).abs() < 1e-12);
    assert!(out.cost <= uniform.cost, "{} > {}", out.cost, uniform.cost);
    assert!(out.spent <= 16.0 + 1e-9);
    for plan in &exact.screened {
        for g in plan {
            assert!(b.contains(g, 1e-6), "screened {g:?} outside the bounds");
        }
    }
    // The rolled-out plans are the screen's best 16: a screen that ranks backwards hands over
    // the worst.
    let mut backwards = ScreenedBowl {
        bowl: Bowl::new(optimum()),
        exact: false,
        screened: Vec::new(),
    };
    let worst = config(512).plan(&mut backwards, &b).unwrap();
    assert!(
        worst.cost > uniform.cost,
        "{} <= {}",
        worst.cost,
        uniform.cost
    );
}

/// CEM's first population is the screen's best candidates; without a screen it samples from
/// its initial Gaussian as it always did.
#[test]
fn cem_starts_from_the_screens_best_candidates() {
    let b = bounds();
    let config = |screen| PlannerConfig {
        kind: PlannerKind::Cem,
        budget: 32.0,
        seed: 9,
        screen,
        ..PlannerConfig::default()
    };
    let plain = config(0).plan(&mut Bowl::new(optimum()), &b).unwrap();
    let ignored = config(512).plan(&mut Bowl::new(optimum()), &b).unwrap();
    assert_eq!(
        ignored.plan, plain.plan,
        "a screen the objective lacks changes nothing"
    );
    assert_eq!(ignored.screened, 0);

    let mut exact = ScreenedBowl {
        bowl: Bowl::new(optimum()),
        exact: true,
        screened: Vec::new(),
    };
    let out = config(512).plan(&mut exact, &b).unwrap();
    assert_eq!(out.screened, 512);
    assert!(out.spent <= 32.0 + 1e-9);
    // 4 iterations of 8: the first 8 rolled out are the screen's best 8 of its 512.
    let mut ranked: Vec<f64> = exact.screened.iter().map(|p| exact.bowl.cost(p)).collect();
    ranked.sort_by(f64::total_cmp);
    let mut first: Vec<f64> = exact.bowl.seen[..8]
        .iter()
        .map(|p| exact.bowl.cost(p))
        .collect();
    first.sort_by(f64::total_cmp);
    for (a, b) in first.iter().zip(&ranked[..8]) {
        assert!(
            (a - b).abs() < 1e-12,
            "{first:?} against {:?}",
            &ranked[..8]
        );
    }
    assert!(out.cost <= ranked[0] + 1e-12);
    assert!(out.cost <= plain.cost, "{} > {}", out.cost, plain.cost);
    for plan in &exact.bowl.seen {
        for g in plan {
            assert!(b.contains(g, 1e-6), "{g:?} outside the bounds");
        }
    }
}

/// A grip field fitted to a model's own predictions ranks other grips as the model does: the
/// screen is a cheap stand-in for the rollouts it ranks for.
#[test]
fn a_grip_field_fitted_to_the_model_ranks_grips_as_the_model_does() {
    use rand::SeedableRng;
    let scene = Scene::default();
    let start = block_particles(&Simulator::new(&scene).unwrap());
    let model = fixture_model();
    let bounds = ActionSpace::shaping().bounds(&start).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut sample = |n: usize| -> Vec<Plan> {
        (0..n)
            .map(|_| bounds.plan_of(&Bounds::sample_unit(1, &mut rng)))
            .collect()
    };
    let mut teacher =
        ModelObjective::new(&model, &start, &start, 1, CostWeights::default()).unwrap();
    let mut field = robocraft_dynamics::GripField::empty(Default::default()).unwrap();
    for plan in sample(24) {
        let end = teacher.predict(&plan).unwrap();
        field.add_grip(&plan[0], &start, &end).unwrap();
    }
    let target = teacher.predict(&vec![KNOWN]).unwrap();
    let model = model.clone().with_field(Some(field));
    let mut objective =
        ModelObjective::new(&model, &start, &target, 1, CostWeights::default()).unwrap();
    let plans = sample(48);
    let screen = objective
        .screen(&plans)
        .unwrap()
        .expect("the model has a field");
    let costs = objective.costs(&plans).unwrap();
    let rank = |v: &[f64]| {
        let mut order: Vec<usize> = (0..v.len()).collect();
        order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0f64; v.len()];
        for (k, &i) in order.iter().enumerate() {
            r[i] = k as f64;
        }
        r
    };
    let (rs, rc) = (rank(&screen), rank(&costs));
    let n = rs.len() as f64;
    let mean = (n - 1.0) / 2.0;
    let cov: f64 = rs
        .iter()
        .zip(&rc)
        .map(|(a, b)| (a - mean) * (b - mean))
        .sum();
    let var: f64 = rs.iter().map(|a| (a - mean).powi(2)).sum();
    let rho = cov / var;
    eprintln!("rank correlation of the field's and the model's costs: {rho:.3}");
    assert!(rho > 0.6, "rank correlation {rho:.3}");
}

#[test]
fn finalists_are_the_best_plans_evaluated_each_unlike_the_better_ones() {
    let b = bounds();
    let kinds = [PlannerKind::Rs, PlannerKind::Cem, PlannerKind::RsLbfgs];
    for (kind, separation) in kinds.into_iter().flat_map(|k| [(k, 0.05), (k, 0.3)]) {
        let mut bowl = Bowl::new(optimum());
        let config = PlannerConfig {
            kind,
            budget: 64.0,
            finalists: 4,
            finalist_separation: separation,
            ..PlannerConfig::default()
        };
        let out = config.plan(&mut bowl, &b).unwrap();
        let finalists = &out.finalists;
        assert_eq!(finalists.len(), 4, "{kind:?}");
        // The first is the plan itself; the rest follow by cost, each its own cost.
        assert_eq!((&finalists[0].0, finalists[0].1), (&out.plan, out.cost));
        for w in finalists.windows(2) {
            assert!(w[0].1 <= w[1].1, "{kind:?}");
        }
        for (plan, cost) in finalists {
            assert!((bowl.cost(plan) - cost).abs() < 1e-12, "{kind:?}");
            assert!(
                bowl.seen.contains(plan),
                "{kind:?}: a finalist it never evaluated"
            );
        }
        // Each differs from every better one by more than the separation in some parameter.
        for (i, (later, _)) in finalists.iter().enumerate() {
            for (better, _) in &finalists[..i] {
                let apart = later.iter().zip(better).any(|(g, h)| {
                    let (gu, hu) = (b.to_unit(g), b.to_unit(h));
                    (0..5).any(|k| {
                        let d = (gu[k] - hu[k]).abs();
                        let d = if k == 3 { d.min(1.0 - d) } else { d };
                        d > separation
                    })
                });
                assert!(apart, "{kind:?}: {later:?} too near {better:?}");
            }
        }
    }
    // None are asked for by default.
    let out = PlannerConfig {
        budget: 16.0,
        ..PlannerConfig::default()
    }
    .plan(&mut Bowl::new(optimum()), &b)
    .unwrap();
    assert!(out.finalists.is_empty());
}

#[test]
fn planner_settings_no_planner_can_run_with_are_refused_with_the_field_named() {
    let bad = [
        (
            PlannerConfig {
                budget: 0.5,
                ..PlannerConfig::default()
            },
            "budget",
        ),
        (
            PlannerConfig {
                refine: 0,
                ..PlannerConfig::default()
            },
            "refine",
        ),
        (
            PlannerConfig {
                cem_elite_fraction: 0.0,
                ..PlannerConfig::default()
            },
            "cem_elite_fraction",
        ),
        (
            PlannerConfig {
                finalist_separation: 1.0,
                ..PlannerConfig::default()
            },
            "finalist_separation",
        ),
        (
            PlannerConfig {
                finalist_separation: f32::NAN,
                ..PlannerConfig::default()
            },
            "finalist_separation",
        ),
    ];
    for (config, field) in bad {
        let err = config.validate().unwrap_err();
        match &err {
            PlannerError::Setting { field: named, .. } => assert_eq!(*named, field, "{err}"),
            other => panic!("{field}: refused as {other:?}, not as a setting"),
        }
        assert!(err.to_string().starts_with(field), "{err}");
        let plan = config.plan(&mut Bowl::new(optimum()), &bounds());
        assert!(plan.is_err(), "{field}: planned anyway");
    }
    assert!(PlannerConfig::default().validate().is_ok());
}
