//! Datasets over episode folders: discovery, validation errors, splits, statistics, and a real
//! recorded episode.

use std::path::Path;

use robocraft_data::{
    record_episode, Dataset, Episode, EpisodeMeta, FrameMeta, GripSource, RecordSpec, SplitParams,
    EPISODE_FORMAT,
};
use robocraft_sim::{Grip, GripPhase, Scene};

/// An episode of two grips whose 4 particles move +1 mm in x per frame and whose fingers
/// move +2 mm in y per frame, with `offset` added to every position.
fn synthetic(offset: f32) -> Episode {
    let frames_per_grip = 3;
    let (n, f) = (4, 2);
    let mut frames = Vec::new();
    let (mut gt, mut tools) = (Vec::new(), Vec::new());
    for grip in 0..2 {
        for k in 0..frames_per_grip {
            let t = grip * frames_per_grip + k;
            for i in 0..n {
                gt.extend_from_slice(&[offset + 0.001 * t as f32, 0.01 * i as f32, 0.0]);
            }
            let mut poses = Vec::new();
            for j in 0..f {
                let p = [j as f32, 0.002 * t as f32, 0.04, 1.0, 0.0, 0.0, 0.0];
                tools.extend_from_slice(&p);
                poses.push(p);
            }
            frames.push(FrameMeta {
                time: t as f64 * 0.004,
                grip,
                phase: if k == 0 {
                    GripPhase::Start
                } else {
                    GripPhase::Close
                },
                tools: poses,
            });
        }
    }
    Episode {
        meta: EpisodeMeta {
            format: EPISODE_FORMAT,
            scene: Scene::default(),
            seed: Some(0),
            episode: None,
            frame_sets: false,
            recording: None,
            grips: vec![Grip::new(0.0, 0.0, 0.002, 0.0, 0.02); 2],
            particles: n,
            tracked: (0..n).collect(),
            frames,
            substeps: 0,
            sim_seconds: 0.0,
            wall_seconds: 0.0,
        },
        gt,
        tools,
        gt_full: vec![0.0; 2 * n * 3],
    }
}

fn write_root(root: &Path, count: usize) {
    for i in 0..count {
        synthetic(i as f32)
            .write(&root.join(format!("episode_{i:04}")))
            .unwrap();
    }
}

#[test]
fn a_root_lists_complete_episodes_and_reports_incomplete_ones() {
    let dir = tempfile::tempdir().unwrap();
    write_root(&dir.path().join("shard0"), 3);
    write_root(&dir.path().join("shard1"), 2);
    // A killed episode: arrays but no episode.json.
    let partial = dir.path().join("shard1/episode_0009");
    synthetic(0.0).write(&partial).unwrap();
    std::fs::remove_file(partial.join("episode.json")).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.len(), 5);
    assert_eq!(ds.frames(), 5 * 6);
    assert_eq!(ds.names()[3], "shard1/episode_0000");
    assert_eq!(ds.incomplete, vec![partial]);
    // One episode folder is a dataset of one.
    let one = Dataset::open(&dir.path().join("shard0/episode_0001")).unwrap();
    assert_eq!(one.len(), 1);
}

#[test]
fn bad_episodes_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    write_root(dir.path(), 2);
    let ep = dir.path().join("episode_0001");
    std::fs::remove_file(ep.join("gt.npy")).unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("episode_0001") && e.contains("gt.npy"), "{e}");

    // Frame count mismatch between episode.json and the arrays.
    synthetic(1.0).write(&ep).unwrap();
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ep.join("episode.json")).unwrap()).unwrap();
    meta["frames"].as_array_mut().unwrap().pop();
    std::fs::write(ep.join("episode.json"), meta.to_string()).unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("lists 5 frames but gt.npy has 6"), "{e}");

    // Wrong shape: a 2-D gt.npy.
    synthetic(1.0).write(&ep).unwrap();
    robocraft_geom::io::write_npy(&ep.join("gt.npy"), &[6, 12], &[0.0; 72]).unwrap();
    let e = Dataset::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("gt.npy") && e.contains("not 3-dimensional"),
        "{e}"
    );

    let empty = tempfile::tempdir().unwrap();
    let e = Dataset::open(empty.path()).unwrap_err().to_string();
    assert!(e.contains("holds no episode"), "{e}");
}

