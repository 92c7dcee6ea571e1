//! `robocraft simulate` as a user runs it: the episode it writes, its errors, determinism.

use std::path::PathBuf;
use std::process::{Command, Output};

mod common;
use common::repo;

use robocraft_geom::io::read_npy;

fn robocraft(args: &[&str], threads: Option<usize>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_robocraft"));
    cmd.args(args);
    if let Some(t) = threads {
        cmd.env("RAYON_NUM_THREADS", t.to_string());
    }
    cmd.output().expect("run robocraft")
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("robocraft-sim-cli-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn writes_an_episode_with_pictures_and_a_json_summary() {
    let dir = temp_dir("episode");
    let out = dir.join("ep");
    let grips = repo("examples/grips/pinch_center.json");
    let o = robocraft(
        &[
            "simulate",
            "--grips",
            &grips,
            "--out",
            out.to_str().unwrap(),
            "--particles",
            "2000",
            "--png",
            "--json",
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    for key in [
        "particles",
        "substeps",
        "frames",
        "sim_seconds",
        "wall_seconds",
    ] {
        assert!(summary.get(key).is_some(), "missing {key}: {summary}");
    }
    assert_eq!(summary["frames"], 41);
    let n = summary["particles"].as_u64().unwrap() as usize;
    assert_eq!(
        read_npy(&out.join("gt.npy")).unwrap().shape,
        vec![41, 300, 3]
    );
    assert_eq!(
        read_npy(&out.join("tools.npy")).unwrap().shape,
        vec![41, 2, 7]
    );
    assert_eq!(
        read_npy(&out.join("gt_full.npy")).unwrap().shape,
        vec![1, n, 3]
    );
    let ep = robocraft_data::Episode::read(&out).unwrap();
    assert_eq!(ep.meta.grips.len(), 1);
    assert_eq!(ep.meta.tracked.len(), 300);
    // Frame 0 has the fingers 8 cm apart, frame 30 has them at d = 2 cm.
    let gap = |t: usize| {
        let f = &ep.meta.frames[t].tools;
        let dx = f[1][0] - f[0][0];
        let dy = f[1][1] - f[0][1];
        (dx * dx + dy * dy).sqrt() - 0.02
    };
    assert!((gap(0) - 0.08).abs() < 1e-5 && (gap(30) - 0.02).abs() < 1e-5);
    let png = std::fs::read(out.join("png/grip_00.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn thread_count_does_not_change_the_episode() {
    let dir = temp_dir("threads");
    let grips = repo("examples/grips/pinch_center.json");
    let mut gts = Vec::new();
    for t in [1, 2] {
        let out = dir.join(format!("t{t}"));
        let o = robocraft(
            &[
                "simulate",
                "--grips",
                &grips,
                "--out",
                out.to_str().unwrap(),
                "--particles",
                "1500",
            ],
            Some(t),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        gts.push(std::fs::read(out.join("gt.npy")).unwrap());
    }
    assert!(gts[0] == gts[1], "gt.npy differs between 1 and 2 threads");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_grips_and_scenes_are_explained() {
    let dir = temp_dir("bad");
    let out = dir.join("ep");
    let cases = [
        (
            r#"{"grips": [{"x":0,"y":0,"z":0.002,"rz":0,"d":0.02}, {"x":0,"y":0,"z":0.002,"rz":0,"d":-0.01}]}"#,
            "grip 1: d = -0.01",
        ),
        (
            r#"{"grips": [{"x":0.5,"y":0,"z":0.002,"rz":0,"d":0.02}]}"#,
            "grip 0: x = 0.5",
        ),
        (
            r#"{"grips": [{"x":0,"y":0,"z":0.002,"rz":0,"d":0.02,"w":1}]}"#,
            "unknown field `w`",
        ),
        (r#"{"grips": []}"#, "the grip list is empty"),
    ];
    for (i, (json, want)) in cases.iter().enumerate() {
        let path = dir.join(format!("g{i}.json"));
        std::fs::write(&path, json).unwrap();
        let o = robocraft(
            &[
                "simulate",
                "--grips",
                path.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            None,
        );
        assert_eq!(o.status.code(), Some(1), "{json}");
        let msg = stderr(&o);
        assert!(msg.contains(want), "{json}: {msg}");
        assert!(!out.join("episode.json").exists());
    }
    let grips = repo("examples/grips/pinch_center.json");
    let o = robocraft(
        &[
            "simulate",
            "--grips",
            &grips,
            "--out",
            out.to_str().unwrap(),
            "--scene",
            "nowhere",
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("presets: default, plasticinelab"),
        "{}",
        stderr(&o)
    );
    // An unstable scene file is refused with the stability bound in the message.
    let mut scene = serde_json::to_value(robocraft_sim::Scene::default()).unwrap();
    scene["material"]["dt"] = serde_json::json!(0.0005);
    scene["gripper"]["frame_dt"] = serde_json::json!(0.005);
    let path = dir.join("unstable.json");
    std::fs::write(&path, scene.to_string()).unwrap();
    let o = robocraft(
        &[
            "simulate",
            "--grips",
            &grips,
            "--out",
            out.to_str().unwrap(),
            "--scene",
            path.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("exceeds the stable step"),
        "{}",
        stderr(&o)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
