//! The one error type of this crate.

use std::path::{Path, PathBuf};

/// Everything that can go wrong reading or writing a frame set.
#[derive(Debug, thiserror::Error)]
pub enum RgbdError {
    /// A file could not be read or written, or holds something else than it should.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// An argument does not fit the others (images and cameras of different counts, an image
    /// that cannot be encoded).
    #[error("invalid frame set `{name}`: {reason}")]
    Invalid {
        /// What was given.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// From the geometry core (cameras, poses).
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

impl RgbdError {
    pub(crate) fn file(path: &Path, reason: impl Into<String>) -> RgbdError {
        RgbdError::File {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

/// `Result` with [`RgbdError`].
pub type Result<T, E = RgbdError> = std::result::Result<T, E>;
