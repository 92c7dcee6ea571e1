//! Running grips in the simulator and recording the episode they make.

use std::time::Instant;

use robocraft_geom::ops::farthest_point_sampling;
use robocraft_sim::{Event, FrameInfo, Grip, Mpm, Scene, Simulator};

use crate::episode::{DataError, Episode, EpisodeMeta, FrameMeta, EPISODE_FORMAT};
use crate::policy::GripPolicy;

/// Particles tracked in `gt.npy`: the paper's 300.
pub const TRACKED: usize = robocraft_geom::PARTICLES;

/// What a recording reports to its caller while it runs.
pub enum RecordEvent<'a> {
    /// A recorded frame and the solver at that instant.
    Frame(&'a FrameInfo, &'a Mpm),
    /// A grip is over: fingers withdrawn, material settled.
    GripEnd {
        /// Which grip.
        grip: usize,
        /// The solver.
        mpm: &'a Mpm,
    },
}

/// The error a recording hook returns; it ends the recording as [`DataError::Hook`].
pub type HookError = Box<dyn std::error::Error + Send + Sync>;

/// Where an episode's grips come from.
#[derive(Clone, Copy, Debug)]
pub enum GripSource<'a> {
    /// These grips, validated against the scene before anything runs.
    Fixed(&'a [Grip]),
    /// `count` grips of a policy, each drawn from the state the previous one left, from the
    /// episode's own stream of `(seed, episode)`; `center` is the object's initial xy centre.
    Policy {
        /// The behaviour policy.
        policy: &'a GripPolicy,
        /// Grips in the episode.
        count: usize,
        /// The object's initial xy centre, m.
        center: [f32; 2],
    },
}

/// The grip to run as grip `i`, given the state the grips before it left.
type DrawGrip<'a> = Box<dyn FnMut(usize, &Mpm) -> Grip + 'a>;

/// How an episode is recorded.
#[derive(Clone, Debug)]
pub struct RecordSpec<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// The grips.
    pub grips: GripSource<'a>,
    /// The policy's seed, if a policy chose the grips (required for [`GripSource::Policy`]).
    pub seed: Option<u64>,
    /// The episode's index in its collection (required for [`GripSource::Policy`]).
    pub episode: Option<usize>,
    /// Particles to track in `gt.npy` (at most the simulated count).
    pub tracked: usize,
}

/// Runs the grips and records every frame: the tracked particles (chosen by farthest point
/// sampling at frame 0, then followed), the finger poses, and all particles after each grip.
/// `hook` sees each frame and grip end as it happens (rendering, pictures, progress).
pub fn record_episode(
    spec: &RecordSpec<'_>,
    hook: &mut dyn FnMut(RecordEvent<'_>) -> Result<(), HookError>,
) -> Result<Episode, DataError> {
    let scene = spec.scene;
    let (count, mut draw): (usize, DrawGrip<'_>) = match spec.grips {
        GripSource::Fixed(grips) => {
            for (i, g) in grips.iter().enumerate() {
                g.validate(i, scene)?;
            }
            (grips.len(), Box::new(move |i, _| grips[i]))
        }
        GripSource::Policy {
            policy,
            count,
            center,
        } => {
            policy.validate(scene)?;
            let (Some(seed), Some(episode)) = (spec.seed, spec.episode) else {
                return Err(DataError::Config(
                    "a policy's episode needs its seed and index".into(),
                ));
            };
            let mut rng = GripPolicy::episode_rng(seed, episode);
            (
                count,
                Box::new(move |_, mpm: &Mpm| {
                    policy.next_grip(&mut rng, center, &mpm.positions(), scene)
                }),
            )
        }
    };
    if count == 0 {
        return Err(DataError::Config("the grip list is empty".into()));
    }
    let mut sim = Simulator::new(scene)?;
    let n_all = sim.mpm().particles().len();
    let per_grip = scene.gripper.close_frames + scene.gripper.open_frames;
    let total = 1 + per_grip * count;
    let tracked_count = spec.tracked.min(n_all).max(1);
    let mut tracked: Vec<usize> = Vec::new();
    let mut gt: Vec<f32> = Vec::with_capacity(total * tracked_count * 3);
    let mut tools: Vec<f32> = Vec::with_capacity(total * 14);
    let mut gt_full: Vec<f32> = Vec::with_capacity(count * n_all * 3);
    let mut frames: Vec<FrameMeta> = Vec::with_capacity(total);
    let mut grips: Vec<Grip> = Vec::with_capacity(count);
    let failure: std::cell::RefCell<Option<DataError>> = Default::default();
    let start = Instant::now();
    let mut on_event = |event: Event<'_>| {
        let mut failure = failure.borrow_mut();
        if failure.is_some() {
            return;
        }
        match event {
            Event::Frame(info, mpm) => {
                let particles = mpm.particles();
                if tracked.is_empty() {
                    match farthest_point_sampling(&mpm.positions(), tracked_count, 0) {
                        Ok(idx) => tracked = idx,
                        Err(e) => {
                            *failure = Some(e.into());
                            return;
                        }
                    }
                }
                for &i in &tracked {
                    gt.extend_from_slice(&particles[i].x);
                }
                let poses: Vec<[f32; 7]> = info.fingers.iter().map(|p| p.to_array7()).collect();
                for p in &poses {
                    tools.extend_from_slice(p);
                }
                frames.push(FrameMeta {
                    time: info.time,
                    grip: info.grip,
                    phase: info.phase,
                    tools: poses,
                });
                if let Err(e) = hook(RecordEvent::Frame(&info, mpm)) {
                    *failure = Some(DataError::Hook(e));
                }
            }
            Event::GripEnd { grip, mpm } => {
                for p in &mpm.positions() {
                    gt_full.extend_from_slice(p);
                }
                if let Err(e) = hook(RecordEvent::GripEnd { grip, mpm }) {
                    *failure = Some(DataError::Hook(e));
                }
            }
        }
    };
    for i in 0..count {
        let grip = draw(i, sim.mpm());
        sim.run_grip(&grip, &mut on_event)?;
        grips.push(grip);
        if failure.borrow().is_some() {
            break;
        }
    }
    if let Some(e) = failure.into_inner() {
        return Err(e);
    }
    let meta = EpisodeMeta {
        format: EPISODE_FORMAT,
        scene: scene.clone(),
        seed: spec.seed,
        episode: spec.episode,
        frame_sets: false,
        recording: None,
        grips,
        particles: n_all,
        tracked,
        frames,
        substeps: sim.mpm().substeps(),
        sim_seconds: sim.time(),
        wall_seconds: start.elapsed().as_secs_f64(),
    };
    Ok(Episode {
        meta,
        gt,
        tools,
        gt_full,
    })
}
