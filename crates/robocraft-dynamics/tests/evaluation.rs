//! Open-loop evaluation: the still baseline, the motion explained, longer model steps.

use burn::prelude::*;
use robocraft_dynamics::config::Source;
use robocraft_dynamics::GnnConfig;
use robocraft_sim::{Grip, GripperTrajectory};

mod common;
use common::*;

/// The tiny collection, read for `config`; the folder lives as long as the guard.
fn tiny_data(config: &GnnConfig) -> (tempfile::TempDir, robocraft_dynamics::DynamicsData) {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().join("data");
    tiny_dataset(&data_dir);
    let data = robocraft_dynamics::DynamicsData::open(&[data_dir], Source::Gt, config).unwrap();
    (dir, data)
}

#[test]
fn a_model_that_moves_nothing_scores_the_still_baseline() {
    let config = GnnConfig::default();
    let (_dir, data) = tiny_data(&config);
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
    // It carries none of the true motion, and has no direction to align.
    assert!(report.motion_gain.abs() < 1e-12 && report.motion_alignment == 0.0);
    for g in &report.per_grip {
        assert_eq!(g.step, 40);
        assert!(
            g.still_emd > 0.0 && g.explained.unwrap().abs() < 1e-9,
            "{g:?}"
        );
        assert!(
            g.gain.unwrap().abs() < 1e-12 && g.alignment.is_none(),
            "{g:?}"
        );
    }
    assert!(
        report.spacing > 0.006 && report.spacing < 0.0075,
        "{}",
        report.spacing
    );
}

/// The scores of a predictor that moves each particle from `a`, where it was before a grip, to
/// `f(a, b)`, given `b`, where the recording has it at each predicted frame.
fn moved_by(
    data: &robocraft_dynamics::DynamicsData,
    stride: usize,
    f: impl Fn(&[f32; 3], &[f32; 3]) -> [f32; 3],
) -> robocraft_dynamics::EvalReport {
    let mut predict = |e: usize, s: usize, steps: usize| {
        let ep = &data.episodes[e];
        let first = ep.object_at(s);
        Ok((1..=steps)
            .map(|k| {
                let t = ep.object_at(s + k * stride);
                first.iter().zip(t).map(|(a, b)| f(a, b)).collect()
            })
            .collect())
    };
    robocraft_dynamics::evaluate_predictions(data, &[0, 1, 2], stride, &mut predict, &mut |_| {})
        .unwrap()
}

