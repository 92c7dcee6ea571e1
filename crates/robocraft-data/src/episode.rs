//! One episode: metadata and arrays.

use std::path::{Path, PathBuf};

use robocraft_geom::io::{read_npy, write_atomic, write_npy};
use robocraft_sim::{Grip, GripPhase, Scene};
use serde::{Deserialize, Serialize};

/// Version of the episode layout written by this crate.
pub const EPISODE_FORMAT: u32 = 1;

/// What can be wrong with an episode on disk.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file is missing, unreadable or malformed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Files of the episode disagree with each other.
    #[error("{dir}: {reason}")]
    Inconsistent {
        /// The episode folder.
        dir: PathBuf,
        /// What disagrees.
        reason: String,
    },
    /// Writing failed.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
    /// The simulation failed or refused its input.
    #[error(transparent)]
    Sim(#[from] robocraft_sim::SimError),
    /// A caller's per-frame work (rendering, writing pictures) failed.
    #[error("{0}")]
    Hook(Box<dyn std::error::Error + Send + Sync>),
    /// A collection's settings are invalid or disagree with a folder's earlier run.
    #[error("{0}")]
    Config(String),
}

/// One recorded frame's metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameMeta {
    /// Simulated (or recording) time, s.
    pub time: f64,
    /// Index of the grip this frame belongs to.
    pub grip: usize,
    /// Part of the grip.
    pub phase: GripPhase,
    /// Finger poses `[x, y, z, qw, qx, qy, qz]`, world frame (the axis midpoint, z along the
    /// finger), the same numbers as `tools.npy`.
    pub tools: Vec<[f32; 7]>,
}

/// `episode.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeMeta {
    /// Layout version ([`EPISODE_FORMAT`]).
    pub format: u32,
    /// The scene the episode ran in.
    pub scene: Scene,
    /// Seed of the policy that chose the grips, if one did.
    pub seed: Option<u64>,
    /// Index of the episode in its collection, if `collect` made it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode: Option<usize>,
    /// Whether `frames/<t>/` holds an RGBD frame set for every frame.
    #[serde(default)]
    pub frame_sets: bool,
    /// The recording an episode was imported from (`robocraft import`), if it was: such an
    /// episode has no simulated particles (`particles` 0, no `gt.npy` or `gt_full.npy`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<String>,
    /// The executed grips.
    pub grips: Vec<Grip>,
    /// Particles simulated (rows of `gt_full.npy`).
    pub particles: usize,
    /// Indices, among the simulated particles, of the rows of `gt.npy` (chosen by farthest
    /// point sampling at frame 0).
    pub tracked: Vec<usize>,
    /// One entry per frame of `gt.npy`.
    pub frames: Vec<FrameMeta>,
    /// Substeps the solver ran.
    pub substeps: u64,
    /// Simulated time, s.
    pub sim_seconds: f64,
    /// Wall-clock time of the simulation, s.
    pub wall_seconds: f64,
}

/// An episode held in memory.
#[derive(Clone, Debug)]
pub struct Episode {
    /// Metadata.
    pub meta: EpisodeMeta,
    /// Tracked particles per frame, (T, N, 3) row-major, m.
    pub gt: Vec<f32>,
    /// Finger poses per frame, (T, fingers, 7).
    pub tools: Vec<f32>,
    /// All particles at the end of each grip, (grips, particles, 3), m.
    pub gt_full: Vec<f32>,
}

impl Episode {
    /// Frames.
    pub fn frames(&self) -> usize {
        self.meta.frames.len()
    }

    /// Whether the episode has the simulator's particles (`gt.npy`); a recorded one has not.
    pub fn has_ground_truth(&self) -> bool {
        !self.meta.tracked.is_empty()
    }

    /// Tracked particles per frame.
    pub fn tracked(&self) -> usize {
        self.meta.tracked.len()
    }

    /// Fingers per frame.
    pub fn fingers(&self) -> usize {
        self.meta.frames.first().map_or(0, |f| f.tools.len())
    }

