//! Helpers shared by the command-line tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A path inside the repository, from the crate's manifest directory.
#[allow(dead_code)]
pub fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
        .display()
        .to_string()
}

/// Runs the `robocraft` binary built for these tests.
#[allow(dead_code)]
pub fn robocraft(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_robocraft"))
        .args(args)
        .output()
        .expect("run robocraft")
}

/// An empty folder of this test process under the system's temporary folder.
#[allow(dead_code)]
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("robocraft-cli-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
