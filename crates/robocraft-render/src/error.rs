//! The one error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong in `robocraft-render`.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A file could not be read or written.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A parameter is out of range.
    #[error("invalid render parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The field.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// From the geometry core (cameras, poses).
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

impl RenderError {
    pub(crate) fn file(path: &std::path::Path, reason: impl Into<String>) -> RenderError {
        RenderError::File {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

/// `Result` with [`RenderError`].
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
