//! Errors of the dynamics stage.

use std::path::PathBuf;

/// What can go wrong building, training, saving or running a dynamics model.
#[derive(Debug, thiserror::Error)]
pub enum DynamicsError {
    /// A file is missing, unreadable or malformed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Settings are invalid or disagree with each other or with the data.
    #[error("{0}")]
    Config(String),
    /// The data cannot be trained or evaluated on.
    #[error("{0}")]
    Data(String),
    /// Reading an episode failed.
    #[error(transparent)]
    Episode(#[from] robocraft_data::DataError),
    /// The simulator refused a scene, a state or a grip.
    #[error(transparent)]
    Sim(#[from] robocraft_sim::SimError),
    /// A geometry operation failed.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

/// Result with [`DynamicsError`].
pub type Result<T, E = DynamicsError> = std::result::Result<T, E>;
