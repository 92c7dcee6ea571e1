//! Gradients against finite differences, learning a known motion, model folders, resume.

use std::path::{Path, PathBuf};

use burn::module::{Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use robocraft_data::{record_episode, Episode, GripSource, RecordSpec};
use robocraft_dynamics::config::{ModelConfig, Source};
use robocraft_dynamics::graph::Relations;
use robocraft_dynamics::loss::set_losses;
use robocraft_dynamics::tools::{grip_tool_points, grip_tool_trajectory, ToolPoints};
use robocraft_dynamics::{
    from_points, load_model, save_model, to_points, train, DynamicsModel, Gnn, GnnConfig, LossKind,
    Normalization, TrainConfig, TrainEvent, TrainRun,
};
use robocraft_geom::ops::fps::farthest_point_sampling;
use robocraft_sim::{FingerSpec, Grip, GripperSpec, Scene};

/// 300 particles spread over the default 6 × 6 × 2.5 cm block, as perception gives them.
fn block(seed: u64) -> Vec<[f32; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dense: Vec<[f32; 3]> = (0..6000)
        .map(|_| {
            [
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
                rng.random_range(0.0..0.025),
            ]
        })
        .collect();
    farthest_point_sampling(&dense, 300, 0)
        .unwrap()
        .into_iter()
        .map(|i| dense[i])
        .collect()
}

fn fingers() -> [FingerSpec; 2] {
    [FingerSpec::default(), FingerSpec::default()]
}

/// Zero weights and bias of the predictor's last layer: the network then predicts no
/// per-particle motion. Fresh leaves on the layer's device, tracked or not.
fn silence_predictor(gnn: &mut Gnn) {
    let last = &mut gnn.predictor.layers[2];
    let w = last.weight.val();
    last.weight = Param::from_tensor(Tensor::<2>::zeros(w.dims(), &w.device()));
    let b = last.bias.as_ref().unwrap().val();
    last.bias = Some(Param::from_tensor(Tensor::<1>::zeros(
        b.dims(),
        &b.device(),
    )));
}

fn seeded_gnn(config: &GnnConfig, device: &Device, seed: u64) -> Gnn {
    Gnn::seeded(config, device, seed)
}

fn model(device: &Device, seed: u64) -> DynamicsModel {
    let config = GnnConfig::default();
    DynamicsModel::new(
        seeded_gnn(&config, device, seed),
        config,
        Normalization::default(),
    )
}

/// A fresh model whose motions are large enough (millimetres) for a difference quotient in f32
/// to resolve their derivatives.
fn lively_model(device: &Device, seed: u64) -> DynamicsModel {
    let mut m = model(device, seed);
    m.normalization.displacement_std = [2e-2; 3];
    m.config.motion_bound = 0.05;
    m
}

/// A grip that pinches the block across x, its tool particles over the grip's frames.
fn pinch() -> (Grip, Vec<Vec<[f32; 3]>>) {
    let config = GnnConfig::default();
    let tools = ToolPoints::new(&config, &fingers());
    let grip = Grip::new(0.002, -0.001, 0.002, 0.2, 0.03);
    let points = grip_tool_points(&grip, &tools, &GripperSpec::default(), &fingers()).unwrap();
    (grip, points)
}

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

/// [`probe`] summed on the host in f64, so the difference quotient resolves small changes.
fn probe_host(states: &[Tensor<3>], weights: &[f32]) -> f64 {
    states
        .iter()
        .flat_map(|s| {
            to_points(s)
                .into_iter()
                .flatten()
                .zip(weights.iter())
                .map(|(p, w)| p as f64 * *w as f64)
                .collect::<Vec<_>>()
        })
        .sum()
}

/// A smooth function of the predicted states: fixed random weights on every coordinate.
fn probe(states: &[Tensor<3>], weights: &Tensor<3>) -> Tensor<1> {
    let mut total = Tensor::<1>::zeros([1], &weights.device());
    for s in states {
        total = total + (s.clone() * weights.clone()).sum();
    }
    total
}

/// The pinch's parameters as a `[1, 5]` tensor.
fn pinch_params(device: &Device) -> Tensor<2> {
    let (grip, _) = pinch();
    Tensor::<1>::from_floats([grip.x, grip.y, grip.z, grip.rz, grip.d], device).reshape([1, 5])
}

/// The model's rollout of the pinch from `object`, read back as points.
fn pinch_rollout_points(model: &DynamicsModel, object: &[[f32; 3]]) -> Vec<Vec<[f32; 3]>> {
    rollout_from_grip(model, pinch_params(&model.device()), object)
        .iter()
        .map(to_points)
        .collect()
}

fn rollout_from_grip(
    model: &DynamicsModel,
    params: Tensor<2>,
    object: &[[f32; 3]],
) -> Vec<Tensor<3>> {
    rollout_with_relations(model, params, object, 2, None).0
}

fn rollout_with_relations(
    model: &DynamicsModel,
    params: Tensor<2>,
    object: &[[f32; 3]],
    steps: usize,
    given: Option<&[Relations]>,
) -> (Vec<Tensor<3>>, Vec<Relations>) {
    let device = params.device();
    let config = &model.config;
    let tools = ToolPoints::new(config, &fingers());
    let traj = grip_tool_trajectory(params, &tools, &GripperSpec::default(), &fingers());
    let [_, _, m, _] = traj.dims();
    // Steps 20..23 of the closing, the fingers in the block; the history is the 4 frames before.
    let his = config.n_his;
    let start = 20 - his + 1;
    let tool = traj.slice([0..1, start..start + his + steps, 0..m, 0..3]);
    let obj = from_points(&[object], &device).reshape([1, 1, object.len(), 3]);
    let past = Tensor::cat(vec![obj; his], 1);
    model.rollout_with(past, tool, steps, given)
}

/// Central difference of `f` at steps `h`, `h/3`, `h/10`, the one closest to `analytic`: the
/// largest step may bend over a ReLU kink, the smallest drowns in f32 rounding.
fn central_difference(f: &dyn Fn(f32) -> f64, h: f32, analytic: f64) -> f64 {
    [h, h / 3.0, h / 10.0]
        .into_iter()
        .map(|h| (f(h) - f(-h)) / (2.0 * h as f64))
        .min_by(|x, y| (x - analytic).abs().total_cmp(&(y - analytic).abs()))
        .unwrap()
}

/// Agreement to 8 %: the network is piecewise linear (ReLU, some 10⁷ pre-activations over the
/// relations) and evaluated in f32, so a difference quotient is only that good (seen: 0–6 %); a
/// wrong or missing gradient term is off by far more.
fn close(name: &str, analytic: f64, numeric: f64, floor: f64) {
    let scale = analytic.abs().max(numeric.abs()).max(floor);
    assert!(
        (analytic - numeric).abs() / scale < 0.08,
        "{name}: autodiff {analytic}, finite differences {numeric}"
    );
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
    let dir = tempfile::tempdir().unwrap();
    let config = ModelConfig {
        format: robocraft_dynamics::config::MODEL_FORMAT,
        gnn: model.config.clone(),
        normalization: model.normalization.clone(),
        train: TrainConfig::default(),
        fingers: fingers(),
        provenance: Default::default(),
    };
    save_model(dir.path(), &model, &config).unwrap();
    let (loaded, loaded_config) = load_model(dir.path(), &device).unwrap();
    assert_eq!(loaded_config, config);
    let object = block(4);
    let a = pinch_rollout_points(&model, &object);
    let b = pinch_rollout_points(&loaded, &object);
    assert_eq!(a, b);
    assert!(a[0] != object, "the rollout moved nothing");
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

/// Three one-grip episodes of a small simulated block.
fn tiny_dataset(root: &Path) {
    let mut scene = Scene::default();
    scene.object.particles = 1500;
    for (i, rz) in [0.1f32, 1.0, 2.0].into_iter().enumerate() {
        let grips = [Grip::new(0.0, 0.0, 0.002, rz, 0.035)];
        let spec = RecordSpec {
            scene: &scene,
            grips: GripSource::Fixed(&grips),
            seed: None,
            episode: Some(i),
            tracked: 300,
        };
        let ep: Episode = record_episode(&spec, &mut |_| Ok(())).unwrap();
        ep.write(&root.join(format!("episode_{i:04}"))).unwrap();
    }
}

fn run(data: &Path, out: &Path, epochs: usize, resume: bool) -> TrainRun {
    TrainRun {
        data: vec![data.to_path_buf()],
        out: out.to_path_buf(),
        gnn: GnnConfig::default(),
        train: TrainConfig {
            source: Source::Gt,
            epochs,
            max_samples_per_epoch: 8,
            valid_fraction: 0.34,
            test_fraction: 0.0,
            ..TrainConfig::default()
        },
        resume,
        init: None,
        command: None,
    }
}

#[test]
fn resumed_training_equals_uninterrupted() {
    let dir = tempfile::tempdir().unwrap();
    let data: PathBuf = dir.path().join("data");
    tiny_dataset(&data);
    let whole = dir.path().join("whole");
    let parts = dir.path().join("parts");
    let a = train(&run(&data, &whole, 2, false), &mut |_| {}).unwrap();
    train(&run(&data, &parts, 1, false), &mut |_| {}).unwrap();
    let err = train(&run(&data, &parts, 2, false), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("--resume"), "{err}");
    let b = train(&run(&data, &parts, 2, true), &mut |_| {}).unwrap();
    assert_eq!(a.epochs_done, 2);
    assert_eq!(b.epochs_done, 2);
    for (x, y) in a.log.iter().zip(&b.log) {
        assert_eq!(x.train_loss, y.train_loss, "epoch {}", x.epoch);
        assert_eq!(x.valid_loss, y.valid_loss, "epoch {}", x.epoch);
    }
    let w1 = std::fs::read(whole.join("checkpoint/epoch_0002.model.bpk")).unwrap();
    let w2 = std::fs::read(parts.join("checkpoint/epoch_0002.model.bpk")).unwrap();
    let device = Device::flex();
    let load = |bytes: Vec<u8>| {
        let record =
            burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
                .unwrap();
        use burn::module::Module;
        Gnn::new(&GnnConfig::default(), &device).load_record(record)
    };
    let (g1, g2) = (load(w1), load(w2));
    let m1 = DynamicsModel::new(g1, GnnConfig::default(), Normalization::default());
    let m2 = DynamicsModel::new(g2, GnnConfig::default(), Normalization::default());
    let object = block(5);
    let p1 = pinch_rollout_points(&m1, &object);
    let p2 = pinch_rollout_points(&m2, &object);
    assert_eq!(p1, p2);
    // A resumed run keeps the statistics it started with, whatever the data now gives.
    let path = parts.join("config.json");
    let mut saved = ModelConfig::read(&path).unwrap();
    saved.normalization.displacement_std = [1.25e-4; 3];
    saved.write(&path).unwrap();
    train(&run(&data, &parts, 3, true), &mut |_| {}).unwrap();
    let after = ModelConfig::read(&path).unwrap();
    assert_eq!(after.normalization.displacement_std, [1.25e-4; 3]);
    assert_eq!(after.train.epochs, 3);
    // A different network cannot resume this run.
    let mut other = run(&data, &parts, 4, true);
    other.gnn.hidden = 64;
    let err = train(&other, &mut |_| {}).unwrap_err().to_string();
    assert!(
        err.contains("cannot resume") && err.contains("gnn"),
        "{err}"
    );
}

#[test]
fn fine_tuning_starts_from_the_initial_model() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data);
    let first = dir.path().join("first");
    let a = train(&run(&data, &first, 1, false), &mut |_| {}).unwrap();
    let tuned = dir.path().join("tuned");
    let mut r = run(&data, &tuned, 1, false);
    r.init = Some(first.clone());
    let mut init_valid = None;
    let b = train(&r, &mut |e| {
        if let TrainEvent::Start { init_valid: v, .. } = e {
            init_valid = v;
        }
    })
    .unwrap();
    // Before its first step the run scores exactly what the initial model scored.
    let before = init_valid.expect("a validation score of the initial model");
    let after_first = a.log[0].valid_loss;
    assert!(
        (before - after_first).abs() <= 1e-6 * after_first,
        "{before} against {after_first}"
    );
    assert_eq!(b.log[0].best, b.log[0].valid_loss < before);
    assert!(b.best_valid.unwrap() <= before);
    let config = ModelConfig::read(&tuned.join("config.json")).unwrap();
    let initial = ModelConfig::read(&first.join("config.json")).unwrap();
    assert_eq!(config.normalization, initial.normalization);
    assert_eq!(
        config.provenance.init.as_deref(),
        Some(first.display().to_string().as_str())
    );
    // The statistics come from the initial model, not from the data.
    let mut edited = initial.clone();
    edited.normalization.displacement_std = [1.25e-4; 3];
    edited.write(&first.join("config.json")).unwrap();
    let mut r = run(&data, &dir.path().join("again"), 1, false);
    r.init = Some(first.clone());
    train(&r, &mut |_| {}).unwrap();
    let again = ModelConfig::read(&dir.path().join("again/config.json")).unwrap();
    assert_eq!(again.normalization.displacement_std, [1.25e-4; 3]);
    // Another network cannot start from these weights.
    let mut r = run(&data, &dir.path().join("other"), 1, false);
    r.init = Some(first.clone());
    r.gnn.hidden = 64;
    let err = train(&r, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("first") && err.contains("gnn"), "{err}");
    // Nor can a folder that is not a model.
    let mut r = run(&data, &dir.path().join("none"), 1, false);
    r.init = Some(dir.path().join("missing"));
    let err = train(&r, &mut |_| {}).unwrap_err().to_string();
    assert!(
        err.contains("missing") && err.contains("model folder"),
        "{err}"
    );
}

