//! The direct path against burn: values, gradients, thread-count independence.

use burn::module::ParamId;
use burn::optim::GradientsParams;
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use robocraft_dynamics::loss::set_losses;
use robocraft_dynamics::{from_points, to_points, LossKind};

mod common;
use common::*;

/// Burn's rollout of two graphs (one pinched, one with the fingers far off, so gated still) for
/// three steps, and its gradients of a probe of the predicted states, set beside the direct path's.
///
/// The predictions agree to rounding. The gradients agree to 1e-5–1e-7 of their norm, unless
/// one of the ~10⁷ pre-activations lies within rounding of zero and takes the other side of its
/// ReLU in one of the two. That moves a tensor's gradient by up to 1e-3 of its norm (seen: 2e-5
/// to 7e-4 over probe seeds). A missing or wrong term moves it by far more.
///
/// `turn` (rad) turns the whole scene about a vertical axis first: for a grip-frame model the
/// paths then turn it back differently (burn through a frame that is a tensor function of the
/// tool, the direct path with the frame's gradient written out).
///
/// `relation_width` narrows the relation encoder below the hidden width.
fn direct_against_burn(
    object_history: bool,
    relation_layers: usize,
    relation_width: Option<usize>,
    grip_frame: bool,
    turn: f32,
) {
    use robocraft_dynamics::direct::{burn_params, DirectModel, Taping};
    let device = Device::flex().autodiff();
    let mut model = lively_model(&device, 11);
    model.config.object_history = object_history;
    model.config.relation_layers = relation_layers;
    model.config.relation_width = relation_width;
    model.config.grip_frame = grip_frame;
    model.gnn = seeded_gnn(&model.config, &device, 11);
    assert_eq!(model.gnn.relation_encoder.layers.len(), relation_layers);
    let [code_in, _] = model.gnn.relation_code.weight.val().dims();
    assert_eq!(code_in, model.config.relation_hidden());
    let config = model.config.clone();
    let (his, steps, b) = (config.n_his, 3, 2);
    let (_, points) = pinch();
    let m = points[0].len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut past = Vec::new();
    let mut tool = Vec::new();
    for g in 0..b {
        let object = block(20 + g as u64);
        for _ in 0..his {
            past.extend(object.iter().map(|p| {
                [
                    p[0] + rng.random_range(-1e-3..1e-3),
                    p[1] + rng.random_range(-1e-3..1e-3),
                    p[2],
                ]
            }));
        }
        let far = if g == 1 { 0.3 } else { 0.0 };
        for frame in &points[20 - his + 1..20 + steps + 1] {
            tool.extend(frame.iter().map(|p| [p[0] + far, p[1], p[2]]));
        }
    }
    let (sin, cos) = turn.sin_cos();
    let turned = |p: &mut [f32; 3]| {
        let (x, y) = (p[0] - 0.01, p[1] + 0.02);
        *p = [cos * x - sin * y + 0.01, sin * x + cos * y - 0.02, p[2]];
    };
    past.iter_mut().for_each(turned);
    tool.iter_mut().for_each(turned);
    let n = past.len() / (b * his);
    let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let past_t = Tensor::<1>::from_floats(flat(&past).as_slice(), &device).reshape([b, his, n, 3]);
    let tool_t =
        Tensor::<1>::from_floats(flat(&tool).as_slice(), &device).reshape([b, his + steps, m, 3]);
    let weights: Vec<f32> = (0..b * n * 3)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let weights_t = Tensor::<1>::from_floats(weights.as_slice(), &device).reshape([b, n, 3]);

    let (past_t, tool_t) = (past_t.require_grad(), tool_t.require_grad());
    let (pred, relations) = model.rollout(past_t.clone(), tool_t.clone(), steps);
    assert!(relations.iter().all(|r| r.contact == vec![true, false]));
    let grads = probe(&pred, &weights_t).backward();
    let burn_inputs = [past_t.grad(&grads), tool_t.grad(&grads)].map(|g| {
        let g = g.expect("an input gradient");
        g.into_data().try_to_vec::<f32>().unwrap()
    });
    let grads = GradientsParams::from_grads(grads, &model.gnn);
    let burn_grads = burn_params(&model.gnn, Some(&grads));

    let direct = DirectModel::from_model(&model);
    let tape = direct.rollout(b, &past, &tool, steps);
    for (k, p) in pred.iter().enumerate() {
        let ours = &tape.predictions[k];
        let worst = to_points(p)
            .iter()
            .zip(ours)
            .flat_map(|(a, b)| (0..3).map(move |i| (a[i] - b[i]).abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-6, "step {k}: predictions differ by {worst} m");
    }
    let g_pred: Vec<Vec<[f32; 3]>> = (0..steps)
        .map(|_| {
            weights
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        })
        .collect();
    let ours = direct.rollout_backward(&tape, &g_pred).params(&model.gnn);
    assert_gradients_close(&ours, &burn_grads);

    // The inputs' gradients, which a planner follows to the grip: the tool's through the
    // relations, floor proximity and history, the object's through its positions (and history).
    let inputs = direct.rollout_input_gradients(&tape, &g_pred);
    for (name, ours, theirs) in [
        ("object_past", &inputs.past, &burn_inputs[0]),
        ("tool", &inputs.tool, &burn_inputs[1]),
    ] {
        let ours: Vec<f32> = ours.iter().flatten().copied().collect();
        assert_close(name, &ours, theirs);
    }

    // The planner's tape keeps only the relation encoder's ReLU masks (here 0.25 of the bytes):
    // the same predictions and input gradients to the bit, and no weight gradients.
    let light = direct.rollout_taping(b, &past, &tool, steps, Taping::Inputs);
    assert_eq!(light.predictions, tape.predictions);
    // A forward-only rollout (a planner's screening) keeps no ReLU record at all.
    let forward = direct.rollout_taping(b, &past, &tool, steps, Taping::Nothing);
    assert_eq!(forward.predictions, tape.predictions);
    // The relation encoder's activations are what the light tape drops: with one layer there
    // is less of them to drop, and less again when it is narrow.
    let saving = match (relation_layers, relation_width) {
        (_, Some(_)) => 1,
        (3.., None) => 3,
        _ => 2,
    };
    assert!(
        light.bytes() * saving < tape.bytes(),
        "the input-only tape holds {} bytes against {}",
        light.bytes(),
        tape.bytes()
    );
    let light_inputs = direct.rollout_input_gradients(&light, &g_pred);
    assert_eq!(light_inputs.past, inputs.past);
    assert_eq!(light_inputs.tool, inputs.tool);
    let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        direct.rollout_backward(&light, &g_pred)
    }));
    assert!(
        refused.is_err(),
        "weight gradients from a tape without them"
    );
}

