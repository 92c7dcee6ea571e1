//! Settings of the graph, the network and training, and the model folder's `config.json`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DynamicsError, Result};

/// The graph and the network (DPI-Net as RoboCraft uses it). `Default` is the paper's network at
/// our scale (6.7 mm particle spacing at 300 particles).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnnConfig {
    /// Object particles per state (the paper: 300).
    pub particles: usize,
    /// Steps of tool motion the model sees (the paper: 4), the step being predicted included.
    pub n_his: usize,
    /// Width of every hidden layer (the paper: 150).
    pub hidden: usize,
    /// Message-passing steps (the paper: 2).
    pub pstep: usize,
    /// Layers of the relation encoder, each `relation_width` wide with a ReLU, before the
    /// propagator's relation-code term (the paper: 3). It runs once per relation, about 13 a
    /// particle, so it is most of a step's arithmetic: one layer costs about a third of three.
    #[serde(default = "three")]
    pub relation_layers: usize,
    /// Width of the relation encoder's layers (`None`: `hidden`, the paper's). The encoder sees
    /// only a relation's kind and offset, four numbers, and runs once per relation, so a narrow
    /// one takes a large share of a step's arithmetic away.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relation_width: Option<usize>,
    /// Object–object relations link particles closer than this, m. 12 mm (1.8 spacings) gives
    /// 12.2 neighbours a particle in the collected data of the 6 × 6 × 2.5 cm block (fewer at
    /// its faces, about 17 inside).
    pub neighbor_radius: f32,
    /// Tool→object relations link a tool particle to object particles closer than this, m
    /// (1.4 tool relations an object particle on average over the collected frames).
    pub tool_radius: f32,
    /// Largest predicted displacement of a particle in one step, m, per axis.
    pub motion_bound: f32,
    /// Recorded frames one model step spans (the reference's `time_step`; 1: every frame).
    /// Longer steps carry more motion per step against the resampling noise of perceived
    /// particles, and a grip takes fewer steps to roll out. It must divide a grip's frames.
    #[serde(default = "one")]
    pub time_step: usize,
    /// Feed the object particles' own past displacements to the model. Off, as in the reference
    /// code, which zeroes them so that only the tools carry velocity.
    pub object_history: bool,
    /// Predict zero motion for a graph with no tool→object relation (the reference's gate).
    pub gate_without_contact: bool,
    /// Add a rigid-motion head (rotation and translation of the whole object), for objects that
    /// slide or tip. Off for the fixed block.
    pub rigid_head: bool,
    /// Tool particles per finger: rings of points around the finger's lower part.
    pub tool_rings: usize,
    /// Points on each ring.
    pub ring_points: usize,
    /// Height between rings, m, from the fingertip up.
    pub ring_spacing: f32,
    /// Predict in each grip's own frame: every state and tool particle turned about the
    /// vertical through the grip's centre so that the fingers close along x, the prediction
    /// turned back. The network is then the same for every orientation of a grip (the gripper
    /// and the table are symmetric about the vertical), instead of learning each one. Off in
    /// the paper.
    #[serde(default)]
    pub grip_frame: bool,
    /// Views of the scene a prediction averages: the network runs on the scene turned about
    /// the vertical by each multiple of a full turn over `view_turns`, each prediction is
    /// turned back, and their mean is the model's. The physics has the symmetry and the
    /// network only learns it approximately, so the views err differently and their mean errs
    /// less; each costs a rollout. 1: the network alone, the paper's. The network sees only
    /// offsets between particles and heights, so the turns may be about any vertical; they are
    /// about the world's.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub view_turns: usize,
    /// With each of the `view_turns` also its mirror image (x → −x before the turn), which the
    /// physics allows too (the fingers are alike): twice the views.
    #[serde(default, skip_serializing_if = "is_false")]
    pub view_mirror: bool,
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn one() -> usize {
    1
}

fn three() -> usize {
    3
}

