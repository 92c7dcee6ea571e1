//! Recordings in and plans out, on a small synthetic episode: two grips seen by two small
//! cameras, written as an MCAP with clock offsets and jitter between the cameras, imported
//! back.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use robocraft_data::{frame_dir, Episode, EpisodeMeta, FrameMeta, EPISODE_FORMAT};
use robocraft_geom::{Camera, FingerShape, Intrinsics, Pose};
use robocraft_rgbd::{write_frame_set, FrameSet, RgbdImage, ToolState};
use robocraft_rig::config::{FingerGeometry, GripperTopics, PoseSpec, RigCamera, Workspace};
use robocraft_rig::{import, write_recording, RecordingOptions, Rig, RigConfig, RobotPlan};
use robocraft_sim::{Grip, GripperTrajectory, Scene};

fn camera(name: &str, x: f32) -> Camera {
    Camera {
        name: name.into(),
        intrinsics: Intrinsics {
            width: 32,
            height: 24,
            fx: 30.0,
            fy: 30.0,
            cx: 15.5,
            cy: 11.5,
        },
        world_from_camera: Pose::look_at(
            Vector3::new(x, -0.3, 0.25),
            Vector3::zeros(),
            Vector3::z(),
        )
        .unwrap(),
        depth_scale: 1000.0,
    }
}

fn rig_config(cameras: &[Camera]) -> RigConfig {
    const H: f64 = std::f64::consts::FRAC_1_SQRT_2;
    RigConfig {
        cameras: cameras
            .iter()
            .map(|c| RigCamera {
                name: c.name.clone(),
                depth_topic: format!("/{}/aligned_depth_to_color/image_raw", c.name),
                color_topic: format!("/{}/color/image_raw", c.name),
                info_topic: format!("/{}/color/camera_info", c.name),
                points_topic: None,
                table_from_camera: PoseSpec::Quaternion(
                    c.world_from_camera.to_array7().map(|v| v as f64),
                ),
                depth_scale: 1000.0,
            })
            .collect(),
        gripper: GripperTopics {
            pose_topic: "/ee_pose".into(),
            tf_child_frame: None,
            opening_topic: "/joint_states".into(),
            opening_joints: vec!["panda_finger_joint1".into(), "panda_finger_joint2".into()],
        },
        // The base 40 cm behind the table's origin, turned a quarter about z.
        table_from_base: PoseSpec::Quaternion([-0.4, 0.05, 0.0, H, 0.0, 0.0, H]),
        // A Franka TCP: z points down the fingers, y is the closing axis.
        ee_from_grip: PoseSpec::Quaternion([0.0, 0.0, 0.0, 0.0, H, H, 0.0]),
        fingers: FingerGeometry {
            shape: FingerShape::Cylinder,
            radius: 0.01,
            length: 0.08,
        },
        opening: 0.08,
        workspace: Workspace {
            min: [-0.8, -0.8, -0.1],
            max: [0.8, 0.8, 0.8],
        },
        tolerance_s: 0.02,
        grip_threshold: 0.0005,
        approach: 0.05,
        speed: 0.05,
        gap_speed: 0.02,
    }
}

fn grips() -> Vec<Grip> {
    vec![
        Grip::new(0.01, -0.005, 0.004, 0.4, 0.02),
        Grip::new(-0.008, 0.012, 0.006, 2.1, 0.035),
    ]
}

