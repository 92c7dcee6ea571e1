//! The simulator as a predictor of recorded grips, rebuilt before each grip from a state: the
//! physics reference a learned model is measured against.
//!
//! A recording's simulation carries, besides its particles' positions, their velocities and
//! deformation gradients (the elastic strain and the plastic history) and the particles no
//! observation keeps. Rebuilding the simulator before each grip from less than that and running
//! the grip again says how much of the grip's motion the physics explains from what is left:
//! from all the simulated particles at rest ([`Reseed::Full`]: only the strain and the motion
//! are lost), or from the tracked particles a model sees ([`Reseed::Observed`]: a fresh solid of
//! the object's volume around them).

use robocraft_data::Episode;
use robocraft_sim::objects::{fill_around, fill_object};
use robocraft_sim::{Event, GripPhase, Simulator};
use serde::Serialize;

use crate::data::DynamicsData;
use crate::error::{DynamicsError, Result};
use crate::eval::{evaluate_predictions, EvalReport};

/// What the simulator is rebuilt from before each grip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reseed {
    /// Every simulated particle where the recording left it, at rest and unstrained. The first
    /// grip starts from the scene's own object, so it is the recording's grip exactly.
    Full,
    /// The tracked particles a model sees (`gt.npy`): a solid of the scene object's volume
    /// rebuilt around them ([`fill_around`]), at rest and unstrained. Each tracked particle
    /// moves as the rebuilt material nearest it does.
    Observed,
}

impl std::str::FromStr for Reseed {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Reseed, String> {
        match s {
            "full" => Ok(Reseed::Full),
            "observed" => Ok(Reseed::Observed),
            other => Err(format!("`{other}`: expected full or observed")),
        }
    }
}

/// Predicts an episode's grips by simulating each again from a rebuilt state.
pub struct Resimulator {
    episode: Episode,
    reseed: Reseed,
    /// The scene object's volume, m³: what a rebuilt solid keeps.
    volume: f32,
}

impl Resimulator {
    /// The resimulator of `episode`, which needs its simulated particles.
    pub fn new(episode: Episode, reseed: Reseed) -> Result<Resimulator> {
        if !episode.has_ground_truth() || episode.gt_full.is_empty() {
            return Err(DynamicsError::Data(
                "resimulating needs the simulator's particles (gt.npy, gt_full.npy): a recorded \
                 episode has none"
                    .into(),
            ));
        }
        let volume = Rebuilt::volume_of(&episode.meta.scene)?;
        Ok(Resimulator {
            episode,
            reseed,
            volume,
        })
    }

    /// Grip `grip` simulated from `before` (the tracked particles before it, as a model sees
    /// them), the tracked particles after each of its `rows` recorded steps: row `j` is the
    /// grip's `j`-th recorded frame after its start, and `rows` (the grip's last row) its
    /// settled end, once the fingers withdrew.
    pub fn predict(
        &self,
        grip: usize,
        before: &[[f32; 3]],
        rows: usize,
    ) -> Result<Vec<Vec<[f32; 3]>>> {
        let meta = &self.episode.meta;
        let scene = &meta.scene;
        let g = meta.grips.get(grip).ok_or_else(|| {
            DynamicsError::Data(format!(
                "grip {grip} of an episode of {} grips",
                meta.grips.len()
            ))
        })?;
        let tracked = meta.tracked.len();
        if before.len() != tracked {
            return Err(DynamicsError::Data(format!(
                "{} particles before grip {grip}, where the episode tracks {tracked}",
                before.len()
            )));
        }
        // The simulator, and for each tracked particle the material point it follows.
        let (mut sim, follow): (Simulator, Vec<usize>) = match self.reseed {
            Reseed::Full if grip == 0 => (Simulator::new(scene)?, meta.tracked.clone()),
            Reseed::Full => {
                // The table contact leaves particles up to a fraction of a millimetre under
                // the table; a rebuilt state starts on it.
                let mut all = self.settled_all(grip - 1)?;
                for p in &mut all {
                    p[2] = p[2].max(0.0);
                }
                let volume = self.volume / all.len() as f32;
                (
                    Simulator::with_particles(scene, &all, volume)?,
                    meta.tracked.clone(),
                )
            }
            Reseed::Observed => {
                let rebuilt = Rebuilt::around(scene, before, self.volume)?;
                (rebuilt.sim, rebuilt.follow)
            }
        };
        let start: Vec<[f32; 3]> = {
            let x = sim.mpm().positions();
            follow.iter().map(|&i| x[i]).collect()
        };
        // Rebuilt from every particle, a tracked particle is its own material point; rebuilt
        // around the observation, it moves by what the material point it follows moves.
        let full = self.reseed == Reseed::Full;
        let carry = |x: &[[f32; 3]]| -> Vec<[f32; 3]> {
            follow
                .iter()
                .zip(before.iter().zip(&start))
                .map(|(&i, (b, s))| match full {
                    true => x[i],
                    false => [0, 1, 2].map(|a| b[a] + (x[i][a] - s[a])),
                })
                .collect()
        };
        let mut out = Vec::with_capacity(rows);
        sim.run_grip(g, &mut |event| match event {
            Event::Frame(info, mpm) if info.phase != GripPhase::Start && out.len() + 1 < rows => {
                out.push(carry(&mpm.positions()));
            }
            Event::GripEnd { mpm, .. } => out.push(carry(&mpm.positions())),
            Event::Frame(..) => {}
        })?;
        if out.len() != rows {
            return Err(DynamicsError::Data(format!(
                "grip {grip} gave {} recorded steps where {rows} were asked for",
                out.len()
            )));
        }
        Ok(out)
    }

