//! Models, data and fixtures the dynamics tests share.
#![allow(dead_code)]

use std::path::Path;

use burn::module::Param;
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use robocraft_data::{record_episode, Episode, GripSource, RecordSpec};
use robocraft_dynamics::graph::Relations;
use robocraft_dynamics::tools::{grip_tool_points, grip_tool_trajectory, ToolPoints};
use robocraft_dynamics::{from_points, to_points, DynamicsModel, Gnn, GnnConfig, Normalization};
use robocraft_geom::ops::fps::farthest_point_sampling;
use robocraft_sim::{FingerSpec, Grip, GripperSpec, Scene};

/// 300 particles spread over the default 6 × 6 × 2.5 cm block, as perception gives them.
pub fn block(seed: u64) -> Vec<[f32; 3]> {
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

pub fn fingers() -> [FingerSpec; 2] {
    [FingerSpec::default(), FingerSpec::default()]
}

/// Zero weights and bias of the predictor's last layer: the network then predicts no
/// per-particle motion. Fresh leaves on the layer's device, tracked or not.
pub fn silence_predictor(gnn: &mut Gnn) {
    let last = &mut gnn.predictor.layers[2];
    let w = last.weight.val();
    last.weight = Param::from_tensor(Tensor::<2>::zeros(w.dims(), &w.device()));
    let b = last.bias.as_ref().unwrap().val();
    last.bias = Some(Param::from_tensor(Tensor::<1>::zeros(
        b.dims(),
        &b.device(),
    )));
}

pub fn seeded_gnn(config: &GnnConfig, device: &Device, seed: u64) -> Gnn {
    Gnn::seeded(config, device, seed)
}

pub fn model(device: &Device, seed: u64) -> DynamicsModel {
    let config = GnnConfig::default();
    DynamicsModel::new(
        seeded_gnn(&config, device, seed),
        config,
        Normalization::default(),
    )
}

/// A fresh model whose motions are large enough (millimetres) for a difference quotient in f32
/// to resolve their derivatives.
pub fn lively_model(device: &Device, seed: u64) -> DynamicsModel {
    let mut m = model(device, seed);
    m.normalization.displacement_std = [2e-2; 3];
    m.config.motion_bound = 0.05;
    m
}

/// A grip that pinches the block across x, its tool particles over the grip's frames.
pub fn pinch() -> (Grip, Vec<Vec<[f32; 3]>>) {
    let config = GnnConfig::default();
    let tools = ToolPoints::new(&config, &fingers());
    let grip = Grip::new(0.002, -0.001, 0.002, 0.2, 0.03);
    let points = grip_tool_points(&grip, &tools, &GripperSpec::default(), &fingers()).unwrap();
    (grip, points)
}

/// Three one-grip episodes of a small simulated block.
pub fn tiny_dataset(root: &Path) {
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

/// An episode of `grips` on the default block filled with 1,500 particles, written to
/// `root/episode_0000/`.
pub fn coarse_episode(root: &Path, grips: &[Grip]) -> Episode {
    let mut scene = Scene::default();
    scene.object.particles = 1500;
    let spec = RecordSpec {
        scene: &scene,
        grips: GripSource::Fixed(grips),
        seed: None,
        episode: Some(0),
        tracked: 300,
    };
    let ep: Episode = record_episode(&spec, &mut |_| Ok(())).unwrap();
    ep.write(&root.join("episode_0000")).unwrap();
    ep
}

/// A model that predicts no motion at all.
pub fn still_model(config: GnnConfig, device: &Device) -> DynamicsModel {
    let mut gnn = seeded_gnn(&config, device, 11);
    silence_predictor(&mut gnn);
    let norm = Normalization {
        displacement_mean: [0.0; 3],
        ..Normalization::default()
    };
    DynamicsModel::new(gnn, config, norm)
}

/// [`probe`] summed on the host in f64, so the difference quotient resolves small changes.
pub fn probe_host(states: &[Tensor<3>], weights: &[f32]) -> f64 {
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
pub fn probe(states: &[Tensor<3>], weights: &Tensor<3>) -> Tensor<1> {
    let mut total = Tensor::<1>::zeros([1], &weights.device());
    for s in states {
        total = total + (s.clone() * weights.clone()).sum();
    }
    total
}

/// The pinch's parameters as a `[1, 5]` tensor.
pub fn pinch_params(device: &Device) -> Tensor<2> {
    let (grip, _) = pinch();
    Tensor::<1>::from_floats([grip.x, grip.y, grip.z, grip.rz, grip.d], device).reshape([1, 5])
}

/// The model's rollout of the pinch from `object`, read back as points.
pub fn pinch_rollout_points(model: &DynamicsModel, object: &[[f32; 3]]) -> Vec<Vec<[f32; 3]>> {
    rollout_from_grip(model, pinch_params(&model.device()), object)
        .iter()
        .map(to_points)
        .collect()
}

pub fn rollout_from_grip(
    model: &DynamicsModel,
    params: Tensor<2>,
    object: &[[f32; 3]],
) -> Vec<Tensor<3>> {
    rollout_with_relations(model, params, object, 2, None).0
}

pub fn rollout_with_relations(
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
pub fn central_difference(f: &dyn Fn(f32) -> f64, h: f32, analytic: f64) -> f64 {
    [h, h / 3.0, h / 10.0]
        .into_iter()
        .map(|h| (f(h) - f(-h)) / (2.0 * h as f64))
        .min_by(|x, y| (x - analytic).abs().total_cmp(&(y - analytic).abs()))
        .unwrap()
}

/// Agreement to 8 %: the network is piecewise linear (ReLU, some 10⁷ pre-activations over the
/// relations) and evaluated in f32, so a difference quotient is only that good (seen: 0–6 %); a
/// wrong or missing gradient term is off by far more.
pub fn close(name: &str, analytic: f64, numeric: f64, floor: f64) {
    let scale = analytic.abs().max(numeric.abs()).max(floor);
    assert!(
        (analytic - numeric).abs() / scale < 0.08,
        "{name}: autodiff {analytic}, finite differences {numeric}"
    );
}
