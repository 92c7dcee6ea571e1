//! Speed of the geometry core on the anchors' own inputs (see `bench/run_geom.sh`, which exports
//! them, runs the Python references and prints the ratios). Prints one JSON line per case.
//!
//! `cargo bench -p robocraft-geom --bench geom -- DATA_DIR`

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use robocraft_geom::lap::LapWorkspace;
use robocraft_geom::metrics::{chamfer, EmdWorkspace};
use robocraft_geom::ops::{
    crop_box, estimate_normals, farthest_point_sampling, orient_outward, segment_plane,
    statistical_outlier_removal, voxel_downsample, OutlierParams, RansacParams,
};
use robocraft_geom::points::dist2;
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
        // The two assignment stages apart, and the shortest-path solver alone, on one matrix.
        let cost: Vec<f32> = a
            .iter()
            .flat_map(|p| b.iter().map(move |q| dist2(p, q).sqrt()))
            .collect();
        let mut lap = LapWorkspace::new();
        let (auction_med, _, _) = time(reps, || lap.solve(n, &cost).len());
        let stats = lap.stats;
        let (jv_med, _, _) = time(reps.min(10), || lap.solve_shortest_paths(n, &cost).len());
        println!(
            "{}",
            serde_json::json!({"bench": "geom_emd_chamfer", "n": n, "threads": threads,
                "emd_ms_med": emd_med, "emd_ms_min": emd_min, "emd": e.distance,
                "lap_ms_med": auction_med, "lap_phases": stats.phases, "lap_bids": stats.bids,
                "lap_augmented": stats.augmented, "lap_shortest_paths_ms_med": jv_med,
                "chamfer_ms_med": cd_med, "chamfer_ms_min": cd_min, "chamfer": cd})
        );
    }

    pipeline(&dir, threads);
}

/// The anchor's Open3D pipeline, stage by stage, with its parameters (`pointcloud_open3d.py`).
fn pipeline(dir: &Path, threads: usize) {
    let scene = load(dir, "scene.npy");
    let reps = 7;
    let params = RansacParams::default();
    let (ransac_med, _, fit) = time(reps, || segment_plane(&scene, &params).unwrap());
    let mut on_plane = vec![false; scene.len()];
    for &i in &fit.inliers {
        on_plane[i] = true;
    }
    let off_plane: Vec<usize> = (0..scene.len()).filter(|&i| !on_plane[i]).collect();
    let object = scene.select(&off_plane);
    let (crop_med, _, kept) = time(reps, || {
        crop_box(&object, [-0.08, -0.08, 0.0], [0.08, 0.08, 0.06])
    });
    let object = object.select(&kept);
    let after_crop = object.len();
    let (voxel_med, _, object) = time(reps, || voxel_downsample(&object, 0.002).unwrap());
    let after_voxel = object.len();
    let (sor_med, _, kept) = time(reps, || {
        statistical_outlier_removal(&object, &OutlierParams::default()).unwrap()
    });
    let object = object.select(&kept);
    let (normals_med, _, normals) = time(reps, || estimate_normals(&object, 30).unwrap());
    let centre = object.centroid().unwrap();
    let (orient_med, _, _) = time(reps, || {
        let mut n = normals.clone();
        orient_outward(&object, &mut n, centre);
        n
    });
    // FPS input: 10k points inside the object, as the anchor's inside sampling gives.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let inside: Vec<[f32; 3]> = (0..10_000)
        .map(|_| {
            [
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
                rng.random_range(0.0..0.025),
            ]
        })
        .collect();
    let (fps_med, _, picked) = time(reps, || farthest_point_sampling(&inside, 300, 0).unwrap());
    println!(
        "{}",
        serde_json::json!({"bench": "geom_pipeline", "threads": threads, "times_ms": {
            "ransac_plane": ransac_med, "crop": crop_med, "voxel_down_sample": voxel_med,
            "statistical_outlier": sor_med, "estimate_normals_knn30": normals_med,
            "orient_normals_outward": orient_med, "fps_300": fps_med},
            "counts": {"input": scene.len(), "plane_inliers": fit.inliers.len(),
            "ransac_iterations": fit.iterations, "after_crop": after_crop, "after_voxel": after_voxel,
            "after_sor": kept.len(), "fps": picked.len()},
            "plane": [fit.plane.normal.x, fit.plane.normal.y, fit.plane.normal.z, -fit.plane.offset]})
    );
}
