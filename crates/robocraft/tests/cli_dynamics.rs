//! `robocraft train`, `robocraft eval` and `robocraft field` end to end on a tiny collection.

mod common;

use common::{robocraft, temp_dir};

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails_with(out: &std::process::Output, needles: &[&str]) {
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

#[test]
fn train_then_eval_on_a_tiny_collection() {
    let dir = temp_dir("dynamics");
    let data = dir.join("data");
    let model = dir.join("model");
    let d = data.to_str().unwrap();
    let m = model.to_str().unwrap();
    ok(&robocraft(&[
        "collect",
        "--episodes",
        "3",
        "--grips-per-episode",
        "1",
        "--particles",
        "1500",
        "--out",
        d,
        "--json",
    ]));
    // Perceived particles are the default and are not there yet.
    let out = robocraft(&["train", "--data", d, "--out", m, "--epochs", "1"]);
    fails_with(&out, &["perceived.npy", "missing"]);

    let out = ok(&robocraft(&[
        "train",
        "--data",
        d,
        "--out",
        m,
        "--on",
        "gt",
        "--epochs",
        "1",
        "--max-samples",
        "8",
        "--json",
    ]));
    let state: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(state["epochs_done"], 1);
    for f in [
        "config.json",
        "model.safetensors",
        "train_log.csv",
        "loss.png",
    ] {
        assert!(model.join(f).exists(), "{f} missing");
    }
    let log = std::fs::read_to_string(model.join("train_log.csv")).unwrap();
    assert_eq!(log.lines().count(), 2, "{log}");
    // The model records how its data were collected and the command that trained it.
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("config.json")).unwrap()).unwrap();
    let provenance = &config["provenance"];
    let collection = &provenance["collections"][0];
    assert_eq!(collection["policy"]["kind"], "shaping", "{provenance}");
    assert_eq!(
        (
            collection["episodes"].as_u64(),
            collection["grips_per_episode"].as_u64()
        ),
        (Some(3), Some(1))
    );
    let command = provenance["command"].as_str().unwrap();
    assert!(command.starts_with("robocraft train --data"), "{command}");

    // A second run into the same folder must say how to continue.
    let out = robocraft(&[
        "train", "--data", d, "--out", m, "--on", "gt", "--epochs", "2",
    ]);
    fails_with(&out, &["--resume"]);

    // Fine-tuning starts from the model and keeps its network and statistics.
    let tuned = dir.join("tuned");
    let t = tuned.to_str().unwrap();
    ok(&robocraft(&[
        "train",
        "--data",
        d,
        "--out",
        t,
        "--on",
        "gt",
        "--epochs",
        "1",
        "--max-samples",
        "8",
        "--init",
        m,
        "--json",
    ]));
    let read = |dir: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap()
    };
    let (initial, config) = (read(&model), read(&tuned));
    assert_eq!(config["provenance"]["init"], m);
    assert_eq!(config["normalization"], initial["normalization"]);
    assert_eq!(config["gnn"], initial["gnn"]);
    let out = robocraft(&[
        "train",
        "--data",
        d,
        "--out",
        dir.join("other").to_str().unwrap(),
        "--on",
        "gt",
        "--init",
        m,
        "--time-step",
        "4",
    ]);
    fails_with(&out, &["gnn", "--time-step"]);
    let out = robocraft(&[
        "train",
        "--data",
        d,
        "--out",
        dir.join("other").to_str().unwrap(),
        "--on",
        "gt",
        "--init",
        m,
        "--relation-width",
        "8",
    ]);
    fails_with(&out, &["gnn", "--relation-width"]);
    let out = robocraft(&[
        "train",
        "--data",
        d,
        "--out",
        dir.join("other").to_str().unwrap(),
        "--init",
        dir.join("nowhere").to_str().unwrap(),
    ]);
    fails_with(&out, &["nowhere", "config.json"]);
    let out = robocraft(&[
        "train",
        "--data",
        d,
        "--out",
        dir.join("noisy").to_str().unwrap(),
        "--on",
        "gt",
        "--noise=-0.1",
    ]);
    fails_with(&out, &["noise must be non-negative"]);
    assert!(!dir.join("noisy").exists(), "a refused run writes nothing");

    let out = ok(&robocraft(&["eval", "--model", m, "--data", d, "--json"]));
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for k in ["cd", "emd", "hd", "cd_std", "emd_std", "hd_std", "cd_s"] {
        let x = v[k].as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x >= 0.0, "{k} = {x}");
    }
    assert_eq!(v["episodes"], 3);
    // HD's two directed parts sum to it, frame by frame and so in the mean.
    for (parts, hd) in [
        (&v["hd_parts"], &v["hd"]),
        (&v["still"]["hd_parts"], &v["still"]["hd"]),
    ] {
        let (p, o) = (parts["predicted"].as_f64(), parts["observed"].as_f64());
        let (p, o, hd) = (p.unwrap(), o.unwrap(), hd.as_f64().unwrap());
        assert!(p > 0.0 && o > 0.0 && (p + o - hd).abs() < 1e-9, "{v}");
    }
    // One grip of 40 frames an episode: 40 predicted frames each.
    assert_eq!(v["frames"], 120);
    // Each grip's share of the motion explained, and the pooled share.
    let grips = v["per_grip"].as_array().unwrap();
    assert_eq!(grips.len(), 3, "{v}");
    let total = |k: &str| grips.iter().map(|g| g[k].as_f64().unwrap()).sum::<f64>();
    let pooled = 1.0 - total("emd") / total("still_emd");
    assert!(
        (pooled - v["motion_explained"].as_f64().unwrap()).abs() < 1e-12,
        "{v}"
    );
    let mut shares: Vec<f64> = grips
        .iter()
        .map(|g| g["explained"].as_f64().unwrap())
        .collect();
    shares.sort_by(f64::total_cmp);
    assert_eq!(
        v["motion_explained_median"].as_f64(),
        Some(shares[1]),
        "{v}"
    );
    for g in grips {
        let (e, st) = (g["emd"].as_f64().unwrap(), g["still_emd"].as_f64().unwrap());
        let x = g["explained"].as_f64().unwrap();
        assert!((x - (1.0 - e / st)).abs() < 1e-12 && g["step"] == 40, "{g}");
        // A cosine lies in [-1, 1]; the gain has no bound but is a finite number here.
        let (gain, cos) = (g["gain"].as_f64().unwrap(), g["alignment"].as_f64());
        assert!(
            gain.is_finite() && cos.is_none_or(|c| c.abs() <= 1.0 + 1e-12),
            "{g}"
        );
    }
    let cos = v["motion_alignment"].as_f64().unwrap();
    assert!(
        v["motion_gain"].as_f64().unwrap().is_finite() && cos.abs() <= 1.0 + 1e-12,
        "{v}"
    );
    // Views of the scene: a model's prediction averaged over turns and mirror images scores
    // as a model too; none is refused with the setting named. The model folder is unchanged.
    let out = ok(&robocraft(&[
        "eval",
        "--model",
        m,
        "--data",
        d,
        "--json",
        "--view-turns",
        "2",
        "--view-mirror",
    ]));
    let w: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(w["grips"], v["grips"]);
    assert!(
        w["emd"].as_f64().unwrap().is_finite() && w["emd"] != v["emd"],
        "{w}"
    );
    let out = robocraft(&["eval", "--model", m, "--data", d, "--view-turns", "0"]);
    fails_with(&out, &["view_turns must be positive", m]);
    let saved = std::fs::read_to_string(model.join("config.json")).unwrap();
    assert!(!saved.contains("view"), "{saved}");
    // Errors grow with the horizon on average: the last step is no better than the first.
    let h = v["horizon"].as_array().unwrap();
    assert!(h.last().unwrap()["emd"].as_f64() >= h[0]["emd"].as_f64());
    let pictures = model.join("eval_all");
    assert!(pictures.join("error_horizon.png").exists());
    assert!(pictures.join("metrics.json").exists());
    // Scored against the simulator's particles there is no perception to set a floor.
    assert!(v["motion_floor"].is_null(), "{v}");
    // Perceived frames that equal the true particles: the motion floor (each grip's first frame
    // carried along the true motion) is zero, to rounding. The scores are the recorded frames':
    // perceived data has no state from before a grip's fingers came down or after they
    // withdrew, which the simulator's view starts and ends each grip with, so they differ
    // from the scores against the simulator's particles above.
    for e in std::fs::read_dir(&data).unwrap() {
        let ep = e.unwrap().path();
        if ep.join("gt.npy").is_file() {
            std::fs::copy(ep.join("gt.npy"), ep.join("perceived.npy")).unwrap();
        }
    }
    let out = ok(&robocraft(&[
        "eval",
        "--model",
        m,
        "--data",
        d,
        "--on",
        "perceived",
        "--json",
    ]));
    let p: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!((&p["grips"], &p["frames"]), (&v["grips"], &v["frames"]));
    for k in ["cd", "emd", "hd"] {
        assert!(p[k].as_f64().unwrap() > 0.0, "{k}: {p}");
        assert_ne!(p[k], v[k], "{k}: {p} against {v}");
        let floor = p["motion_floor"][format!("{k}_s")].as_f64().unwrap();
        assert!((0.0..1e-5).contains(&floor), "{k}: {}", p["motion_floor"]);
    }
    let rows = p["motion_floor"]["horizon"].as_array().unwrap();
    assert_eq!(rows.len(), 40, "{}", p["motion_floor"]);
    assert!(rows.iter().all(|r| r["hd_s"].as_f64().unwrap() < 1e-5));

    // The held-out episode of the model's split (one of three), by name.
    let out = ok(&robocraft(&[
        "eval", "--model", m, "--data", d, "--split", "test", "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["episodes"], 1);
    let out = robocraft(&["eval", "--model", m, "--data", d, "--split", "holdout"]);
    fails_with(&out, &["--split holdout"]);
    // An ensemble of the model with itself predicts what the model does, and says who scored.
    let twice = ok(&robocraft(&[
        "eval", "--model", m, "--model", m, "--data", d, "--split", "test", "--json",
    ]));
    let w: serde_json::Value = serde_json::from_str(twice.trim()).unwrap();
    for k in ["cd", "emd", "hd", "motion_explained"] {
        assert_eq!(w[k], v[k], "{k}");
    }
    assert_eq!(w["models"].as_array().map(Vec::len), Some(2), "{w}");
    let out = robocraft(&[
        "eval",
        "--resimulate",
        "full",
        "--model",
        m,
        "--model",
        m,
        "--data",
        d,
    ]);
    fails_with(&out, &["--resimulate", "at most one --model"]);
    let out = robocraft(&["eval", "--model", d, "--data", d]);
    fails_with(&out, &["config.json", "missing"]);

    // The grip field goes into the model folder; on the grips it was fitted to it explains
    // part of the motion, and less than all of it.
    let out = ok(&robocraft(&[
        "field", "--data", d, "--model", m, "--test", d,
    ]));
    assert!(out.contains("3 grips of 3 episodes"), "{out}");
    let explained: f64 = out
        .split("motion explained ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no motion explained in: {out}"));
    assert!(explained > 0.0 && explained < 1.0, "{out}");
    assert!(model.join("grip_field.json").exists() && model.join("grip_field.npy").exists());
    let out = robocraft(&["field", "--data", d, "--model", d]);
    fails_with(&out, &["not a model folder"]);
    std::fs::write(model.join("grip_field.npy"), b"truncated").unwrap();
    let out = robocraft(&[
        "shape",
        "--target",
        "C",
        "--out",
        dir.join("shape").to_str().unwrap(),
        "--model",
        m,
    ]);
    fails_with(&out, &["grip_field.npy"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_resimulates_the_grips_from_everything_or_from_what_a_model_sees() {
    let dir = temp_dir("resimulate");
    let data = dir.join("data");
    let d = data.to_str().unwrap();
    ok(&robocraft(&[
        "collect",
        "--episodes",
        "1",
        "--grips-per-episode",
        "2",
        "--particles",
        "1500",
        "--out",
        d,
        "--json",
    ]));
    let run = |reseed: &str| -> serde_json::Value {
        let out = dir.join(reseed);
        let o = out.to_str().unwrap();
        let json = ok(&robocraft(&[
            "eval",
            "--resimulate",
            reseed,
            "--data",
            d,
            "--out",
            o,
            "--json",
        ]));
        let report: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
        let written: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap())
                .unwrap();
        assert_eq!(written["resimulate"], reseed);
        assert!(out.join("error_horizon.png").exists());
        report
    };
    let full = run("full");
    assert_eq!(full["grips"], 2);
    assert_eq!(full["on"], "gt");
    // Scored every fourth of the 40 frames, the shipped model's keyframe.
    assert_eq!(full["horizon"].as_array().unwrap().len(), 10);
    // The first grip starts from the scene's own object: the recording again, exactly.
    assert_eq!(full["per_grip"][0]["explained"].as_f64(), Some(1.0));
    let observed = run("observed");
    let (f, o) = (
        full["motion_explained"].as_f64().unwrap(),
        observed["motion_explained"].as_f64().unwrap(),
    );
    assert!(o > 0.0 && o < f && f > 0.9, "observed {o}, full {f}");

    fails_with(
        &robocraft(&[
            "eval",
            "--resimulate",
            "full",
            "--data",
            d,
            "--on",
            "perceived",
        ]),
        &["--on gt"],
    );
    fails_with(
        &robocraft(&["eval", "--resimulate", "full", "--data", d]),
        &["--out"],
    );
    fails_with(
        &robocraft(&[
            "eval",
            "--resimulate",
            "full",
            "--data",
            d,
            "--split",
            "test",
            "--out",
            d,
        ]),
        &["--split test", "--model"],
    );
    let out = robocraft(&["eval", "--resimulate", "halfway", "--data", d]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("full or observed"));
    let out = robocraft(&["eval", "--data", d]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--model"));
}
