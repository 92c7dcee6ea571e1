//! The one error type of this crate.

/// Everything that can go wrong turning a frame set into particles. Each names the stage.
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// A stage found nothing to work with (no camera, no object pixel, an empty surface).
    #[error("{stage}: {reason}")]
    Stage {
        /// The pipeline stage (e.g. "colour mask").
        stage: &'static str,
        /// What is wrong, naming the files involved.
        reason: String,
    },
    /// A parameter is out of range.
    #[error("invalid perception parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The field.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// Reading the frame set.
    #[error(transparent)]
    Frames(#[from] robocraft_rgbd::RgbdError),
    /// From the geometry core.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

impl PerceptionError {
    pub(crate) fn stage(stage: &'static str, reason: impl Into<String>) -> PerceptionError {
        PerceptionError::Stage {
            stage,
            reason: reason.into(),
        }
    }
}

/// `Result` with [`PerceptionError`].
pub type Result<T, E = PerceptionError> = std::result::Result<T, E>;
