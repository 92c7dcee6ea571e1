//! `robocraft import` as a lab runs it: a rendered collection written as the ROS 2 recording a
//! rig would have made (clock offsets and jitter between the cameras), imported, perceived
//! and trained on as the collection itself is.

use std::path::Path;

use robocraft_geom::io::read_npy;
use robocraft_geom::Camera;
use robocraft_render::{default_rig, RigParams};
use robocraft_rig::{write_recording, RecordingOptions, Rig};

mod common;
use common::{robocraft, temp_dir};

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A rig whose cameras are those a rendered frame set was made with, the robot base 45 cm
/// behind the table's origin and a Franka-like tool frame (z down the fingers, y closing).
pub fn rig_json(cameras: &[Camera]) -> serde_json::Value {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    serde_json::json!({
        "cameras": cameras.iter().map(|c| serde_json::json!({
            "name": c.name,
            "depth_topic": format!("/{}/aligned_depth_to_color/image_raw", c.name),
            "color_topic": format!("/{}/color/image_raw", c.name),
            "info_topic": format!("/{}/color/camera_info", c.name),
            "table_from_camera": c.world_from_camera.to_array7(),
        })).collect::<Vec<_>>(),
        "gripper": {
            "pose_topic": "/ee_pose",
            "opening_topic": "/franka_gripper/joint_states",
            "opening_joints": ["panda_finger_joint1", "panda_finger_joint2"],
        },
        "table_from_base": [-0.45, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        "ee_from_grip": [0.0, 0.0, 0.0, 0.0, h, h, 0.0],
        "fingers": {"shape": "cylinder", "radius": 0.01, "length": 0.08},
        "opening": 0.08,
        "workspace": {"min": [0.2, -0.4, -0.05], "max": [0.8, 0.4, 0.6]},
    })
}

fn perceived(dir: &Path) -> Vec<f32> {
    read_npy(&dir.join("perceived.npy")).unwrap().data
}

#[test]
fn an_imported_recording_perceives_and_trains_as_the_frames_it_was_made_from() {
    let root = temp_dir("import");
    let data = root.join("data");
    ok(&robocraft(&[
        "collect",
        "--out",
        data.to_str().unwrap(),
        "--episodes",
        "3",
        "--grips-per-episode",
        "1",
        "--particles",
        "1500",
        "--render",
    ]));
    // The calibration the frames were rendered with (the default rig), as a lab's would be.
    let cameras = default_rig(&RigParams::default()).unwrap();
    let rig_path = root.join("RIG.json");
    std::fs::write(&rig_path, rig_json(&cameras).to_string()).unwrap();
    let rig = Rig::read(&rig_path).unwrap();
    let imported = root.join("imported");
    for i in 0..3 {
        let episode = data.join(format!("episode_{i:04}"));
        let mcap = root.join(format!("recording_{i}.mcap"));
        write_recording(&episode, &rig, &RecordingOptions::default(), &mcap).unwrap();
        let out = imported.join(format!("episode_{i:04}"));
        let report: serde_json::Value = serde_json::from_str(&ok(&robocraft(&[
            "import",
            mcap.to_str().unwrap(),
            "--rig",
            rig_path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--json",
        ])))
        .unwrap();
        assert_eq!(report["frame_sets"], 41, "{report}");
        assert_eq!(report["grips"], 1, "{report}");
        assert!(out.join("import.json").is_file());
        let (a, b) = (
            robocraft_data::Episode::read(&episode).unwrap(),
            robocraft_data::Episode::read(&out).unwrap(),
        );
        let (g, h) = (a.meta.grips[0], b.meta.grips[0]);
        for (x, y) in [(g.x, h.x), (g.y, h.y), (g.z, h.z), (g.d, h.d)] {
            assert!((x - y).abs() < 1e-5, "{g:?} vs {h:?}");
        }
        assert!((g.rz - h.rz).abs() < 1e-4, "{g:?} vs {h:?}");
    }
    for d in [&data, &imported] {
        ok(&robocraft(&["perceive", "--data", d.to_str().unwrap()]));
    }
    // The same particles, to float precision, as the frame sets the recording was made from.
    for i in 0..3 {
        let e = format!("episode_{i:04}");
        let (a, b) = (perceived(&data.join(&e)), perceived(&imported.join(&e)));
        assert_eq!(a.len(), b.len());
        for (t, (x, y)) in a.chunks(900).zip(b.chunks(900)).enumerate() {
            let worst = x
                .iter()
                .zip(y)
                .map(|(u, v)| (u - v).abs())
                .fold(0.0f32, f32::max);
            assert!(
                worst < 1e-5,
                "{e} frame {t}: perceived particles differ by {worst} m"
            );
        }
    }
    // Training reads the recorded episodes; their missing simulator particles are named.
    let model = root.join("model");
    let out = robocraft(&[
        "train",
        "--data",
        imported.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--on",
        "gt",
        "--epochs",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("recorded episode") && err.contains("--on perceived"),
        "{err}"
    );
    let state: serde_json::Value = serde_json::from_str(
        ok(&robocraft(&[
            "train",
            "--data",
            imported.to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
            "--on",
            "perceived",
            "--epochs",
            "1",
            "--max-samples",
            "8",
            "--json",
        ]))
        .trim(),
    )
    .unwrap();
    assert_eq!(state["epochs_done"], 1);
    std::fs::remove_dir_all(root).ok();
}

#[test]
fn a_bad_rig_or_recording_is_refused_naming_it() {
    let root = temp_dir("import-bad");
    let rig = root.join("RIG.json");
    std::fs::write(&rig, r#"{"cameras": []}"#).unwrap();
    let mcap = root.join("none.mcap");
    std::fs::write(&mcap, b"\x89MCAP0\r\n").unwrap();
    let run = |rig: &Path| {
        robocraft(&[
            "import",
            mcap.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--out",
            root.join("out").to_str().unwrap(),
        ])
    };
    let out = run(&rig);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("RIG.json") && err.contains("not a rig"),
        "{err}"
    );
    let out = run(&root.join("missing.json"));
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.json"));
    std::fs::remove_dir_all(root).ok();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    // cameras.json last, as a rig's writer would: the loop reads a set once it is there.
    let mut names: Vec<_> = std::fs::read_dir(from)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort_by_key(|n| n == "cameras.json");
    for n in names {
        std::fs::copy(from.join(&n), to.join(&n)).unwrap();
    }
}

#[test]
fn shape_runs_against_a_live_rig_one_grip_at_a_time() {
    let root = temp_dir("live");
    let data = root.join("data");
    ok(&robocraft(&[
        "collect",
        "--out",
        data.to_str().unwrap(),
        "--episodes",
        "1",
        "--grips-per-episode",
        "1",
        "--render",
    ]));
    let cameras = default_rig(&RigParams::default()).unwrap();
    let rig = root.join("RIG.json");
    std::fs::write(&rig, rig_json(&cameras).to_string()).unwrap();
    let frames = root.join("exchange");
    let out = root.join("Z");
    let shape = |timeout: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_robocraft"))
            .current_dir(common::repo(""))
            .args([
                "shape",
                "--target",
                "Z",
                "--out",
                out.to_str().unwrap(),
                "--rig",
                rig.to_str().unwrap(),
                "--frames",
                frames.to_str().unwrap(),
                "--frame-timeout",
                timeout,
                "--max-grips",
                "1",
                "--horizon",
                "1",
                "--budget",
                "2",
                "--min-gain",
                "0",
                "--json",
            ])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    // No rig answers: the wait ends, naming the folder it waited on.
    let e = shape("1").wait_with_output().unwrap();
    assert_eq!(e.status.code(), Some(1));
    let err = String::from_utf8_lossy(&e.stderr);
    assert!(
        err.contains("initial") && err.contains("no frame set"),
        "{err}"
    );

    // The rig: the untouched block first, then, once the plan of grip 1 is there, what its
    // cameras see after it (here the rendered episode's last frame).
    let child = shape("120");
    copy_dir(
        &data.join("episode_0000/frames/0000"),
        &frames.join("initial/frames"),
    );
    let plan = frames.join("grip_1/robot_plan.json");
    let start = std::time::Instant::now();
    while !plan.is_file() {
        assert!(start.elapsed().as_secs() < 300, "no plan for grip 1");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    copy_dir(
        &data.join("episode_0000/frames/0040"),
        &frames.join("grip_1/frames"),
    );
    let report: serde_json::Value =
        serde_json::from_str(&ok(&child.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["grips"], 1, "{report}");
    // The waypoints the rig was sent are the grip the loop records as executed.
    let sent: robocraft_rig::RobotPlan =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    let executed = robocraft_sim::GripList::load(&out.join("actions.json"))
        .unwrap()
        .grips;
    let replayed = sent.replay().unwrap();
    assert_eq!(replayed.len(), 1);
    let (a, b) = (replayed[0], executed[0]);
    assert!((a.x - b.x).abs() < 1e-4 && (a.y - b.y).abs() < 1e-4 && (a.d - b.d).abs() < 1e-4);
    assert!(frames.join("grip_1/robot_plan.mcap").is_file());
    std::fs::remove_dir_all(root).ok();
}