/// Each parameter's gradient within 3e-3 of the norm of burn's (see [`direct_against_burn`]).
fn assert_gradients_close(ours: &[(ParamId, Vec<f32>)], burn: &[(ParamId, Vec<f32>)]) {
    assert_eq!(ours.len(), burn.len());
    for (i, ((id_a, a), (id_b, g))) in ours.iter().zip(burn).enumerate() {
        assert_eq!(id_a, id_b, "parameter {i}: order");
        assert_close(&format!("parameter {i}"), a, g);
    }
}

/// `ours` within 3e-3 of the norm of `burn`'s gradient, which is not zero.
fn assert_close(name: &str, ours: &[f32], burn: &[f32]) {
    assert_eq!(ours.len(), burn.len(), "{name}: size");
    let norm = burn.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let diff = ours
        .iter()
        .zip(burn)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(norm > 0.0, "{name}: burn's gradient is zero");
    assert!(
        diff <= 3e-3 * norm,
        "{name}: gradients differ by {diff} against a norm of {norm}"
    );
}

#[test]
fn direct_rollout_matches_burn_in_values_and_gradients() {
    direct_against_burn(false, 3, None, false, 0.0);
}

#[test]
fn direct_rollout_matches_burn_with_a_one_layer_relation_encoder() {
    direct_against_burn(false, 1, None, false, 0.0);
}

#[test]
fn direct_rollout_matches_burn_with_a_narrow_relation_encoder() {
    direct_against_burn(false, 1, Some(16), false, 0.0);
    direct_against_burn(false, 2, Some(8), true, 0.4);
}

#[test]
fn direct_rollout_matches_burn_with_object_history() {
    direct_against_burn(true, 3, None, false, 0.0);
}

#[test]
fn direct_rollout_matches_burn_in_the_grip_frame() {
    // The tool's gradient includes the part that turns the frame: without it the two differ.
    direct_against_burn(false, 1, None, true, 0.9);
}

/// A lively grip-frame model of the shipped architecture (one relation layer), weights from `seed`.
fn grip_frame_model(device: &Device, seed: u64) -> robocraft_dynamics::DynamicsModel {
    let mut model = lively_model(device, seed);
    model.config.relation_layers = 1;
    model.config.grip_frame = true;
    model.gnn = seeded_gnn(&model.config, device, seed);
    model
}

/// burn's rollout of one graph from host points: `past` `[n_his, N]`, `tool` `[n_his + steps, M]`.
fn burn_rollout(
    model: &robocraft_dynamics::DynamicsModel,
    past: &[[f32; 3]],
    tool: &[[f32; 3]],
    steps: usize,
) -> Vec<Vec<[f32; 3]>> {
    let device = model.device();
    let his = model.config.n_his;
    let (n, m) = (past.len() / his, tool.len() / (his + steps));
    let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let tensor = |v: &[[f32; 3]], frames: usize, k: usize| {
        Tensor::<1>::from_floats(flat(v).as_slice(), &device).reshape([1, frames, k, 3])
    };
    let (predictions, _) = model.rollout(tensor(past, his, n), tensor(tool, his + steps, m), steps);
    predictions.iter().map(to_points).collect()
}