    /// Each grip's frames, `(first, last)` inclusive, in order: the runs of equal
    /// [`FrameMeta::grip`].
    pub fn grip_frames(&self) -> Vec<(usize, usize)> {
        let frames = &self.meta.frames;
        let mut out: Vec<(usize, usize)> = Vec::new();
        for (t, f) in frames.iter().enumerate() {
            match out.last_mut() {
                Some(run) if f.grip == frames[run.1].grip => run.1 = t,
                _ => out.push((t, t)),
            }
        }
        out
    }

    /// Each grip's first and last frame as a rollout sees it: from the state before the grip.
    /// That is its recorded start frame where it has one (the first grip), else the previous
    /// grip's last frame (a later grip's fingers travel unrecorded between the grips).
    pub fn grip_spans(&self) -> Vec<(usize, usize)> {
        self.grip_frames()
            .into_iter()
            .map(|(first, last)| {
                let before = first > 0 && self.meta.frames[first].phase != GripPhase::Start;
                (if before { first - 1 } else { first }, last)
            })
            .collect()
    }

    /// The tracked particles after grip `grip` withdrew and the material settled (its row of
    /// `gt_full.npy`): the state the closed loop observes before the next grip. `None` without
    /// simulated particles.
    pub fn settled(&self, grip: usize) -> Option<Vec<[f32; 3]>> {
        let n = self.meta.particles * 3;
        let row = self.gt_full.get(grip * n..(grip + 1) * n)?;
        if !self.has_ground_truth() {
            return None;
        }
        Some(
            self.meta
                .tracked
                .iter()
                .map(|&i| [row[3 * i], row[3 * i + 1], row[3 * i + 2]])
                .collect(),
        )
    }

    /// The tracked particles before the first grip's fingers came down (frame 0 is recorded
    /// once they are down, so a finger that lands on the object has already pushed it): the
    /// scene's object as the simulator builds it. `None` without simulated particles.
    pub fn initial(&self) -> Result<Option<Vec<[f32; 3]>>, DataError> {
        if !self.has_ground_truth() {
            return Ok(None);
        }
        let sim = robocraft_sim::Simulator::new(&self.meta.scene)?;
        let all = sim.mpm().positions();
        if all.len() != self.meta.particles {
            return Err(DataError::Config(format!(
                "the scene builds {} particles, but the episode simulated {}",
                all.len(),
                self.meta.particles
            )));
        }
        Ok(Some(self.meta.tracked.iter().map(|&i| all[i]).collect()))
    }

