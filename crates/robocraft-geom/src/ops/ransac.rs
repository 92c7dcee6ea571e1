//! RANSAC plane segmentation (the table).

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::error::{GeomError, Result};
use crate::ops::normals::smallest_eigenvector;
use crate::sdf::Plane;

/// Parameters of [`segment_plane`]; defaults are the anchor pipeline's Open3D call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacParams {
    /// A point is an inlier when within this distance of the plane, metres. Default 0.005.
    pub distance_threshold: f32,
    /// Points per hypothesis. Default 3.
    pub ransac_n: usize,
    /// Most hypotheses tried. Default 1000.
    pub max_iterations: usize,
    /// Stop once the chance of having missed a better plane is below `1 - probability`
    /// (the adaptive bound of Fischler & Bolles). Default 0.99999999, Open3D's.
    pub probability: f64,
    /// Seed of the hypothesis sampler.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            distance_threshold: 0.005,
            ransac_n: 3,
            max_iterations: 1000,
            probability: 0.99999999,
            seed: 0,
        }
    }
}

/// A fitted plane and the points on it.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneFit {
    /// The plane, refined by least squares on the inliers; normal oriented with `z ≥ 0`.
    pub plane: Plane,
    /// Indices of the inliers of the refined plane, ascending.
    pub inliers: Vec<usize>,
    /// Hypotheses evaluated before stopping.
    pub iterations: usize,
}

/// Hypotheses scored per parallel batch. A fixed size keeps results independent of thread count.
const BATCH: usize = 8;

