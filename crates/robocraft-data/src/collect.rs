//! Random-grip data collection: episodes in disjoint shards, resumable after a kill.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use robocraft_geom::io::write_atomic;
use robocraft_sim::objects::fill_object;
use robocraft_sim::{FrameInfo, Mpm, Scene};
use serde::{Deserialize, Serialize};

use crate::episode::{DataError, Episode};
use crate::policy::GripPolicy;
use crate::record::{record_episode, GripSource, HookError, RecordEvent, RecordSpec, TRACKED};

/// What a collection is; stored as `collect.json` in its folder so a rerun with other settings
/// is refused rather than mixed in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectConfig {
    /// Episodes in the whole collection (all shards).
    pub episodes: usize,
    /// Seed; episode i's grips come from (seed, i) alone.
    pub seed: u64,
    /// Grips per episode (the paper's 3).
    pub grips_per_episode: usize,
    /// The behaviour policy.
    pub policy: GripPolicy,
    /// The scene every episode starts from.
    pub scene: Scene,
    /// Whether each frame's RGBD frame set is rendered to `frames/<t>/`.
    pub render: bool,
}

impl CollectConfig {
    /// The paper's collection: 50 episodes of 3 grips (6,000 frames) in the default scene.
    pub fn paper(scene: Scene) -> CollectConfig {
        CollectConfig {
            episodes: 50,
            seed: 0,
            grips_per_episode: 3,
            policy: GripPolicy::centred(),
            scene,
            render: false,
        }
    }

    /// Checks the settings before anything runs.
    pub fn validate(&self) -> Result<(), DataError> {
        if self.episodes == 0 {
            return Err(DataError::Config("--episodes must be at least 1".into()));
        }
        if self.grips_per_episode == 0 {
            return Err(DataError::Config(
                "--grips-per-episode must be at least 1".into(),
            ));
        }
        self.scene.validate()?;
        self.policy.validate(&self.scene)
    }
}

/// One of N disjoint parts of a collection: episodes `i` with `i % count == index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This part, `0..count`.
    pub index: usize,
    /// Parts in all.
    pub count: usize,
}

impl Shard {
    /// The whole collection.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether episode `i` is in this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// `I/N` with `0 <= I < N`.
    fn from_str(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` is not I/N (e.g. 0/4)"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("`{i}` in `{s}` is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{n}` in `{s}` is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard `{s}` needs 0 <= I < N"));
        }
        Ok(Shard { index, count })
    }
}

/// The folder of episode `i` under a collection root.
pub fn episode_dir(root: &Path, i: usize) -> PathBuf {
    root.join(format!("episode_{i:04}"))
}

/// The folder of frame `t`'s RGBD frame set in an episode.
pub fn frame_dir(episode_dir: &Path, t: usize) -> PathBuf {
    episode_dir.join("frames").join(format!("{t:04}"))
}

/// What a collection reports as it runs.
pub enum CollectEvent<'a> {
    /// Episode already complete on disk: skipped.
    Skipped {
        /// Its index.
        episode: usize,
        /// Its frames.
        frames: usize,
    },
    /// Starting an episode (any partial files of it have been removed).
    Started {
        /// Its index.
        episode: usize,
        /// Frames it will have.
        frames: usize,
    },
    /// A recorded frame; a renderer writes its frame set into `dir` here.
    Frame {
        /// Episode index.
        episode: usize,
        /// The episode's folder.
        dir: &'a Path,
        /// The frame.
        info: &'a FrameInfo,
        /// The solver at that instant.
        mpm: &'a Mpm,
    },
    /// The episode's frames are all recorded and its arrays are about to be written, with
    /// `episode.json` (its completion mark) last: a hook that writes frame sets in the
    /// background must have them on disk when it returns from this.
    Recorded {
        /// Its index.
        episode: usize,
    },
    /// An episode is on disk.
    Finished {
        /// Its index.
        episode: usize,
        /// Its wall time, s.
        seconds: f64,
        /// Of that, time spent in the caller's frame hook (rendering, encoding), s.
        hook_seconds: f64,
    },
}

/// Totals of one run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CollectSummary {
    /// Episodes recorded in this run.
    pub recorded: usize,
    /// Episodes found complete and skipped.
    pub skipped: usize,
    /// Frames recorded in this run.
    pub frames: usize,
    /// Wall time of the recorded episodes, s.
    pub seconds: f64,
    /// Of that, in the simulator (and recording), s.
    pub simulation_seconds: f64,
    /// Of that, in the frame hook, s.
    pub hook_seconds: f64,
}

impl CollectSummary {
    /// Adds another run's totals (one of several jobs sharing a shard) to these.
    pub fn add(&mut self, other: &CollectSummary) {
        self.recorded += other.recorded;
        self.skipped += other.skipped;
        self.frames += other.frames;
        self.seconds += other.seconds;
        self.simulation_seconds += other.simulation_seconds;
        self.hook_seconds += other.hook_seconds;
    }
}