/// A grip-frame model predicts the same for every orientation of a scene: turned inputs give
/// the turned prediction, by either path.
#[test]
fn a_grip_frame_model_turns_with_its_scene() {
    use robocraft_dynamics::direct::DirectModel;
    let device = Device::flex();
    let model = grip_frame_model(&device, 11);
    let (his, steps) = (model.config.n_his, 4);
    let (_, points) = pinch();
    let object = block(20);
    let scene = |angle: f32| {
        let (sin, cos) = angle.sin_cos();
        let turn = move |p: &[f32; 3]| [cos * p[0] - sin * p[1], sin * p[0] + cos * p[1], p[2]];
        let past: Vec<[f32; 3]> = (0..his).flat_map(|_| object.iter().map(turn)).collect();
        let tool: Vec<[f32; 3]> = points[20 - his + 1..20 + steps + 1]
            .iter()
            .flat_map(|f| f.iter().map(turn))
            .collect();
        (past, tool, turn)
    };
    let direct = DirectModel::from_model(&model);
    let (past, tool, _) = scene(0.0);
    let still = direct.predict(1, &past, &tool, steps);
    let moved = still[steps - 1]
        .iter()
        .zip(&object)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-4, "the pinch moves the block ({moved} m)");
    for angle in [0.5f32, 2.0, -2.8] {
        let (past, tool, turn) = scene(angle);
        let host = direct.predict(1, &past, &tool, steps);
        let burn = burn_rollout(&model, &past, &tool, steps);
        for k in 0..steps {
            for ((h, b), s) in host[k].iter().zip(&burn[k]).zip(&still[k]) {
                let expected = turn(s);
                for a in 0..3 {
                    assert!(
                        (h[a] - expected[a]).abs() < 2e-6,
                        "turned {angle} rad, step {k}: host {h:?} against {expected:?}"
                    );
                    assert!(
                        (b[a] - expected[a]).abs() < 2e-6,
                        "burn {b:?} against {expected:?}"
                    );
                }
            }
        }
    }
}

/// Where a grip's fingers share a vertical at its first frame there is no direction to turn
/// to: both paths then predict without a turn, as the same weights outside the grip frame do.
#[test]
fn a_grip_frame_without_a_direction_is_no_turn_on_both_paths() {
    use robocraft_dynamics::direct::DirectModel;
    let device = Device::flex();
    let model = grip_frame_model(&device, 12);
    let (his, steps) = (model.config.n_his, 3);
    let k = model.config.tool_points_per_finger();
    let (_, points) = pinch();
    let object = block(21);
    let past: Vec<[f32; 3]> = (0..his).flat_map(|_| object.iter().copied()).collect();
    let mut frames = points[20 - his + 1..20 + steps + 1].to_vec();
    // Finger 1 on finger 0's vertical, 1 cm higher.
    let lifted: Vec<[f32; 3]> = frames[0][..k]
        .iter()
        .map(|p| [p[0], p[1], p[2] + 0.01])
        .collect();
    frames[0][k..2 * k].copy_from_slice(&lifted);
    let tool: Vec<[f32; 3]> = frames.concat();
    let host = DirectModel::from_model(&model).predict(1, &past, &tool, steps);
    let mut world = model.clone();
    world.config.grip_frame = false;
    let plain = DirectModel::from_model(&world).predict(1, &past, &tool, steps);
    assert_eq!(host, plain, "the host path turns by no angle");
    let burn = burn_rollout(&model, &past, &tool, steps);
    let moved = plain[steps - 1]
        .iter()
        .zip(&object)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-4, "the grip moves the block ({moved} m)");
    for (kk, burn_k) in burn.iter().enumerate() {
        for (b, h) in burn_k.iter().zip(&plain[kk]) {
            for a in 0..3 {
                assert!(
                    b[a].is_finite() && (b[a] - h[a]).abs() < 2e-6,
                    "step {kk}: burn {b:?} against {h:?}"
                );
            }
        }
    }
}

