//! Helpers shared by the command-line tests.

use std::path::Path;

/// A path inside the repository, from the crate's manifest directory.
pub fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
        .display()
        .to_string()
}