#[test]
fn a_predictor_of_the_true_motion_explains_all_of_it() {
    let config = GnnConfig::default();
    let (_dir, data) = tiny_data(&config);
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
        for v in [report.motion_gain, report.motion_alignment] {
            assert!((v - 1.0).abs() < 1e-12, "{v}");
        }
        // Halfway between the first frame and the truth, particle by particle: part of the
        // motion, neither none nor all of it (the EMD need not halve exactly, since the optimal
        // matching of the halfway cloud may differ from the tracking).
        let report = moved_by(&data, stride, |a, b| [0, 1, 2].map(|i| 0.5 * (a[i] + b[i])));
        for share in [report.motion_explained, report.motion_explained_median] {
            assert!((0.3..0.8).contains(&share), "{share}");
        }
        // It carries half of the true motion, along it: gain ½, alignment 1, grip by grip.
        assert!(
            (report.motion_gain - 0.5).abs() < 1e-4,
            "{}",
            report.motion_gain
        );
        assert!((report.motion_alignment - 1.0).abs() < 1e-6);
        for g in &report.per_grip {
            assert!((g.gain.unwrap() - 0.5).abs() < 1e-4, "{g:?}");
        }
        // Every particle moved across its true motion as far as it truly moved, by a turn of
        // each displacement a quarter round about the vertical: no gain, no alignment, however
        // far the particles move.
        let report = moved_by(&data, stride, |a, b| {
            [a[0] - (b[1] - a[1]), a[1] + (b[0] - a[0]), a[2]]
        });
        assert!(report.motion_gain.abs() < 1e-4, "{}", report.motion_gain);
        assert!(
            report.motion_alignment.abs() < 1e-4,
            "{}",
            report.motion_alignment
        );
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

#[test]
fn every_grip_starts_from_the_state_before_it_as_the_planner_rolls_it_out() {
    let dir = tempfile::tempdir().unwrap();
    let grips = [
        Grip::new(0.0, 0.0, 0.002, 0.3, 0.03),
        Grip::new(0.01, -0.005, 0.002, 1.7, 0.025),
    ];
    let ep = coarse_episode(dir.path(), &grips);
    let scene = ep.meta.scene.clone();
    let runs = ep.grip_frames();
    assert_eq!(
        runs,
        vec![(0, 40), (41, 80)],
        "the second grip records no start frame"
    );

    let config = GnnConfig {
        time_step: 4,
        ..GnnConfig::default()
    };
    let data =
        robocraft_dynamics::DynamicsData::open(&[dir.path().to_path_buf()], Source::Gt, &config)
            .unwrap();
    let arrays = &data.episodes[0];
    // Both grips span 41 frames: the second from the first's last state.
    assert_eq!(arrays.frames(), 82);
    assert_eq!((arrays.grip_start[40], arrays.grip_end[40]), (0, 40));
    assert_eq!((arrays.grip_start[41], arrays.grip_end[41]), (41, 81));
    let recorded = |t: usize| -> Vec<[f32; 3]> {
        ep.frame(t)
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect()
    };
    // The first grip starts from the object before its fingers came down: they landed clear
    // of it here, so that is the recorded first frame to the bit.
    assert_eq!(
        arrays.object_at(0),
        ep.initial().unwrap().unwrap().as_slice()
    );
    assert_eq!(arrays.object_at(0), recorded(0).as_slice());
    // Each grip ends where the loop observes it, settled after the fingers withdrew, and the
    // next starts there.
    let settled = |k: usize| ep.settled(k).unwrap();
    assert_eq!(arrays.object_at(40), settled(0).as_slice());
    assert_eq!(arrays.object_at(41), settled(0).as_slice());
    assert_ne!(arrays.object_at(40), recorded(40).as_slice());
    assert_eq!(arrays.object_at(39), recorded(39).as_slice());
    assert_eq!(arrays.object_at(42), recorded(41).as_slice());
    assert_eq!(arrays.object_at(81), settled(1).as_slice());
    assert!(ep.settled(2).is_none());
    // The inserted start places the fingers where the grip's trajectory starts: for the first
    // grip, whose start is recorded, that is the recorded start.
    let tools = robocraft_dynamics::ToolPoints::new(&config, &scene.fingers);
    let start = |g: &Grip| {
        let poses = GripperTrajectory::new(g, &scene).poses_at(0.0);
        tools.place(&poses.map(|p| p.to_array7())).unwrap()
    };
    let close = |a: &[[f32; 3]], b: &[[f32; 3]]| {
        a.iter()
            .zip(b)
            .all(|(p, q)| (0..3).all(|i| (p[i] - q[i]).abs() < 1e-5))
    };
    assert!(close(&start(&grips[0]), arrays.tool_at(0)));
    assert!(close(&start(&grips[1]), arrays.tool_at(41)));
    // One closing frame later the fingers are where the recording has them.
    assert!(close(
        &tools.place(&ep.meta.frames[41].tools).unwrap(),
        arrays.tool_at(42)
    ));
    // Whole-grip samples: one a grip, each from its start.
    assert_eq!(data.samples(&[0], 10, 4), vec![(0, 0), (0, 41)]);
    // The evaluation scores both grips at their last frame, 40 frames on.
    let still = still_model(config, &Device::flex());
    let report = robocraft_dynamics::evaluate(&still, &data, &[0], &mut |_| {}).unwrap();
    assert_eq!(report.per_grip.len(), 2);
    assert!(report.per_grip.iter().all(|g| g.step == 40), "{report:?}");
}

#[test]
fn an_ensemble_scores_the_mean_of_its_models_predictions() {
    let config = GnnConfig::default();
    let (_dir, data) = tiny_data(&config);
    let device = Device::flex();
    let lively = lively_model(&device, 3);
    let still = still_model(config.clone(), &device);
    let episodes = [0, 1, 2];
    let alone = robocraft_dynamics::evaluate(&lively, &data, &episodes, &mut |_| {}).unwrap();
    assert!(
        alone.motion_explained.abs() > 1e-3,
        "the model moves the block"
    );
    let scores = |r: &robocraft_dynamics::EvalReport| -> Vec<f64> {
        let mut v = vec![r.cd, r.emd, r.hd, r.motion_explained];
        v.extend(r.per_grip.iter().map(|g| g.emd));
        v.extend(r.horizon.iter().map(|h| h.emd));
        v
    };
    // One model, or one model twice ((x + x) / 2 = x), scores as the model alone, to the bit.
    for models in [vec![&lively], vec![&lively, &lively]] {
        let r =
            robocraft_dynamics::evaluate_ensemble(&models, &data, &episodes, &mut |_| {}).unwrap();
        assert_eq!(scores(&r), scores(&alone), "{} models", models.len());
    }

    // Beside a model that moves nothing, the ensemble predicts half of each particle's motion.
    let engine = robocraft_dynamics::engine::Engine::for_model(&lively);
    let mut halfway = |e: usize, s: usize, steps: usize| {
        let (past, tool, _) = data.batch(&[(e, s)], config.n_his, steps, 1, None, &device);
        let first = data.episodes[e].object_at(s);
        Ok(engine
            .rollout_points(&lively, &past, &tool, steps)
            .into_iter()
            .map(|frame| {
                frame
                    .iter()
                    .zip(first)
                    .map(|(p, f)| [0, 1, 2].map(|k| f[k] + 0.5 * (p[k] - f[k])))
                    .collect()
            })
            .collect())
    };
    let want =
        robocraft_dynamics::evaluate_predictions(&data, &episodes, 1, &mut halfway, &mut |_| {})
            .unwrap();
    let got =
        robocraft_dynamics::evaluate_ensemble(&[&lively, &still], &data, &episodes, &mut |_| {})
            .unwrap();
    for (g, w) in scores(&got).iter().zip(scores(&want)) {
        assert!((g - w).abs() <= 1e-6 * w.abs().max(1e-3), "{g} against {w}");
    }
    assert_ne!(scores(&got), scores(&alone));

    // Models that step over different frames cannot be averaged frame by frame.
    let coarse = still_model(
        GnnConfig {
            time_step: 4,
            ..config.clone()
        },
        &device,
    );
    let err =
        robocraft_dynamics::evaluate_ensemble(&[&lively, &coarse], &data, &episodes, &mut |_| {})
            .unwrap_err()
            .to_string();
    assert!(
        err.contains("different frames") && err.contains("1 and 4"),
        "{err}"
    );
    // Nor can models that see other tool particles than the episodes were read for.
    let ringed = still_model(
        GnnConfig {
            tool_rings: config.tool_rings + 1,
            ..config
        },
        &device,
    );
    let err =
        robocraft_dynamics::evaluate_ensemble(&[&lively, &ringed], &data, &episodes, &mut |_| {})
            .unwrap_err()
            .to_string();
    assert!(err.contains("different particles"), "{err}");
    let err = robocraft_dynamics::evaluate_ensemble(&[], &data, &episodes, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("needs a model"), "{err}");
}
