//! `robocraft targets` as a user runs it: the files it writes, their volume, its errors.

use std::path::{Path, PathBuf};

use robocraft_geom::io::read_npy;

mod common;
use common::{robocraft, temp_dir};

/// The highest z of a flat (N × 3) cloud, m.
fn top_of(xyz: &[f32]) -> f32 {
    xyz.chunks(3).map(|p| p[2]).fold(f32::MIN, f32::max)
}

/// Checks every target `index` lists against the block: its file, height, volume, span, top and
/// sampling floor.
fn check_targets(out: &Path, index: &serde_json::Value) {
    // The default object is the 6 × 6 × 2.5 cm block.
    let volume = index["volume"].as_f64().unwrap();
    assert!((volume - 9.0e-5).abs() < 1e-9, "{volume}");
    // Every target is as tall as the block, so each covers 36 cm² of table.
    assert!((index["height"].as_f64().unwrap() - 0.025).abs() < 1e-6);
    for t in index["targets"].as_array().unwrap() {
        let name = t["name"].as_str().unwrap();
        let npy = read_npy(&out.join(t["file"].as_str().unwrap())).unwrap();
        assert_eq!(npy.shape, vec![300, 3], "{name}");
        let height = t["height"].as_f64().unwrap();
        let area = t["area"].as_f64().unwrap();
        assert!((height - 0.025).abs() < 1e-6, "{name}: height {height}");
        assert!((height * area - volume).abs() / volume < 1e-6, "{name}");
        // A glyph's span is at least the side of a square of its area: 6 cm.
        let span = t["span"].as_f64().unwrap();
        assert!((0.06..0.15).contains(&span), "{name}: span {span}");
        let top = top_of(&npy.data);
        assert!(
            top as f64 <= height + 1e-6 && top as f64 > height - 0.003,
            "{name}: top {top}, height {height}"
        );
        // The sampling floor: two samplings of one solid are about a spacing (6.7 mm) apart in
        // CD and 0.6 of one in EMD.
        let (cd, emd) = (
            t["floor"]["cd"].as_f64().unwrap(),
            t["floor"]["emd"].as_f64().unwrap(),
        );
        assert!((0.005..0.009).contains(&cd), "{name}: floor CD {cd}");
        assert!((0.0025..0.0055).contains(&emd), "{name}: floor EMD {emd}");
    }
    let on_disk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("targets.json")).unwrap()).unwrap();
    assert_eq!(&on_disk, index);
}

#[test]
fn writes_every_target_a_contact_sheet_and_an_index() {
    let dir = temp_dir("targets-all");
    let out = dir.join("targets");
    let o = robocraft(&["targets", "--out", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(index["targets"].as_array().unwrap().len(), 31);
    check_targets(&out, &index);
    let sheet = std::fs::read(out.join("contact_sheet.png")).unwrap();
    assert_eq!(&sheet[1..4], b"PNG");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn the_digits_are_a_set_of_their_own_built_by_the_letters_rule() {
    let dir = temp_dir("targets-digits");
    let out = dir.join("digits");
    let o = robocraft(&[
        "targets",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "digits",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<&str> = index["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["0", "1", "2", "3", "4", "5", "6", "7", "8", "9"]);
    check_targets(&out, &index);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_subset_is_bitwise_the_same_as_in_the_full_set_and_reruns_agree() {
    let dir = temp_dir("targets-subset");
    let (a, b) = (dir.join("a"), dir.join("b"));
    let run = |out: &PathBuf, extra: &[&str]| {
        let mut args = vec![
            "targets",
            "--out",
            out.to_str().unwrap(),
            "--particles",
            "120",
        ];
        args.extend_from_slice(extra);
        let o = robocraft(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&a, &[]);
    run(&b, &["--targets", "r,star"]);
    for name in ["R", "star"] {
        let fa = std::fs::read(a.join(format!("{name}.npy"))).unwrap();
        let fb = std::fs::read(b.join(format!("{name}.npy"))).unwrap();
        assert_eq!(fa, fb, "{name}");
    }
    assert!(!b.join("A.npy").exists());
    let shape = read_npy(&b.join("R.npy")).unwrap().shape;
    assert_eq!(shape, vec![120, 3]);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn an_unknown_target_lists_the_valid_names() {
    let dir = temp_dir("targets-unknown");
    let o = robocraft(&[
        "targets",
        "--out",
        dir.to_str().unwrap(),
        "--targets",
        "A,moon",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("`moon` is not a target")
            && err.contains("crescent")
            && err.contains("Z")
            && err.contains("reach-pinch"),
        "{err}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_given_height_sets_every_targets_area_and_a_bad_one_is_refused() {
    let dir = temp_dir("targets-height");
    let out = dir.join("t");
    // The reference's letters cover 0.065² m²; at the block's 90 cm³ that is 2.13 cm tall.
    let o = robocraft(&[
        "targets",
        "--out",
        out.to_str().unwrap(),
        "--targets",
        "C,heart",
        "--height",
        "0.0213",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for t in index["targets"].as_array().unwrap() {
        let area = t["area"].as_f64().unwrap();
        assert!((area - 9.0e-5 / 0.0213).abs() < 1e-8, "{t}");
        let top = top_of(
            &read_npy(&out.join(t["file"].as_str().unwrap()))
                .unwrap()
                .data,
        );
        assert!(
            top <= 0.0213 + 1e-6 && top > 0.0213 - 0.003,
            "{t}: top {top}"
        );
    }
    let o = robocraft(&["targets", "--out", out.to_str().unwrap(), "--height=0"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("height") && err.contains("positive"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}
