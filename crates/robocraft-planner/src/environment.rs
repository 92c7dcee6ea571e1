//! Where the closed loop acts: an environment executes grips and shows the object.

use robocraft_sim::{Grip, Scene, Simulator};

use crate::error::Result;

/// What [`Mpc`](crate::Mpc) acts on and observes. The simulated world (`robocraft-world`: the
/// MPM simulation seen through the synthetic cameras and perception) is one; a real rig that
/// moves a gripper and perceives its cameras' frames is another.
pub trait Environment {
    /// The scene: the gripper whose limits plans are checked against, the object's material.
    fn scene(&self) -> &Scene;

    /// Executes one grip (world frame); returns once the gripper has withdrawn.
    fn execute(&mut self, grip: &Grip) -> Result<()>;

    /// What the controller sees now: the object's particles, world frame, m.
    fn observe(&mut self) -> Result<Vec<[f32; 3]>>;

    /// The object's true particles, as many as [`Environment::observe`] gives, where the
    /// environment knows them (a simulation); the loop's scores are of these. `None` where only
    /// the observation is known (a real rig): the loop scores the observation.
    fn truth(&self) -> Result<Option<Vec<[f32; 3]>>>;

    /// The simulation, for planning through the simulator itself (`PlanWith::Simulator`);
    /// `None` where there is none.
    fn simulator(&self) -> Option<&Simulator>;
}
