//! The closed loop against a live rig, one grip at a time, through files: before each grip the
//! loop writes `DIR/grip_<k>/robot_plan.json` (and its MCAP) and waits for the rig to write the
//! frame set it sees after executing it to `DIR/grip_<k>/frames/`; the object before the first
//! grip is `DIR/initial/frames/`. A frame set is complete once its `cameras.json` exists (the
//! frame-set writer puts it last), so the rig's program writes frame sets as `collect --render`
//! does and needs nothing of ours.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use robocraft_geom::{Points, PARTICLES};
use robocraft_perception::{Method, Perceiver};
use robocraft_planner::{Environment, PlannerError};
use robocraft_rgbd::FrameSet;
use robocraft_sim::{Grip, Scene, Simulator};

use crate::config::Rig;
use crate::plan::RobotPlan;

/// The planner's environment on a real rig.
pub struct LiveRig {
    rig: Rig,
    dir: PathBuf,
    scene: Scene,
    perceiver: Perceiver,
    timeout: Duration,
    grips: usize,
    previous: Option<Points>,
}

fn failure(reason: impl Into<String>) -> PlannerError {
    PlannerError::Environment(reason.into().into())
}

impl LiveRig {
    /// A loop exchanging plans and frame sets in `dir`, waiting up to `timeout` for each frame
    /// set; `scene` gives the gripper's limits and the object's material.
    pub fn new(
        rig: Rig,
        dir: &Path,
        scene: Scene,
        perceiver: Perceiver,
        timeout: Duration,
    ) -> LiveRig {
        LiveRig {
            rig,
            dir: dir.to_path_buf(),
            scene,
            perceiver,
            timeout,
            grips: 0,
            previous: None,
        }
    }

    /// The folder of the exchange after `grips` grips.
    pub fn step_dir(&self, grips: usize) -> PathBuf {
        if grips == 0 {
            self.dir.join("initial")
        } else {
            self.dir.join(format!("grip_{grips}"))
        }
    }

    fn wait_for(&self, frames: &Path) -> robocraft_planner::Result<FrameSet> {
        let start = Instant::now();
        let rig_file = frames.join("cameras.json");
        if !rig_file.is_file() {
            tracing::info!("waiting up to {:?} for {}", self.timeout, frames.display());
        }
        while !rig_file.is_file() {
            if start.elapsed() > self.timeout {
                return Err(failure(format!(
                    "no frame set in {} after {:.0} s (the rig writes it there after each grip, \
                     cameras.json last)",
                    frames.display(),
                    self.timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        FrameSet::read(frames).map_err(|e| failure(e.to_string()))
    }
}

impl Environment for LiveRig {
    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn execute(&mut self, grip: &Grip) -> robocraft_planner::Result<()> {
        let plan = RobotPlan::new(std::slice::from_ref(grip), &self.rig)
            .map_err(|e| failure(e.to_string()))?;
        let dir = self.step_dir(self.grips + 1);
        std::fs::create_dir_all(&dir).map_err(|e| failure(format!("{}: {e}", dir.display())))?;
        plan.write_mcap(&dir.join("robot_plan.mcap"), &self.rig)
            .map_err(|e| failure(e.to_string()))?;
        // The JSON last: a rig's program that waits for it finds the MCAP there too.
        plan.write_json(&dir.join("robot_plan.json"))
            .map_err(|e| failure(e.to_string()))?;
        self.grips += 1;
        Ok(())
    }

    fn observe(&mut self) -> robocraft_planner::Result<Vec<[f32; 3]>> {
        let frames = self.step_dir(self.grips).join("frames");
        let set = self.wait_for(&frames)?;
        let seen = self
            .perceiver
            .perceive(&set, self.previous.as_ref(), Method::Crop)
            .map_err(|e| failure(format!("perceiving {}: {e}", frames.display())))?;
        for w in &seen.warnings {
            tracing::warn!("{}: {w}", frames.display());
        }
        if seen.particles.len() != PARTICLES {
            return Err(failure(format!(
                "{}: perception found {} particles, not {PARTICLES}",
                frames.display(),
                seen.particles.len()
            )));
        }
        self.previous = Some(seen.particles.clone());
        Ok(seen.particles.into_inner())
    }

    fn truth(&self) -> robocraft_planner::Result<Option<Vec<[f32; 3]>>> {
        Ok(None)
    }

    fn simulator(&self) -> Option<&Simulator> {
        None
    }
}
