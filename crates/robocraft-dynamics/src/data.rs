//! Training samples from recorded episodes: an object's recent states, the tool particles over
//! the steps to predict, and the observed states those steps should reach.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use robocraft_data::{Dataset, Episode};
use robocraft_geom::io::read_npy;
use robocraft_sim::{FingerSpec, GripperTrajectory};

use crate::config::{GnnConfig, Normalization, Source};
use crate::error::{DynamicsError, Result};
use crate::frame::GripFrame;
use crate::tools::ToolPoints;

/// Where a row of [`EpisodeArrays`] takes its particles from.
enum Row {
    /// A recorded frame.
    Frame(usize),
    /// A state the recording holds elsewhere (the object before the first grip, a grip's
    /// settled end), simulator particles only.
    State(Vec<[f32; 3]>),
}

/// One episode's particles and tool particles, per frame, each grip's 41 frames as the planner
/// rolls it out: from the state before it (the fingers at the grip's start) to the state after
/// it. With the simulator's particles those are the object before the first grip and each
/// grip's settled end; with perceived ones, the recorded frames around the grip.
#[derive(Clone, Debug)]
pub struct EpisodeArrays {
    /// Episode folder name.
    pub name: String,
    /// Object particles, `frames × N` points, m.
    pub object: Vec<[f32; 3]>,
    /// Tool particles, `frames × M` points, m.
    pub tool: Vec<[f32; 3]>,
    /// First frame of the grip each frame belongs to.
    pub grip_start: Vec<usize>,
    /// Last frame of the grip each frame belongs to.
    pub grip_end: Vec<usize>,
    /// Object particles per frame.
    pub n: usize,
    /// Tool particles per frame.
    pub m: usize,
    /// The simulator's tracked particles (`gt.npy`, same layout as `object`), when the episode
    /// has them: the one source with particle correspondence between frames, so the one that
    /// gives displacement statistics.
    pub tracked: Option<Vec<[f32; 3]>>,
}

impl EpisodeArrays {
    /// Frames, each grip's start included.
    pub fn frames(&self) -> usize {
        self.grip_start.len()
    }

    /// Object particles of frame `t`.
    pub fn object_at(&self, t: usize) -> &[[f32; 3]] {
        &self.object[t * self.n..(t + 1) * self.n]
    }

    /// Tool particles of frame `t`.
    pub fn tool_at(&self, t: usize) -> &[[f32; 3]] {
        &self.tool[t * self.m..(t + 1) * self.m]
    }

    /// Turns every grip's rows into that grip's frame ([`GripFrame`], taken at the grip's first
    /// row). The losses (CD, EMD, HD, the tracked error) do not change under the turn; a
    /// grip-frame model trains on turned rows so that its displacement statistics are the
    /// grip frame's (the fingers close along x).
    pub fn turn_into_grip_frames(&mut self, per_finger: usize) {
        let rows = self.frames();
        let mut t = 0;
        while t < rows {
            let (begin, end) = (self.grip_start[t], self.grip_end[t]);
            if let Some(frame) = GripFrame::of_tool(self.tool_at(begin), per_finger) {
                let turn = |pts: &mut [[f32; 3]], width: usize| {
                    for p in &mut pts[begin * width..(end + 1) * width] {
                        *p = frame.to_grip(*p);
                    }
                };
                turn(&mut self.object, self.n);
                turn(&mut self.tool, self.m);
                if let Some(tracked) = &mut self.tracked {
                    turn(tracked, self.n);
                }
            }
            t = end + 1;
        }
    }

