//! `robocraft shape` and `robocraft benchmark` end to end on the shipped model, at reduced
//! budgets, and their errors.

mod common;

use common::{repo, robocraft, temp_dir};

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn shape_runs_the_closed_loop_on_the_shipped_model() {
    let dir = temp_dir("shape");
    let out_dir = dir.join("C");
    // A rig whose robot base stands 45 cm behind the table's origin, its tool z down the
    // fingers: the executed grips also come out as its waypoints.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let rig = dir.join("RIG.json");
    let camera = serde_json::json!({
        "name": "cam0", "depth_topic": "/d", "color_topic": "/c", "info_topic": "/i",
        "table_from_camera": [0.0, -0.3, 0.3, 1.0, 0.0, 0.0, 0.0],
    });
    std::fs::write(
        &rig,
        serde_json::json!({
            "cameras": [camera],
            "gripper": {"pose_topic": "/ee_pose", "opening_topic": "/gripper_width"},
            "table_from_base": [-0.45, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            "ee_from_grip": [0.0, 0.0, 0.0, 0.0, h, h, 0.0],
            "fingers": {"shape": "cylinder", "radius": 0.01, "length": 0.08},
            "opening": 0.08,
            "workspace": {"min": [0.2, -0.4, -0.05], "max": [0.8, 0.4, 0.6]},
        })
        .to_string(),
    )
    .unwrap();
    // From the repository root, as the README runs it: the shipped model is found there.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_robocraft"))
        .current_dir(repo(""))
        .args([
            "shape",
            "--target",
            "C",
            "--out",
            out_dir.to_str().unwrap(),
            "--max-grips",
            "1",
            "--horizon",
            "1",
            // Enough rollouts for two plans apart (the screen's best two can lie together).
            "--budget",
            "8",
            // The loop's mechanics, not its gain rule (the planner's tests cover that).
            "--min-gain",
            "0",
            // Grips within 4 mm of the observed centroid (the default allows 1.5 cm).
            "--center-reach",
            "0.004",
            // Physics chooses between the planner's best two.
            "--verify",
            "2",
            "--verify-apart",
            "0.1",
            "--rig",
            rig.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    // A line per grip as it goes, even with no terminal to draw the progress bar on.
    assert!(
        stderr(&out).contains("C grip 1: planned in"),
        "{}",
        stderr(&out)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON line");
    for key in ["cd", "emd", "hd", "cd_s", "emd_s", "hd_s"] {
        let x = v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"));
        assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    }
    assert_eq!(v["grips"], 1);
    // The share of the gap closed, from result.json's own distances and the target's floor.
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("result.json")).unwrap())
            .unwrap();
    for d in ["cd", "emd"] {
        let get = |k: String| {
            result[&k]
                .as_f64()
                .unwrap_or_else(|| panic!("{k} in {result}"))
        };
        let (before, after, floor) = (
            get(format!("initial_{d}_s")),
            get(format!("{d}_s")),
            get(format!("floor_{d}_s")),
        );
        let closed = get(format!("closed_{d}"));
        assert!(
            floor > 0.0 && floor < before,
            "{d}: floor {floor}, untouched {before}"
        );
        assert!(
            ((before - after) / (before - floor) - closed).abs() < 1e-9,
            "{result}"
        );
        assert_eq!(v[format!("closed_{d}")], result[format!("closed_{d}")]);
    }
    for k in ["iou", "initial_iou"] {
        let x = v[k].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&x), "{k} = {x}");
    }
    let seconds = v["plan_seconds"].as_array().unwrap();
    assert_eq!(seconds.len(), 1);
    assert_eq!(result["verify"], 2);
    assert!((result["verify_apart"].as_f64().unwrap() - 0.1).abs() < 1e-6);
    let verified = &result["per_grip"][0]["verified"];
    let costs = verified["costs_s"].as_array().unwrap();
    let chosen = verified["chosen"].as_u64().unwrap() as usize;
    assert_eq!(
        (
            costs.len(),
            verified["model_costs_s"].as_array().unwrap().len()
        ),
        (2, 2)
    );
    let lowest = costs
        .iter()
        .map(|c| c.as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert_eq!(costs[chosen].as_f64(), Some(lowest), "{verified}");
    // Spacings are the metres over the particle spacing of the default block.
    let spacing = (0.06f64 * 0.06 * 0.025 / 300.0).cbrt();
    assert!((v["cd"].as_f64().unwrap() / spacing - v["cd_s"].as_f64().unwrap()).abs() < 1e-3);
    // actions.json is a grip list the simulator reads back.
    let actions = out_dir.join("actions.json");
    let sim = robocraft(&[
        "simulate",
        "--grips",
        actions.to_str().unwrap(),
        "--out",
        dir.join("replay").to_str().unwrap(),
    ]);
    assert!(sim.status.success(), "{}", stderr(&sim));
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("result.json")).unwrap())
            .unwrap();
    assert_eq!(result["planner"], "cem");
    assert_eq!(result["observe"], "perception");
    assert!(result["stop_rise"].is_null(), "{}", result["stop_rise"]);
    let stop = robocraft_planner::MpcConfig::default().stop_cost_spacings;
    assert_eq!(result["stop"].as_f64(), Some(stop), "{}", result["stop"]);
    let space = &result["action_space"];
    assert!((space["center_reach"].as_f64().unwrap() - 0.004).abs() < 1e-6);
    assert!(space["d"][0].as_f64().unwrap() > 0.0, "{space}");
    // The default block stands at the origin; the observed centroid is within a millimetre or
    // two of it.
    let grips: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&actions).unwrap()).unwrap();
    for axis in ["x", "y"] {
        let c = grips["grips"][0][axis].as_f64().unwrap();
        assert!(
            c.abs() <= 0.006,
            "grip centre {axis} = {c} m, beyond the reach"
        );
    }
    assert!(result["per_grip"][0]["planned_cost"].as_f64().unwrap() > 0.0);
    // The robot plan replays to the executed grip (to 0.1 mm and 0.1°), in the base frame.
    let plan: robocraft_rig::RobotPlan =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("robot_plan.json")).unwrap())
            .unwrap();
    let executed = robocraft_sim::GripList::load(&actions).unwrap().grips;
    let replayed = plan.replay().unwrap();
    assert_eq!(replayed.len(), executed.len());
    for (a, b) in replayed.iter().zip(&executed) {
        assert!(
            (a.x - b.x).abs() < 1e-4 && (a.y - b.y).abs() < 1e-4 && (a.z - b.z).abs() < 1e-4,
            "{a:?} vs {b:?}"
        );
        assert!((a.d - b.d).abs() < 1e-4 && (a.rz - b.rz).abs().to_degrees() < 0.1);
    }
    let close = &plan.grips[0].waypoints[2];
    assert!(
        (close.position[0] - (executed[0].x as f64 + 0.45)).abs() < 1e-6,
        "{close:?}"
    );
    assert!(out_dir.join("robot_plan.mcap").is_file());
    for f in [
        "target.npy",
        "initial.npy",
        "initial_observed.npy",
        "grip_1.npy",
        "grip_1_observed.npy",
        "grip_1_predicted.npy",
        "grip_1.png",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
}

