//! A model of several views: the mean of the network's predictions over turns (and mirror
//! images) of the scene about the vertical, its symmetry, and its gradients.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use robocraft_dynamics::direct::{DirectModel, Taping};
use robocraft_dynamics::{DynamicsModel, GnnConfig};

mod common;
use common::*;

/// A lively model of the shipped architecture (one relation layer, world frame), weights from
/// `seed`, with the views `turns` and `mirror`.
fn viewed_model(device: &Device, seed: u64, turns: usize, mirror: bool) -> DynamicsModel {
    let mut model = lively_model(device, seed);
    model.config.relation_layers = 1;
    model.gnn = seeded_gnn(&model.config, device, seed);
    model.config.view_turns = turns;
    model.config.view_mirror = mirror;
    model
}

/// The same weights seeing only their own view.
fn one_view(model: &DynamicsModel) -> DynamicsModel {
    let mut plain = model.clone();
    plain.config.view_turns = 1;
    plain.config.view_mirror = false;
    plain
}

/// Two graphs mid-pinch (the second on another block, shifted), `steps` steps: `past`
/// `[2, n_his, N]` and `tool` `[2, n_his + steps, M]`, flattened.
fn scene(his: usize, steps: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (_, points) = pinch();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (mut past, mut tool) = (Vec::new(), Vec::new());
    for g in 0..2 {
        let shift = [0.004 * g as f32, -0.003 * g as f32];
        let object = block(30 + g as u64);
        for _ in 0..his {
            past.extend(object.iter().map(|p| {
                [
                    p[0] + shift[0] + rng.random_range(-5e-4..5e-4),
                    p[1] + shift[1] + rng.random_range(-5e-4..5e-4),
                    p[2],
                ]
            }));
        }
        for frame in &points[20 - his + 1..20 + steps + 1] {
            tool.extend(
                frame
                    .iter()
                    .map(|p| [p[0] + shift[0], p[1] + shift[1], p[2]]),
            );
        }
    }
    (past, tool)
}

fn map(v: &[f32; 4], p: [f32; 3]) -> [f32; 3] {
    [v[0] * p[0] + v[1] * p[1], v[2] * p[0] + v[3] * p[1], p[2]]
}

fn map_back(v: &[f32; 4], p: [f32; 3]) -> [f32; 3] {
    [v[0] * p[0] + v[2] * p[1], v[1] * p[0] + v[3] * p[1], p[2]]
}

fn worst(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |i| (x[i] - y[i]).abs()))
        .fold(0.0f32, f32::max)
}

#[test]
fn the_views_are_turns_and_their_mirror_images_the_networks_own_first() {
    let mut config = GnnConfig::default();
    assert_eq!(config.views(), vec![[1.0, 0.0, 0.0, 1.0]]);
    config.view_turns = 4;
    config.view_mirror = true;
    let views = config.views();
    assert_eq!(views.len(), 8);
    assert_eq!(config.view_count(), views.len());
    assert_eq!(views[0], [1.0, 0.0, 0.0, 1.0]);
    for v in &views {
        // Orthogonal: its transpose is its inverse.
        let (a, b, c, d) = (v[0], v[1], v[2], v[3]);
        for (x, want) in [
            (a * a + c * c, 1.0),
            (b * b + d * d, 1.0),
            (a * b + c * d, 0.0),
        ] {
            assert!((x - want).abs() < 1e-6, "{v:?}");
        }
    }
    // Turns have determinant 1, mirror images −1, alternating.
    for (i, v) in views.iter().enumerate() {
        let det = v[0] * v[3] - v[1] * v[2];
        let want = if i % 2 == 0 { 1.0 } else { -1.0 };
        assert!((det - want).abs() < 1e-6, "view {i}: {v:?}");
    }
}

#[test]
fn views_are_refused_where_they_cannot_run_and_kept_out_of_configs_without_them() {
    let mut config = GnnConfig {
        view_turns: 0,
        ..GnnConfig::default()
    };
    let err = config.validate().unwrap_err().to_string();
    assert!(err.contains("view_turns"), "{err}");
    config.view_turns = 2;
    config.rigid_head = true;
    let err = config.validate().unwrap_err().to_string();
    assert!(err.contains("rigid head"), "{err}");
    // A config of the network alone is written as before, and reads back so.
    let plain = GnnConfig::default();
    let json = serde_json::to_string(&plain).unwrap();
    assert!(!json.contains("view"), "{json}");
    assert_eq!(serde_json::from_str::<GnnConfig>(&json).unwrap(), plain);
    let viewed = GnnConfig {
        view_turns: 4,
        view_mirror: true,
        ..GnnConfig::default()
    };
    let json = serde_json::to_string(&viewed).unwrap();
    assert_eq!(serde_json::from_str::<GnnConfig>(&json).unwrap(), viewed);
}