    /// Reads the particles from `source` in `dir` and places `tools` on the recorded poses.
    pub fn from_episode(
        episode: &Episode,
        dir: &Path,
        source: Source,
        tools: &ToolPoints,
    ) -> Result<EpisodeArrays> {
        let frames = episode.frames();
        let (object, n) = match source {
            Source::Gt if !episode.has_ground_truth() => {
                return Err(DynamicsError::File {
                    path: dir.to_path_buf(),
                    reason: "a recorded episode has no simulated particles (gt.npy): use --on \
                             perceived"
                        .into(),
                })
            }
            Source::Gt => (episode.gt.clone(), episode.tracked()),
            Source::Perceived => {
                let path = dir.join(source.file());
                if !path.exists() {
                    return Err(DynamicsError::File {
                        path,
                        reason: "missing: run `robocraft perceive --data` on this data first, or \
                                 train with --on gt"
                            .into(),
                    });
                }
                let a = read_npy(&path)?;
                if a.shape.len() != 3 || a.shape[0] != frames || a.shape[2] != 3 {
                    return Err(DynamicsError::File {
                        path,
                        reason: format!("shape {:?}, expected ({frames}, N, 3)", a.shape),
                    });
                }
                let n = a.shape[1];
                (a.data, n)
            }
        };
        if let Some(bad) = object.iter().position(|v| !v.is_finite()) {
            return Err(DynamicsError::File {
                path: dir.join(source.file()),
                reason: format!("non-finite coordinate at value {bad}"),
            });
        }
        let points = |v: &[f32]| -> Vec<[f32; 3]> {
            v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        };
        let object = points(&object);
        let tracked =
            (!episode.gt.is_empty() && episode.tracked() == n).then(|| points(&episode.gt));
        // Each grip as the planner rolls it out: from the state the closed loop observes before
        // it, the fingers at the grip's start, to the state it observes after it. With the
        // simulator's particles that is the scene's object before the first grip's fingers
        // came down, and after each grip its settled state (`gt_full.npy`, once the fingers
        // withdrew); both differ from the recorded frames wherever a finger landed on the
        // object or pulled at it leaving. A grip after the first records no start frame (the
        // fingers travel unrecorded between grips): it gets one.
        let meta = &episode.meta;
        let gt = source == Source::Gt;
        let initial = if gt {
            episode.initial().map_err(|e| DynamicsError::File {
                path: dir.to_path_buf(),
                reason: format!("the object before the first grip: {e}"),
            })?
        } else {
            None
        };
        // (object frame or given state, finger poses) per row.
        let mut rows: Vec<(Row, Vec<[f32; 3]>)> = Vec::with_capacity(frames + meta.grips.len());
        let mut grip_start = Vec::with_capacity(frames + meta.grips.len());
        let mut grip_end = Vec::with_capacity(frames + meta.grips.len());
        let runs = episode.grip_frames();
        for (k, (&(first, last), &(before, _))) in
            runs.iter().zip(&episode.grip_spans()).enumerate()
        {
            let begin = rows.len();
            let frame = &meta.frames[first];
            let mut next = first;
            if before == first {
                // The grip's start is recorded.
                let state = initial.clone().filter(|_| first == 0);
                rows.push((
                    state.map_or(Row::Frame(first), Row::State),
                    tools.place(&frame.tools)?,
                ));
                next = first + 1;
            } else if let Some(grip) = meta.grips.get(frame.grip) {
                let settled = if gt && k > 0 {
                    episode.settled(k - 1)
                } else {
                    None
                };
                let start = GripperTrajectory::new(grip, &meta.scene)
                    .poses_at(0.0)
                    .map(|p| p.to_array7());
                rows.push((
                    settled.map_or(Row::Frame(before), Row::State),
                    tools.place(&start)?,
                ));
            }
            for t in next..=last {
                let after = if gt && t == last {
                    episode.settled(k)
                } else {
                    None
                };
                rows.push((
                    after.map_or(Row::Frame(t), Row::State),
                    tools.place(&meta.frames[t].tools)?,
                ));
            }
            grip_start.resize(rows.len(), begin);
            grip_end.resize(rows.len(), rows.len() - 1);
        }
        let pick = |all: &[[f32; 3]]| -> Vec<[f32; 3]> {
            let mut out = Vec::with_capacity(rows.len() * n);
            for (row, _) in &rows {
                match row {
                    Row::Frame(t) => out.extend_from_slice(&all[t * n..(t + 1) * n]),
                    Row::State(state) => out.extend_from_slice(state),
                }
            }
            out
        };
        Ok(EpisodeArrays {
            name: dir
                .file_name()
                .map_or_else(|| dir.display().to_string(), |s| s.to_string_lossy().into()),
            object: pick(&object),
            tracked: tracked.as_deref().map(pick),
            tool: rows
                .iter()
                .flat_map(|(_, tool)| tool.iter().copied())
                .collect(),
            grip_start,
            grip_end,
            n,
            m: tools.len(),
        })
    }
}