#[test]
fn training_on_perceived_particles_needs_them() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data);
    let mut r = run(&data, &dir.path().join("m"), 1, false);
    r.train.source = Source::Perceived;
    let err = train(&r, &mut |_| {}).unwrap_err().to_string();
    assert!(
        err.contains("perceived.npy") && err.contains("missing"),
        "{err}"
    );
}

#[test]
fn rigid_head_adds_a_rigid_motion_and_trains() {
    // With the rigid head on, the untrained model's motion is a per-particle part plus a motion
    // of the whole object; zeroing the per-particle predictor leaves a motion that preserves
    // every pairwise distance.
    let device = Device::flex().autodiff();
    // A bound too wide to clip the untrained head's rotation, which would bend the motion.
    let config = GnnConfig {
        rigid_head: true,
        motion_bound: 1.0,
        ..GnnConfig::default()
    };
    let mut gnn = seeded_gnn(&config, &device, 8);
    silence_predictor(&mut gnn);
    let norm = Normalization {
        displacement_std: [2e-3; 3],
        ..Normalization::default()
    };
    let model = DynamicsModel::new(gnn, config, norm);
    let object = block(6);
    let (grip, _) = pinch();
    let params = Tensor::<1>::from_floats([grip.x, grip.y, grip.z, grip.rz, grip.d], &device)
        .reshape([1, 5])
        .require_grad();
    let states = rollout_from_grip(&model, params.clone(), &object);
    let moved = to_points(&states[0]);
    let shift: f32 = moved
        .iter()
        .zip(&object)
        .map(|(a, b)| (a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs())
        .sum::<f32>()
        / 300.0;
    assert!(shift > 1e-6, "the rigid head moved nothing");
    let d = |p: &[[f32; 3]], i: usize, j: usize| {
        ((p[i][0] - p[j][0]).powi(2) + (p[i][1] - p[j][1]).powi(2) + (p[i][2] - p[j][2]).powi(2))
            .sqrt()
    };
    for (i, j) in [(0, 1), (5, 200), (17, 299), (100, 150)] {
        assert!(
            (d(&moved, i, j) - d(&object, i, j)).abs() < 2e-6,
            "pair {i}, {j} stretched"
        );
    }
    let grads = probe(&states, &Tensor::<3>::ones([1, 300, 3], &device)).backward();
    let rigid = model.gnn.rigid.as_ref().unwrap();
    assert!(rigid.layers[2].weight.val().grad(&grads).is_some());
}

/// A model that predicts no motion at all.
fn still_model(config: GnnConfig, device: &Device) -> DynamicsModel {
    let mut gnn = seeded_gnn(&config, device, 11);
    silence_predictor(&mut gnn);
    let norm = Normalization {
        displacement_mean: [0.0; 3],
        ..Normalization::default()
    };
    DynamicsModel::new(gnn, config, norm)
}

#[test]
fn a_model_that_moves_nothing_scores_the_still_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().join("data");
    tiny_dataset(&data_dir);
    let config = GnnConfig::default();
    let data = robocraft_dynamics::DynamicsData::open(&[data_dir], Source::Gt, &config).unwrap();
    let device = Device::flex();
    let still = still_model(config, &device);
    let mut seen = 0;
    let report =
        robocraft_dynamics::evaluate(&still, &data, &[0, 1, 2], &mut |d| seen = d).unwrap();
    assert_eq!(seen, 3);
    assert_eq!(report.grips, 3);
    assert_eq!(report.frames, 120);
    assert_eq!(report.horizon.len(), 40);
    for (got, want) in [report.cd, report.emd, report.hd].iter().zip(report.still) {
        assert!((got - want).abs() < 1e-9, "{got} against {want}");
    }
    // The grips move the block: holding it still is wrong by more at the end than at the start.
    assert!(report.horizon[39].emd > report.horizon[0].emd);
    // It explains none of any grip's motion.
    assert_eq!(report.per_grip.len(), 3);
    for share in [report.motion_explained, report.motion_explained_median] {
        assert!(share.abs() < 1e-9, "{share}");
    }
    for g in &report.per_grip {
        assert_eq!(g.step, 40);
        assert!(
            g.still_emd > 0.0 && g.explained.unwrap().abs() < 1e-9,
            "{g:?}"
        );
    }
    assert!(
        report.spacing > 0.006 && report.spacing < 0.0075,
        "{}",
        report.spacing
    );
}

