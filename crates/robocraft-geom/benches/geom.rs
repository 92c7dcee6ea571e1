//! Speed of the geometry core on the anchors' own inputs (see `bench/run_geom.sh`, which exports
//! them, runs the Python references and prints the ratios). Prints one JSON line per case.
//!
//! `cargo bench -p robocraft-geom --bench geom -- DATA_DIR`

use std::path::{Path, PathBuf};
use std::time::Instant;

use robocraft_geom::metrics::{chamfer, EmdWorkspace};
use robocraft_geom::Points;

/// Median and minimum wall time of `reps` runs, milliseconds.
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut times = Vec::with_capacity(reps);
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        out = Some(f());
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    (times[reps / 2], times[0], out.expect("reps > 0"))
}

fn load(dir: &Path, name: &str) -> Points {
    Points::read(&dir.join(name)).unwrap_or_else(|e| panic!("{e}; run bench/run_geom.sh"))
}

fn main() {
    let dir: PathBuf = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with("--"))
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("bench-out/inputs"));
    let threads = rayon::current_num_threads();

    for n in [300usize, 1000] {
        let a = load(&dir, &format!("emd_{n}_a.npy"));
        let b = load(&dir, &format!("emd_{n}_b.npy"));
        let reps = if n <= 300 { 50 } else { 10 };
        let mut ws = EmdWorkspace::new();
        let (emd_med, emd_min, e) = time(reps, || ws.emd(&a, &b).unwrap());
        let (cd_med, cd_min, cd) = time(reps * 4, || chamfer(&a, &b).unwrap());
        println!(
            "{}",
            serde_json::json!({"bench": "geom_emd_chamfer", "n": n, "threads": threads,
                "emd_ms_med": emd_med, "emd_ms_min": emd_min, "emd": e.distance,
                "chamfer_ms_med": cd_med, "chamfer_ms_min": cd_min, "chamfer": cd})
        );
    }
}
