//! Episodes on disk (DESIGN.md "Files"): `episode.json`, `gt.npy` (T, N, 3), `tools.npy`
//! (T, fingers, 7) and `gt_full.npy` (grips, all particles, 3).
//!
//! An episode folder is complete once `episode.json` exists: it is written last, after every
//! array has been renamed into place, so a crash leaves a folder a reader rejects as partial.

pub mod episode;

pub use episode::{DataError, Episode, EpisodeMeta, FrameMeta, EPISODE_FORMAT};
