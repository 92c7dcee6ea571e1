//! Synthetic RGBD: a simulation state seen by calibrated depth cameras, as a real rig sees it.
//!
//! The object's surface is an iso-surface of its particles' smoothed volume fraction, meshed by
//! surface nets; the fingers are meshes of their collision shapes; the table is a plane. Each
//! camera rasterises them with a z-buffer, shades them (blue object, grey table, red fingers)
//! and applies a RealSense-like noise model. The images are `robocraft_rgbd`'s, written as frame
//! sets there.
#![warn(missing_docs)]

pub mod error;
pub mod mesh;
pub mod noise;
pub mod renderer;
pub mod rig;
pub mod surface;

pub use error::{RenderError, Result};
pub use mesh::Mesh;
pub use noise::NoiseParams;
pub use renderer::{RenderParams, Renderer, SceneState, Shading};
pub use rig::{default_rig, RigParams};
pub use surface::{SurfaceBuilder, SurfaceParams};
