//! Gradients against finite differences, learning a known motion, model folders.

use burn::module::Param;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use robocraft_dynamics::config::ModelConfig;
use robocraft_dynamics::loss::set_losses;
use robocraft_dynamics::tools::{grip_tool_trajectory, ToolPoints};
use robocraft_dynamics::{
    from_points, load_model, save_model, to_points, DynamicsModel, Gnn, GnnConfig, LossKind,
    TrainConfig,
};
use robocraft_sim::{FingerSpec, GripperSpec};

mod common;
use common::*;

#[test]
fn differentiable_trajectory_equals_the_simulators() {
    let device = Device::flex();
    let config = GnnConfig::default();
    let tools = ToolPoints::new(&config, &fingers());
    let (grip, reference) = pinch();
    let params = Tensor::<1>::from_floats([grip.x, grip.y, grip.z, grip.rz, grip.d], &device)
        .reshape([1, 5]);
    let traj = grip_tool_trajectory(params, &tools, &GripperSpec::default(), &fingers());
    let [_, frames, m, _] = traj.dims();
    assert_eq!(frames, reference.len());
    assert_eq!(m, tools.len());
    let values: Vec<f32> = traj.into_data().try_to_vec::<f32>().unwrap();
    let mut worst = 0.0f32;
    for (j, frame) in reference.iter().enumerate() {
        for (k, p) in frame.iter().enumerate() {
            for a in 0..3 {
                worst = worst.max((values[(j * m + k) * 3 + a] - p[a]).abs());
            }
        }
    }
    assert!(worst < 2e-6, "largest difference {worst} m");
}

#[test]
fn grip_gradients_match_finite_differences() {
    // Two rollout steps on the graph the analytic pass built, so the prediction is a smooth
    // function of the grip; the graph's dependence on positions is discrete by design.
    let device = Device::flex().autodiff();
    let model = lively_model(&device, 3);
    let object: Vec<[f32; 3]> = block(1).into_iter().take(100).collect();
    let (grip, _) = pinch();
    let base = [grip.x, grip.y, grip.z, grip.rz, grip.d];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let w: Vec<f32> = (0..300).map(|_| rng.random_range(-1.0..1.0)).collect();
    let weights = Tensor::<1>::from_floats(w.as_slice(), &device).reshape([1, 100, 3]);
    let params = Tensor::<1>::from_floats(base, &device)
        .reshape([1, 5])
        .require_grad();
    let (states, relations) = rollout_with_relations(&model, params.clone(), &object, 2, None);
    let grads = probe(&states, &weights).backward();
    let analytic: Vec<f32> = params
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let plain = model.valid();
    let inner = device.clone().inner();
    for (i, name, h) in [
        (0, "x", 1e-4f32),
        (1, "y", 1e-4),
        (2, "z", 1e-4),
        (3, "rz", 1e-3),
        (4, "d", 1e-4),
    ] {
        let f = |delta: f32| {
            let mut p = base;
            p[i] += delta;
            let t = Tensor::<1>::from_floats(p, &inner).reshape([1, 5]);
            let (states, _) = rollout_with_relations(&plain, t, &object, 2, Some(&relations));
            probe_host(&states, &w)
        };
        let a = analytic[i] as f64;
        close(name, a, central_difference(&f, h, a), 1e-3);
    }
}

