//! RGBD frame sets, the boundary between a rig and perception (DESIGN.md, file formats): each
//! camera's depth and colour image, the cameras' calibration and the tools' poses at one
//! instant. The simulated rig writes them (`collect --render`) and a real rig's recordings are
//! exported to the same files, so perception reads both alike without linking the simulator or
//! the renderer.
#![warn(missing_docs)]

pub mod error;
pub mod frame;

pub use error::{Result, RgbdError};
pub use frame::{encode_color, encode_depth, write_frame_set, FrameSet, RgbdImage, ToolState};
