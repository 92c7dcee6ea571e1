//! Statistical outlier removal.

use crate::error::{GeomError, Result};
use crate::spatial::KdTree;

/// Parameters of [`statistical_outlier_removal`]; defaults are Open3D's in the anchor pipeline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlierParams {
    /// Neighbours whose mean distance is measured, not counting the point itself. Default 20.
    pub neighbors: usize,
    /// A point is kept when its mean neighbour distance is at most the cloud's mean plus
    /// `std_ratio` standard deviations. Default 2.0.
    pub std_ratio: f32,
}

impl Default for OutlierParams {
    fn default() -> Self {
        OutlierParams {
            neighbors: 20,
            std_ratio: 2.0,
        }
    }
}

/// Indices (ascending) of the points whose mean distance to their `neighbors` nearest neighbours
/// is within `std_ratio` standard deviations above the cloud's mean of that quantity.
pub fn statistical_outlier_removal(
    points: &[[f32; 3]],
    params: &OutlierParams,
) -> Result<Vec<usize>> {
    if params.neighbors == 0 {
        return Err(GeomError::param("neighbors", "must be at least 1"));
    }
    if !(params.std_ratio.is_finite() && params.std_ratio >= 0.0) {
        return Err(GeomError::param(
            "std_ratio",
            format!("must be non-negative, got {}", params.std_ratio),
        ));
    }
    if points.len() <= params.neighbors {
        return Ok((0..points.len()).collect());
    }
    let tree = KdTree::build(points)?;
    let k = params.neighbors + 1;
    let mean_distance: Vec<f64> = tree.map_knn(points, k, |_, knn| {
        // The first neighbour is the point itself (or a duplicate, at distance 0).
        knn[1..].iter().map(|&(_, d)| d as f64).sum::<f64>() / (knn.len() - 1) as f64
    });
    let n = mean_distance.len() as f64;
    let mean = mean_distance.iter().sum::<f64>() / n;
    let var = mean_distance
        .iter()
        .map(|d| (d - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0);
    let threshold = mean + params.std_ratio as f64 * var.sqrt();
    Ok((0..points.len())
        .filter(|&i| mean_distance[i] <= threshold)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn removes_isolated_points_and_keeps_the_surface() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut pts: Vec<[f32; 3]> = (0..4000)
            .map(|_| [rng.random::<f32>() * 0.1, rng.random::<f32>() * 0.1, 0.0])
            .collect();
        let n_plane = pts.len();
        pts.extend((0..40).map(|_| {
            [
                rng.random::<f32>() * 0.4 - 0.15,
                rng.random::<f32>() * 0.4 - 0.15,
                0.05 + rng.random::<f32>() * 0.2,
            ]
        }));
        let kept = statistical_outlier_removal(&pts, &OutlierParams::default()).unwrap();
        let outliers_kept = kept.iter().filter(|&&i| i >= n_plane).count();
        let plane_kept = kept.iter().filter(|&&i| i < n_plane).count();
        assert_eq!(outliers_kept, 0);
        assert!(plane_kept as f32 > 0.95 * n_plane as f32, "{plane_kept}");
    }
}