#[test]
fn a_model_of_several_views_predicts_the_mean_of_its_views() {
    let device = Device::flex();
    let model = viewed_model(&device, 21, 3, true);
    let plain = one_view(&model);
    let (his, steps) = (model.config.n_his, 3);
    let (past, tool) = scene(his, steps);
    let viewed = DirectModel::from_model(&model);
    let alone = DirectModel::from_model(&plain);
    let ours = viewed.predict(2, &past, &tool, steps);
    let views = model.config.views();
    let mut mean = vec![vec![[0.0f32; 3]; ours[0].len()]; steps];
    for v in &views {
        let past_v: Vec<[f32; 3]> = past.iter().map(|&p| map(v, p)).collect();
        let tool_v: Vec<[f32; 3]> = tool.iter().map(|&p| map(v, p)).collect();
        let pred = alone.predict(2, &past_v, &tool_v, steps);
        for (acc, frame) in mean.iter_mut().zip(&pred) {
            for (a, &p) in acc.iter_mut().zip(frame) {
                let q = map_back(v, p);
                for i in 0..3 {
                    a[i] += q[i] / views.len() as f32;
                }
            }
        }
    }
    let own = alone.predict(2, &past, &tool, steps);
    let moved = worst(&own[steps - 1][..300], &past[(his - 1) * 300..his * 300]);
    assert!(moved > 1e-3, "the pinch moves the block ({moved} m)");
    for k in 0..steps {
        let off = worst(&ours[k], &mean[k]);
        assert!(off < 1e-6, "step {k}: the views' mean is off by {off} m");
    }
    // The network is not symmetric by itself: the views' mean is not its own prediction.
    let apart = worst(&ours[steps - 1], &own[steps - 1]);
    assert!(apart > 1e-5, "the views agree to {apart} m");
    // Every tape predicts the same, and one graph at a time as in a batch.
    for taping in [Taping::Weights, Taping::Inputs, Taping::Nothing] {
        let tape = viewed.rollout_taping(2, &past, &tool, steps, taping);
        assert_eq!(tape.predictions, ours);
    }
    let first = viewed.predict(1, &past[..his * 300], &tool[..tool.len() / 2], steps);
    for k in 0..steps {
        assert_eq!(first[k], ours[k][..300]);
    }
}

#[test]
fn a_model_of_quarter_turns_and_mirror_images_has_their_symmetry() {
    let device = Device::flex();
    let model = viewed_model(&device, 22, 4, true);
    let (his, steps) = (model.config.n_his, 3);
    let (past, tool) = scene(his, steps);
    let direct = DirectModel::from_model(&model);
    let base = direct.predict(2, &past, &tool, steps);
    let quarter = |p: [f32; 3]| [-p[1], p[0], p[2]];
    let mirror = |p: [f32; 3]| [-p[0], p[1], p[2]];
    // The network sees offsets and heights only, so any vertical serves: a shifted scene gives
    // the shifted prediction.
    let shift = |p: [f32; 3]| [p[0] + 0.013, p[1] - 0.007, p[2]];
    type Transform<'a> = (&'a str, &'a dyn Fn([f32; 3]) -> [f32; 3]);
    let transforms: [Transform; 3] = [
        ("a quarter turn", &quarter),
        ("a mirror image", &mirror),
        ("a shift", &shift),
    ];
    for (name, t) in transforms {
        let past_t: Vec<[f32; 3]> = past.iter().map(|&p| t(p)).collect();
        let tool_t: Vec<[f32; 3]> = tool.iter().map(|&p| t(p)).collect();
        let pred = direct.predict(2, &past_t, &tool_t, steps);
        for k in 0..steps {
            let expected: Vec<[f32; 3]> = base[k].iter().map(|&p| t(p)).collect();
            let off = worst(&pred[k], &expected);
            assert!(off < 2e-6, "{name}, step {k}: off by {off} m");
        }
    }
    // Without the views the same weights have no such symmetry.
    let alone = DirectModel::from_model(&one_view(&model));
    let own = alone.predict(2, &past, &tool, steps);
    let past_t: Vec<[f32; 3]> = past.iter().map(|&p| quarter(p)).collect();
    let tool_t: Vec<[f32; 3]> = tool.iter().map(|&p| quarter(p)).collect();
    let turned = alone.predict(2, &past_t, &tool_t, steps);
    let expected: Vec<[f32; 3]> = own[steps - 1].iter().map(|&p| quarter(p)).collect();
    let off = worst(&turned[steps - 1], &expected);
    assert!(
        off > 1e-5,
        "the network alone turns with its scene to {off} m"
    );
}

