//! Running grips: the simulator moves the fingers, steps the solver and reports frames.

use robocraft_geom::Pose;

use crate::error::{Result, SimError};
use crate::grip::{finger_shape, Grip, GripPhase, GripperTrajectory};
use crate::objects::fill_object;
use crate::scene::Scene;
use crate::solver::{Collider, ColliderShape, Mpm, TableContact};

/// A recorded frame, reported to the caller with the solver state at that instant.
#[derive(Clone, Copy, Debug)]
pub struct FrameInfo {
    /// Frame index in the episode: 0 before the first grip, then `close + open` per grip.
    pub index: usize,
    /// Simulated time, s.
    pub time: f64,
    /// Grip being executed.
    pub grip: usize,
    /// Part of the grip.
    pub phase: GripPhase,
    /// Poses of the two fingers (see [`GripperTrajectory`]).
    pub fingers: [Pose; 2],
}

/// What the simulator reports while running grips.
pub enum Event<'a> {
    /// A recorded frame.
    Frame(FrameInfo, &'a Mpm),
    /// A grip is finished: the fingers are withdrawn and the material has settled.
    GripEnd {
        /// Which grip.
        grip: usize,
        /// The solver.
        mpm: &'a Mpm,
    },
}

/// An MPM simulation of a scene's object handled by its gripper.
#[derive(Clone)]
pub struct Simulator {
    scene: Scene,
    mpm: Mpm,
    table: TableContact,
    frames: usize,
    grips: usize,
}

impl Simulator {
    /// Fills the scene's object with particles at rest.
    pub fn new(scene: &Scene) -> Result<Simulator> {
        scene.validate()?;
        let object = fill_object(&scene.object.shape, scene.object.particles)?;
        Simulator::with_particles(scene, &object.positions, object.particle_volume)
    }

