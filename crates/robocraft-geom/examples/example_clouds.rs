//! Writes the example clouds the README's first command compares:
//! `examples/clouds/block.npy`, the default scene's 6 × 6 × 2.5 cm block as 300 particles, and
//! `examples/clouds/block_moved.npy`, the same block turned 15° about z and moved 3 mm in x.
//!
//! `cargo run --release -p robocraft-geom --example example_clouds -- examples/clouds`

use std::path::PathBuf;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_geom::{Points, Pose};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "examples/clouds".into()),
    );
    std::fs::create_dir_all(&out)?;
    let dense: Vec<[f32; 3]> = {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        (0..20_000)
            .map(|_| {
                [
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.03..0.03),
                    rng.random_range(0.0..0.025),
                ]
            })
            .collect()
    };
    let block = Points::new(dense.clone()).select(&farthest_point_sampling(&dense, 300, 0)?);
    let moved_from_block = Pose::from_rz(15f32.to_radians(), Vector3::new(0.003, 0.0, 0.0));
    let moved: Points = block
        .iter()
        .map(|p| {
            let q = moved_from_block.transform_point(&Vector3::from(*p));
            [q.x, q.y, q.z]
        })
        .collect();
    block.write(&out.join("block.npy"))?;
    moved.write(&out.join("block_moved.npy"))?;
    eprintln!("wrote {}/block.npy and block_moved.npy", out.display());
    Ok(())
}
