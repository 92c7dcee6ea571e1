//! Voxel-grid down-sampling.

use rayon::prelude::*;

use crate::error::{GeomError, Result};
use crate::points::Points;

/// Points grouped by the voxel they fall in, in compressed form: the points of voxel `v` are
/// `order[starts[v]..starts[v + 1]]`. Voxels are in ascending (x, y, z) grid order.
#[derive(Clone, Debug, PartialEq)]
pub struct VoxelClusters {
    /// Point indices, grouped by voxel, ascending within a voxel.
    pub order: Vec<u32>,
    /// Start of each voxel's group in `order`, plus a final end entry.
    pub starts: Vec<u32>,
}

impl VoxelClusters {
    /// Number of occupied voxels.
    pub fn len(&self) -> usize {
        self.starts.len() - 1
    }

    /// True when no voxel is occupied.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The point indices in voxel `v`.
    pub fn members(&self, v: usize) -> &[u32] {
        &self.order[self.starts[v] as usize..self.starts[v + 1] as usize]
    }

    /// The mean of `values` over each voxel (for colours, normals, or positions).
    pub fn mean<const D: usize>(&self, values: &[[f32; D]]) -> Vec<[f32; D]> {
        (0..self.len())
            .into_par_iter()
            .with_min_len(1024)
            .map(|v| {
                let members = self.members(v);
                let mut sum = [0f64; D];
                for &i in members {
                    for (s, &x) in sum.iter_mut().zip(&values[i as usize]) {
                        *s += x as f64;
                    }
                }
                sum.map(|s| (s / members.len() as f64) as f32)
            })
            .collect()
    }
}

/// Groups points into cubic voxels of side `voxel_size` metres, aligned to the cloud's minimum
/// corner (as Open3D does).
pub fn voxel_clusters(points: &[[f32; 3]], voxel_size: f32) -> Result<VoxelClusters> {
    if !(voxel_size > 0.0 && voxel_size.is_finite()) {
        return Err(GeomError::param(
            "voxel_size",
            format!("must be positive, got {voxel_size}"),
        ));
    }
    if points.is_empty() {
        return Ok(VoxelClusters {
            order: Vec::new(),
            starts: vec![0],
        });
    }
    let (lo, _) = crate::points::bounds(points).expect("non-empty");
    let inv = 1.0 / voxel_size as f64;
    let cell = |p: &[f32; 3], k: usize| ((p[k] as f64 - lo[k] as f64) * inv).floor() as u64;
    let max_cell = points
        .iter()
        .map(|p| (0..3).map(|k| cell(p, k)).max().unwrap_or(0))
        .max()
        .unwrap_or(0);
    if max_cell >= 1 << 21 {
        return Err(GeomError::param(
            "voxel_size",
            format!("{voxel_size} m gives over 2^21 voxels along an axis"),
        ));
    }
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .map(|(i, p)| {
            (
                (cell(p, 0) << 42) | (cell(p, 1) << 21) | cell(p, 2),
                i as u32,
            )
        })
        .collect();
    keyed.par_sort_unstable();
    let mut starts = Vec::new();
    let mut previous = u64::MAX;
    for (at, &(key, _)) in keyed.iter().enumerate() {
        if key != previous {
            starts.push(at as u32);
            previous = key;
        }
    }
    starts.push(keyed.len() as u32);
    Ok(VoxelClusters {
        order: keyed.into_iter().map(|(_, i)| i).collect(),
        starts,
    })
}

/// One point per occupied voxel: the centroid of the points inside it.
pub fn voxel_downsample(points: &[[f32; 3]], voxel_size: f32) -> Result<Points> {
    Ok(Points::new(
        voxel_clusters(points, voxel_size)?.mean(points),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_centroid_per_voxel() {
        let pts = [
            [0.0, 0.0, 0.0],
            [0.004, 0.0, 0.0],
            [0.011, 0.0, 0.0],
            [0.0, 0.0, 0.0151],
        ];
        let out = voxel_downsample(&pts, 0.005).unwrap();
        assert_eq!(out.len(), 3);
        assert!((out[0][0] - 0.002).abs() < 1e-7 && out[0][2] == 0.0);
        assert_eq!(out[1], [0.0, 0.0, 0.0151]);
        assert_eq!(out[2], [0.011, 0.0, 0.0]);
    }

    #[test]
    fn down_sampled_points_are_at_least_a_voxel_apart_per_cell() {
        let pts: Vec<[f32; 3]> = (0..1000)
            .map(|i| {
                [
                    (i % 10) as f32 * 1e-3,
                    (i / 10 % 10) as f32 * 1e-3,
                    (i / 100) as f32 * 1e-3,
                ]
            })
            .collect();
        let c = voxel_clusters(&pts, 0.0051).unwrap();
        assert_eq!(c.len(), 8);
        assert_eq!(c.order.len(), 1000);
        assert!(voxel_downsample(&pts, 0.0).is_err());
    }
}