/// Finds the plane with the most inliers by RANSAC, then refits it by least squares on them.
pub fn segment_plane(points: &[[f32; 3]], params: &RansacParams) -> Result<PlaneFit> {
    let n = points.len();
    if params.ransac_n < 3 {
        return Err(GeomError::param(
            "ransac_n",
            "a plane needs at least 3 points",
        ));
    }
    if n < params.ransac_n {
        return Err(GeomError::param(
            "points",
            format!("{n} points, need at least {}", params.ransac_n),
        ));
    }
    if params.distance_threshold.is_nan() || params.distance_threshold <= 0.0 {
        return Err(GeomError::param("distance_threshold", "must be positive"));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut best: Option<(usize, f64, Plane)> = None;
    let mut needed = params.max_iterations;
    let mut done = 0;
    while done < needed.min(params.max_iterations) {
        let batch: Vec<Option<Plane>> = (0..BATCH)
            .map(|_| {
                let sample: Vec<usize> = (0..params.ransac_n)
                    .map(|_| rng.random_range(0..n))
                    .collect();
                fit_plane(points, &sample)
            })
            .collect();
        let scores: Vec<Option<(usize, f64)>> = batch
            .par_iter()
            .map(|p| p.map(|p| score(points, &p, params.distance_threshold)))
            .collect();
        for (plane, s) in batch.iter().zip(scores) {
            if done >= needed.min(params.max_iterations) {
                break;
            }
            done += 1;
            let (Some(plane), Some((count, error))) = (plane, s) else {
                continue;
            };
            let better = match &best {
                None => true,
                Some((c, e, _)) => count > *c || (count == *c && error < *e),
            };
            if better && count > 0 {
                best = Some((count, error, *plane));
                let ratio = count as f64 / n as f64;
                let p_good = ratio.powi(params.ransac_n as i32);
                if p_good >= 1.0 {
                    needed = done;
                } else if p_good > 0.0 {
                    let k = ((1.0 - params.probability).ln() / (1.0 - p_good).ln()).ceil();
                    needed = (k as usize).max(1);
                }
            }
        }
    }
    let (_, _, plane) = best.ok_or_else(|| {
        GeomError::param(
            "points",
            "no non-degenerate plane found (collinear points?)",
        )
    })?;
    let inliers = inlier_indices(points, &plane, params.distance_threshold);
    let refined = fit_plane(points, &inliers).unwrap_or(plane);
    let mut inliers = inlier_indices(points, &refined, params.distance_threshold);
    let plane = if inliers.len() >= params.ransac_n {
        refined
    } else {
        inliers = inlier_indices(points, &plane, params.distance_threshold);
        plane
    };
    Ok(PlaneFit {
        plane,
        inliers,
        iterations: done,
    })
}

/// Inlier count and mean squared residual of the inliers.
fn score(points: &[[f32; 3]], plane: &Plane, threshold: f32) -> (usize, f64) {
    let (a, b, c, d) = (plane.normal.x, plane.normal.y, plane.normal.z, plane.offset);
    let mut count = 0usize;
    let mut err = 0f32;
    for p in points {
        let r = a * p[0] + b * p[1] + c * p[2] - d;
        if r.abs() < threshold {
            count += 1;
            err += r * r;
        }
    }
    (
        count,
        if count > 0 {
            err as f64 / count as f64
        } else {
            f64::INFINITY
        },
    )
}

fn inlier_indices(points: &[[f32; 3]], plane: &Plane, threshold: f32) -> Vec<usize> {
    points
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .filter(|(_, p)| {
            (plane.normal.x * p[0] + plane.normal.y * p[1] + plane.normal.z * p[2] - plane.offset)
                .abs()
                < threshold
        })
        .map(|(i, _)| i)
        .collect()
}

/// Least-squares plane through the points at `indices`; `None` if they are degenerate.
fn fit_plane(points: &[[f32; 3]], indices: &[usize]) -> Option<Plane> {
    if indices.len() < 3 {
        return None;
    }
    let mut mean = Vector3::<f64>::zeros();
    for &i in indices {
        mean += Vector3::from(points[i]).cast::<f64>();
    }
    mean /= indices.len() as f64;
    let mut cov = Matrix3::<f64>::zeros();
    for &i in indices {
        let d = Vector3::from(points[i]).cast::<f64>() - mean;
        cov += d * d.transpose();
    }
    let normal = smallest_eigenvector(&cov)?;
    // Three points on a line have a rank-1 scatter: no unique plane.
    let e = cov.symmetric_eigenvalues();
    let mut e = [e[0], e[1], e[2]];
    e.sort_by(f64::total_cmp);
    if e[1] <= 1e-12 * e[2].max(1e-300) {
        return None;
    }
    let normal = if normal.z < 0.0 { -normal } else { normal };
    Some(Plane {
        normal: normal.cast::<f32>(),
        offset: normal.dot(&mean) as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_tilted_plane_among_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let normal = Vector3::new(0.05f32, -0.08, 1.0).normalize();
        let offset = 0.012f32;
        let (u, v) = {
            let u = normal.cross(&Vector3::x()).normalize();
            (u, normal.cross(&u))
        };
        let mut pts = Vec::new();
        for _ in 0..7000 {
            let p = u * rng.random_range(-0.2..0.2)
                + v * rng.random_range(-0.2..0.2)
                + normal * (offset + rng.random_range(-0.001..0.001));
            pts.push([p.x, p.y, p.z]);
        }
        for _ in 0..3000 {
            pts.push([
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.1..0.2),
            ]);
        }
        let fit = segment_plane(&pts, &RansacParams::default()).unwrap();
        let angle = fit.plane.normal.angle(&normal).to_degrees();
        assert!(angle < 0.5, "normal off by {angle}°");
        // Distance between the planes at the origin of the patch.
        assert!(
            (fit.plane.offset - offset).abs() < 1e-3,
            "offset {}",
            fit.plane.offset
        );
        assert!(
            fit.inliers.len() >= 7000 && fit.inliers.len() < 7400,
            "{} inliers",
            fit.inliers.len()
        );
        assert!(fit.iterations < 1000, "adaptive stop did not trigger");
        let again = segment_plane(&pts, &RansacParams::default()).unwrap();
        assert_eq!(again, fit);
    }

    #[test]
    fn degenerate_input_is_an_error() {
        let line: Vec<[f32; 3]> = (0..50).map(|i| [i as f32, 0.0, 0.0]).collect();
        assert!(segment_plane(&line, &RansacParams::default()).is_err());
        assert!(segment_plane(&line[..2], &RansacParams::default()).is_err());
    }
}
