//! The target-shape benchmark: the capitals `A`–`Z` of a shipped open font and five drawn shapes
//! (`heart`, `star`, `cross`, `crescent`, `diamond`), each extruded from the table to the object's
//! height, scaled to hold its volume, and sampled as particles.
//!
//! ```
//! use robocraft_shapes::{build_target, TargetParams};
//! let t = build_target("R", &TargetParams::default()).unwrap();
//! assert_eq!(t.points.len(), 300);
//! assert!((t.volume() - TargetParams::default().volume).abs() < 1e-9);
//! ```
#![warn(missing_docs)]

pub mod error;
pub mod outline;
pub mod raster;
pub mod sources;
pub mod target;

pub use error::{Result, ShapeError};
pub use outline::{Outline, Placement};
pub use raster::{ParticleView, TopView};
pub use sources::{glyph_contours, glyph_outline, shape_outline, GLYPH_FONT, OTHER_SHAPES};
pub use target::{
    build_target, build_targets, canonical_name, digit_names, resolve_target, sampling_floor,
    source_outline, target_names, Target, TargetParams, TargetSpec,
};
