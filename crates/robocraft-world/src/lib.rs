//! The simulated world the planner acts in: the MPM simulation of the scene's object, observed
//! through the four synthetic RGBD cameras and the perception pipeline, or through the
//! simulator's own particles. It is the planner's [`Environment`] in simulation; a real rig is
//! another implementation of that trait.
#![warn(missing_docs)]

pub mod reachable;

use robocraft_geom::ops::farthest_point_sampling;
use robocraft_perception::{Method, Perceiver, PerceptionParams};
use robocraft_planner::{Environment, PlannerError};
use robocraft_render::{default_rig, RenderParams, Renderer, RigParams, SceneState};
use robocraft_rgbd::FrameSet;
use robocraft_sim::{Grip, Scene, Simulator};
use serde::{Deserialize, Serialize};

/// What can go wrong in the simulated world.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The simulator refused a grip or failed.
    #[error(transparent)]
    Sim(#[from] robocraft_sim::SimError),
    /// Rendering the observation failed.
    #[error(transparent)]
    Render(#[from] robocraft_render::RenderError),
    /// Perceiving the observation failed.
    #[error(transparent)]
    Perception(#[from] robocraft_perception::PerceptionError),
    /// Sampling the particles failed.
    #[error(transparent)]
    Geom(#[from] robocraft_geom::GeomError),
    /// The observation is not what the loop needs.
    #[error("{0}")]
    Observation(String),
    /// A committed grip sequence does not parse.
    #[error("{0}")]
    Sequence(String),
}

/// Result with [`WorldError`].
pub type Result<T, E = WorldError> = std::result::Result<T, E>;

/// How the controller sees the object between grips.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Observe {
    /// Render the four cameras and run the perception pipeline (the real rig's path).
    Perception,
    /// The simulator's particles, sampled down by farthest point sampling.
    Gt,
}

/// The simulated world the plans are executed in: the MPM simulation, and the cameras and
/// perception that observe it.
pub struct World {
    sim: Simulator,
    observe: Observe,
    renderer: Option<Renderer>,
    perceiver: Perceiver,
    seed: u64,
    grips: usize,
    particles: usize,
}

impl World {
    /// The scene's object at rest, observed as `observe` says, in clouds of `particles` points.
    pub fn new(scene: &Scene, observe: Observe, particles: usize, seed: u64) -> Result<World> {
        let sim = Simulator::new(scene)?;
        let renderer = match observe {
            Observe::Perception => Some(Renderer::new(
                default_rig(&RigParams::default())?,
                RenderParams::default(),
            )?),
            Observe::Gt => None,
        };
        let mut params = PerceptionParams::default();
        params.sampling.particles = particles;
        Ok(World {
            sim,
            observe,
            renderer,
            perceiver: Perceiver::new(params)?,
            seed,
            grips: 0,
            particles,
        })
    }

    /// The simulation.
    pub fn sim(&self) -> &Simulator {
        &self.sim
    }

    /// Executes one grip.
    pub fn execute(&mut self, grip: &Grip) -> Result<()> {
        self.sim.run_grip(grip, &mut |_| {})?;
        self.grips += 1;
        Ok(())
    }

    /// The true particles, sampled down to the observation's count (the benchmark scores these).
    pub fn true_particles(&self) -> Result<Vec<[f32; 3]>> {
        let all = self.sim.mpm().positions();
        let idx = farthest_point_sampling(&all, self.particles.min(all.len()), 0)?;
        Ok(idx.into_iter().map(|i| all[i]).collect())
    }

    /// What the controller sees now (the gripper has withdrawn).
    pub fn observe(&mut self) -> Result<Vec<[f32; 3]>> {
        let Some(renderer) = self.renderer.as_mut() else {
            return self.true_particles();
        };
        let positions = self.sim.mpm().positions();
        // Each observation's noise from (seed, grip).
        let noise = self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ self.grips as u64;
        let cameras = renderer.cameras().to_vec();
        let images = renderer.render(
            &SceneState {
                particles: &positions,
                particle_volume: self.sim.mpm().particle_volume(),
                fingers: &[],
            },
            noise,
        )?;
        let frames = FrameSet {
            cameras,
            images: images.into_iter().map(|im| Ok(im.clone())).collect(),
            tools: Vec::new(),
        };
        let seen = self.perceiver.perceive(&frames, None, Method::Crop)?;
        for w in &seen.warnings {
            tracing::warn!("{w}");
        }
        let points = seen.particles.into_inner();
        if points.len() != self.particles {
            return Err(WorldError::Observation(format!(
                "perception found {} particles, not {}: the object is mostly out of view",
                points.len(),
                self.particles
            )));
        }
        Ok(points)
    }

    /// How it observes.
    pub fn observation(&self) -> Observe {
        self.observe
    }
}

impl From<WorldError> for PlannerError {
    fn from(e: WorldError) -> Self {
        match e {
            WorldError::Sim(e) => PlannerError::Sim(e),
            WorldError::Geom(e) => PlannerError::Geom(e),
            other => PlannerError::Environment(Box::new(other)),
        }
    }
}

impl Environment for World {
    fn scene(&self) -> &Scene {
        self.sim.scene()
    }

    fn execute(&mut self, grip: &Grip) -> robocraft_planner::Result<()> {
        Ok(World::execute(self, grip)?)
    }

    fn observe(&mut self) -> robocraft_planner::Result<Vec<[f32; 3]>> {
        Ok(World::observe(self)?)
    }

    fn truth(&self) -> robocraft_planner::Result<Option<Vec<[f32; 3]>>> {
        Ok(Some(self.true_particles()?))
    }

    fn simulator(&self) -> Option<&Simulator> {
        Some(&self.sim)
    }
}