/// The xy centre the policy grips around (see [`FilledObject::center_xy`]).
///
/// [`FilledObject::center_xy`]: robocraft_sim::objects::FilledObject::center_xy
pub fn object_center(scene: &Scene) -> Result<[f32; 2], DataError> {
    let filled = fill_object(&scene.object.shape, scene.object.particles)?;
    Ok(filled.center_xy(&scene.object.shape))
}

/// Runs this shard's episodes of a collection into `root`. Complete episodes (their
/// `episode.json` exists) are skipped; partial ones are removed and redone, so a kill at any
/// moment loses at most the episode in progress. `hook` sees every event (progress, rendering).
pub fn collect(
    root: &Path,
    config: &CollectConfig,
    shard: Shard,
    hook: &mut dyn FnMut(CollectEvent<'_>) -> Result<(), HookError>,
) -> Result<CollectSummary, DataError> {
    collect_shared(root, config, shard, &AtomicUsize::new(0), hook)
}

/// [`collect`] for one of several threads sharing a shard: each takes the shard's next
/// episode from `next` (a count of episodes taken, shared by the threads, from 0) until none
/// is left, so the threads split the episodes as they finish them. The data do not depend on
/// which thread ran an episode.
pub fn collect_shared(
    root: &Path,
    config: &CollectConfig,
    shard: Shard,
    next: &AtomicUsize,
    hook: &mut dyn FnMut(CollectEvent<'_>) -> Result<(), HookError>,
) -> Result<CollectSummary, DataError> {
    config.validate()?;
    let io = |path: &Path, e: std::io::Error| DataError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(root).map_err(|e| io(root, e))?;
    check_or_write_config(root, config)?;
    let center = object_center(&config.scene)?;
    let per_grip = config.scene.gripper.close_frames + config.scene.gripper.open_frames;
    let frames = 1 + per_grip * config.grips_per_episode;
    let mut summary = CollectSummary::default();
    let mine: Vec<usize> = (0..config.episodes)
        .filter(|&i| shard.contains(i))
        .collect();
    while let Some(&episode) = mine.get(next.fetch_add(1, Ordering::Relaxed)) {
        let dir = episode_dir(root, episode);
        if Episode::is_complete(&dir) {
            summary.skipped += 1;
            hook(CollectEvent::Skipped { episode, frames }).map_err(DataError::Hook)?;
            continue;
        }
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| io(&dir, e))?;
        }
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        hook(CollectEvent::Started { episode, frames }).map_err(DataError::Hook)?;
        let start = Instant::now();
        let mut hook_seconds = 0.0;
        let spec = RecordSpec {
            scene: &config.scene,
            grips: GripSource::Policy {
                policy: &config.policy,
                count: config.grips_per_episode,
                center,
            },
            seed: Some(config.seed),
            episode: Some(episode),
            tracked: TRACKED,
        };
        let mut ep = record_episode(&spec, &mut |event| {
            if let RecordEvent::Frame(info, mpm) = event {
                let t = Instant::now();
                let r = hook(CollectEvent::Frame {
                    episode,
                    dir: &dir,
                    info,
                    mpm,
                });
                hook_seconds += t.elapsed().as_secs_f64();
                r?;
            }
            Ok(())
        })?;
        ep.meta.frame_sets = config.render;
        let t = Instant::now();
        hook(CollectEvent::Recorded { episode }).map_err(DataError::Hook)?;
        hook_seconds += t.elapsed().as_secs_f64();
        ep.write(&dir)?;
        let seconds = start.elapsed().as_secs_f64();
        summary.recorded += 1;
        summary.frames += ep.frames();
        summary.seconds += seconds;
        summary.hook_seconds += hook_seconds;
        summary.simulation_seconds += seconds - hook_seconds;
        hook(CollectEvent::Finished {
            episode,
            seconds,
            hook_seconds,
        })
        .map_err(DataError::Hook)?;
    }
    Ok(summary)
}

fn check_or_write_config(root: &Path, config: &CollectConfig) -> Result<(), DataError> {
    let path = root.join("collect.json");
    let ours = serde_json::to_value(config).expect("settings serialise");
    if path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::File {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let theirs: CollectConfig = serde_json::from_str(&text).map_err(|e| DataError::File {
            path: path.clone(),
            reason: format!("not collection settings: {e}"),
        })?;
        // Compared as values of the same types, so f32 fields compare exactly.
        let theirs = serde_json::to_value(&theirs).expect("settings serialise");
        if theirs != ours {
            let differ: Vec<String> = ours
                .as_object()
                .into_iter()
                .flatten()
                .filter(|(k, v)| theirs.get(k.as_str()) != Some(v))
                .map(|(k, _)| k.clone())
                .collect();
            return Err(DataError::Config(format!(
                "{} was collected with other settings ({}); use another --out or the same settings",
                root.display(),
                differ.join(", ")
            )));
        }
        return Ok(());
    }
    let text = serde_json::to_string_pretty(config).expect("settings serialise");
    write_atomic(&path, text.as_bytes())?;
    Ok(())
}