/// `benchmark` of the heart into `out`, one grip of the model-free planner, observed as the
/// simulator's particles, with `extra` arguments.
fn random_heart_benchmark(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    random_heart_grips(out, 1, extra)
}

/// The same, with at most `grips` grips.
fn random_heart_grips(out: &std::path::Path, grips: usize, extra: &[&str]) -> std::process::Output {
    let grips = grips.to_string();
    let mut argv = vec![
        "benchmark",
        "--out",
        out.to_str().unwrap(),
        "--targets",
        "heart",
        "--planner",
        "random",
        "--observe",
        "gt",
        "--max-grips",
        &grips,
    ];
    argv.extend_from_slice(extra);
    robocraft(&argv)
}

#[test]
fn benchmark_repeats_itself_per_planner_seed_and_tabulates_the_spread() {
    let dir = temp_dir("benchmark-seeds").join("out");
    let run = |extra: &[&str]| random_heart_benchmark(&dir, extra);
    // A seed named twice, or seeds beside the optimiser comparison, is refused before any write.
    let out = run(&["--seeds", "1,1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("names a seed twice"),
        "{}",
        stderr(&out)
    );
    let out = run(&["--seeds", "0,1", "--planners", "rs"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--planners"), "{}", stderr(&out));
    // So is a rise of the cost under 0.
    let out = run(&["--stop-rise=-0.1"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--stop-rise"), "{}", stderr(&out));
    assert!(!dir.exists());

    let out = run(&["--seeds", "0,1", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let seeds = &v["seeds"];
    assert_eq!(seeds["seeds"], serde_json::json!([0, 1]));
    assert_eq!(seeds["targets"], serde_json::json!(["heart"]));
    // Each seed is a whole benchmark folder of its own, and the seeds planned differently.
    let closed: Vec<f64> = [0, 1]
        .iter()
        .map(|s| {
            let path = dir.join(format!("seed-{s}/heart/result.json"));
            let row: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert_eq!(row["seed"], *s, "{row}");
            row["closed_cd"].as_f64().unwrap()
        })
        .collect();
    assert!(dir.join("seed-1/results.md").is_file());
    assert_ne!(closed[0], closed[1]);
    let mean = seeds["all"]["closed_cd"][0].as_f64().unwrap();
    assert!((mean - (closed[0] + closed[1]) / 2.0).abs() < 1e-12, "{v}");
    let spread = seeds["all"]["closed_cd"][1].as_f64().unwrap();
    assert!(
        (spread - (closed[0] - closed[1]).abs() / 2.0).abs() < 1e-12,
        "{v}"
    );
    let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
    assert!(md.contains("2 planner seeds"), "{md}");
    assert!(md.contains("| heart |"), "{md}");
}

#[test]
fn a_benchmark_cut_after_k_grips_reads_as_the_benchmark_of_k_grips() {
    let dir = temp_dir("benchmark-cut");
    let (two, one) = (dir.join("two"), dir.join("one"));
    let out = random_heart_grips(&two, 2, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = random_heart_benchmark(&one, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let cut = |extra: &[&str]| {
        let mut argv = vec![
            "benchmark",
            "--out",
            two.to_str().unwrap(),
            "--targets",
            "heart",
        ];
        argv.extend_from_slice(extra);
        robocraft(&argv)
    };
    // A cut to no grip, a negative rise, or a folder never benchmarked is refused.
    let out = cut(&["--cut-grips", "0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--cut-grips 0"), "{}", stderr(&out));
    let out = cut(&["--cut-rise=-0.5"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--cut-rise"), "{}", stderr(&out));
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = robocraft(&[
        "benchmark",
        "--out",
        empty.to_str().unwrap(),
        "--cut-grips",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("no shaping result"),
        "{}",
        stderr(&out)
    );

    // The two-grip run cut after one grip scores as the one-grip run: the loop is
    // deterministic and plans each grip from what it has seen.
    let out = cut(&["--cut-grips", "1", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let read = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let row = &v["targets"][0];
    let whole = read(one.join("heart/result.json"));
    let longer = read(two.join("heart/result.json"));
    assert_eq!(longer["grips"], 2);
    assert_eq!(row["grips"], 1);
    for field in ["cd_s", "emd_s", "hd_s", "iou", "initial_iou"] {
        assert_eq!(row[field], whole[field], "{field}: {row} against {whole}");
    }
    // The shares, from distances in spacings rather than metres, to rounding.
    for field in ["closed_cd", "closed_emd"] {
        let (a, b) = (row[field].as_f64().unwrap(), whole[field].as_f64().unwrap());
        assert!((a - b).abs() < 1e-12, "{field}: {a} against {b}");
    }
    assert_ne!(longer["cd_s"], whole["cd_s"]);
    let md = std::fs::read_to_string(two.join("results-first-1-grips.md")).unwrap();
    assert!(md.contains("cut after its first grip"), "{md}");
    // The full results stay as they were.
    assert_eq!(read(two.join("results.json"))["targets"][0]["grips"], 2);
    // A rise no grip reaches keeps the whole run.
    let out = cut(&["--cut-rise", "100", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["targets"][0]["cd_s"], longer["cd_s"]);
    assert!(two.join("results-rise-100.json").is_file());
    // A stop cost over the untouched object's observed cost keeps no grip.
    let out = cut(&["--cut-stop", "100", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let row = &v["targets"][0];
    assert_eq!(
        (&row["grips"], &row["cd_s"]),
        (&0.into(), &longer["initial_cd_s"])
    );
    assert_eq!(row["iou"], longer["initial_iou"]);
    assert_eq!(row["hd_s"], longer["initial_hd_s"]);
    let out = cut(&["--cut-stop", "nan"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--cut-stop"), "{}", stderr(&out));
}

#[test]
fn benchmark_tabulates_targets_and_compares_planners() {
    let dir = temp_dir("benchmark");
    let out = random_heart_benchmark(&dir, &["--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["all"]["targets"], 1);
    assert_eq!(v["targets"][0]["target"], "heart");
    let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
    assert!(md.contains("| heart | 1 |"), "{md}");
    // results.md leads with the share of the gap closed; its mean is the one target's.
    assert!(md.find("closed (CD)").unwrap() < md.find("| heart | 1 |").unwrap());
    let closed = v["targets"][0]["closed_cd"].as_f64().unwrap();
    assert_eq!(v["all"]["closed_cd"][0].as_f64(), Some(closed), "{v}");
    assert!(dir.join("heart/grip_1.png").is_file());
    // The contact sheet of every final shape over its target.
    let sheet = std::fs::read(dir.join("contact_sheet.png")).expect("contact_sheet.png");
    assert_eq!(&sheet[1..4], b"PNG");
    // A planner without a model grips anywhere on the object: the shaping policy's space.
    let heart: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("heart/result.json")).unwrap())
            .unwrap();
    let space = &heart["action_space"];
    assert!(
        (space["center_margin"].as_f64().unwrap() - 0.01).abs() < 1e-6,
        "{space}"
    );
    assert!(space["center_reach"].as_f64().unwrap() >= 0.2, "{space}");

    let cmp = dir.join("compare");
    let out = robocraft(&[
        "benchmark",
        "--out",
        cmp.to_str().unwrap(),
        "--targets",
        "heart",
        "--planners",
        "rs,lbfgs",
        "--budget",
        "4",
        "--horizon",
        "1",
        "--model",
        &repo("models/default"),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 6, "two planners, three seeds");
    for r in runs {
        assert!(r["rollouts"].as_f64().unwrap() <= 4.0);
        assert!(r["cost_s"].as_f64().unwrap() > 0.0);
    }
    assert!(cmp.join("comparison.md").is_file());
}

#[test]
fn shape_plans_with_an_ensemble_of_models() {
    let dir = temp_dir("shape-ensemble");
    let model = repo("models/default");
    let out = robocraft(&[
        "shape",
        "--target",
        "C",
        "--out",
        dir.join("C").to_str().unwrap(),
        "--model",
        &model,
        "--model",
        &model,
        "--ensemble",
        "worst",
        "--observe",
        "gt",
        "--max-grips",
        "1",
        "--horizon",
        "1",
        "--budget",
        "2",
        "--min-gain",
        "0",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("C/result.json")).unwrap()).unwrap();
    assert_eq!(result["model"], format!("{model}, {model}"));
    assert_eq!(result["ensemble"], "worst");
    assert_eq!(result["per_grip"].as_array().unwrap().len(), 1);
    // The optimiser comparison scores one model's costs, so it takes one.
    let out = robocraft(&[
        "benchmark",
        "--out",
        dir.join("cmp").to_str().unwrap(),
        "--targets",
        "heart",
        "--planners",
        "rs",
        "--model",
        &model,
        "--model",
        &model,
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("one --model"), "{}", stderr(&out));
}

#[test]
fn shape_explains_bad_targets_models_and_planners() {
    let dir = temp_dir("shape-errors");
    let run = |args: &[&str]| {
        let mut all = vec!["shape", "--out", dir.to_str().unwrap()];
        all.extend_from_slice(args);
        robocraft(&all)
    };
    let model = repo("models/default");
    let out = run(&["--target", "omega", "--model", &model]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("heart"), "{}", stderr(&out));

    let missing = dir.join("nowhere");
    let out = run(&["--target", "C", "--model", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("nowhere"), "{}", stderr(&out));

    let half = dir.join("half");
    std::fs::create_dir_all(&half).unwrap();
    std::fs::copy(format!("{model}/config.json"), half.join("config.json")).unwrap();
    let out = run(&["--target", "C", "--model", half.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("model.safetensors"),
        "{}",
        stderr(&out)
    );

    // Enumerated flags are bad usage (exit 2), with clap's list of the possible values.
    for (flag, value, choice) in [
        ("--ensemble", "median", "worst"),
        ("--planner", "annealing", "rs-lbfgs"),
        ("--observe", "lidar", "perception"),
        ("--action-space", "everywhere", "shaping"),
    ] {
        let out = run(&["--target", "C", "--model", &model, flag, value]);
        assert_eq!(out.status.code(), Some(2), "{flag} {value}");
        let err = stderr(&out);
        assert!(err.contains(value) && err.contains(choice), "{err}");
    }
    let out = robocraft(&[
        "benchmark",
        "--out",
        dir.to_str().unwrap(),
        "--planners",
        "rs,sa",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("'sa'"), "{}", stderr(&out));

    let out = run(&["--target", "C", "--model", &model, "--center-reach=-0.01"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("center_reach"), "{}", stderr(&out));

    let out = run(&["--target", "C", "--model", &model, "--verify-apart", "1.5"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--verify-apart"), "{}", stderr(&out));
    let out = run(&["--target", "C", "--model", &model, "--budget", "0.5"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("checking --budget"),
        "{}",
        stderr(&out)
    );

    // A cloud of the wrong size: EMD needs the 300 particles the model works with.
    let small = dir.join("small.npy");
    let target = robocraft(&[
        "targets",
        "--out",
        dir.to_str().unwrap(),
        "--targets",
        "O",
        "--particles",
        "50",
    ]);
    assert!(target.status.success(), "{}", stderr(&target));
    std::fs::rename(dir.join("O.npy"), &small).unwrap();
    let out = run(&["--target", small.to_str().unwrap(), "--model", &model]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("50 points"), "{}", stderr(&out));

    let bad = dir.join("bad.npy");
    std::fs::write(&bad, b"not an npy file").unwrap();
    let out = run(&["--target", bad.to_str().unwrap(), "--model", &model]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("bad.npy"), "{}", stderr(&out));
}
