//! Results do not depend on the number of threads: each parallel operation run on 1 and on 3
//! threads gives bitwise-identical output.

use rand::{Rng, SeedableRng};
use robocraft_geom::ops::{
    estimate_normals, farthest_point_sampling, radius_graph, segment_plane,
    statistical_outlier_removal, voxel_downsample, OutlierParams, RansacParams,
};
use robocraft_geom::{chamfer, emd};

fn scene() -> Vec<[f32; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut pts: Vec<[f32; 3]> = (0..60_000)
        .map(|_| {
            [
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.001..0.001),
            ]
        })
        .collect();
    pts.extend((0..30_000).map(|_| {
        [
            rng.random_range(-0.03..0.03),
            rng.random_range(-0.03..0.03),
            rng.random_range(0.0..0.025),
        ]
    }));
    pts
}

fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn every_parallel_operation_is_thread_count_independent() {
    let pts = scene();
    let run = || {
        let plane = segment_plane(&pts, &RansacParams::default()).unwrap();
        let fps = farthest_point_sampling(&pts, 200, 3).unwrap();
        let voxels = voxel_downsample(&pts, 0.004).unwrap();
        let kept = statistical_outlier_removal(&voxels, &OutlierParams::default()).unwrap();
        let normals = estimate_normals(&voxels, 30).unwrap();
        let graph = radius_graph(&voxels[..2000], &voxels[..2000], 0.01, Some(12), true).unwrap();
        let (a, b) = (&pts[..600], &pts[60_000..60_600]);
        let e = emd(a, b).unwrap();
        let cd = chamfer(&pts[..5000], &pts[50_000..]).unwrap();
        (plane, fps, voxels, kept, normals, graph, e, cd.to_bits())
    };
    let one = on_threads(1, run);
    let three = on_threads(3, run);
    assert!(one == three, "results differ between 1 and 3 threads");
}
