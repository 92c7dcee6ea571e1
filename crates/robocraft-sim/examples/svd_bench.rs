//! Throughput of the lane SVD: `cargo run --release -p robocraft-sim --example svd_bench`.
use robocraft_sim::lanes::{L, LANES};
use std::time::Instant;
fn main() {
    let n = 250_000;
    let mut s: u32 = 1;
    let mut r = || {
        s = s.wrapping_mul(1664525).wrapping_add(1013904223);
        (s >> 8) as f32 / 16777216.0 - 0.5
    };
    let mut ms = Vec::with_capacity(n);
    for _ in 0..n {
        let mut f = [[L::splat(0.0); 3]; 3];
        for (i, row) in f.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                for l in 0..LANES {
                    x.0[l] = if i == j { 1.0 } else { 0.0 } + 0.1 * r();
                }
            }
        }
        ms.push(f);
    }
    let t = Instant::now();
    let mut acc = 0.0f32;
    for f in &ms {
        let d = robocraft_sim::svd::svd3_lanes(f);
        acc += d.sigma[0].0[3] + d.u[0][1].0[5] + d.v[2][1].0[1];
    }
    let per = t.elapsed().as_secs_f64() / (n * LANES) as f64 * 1e9;
    println!("svd3_lanes {per:.1} ns per matrix ({acc})");
}
