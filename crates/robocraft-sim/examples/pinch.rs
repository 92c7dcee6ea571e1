//! One centred pinch of the default block; prints timing and the groove's figures.
//!
//! `cargo run --release -p robocraft-sim --example pinch [PARTICLES]`

use std::time::Instant;

use robocraft_sim::{Event, Grip, Scene, Simulator};

fn strip_fraction(points: &[[f32; 3]]) -> f32 {
    let strip: Vec<_> = points.iter().filter(|p| p[1].abs() < 0.004).collect();
    let inner = strip
        .iter()
        .filter(|p| p[0].abs() > 0.013 && p[0].abs() < 0.027)
        .count();
    inner as f32 / strip.len().max(1) as f32
}

fn main() {
    let mut scene = Scene::default();
    if let Some(n) = std::env::args().nth(1) {
        scene.object.particles = n.parse().expect("a particle count");
    }
    let mut sim = Simulator::new(&scene).expect("scene");
    let before = sim.mpm().positions();
    let grip = Grip {
        x: 0.0,
        y: 0.0,
        z: 0.002,
        rz: 0.0,
        d: 0.02,
        rx: 0.0,
        ry: 0.0,
    };
    let start = Instant::now();
    let mut closed = None;
    sim.run_grips(&[grip], &mut |e| {
        if let Event::Frame(info, mpm) = e {
            if info.index == 30 {
                closed = Some(mpm.positions());
            }
        }
    })
    .expect("grip");
    let wall = start.elapsed().as_secs_f64();
    let after = sim.mpm().positions();
    let n = before.len();
    println!(
        "particles {n} substeps {} sim {:.3} s wall {wall:.2} s -> {:.2} M particle-updates/s",
        sim.mpm().substeps(),
        sim.time(),
        n as f64 * sim.mpm().substeps() as f64 / wall / 1e6
    );
    println!(
        "strip fraction before {:.3} closed {:.3} after {:.3}",
        strip_fraction(&before),
        strip_fraction(closed.as_ref().unwrap()),
        strip_fraction(&after)
    );
    let cd = robocraft_geom::chamfer(&before, &after).unwrap();
    println!("chamfer before-after {:.2} mm", cd * 1e3);
    let (lo, hi) = robocraft_geom::points::bounds(&after).unwrap();
    println!("bounds after {lo:?} {hi:?}");
}