#[test]
fn parameter_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let model = lively_model(&device, 4);
    let object: Vec<[f32; 3]> = block(2).into_iter().take(100).collect();
    let (grip, _) = pinch();
    let params = Tensor::<1>::from_floats([grip.x, grip.y, grip.z, grip.rz, grip.d], &device)
        .reshape([1, 5]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
    let w: Vec<f32> = (0..300).map(|_| rng.random_range(-1.0..1.0)).collect();
    let weights = Tensor::<1>::from_floats(w.as_slice(), &device).reshape([1, 100, 3]);
    let (states, relations) = rollout_with_relations(&model, params.clone(), &object, 2, None);
    let grads = probe(&states, &weights).backward();
    let grad_of = |t: Tensor<2>| -> Vec<f32> {
        t.grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    let bias = model.gnn.predictor.layers[2].bias.as_ref().unwrap().val();
    let g_bias: Vec<f32> = bias
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let g_enc = grad_of(model.gnn.node_encoder.layers[0].weight.val());
    let g_rel = grad_of(model.gnn.relation_encoder.layers[0].weight.val());
    let hidden = model.config.hidden;

    let plain = model.valid();
    let inner = device.clone().inner();
    let inner_params = params.inner();
    let value = |gnn: Gnn| -> f64 {
        let m = DynamicsModel::new(gnn, plain.config.clone(), plain.normalization.clone());
        let (states, _) =
            rollout_with_relations(&m, inner_params.clone(), &object, 2, Some(&relations));
        probe_host(&states, &w)
    };
    // The predictor's output bias, x component.
    let f = |delta: f32| {
        let mut g = plain.gnn.clone();
        let b = g.predictor.layers[2].bias.as_ref().unwrap().val();
        let bump = Tensor::<1>::from_floats([delta, 0.0, 0.0], &inner);
        g.predictor.layers[2].bias = Some(Param::from_tensor(b + bump));
        value(g)
    };
    let a = g_bias[0] as f64;
    close("predictor bias", a, central_difference(&f, 1e-2, a), 1e-4);
    // A weight of the node encoder (row 2: floor proximity) and of the relation encoder (row 3:
    // the offset's x), each on hidden unit 5.
    let weight_bump = |which: usize, row: usize, col: usize| {
        let (plain, inner, value) = (&plain, &inner, &value);
        move |delta: f32| {
            let mut g = plain.gnn.clone();
            let layer = if which == 0 {
                &mut g.node_encoder.layers[0]
            } else {
                &mut g.relation_encoder.layers[0]
            };
            let wt = layer.weight.val();
            let mut bump = vec![0.0f32; wt.dims()[0] * hidden];
            bump[row * hidden + col] = delta;
            let bump = Tensor::<1>::from_floats(bump.as_slice(), inner).reshape(wt.dims());
            layer.weight = Param::from_tensor(wt + bump);
            value(g)
        }
    };
    let a = g_enc[2 * hidden + 5] as f64;
    close(
        "node encoder weight",
        a,
        central_difference(&weight_bump(0, 2, 5), 1e-2, a),
        1e-4,
    );
    let a = g_rel[3 * hidden + 5] as f64;
    close(
        "relation encoder weight",
        a,
        central_difference(&weight_bump(1, 3, 5), 1e-2, a),
        1e-4,
    );
}

#[test]
fn learns_a_rigid_translation_by_the_tool() {
    // A small block (60 particles in 1.6 × 1.6 × 1.2 cm, within two relations of the finger everywhere) moves
    // with finger 0, 0.8 mm a step along the finger's motion, +x or −x; finger 1 is far away.
    let device = Device::flex().autodiff();
    let config = GnnConfig::default();
    let mut model = model(&device, 5);
    let object: Vec<[f32; 3]> = block(3)
        .iter()
        .take(60)
        .map(|p| [p[0] * 0.27, p[1] * 0.27, p[2] * 0.48])
        .collect();
    let tools = ToolPoints::new(&config, &fingers());
    let his = config.n_his;
    let step = 0.0008f32;
    let mut optimizer = AdamConfig::new().init();
    let half = 0.5 * FingerSpec::default().length;
    let sample = |sign: f32| {
        let tool: Vec<Vec<[f32; 3]>> = (0..=his)
            .map(|j| {
                let s = sign * step * (j as f32 - his as f32 + 1.0);
                let near = [-0.0195 + s, 0.0, half + 0.001, 1.0, 0.0, 0.0, 0.0];
                let far = [0.2, 0.0, half + 0.001, 1.0, 0.0, 0.0, 0.0];
                tools.place(&[near, far]).unwrap()
            })
            .collect();
        let target: Vec<[f32; 3]> = object
            .iter()
            .map(|p| [p[0] + sign * step, p[1], p[2]])
            .collect();
        (tool, target)
    };
    let batch = |dev: &Device| {
        let (tp, tt) = sample(1.0);
        let (tm, tn) = sample(-1.0);
        let tool_sets: Vec<&[[f32; 3]]> =
            tp.iter().chain(tm.iter()).map(|v| v.as_slice()).collect();
        let m = tools.len();
        let tool = from_points(&tool_sets, dev).reshape([2, his + 1, m, 3]);
        let obj = from_points(&[&object], dev).reshape([1, 1, object.len(), 3]);
        let past = Tensor::cat(vec![Tensor::cat(vec![obj; his], 1); 2], 0);
        let target = from_points(&[&tt, &tn], dev);
        (past, tool, target)
    };
    let (past, tool, target) = batch(&device);
    let error = |m: &DynamicsModel| -> f64 {
        let (pred, _) = m
            .valid()
            .rollout(past.clone().inner(), tool.clone().inner(), 1);
        let p = to_points(&pred[0]);
        let t = to_points(&target.clone().inner());
        p.iter()
            .zip(&t)
            .map(|(a, b)| {
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                    as f64
            })
            .sum::<f64>()
            / p.len() as f64
    };
    let before = error(&model);
    for _ in 0..250 {
        let (pred, _) = model.rollout(past.clone(), tool.clone(), 1);
        let loss = set_losses(pred[0].clone(), target.clone(), true)
            .unwrap()
            .combined(LossKind::Mixed);
        let grads = GradientsParams::from_grads(loss.backward(), &model.gnn);
        model.gnn = optimizer.step(2e-3, model.gnn, grads);
    }
    let after = error(&model);
    eprintln!("learn: before {before} after {after}");
    assert!(
        before > 5e-4,
        "the untrained model is already right ({before} m)?"
    );
    assert!(
        after < 1.5e-4,
        "mean error after training {after} m (before {before} m)"
    );
}

#[test]
fn saved_model_predicts_identically() {
    let device = Device::flex();
    let model = model(&device, 6);
    let (dir, config) = saved(&model);
    let (loaded, loaded_config) = load_model(dir.path(), &device).unwrap();
    assert_eq!(loaded_config, config);
    let object = block(4);
    let a = pinch_rollout_points(&model, &object);
    let b = pinch_rollout_points(&loaded, &object);
    assert_eq!(a, b);
    assert!(a[0] != object, "the rollout moved nothing");
}

/// `model` saved in a fresh folder, and the config written beside it.
fn saved(model: &DynamicsModel) -> (tempfile::TempDir, ModelConfig) {
    let dir = tempfile::tempdir().unwrap();
    let config = ModelConfig {
        format: robocraft_dynamics::config::MODEL_FORMAT,
        gnn: model.config.clone(),
        normalization: model.normalization.clone(),
        train: TrainConfig::default(),
        fingers: fingers(),
        provenance: Default::default(),
    };
    save_model(dir.path(), model, &config).unwrap();
    (dir, config)
}

#[test]
fn the_relation_encoders_depth_is_saved_checked_and_defaults_to_the_papers() {
    let device = Device::flex();
    let gnn_config = GnnConfig {
        relation_layers: 1,
        ..GnnConfig::default()
    };
    let model = DynamicsModel::new(
        seeded_gnn(&gnn_config, &device, 8),
        gnn_config,
        Default::default(),
    );
    assert_eq!(model.gnn.relation_encoder.layers.len(), 1);
    let (dir, mut config) = saved(&model);
    let (loaded, _) = load_model(dir.path(), &device).unwrap();
    assert_eq!(loaded.gnn.relation_encoder.layers.len(), 1);
    let object = block(4);
    assert_eq!(
        pinch_rollout_points(&model, &object),
        pinch_rollout_points(&loaded, &object)
    );

    // Weights of one layer under a config that says three.
    config.gnn.relation_layers = 3;
    config.write(&dir.path().join("config.json")).unwrap();
    let err = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");

    // A config written before the field existed reads as the paper's three layers.
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("config.json")).unwrap())
            .unwrap();
    json["gnn"]
        .as_object_mut()
        .unwrap()
        .remove("relation_layers");
    std::fs::write(dir.path().join("config.json"), json.to_string()).unwrap();
    let read = ModelConfig::read(&dir.path().join("config.json")).unwrap();
    assert_eq!(read.gnn.relation_layers, 3);

    json["gnn"]["relation_layers"] = 0.into();
    std::fs::write(dir.path().join("config.json"), json.to_string()).unwrap();
    let err = ModelConfig::read(&dir.path().join("config.json"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("config.json") && err.contains("relation_layers"),
        "{err}"
    );
}

