//! Errors of the planning stage.

/// What can go wrong planning or executing grips.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// Settings are invalid or disagree with each other or with the inputs.
    #[error("{0}")]
    Config(String),
    /// One setting is out of its range; `field` names it as the settings struct spells it,
    /// so that a front end can name its own flag for it.
    #[error("{field} = {value} must {rule}")]
    Setting {
        /// The field of the settings struct.
        field: &'static str,
        /// The value given, as written.
        value: String,
        /// What the value must be.
        rule: &'static str,
    },
    /// The dynamics model failed.
    #[error(transparent)]
    Dynamics(#[from] robocraft_dynamics::DynamicsError),
    /// The simulator refused a grip or failed.
    #[error(transparent)]
    Sim(#[from] robocraft_sim::SimError),
    /// The environment failed to execute a grip or to observe the object (rendering,
    /// perception, a robot).
    #[error(transparent)]
    Environment(Box<dyn std::error::Error + Send + Sync>),
    /// A geometry operation (a metric, sampling) failed.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

/// Result with [`PlannerError`].
pub type Result<T, E = PlannerError> = std::result::Result<T, E>;
