//! `robocraft metrics` as a user runs it: output, exit codes and error messages.

use std::path::PathBuf;
use std::process::{Command, Output};

mod common;
use common::repo;

use robocraft_geom::io::write_npy;

fn robocraft(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_robocraft"))
        .args(args)
        .output()
        .expect("run robocraft")
}

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("robocraft-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn json_output_matches_the_golden_values() {
    let golden = repo("crates/robocraft-geom/tests/data");
    let out = robocraft(&[
        "metrics",
        &format!("{golden}/uniform_300_a.npy"),
        &format!("{golden}/uniform_300_b.npy"),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{golden}/expected.json")).unwrap())
            .unwrap();
    for key in ["cd", "emd", "hd"] {
        let (got, want) = (
            v[key].as_f64().unwrap(),
            expected["uniform_300"][key].as_f64().unwrap(),
        );
        assert!((got - want).abs() / want < 1e-5, "{key}: {got} vs {want}");
    }
    assert_eq!(v["n_a"], 300);
    assert_eq!(v["n_b"], 300);
}

#[test]
fn readme_example_runs() {
    let out = robocraft(&[
        "metrics",
        &repo("examples/clouds/block.npy"),
        &repo("examples/clouds/block_moved.npy"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Human-readable reports go to stderr; stdout carries only --json output.
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(
        text.contains("cd") && text.contains("emd") && text.contains("hd"),
        "{text}"
    );
}

#[test]
fn unequal_counts_need_skip_emd() {
    let dir = temp_dir();
    let (a, b) = (dir.join("a3.npy"), dir.join("b4.npy"));
    write_npy(
        &a,
        &[3, 3],
        &[0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.01, 0.0],
    )
    .unwrap();
    write_npy(&b, &[4, 3], &[0.0; 12]).unwrap();
    let (a, b) = (a.display().to_string(), b.display().to_string());
    let out = robocraft(&["metrics", &a, &b, "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("3 points") && err.contains("has 4"), "{err}");
    let out = robocraft(&["metrics", &a, &b, "--json", "--skip-emd"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["emd"].is_null() && v["cd"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_files_fail_with_the_file_named() {
    let dir = temp_dir();
    let good = repo("examples/clouds/block.npy");
    let nan = dir.join("nan.npy");
    write_npy(&nan, &[2, 3], &[0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0]).unwrap();
    let shape = dir.join("shape.npy");
    write_npy(&shape, &[3, 2], &[0.0; 6]).unwrap();
    let empty = dir.join("empty.npy");
    write_npy(&empty, &[0, 3], &[]).unwrap();
    let inf = dir.join("inf.ply");
    let mut binary = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    for v in [0.0f32, f32::INFINITY, 0.0] {
        binary.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(&inf, binary).unwrap();
    let bad_text = dir.join("text.ply");
    std::fs::write(&bad_text, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 x 0\n").unwrap();
    let truncated = dir.join("truncated.npy");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() - 7]).unwrap();
    let missing = dir.join("missing.npy");
    for (path, words) in [
        (&nan, "non-finite"),
        (&shape, "(N, 3)"),
        (&empty, "empty"),
        (&inf, "non-finite"),
        (&bad_text, "Line 8"),
        (&truncated, "truncated"),
        (&missing, "No such file"),
    ] {
        let p = path.display().to_string();
        let out = robocraft(&["metrics", &good, &p]);
        assert_eq!(out.status.code(), Some(1), "{p}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(&p) && err.contains(words), "{p}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn bad_usage_exits_2() {
    assert_eq!(robocraft(&["metrics"]).status.code(), Some(2));
    assert_eq!(robocraft(&["no-such-command"]).status.code(), Some(2));
    let help = robocraft(&["--help"]);
    assert!(String::from_utf8_lossy(&help.stdout).contains("metrics"));
}
