//! Perception: four RGBD views of the dough and the gripper to 300 particles, as RoboCraft's
//! "see" stage, with the paper's shape prior (sample inside a surface of object and fingers,
//! remove what lies inside the fingers) and physics prior (while the fingers touch nothing, the
//! previous frame fills what this one misses).
//!
//! The same code reads a real rig's frame sets (DESIGN.md's format) and our synthetic ones.
#![warn(missing_docs)]

pub mod error;
pub mod evaluation;
pub mod motion;
pub mod params;
pub mod patch;
pub mod pipeline;
pub mod poisson;
pub mod tracking;

use robocraft_geom::ColliderShape;
use robocraft_geom::Points;
use robocraft_rgbd::{FrameSet, RgbdImage};

pub use error::{PerceptionError, Result};
pub use params::{
    CarvingParams, ColorParams, HsvRange, PerceptionParams, PriorParams, SamplingParams,
    SurfaceMethod, TrackingParams, Workspace,
};
pub use pipeline::{ColoredCloud, Occupancy};

/// Which particles to make.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The paper's method: surface of object and fingers, shape and physics priors.
    Crop,
    /// The paper's patch-based baseline.
    Patch,
}

/// What each stage produced, for pictures and debugging.
#[derive(Clone, Debug, Default)]
pub struct Stages {
    /// Stage 1: every camera's points inside the workspace, merged.
    pub merged: ColoredCloud,
    /// Stage 2: table removed, cropped.
    pub cropped: ColoredCloud,
    /// Stage 3: the object's points.
    pub object: Points,
    /// Stage 3: the fingers' points.
    pub finger_points: Points,
    /// Stage 4: centres of the occupied voxels (crop method).
    pub surface: Points,
    /// Stages 5–6: samples inside, fingers removed, previous frame's fill added.
    pub samples: Points,
    /// Wall time of each stage, ms, in pipeline order.
    pub times_ms: Vec<(&'static str, f64)>,
}

/// The result of one frame set.
#[derive(Clone, Debug)]
pub struct Perception {
    /// The particles, world frame, m.
    pub particles: Points,
    /// Each stage's output.
    pub stages: Stages,
    /// Problems that did not stop the pipeline (a camera left out), naming the file.
    pub warnings: Vec<String>,
    /// Whether the physics prior filled from the previous frame.
    pub used_previous: bool,
}

/// Runs the pipeline with fixed parameters.
#[derive(Clone, Debug, Default)]
pub struct Perceiver {
    /// The parameters.
    pub params: PerceptionParams,
}

impl Perceiver {
    /// A perceiver, its parameters checked.
    pub fn new(params: PerceptionParams) -> Result<Perceiver> {
        params.validate()?;
        Ok(Perceiver { params })
    }

    /// One frame set to particles. `previous` (the last frame's particles) enables the physics
    /// prior and, with tracking, is where the particles start. Cameras whose images could not be read are left out with a warning.
    pub fn perceive(
        &self,
        frames: &FrameSet,
        previous: Option<&Points>,
        method: Method,
    ) -> Result<Perception> {
        let p = &self.params;
        let mut warnings = Vec::new();
        let images: Vec<Option<&RgbdImage>> = frames
            .images
            .iter()
            .zip(&frames.cameras)
            .map(|(im, cam)| match im {
                Ok(im) => Some(im),
                Err(e) => {
                    warnings.push(format!("camera {} is left out: {e}", cam.name));
                    None
                }
            })
            .collect();
        let fingers: Vec<ColliderShape> = frames
            .tools
            .iter()
            .map(|t| t.shape())
            .collect::<std::result::Result<_, _>>()?;
        let mut times = Vec::new();
        let mut clock = std::time::Instant::now();
        let mut lap = |name: &'static str, times: &mut Vec<(&'static str, f64)>| {
            let now = std::time::Instant::now();
            times.push((name, (now - clock).as_secs_f64() * 1e3));
            clock = now;
        };
        let merged = pipeline::back_project(&frames.cameras, &images, &p.workspace, &mut warnings)?;
        lap("back-projection", &mut times);
        let cropped = pipeline::remove_table(&merged, &p.workspace, &p.plane)?;
        lap("table removal and crop", &mut times);
        let (object, finger_points) = pipeline::segment(&cropped, &p.color, &p.object_outliers)?;
        lap("colour mask and outliers", &mut times);
        let mut stages = Stages {
            merged,
            cropped,
            object,
            finger_points,
            ..Stages::default()
        };
        let mut used_previous = false;
        let particles = match method {
            Method::Patch => {
                let r = patch::patch_particles(
                    &stages.object,
                    &stages.finger_points,
                    &fingers,
                    &p.sampling,
                )?;
                lap("patch hull, sampling and post-processing", &mut times);
                r
            }
            Method::Crop => {
                let occ = match &p.surface {
                    SurfaceMethod::Carving(carving) => {
                        let occ = pipeline::carve(
                            &frames.cameras,
                            &images,
                            &stages.object,
                            &p.color,
                            carving,
                            p.tracking.is_some(),
                        )?;
                        lap("surface (space carving)", &mut times);
                        occ
                    }
                    SurfaceMethod::Poisson(poisson) => {
                        let c = &stages.cropped;
                        if c.cameras.len() != c.points.len() {
                            return Err(PerceptionError::stage(
                                "Poisson surface",
                                "the points do not say which camera saw them",
                            ));
                        }
                        let ours: Vec<usize> = (0..c.points.len())
                            .filter(|&i| {
                                p.color.object.contains(c.colors[i])
                                    || p.color.finger.contains(c.colors[i])
                            })
                            .collect();
                        let pts = Points::new(ours.iter().map(|&i| c.points[i]).collect());
                        let eyes: Vec<[f32; 3]> = ours
                            .iter()
                            .map(|&i| {
                                frames.cameras[c.cameras[i] as usize]
                                    .world_from_camera
                                    .translation
                                    .into()
                            })
                            .collect();
                        let normals = poisson::oriented_normals(&pts, &eyes, poisson)?;
                        lap("normals", &mut times);
                        let occ = poisson::poisson_occupancy(&pts, &normals, poisson)?;
                        lap("surface (Poisson)", &mut times);
                        occ
                    }
                };
                stages.surface = Points::new(occ.centers());
                let mut samples =
                    pipeline::sample_inside(&occ, &fingers, &p.sampling, p.tracking.is_some())?;
                if let Some(prev) = previous {
                    if !pipeline::fingers_touch(prev, &fingers, &p.prior) {
                        samples = pipeline::fill_from_previous(&samples, prev, &p.prior)?;
                        used_previous = true;
                    }
                }
                stages.samples = samples;
                lap("shape and physics priors", &mut times);
                let r = match &p.tracking {
                    None => pipeline::post_process(&stages.samples, &p.sampling)?,
                    Some(t) => tracking::post_process_tracked(
                        &stages.samples,
                        previous,
                        &p.sampling,
                        t,
                        &mut warnings,
                    )?,
                };
                lap("voxel, outliers, FPS", &mut times);
                r
            }
        };
        stages.times_ms = times;
        Ok(Perception {
            particles,
            stages,
            warnings,
            used_previous,
        })
    }
}
