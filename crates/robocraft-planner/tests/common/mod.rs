//! The fixture model and the default block the planner's tests share.
#![allow(dead_code)]

use std::path::Path;

use robocraft_dynamics::burn::prelude::Device;
use robocraft_dynamics::load_model;
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_planner::PlanningModel;
use robocraft_sim::{Scene, Simulator};

/// The trained model the planner's thresholds were measured on (`tests/data/README.md`).
pub fn fixture_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fixture_model")
}

pub fn fixture_model() -> PlanningModel {
    let dir = fixture_dir();
    let (model, config) = load_model(&dir, &Device::flex().autodiff()).expect("the fixture model");
    PlanningModel::new(model, &config, Scene::default().gripper).expect("a planning model")
}

/// The default block's particle spacing at 300 particles, m.
pub fn block_spacing() -> f64 {
    (0.06f64 * 0.06 * 0.025 / 300.0).cbrt()
}

pub fn block_particles(sim: &Simulator) -> Vec<[f32; 3]> {
    let all = sim.mpm().positions();
    let idx = farthest_point_sampling(&all, 300, 0).unwrap();
    idx.into_iter().map(|i| all[i]).collect()
}
