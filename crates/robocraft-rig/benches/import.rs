//! Import speed: `cargo bench -p robocraft-rig --bench import`. A recording of 40 frame sets
//! from four 848 × 480 cameras (images with a rendered frame's structure: a smooth surface with
//! sensor-like noise) is written once, then imported; prints frame sets per second as JSON.

use std::time::Instant;

use nalgebra::Vector3;
use robocraft_data::{frame_dir, Episode, EpisodeMeta, FrameMeta, EPISODE_FORMAT};
use robocraft_geom::{Camera, FingerShape, Intrinsics, Pose};
use robocraft_rgbd::{write_frame_set, RgbdImage, ToolState};
use robocraft_rig::config::{FingerGeometry, GripperTopics, PoseSpec, RigCamera, Workspace};
use robocraft_rig::{import, write_recording, RecordingOptions, Rig, RigConfig};
use robocraft_sim::{Grip, GripperTrajectory, Scene};

const FRAMES: usize = 40;

fn hash(i: usize) -> u32 {
    let mut z = i as u64 ^ 0x9E37_79B9_7F4A_7C15;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (z ^ (z >> 27)) as u32
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source");
    let cameras: Vec<Camera> = (0..4)
        .map(|c| {
            let a = c as f32 * std::f32::consts::FRAC_PI_2 + 0.7;
            Camera {
                name: format!("cam{c}"),
                intrinsics: Intrinsics {
                    width: 848,
                    height: 480,
                    fx: 615.0,
                    fy: 615.0,
                    cx: 423.5,
                    cy: 239.5,
                },
                world_from_camera: Pose::look_at(
                    Vector3::new(0.3 * a.cos(), 0.3 * a.sin(), 0.3),
                    Vector3::zeros(),
                    Vector3::z(),
                )
                .unwrap(),
                depth_scale: 1000.0,
            }
        })
        .collect();
    let mut scene = Scene::default();
    scene.gripper.close_frames = 30;
    scene.gripper.open_frames = FRAMES - 31;
    let grip = Grip::new(0.0, 0.0, 0.004, 0.5, 0.02);
    let traj = GripperTrajectory::new(&grip, &scene);
    let (mut frames, mut tools) = (Vec::new(), Vec::new());
    for j in 0..FRAMES {
        let poses = traj.poses_at(j as f32 * traj.frame_dt);
        let states: Vec<ToolState> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| ToolState::finger(i, p, FingerShape::Cylinder, 0.01, 0.08))
            .collect();
        let images: Vec<RgbdImage> = (0..4)
            .map(|c| {
                let (w, h) = (848usize, 480usize);
                RgbdImage {
                    width: w,
                    height: h,
                    depth: (0..w * h)
                        .map(|p| {
                            let (u, v) = ((p % w) as f32, (p / w) as f32);
                            (400.0 + 0.2 * u + 0.3 * v + (hash(p + j + c) % 5) as f32) as u16
                        })
                        .collect(),
                    color: (0..w * h)
                        .map(|p| {
                            let n = (hash(p * 3 + c) % 7) as u8;
                            [60 + n, 90 + n, 200 - n]
                        })
                        .collect(),
                }
            })
            .collect();
        let refs: Vec<&RgbdImage> = images.iter().collect();
        write_frame_set(&frame_dir(&source, j), &cameras, &refs, &states).unwrap();
        let arrays: Vec<[f32; 7]> = poses.iter().map(|p| p.to_array7()).collect();
        tools.extend(arrays.iter().flatten().copied());
        frames.push(FrameMeta {
            time: j as f64 * traj.frame_dt as f64,
            grip: 0,
            phase: traj.phase(j),
            tools: arrays,
        });
    }
    Episode {
        meta: EpisodeMeta {
            format: EPISODE_FORMAT,
            scene,
            seed: None,
            episode: None,
            frame_sets: true,
            recording: Some("bench".into()),
            grips: vec![grip],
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
    }
    .write(&source)
    .unwrap();
    let rig = Rig::new(RigConfig {
        cameras: cameras
            .iter()
            .map(|c| RigCamera {
                name: c.name.clone(),
                depth_topic: format!("/{}/depth", c.name),
                color_topic: format!("/{}/color", c.name),
                info_topic: format!("/{}/info", c.name),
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
            opening_joints: Vec::new(),
        },
        table_from_base: PoseSpec::Quaternion([-0.45, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        ee_from_grip: PoseSpec::Quaternion([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        fingers: FingerGeometry {
            shape: FingerShape::Cylinder,
            radius: 0.01,
            length: 0.08,
        },
        opening: 0.08,
        workspace: Workspace {
            min: [-1.0; 3],
            max: [1.0; 3],
        },
        tolerance_s: 0.02,
        grip_threshold: 0.0005,
        approach: 0.05,
        speed: 0.05,
        gap_speed: 0.02,
    })
    .unwrap();
    let mcap = dir.path().join("recording.mcap");
    write_recording(&source, &rig, &RecordingOptions::default(), &mcap).unwrap();
    let bytes = std::fs::metadata(&mcap).unwrap().len();
    let mut best = f64::INFINITY;
    for run in 0..2 {
        let out = dir.path().join(format!("imported_{run}"));
        let t = Instant::now();
        let report = import(&mcap, &rig, &out, &mut |_| {}).unwrap();
        assert_eq!(report.frame_sets, FRAMES);
        best = best.min(t.elapsed().as_secs_f64());
    }
    eprintln!(
        "import: {FRAMES} frame sets of four 848x480 cameras ({:.0} MB recording) in {best:.2} s: {:.1} frame sets/s",
        bytes as f64 / 1e6,
        FRAMES as f64 / best
    );
    println!(
        "{}",
        serde_json::json!({"frame_sets": FRAMES, "seconds": best, "frame_sets_per_s": FRAMES as f64 / best, "recording_bytes": bytes})
    );
}