#[test]
fn direct_training_loss_and_gradients_match_burn() {
    use robocraft_dynamics::direct::{burn_params, loss_and_gradients};
    let device = Device::flex().autodiff();
    let model = lively_model(&device, 3);
    let config = model.config.clone();
    let (his, steps) = (config.n_his, 2);
    let (_, points) = pinch();
    let object = block(8);
    let past: Vec<f32> = (0..his)
        .flat_map(|_| object.iter().flatten().copied())
        .collect();
    let tool: Vec<f32> = points[20 - his + 1..20 + steps + 1]
        .iter()
        .flat_map(|f| f.iter().flatten().copied())
        .collect();
    let (n, m) = (object.len(), points[0].len());
    let past = Tensor::<1>::from_floats(past.as_slice(), &device).reshape([1, his, n, 3]);
    let tool = Tensor::<1>::from_floats(tool.as_slice(), &device).reshape([1, his + steps, m, 3]);
    let targets: Vec<Tensor<3>> = (0..steps)
        .map(|k| {
            let moved: Vec<[f32; 3]> = block(30 + k as u64)
                .iter()
                .map(|p| [p[0] * 0.95, p[1] * 1.05, p[2]])
                .collect();
            from_points(&[&moved], &device)
        })
        .collect();
    // The paper's loss, and the one that uses the simulator's correspondence.
    for kind in [LossKind::Mixed, LossKind::Tracked] {
        let (pred, _) = model.rollout(past.clone(), tool.clone(), steps);
        let mut loss = Tensor::<1>::zeros([1], &device);
        for (p, t) in pred.into_iter().zip(&targets) {
            loss = loss + set_losses(p, t.clone(), true).unwrap().combined(kind);
        }
        let burn_value = f64::from(loss.clone().into_scalar::<f32>());
        let burn_grads = GradientsParams::from_grads(loss.backward(), &model.gnn);
        let (value, grads) =
            loss_and_gradients(&model, &past, &tool, &targets, kind, true).unwrap();
        assert!(
            (value - burn_value).abs() <= 1e-6 * burn_value,
            "{kind:?}: loss {value} against burn's {burn_value}"
        );
        assert_gradients_close(
            &burn_params(&model.gnn, Some(&grads)),
            &burn_params(&model.gnn, Some(&burn_grads)),
        );
    }
}

#[test]
fn direct_gradients_do_not_depend_on_the_thread_count() {
    use robocraft_dynamics::direct::DirectModel;
    let device = Device::flex();
    let model = lively_model(&device, 4);
    let his = model.config.n_his;
    let (_, points) = pinch();
    let object = block(2);
    let past: Vec<[f32; 3]> = (0..his).flat_map(|_| object.clone()).collect();
    let tool: Vec<[f32; 3]> = points[20 - his + 1..20 + 3].concat();
    let direct = DirectModel::from_model(&model);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let tape = direct.rollout(1, &past, &tool, 2);
            let g = tape.predictions.clone();
            let grads = direct.rollout_backward(&tape, &g).params(&model.gnn);
            (tape.predictions.clone(), grads)
        })
    };
    let (p1, g1) = run(1);
    let (p3, g3) = run(3);
    assert_eq!(p1, p3, "predictions");
    for (i, ((_, a), (_, b))) in g1.iter().zip(&g3).enumerate() {
        assert!(
            a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "parameter {i}"
        );
    }
}

/// A forward-only prediction of a batch carries each graph through all its steps on one thread:
/// the same states, to the bit, as the batch rolled out together (every row of a layer is the
/// same dot products whatever the other rows are; a graph's relations are its own).
#[test]
fn graphwise_prediction_equals_the_batched_rollout_to_the_bit() {
    use robocraft_dynamics::direct::{DirectModel, Taping};
    let device = Device::flex();
    let model = lively_model(&device, 12);
    let config = model.config.clone();
    let (his, steps, b) = (config.n_his, 4, 6);
    let (_, points) = pinch();
    let mut past = Vec::new();
    let mut tool = Vec::new();
    for g in 0..b {
        let object = block(30 + g as u64);
        for _ in 0..his {
            past.extend_from_slice(&object);
        }
        // Graphs pinched at different places, one far off (gated still).
        let shift = if g == b - 1 { 0.3 } else { 0.002 * g as f32 };
        for frame in &points[20 - his + 1..20 + steps + 1] {
            tool.extend(frame.iter().map(|p| [p[0] + shift, p[1] - shift, p[2]]));
        }
    }
    let direct = DirectModel::from_model(&model);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let (graphwise, together) = pool.install(|| {
        (
            direct.predict(b, &past, &tool, steps),
            direct
                .rollout_taping(b, &past, &tool, steps, Taping::Nothing)
                .predictions,
        )
    });
    assert_eq!(graphwise, together);
    let n = past.len() / (b * his);
    let moved = |g: usize| {
        graphwise[steps - 1][g * n..(g + 1) * n]
            .iter()
            .zip(&past[(g * his + his - 1) * n..(g * his + his) * n])
            .any(|(a, b)| a != b)
    };
    assert!((0..b - 1).all(moved), "every pinched graph moves");
    assert!(!moved(b - 1), "the graph without contact is held still");
}
