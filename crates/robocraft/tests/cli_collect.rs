//! `robocraft collect` as a user runs it: shards and parallel jobs equal one serial run, a
//! killed run resumes to the same data, rendered frame sets, refused settings.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use robocraft_rgbd::FrameSet;

mod common;
use common::{robocraft, temp_dir};

/// A small collection: 3 episodes of one grip on a 1,500-particle block.
const SMALL: [&str; 6] = [
    "--episodes",
    "3",
    "--grips-per-episode",
    "1",
    "--particles",
    "1500",
];

fn collect(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["collect", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    robocraft(&args)
}

fn gt(dir: &Path, i: usize) -> Vec<u8> {
    std::fs::read(dir.join(format!("episode_{i:04}/gt.npy"))).unwrap()
}

#[test]
fn shards_equal_one_run_and_a_killed_run_resumes_to_the_same_data() {
    let root = temp_dir("collect-shards");
    let (whole, sharded, killed) = (
        root.join("whole"),
        root.join("sharded"),
        root.join("killed"),
    );
    // One episode at a time here; the sharded and killed runs below simulate two at once.
    let o = collect(&whole, &["--json", "--jobs", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["recorded"], 3);
    assert_eq!(report["frames"], 3 * 41);

    for shard in ["1/2", "0/2"] {
        let o = collect(&sharded, &["--shard", shard, "--jobs", "2"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    for i in 0..3 {
        assert_eq!(
            gt(&whole, i),
            gt(&sharded, i),
            "episode {i}: shards differ from one run"
        );
    }
    // Episodes differ from one another (the seed is used per episode).
    assert_ne!(gt(&whole, 0), gt(&whole, 1));

    // Kill a run once its first episode is on disk, mid-way through the second.
    let mut child = Command::new(env!("CARGO_BIN_EXE_robocraft"))
        .args(["collect", "--out", killed.to_str().unwrap(), "--jobs", "2"])
        .args(SMALL)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = killed.join("episode_0000/episode.json");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !first.exists() {
        assert!(
            Instant::now() < deadline,
            "the first episode never finished"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "collect ended before it was killed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    let before = std::fs::metadata(&first).unwrap().modified().unwrap();
    assert!(
        !killed.join("episode_0002/episode.json").exists(),
        "the kill came too late to test"
    );

    let o = collect(&killed, &["--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(report["skipped"].as_u64().unwrap() >= 1, "{report}");
    assert_eq!(
        std::fs::metadata(&first).unwrap().modified().unwrap(),
        before,
        "a complete episode was redone"
    );
    for i in 0..3 {
        assert_eq!(
            gt(&whole, i),
            gt(&killed, i),
            "episode {i}: resumed run differs"
        );
    }
    // A rerun of a complete collection does nothing.
    let o = collect(&killed, &["--json"]);
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (report["recorded"].as_u64(), report["skipped"].as_u64()),
        (Some(0), Some(3))
    );

    // Other settings into the same folder are refused, naming what differs.
    let o = collect(&whole, &["--seed", "5"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("other settings") && err.contains("seed"),
        "{err}"
    );
    std::fs::remove_dir_all(root).ok();
}

#[test]
fn rendered_frame_sets_read_back_with_the_episode_tool_poses() {
    let root = temp_dir("collect-render");
    let out = root.join("data");
    let o = robocraft(&[
        "collect",
        "--out",
        out.to_str().unwrap(),
        "--episodes",
        "1",
        "--grips-per-episode",
        "1",
        "--particles",
        "1500",
        "--render",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ep = robocraft_data::Episode::read(&out.join("episode_0000")).unwrap();
    assert!(ep.meta.frame_sets);
    for t in [0, 20, 40] {
        let set = FrameSet::read(&out.join(format!("episode_0000/frames/{t:04}"))).unwrap();
        assert_eq!(set.cameras.len(), 4);
        for img in &set.images {
            let img = img.as_ref().unwrap();
            assert_eq!((img.width, img.height), (848, 480));
            assert!(img.depth.iter().filter(|&&d| d > 0).count() > 100_000);
        }
        for (k, tool) in set.tools.iter().enumerate() {
            assert_eq!(
                tool.pose, ep.meta.frames[t].tools[k],
                "frame {t} finger {k}"
            );
        }
    }
    std::fs::remove_dir_all(root).ok();
}

#[test]
fn a_bad_shard_is_a_usage_error() {
    let o = robocraft(&["collect", "--out", "/nonexistent", "--shard", "2/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("0 <= I < N"));
}

#[test]
fn the_policy_is_recorded_and_bad_policies_are_refused_naming_the_field() {
    let root = temp_dir("collect-policy");
    // The default is the shaping policy; collect.json records it.
    let out = root.join("shaping");
    let o = collect(&out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("collect.json")).unwrap()).unwrap();
    assert_eq!(config["policy"]["kind"], "shaping", "{config}");
    // The paper's policy by name; its settings are other settings for the same folder.
    let o = collect(&out, &["--policy", "centred"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("policy"));
    // A policy file: a bad value and an unknown field are each named.
    for (text, needle) in [
        (
            r#"{"kind": "shaping", "margin": 0.01, "rz": [0, 3], "d_min": -0.01, "band": 0.01, "z": 0.002}"#,
            "d_min",
        ),
        (
            r#"{"kind": "centred", "center_offset": 0.01, "rz": [0, 3], "d": [0.01, 0.02], "z": 0.002, "tilt": 1}"#,
            "tilt",
        ),
        (r#"{"kind": "spiral"}"#, "spiral"),
    ] {
        let file = root.join("policy.json");
        std::fs::write(&file, text).unwrap();
        let o = collect(&root.join("other"), &["--policy", file.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1), "{text}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle}: {err}");
    }
    let o = collect(&root.join("other"), &["--policy", "nowhere.json"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nowhere.json"));
    std::fs::remove_dir_all(root).ok();
}
