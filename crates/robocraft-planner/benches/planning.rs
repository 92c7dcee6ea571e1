//! Planning speed: rollouts of the shipped model (or the model folder in `ROBOCRAFT_MODEL`, read
//! from the repository root) through whole grips, forward and with gradients (by the direct path
//! and by burn's autodiff), and one default plan. Prints JSON; `forward_rollouts_per_s` is whole
//! one-grip forward rollouts a second at the largest batch.
//! `cargo bench -p robocraft-planner [-- PART]`.

use std::path::Path;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use robocraft_dynamics::burn::prelude::Device;
use robocraft_dynamics::direct::Taping;
use robocraft_dynamics::{load_model, GripField};
use robocraft_planner::{
    ActionSpace, Bounds, CostWeights, ModelObjective, Objective, Plan, Planner, PlannerConfig,
    PlanningModel,
};
use robocraft_shapes::{build_target, TargetParams};
use robocraft_sim::Scene;
use robocraft_world::{Observe, World};

/// Recorded frames of one grip in the default scene.
fn scene_frames() -> usize {
    let g = Scene::default().gripper;
    g.close_frames + g.open_frames
}

fn main() {
    // The binary's allocator settings (robocraft's main): freed pages are kept, not returned.
    // SAFETY: mallopt only sets allocator tunables; no other thread exists yet.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
    // `cargo bench` runs in the package's folder, so a relative folder is read from the
    // repository root, where the README's commands are typed.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::var_os("ROBOCRAFT_MODEL")
        .map_or_else(|| root.join("models/default"), |d| root.join(d));
    let device = Device::flex().autodiff();
    let (model, config) = load_model(&dir, &device).expect("the model folder");
    eprintln!(
        "model {}: time step {}, width {}, {} model steps a grip",
        dir.display(),
        config.gnn.time_step,
        config.gnn.hidden,
        (scene_frames() / config.gnn.time_step.max(1))
    );
    let scene = Scene::default();
    let planning =
        PlanningModel::new(model, &config, scene.gripper.clone()).expect("a planning model");
    let through_burn = planning.clone().through_burn();
    let world = World::new(&scene, Observe::Gt, 300, 0).expect("world");
    let start = world.true_particles().expect("particles");
    let target = build_target("C", &TargetParams::default()).expect("target");
    let bounds = ActionSpace::default().bounds(&start).expect("bounds");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut report = serde_json::Map::new();
    // `cargo bench` passes `--bench`; the first other argument picks a part.
    let only = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with("--"))
        .unwrap_or_default();
    for horizon in [1usize, 2] {
        let plans: Vec<_> = (0..64)
            .map(|_| bounds.plan_of(&Bounds::sample_unit(horizon, &mut rng)))
            .collect();
        let mut objective = ModelObjective::new(
            &planning,
            &start,
            &target.points,
            horizon,
            CostWeights::default(),
        )
        .expect("objective");
        if only.is_empty() || only == "forward" {
            for batch in [1usize, 4, 16, 64] {
                objective.batch = batch;
                let t = Instant::now();
                objective.costs(&plans[..batch.max(4)]).expect("costs");
                let per = t.elapsed().as_secs_f64() / batch.max(4) as f64;
                eprintln!("horizon {horizon}, forward batch {batch}: {per:.4} s per plan");
                report.insert(format!("forward_h{horizon}_b{batch}_s"), per.into());
                if horizon == 1 && batch == 64 {
                    report.insert("forward_rollouts_per_s".into(), (1.0 / per).into());
                }
            }
        }
        if only.is_empty() || only == "gradient" {
            // The direct path (the shipped model's), then burn's autodiff end to end.
            for (path, model) in [("direct", &planning), ("burn", &through_burn)] {
                let mut objective = ModelObjective::new(
                    model,
                    &start,
                    &target.points,
                    horizon,
                    CostWeights::default(),
                )
                .expect("objective");
                objective.gradient_batch = 4;
                // The second call, as a planner's later ones: the first also pays for the
                // fresh memory its tapes take (page faults), which the allocator then keeps.
                let mut per = 0.0;
                for _ in 0..2 {
                    let t = Instant::now();
                    objective
                        .costs_and_gradients(&plans[..4])
                        .expect("gradients");
                    per = t.elapsed().as_secs_f64() / 4.0;
                }
                eprintln!("horizon {horizon}, gradient batch 4 ({path}): {per:.3} s per plan");
                report.insert(format!("gradient_{path}_h{horizon}_b4_s"), per.into());
            }
        }
    }
    if only.is_empty() || only == "tape" {
        // The direct path's tapes for the gradients of one grip's inputs, batch 4: the full
        // tape (training's) against the planner's, which keeps only ReLU masks of the relation
        // encoder. The second call of each.
        let direct = planning
            .engine()
            .host()
            .expect("the model runs on the host path");
        let plans: Vec<f32> = (0..4)
            .flat_map(|_| bounds.plan_of(&Bounds::sample_unit(1, &mut rng))[0])
            .collect();
        let params = robocraft_dynamics::burn::prelude::Tensor::<1>::from_floats(
            plans.as_slice(),
            &planning.plain.device(),
        )
        .reshape([4, 5]);
        let tool = planning.grip_tool(&planning.plain, &params, 0);
        let [b, frames, m, _] = tool.dims();
        let tool = robocraft_dynamics::to_points(&tool.reshape([b * frames, m, 3]));
        let his = planning.plain.config.n_his;
        let past: Vec<[f32; 3]> = (0..b * his).flat_map(|_| start.iter().copied()).collect();
        let steps = frames - his;
        let g: Vec<Vec<[f32; 3]>> = (0..steps)
            .map(|_| vec![[1.0; 3]; b * start.len()])
            .collect();
        for (name, light) in [("full", false), ("inputs", true)] {
            let (mut per, mut bytes) = (0.0, 0);
            for _ in 0..2 {
                let t = Instant::now();
                let taping = if light {
                    Taping::Inputs
                } else {
                    Taping::Weights
                };
                let tape = direct.rollout_taping(b, &past, &tool, steps, taping);
                let inputs = direct.rollout_input_gradients(&tape, &g);
                assert_eq!(inputs.tool.len(), tool.len());
                per = t.elapsed().as_secs_f64();
                bytes = tape.bytes();
            }
            let gib = bytes as f64 / (1u64 << 30) as f64;
            eprintln!("one grip, batch 4, {name} tape: {gib:.2} GiB, {per:.3} s forward and back");
            report.insert(format!("tape_{name}_gib"), gib.into());
            report.insert(format!("tape_{name}_s"), per.into());
        }
    }
    if only.is_empty() || only == "plan" {
        let planner = PlannerConfig::default();
        for (path, model) in [("direct", &planning), ("burn", &through_burn)] {
            let mut objective =
                ModelObjective::new(model, &start, &target.points, 2, CostWeights::default())
                    .expect("objective");
            let outcome = planner.plan(&mut objective, &bounds).expect("plan");
            eprintln!(
                "default plan ({}, budget {}, gradients by {path}): {:.1} s, cost {:.4} m",
                planner.kind.name(),
                planner.budget,
                outcome.seconds,
                outcome.cost
            );
            let key = match path {
                "direct" => "default_plan_s".to_string(),
                _ => format!("default_plan_{path}_s"),
            };
            report.insert(key, outcome.seconds.into());
        }
    }
    if only == "screen" {
        screen_quality(&planning, &dir, &start, &mut rng, &mut report);
    }
    let _ = rng.random::<u8>();
    println!("{}", serde_json::Value::Object(report));
}