/// An episode of the two grips with frame sets whose pixels say which frame and camera they
/// are, so that a frame set put in the wrong place is seen.
fn synthetic_episode(dir: &Path) -> Vec<Camera> {
    let mut scene = Scene::default();
    scene.gripper.close_frames = 6;
    scene.gripper.open_frames = 3;
    let cameras = vec![camera("cam0", -0.2), camera("cam1", 0.25)];
    let mut frames = Vec::new();
    let mut tools = Vec::new();
    for (k, grip) in grips().iter().enumerate() {
        let traj = GripperTrajectory::new(grip, &scene);
        for j in 0..=traj.frames() {
            let t = j as f32 * traj.frame_dt;
            let poses: Vec<[f32; 7]> = traj.poses_at(t).iter().map(|p| p.to_array7()).collect();
            tools.extend(poses.iter().flatten().copied());
            let index = frames.len();
            let states: Vec<ToolState> = traj
                .poses_at(t)
                .iter()
                .enumerate()
                .map(|(i, p)| ToolState::finger(i, p, FingerShape::Cylinder, 0.01, 0.08))
                .collect();
            let images: Vec<RgbdImage> = cameras
                .iter()
                .enumerate()
                .map(|(c, cam)| {
                    let n = (cam.intrinsics.width * cam.intrinsics.height) as usize;
                    RgbdImage {
                        width: cam.intrinsics.width as usize,
                        height: cam.intrinsics.height as usize,
                        depth: (0..n)
                            .map(|p| (300 + index * 7 + c * 100 + p % 50) as u16)
                            .collect(),
                        color: (0..n)
                            .map(|p| [index as u8, c as u8, (p % 251) as u8])
                            .collect(),
                    }
                })
                .collect();
            let refs: Vec<&RgbdImage> = images.iter().collect();
            write_frame_set(&frame_dir(dir, index), &cameras, &refs, &states).unwrap();
            frames.push(FrameMeta {
                time: index as f64 * traj.frame_dt as f64,
                grip: k,
                phase: traj.phase(j),
                tools: poses,
            });
        }
    }
    let episode = Episode {
        meta: EpisodeMeta {
            format: EPISODE_FORMAT,
            scene,
            seed: None,
            episode: None,
            frame_sets: true,
            recording: Some("synthetic".into()),
            grips: grips(),
            particles: 0,
            tracked: Vec::new(),
            frames,
            substeps: 0,
            sim_seconds: 0.0,
            wall_seconds: 0.0,
        },
        gt: Vec::new(),
        tools,
        gt_full: Vec::new(),
    };
    episode.write(dir).unwrap();
    cameras
}

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    episode: PathBuf,
    rig: Rig,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let episode = root.join("source");
    let cameras = synthetic_episode(&episode);
    let rig = Rig::new(rig_config(&cameras)).unwrap();
    Fixture {
        _dir: dir,
        root,
        episode,
        rig,
    }
}

fn assert_grips_close(got: &[Grip], want: &[Grip], mm: f32, deg: f32) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        let position = ((g.x - w.x).powi(2) + (g.y - w.y).powi(2) + (g.z - w.z).powi(2)).sqrt();
        assert!(position < mm * 1e-3, "{g:?} vs {w:?}: {position} m");
        assert!((g.d - w.d).abs() < mm * 1e-3, "{g:?} vs {w:?}");
        for (a, b) in [(g.rz, w.rz), (g.rx, w.rx), (g.ry, w.ry)] {
            assert!((a - b).abs().to_degrees() < deg, "{g:?} vs {w:?}");
        }
    }
}

