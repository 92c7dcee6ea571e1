//! Point-cloud operations: sampling, down-sampling, clean-up, plane fitting, normals and
//! neighbour graphs. Deterministic for a given input (and seed, where one is taken), whatever
//! the number of threads.

pub mod crop;
pub mod fps;
pub mod graph;
pub mod hull;
pub mod normals;
pub mod outlier;
pub mod ransac;
pub mod voxel;

pub use crop::crop_box;
pub use fps::farthest_point_sampling;
pub use graph::{radius_graph, Edges};
pub use hull::ConvexHull;
pub use normals::{estimate_normals, orient_outward, orient_toward};
pub use outlier::{statistical_outlier_removal, OutlierParams};
pub use ransac::{segment_plane, PlaneFit, RansacParams};
pub use voxel::{voxel_clusters, voxel_downsample, VoxelClusters};