#[test]
fn a_predictor_of_the_true_motion_explains_all_of_it() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().join("data");
    tiny_dataset(&data_dir);
    let config = GnnConfig::default();
    let data = robocraft_dynamics::DynamicsData::open(&[data_dir], Source::Gt, &config).unwrap();
    for stride in [1, 4] {
        let mut truth = |e: usize, s: usize, steps: usize| {
            let ep = &data.episodes[e];
            Ok((1..=steps)
                .map(|k| ep.object_at(s + k * stride).to_vec())
                .collect())
        };
        let report = robocraft_dynamics::evaluate_predictions(
            &data,
            &[0, 1, 2],
            stride,
            &mut truth,
            &mut |_| {},
        )
        .unwrap();
        for share in [report.motion_explained, report.motion_explained_median] {
            assert!((share - 1.0).abs() < 1e-12, "{share}");
        }
        assert!(report.cd.abs() < 1e-12 && report.emd.abs() < 1e-12);
        // Halfway between the first frame and the truth, particle by particle: part of the
        // motion, neither none nor all of it (the EMD need not halve exactly, since the optimal
        // matching of the halfway cloud may differ from the tracking).
        let mut half = |e: usize, s: usize, steps: usize| {
            let ep = &data.episodes[e];
            let first = ep.object_at(s);
            Ok((1..=steps)
                .map(|k| {
                    let t = ep.object_at(s + k * stride);
                    first
                        .iter()
                        .zip(t)
                        .map(|(a, b)| [0, 1, 2].map(|i| 0.5 * (a[i] + b[i])))
                        .collect()
                })
                .collect())
        };
        let report = robocraft_dynamics::evaluate_predictions(
            &data,
            &[0, 1, 2],
            stride,
            &mut half,
            &mut |_| {},
        )
        .unwrap();
        for share in [report.motion_explained, report.motion_explained_median] {
            assert!((0.3..0.8).contains(&share), "{share}");
        }
        // A predictor that gives the wrong number of frames is refused.
        let mut short = |_: usize, _: usize, _: usize| Ok(Vec::new());
        assert!(robocraft_dynamics::evaluate_predictions(
            &data,
            &[0],
            stride,
            &mut short,
            &mut |_| {}
        )
        .is_err());
    }
}

