//! Simulator speed: `cargo bench -p robocraft-sim --bench mpm [-- PARTICLES...]`.
//!
//! For each particle count, one centred pinch of the default block (`d` = 2 cm), as the Taichi
//! anchor (`shared/anchors/mpm_taichi.py`) runs one: the same 64³ grid over the domain, the
//! same material and dt. Prints one JSON line per case with particle-updates per second over
//! the whole grip (approach, 40 frames, withdrawal, settling) and its wall time.

use std::time::Instant;

use robocraft_sim::{Grip, Scene, Simulator};

fn main() {
    let counts: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let counts = if counts.is_empty() {
        vec![Scene::default().object.particles, 20_000]
    } else {
        counts
    };
    let threads = rayon::current_num_threads();
    for target in counts {
        let mut scene = Scene::default();
        scene.object.particles = target;
        let mut sim = Simulator::new(&scene).expect("the default scene is valid");
        let n = sim.mpm().particles().len();
        let grip = Grip::new(0.0, 0.0, 0.002, 0.0, 0.02);
        let start = Instant::now();
        sim.run_grips(&[grip], &mut |_| {}).expect("the pinch runs");
        let wall = start.elapsed().as_secs_f64();
        let substeps = sim.mpm().substeps();
        println!(
            "{}",
            serde_json::json!({
                "bench": "mpm_robocraft",
                "threads": threads,
                "n_particles": n,
                "n_grid": scene.domain.cells,
                "dt": scene.material.dt,
                "substeps": substeps,
                "grip_wall_s": (wall * 1e3).round() / 1e3,
                "ms_per_substep": (wall / substeps as f64 * 1e7).round() / 1e4,
                "particle_updates_per_s": (n as f64 * substeps as f64 / wall).round(),
            })
        );
    }
}