#[test]
fn an_imported_recording_is_the_episode_it_was_made_from() {
    let f = fixture();
    let mcap = f.root.join("recording.mcap");
    write_recording(&f.episode, &f.rig, &RecordingOptions::default(), &mcap).unwrap();
    let out = f.root.join("imported");
    let report = import(&mcap, &f.rig, &out, &mut |_| {}).unwrap();
    let source = Episode::read(&f.episode).unwrap();
    let got = Episode::read(&out).unwrap();
    assert_eq!(report.frame_sets, source.frames(), "{report:?}");
    assert!(
        report.dropped.is_empty() && report.truncated.is_none(),
        "{report:?}"
    );
    assert_eq!(report.outside_grips, 0);
    assert!(!got.has_ground_truth());
    assert_eq!(got.meta.recording.as_deref(), Some("recording.mcap"));
    // The grips recovered from the opening are the executed ones.
    assert_grips_close(&got.meta.grips, &grips(), 0.01, 0.01);
    // Frames, phases and finger poses as recorded.
    assert_eq!(got.grip_frames(), source.grip_frames());
    for (a, b) in got.meta.frames.iter().zip(&source.meta.frames) {
        assert_eq!(a.phase, b.phase);
        for (p, q) in a.tools.iter().flatten().zip(b.tools.iter().flatten()) {
            assert!((p - q).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }
    // The images bit for bit, the cameras to float precision.
    for t in 0..source.frames() {
        let (a, b) = (
            FrameSet::read(&frame_dir(&out, t)).unwrap(),
            FrameSet::read(&frame_dir(&f.episode, t)).unwrap(),
        );
        for (x, y) in a.images.iter().zip(&b.images) {
            assert_eq!(x.as_ref().unwrap(), y.as_ref().unwrap(), "frame {t}");
        }
        for (x, y) in a.cameras.iter().zip(&b.cameras) {
            assert_eq!(x.intrinsics, y.intrinsics);
            let (m, n) = (
                x.world_from_camera.to_matrix_row_major(),
                y.world_from_camera.to_matrix_row_major(),
            );
            assert!(m.iter().zip(&n).all(|(u, v)| (u - v).abs() < 1e-6));
        }
    }
}

#[test]
fn a_dropped_frame_is_counted_and_left_out_not_filled() {
    let f = fixture();
    let mcap = f.root.join("dropped.mcap");
    let clock = RecordingOptions {
        dropped: vec![(4, 1)],
        ..RecordingOptions::default()
    };
    write_recording(&f.episode, &f.rig, &clock, &mcap).unwrap();
    let out = f.root.join("imported");
    let report = import(&mcap, &f.rig, &out, &mut |_| {}).unwrap();
    let source = Episode::read(&f.episode).unwrap();
    assert_eq!(
        report.dropped,
        vec![("/cam1/color/image_raw".to_string(), 1)],
        "{report:?}"
    );
    assert_eq!(report.frame_sets, source.frames() - 1);
    // Frame 5 of the source is frame 4 of the import: nothing was filled in.
    let a = FrameSet::read(&frame_dir(&out, 4)).unwrap();
    let b = FrameSet::read(&frame_dir(&f.episode, 5)).unwrap();
    assert_eq!(a.images[0].as_ref().unwrap(), b.images[0].as_ref().unwrap());
    assert_grips_close(
        &Episode::read(&out).unwrap().meta.grips,
        &grips(),
        0.01,
        0.01,
    );
}

#[test]
fn jitter_beyond_the_tolerance_drops_frames_and_within_it_does_not() {
    let f = fixture();
    let mcap = f.root.join("late.mcap");
    // Camera 1 runs 30 ms late: beyond the 20 ms tolerance every frame lacks its images.
    let clock = RecordingOptions {
        camera_offsets_s: vec![0.0, 0.03],
        ..RecordingOptions::default()
    };
    write_recording(&f.episode, &f.rig, &clock, &mcap).unwrap();
    let e = import(&mcap, &f.rig, &f.root.join("late"), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("no grip") && e.contains("0 matched"), "{e}");
    let mut config = f.rig.config.clone();
    config.tolerance_s = 0.04;
    let rig = Rig::new(config).unwrap();
    let report = import(&mcap, &rig, &f.root.join("ok"), &mut |_| {}).unwrap();
    assert!(report.dropped.is_empty(), "{report:?}");
}

#[test]
fn wrong_types_missing_cameras_and_bad_rotations_are_refused_naming_them() {
    let f = fixture();
    let mcap = f.root.join("recording.mcap");
    write_recording(&f.episode, &f.rig, &RecordingOptions::default(), &mcap).unwrap();
    let out = f.root.join("imported");

    // The pose topic read as a camera's colour: the wrong type, named.
    let mut config = f.rig.config.clone();
    config.cameras[1].color_topic = "/ee_pose".into();
    config.gripper.pose_topic = "/cam1/color/image_raw".into();
    let e = import(&mcap, &Rig::new(config).unwrap(), &out, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("carries") && (e.contains("PoseStamped") || e.contains("Image")),
        "{e}"
    );

    // A camera the recording does not have.
    let mut config = f.rig.config.clone();
    let mut extra = config.cameras[0].clone();
    extra.name = "cam7".into();
    extra.depth_topic = "/cam7/aligned_depth_to_color/image_raw".into();
    extra.color_topic = "/cam7/color/image_raw".into();
    extra.info_topic = "/cam7/color/camera_info".into();
    config.cameras.push(extra);
    let e = import(&mcap, &Rig::new(config).unwrap(), &out, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("/cam7/") && e.contains("no messages"), "{e}");

    // A camera pose that is not a rotation.
    let mut config = f.rig.config.clone();
    if let PoseSpec::Quaternion(q) = &mut config.cameras[1].table_from_camera {
        q[3] = 0.3;
    }
    let e = Rig::new(config).unwrap_err().to_string();
    assert!(
        e.contains("cameras[1].table_from_camera") && e.contains("not a rotation"),
        "{e}"
    );
    assert!(!out.join("episode.json").exists(), "nothing was imported");
}

#[test]
fn a_truncated_recording_is_read_as_far_as_it_goes() {
    let f = fixture();
    let mcap = f.root.join("recording.mcap");
    write_recording(&f.episode, &f.rig, &RecordingOptions::default(), &mcap).unwrap();
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = f.root.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).unwrap();
    let report = import(&cut, &f.rig, &f.root.join("imported"), &mut |_| {}).unwrap();
    let t = report.truncated.clone().expect("the cut is reported");
    assert!(t.contains("reading stopped after"), "{t}");
    let source = Episode::read(&f.episode).unwrap();
    assert!(
        report.frame_sets < source.frames() && report.frame_sets > 0,
        "{report:?}"
    );
    // The first grip is whole.
    let got = Episode::read(&f.root.join("imported")).unwrap();
    assert_grips_close(&got.meta.grips[..1], &grips()[..1], 0.01, 0.01);
    // Not an MCAP at all.
    std::fs::write(&cut, b"not a recording").unwrap();
    let e = import(&cut, &f.rig, &f.root.join("x"), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.mcap") && e.contains("not an MCAP"), "{e}");
}

#[test]
fn robot_plans_replay_to_their_grips_and_leave_no_waypoint_outside_the_workspace() {
    let f = fixture();
    let plan = RobotPlan::new(&grips(), &f.rig).unwrap();
    assert_grips_close(&plan.replay().unwrap(), &grips(), 0.1, 0.1);
    // The base frame transform round-trips: the close waypoint's TCP, taken back to the table
    // frame, is the grip point.
    for (g, p) in grips().iter().zip(&plan.grips) {
        let names: Vec<&str> = p.waypoints.iter().map(|w| w.name.as_str()).collect();
        assert_eq!(names, ["approach", "descend", "close", "open", "retreat"]);
        assert!(p.waypoints.windows(2).all(|w| w[1].time_s > w[0].time_s));
        assert!((p.waypoints[2].gripper_gap - g.d as f64).abs() < 1e-9);
        // The approach is straight above the grip, in the table frame.
        let up = p.waypoints[0].position;
        let at = p.waypoints[1].position;
        let d =
            ((up[0] - at[0]).powi(2) + (up[1] - at[1]).powi(2) + (up[2] - at[2]).powi(2)).sqrt();
        assert!((d - 0.05).abs() < 1e-9, "{d}");
    }
    let json = f.root.join("robot_plan.json");
    plan.write_json(&json).unwrap();
    let back: RobotPlan = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(back, plan);
    plan.write_mcap(&f.root.join("robot_plan.mcap"), &f.rig)
        .unwrap();
    assert!(
        std::fs::metadata(f.root.join("robot_plan.mcap"))
            .unwrap()
            .len()
            > 0
    );

    // A workspace that ends below the approach height: refused, naming the waypoint.
    let mut config = f.rig.config.clone();
    config.workspace.max[2] = 0.02;
    let e = RobotPlan::new(&grips(), &Rig::new(config).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("grip 0") && e.contains("approach") && e.contains("workspace"),
        "{e}"
    );
}

#[test]
fn a_tf_pose_and_a_float_opening_import_as_the_pose_and_joint_topics_do() {
    let f = fixture();
    let mcap = f.root.join("tf.mcap");
    let options = RecordingOptions {
        tf_child_frame: Some("panda_hand_tcp".into()),
        opening_as_float: true,
        ..RecordingOptions::default()
    };
    write_recording(&f.episode, &f.rig, &options, &mcap).unwrap();
    // Read as the rig describes it: the pose topic carries TF, not PoseStamped.
    let e = import(&mcap, &f.rig, &f.root.join("x"), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("/ee_pose") && e.contains("TFMessage"), "{e}");
    let mut config = f.rig.config.clone();
    config.gripper.tf_child_frame = Some("panda_hand_tcp".into());
    let rig = Rig::new(config).unwrap();
    let out = f.root.join("imported");
    let report = import(&mcap, &rig, &out, &mut |_| {}).unwrap();
    assert_eq!(
        report.frame_sets,
        Episode::read(&f.episode).unwrap().frames()
    );
    assert_grips_close(
        &Episode::read(&out).unwrap().meta.grips,
        &grips(),
        0.01,
        0.01,
    );
}

#[test]
fn a_camera_published_as_a_point_cloud_imports_to_the_same_images() {
    let f = fixture();
    let mut config = f.rig.config.clone();
    config.cameras[1].depth_topic.clear();
    config.cameras[1].color_topic.clear();
    config.cameras[1].points_topic = Some("/cam1/depth/color/points".into());
    let rig = Rig::new(config.clone()).unwrap();
    let mcap = f.root.join("points.mcap");
    write_recording(&f.episode, &rig, &RecordingOptions::default(), &mcap).unwrap();
    let out = f.root.join("imported");
    let report = import(&mcap, &rig, &out, &mut |_| {}).unwrap();
    let source = Episode::read(&f.episode).unwrap();
    assert_eq!(report.frame_sets, source.frames(), "{report:?}");
    for t in 0..source.frames() {
        let (a, b) = (
            FrameSet::read(&frame_dir(&out, t)).unwrap(),
            FrameSet::read(&frame_dir(&f.episode, t)).unwrap(),
        );
        for (x, y) in a.images.iter().zip(&b.images) {
            assert_eq!(x.as_ref().unwrap(), y.as_ref().unwrap(), "frame {t}");
        }
    }
    // A camera with both images and points, or neither, is refused naming it.
    config.cameras[1].color_topic = "/cam1/color/image_raw".into();
    let e = Rig::new(config).unwrap_err().to_string();
    assert!(
        e.contains("cameras[1]") && e.contains("points_topic"),
        "{e}"
    );
}
