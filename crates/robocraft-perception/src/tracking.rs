//! Tracking: particles carried from frame to frame instead of a fresh farthest point sample,
//! so a still object keeps its particles and a deformed one carries them along.

use nalgebra::Vector3;
use rayon::prelude::*;
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_geom::{KdTree, Points};

use crate::error::Result;
use crate::params::{SamplingParams, TrackingParams};
use crate::pipeline::without_outliers;

/// Mean and covariance of a point cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    /// Mean, m.
    pub mean: Vector3<f64>,
    /// Covariance, m².
    pub covariance: nalgebra::Matrix3<f64>,
}

impl Moments {
    /// The moments of `points` (zero for none).
    pub fn of(points: &[[f32; 3]]) -> Moments {
        let n = points.len().max(1) as f64;
        let mean = points.iter().map(vector).sum::<Vector3<f64>>() / n;
        let covariance = points
            .iter()
            .map(|p| {
                let d = vector(p) - mean;
                d * d.transpose()
            })
            .sum::<nalgebra::Matrix3<f64>>()
            / n;
        Moments { mean, covariance }
    }
}

fn vector(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Stage 7 with temporal coherence: the particles are the previous frame's (or, without one,
/// the farthest point sample's), carried by the optimal transport map between Gaussians with
/// the moments they stand for and this frame's cloud's, then moved by Lloyd iterations to the
/// centroids of the clean samples nearest each. A still object keeps its particles and a
/// deformed one carries them along, instead of being sampled afresh a spacing away. A previous
/// frame of another particle count is set aside with a warning in `warnings`.
pub fn post_process_tracked(
    samples: &Points,
    previous: Option<&Points>,
    sampling: &SamplingParams,
    tracking: &TrackingParams,
    warnings: &mut Vec<String>,
) -> Result<Points> {
    // The samples are already one a carving voxel apart, uniform; a voxel grid aligned to the
    // cloud's corner would move them with every frame's noise.
    let clean = without_outliers(samples, &tracking.outliers, sampling.particles, "tracking")?;
    let (start, iterations) = match previous {
        Some(prev) if prev.len() == sampling.particles => {
            // Lloyd steps spread a change of the whole shape (a push, a squeeze) from the
            // boundary inward and stop at the first centroidal arrangement, which can lag the
            // object by millimetres within a grip; the map moves the whole set first.
            let start =
                transport_gaussian(prev, &standing_for(prev, &clean)?, &Moments::of(&clean));
            (start, tracking.iterations)
        }
        _ => {
            if let Some(prev) = previous {
                warnings.push(format!(
                    "the previous frame has {} particles, not {}: tracking starts again from a \
                     farthest point sample",
                    prev.len(),
                    sampling.particles
                ));
            }
            let idx = farthest_point_sampling(&clean, sampling.particles, 0)?;
            (
                idx.iter().map(|&i| clean[i]).collect(),
                tracking.first_iterations,
            )
        }
    };
    lloyd(&clean, start, iterations, tracking.tolerance)
}

/// The moments of the cloud `particles` stand for: their own spread plus that of each cell
/// (the points of `cloud` nearest a particle) about its particle.
fn standing_for(particles: &[[f32; 3]], cloud: &[[f32; 3]]) -> Result<Moments> {
    let tree = KdTree::build(particles)?;
    let own = Moments::of(particles);
    let within = cloud
        .par_iter()
        .map(|q| {
            let d = vector(q) - vector(&particles[tree.nearest(q).0]);
            d * d.transpose()
        })
        .reduce(nalgebra::Matrix3::zeros, |a, b| a + b)
        / cloud.len() as f64;
    Ok(Moments {
        mean: own.mean,
        covariance: own.covariance + within,
    })
}

/// `points` moved by the optimal transport map from the Gaussian with moments `from` to the one
/// with moments `to`; unmoved where either covariance is singular (a flat cloud).
pub fn transport_gaussian(points: &[[f32; 3]], from: &Moments, to: &Moments) -> Vec<[f32; 3]> {
    use nalgebra::{Matrix3, SymmetricEigen};
    let power = |c: &Matrix3<f64>, e: f64| -> Option<Matrix3<f64>> {
        let eig = SymmetricEigen::new(*c);
        if eig.eigenvalues.iter().any(|&l| l.is_nan() || l <= 1e-12) {
            return None;
        }
        let d = Matrix3::from_diagonal(&eig.eigenvalues.map(|l| l.powf(e)));
        Some(eig.eigenvectors * d * eig.eigenvectors.transpose())
    };
    // A = Σ₁^-½ (Σ₁^½ Σ₂ Σ₁^½)^½ Σ₁^-½, the symmetric map taking Σ₁ to Σ₂; a singular Σ₂ makes
    // the middle factor singular too.
    let map = (|| {
        let half = power(&from.covariance, 0.5)?;
        let inv_half = power(&from.covariance, -0.5)?;
        Some(inv_half * power(&(half * to.covariance * half), 0.5)? * inv_half)
    })();
    let Some(map) = map else {
        return points.to_vec();
    };
    points
        .iter()
        .map(|p| {
            let q = to.mean + map * (vector(p) - from.mean);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

/// Lloyd steps of `particles` over the point set `cloud`, at most `iterations`, until no
/// particle moves more than `tolerance` (m): each particle moves to the centroid of the points
/// nearer to it than to any other particle; one that no point is nearest moves to the point
/// nearest it, back onto the object.
pub fn lloyd(
    cloud: &[[f32; 3]],
    mut particles: Vec<[f32; 3]>,
    iterations: usize,
    tolerance: f32,
) -> Result<Points> {
    let cloud_tree = KdTree::build(cloud)?;
    let mut sum = vec![[0f64; 3]; particles.len()];
    let mut count = vec![0usize; particles.len()];
    let mut nearest = vec![0usize; cloud.len()];
    for _ in 0..iterations {
        let tree = KdTree::build(&particles)?;
        nearest
            .par_iter_mut()
            .zip(cloud.par_iter())
            .for_each(|(j, q)| *j = tree.nearest(q).0);
        sum.iter_mut().for_each(|s| *s = [0.0; 3]);
        count.iter_mut().for_each(|c| *c = 0);
        for (q, &j) in cloud.iter().zip(&nearest) {
            count[j] += 1;
            (0..3).for_each(|a| sum[j][a] += q[a] as f64);
        }
        let mut moved = 0f32;
        for (j, p) in particles.iter_mut().enumerate() {
            let to = if count[j] > 0 {
                sum[j].map(|v| (v / count[j] as f64) as f32)
            } else {
                cloud[cloud_tree.nearest(p).0]
            };
            moved = moved.max(robocraft_geom::points::dist2(p, &to));
            *p = to;
        }
        if moved <= tolerance * tolerance {
            break;
        }
    }
    Ok(Points::new(particles))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::post_process;
    use rand::{Rng, SeedableRng};

    /// A 6 × 6 × 2.5 cm block of samples, 2 mm apart with a little jitter, shifted by `offset`.
    fn block(offset: [f32; 3]) -> Points {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut out = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                for k in 0..12 {
                    let p = [i, j, k].map(|v| v as f32 * 0.002 + 0.001);
                    out.push(
                        [0, 1, 2].map(|a| p[a] + offset[a] + (rng.random::<f32>() - 0.5) * 0.0005),
                    );
                }
            }
        }
        Points::new(out)
    }

    #[test]
    fn the_gaussian_transport_map_matches_the_target_moments() {
        // Axis-aligned covariances: the map scales each axis by the ratio of the spreads.
        let from = Moments {
            mean: Vector3::new(0.0, 0.0, 0.0),
            covariance: nalgebra::Matrix3::from_diagonal(&Vector3::new(1.0, 4.0, 9.0)),
        };
        let to = Moments {
            mean: Vector3::new(1.0, -2.0, 0.5),
            covariance: nalgebra::Matrix3::from_diagonal(&Vector3::new(4.0, 4.0, 1.0)),
        };
        let got = transport_gaussian(&[[1.0, 1.0, 3.0]], &from, &to);
        let want = [1.0 + 2.0, -2.0 + 1.0, 0.5 + 1.0];
        assert!(
            (0..3).all(|a| (got[0][a] - want[a]).abs() < 1e-5),
            "{got:?}"
        );
        // Any cloud: its image has the target's moments.
        let cloud = block([0.0; 3]);
        let mut rotated = nalgebra::Matrix3::from_diagonal(&Vector3::new(2e-4, 1e-4, 3e-5));
        rotated[(0, 1)] = 5e-5;
        rotated[(1, 0)] = 5e-5;
        let target = Moments {
            mean: Vector3::new(0.01, 0.02, 0.03),
            covariance: rotated,
        };
        let moved = transport_gaussian(&cloud, &Moments::of(&cloud), &target);
        let m = Moments::of(&moved);
        assert!((m.mean - target.mean).norm() < 1e-6);
        assert!((m.covariance - target.covariance).norm() < 1e-8, "{m:?}");
        // A flat target has no map: the points stay.
        let flat = Moments {
            covariance: nalgebra::Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 0.0)),
            ..target
        };
        assert_eq!(
            transport_gaussian(&cloud, &Moments::of(&cloud), &flat),
            cloud.to_vec()
        );
    }

    #[test]
    fn tracked_particles_stay_on_a_still_block_and_follow_a_moved_one() {
        let sampling = SamplingParams::default();
        let tracking = TrackingParams::default();
        let still = block([0.0; 3]);
        let first =
            post_process_tracked(&still, None, &sampling, &tracking, &mut Vec::new()).unwrap();
        assert_eq!(first.len(), 300);
        let spacing = (0.06f32 * 0.06 * 0.024 / 300.0).cbrt();
        let cd =
            |a: &Points, b: &[[f32; 3]]| robocraft_geom::metrics::chamfer(a, b).unwrap() as f32;
        let mean_step = |a: &Points, b: &Points| {
            let n = a.len() as f32;
            [0, 1, 2].map(|k| {
                a.iter()
                    .zip(b.iter())
                    .map(|(p, q)| q[k] - p[k])
                    .sum::<f32>()
                    / n
            })
        };
        // A fresh farthest point sample of the same cloud is about a spacing away.
        let fresh = post_process(&still, &sampling).unwrap();
        let fresh_cd = cd(&first, &fresh);
        assert!(fresh_cd > 0.7 * spacing, "{fresh_cd}");
        // The same cloud again: the particles stay, a fraction of that away.
        let again =
            post_process_tracked(&still, Some(&first), &sampling, &tracking, &mut Vec::new())
                .unwrap();
        let still_cd = cd(&first, &again);
        assert!(
            still_cd < 0.2 * fresh_cd,
            "still: {still_cd} m, fresh {fresh_cd} m"
        );
        let step = mean_step(&first, &again);
        assert!(step.iter().all(|v| v.abs() < 2e-4), "still: moved {step:?}");
        // Pushed 3 mm along x: the particles go with it.
        let d = [0.003, 0.0, 0.0];
        let moved = post_process_tracked(
            &block(d),
            Some(&first),
            &sampling,
            &tracking,
            &mut Vec::new(),
        )
        .unwrap();
        let shifted: Vec<[f32; 3]> = first.iter().map(|p| [p[0] + d[0], p[1], p[2]]).collect();
        let moved_cd = cd(&moved, &shifted);
        assert!(
            moved_cd < 0.2 * fresh_cd,
            "pushed: {moved_cd} m, fresh {fresh_cd} m"
        );
        let step = mean_step(&first, &moved);
        assert!(
            (step[0] - d[0]).abs() < 0.1 * d[0] && step[1].abs() < 2e-4 && step[2].abs() < 2e-4,
            "pushed 3 mm along x: moved {step:?}"
        );
    }

    #[test]
    fn tracked_particles_reach_a_thin_rim_but_not_stray_samples() {
        // A block with a one-voxel rim pressed out along +x at the table, and a few stray
        // samples above it, as the fingers' shadow leaves.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut jitter = |p: [f32; 3]| p.map(|v| v + (rng.random::<f32>() - 0.5) * 0.0005);
        let mut cloud = block([0.0; 3]).into_inner();
        let rim: Vec<[f32; 3]> = (30..36)
            .flat_map(|i| (0..30).map(move |j| [i, j].map(|v| v as f32 * 0.002 + 0.001)))
            .map(|[x, y]| jitter([x, y, 0.001]))
            .collect();
        cloud.extend(&rim);
        let stray: Vec<[f32; 3]> = (0..6)
            .map(|i| [0.005 + 0.009 * i as f32, 0.03, 0.045])
            .collect();
        cloud.extend(&stray);
        let sampling = SamplingParams::default();
        // The rim's farthest sample from the particles, and the nearest stray sample's.
        let gaps = |tracking: &TrackingParams| {
            let particles = post_process_tracked(
                &Points::new(cloud.clone()),
                None,
                &sampling,
                tracking,
                &mut Vec::new(),
            )
            .unwrap();
            let tree = KdTree::build(&particles).unwrap();
            let rim = rim.iter().map(|q| tree.nearest(q).1).fold(0f32, f32::max);
            let stray = stray
                .iter()
                .map(|q| tree.nearest(q).1)
                .fold(f32::MAX, f32::min);
            (rim, stray)
        };
        let spacing = (0.06f32 * 0.06 * 0.024 / 300.0).cbrt();
        // A rim one voxel thin is the hardest case: its outer edge is 1.24 spacings from a
        // particle at the default 4 σ, 1.13 at 5 σ, and more than 2 at 1.5 σ.
        let (rim_gap, stray_gap) = gaps(&TrackingParams::default());
        assert!(
            rim_gap < 1.3 * spacing,
            "rim {rim_gap} m from the particles, spacing {spacing} m"
        );
        let mut loose = TrackingParams::default();
        loose.outliers.std_ratio = 5.0;
        let (loose_gap, _) = gaps(&loose);
        assert!(
            loose_gap < 1.2 * spacing,
            "5 σ: rim {loose_gap} m from the particles"
        );
        assert!(
            stray_gap > 0.01,
            "a particle {stray_gap} m from a stray sample"
        );
        // The post-processing's 1.5 σ would cut the rim off.
        let mut paper = TrackingParams::default();
        paper.outliers.std_ratio = 1.5;
        let (cut_gap, _) = gaps(&paper);
        assert!(
            cut_gap > 2.0 * spacing,
            "1.5 σ: rim {cut_gap} m from the particles"
        );
    }
}