/// Episodes loaded for training or evaluation, with the tool particles they were placed with.
#[derive(Clone, Debug)]
pub struct DynamicsData {
    /// The episodes.
    pub episodes: Vec<EpisodeArrays>,
    /// The fingers of the episodes' scene.
    pub fingers: [FingerSpec; 2],
    /// Object particle spacing `(V/N)^(1/3)` of the scene's object, m.
    pub spacing: f64,
    /// Episode folders, in the order of `episodes`.
    pub dirs: Vec<PathBuf>,
}

impl DynamicsData {
    /// Reads every complete episode under each of `roots`. All episodes must share one scene's
    /// fingers and particle count.
    pub fn open(roots: &[PathBuf], source: Source, config: &GnnConfig) -> Result<DynamicsData> {
        let mut episodes = Vec::new();
        let mut dirs = Vec::new();
        let mut fingers: Option<[FingerSpec; 2]> = None;
        let mut spacing = None;
        for root in roots {
            let dataset = Dataset::open(root)?;
            for (ep, dir) in dataset.episodes.iter().zip(&dataset.dirs) {
                let f = &ep.meta.scene.fingers;
                match &fingers {
                    None => fingers = Some(f.clone()),
                    Some(first) if first != f => {
                        return Err(DynamicsError::Data(format!(
                            "{}: its fingers differ from the first episode's; one model learns \
                             one gripper",
                            dir.display()
                        )))
                    }
                    _ => {}
                }
                let tools = ToolPoints::new(config, f);
                let arrays = EpisodeArrays::from_episode(ep, dir, source, &tools)?;
                if arrays.n != config.particles {
                    return Err(DynamicsError::Data(format!(
                        "{}: {} particles a frame, but the model has {}",
                        dir.join(source.file()).display(),
                        arrays.n,
                        config.particles
                    )));
                }
                if spacing.is_none() {
                    let s =
                        robocraft_sim::objects::particle_spacing(&ep.meta.scene.object, arrays.n)
                            .map_err(|e| DynamicsError::Data(format!("{}: {e}", dir.display())))?;
                    spacing = Some(s);
                }
                episodes.push(arrays);
                dirs.push(dir.clone());
            }
        }
        Ok(DynamicsData {
            episodes,
            fingers: fingers.expect("Dataset::open finds at least one episode"),
            spacing: spacing.expect("set with the first episode"),
            dirs,
        })
    }

    /// Episode names, in order.
    pub fn names(&self) -> Vec<String> {
        self.episodes.iter().map(|e| e.name.clone()).collect()
    }

    /// Displacement statistics over one model step (`time_step` frames) within a grip of the
    /// given episodes.
    ///
    /// Object displacements need the same particle in both frames, which only the simulator's
    /// tracked particles give: perceived particles are sampled afresh every frame, and their
    /// index-wise differences are a spacing wide. Without tracked particles (a real recording)
    /// the object's scale is taken from the tool's, which drives the motion.
    pub fn normalization(&self, episodes: &[usize], time_step: usize) -> Result<Normalization> {
        let k = time_step.max(1);
        let mut obj = Moments::default();
        let mut tool = Moments::default();
        for &i in episodes {
            let ep = &self.episodes[i];
            for t in 0..ep.frames().saturating_sub(k) {
                if t + k > ep.grip_end[t] {
                    continue;
                }
                if let Some(tracked) = &ep.tracked {
                    let (a, b) = (
                        &tracked[t * ep.n..(t + 1) * ep.n],
                        &tracked[(t + k) * ep.n..(t + k + 1) * ep.n],
                    );
                    for (p, q) in a.iter().zip(b) {
                        obj.add(p, q);
                    }
                }
                for (a, b) in ep.tool_at(t).iter().zip(ep.tool_at(t + k)) {
                    tool.add(a, b);
                }
            }
        }
        if tool.count == 0 {
            return Err(DynamicsError::Data(
                "no two consecutive frames of one grip to take statistics from".into(),
            ));
        }
        let (_, mut tool_std) = tool.finish();
        // An axis the tool never moves along (z, for upright grips) gets a tenth of the largest
        // scale, so sensor jitter along it stays small after normalising.
        let largest = tool_std.iter().copied().fold(0.0f32, f32::max);
        for s in &mut tool_std {
            *s = s.max(0.1 * largest);
        }
        let (mean, std) = if obj.count > 0 {
            obj.finish()
        } else {
            let s = tool_std.iter().copied().fold(0.0f32, f32::max);
            ([0.0; 3], [s; 3])
        };
        Ok(Normalization {
            displacement_mean: mean,
            displacement_std: std,
            tool_displacement_std: tool_std,
        })
    }

