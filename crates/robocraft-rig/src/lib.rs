//! A real rig for robocraft: a lab's ROS 2 recordings (MCAP, CDR-encoded `sensor_msgs`,
//! `geometry_msgs`, `tf2_msgs`) imported as episodes that perception and training read as they
//! read simulated ones, and plans exported as end-effector waypoints in the robot's base frame.
//!
//! [`Rig`] (`RIG.json`) names the topics and places each camera and the robot base in the
//! table frame; [`import()`] matches the streams in time and recovers the grips from the
//! gripper's opening; [`RobotPlan`] turns planned grips into waypoints a controller follows;
//! [`LiveRig`] is the closed loop's environment on the rig, exchanging plans and frame sets.
#![warn(missing_docs)]

pub mod cdr;
pub mod config;
pub mod error;
mod grips;
pub mod import;
pub mod live;
pub mod msgs;
pub mod plan;
pub mod recording;

pub use config::{Rig, RigConfig};
pub use error::{Result, RigError};
pub use import::{import, ImportProgress, ImportReport};
pub use live::LiveRig;
pub use plan::RobotPlan;
pub use recording::{write_recording, RecordingOptions};
