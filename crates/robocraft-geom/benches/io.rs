//! Speed of the `.npy` and `.ply` readers and writers on the project's own file shapes.
//! Prints one JSON line per case.
//!
//! `cargo bench -p robocraft-geom --bench io`

use std::time::Instant;

use robocraft_geom::io::npy::{encode_npy, parse_npy};
use robocraft_geom::io::ply::{encode_ply, parse_ply, PlyCloud, PlyEncoding};
use robocraft_geom::Points;

/// Median wall time of `reps` runs, milliseconds.
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> f64 {
    let mut times: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[reps / 2]
}

fn values(n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| ((i * 7919) % 10007) as f32 * 1e-4 - 0.5)
        .collect()
}

fn main() {
    // Episode particle files: a 200-frame episode of 300 particles, and a ten times longer one.
    for frames in [200usize, 2000] {
        let shape = [frames, 300, 3];
        let data = values(frames * 900);
        let bytes = encode_npy(&shape, &data).unwrap();
        assert_eq!(parse_npy(&bytes).unwrap().data, data);
        let reps = if frames <= 200 { 200 } else { 30 };
        let read = time(reps, || parse_npy(&bytes).unwrap());
        let write = time(reps, || encode_npy(&shape, &data).unwrap());
        println!(
            "{}",
            serde_json::json!({"bench": "npy", "shape": shape, "mb": bytes.len() as f64 / 1e6,
                "read_ms": read, "write_ms": write})
        );
    }
    // A fused four-camera cloud with colours and normals.
    let n = 100_000;
    let v = values(n * 3);
    let cloud = PlyCloud {
        points: Points::new(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()),
        colors: Some((0..n).map(|i| [i as u8, (i / 3) as u8, 7]).collect()),
        normals: Some(vec![[0.0, 0.6, 0.8]; n]),
    };
    for encoding in [PlyEncoding::BinaryLittleEndian, PlyEncoding::Ascii] {
        let bytes = encode_ply(&cloud, encoding).unwrap();
        assert_eq!(parse_ply(&bytes).unwrap(), cloud);
        let reps = if encoding == PlyEncoding::Ascii {
            5
        } else {
            15
        };
        let read = time(reps, || parse_ply(&bytes).unwrap());
        let write = time(reps, || encode_ply(&cloud, encoding).unwrap());
        println!(
            "{}",
            serde_json::json!({"bench": "ply", "encoding": format!("{encoding:?}"), "points": n,
                "mb": bytes.len() as f64 / 1e6, "read_ms": read, "write_ms": write})
        );
    }
}