impl Default for GnnConfig {
    fn default() -> Self {
        GnnConfig {
            particles: robocraft_geom::PARTICLES,
            n_his: 4,
            hidden: 150,
            pstep: 2,
            relation_layers: 3,
            relation_width: None,
            neighbor_radius: 0.012,
            tool_radius: 0.012,
            motion_bound: 0.005,
            time_step: 1,
            object_history: false,
            gate_without_contact: true,
            rigid_head: false,
            tool_rings: 5,
            ring_points: 8,
            ring_spacing: 0.006,
            grip_frame: false,
            view_turns: 1,
            view_mirror: false,
        }
    }
}

impl GnnConfig {
    /// Node input width: object and tool flags, floor proximity, `n_his` displacements.
    pub fn node_inputs(&self) -> usize {
        3 + 3 * self.n_his
    }

    /// Relation input width: kind flags (object–object, tool→object), the offset from sender to
    /// receiver over the radius, and its length.
    pub fn edge_inputs(&self) -> usize {
        6
    }

    /// Width of the relation encoder's layers.
    pub fn relation_hidden(&self) -> usize {
        self.relation_width.unwrap_or(self.hidden)
    }

    /// Tool particles per finger (rings plus the tip's centre).
    pub fn tool_points_per_finger(&self) -> usize {
        self.tool_rings * self.ring_points + 1
    }

    /// How many views a prediction averages: the length of [`GnnConfig::views`], without
    /// building them.
    pub fn view_count(&self) -> usize {
        self.view_turns.max(1) * (1 + usize::from(self.view_mirror))
    }

    /// The views a prediction averages ([`GnnConfig::view_turns`], [`GnnConfig::view_mirror`]),
    /// as maps of (x, y) `[[a, b], [c, d]]` (row-major), the network's own view first.
    pub fn views(&self) -> Vec<[f32; 4]> {
        let turns = self.view_turns.max(1);
        let mut views = Vec::with_capacity(self.view_count());
        for k in 0..turns {
            let (sin, cos) = match k {
                0 => (0.0, 1.0),
                _ => (std::f64::consts::TAU * k as f64 / turns as f64).sin_cos(),
            };
            let (c, s) = (cos as f32, sin as f32);
            views.push([c, -s, s, c]);
            if self.view_mirror {
                views.push([-c, -s, -s, c]);
            }
        }
        views
    }

    /// Checks the values are usable.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(DynamicsError::Config(format!("GnnConfig: {what}")));
        if self.particles == 0
            || self.n_his == 0
            || self.hidden == 0
            || self.pstep == 0
            || self.relation_layers == 0
            || self.relation_width == Some(0)
            || self.time_step == 0
            || self.view_turns == 0
        {
            return bad(
                "particles, n_his, hidden, pstep, relation_layers, relation_width, time_step and \
                 view_turns must be positive",
            );
        }
        if self.rigid_head && self.view_count() > 1 {
            return bad(
                "view_turns above 1 and view_mirror are the host path's, which a rigid head \
                 does not run on",
            );
        }
        for (name, v) in [
            ("neighbor_radius", self.neighbor_radius),
            ("tool_radius", self.tool_radius),
            ("motion_bound", self.motion_bound),
            ("ring_spacing", self.ring_spacing),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(&format!(
                    "{name} must be a positive number of metres, not {v}"
                ));
            }
        }
        if self.tool_rings == 0 || self.ring_points == 0 {
            return bad("tool_rings and ring_points must be positive");
        }
        Ok(())
    }
}

/// The training loss over a rollout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossKind {
    /// Chamfer distance.
    Cd,
    /// Earth Mover's distance (exact assignment).
    Emd,
    /// 0.9·EMD + 0.1·CD, the paper's default.
    Mixed,
    /// Hausdorff distance.
    Hd,
    /// Mean distance of each particle to the same particle observed: uses the correspondence
    /// that only the simulator's tracked particles (`--on gt`) have.
    Tracked,
}

