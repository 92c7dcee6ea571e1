//! The one error type of this crate.

use std::path::{Path, PathBuf};

/// Everything that can go wrong importing a recording or exporting a plan.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A file could not be read or written, or is not what it should be.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A field of the rig is invalid.
    #[error("rig field `{field}`: {reason}")]
    Config {
        /// The field, as a path (`cameras[1].table_from_camera`).
        field: String,
        /// Why.
        reason: String,
    },
    /// A topic of the rig is missing from the recording or carries another type.
    #[error("topic `{topic}`: {reason}")]
    Topic {
        /// The topic.
        topic: String,
        /// What is wrong.
        reason: String,
    },
    /// A message cannot be decoded or does not fit the rig.
    #[error("topic `{topic}`, message at {stamp_s:.6} s: {reason}")]
    Message {
        /// The topic.
        topic: String,
        /// Its stamp, s.
        stamp_s: f64,
        /// What is wrong.
        reason: String,
    },
    /// A plan's waypoint lies outside the robot's workspace.
    #[error("grip {grip}, waypoint `{waypoint}` at {position:?} m (base frame) lies outside the workspace {min:?}–{max:?}")]
    Workspace {
        /// The grip's index.
        grip: usize,
        /// The waypoint's name.
        waypoint: String,
        /// Its position.
        position: [f64; 3],
        /// The workspace's lower corner.
        min: [f64; 3],
        /// Its upper corner.
        max: [f64; 3],
    },
    /// The recording holds nothing to import.
    #[error("{0}")]
    Empty(String),
    /// A recording or plan cannot be made from what was given (an episode's frames, a plan's
    /// waypoints).
    #[error("{0}")]
    Recording(String),
    /// Writing the episode.
    #[error(transparent)]
    Data(#[from] robocraft_data::DataError),
    /// Writing a frame set.
    #[error(transparent)]
    Rgbd(#[from] robocraft_rgbd::RgbdError),
    /// From the geometry core.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
}

impl RigError {
    pub(crate) fn file(path: &Path, reason: impl Into<String>) -> RigError {
        RigError::File {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    pub(crate) fn config(field: &str, reason: impl Into<String>) -> RigError {
        RigError::Config {
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn topic(topic: &str, reason: impl Into<String>) -> RigError {
        RigError::Topic {
            topic: topic.into(),
            reason: reason.into(),
        }
    }
}

/// `Result` with [`RigError`].
pub type Result<T, E = RigError> = std::result::Result<T, E>;