    /// Every `(episode, frame)` whose next `steps` model steps of `time_step` frames are in
    /// the same grip.
    pub fn samples(
        &self,
        episodes: &[usize],
        steps: usize,
        time_step: usize,
    ) -> Vec<(usize, usize)> {
        let span = steps * time_step.max(1);
        let mut out = Vec::new();
        for &e in episodes {
            let ep = &self.episodes[e];
            for t in 0..ep.frames() {
                if t + span <= ep.grip_end[t] {
                    out.push((e, t));
                }
            }
        }
        out
    }

    /// The tensors of a batch of samples: the object's last `n_his` states `[B, n_his, N, 3]`,
    /// the tool particles `[B, n_his + steps, M, 3]` and the observed states `[B, steps, N, 3]`,
    /// states `time_step` frames apart. Frames before a grip's start repeat its first frame.
    /// `noise` (m, per axis) perturbs the input states, drawn from `rng`.
    #[allow(clippy::too_many_arguments)]
    pub fn batch(
        &self,
        samples: &[(usize, usize)],
        n_his: usize,
        steps: usize,
        time_step: usize,
        noise: Option<([f32; 3], &mut rand_chacha::ChaCha8Rng)>,
        device: &Device,
    ) -> (Tensor<4>, Tensor<4>, Tensor<4>) {
        let b = samples.len();
        let stride = time_step.max(1);
        let (n, m) = (self.episodes[0].n, self.episodes[0].m);
        let mut past: Vec<f32> = Vec::with_capacity(b * n_his * n * 3);
        let mut tool: Vec<f32> = Vec::with_capacity(b * (n_his + steps) * m * 3);
        let mut target: Vec<f32> = Vec::with_capacity(b * steps * n * 3);
        for &(e, t) in samples {
            let ep = &self.episodes[e];
            let frame = |k: isize| -> usize {
                (t as isize + k * stride as isize).max(ep.grip_start[t] as isize) as usize
            };
            for j in 0..n_his {
                past.extend(
                    ep.object_at(frame(j as isize + 1 - n_his as isize))
                        .iter()
                        .flatten(),
                );
            }
            for j in 0..n_his + steps {
                tool.extend(
                    ep.tool_at(frame(j as isize + 1 - n_his as isize))
                        .iter()
                        .flatten(),
                );
            }
            for k in 1..=steps {
                target.extend(ep.object_at(t + k * stride).iter().flatten());
            }
        }
        if let Some((sigma, rng)) = noise {
            for (i, v) in past.iter_mut().enumerate() {
                *v += sigma[i % 3] * sample_normal(rng);
            }
        }
        (
            Tensor::<1>::from_floats(past.as_slice(), device).reshape([b, n_his, n, 3]),
            Tensor::<1>::from_floats(tool.as_slice(), device).reshape([b, n_his + steps, m, 3]),
            Tensor::<1>::from_floats(target.as_slice(), device).reshape([b, steps, n, 3]),
        )
    }
}

/// A standard normal sample by Box–Muller, so the noise depends only on the seeded stream.
fn sample_normal(rng: &mut impl rand::Rng) -> f32 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[derive(Default)]
struct Moments {
    count: u64,
    sum: [f64; 3],
    sum2: [f64; 3],
}

impl Moments {
    fn add(&mut self, a: &[f32; 3], b: &[f32; 3]) {
        self.count += 1;
        for k in 0..3 {
            let d = (b[k] - a[k]) as f64;
            self.sum[k] += d;
            self.sum2[k] += d * d;
        }
    }

    fn finish(&self) -> ([f32; 3], [f32; 3]) {
        let n = self.count.max(1) as f64;
        let mean = self.sum.map(|s| s / n);
        let mut std = [0.0f32; 3];
        for k in 0..3 {
            // A floor keeps a motionless axis from dividing by zero.
            std[k] = ((self.sum2[k] / n - mean[k] * mean[k]).max(0.0).sqrt() as f32).max(1e-6);
        }
        (mean.map(|m| m as f32), std)
    }
}