    /// Every simulated particle after grip `grip` settled (its row of `gt_full.npy`).
    fn settled_all(&self, grip: usize) -> Result<Vec<[f32; 3]>> {
        let n = self.episode.meta.particles * 3;
        let row = self
            .episode
            .gt_full
            .get(grip * n..(grip + 1) * n)
            .ok_or_else(|| {
                DynamicsError::Data(format!("gt_full.npy has no settled state of grip {grip}"))
            })?;
        Ok(row.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    }
}

/// A simulator whose object is rebuilt around observed particles ([`fill_around`], at rest),
/// each observed particle following the rebuilt material point nearest it: physics as the model
/// of an object seen only as a sparse sample.
#[derive(Clone)]
pub struct Rebuilt {
    sim: Simulator,
    follow: Vec<usize>,
    observed: Vec<[f32; 3]>,
}

impl Rebuilt {
    /// The scene's object, of `volume` m³ and the scene's particle count, rebuilt around
    /// `observed`.
    pub fn around(
        scene: &robocraft_sim::Scene,
        observed: &[[f32; 3]],
        volume: f32,
    ) -> Result<Rebuilt> {
        let solid = fill_around(observed, volume, scene.object.particles)?;
        let tree = robocraft_geom::KdTree::build(&solid.positions)?;
        let follow = observed.iter().map(|p| tree.nearest(p).0).collect();
        Ok(Rebuilt {
            sim: Simulator::with_particles(scene, &solid.positions, solid.particle_volume)?,
            follow,
            observed: observed.to_vec(),
        })
    }

    /// The scene object's volume, m³, as the simulator fills it: what a rebuilt object keeps.
    pub fn volume_of(scene: &robocraft_sim::Scene) -> Result<f32> {
        Ok(fill_object(&scene.object.shape, scene.object.particles)?.volume())
    }

    /// The observed particles after `grips`, run on a copy of the rebuilt simulation.
    pub fn after(&self, grips: &[robocraft_sim::Grip]) -> Result<Vec<[f32; 3]>> {
        let start = self.sim.mpm().positions();
        let mut sim = self.sim.clone();
        sim.run_grips(grips, &mut |_| {})?;
        let end = sim.mpm().positions();
        Ok(self
            .follow
            .iter()
            .zip(&self.observed)
            .map(|(&i, b)| [0, 1, 2].map(|a| b[a] + (end[i][a] - start[i][a])))
            .collect())
    }
}

/// [`crate::evaluate`] with the simulator as the predictor, rebuilt before each grip from
/// `reseed`'s state and scored every `stride` frames, as a model of that time step is. `data`
/// holds the simulator's particles (`Source::Gt`); `hook` hears each finished episode.
pub fn evaluate(
    data: &DynamicsData,
    episodes: &[usize],
    reseed: Reseed,
    stride: usize,
    hook: &mut dyn FnMut(usize),
) -> Result<EvalReport> {
    let stride = stride.max(1);
    let mut current: Option<(usize, Resimulator)> = None;
    let mut predict = |e: usize, s: usize, steps: usize| -> Result<Vec<Vec<[f32; 3]>>> {
        if current.as_ref().is_none_or(|(c, _)| *c != e) {
            let dir = &data.dirs[e];
            let in_dir = |err: DynamicsError| DynamicsError::File {
                path: dir.clone(),
                reason: err.to_string(),
            };
            let episode = Episode::read(dir).map_err(|e| in_dir(e.into()))?;
            current = Some((e, Resimulator::new(episode, reseed).map_err(in_dir)?));
        }
        let (_, resim) = current.as_ref().expect("just set");
        let ep = &data.episodes[e];
        let mut starts = ep.grip_start.clone();
        starts.dedup();
        let grip = starts
            .iter()
            .position(|&g| g == s)
            .ok_or_else(|| DynamicsError::Data(format!("row {s} of {} starts no grip", ep.name)))?;
        let rows = resim.predict(grip, ep.object_at(s), ep.grip_end[s] - s)?;
        Ok((1..=steps).map(|k| rows[k * stride - 1].clone()).collect())
    };
    evaluate_predictions(data, episodes, stride, &mut predict, hook)
}