    /// The scene with its object replaced by material points at `positions`, each of
    /// `particle_volume` m³, at rest and unstrained: an object rebuilt from an observation
    /// (see [`crate::objects::fill_around`]) or from a recorded state.
    pub fn with_particles(
        scene: &Scene,
        positions: &[[f32; 3]],
        particle_volume: f32,
    ) -> Result<Simulator> {
        scene.validate()?;
        if positions.is_empty() || !(particle_volume.is_finite() && particle_volume > 0.0) {
            return Err(SimError::Scene(format!(
                "{} particles of {particle_volume} m³ are no object",
                positions.len()
            )));
        }
        let (lo, hi) = scene.domain.interior();
        if let Some(p) = positions
            .iter()
            .find(|p| (0..3).any(|a| !(p[a] >= lo[a] && p[a] <= hi[a])))
        {
            return Err(SimError::Scene(format!(
                "the object reaches {p:?} m, outside the domain's interior [{lo:?}, {hi:?}] m"
            )));
        }
        let mpm = Mpm::new(
            scene.material.clone(),
            scene.domain.grid_spec(),
            positions,
            particle_volume,
        );
        Ok(Simulator {
            table: scene.table_contact(),
            scene: scene.clone(),
            mpm,
            frames: 0,
            grips: 0,
        })
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The solver and its particles.
    pub fn mpm(&self) -> &Mpm {
        &self.mpm
    }

    /// Mutable solver access (initial velocities in tests).
    pub fn mpm_mut(&mut self) -> &mut Mpm {
        &mut self.mpm
    }

    /// Simulated time so far, s.
    pub fn time(&self) -> f64 {
        self.mpm.substeps() as f64 * self.scene.material.dt as f64
    }

    /// Runs `substeps` with the given colliders (none: the object alone).
    pub fn step(&mut self, substeps: usize, colliders: &[Collider]) -> Result<()> {
        for _ in 0..substeps {
            self.mpm.substep(colliders, self.table);
        }
        self.check()
    }

    fn check(&self) -> Result<()> {
        match self.mpm.check_finite() {
            None => Ok(()),
            Some(what) => Err(SimError::Diverged {
                substep: self.mpm.substeps(),
                what,
            }),
        }
    }

    fn colliders(&self, poses: &[Pose; 2], velocities: [[f32; 3]; 2]) -> [Collider; 2] {
        [0, 1].map(|i| Collider {
            shape: finger_shape(&poses[i], &self.scene.fingers[i]),
            velocity: velocities[i],
            friction: self.scene.fingers[i].friction,
        })
    }

    /// Whether both fingers are at least the clearance away from every particle.
    fn clear(&self, poses: &[Pose; 2]) -> bool {
        let shapes: [ColliderShape; 2] =
            [0, 1].map(|i| finger_shape(&poses[i], &self.scene.fingers[i]));
        self.mpm.clear_of(&shapes, self.scene.gripper.clearance)
    }

    fn top(&self) -> f32 {
        self.mpm
            .particles()
            .iter()
            .fold(0.0f32, |m, p| m.max(p.x[2]))
    }

    /// Brings the open fingers to the grip pose, from above if the material is in the way.
    fn approach(&mut self, traj: &GripperTrajectory) -> Result<()> {
        let target = traj.poses_at(0.0);
        if self.clear(&target) {
            return Ok(());
        }
        let dt = self.scene.material.dt;
        let speed = self.scene.gripper.travel_speed;
        let tip_z = traj.world_from_grip.translation.z;
        let rise = (self.top() + self.scene.gripper.clearance - tip_z).max(0.0);
        let steps = (rise / (speed * dt)).ceil() as usize;
        tracing::debug!(substeps = steps, rise, "approaching from above");
        for s in 0..steps {
            let h = rise - s as f32 * speed * dt;
            let poses = target.map(|p| lifted(&p, h));
            let colliders = self.colliders(&poses, [[0.0, 0.0, -speed]; 2]);
            self.mpm.substep(&colliders, self.table);
        }
        self.check()
    }

    /// Opens the fingers further and lifts them until they are clear, then lets the
    /// material settle.
    fn withdraw(&mut self, traj: &GripperTrajectory) -> Result<()> {
        let dt = self.scene.material.dt;
        let spf = self.scene.substeps_per_frame();
        let mut t = (traj.frames() * spf) as f32 * dt;
        let mut poses = traj.poses_at(t);
        let axis = traj
            .world_from_grip
            .transform_vector(&nalgebra::Vector3::x());
        let v = traj.finger_speed();
        while !self.clear(&poses) && traj.gap_at(t) < traj.opening {
            let vel = [(axis * -v).into(), (axis * v).into()];
            let colliders = self.colliders(&poses, vel);
            self.mpm.substep(&colliders, self.table);
            t += dt;
            poses = traj.poses_at(t);
        }
        let opened = ((t - (traj.frames() * spf) as f32 * dt) / dt).round() as usize;
        let speed = self.scene.gripper.travel_speed;
        let mut h = 0.0f32;
        let lift_limit = self.top() + self.scene.gripper.clearance
            - traj.world_from_grip.translation.z
            + 2.0 * traj.half_lengths[0];
        let open_poses = poses;
        while !self.clear(&poses) && h < lift_limit {
            let colliders = self.colliders(&poses, [[0.0, 0.0, speed]; 2]);
            self.mpm.substep(&colliders, self.table);
            h += speed * dt;
            poses = open_poses.map(|p| lifted(&p, h));
        }
        tracing::debug!(opening_substeps = opened, lift_m = h, "withdrew");
        let settle = (self.scene.gripper.settle_time / dt).round() as usize;
        self.step(settle, &[])
    }

    /// Executes `grips` in order, reporting every recorded frame and the end of each grip.
    /// All grips are validated before the first substep.
    pub fn run_grips(&mut self, grips: &[Grip], on_event: &mut dyn FnMut(Event<'_>)) -> Result<()> {
        for (i, g) in grips.iter().enumerate() {
            g.validate(self.grips + i, &self.scene)?;
        }
        for grip in grips {
            self.run_grip(grip, on_event)?;
        }
        Ok(())
    }

    /// Executes one more grip after those already run, so a policy can choose each grip from
    /// the state the last one left; frames and grips are numbered on from the earlier ones.
    pub fn run_grip(&mut self, grip: &Grip, on_event: &mut dyn FnMut(Event<'_>)) -> Result<()> {
        let gi = self.grips;
        grip.validate(gi, &self.scene)?;
        let dt = self.scene.material.dt;
        let spf = self.scene.substeps_per_frame();
        let traj = GripperTrajectory::new(grip, &self.scene);
        self.approach(&traj)?;
        if self.frames == 0 {
            let info = FrameInfo {
                index: 0,
                time: self.time(),
                grip: gi,
                phase: GripPhase::Start,
                fingers: traj.poses_at(0.0),
            };
            on_event(Event::Frame(info, &self.mpm));
            self.frames = 1;
        }
        for j in 0..traj.frames() {
            for s in 0..spf {
                let t = (j * spf + s) as f32 * dt;
                let colliders = self.colliders(&traj.poses_at(t), traj.velocities_at(t));
                self.mpm.substep(&colliders, self.table);
            }
            self.check()?;
            let info = FrameInfo {
                index: self.frames,
                time: self.time(),
                grip: gi,
                phase: traj.phase(j + 1),
                fingers: traj.poses_at(((j + 1) * spf) as f32 * dt),
            };
            on_event(Event::Frame(info, &self.mpm));
            self.frames += 1;
        }
        self.withdraw(&traj)?;
        self.grips += 1;
        on_event(Event::GripEnd {
            grip: gi,
            mpm: &self.mpm,
        });
        Ok(())
    }
}

fn lifted(p: &Pose, h: f32) -> Pose {
    Pose::new(
        p.rotation,
        p.translation + nalgebra::Vector3::new(0.0, 0.0, h),
    )
}