#[test]
fn a_model_with_a_longer_time_step_steps_over_frames() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().join("data");
    tiny_dataset(&data_dir);
    let config = GnnConfig {
        time_step: 4,
        ..GnnConfig::default()
    };
    let data = robocraft_dynamics::DynamicsData::open(&[data_dir], Source::Gt, &config).unwrap();
    let device = Device::flex();

    // Samples need their steps of 4 frames inside one grip; batches hold frames 4 apart.
    let ep = &data.episodes[0];
    let samples = data.samples(&[0], 2, 4);
    assert_eq!(samples.len(), ep.grip_end[0] + 1 - 8);
    let (past, tool, target) = data.batch(&[(0, 9)], 4, 2, 4, None, &device);
    let flat = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap();
    let frames = |ts: &[usize], at: &dyn Fn(usize) -> Vec<[f32; 3]>| -> Vec<f32> {
        ts.iter().flat_map(|&t| at(t)).flatten().collect()
    };
    let object = |t: usize| ep.object_at(t).to_vec();
    let tools = |t: usize| ep.tool_at(t).to_vec();
    // History 9 − 12, 9 − 8, 9 − 4, 9: the first two clamp to the grip's first frame.
    assert_eq!(flat(past), frames(&[0, 1, 5, 9], &object));
    assert_eq!(flat(tool), frames(&[0, 1, 5, 9, 13, 17], &tools));
    assert_eq!(flat(target), frames(&[13, 17], &object));

    // Statistics are of 4-frame displacements: wider than those of one frame.
    let one = data.normalization(&[0, 1, 2], 1).unwrap();
    let four = data.normalization(&[0, 1, 2], 4).unwrap();
    for k in 0..2 {
        assert!(
            four.tool_displacement_std[k] > 3.0 * one.tool_displacement_std[k],
            "{:?} against {:?}",
            four.tool_displacement_std,
            one.tool_displacement_std
        );
    }

    // A still model scored every 4th frame: 10 frames a 40-frame grip, the still baseline.
    let still = still_model(config, &device);
    let report = robocraft_dynamics::evaluate(&still, &data, &[0, 1, 2], &mut |_| {}).unwrap();
    assert_eq!(report.frames, 30);
    let steps: Vec<usize> = report.horizon.iter().map(|r| r.step).collect();
    assert_eq!(steps, (1..=10).map(|k| 4 * k).collect::<Vec<_>>());
    for (got, want) in [report.cd, report.emd, report.hd].iter().zip(report.still) {
        assert!((got - want).abs() < 1e-9, "{got} against {want}");
    }

    // The planner's keyframes of a 41-frame trajectory.
    let traj = Tensor::<1>::from_floats(
        (0..41 * 3).map(|v| v as f32).collect::<Vec<_>>().as_slice(),
        &device,
    )
    .reshape([1, 41, 1, 3]);
    let kept = robocraft_dynamics::every_time_step(traj, 4);
    assert_eq!(kept.dims(), [1, 11, 1, 3]);
    let kept = kept.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(kept[3..6], [12.0, 13.0, 14.0]);
    assert_eq!(kept[30..33], [120.0, 121.0, 122.0]);
}