#[test]
fn the_relation_encoders_width_is_saved_checked_and_defaults_to_the_hidden_width() {
    let device = Device::flex();
    let gnn_config = GnnConfig {
        relation_layers: 2,
        relation_width: Some(12),
        ..GnnConfig::default()
    };
    let model = DynamicsModel::new(
        seeded_gnn(&gnn_config, &device, 9),
        gnn_config,
        Default::default(),
    );
    let widths: Vec<[usize; 2]> = model
        .gnn
        .relation_encoder
        .layers
        .iter()
        .chain([&model.gnn.relation_code])
        .map(|l| l.weight.val().dims())
        .collect();
    let h = model.config.hidden;
    assert_eq!(widths, [[6, 12], [12, 12], [12, h]]);
    let (dir, mut config) = saved(&model);
    let (loaded, read) = load_model(dir.path(), &device).unwrap();
    assert_eq!(read.gnn.relation_width, Some(12));
    let object = block(4);
    assert_eq!(
        pinch_rollout_points(&model, &object),
        pinch_rollout_points(&loaded, &object)
    );

    // Weights 12 wide under a config that says the hidden width.
    config.gnn.relation_width = None;
    config.write(&dir.path().join("config.json")).unwrap();
    let text = std::fs::read_to_string(dir.path().join("config.json")).unwrap();
    assert!(
        !text.contains("relation_width"),
        "the default width is not written, so older configs read the same"
    );
    let err = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");

    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["gnn"]["relation_width"] = 0.into();
    std::fs::write(dir.path().join("config.json"), json.to_string()).unwrap();
    let err = ModelConfig::read(&dir.path().join("config.json"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("config.json") && err.contains("relation_width"),
        "{err}"
    );
}

#[test]
fn model_folder_errors_name_the_file() {
    let device = Device::flex();
    let model = model(&device, 7);
    let dir = tempfile::tempdir().unwrap();
    let err = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(
        err.contains("config.json") && err.contains("missing"),
        "{err}"
    );

    let mut config = ModelConfig {
        format: robocraft_dynamics::config::MODEL_FORMAT,
        gnn: model.config.clone(),
        normalization: model.normalization.clone(),
        train: TrainConfig::default(),
        fingers: fingers(),
        provenance: Default::default(),
    };
    save_model(dir.path(), &model, &config).unwrap();
    // A config whose network is another width than the weights.
    config.gnn.hidden = 64;
    config.write(&dir.path().join("config.json")).unwrap();
    let err = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");

    std::fs::write(
        dir.path().join("config.json"),
        "{\"format\": 1, \"gnn\": {}}",
    )
    .unwrap();
    let err = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(
        err.contains("config.json") && err.contains("not a model config"),
        "{err}"
    );

    std::fs::remove_file(dir.path().join("model.safetensors")).unwrap();
    config.gnn.hidden = 150;
    config.write(&dir.path().join("config.json")).unwrap();
    let err = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(
        err.contains("model.safetensors") && err.contains("missing"),
        "{err}"
    );
}

#[test]
fn the_tracked_loss_pairs_each_particle_with_itself() {
    let device = Device::flex().autodiff();
    let target = block(5);
    let n = target.len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let offsets: Vec<[f32; 3]> = (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-0.002f32..0.002)))
        .collect();
    let moved: Vec<[f32; 3]> = target
        .iter()
        .zip(&offsets)
        .map(|(p, o)| [p[0] + o[0], p[1] + o[1], p[2] + o[2]])
        .collect();
    let expected = offsets
        .iter()
        .map(|o| f64::from((o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt()))
        .sum::<f64>()
        / n as f64;
    let pred = from_points(&[&moved], &device).require_grad();
    let losses = set_losses(pred.clone(), from_points(&[&target], &device), true).unwrap();
    let tracked = f64::from(losses.tracked.clone().into_scalar::<f32>());
    assert!(
        (tracked - expected).abs() < 1e-6,
        "{tracked} against {expected}"
    );
    // The optimal assignment can only do better than the identity.
    let emd = f64::from(losses.emd.clone().into_scalar::<f32>());
    assert!(
        emd <= tracked + 1e-7,
        "EMD {emd} above the tracked {tracked}"
    );
    let combined = f64::from(losses.combined(LossKind::Tracked).into_scalar::<f32>());
    assert!((combined - tracked).abs() < 1e-9);

    // Its gradient: each particle's unit offset over N.
    let grad = pred
        .grad(&losses.tracked.backward())
        .expect("the prediction carries gradients");
    let grad = to_points(&grad);
    for (g, o) in grad.iter().zip(&offsets) {
        let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
        for a in 0..3 {
            let want = o[a] / len / n as f32;
            assert!(
                (g[a] - want).abs() < 1e-4 * want.abs().max(1.0 / n as f32),
                "{g:?}"
            );
        }
    }

    // Shuffling the target leaves CD and EMD as they were and raises the tracked loss.
    let mut shuffled = target.clone();
    shuffled.reverse();
    let again = set_losses(
        from_points(&[&moved], &device),
        from_points(&[&shuffled], &device),
        true,
    )
    .unwrap();
    let shuffled_tracked = f64::from(again.tracked.into_scalar::<f32>());
    assert!(
        shuffled_tracked > 2.0 * tracked,
        "{shuffled_tracked} against {tracked}"
    );
}

#[test]
fn the_tracked_loss_is_refused_on_perceived_particles() {
    let config = TrainConfig {
        loss: LossKind::Tracked,
        source: robocraft_dynamics::config::Source::Perceived,
        ..TrainConfig::default()
    };
    let e = config.validate().unwrap_err().to_string();
    assert!(e.contains("tracked") && e.contains("gt"), "{e}");
    let gt = TrainConfig {
        source: robocraft_dynamics::config::Source::Gt,
        ..config
    };
    gt.validate().unwrap();
    assert_eq!(LossKind::parse("tracked"), Some(LossKind::Tracked));
}