    /// The tracked particles of frame `t`.
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.tracked() * 3;
        &self.gt[t * n..(t + 1) * n]
    }

    /// Checks that the arrays agree with the metadata.
    pub fn validate(&self, dir: &Path) -> Result<(), DataError> {
        let bad = |reason: String| {
            Err(DataError::Inconsistent {
                dir: dir.to_path_buf(),
                reason,
            })
        };
        let (t, n, f) = (self.frames(), self.tracked(), self.fingers());
        if t == 0 {
            return bad("the episode has no frames".into());
        }
        if n == 0 && (self.meta.particles != 0 || self.meta.recording.is_none()) {
            return bad(
                "the episode tracks no particles but is not a recording (`recording` unset)".into(),
            );
        }
        if self.gt.len() != t * n * 3 {
            return bad(format!(
                "gt.npy holds {} values, {t} frames × {n} particles × 3 expected",
                self.gt.len()
            ));
        }
        if self.tools.len() != t * f * 7 {
            return bad(format!(
                "tools.npy holds {} values, {t} frames × {f} fingers × 7 expected",
                self.tools.len()
            ));
        }
        let k = self.meta.grips.len();
        if self.gt_full.len() != k * self.meta.particles * 3 {
            return bad(format!(
                "gt_full.npy holds {} values, {k} grips × {} particles × 3 expected",
                self.gt_full.len(),
                self.meta.particles
            ));
        }
        if let Some(&i) = self
            .meta
            .tracked
            .iter()
            .find(|&&i| i >= self.meta.particles)
        {
            return bad(format!(
                "tracked index {i} is not below the particle count {}",
                self.meta.particles
            ));
        }
        if self.meta.frames.iter().any(|fr| fr.tools.len() != f) {
            return bad("frames list different numbers of fingers".into());
        }
        if let Some(i) = self
            .gt
            .iter()
            .chain(&self.tools)
            .position(|v| !v.is_finite())
        {
            return bad(format!("value {i} of gt.npy/tools.npy is not finite"));
        }
        Ok(())
    }

    /// Writes the episode into `dir` (created if needed), `episode.json` last.
    pub fn write(&self, dir: &Path) -> Result<(), DataError> {
        self.validate(dir)?;
        std::fs::create_dir_all(dir).map_err(|e| DataError::File {
            path: dir.to_path_buf(),
            reason: format!("cannot create the episode folder: {e}"),
        })?;
        // Overwriting an episode: take its completion mark away before touching its arrays, so
        // a crash in between leaves it incomplete, not complete with mixed files.
        let meta_path = dir.join("episode.json");
        if meta_path.exists() {
            std::fs::remove_file(&meta_path).map_err(|e| DataError::File {
                path: meta_path.clone(),
                reason: format!("cannot replace the previous episode: {e}"),
            })?;
        }
        let (t, n, f) = (self.frames(), self.tracked(), self.fingers());
        write_npy(&dir.join("tools.npy"), &[t, f, 7], &self.tools)?;
        if self.has_ground_truth() {
            write_npy(&dir.join("gt.npy"), &[t, n, 3], &self.gt)?;
            write_npy(
                &dir.join("gt_full.npy"),
                &[self.meta.grips.len(), self.meta.particles, 3],
                &self.gt_full,
            )?;
        }
        let json = serde_json::to_string_pretty(&self.meta).expect("episode metadata serialises");
        write_atomic(&meta_path, json.as_bytes())?;
        Ok(())
    }

    /// Whether `dir` holds a complete episode (its `episode.json`, written last, exists).
    pub fn is_complete(dir: &Path) -> bool {
        dir.join("episode.json").is_file()
    }

    /// Reads and validates the episode in `dir`.
    pub fn read(dir: &Path) -> Result<Episode, DataError> {
        let meta_path = dir.join("episode.json");
        let file_err = |path: &Path, reason: String| DataError::File {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(&meta_path).map_err(|e| {
            file_err(
                &meta_path,
                if e.kind() == std::io::ErrorKind::NotFound {
                    "missing: the episode is incomplete or not an episode".into()
                } else {
                    e.to_string()
                },
            )
        })?;
        let meta: EpisodeMeta = serde_json::from_str(&text)
            .map_err(|e| file_err(&meta_path, format!("not episode metadata: {e}")))?;
        if meta.format != EPISODE_FORMAT {
            return Err(file_err(
                &meta_path,
                format!(
                    "format {} is not the supported {EPISODE_FORMAT}",
                    meta.format
                ),
            ));
        }
        let load = |name: &str, dims: usize| -> Result<(Vec<usize>, Vec<f32>), DataError> {
            let path = dir.join(name);
            let a = read_npy(&path)?;
            if a.shape.len() != dims {
                return Err(file_err(
                    &path,
                    format!("shape {:?} is not {dims}-dimensional", a.shape),
                ));
            }
            Ok((a.shape, a.data))
        };
        let (tools_shape, tools) = load("tools.npy", 3)?;
        // A recorded episode has no simulated particles.
        let ((gt_shape, gt), (_, gt_full)) = if meta.tracked.is_empty() {
            (
                (vec![meta.frames.len()], Vec::new()),
                (Vec::new(), Vec::new()),
            )
        } else {
            (load("gt.npy", 3)?, load("gt_full.npy", 3)?)
        };
        if gt_shape[0] != meta.frames.len() || tools_shape[0] != meta.frames.len() {
            return Err(DataError::Inconsistent {
                dir: dir.to_path_buf(),
                reason: format!(
                    "episode.json lists {} frames but gt.npy has {} and tools.npy {}",
                    meta.frames.len(),
                    gt_shape[0],
                    tools_shape[0]
                ),
            });
        }
        let ep = Episode {
            meta,
            gt,
            tools,
            gt_full,
        };
        ep.validate(dir)?;
        Ok(ep)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Episode {
        let frames = (0..3)
            .map(|i| FrameMeta {
                time: i as f64 * 0.004,
                grip: 0,
                phase: if i == 0 {
                    GripPhase::Start
                } else {
                    GripPhase::Close
                },
                tools: vec![[0.0, 0.0, 0.04, 1.0, 0.0, 0.0, 0.0]; 2],
            })
            .collect();
        let grip = Grip::new(0.0, 0.0, 0.002, 0.0, 0.02);
        Episode {
            meta: EpisodeMeta {
                format: EPISODE_FORMAT,
                scene: Scene::default(),
                seed: Some(7),
                episode: None,
                frame_sets: false,
                recording: None,
                grips: vec![grip],
                particles: 5,
                tracked: vec![0, 3],
                frames,
                substeps: 120,
                sim_seconds: 0.012,
                wall_seconds: 0.5,
            },
            gt: (0..18).map(|i| i as f32 * 1e-3).collect(),
            tools: (0..42).map(|i| i as f32).collect(),
            gt_full: (0..15).map(|i| i as f32 * 1e-3).collect(),
        }
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let ep = sample();
        ep.write(dir.path()).unwrap();
        assert!(Episode::is_complete(dir.path()));
        let back = Episode::read(dir.path()).unwrap();
        assert_eq!(back.meta, ep.meta);
        assert_eq!(back.gt, ep.gt);
        assert_eq!(back.tools, ep.tools);
        assert_eq!(back.gt_full, ep.gt_full);
    }

    #[test]
    fn partial_and_inconsistent_episodes_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let ep = sample();
        ep.write(dir.path()).unwrap();
        std::fs::remove_file(dir.path().join("episode.json")).unwrap();
        let msg = Episode::read(dir.path()).unwrap_err().to_string();
        assert!(
            msg.contains("episode.json") && msg.contains("incomplete"),
            "{msg}"
        );
        let mut short = sample();
        short.meta.frames.pop();
        assert!(
            short.write(dir.path()).is_err(),
            "an inconsistent episode is not written"
        );
        ep.write(dir.path()).unwrap();
        let json = serde_json::to_string(&short.meta).unwrap();
        std::fs::write(dir.path().join("episode.json"), json).unwrap();
        let msg = Episode::read(dir.path()).unwrap_err().to_string();
        assert!(msg.contains("lists 2 frames but gt.npy has 3"), "{msg}");
    }

    #[test]
    fn a_recorded_episode_has_no_simulated_particles_and_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let mut ep = sample();
        ep.meta.particles = 0;
        ep.meta.tracked.clear();
        ep.gt.clear();
        ep.gt_full.clear();
        // Without naming its recording, an episode without particles is refused.
        let msg = ep.write(dir.path()).unwrap_err().to_string();
        assert!(msg.contains("not a recording"), "{msg}");
        ep.meta.recording = Some("recording.mcap".into());
        ep.write(dir.path()).unwrap();
        assert!(!dir.path().join("gt.npy").exists());
        let back = Episode::read(dir.path()).unwrap();
        assert!(!back.has_ground_truth());
        assert_eq!(back.meta, ep.meta);
        assert_eq!(back.tools, ep.tools);
        assert!(back.gt.is_empty() && back.gt_full.is_empty());
        assert_eq!(back.grip_frames(), vec![(0, 2)]);
    }
}