impl LossKind {
    /// Weights of (EMD, CD, HD, tracked).
    pub fn weights(self) -> (f32, f32, f32, f32) {
        match self {
            LossKind::Cd => (0.0, 1.0, 0.0, 0.0),
            LossKind::Emd => (1.0, 0.0, 0.0, 0.0),
            LossKind::Mixed => (0.9, 0.1, 0.0, 0.0),
            LossKind::Hd => (0.0, 0.0, 1.0, 0.0),
            LossKind::Tracked => (0.0, 0.0, 0.0, 1.0),
        }
    }

    /// Whether the loss pairs each prediction with the same particle observed.
    pub fn needs_correspondence(self) -> bool {
        self.weights().3 > 0.0
    }

    /// Parses `cd`, `emd`, `mixed`, `hd` or `tracked`.
    pub fn parse(s: &str) -> Option<LossKind> {
        match s {
            "cd" | "chamfer" => Some(LossKind::Cd),
            "emd" => Some(LossKind::Emd),
            "mixed" => Some(LossKind::Mixed),
            "hd" | "hausdorff" => Some(LossKind::Hd),
            "tracked" => Some(LossKind::Tracked),
            _ => None,
        }
    }
}

/// Which particles an episode's frames are read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// `gt.npy`: the simulator's particles.
    Gt,
    /// `perceived.npy`: perception's particles (the paper's setting).
    Perceived,
}

impl Source {
    /// The file name in an episode folder.
    pub fn file(self) -> &'static str {
        match self {
            Source::Gt => "gt.npy",
            Source::Perceived => "perceived.npy",
        }
    }
}

/// Training settings. `Default` is the paper's (RoboCraft `train.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Loss summed over the predicted steps.
    pub loss: LossKind,
    /// Particles trained on.
    pub source: Source,
    /// Epochs.
    pub epochs: usize,
    /// Samples per gradient step (the paper: 4).
    pub batch: usize,
    /// Adam's learning rate at the start (the paper: 1e-4).
    pub lr: f64,
    /// Factor on the learning rate when the validation loss stops improving (the paper: 0.8).
    pub plateau_factor: f64,
    /// Epochs without improvement before the factor applies (the paper: 3).
    pub plateau_patience: usize,
    /// Steps predicted autoregressively per sample, graph rebuilt from predictions (the paper's
    /// sequence length 6 with `n_his` 4: 2).
    pub seq_len: usize,
    /// Gaussian noise on the input positions, as a fraction of the per-step displacement's
    /// standard deviation (the paper: 0.05).
    pub noise: f64,
    /// Fraction of episodes held out for validation.
    pub valid_fraction: f64,
    /// Fraction of episodes held out for testing.
    pub test_fraction: f64,
    /// Largest number of training samples an epoch draws (0: all), for quick runs.
    pub max_samples_per_epoch: usize,
    /// Seed of the initial weights, the split, the sample order and the noise.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            loss: LossKind::Mixed,
            source: Source::Perceived,
            epochs: 20,
            batch: 4,
            lr: 1e-4,
            plateau_factor: 0.8,
            plateau_patience: 3,
            seq_len: 2,
            noise: 0.05,
            valid_fraction: 0.1,
            test_fraction: 0.1,
            max_samples_per_epoch: 0,
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// Checks the values are usable.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(DynamicsError::Config(format!("TrainConfig: {what}")));
        if self.batch == 0 || self.seq_len == 0 {
            return bad("batch and seq_len must be positive");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr must be positive");
        }
        if !(self.plateau_factor > 0.0 && self.plateau_factor <= 1.0) {
            return bad("plateau_factor must be in (0, 1]");
        }
        if !(self.noise >= 0.0 && self.noise.is_finite()) {
            return bad("noise must be non-negative");
        }
        if !(0.0..1.0).contains(&(self.valid_fraction + self.test_fraction)) {
            return bad("valid_fraction + test_fraction must be in [0, 1)");
        }
        if self.loss.needs_correspondence() && self.source != Source::Gt {
            return bad(
                "the tracked loss pairs each particle with itself, which only the simulator's \
                 particles (source gt) allow; perceived particles have no correspondence",
            );
        }
        Ok(())
    }
}

