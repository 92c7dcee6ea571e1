//! The one error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong in `robocraft-geom`.
///
/// File errors carry the path, so a caller can print the error as it is.
#[derive(Debug, thiserror::Error)]
pub enum GeomError {
    /// The operating system refused to read or write a file.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file that could not be read or written.
        path: PathBuf,
        /// What the operating system said (shown in the message, so not chained as a source).
        error: std::io::Error,
    },
    /// A file was read but its contents are not what the format requires.
    #[error("{}: {reason}", path.display())]
    Format {
        /// The offending file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("{what}: point {index} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFinite {
        /// The cloud's name (a file name, or a role such as "target").
        what: String,
        /// Index of the first bad point.
        index: usize,
        /// Its coordinates.
        x: f32,
        /// Its coordinates.
        y: f32,
        /// Its coordinates.
        z: f32,
    },
    /// A cloud with no points where at least one is needed.
    #[error("{what}: the point cloud is empty")]
    Empty {
        /// The cloud's name.
        what: String,
    },
    /// Two clouds must have the same number of points (the RoboCraft EMD is a one-to-one matching).
    #[error("EMD needs clouds of equal size, got {n_a} and {n_b} points")]
    CountMismatch {
        /// Points in the first cloud.
        n_a: usize,
        /// Points in the second cloud.
        n_b: usize,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name as in its struct or function.
        name: &'static str,
        /// Why it is invalid.
        reason: String,
    },
}

impl GeomError {
    pub(crate) fn format(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        GeomError::Format {
            path: path.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        GeomError::Io {
            path: path.into(),
            error,
        }
    }

    pub(crate) fn param(name: &'static str, reason: impl Into<String>) -> Self {
        GeomError::InvalidParameter {
            name,
            reason: reason.into(),
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = GeomError> = std::result::Result<T, E>;
