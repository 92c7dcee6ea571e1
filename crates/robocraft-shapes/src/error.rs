//! The one error type of this crate.

use robocraft_geom::GeomError;

/// Everything that can go wrong in `robocraft-shapes`.
#[derive(Debug, thiserror::Error)]
pub enum ShapeError {
    /// A name that is neither a built-in target nor a point-cloud file.
    #[error("`{name}` is not a target; valid names: {}, or a .npy/.ply cloud", valid.join(", "))]
    UnknownTarget {
        /// The name asked for.
        name: String,
        /// Every built-in target name.
        valid: Vec<String>,
    },
    /// A target parameter is out of range.
    #[error("invalid target parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The field of `TargetParams`.
        name: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// The shipped font lacks a glyph or cannot be parsed (a broken checkout).
    #[error("letter font: {0}")]
    Font(String),
    /// Reading a target cloud, or sampling, failed in the geometry core.
    #[error(transparent)]
    Geom(#[from] GeomError),
}

/// `Result` with [`ShapeError`].
pub type Result<T, E = ShapeError> = std::result::Result<T, E>;