/// Standardisation of the model's displacement inputs and outputs, m per step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Mean per-step displacement of object particles within a grip, per axis.
    pub displacement_mean: [f32; 3],
    /// Its standard deviation, per axis.
    pub displacement_std: [f32; 3],
    /// Standard deviation of the tool particles' per-step displacement, per axis.
    pub tool_displacement_std: [f32; 3],
}

impl Default for Normalization {
    /// Unit scale: the statistics of a finger closing at 1 mm per frame.
    fn default() -> Self {
        Normalization {
            displacement_mean: [0.0; 3],
            displacement_std: [3e-4; 3],
            tool_displacement_std: [7e-4; 3],
        }
    }
}

/// Where a model's training data came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The data roots trained on.
    pub data: Vec<String>,
    /// Episode names of each split.
    pub train: Vec<String>,
    /// Validation episodes.
    pub valid: Vec<String>,
    /// Test episodes.
    pub test: Vec<String>,
    /// `robocraft` version that trained the model.
    pub version: String,
    /// The model folder whose weights and normalisation training started from (`train
    /// --init`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<String>,
    /// The collection settings of each data root that has a `collect.json`: the behaviour
    /// policy the grips came from (which the planner's action space should stay within), the
    /// seed, the episode count and the grips per episode.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub collections: Vec<CollectionRecord>,
    /// The command that trained the model, as typed (`robocraft train …`), where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// The initial model's own provenance (`train --init`), so that a chain of fine-tunes
    /// records how every stage was trained.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_provenance: Option<Box<Provenance>>,
}

/// How one data root was collected (from its `collect.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectionRecord {
    /// The data root.
    pub root: String,
    /// The behaviour policy.
    pub policy: robocraft_data::GripPolicy,
    /// Episodes in the collection.
    pub episodes: usize,
    /// Its seed.
    pub seed: u64,
    /// Grips per episode.
    pub grips_per_episode: usize,
}

/// `config.json` of a model folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Layout version of the folder ([`MODEL_FORMAT`]).
    pub format: u32,
    /// The network.
    pub gnn: GnnConfig,
    /// Input and output scales.
    pub normalization: Normalization,
    /// How it was trained.
    pub train: TrainConfig,
    /// The fingers the tool particles are placed on (the training data's scene).
    pub fingers: [robocraft_sim::FingerSpec; 2],
    /// What it was trained on.
    pub provenance: Provenance,
}

/// Version of the model folder's layout.
pub const MODEL_FORMAT: u32 = 1;

impl ModelConfig {
    /// Reads and checks `config.json`.
    pub fn read(path: &Path) -> Result<ModelConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| DynamicsError::File {
            path: path.to_path_buf(),
            reason: format!("cannot read: {e}"),
        })?;
        let config: ModelConfig = serde_json::from_str(&text).map_err(|e| DynamicsError::File {
            path: path.to_path_buf(),
            reason: format!("not a model config: {e}"),
        })?;
        if config.format != MODEL_FORMAT {
            return Err(DynamicsError::File {
                path: path.to_path_buf(),
                reason: format!(
                    "model format {} but this build reads {MODEL_FORMAT}",
                    config.format
                ),
            });
        }
        config
            .gnn
            .validate()
            .and_then(|_| config.train.validate())
            .map_err(|e| DynamicsError::File {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?;
        Ok(config)
    }

    /// Writes `config.json` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("config serialises");
        robocraft_geom::io::write_atomic(path, text.as_bytes())?;
        Ok(())
    }
}