#[test]
fn the_gradients_of_several_views_are_the_sums_of_their_views() {
    let device = Device::flex();
    let model = viewed_model(&device, 23, 3, true);
    let plain = one_view(&model);
    let (his, steps) = (model.config.n_his, 3);
    let (past, tool) = scene(his, steps);
    let viewed = DirectModel::from_model(&model);
    let alone = DirectModel::from_model(&plain);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let g: Vec<Vec<[f32; 3]>> = (0..steps)
        .map(|_| {
            (0..600)
                .map(|_| [0, 1, 2].map(|_| rng.random_range(-1.0f32..1.0)))
                .collect()
        })
        .collect();
    let tape = viewed.rollout(2, &past, &tool, steps);
    let ours = viewed.rollout_input_gradients(&tape, &g);
    let ours_weights = viewed.rollout_backward(&tape, &g).params(&model.gnn);
    let views = model.config.views();
    let scale = 1.0 / views.len() as f32;
    let mut want_past = vec![[0.0f32; 3]; past.len()];
    let mut want_tool = vec![[0.0f32; 3]; tool.len()];
    let mut want_weights: Option<Vec<(_, Vec<f32>)>> = None;
    for v in &views {
        let past_v: Vec<[f32; 3]> = past.iter().map(|&p| map(v, p)).collect();
        let tool_v: Vec<[f32; 3]> = tool.iter().map(|&p| map(v, p)).collect();
        let g_v: Vec<Vec<[f32; 3]>> = g
            .iter()
            .map(|s| s.iter().map(|&x| map(v, x).map(|y| y * scale)).collect())
            .collect();
        let t = alone.rollout(2, &past_v, &tool_v, steps);
        let inputs = alone.rollout_input_gradients(&t, &g_v);
        for (w, &x) in want_past.iter_mut().zip(&inputs.past) {
            let x = map_back(v, x);
            (0..3).for_each(|i| w[i] += x[i]);
        }
        for (w, &x) in want_tool.iter_mut().zip(&inputs.tool) {
            let x = map_back(v, x);
            (0..3).for_each(|i| w[i] += x[i]);
        }
        let weights = alone.rollout_backward(&t, &g_v).params(&plain.gnn);
        match &mut want_weights {
            None => want_weights = Some(weights),
            Some(acc) => {
                for ((_, a), (_, w)) in acc.iter_mut().zip(&weights) {
                    a.iter_mut().zip(w).for_each(|(a, w)| *a += w);
                }
            }
        }
    }
    let norm = |v: &[[f32; 3]]| v.iter().flatten().map(|x| x * x).sum::<f32>().sqrt();
    for (name, ours, want) in [
        ("object_past", &ours.past, &want_past),
        ("tool", &ours.tool, &want_tool),
    ] {
        let (off, size) = (worst(ours, want), norm(want));
        assert!(
            size > 0.0 && off <= 1e-5 * size,
            "{name}: off by {off} of {size}"
        );
    }
    let want_weights = want_weights.unwrap();
    assert_eq!(ours_weights.len(), want_weights.len());
    for ((id, a), (id_w, w)) in ours_weights.iter().zip(&want_weights) {
        assert_eq!(id, id_w);
        let size = w.iter().map(|x| x * x).sum::<f32>().sqrt();
        let off = a
            .iter()
            .zip(w)
            .map(|(a, w)| (a - w).abs())
            .fold(0.0, f32::max);
        assert!(
            off <= 1e-5 * size.max(1e-12),
            "a weight gradient off by {off} of {size}"
        );
    }
}