/// Ranks of `v`, 0 for the smallest.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    for (rank, &i) in order.iter().enumerate() {
        r[i] = rank as f64;
    }
    r
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// How well the grip field ranks two-grip plans from the untouched block for the model: over
/// 1024 uniform plans of the shaping action space toward three targets, the rank correlation of
/// the field's and the model's costs, and the model's best cost among 128 uniform plans (what
/// random shooting rolls out) against among the field's best 128 of the 1024.
fn screen_quality(
    planning: &PlanningModel,
    dir: &Path,
    start: &[[f32; 3]],
    rng: &mut rand_chacha::ChaCha8Rng,
    report: &mut serde_json::Map<String, serde_json::Value>,
) {
    let field = GripField::load(dir)
        .expect("the grip field")
        .expect("the model folder has a grip field (`robocraft field`)");
    let planning = planning.clone().with_field(Some(field));
    let bounds = ActionSpace::shaping().bounds(start).expect("bounds");
    let (n, k) = (1024usize, 128usize);
    for name in ["C", "E", "Z"] {
        let target = build_target(name, &TargetParams::default()).expect("target");
        let plans: Vec<Plan> = (0..n)
            .map(|_| bounds.plan_of(&Bounds::sample_unit(2, rng)))
            .collect();
        let mut objective =
            ModelObjective::new(&planning, start, &target.points, 2, CostWeights::default())
                .expect("objective");
        let t = Instant::now();
        let screen = objective.screen(&plans).expect("screen").expect("a field");
        let screen_s = t.elapsed().as_secs_f64();
        let model = objective.costs(&plans).expect("costs");
        let rho = pearson(&ranks(&screen), &ranks(&model));
        let mut by_screen: Vec<usize> = (0..n).collect();
        by_screen.sort_by(|&a, &b| screen[a].total_cmp(&screen[b]));
        let best = |idx: &mut dyn Iterator<Item = usize>| {
            idx.map(|i| model[i]).fold(f64::INFINITY, f64::min)
        };
        let uniform = best(&mut (0..k));
        let screened = best(&mut by_screen.iter().copied().take(k));
        let overall = best(&mut (0..n));
        let now = objective
            .costs(&[vec![[0.0, 0.0, 0.2, 0.0, 0.06]; 2]])
            .expect("cost")[0];
        eprintln!(
            "{name}: screen of {n} plans {screen_s:.2} s; rank correlation {rho:.3}; model's best \
             of {k} uniform {uniform:.5} m, of the field's best {k} {screened:.5} m, of all {n} \
             {overall:.5} m (a grip in the air: {now:.5} m)"
        );
        report.insert(format!("screen_{name}_rho"), rho.into());
        report.insert(format!("screen_{name}_s"), screen_s.into());
        report.insert(format!("screen_{name}_best_uniform"), uniform.into());
        report.insert(format!("screen_{name}_best_screened"), screened.into());
        report.insert(format!("screen_{name}_best_all"), overall.into());
    }
}