/// Burn's rollout of two graphs (one pinched, one with the fingers far off, so gated still) for
/// three steps, and its gradients of a probe of the predicted states, set beside the direct path's.
///
/// The predictions agree to rounding. The gradients agree to 1e-5–1e-7 of their norm, unless
/// one of the ~10⁷ pre-activations lies within rounding of zero and takes the other side of its
/// ReLU in one of the two. That moves a tensor's gradient by up to 1e-3 of its norm (seen: 2e-5
/// to 7e-4 over probe seeds). A missing or wrong term moves it by far more.
fn direct_against_burn(object_history: bool) {
    use robocraft_dynamics::direct::{burn_params, DirectModel, Taping};
    let device = Device::flex().autodiff();
    let mut model = lively_model(&device, 11);
    model.config.object_history = object_history;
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
    assert!(
        light.bytes() * 3 < tape.bytes(),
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
    direct_against_burn(false);
}

#[test]
fn direct_rollout_matches_burn_with_object_history() {
    direct_against_burn(true);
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
    let (pred, _) = model.rollout(past.clone(), tool.clone(), steps);
    let mut loss = Tensor::<1>::zeros([1], &device);
    for (p, t) in pred.into_iter().zip(&targets) {
        loss = loss
            + set_losses(p, t.clone(), true)
                .unwrap()
                .combined(LossKind::Mixed);
    }
    let burn_value = f64::from(loss.clone().into_scalar::<f32>());
    let burn_grads = GradientsParams::from_grads(loss.backward(), &model.gnn);
    let (value, grads) =
        loss_and_gradients(&model, &past, &tool, &targets, LossKind::Mixed, true).unwrap();
    assert!(
        (value - burn_value).abs() <= 1e-6 * burn_value,
        "loss {value} against burn's {burn_value}"
    );
    assert_gradients_close(
        &burn_params(&model.gnn, Some(&grads)),
        &burn_params(&model.gnn, Some(&burn_grads)),
    );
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
