//! `robocraft perceive` and `robocraft eval-perception` on a small rendered collection.

use std::process::Output;

use robocraft_geom::io::read_npy;

mod common;
use common::{robocraft, temp_dir};

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn perceive_a_collection_then_evaluate_both_methods() {
    let root = temp_dir("perceive-data");
    let data = root.join("data");
    let d = data.to_str().unwrap();
    ok(&robocraft(&[
        "collect",
        "--out",
        d,
        "--episodes",
        "1",
        "--grips-per-episode",
        "1",
        "--particles",
        "3000",
        "--render",
    ]));
    // One frame set, with stage pictures and the previous frame's particles.
    let f0 = data.join("episode_0000/frames/0000");
    let p0 = root.join("p0.npy");
    let png = root.join("png");
    let o = robocraft(&[
        "perceive",
        f0.to_str().unwrap(),
        "--out",
        p0.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
        "--json",
    ]);
    ok(&o);
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["particles"], 300);
    assert_eq!(read_npy(&p0).unwrap().shape, vec![300, 3]);
    for name in [
        "1_merged.png",
        "3_object_and_fingers.png",
        "4_surface.png",
        "6_particles.png",
    ] {
        assert!(png.join(name).is_file(), "{name}");
    }
    let f1 = data.join("episode_0000/frames/0001");
    let o = robocraft(&[
        "perceive",
        f1.to_str().unwrap(),
        "--out",
        root.join("p1.npy").to_str().unwrap(),
        "--prev",
        p0.to_str().unwrap(),
        "--json",
    ]);
    ok(&o);
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Whether the prior applies depends on where this grip's fingers are (tested in the crate).
    assert!(report["used_previous"].is_boolean(), "{report}");

    // Every frame, both methods; a rerun skips what is done.
    ok(&robocraft(&["perceive", "--data", d]));
    ok(&robocraft(&["perceive", "--data", d, "--method", "patch"]));
    let o = robocraft(&["perceive", "--data", d, "--json"]);
    ok(&o);
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (report["episodes"].as_u64(), report["skipped"].as_u64()),
        (Some(0), Some(1))
    );
    assert_eq!(
        read_npy(&data.join("episode_0000/perceived.npy"))
            .unwrap()
            .shape,
        vec![41, 300, 3]
    );

    let o = robocraft(&["eval-perception", "--data", d, "--json"]);
    ok(&o);
    let table: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = table["spacing"].as_f64().unwrap();
    assert!((s - 0.0067).abs() < 0.0002, "{s}");
    for m in ["crop", "patch"] {
        assert_eq!(table[m]["frames"], 41, "{m}");
        let cd = table[m]["cd"].as_f64().unwrap();
        assert!((table[m]["cd_s"].as_f64().unwrap() - cd / s).abs() < 1e-9);
    }
    assert!(
        table["crop"]["emd"].as_f64() < table["patch"]["emd"].as_f64(),
        "{table}"
    );
    assert!(table["crop"]["cd_s"].as_f64().unwrap() < 1.3, "{table}");
    std::fs::remove_dir_all(root).ok();
}

#[test]
fn a_folder_that_is_not_a_frame_set_is_named() {
    let root = temp_dir("perceive-bad");
    let o = robocraft(&[
        "perceive",
        root.to_str().unwrap(),
        "--out",
        root.join("p.npy").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cameras.json") && err.contains("not an RGBD frame set"),
        "{err}"
    );
    let o = robocraft(&["eval-perception", "--data", root.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds no episode"));
    std::fs::remove_dir_all(root).ok();
}
