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
    // A camera whose depth image is cut short is left out, once, by name; the others suffice.
    let cut = root.join("cut");
    copy_dir(&f0, &cut);
    let depth = cut.join("cam0_depth.png");
    let bytes = std::fs::read(&depth).unwrap();
    std::fs::write(&depth, &bytes[..bytes.len() / 3]).unwrap();
    let o = robocraft(&[
        "perceive",
        cut.to_str().unwrap(),
        "--out",
        root.join("cut.npy").to_str().unwrap(),
    ]);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("left out").count(), 1, "{err}");
    assert!(err.contains("cam0_depth.png"), "{err}");
    assert_eq!(read_npy(&root.join("cut.npy")).unwrap().shape, vec![300, 3]);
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
    // Tracking from a previous frame of another particle count starts again, and says so.
    let few = root.join("few.npy");
    let p0_points = robocraft_geom::Points::read(&p0).unwrap();
    robocraft_geom::Points::new(p0_points.iter().take(100).copied().collect())
        .write(&few)
        .unwrap();
    for (prev, warned) in [(&p0, false), (&few, true)] {
        let o = robocraft(&[
            "perceive",
            f1.to_str().unwrap(),
            "--out",
            root.join("p1_tracked.npy").to_str().unwrap(),
            "--prev",
            prev.to_str().unwrap(),
            "--track",
        ]);
        ok(&o);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.contains("100 particles, not 300"), warned, "{err}");
        assert_eq!(
            read_npy(&root.join("p1_tracked.npy")).unwrap().shape,
            vec![300, 3]
        );
    }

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

    // Tracked: the same episode, its particles carried from frame to frame.
    let tracked = root.join("tracked");
    copy_dir(&data, &tracked);
    std::fs::remove_file(tracked.join("episode_0000/perceived.npy")).unwrap();
    let t = tracked.to_str().unwrap();
    ok(&robocraft(&["perceive", "--data", t, "--track"]));
    let o = robocraft(&["eval-perception", "--data", t, "--json"]);
    ok(&o);
    let tracked_table: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (fresh_cd, tracked_cd) = (
        table["crop"]["cd_s"].as_f64().unwrap(),
        tracked_table["crop"]["cd_s"].as_f64().unwrap(),
    );
    assert!(
        tracked_cd < fresh_cd + 0.1,
        "{tracked_table} against {table}"
    );
    // Frame to frame, fresh samples jump about a spacing; tracked ones move with the block.
    let step_cd = |path: &std::path::Path| {
        let a = read_npy(path).unwrap();
        let frame = |t: usize| -> Vec<[f32; 3]> {
            a.data[t * 900..(t + 1) * 900]
                .chunks(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        };
        (0..40)
            .map(|t| robocraft_geom::metrics::chamfer(&frame(t), &frame(t + 1)).unwrap())
            .sum::<f64>()
            / 40.0
    };
    let fresh_step = step_cd(&data.join("episode_0000/perceived.npy"));
    let tracked_step = step_cd(&tracked.join("episode_0000/perceived.npy"));
    assert!(
        tracked_step < 0.3 * fresh_step,
        "frame to frame: tracked {tracked_step} m, fresh {fresh_step} m"
    );
    // eval-perception reports the same frame-to-frame figure, and the true particles' own.
    for (report, step) in [(&table, fresh_step), (&tracked_table, tracked_step)] {
        let reported = report["crop"]["step1_cd"].as_f64().unwrap();
        assert!((reported - step).abs() < 1e-9 * step.max(1e-6), "{report}");
        assert!(
            report["crop"]["step4_cd"].as_f64().unwrap() > 0.0,
            "{report}"
        );
        let true_step = report["true"]["step1_cd"].as_f64().unwrap();
        assert!(true_step > 0.0 && true_step < tracked_step, "{report}");
        // The RoboCraft Hausdorff sums both directed maxima, each at least its mean.
        let (cd, hd) = (
            report["crop"]["cd"].as_f64().unwrap(),
            report["crop"]["hd"].as_f64().unwrap(),
        );
        assert!(hd >= cd && hd < 0.05, "{report}");
        // The motion floor: the grip's 40 frames scored every 4th from its first.
        assert_eq!(report["time_step"], 4, "{report}");
        for key in ["motion_floor", "still", "one_step_floor"] {
            let r = &report["crop"][key];
            assert_eq!(r["frames"], 10, "{report}");
            // HD's two directed parts sum to it.
            let part = |k: &str| r["hd_parts"][k].as_f64().unwrap();
            let hd = r["hd"].as_f64().unwrap();
            assert!(
                (part("predicted") + part("observed") - hd).abs() < 1e-9,
                "{report}"
            );
        }
        // The floor by horizon: 4, 8, ..., 40 frames into the grip, one frame each, whose HDs
        // average to the floor's.
        let rows = report["crop"]["motion_floor"]["horizon"]
            .as_array()
            .unwrap();
        let steps: Vec<u64> = rows.iter().map(|r| r["step"].as_u64().unwrap()).collect();
        assert_eq!(
            steps,
            (1..=10).map(|k| 4 * k).collect::<Vec<u64>>(),
            "{report}"
        );
        let mean_hd = rows
            .iter()
            .map(|r| r["hd_s"].as_f64().unwrap())
            .sum::<f64>()
            / 10.0;
        let floor_hd = report["crop"]["motion_floor"]["hd_s"].as_f64().unwrap();
        assert!((mean_hd - floor_hd).abs() < 1e-9, "{report}");
    }
    // Tracked frames share the first frame's sampling, so carrying it along the true motion
    // comes nearer the later frames than holding it still does.
    let floor = &tracked_table["crop"]["motion_floor"];
    let still = &tracked_table["crop"]["still"];
    for k in ["cd", "emd"] {
        assert!(
            floor[k].as_f64().unwrap() < still[k].as_f64().unwrap(),
            "{k}: {tracked_table}"
        );
    }
    // One step from the frame before comes nearer than from the grip's first frame.
    let one_step = &tracked_table["crop"]["one_step_floor"];
    for k in ["cd", "emd", "hd"] {
        assert!(
            one_step[k].as_f64().unwrap() <= floor[k].as_f64().unwrap(),
            "{k}: {tracked_table}"
        );
    }
    let o = robocraft(&["eval-perception", "--data", t, "--time-step", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--time-step"));
    let o = robocraft(&["perceive", "--data", t, "--track", "--method", "patch"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--track"));
    std::fs::remove_dir_all(root).ok();
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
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
