//! Errors of the simulator crate.

use std::path::PathBuf;

/// What can go wrong building or running a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A material or solver constant is not physical.
    #[error("invalid simulation parameter: {0}")]
    Params(String),
    /// The time step would make the explicit solver blow up.
    #[error("unstable parameters: {0}")]
    Unstable(String),
    /// A scene is inconsistent (object outside the domain, fingers too large, …).
    #[error("invalid scene: {0}")]
    Scene(String),
    /// A grip is not executable; `index` counts from 0 in the grip list.
    #[error("grip {index}: {field} {reason}")]
    Grip {
        /// Position of the grip in its list.
        index: usize,
        /// The offending field (`x`, `y`, `z`, `rz`, `d`, `rx`, `ry`).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A file could not be read or parsed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Geometry input (an object cloud) was rejected.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
    /// The state stopped being finite: the material exploded.
    #[error("the simulation diverged at substep {substep}: {what}")]
    Diverged {
        /// Substep at which it was detected.
        substep: u64,
        /// What was not finite.
        what: String,
    },
}

/// Result with [`SimError`].
pub type Result<T> = std::result::Result<T, SimError>;
