//! Data: episodes on disk (DESIGN.md "Files"), the random-grip collection that makes them, and
//! datasets with splits and normalisation statistics.
//!
//! An episode folder holds `episode.json`, `gt.npy` (T, N, 3), `tools.npy` (T, fingers, 7),
//! `gt_full.npy` (grips, all particles, 3) and, when rendered, `frames/<t>/` RGBD frame sets. It
//! is complete once `episode.json` exists: that is written last, after every other file is in
//! place, so a crash leaves a folder a reader rejects as partial.
#![warn(missing_docs)]

pub mod collect;
pub mod dataset;
pub mod episode;
pub mod policy;
pub mod record;

pub use collect::{
    collect, collect_shared, episode_dir, frame_dir, CollectConfig, CollectEvent, CollectSummary,
    Shard,
};
pub use dataset::{Dataset, MeanStd, Split, SplitParams, Stats};
pub use episode::{DataError, Episode, EpisodeMeta, FrameMeta, EPISODE_FORMAT};
pub use policy::{CentredPolicy, GripPolicy, ShapingPolicy};
pub use record::{record_episode, GripSource, HookError, RecordEvent, RecordSpec, TRACKED};
