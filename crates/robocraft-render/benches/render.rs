//! Rendering speed on the default scene: `cargo bench -p robocraft-render [-- OUT_DIR]`.
//! Renders the default block (12,000 particles) with both fingers mid-grip from the default
//! four-camera rig, then times PNG encoding; with OUT_DIR it writes the frame set there.

use std::time::Instant;

use nalgebra::Vector3;
use robocraft_geom::Pose;
use robocraft_render::{default_rig, RenderParams, Renderer, RigParams, SceneState};
use robocraft_rgbd::{encode_color, encode_depth, write_frame_set, ToolState};
use robocraft_sim::objects::fill_object;
use robocraft_sim::Scene;

fn main() {
    let out = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let scene = Scene::default();
    let object = fill_object(&scene.object.shape, scene.object.particles).unwrap();
    // Fingers 3 cm either side of the centre along x, tips 2 mm above the table.
    let tools: Vec<ToolState> = [-1.0f32, 1.0]
        .iter()
        .enumerate()
        .map(|(i, &side)| {
            let spec = &scene.fingers[i];
            let pose = Pose::from_rz(
                0.0,
                Vector3::new(side * (0.02 + spec.radius), 0.0, 0.002 + spec.length / 2.0),
            );
            ToolState::finger(i, &pose, spec.shape, spec.radius, spec.length)
        })
        .collect();
    let fingers: Vec<_> = tools.iter().map(|t| t.shape().unwrap()).collect();
    let cameras = default_rig(&RigParams::default()).unwrap();
    let mut renderer = Renderer::new(cameras.clone(), RenderParams::default()).unwrap();
    let state = SceneState {
        particles: &object.positions,
        particle_volume: object.particle_volume,
        fingers: &fingers,
    };
    renderer.render(&state, 0).unwrap();
    let reps = 20;
    let t = Instant::now();
    for s in 0..reps {
        renderer.render(&state, s).unwrap();
    }
    let render_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let images: Vec<_> = renderer
        .render(&state, 0)
        .unwrap()
        .into_iter()
        .cloned()
        .collect();
    let t = Instant::now();
    for _ in 0..5 {
        for im in &images {
            encode_depth(im).unwrap();
            encode_color(im).unwrap();
        }
    }
    let encode_ms = t.elapsed().as_secs_f64() * 1e3 / 5.0;
    println!(
        "render 4 views of {} particles ({} surface triangles): {render_ms:.1} ms; PNG encode (serial) {encode_ms:.1} ms; threads {}",
        object.positions.len(),
        renderer.object_mesh().triangles.len(),
        rayon::current_num_threads()
    );
    if let Some(dir) = out {
        let refs: Vec<_> = images.iter().collect();
        write_frame_set(std::path::Path::new(&dir), &cameras, &refs, &tools).unwrap();
        println!("wrote the frame set to {dir}");
    }
}