#[test]
fn statistics_count_steps_within_grips_only() {
    let dir = tempfile::tempdir().unwrap();
    write_root(dir.path(), 2);
    let ds = Dataset::open(dir.path()).unwrap();
    let s = ds.stats(&[0, 1]).unwrap();
    // 2 episodes × 2 grips × 2 steps within a grip.
    assert_eq!((s.frames, s.steps), (12, 8));
    // Particles move 1 mm in x each step; the step across grips (a withdraw) is left out.
    // (f32 positions near 1 m carry about 1e-7 m of rounding.)
    assert!(
        (s.displacement.mean[0] - 0.001).abs() < 1e-6 && s.displacement.std[0] < 1e-6,
        "{:?}",
        s.displacement
    );
    assert!(s.displacement.mean[1].abs() < 1e-12);
    assert!((s.tool_displacement.mean[1] - 0.002).abs() < 1e-6);
    // x positions: offsets 0 and 1 m plus 0..5 mm; mean 0.5025 m.
    assert!(
        (s.position.mean[0] - 0.5025).abs() < 1e-6,
        "{:?}",
        s.position
    );
    assert!((s.position.std[0] - 0.5).abs() < 1e-3);
    assert!(ds.stats(&[5]).is_err());
}

#[test]
fn splits_of_a_root_follow_names_and_seed() {
    let dir = tempfile::tempdir().unwrap();
    write_root(dir.path(), 10);
    let ds = Dataset::open(dir.path()).unwrap();
    let s = ds.split(&SplitParams::default()).unwrap();
    assert_eq!((s.train.len(), s.valid.len(), s.test.len()), (8, 1, 1));
    assert_eq!(s, ds.split(&SplitParams::default()).unwrap());
    let bad = SplitParams {
        valid: 0.6,
        test: 0.5,
        seed: 0,
    };
    assert!(ds.split(&bad).is_err());
}

#[test]
fn a_recorded_episode_conserves_its_particles_and_round_trips() {
    let mut scene = Scene::default();
    scene.object.particles = 1000;
    let grips = [Grip::new(0.0, 0.0, 0.002, 0.3, 0.03)];
    let mut frames_seen = 0;
    let ep = record_episode(
        &RecordSpec {
            scene: &scene,
            grips: GripSource::Fixed(&grips),
            seed: Some(1),
            episode: Some(4),
            tracked: 300,
        },
        &mut |e| {
            if let robocraft_data::RecordEvent::Frame(..) = e {
                frames_seen += 1;
            }
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(frames_seen, 41);
    assert_eq!((ep.frames(), ep.tracked(), ep.fingers()), (41, 300, 2));
    // Tracked indices are distinct particles.
    let mut t = ep.meta.tracked.clone();
    t.sort_unstable();
    t.dedup();
    assert_eq!(t.len(), 300);
    let dir = tempfile::tempdir().unwrap();
    ep.write(dir.path()).unwrap();
    let back = Dataset::open(dir.path()).unwrap();
    assert_eq!(back.episodes[0].gt, ep.gt);
    assert_eq!(back.episodes[0].meta.episode, Some(4));
    // A bad grip is refused before anything runs, naming it.
    let bad = [Grip::new(0.0, 0.0, 0.002, 0.0, -0.01)];
    let e = record_episode(
        &RecordSpec {
            scene: &scene,
            grips: GripSource::Fixed(&bad),
            seed: None,
            episode: None,
            tracked: 300,
        },
        &mut |_| Ok(()),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("grip 0"), "{e}");
}

#[test]
fn a_shaping_episode_draws_each_grip_from_the_state_and_is_the_same_for_the_same_seed() {
    let mut scene = Scene::default();
    scene.object.particles = 800;
    scene.gripper.close_frames = 6;
    scene.gripper.open_frames = 2;
    let policy = robocraft_data::GripPolicy::default();
    let center = robocraft_data::collect::object_center(&scene).unwrap();
    let record = |seed: u64| {
        record_episode(
            &RecordSpec {
                scene: &scene,
                grips: GripSource::Policy {
                    policy: &policy,
                    count: 3,
                    center,
                },
                seed: Some(seed),
                episode: Some(2),
                tracked: 100,
            },
            &mut |_| Ok(()),
        )
        .unwrap()
    };
    let a = record(11);
    assert_eq!(a.meta.grips.len(), 3);
    assert_eq!(a.frames(), 1 + 3 * 8);
    let b = record(11);
    assert_eq!(a.meta.grips, b.meta.grips);
    assert!(a.gt == b.gt, "the same seed gave other particles");
    assert_ne!(a.meta.grips, record(12).meta.grips);
    // Each grip is the policy's draw from the state the one before left.
    let full = a.meta.particles * 3;
    let mut rng = robocraft_data::GripPolicy::episode_rng(11, 2);
    let start: Vec<[f32; 3]> = {
        let sim = robocraft_sim::Simulator::new(&scene).unwrap();
        sim.mpm().positions()
    };
    assert_eq!(
        policy.next_grip(&mut rng, center, &start, &scene),
        a.meta.grips[0]
    );
    let after_first: Vec<[f32; 3]> = a.gt_full[..full]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    assert_eq!(
        policy.next_grip(&mut rng, center, &after_first, &scene),
        a.meta.grips[1]
    );
}
