//! The one error type of this crate.

/// Everything that can go wrong in `robocraft-render`.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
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

/// `Result` with [`RenderError`].
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
