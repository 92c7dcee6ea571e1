//! Training: resuming exactly, fine-tuning, perceived data, the rigid head.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use robocraft_dynamics::config::{ModelConfig, Source};
use robocraft_dynamics::{
    to_points, train, DynamicsModel, Gnn, GnnConfig, Normalization, TrainConfig, TrainEvent,
    TrainRun,
};

mod common;
use common::*;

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
    // The stage it started from is recorded whole, so a chain of fine-tunes can be retraced.
    assert_eq!(
        config.provenance.init_provenance.as_deref(),
        Some(&initial.provenance)
    );
    assert_eq!(initial.provenance.init_provenance, None);
    // The statistics come from the initial model, not from the data.
    let mut edited = initial.clone();
    edited.normalization.displacement_std = [1.25e-4; 3];
    edited.write(&first.join("config.json")).unwrap();
    let mut r = run(&data, &dir.path().join("again"), 1, false);
    r.init = Some(first.clone());
    train(&r, &mut |_| {}).unwrap();
    let again = ModelConfig::read(&dir.path().join("again/config.json")).unwrap();
    assert_eq!(again.normalization.displacement_std, [1.25e-4; 3]);
    // The same weights may be fine-tuned into each grip's frame: only the inputs turn, so the
    // run starts from the initial model's weights and scores them in the new frame.
    let mut r = run(&data, &dir.path().join("framed"), 1, false);
    r.init = Some(first.clone());
    r.gnn.grip_frame = true;
    let mut framed_valid = None;
    train(&r, &mut |e| {
        if let TrainEvent::Start { init_valid: v, .. } = e {
            framed_valid = v;
        }
    })
    .unwrap();
    let framed_valid = framed_valid.expect("a validation score of the initial model");
    assert_ne!(framed_valid, before, "the grips were not turned");
    let framed = ModelConfig::read(&dir.path().join("framed/config.json")).unwrap();
    assert!(framed.gnn.grip_frame);
    assert_eq!(
        GnnConfig {
            grip_frame: false,
            ..framed.gnn
        },
        initial.gnn
    );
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

#[test]
fn a_grip_frame_model_trains_on_each_grip_turned_and_keeps_the_setting() {
    let dir = tempfile::tempdir().unwrap();
    let data: PathBuf = dir.path().join("data");
    tiny_dataset(&data);
    let config = GnnConfig {
        grip_frame: true,
        ..GnnConfig::default()
    };
    let opened =
        robocraft_dynamics::DynamicsData::open(std::slice::from_ref(&data), Source::Gt, &config)
            .unwrap();
    let k = config.tool_points_per_finger();
    let centroid = |pts: &[[f32; 3]]| {
        let s = pts
            .iter()
            .fold([0.0f32; 2], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / pts.len() as f32, s[1] / pts.len() as f32]
    };
    let mut grips = 0;
    for episode in &opened.episodes {
        let mut turned = episode.clone();
        turned.turn_into_grip_frames(k);
        for t in 0..episode.frames() {
            // Distances within a row are kept; the fingers of a grip's rows close along x.
            let (a, b) = (episode.object_at(t), turned.object_at(t));
            let dist = |p: &[[f32; 3]], i: usize, j: usize| {
                ((p[i][0] - p[j][0]).powi(2) + (p[i][1] - p[j][1]).powi(2)).sqrt()
            };
            assert!((dist(a, 0, 150) - dist(b, 0, 150)).abs() < 1e-6);
            assert!((a[7][2] - b[7][2]).abs() < 1e-9, "heights stay");
            let tool = turned.tool_at(t);
            let (c0, c1) = (centroid(&tool[..k]), centroid(&tool[k..2 * k]));
            assert!(
                (c1[1] - c0[1]).abs() < 1e-5,
                "row {t}: fingers {c0:?} {c1:?}"
            );
            assert!(c1[0] > c0[0], "row {t}: finger 1 on +x");
            if episode.grip_start[t] == t {
                grips += 1;
            }
        }
    }
    assert!(grips >= 2, "{grips} grips turned");
    let out = dir.path().join("model");
    let mut grip_run = run(&data, &out, 1, false);
    grip_run.gnn = config;
    train(&grip_run, &mut |_| {}).unwrap();
    let saved = ModelConfig::read(&out.join(robocraft_dynamics::store::CONFIG)).unwrap();
    assert!(
        saved.gnn.grip_frame,
        "the model folder records the grip frame"
    );
}
