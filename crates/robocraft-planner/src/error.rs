//! Errors of the planning stage.

/// What can go wrong planning or executing grips.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// Settings are invalid or disagree with each other or with the inputs.
    #[error("{0}")]
    Config(String),
    /// The dynamics model failed.
    #[error(transparent)]
    Dynamics(#[from] robocraft_dynamics::DynamicsError),
    /// The simulator refused a grip or failed.
    #[error(transparent)]
    Sim(#[from] robocraft_sim::SimError),
    /// Rendering the observation failed.
    #[error(transparent)]
    Render(#[from] robocraft_render::RenderError),
    /// Perceiving the observation failed.
    #[error(transparent)]
    Perception(#[from] robocraft_perception::PerceptionError),
    /// A geometry operation (a metric, sampling) failed.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

/// Result with [`PlannerError`].
pub type Result<T, E = PlannerError> = std::result::Result<T, E>;
