//! The stages, each a function of its inputs and its parameters.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use robocraft_geom::ops::{
    crop_box, farthest_point_sampling, segment_plane, statistical_outlier_removal,
    voxel_downsample, OutlierParams, RansacParams,
};
use robocraft_geom::{Camera, KdTree, Points};
use robocraft_render::RgbdImage;
use robocraft_sim::ColliderShape;

use crate::error::{PerceptionError, Result};
use crate::params::{
    CarvingParams, ColorParams, PriorParams, SamplingParams, TrackingParams, Workspace,
};

/// World points with the colour of the pixel each came from.
#[derive(Clone, Debug, Default)]
pub struct ColoredCloud {
    /// Points, world frame, m.
    pub points: Vec<[f32; 3]>,
    /// 8-bit RGB per point.
    pub colors: Vec<[u8; 3]>,
    /// Index of the camera that saw each point (empty if unknown; the Poisson surface needs it).
    pub cameras: Vec<u8>,
}

/// One image row: its depth readings, and the points (with colour) inside the workspace.
type RowReadings = (usize, Vec<([f32; 3], [u8; 3])>);

/// Stage 1: every camera's depth back-projected to world points with colour, merged, keeping
/// only points inside `workspace` (the crop, done here so the table far away is never stored).
/// Cameras without images, or whose depth has no reading, are skipped with a warning naming
/// them.
pub fn back_project(
    cameras: &[Camera],
    images: &[Option<&RgbdImage>],
    workspace: &Workspace,
    warnings: &mut Vec<String>,
) -> Result<ColoredCloud> {
    let mut cloud = ColoredCloud::default();
    let mut used = 0;
    for (ci, (camera, image)) in cameras.iter().zip(images).enumerate() {
        let Some(image) = image else { continue };
        let (w, h) = (
            camera.intrinsics.width as usize,
            camera.intrinsics.height as usize,
        );
        if image.depth.len() != w * h || image.color.len() != w * h {
            warnings.push(format!(
                "back-projection: camera {}'s images are not {w}x{h}; it is left out",
                camera.name
            ));
            continue;
        }
        let rows: Vec<RowReadings> = image
            .depth
            .par_chunks(w)
            .enumerate()
            .map(|(v, row)| {
                let mut readings = 0;
                let mut out = Vec::new();
                for (u, &d) in row.iter().enumerate() {
                    if d == 0 {
                        continue;
                    }
                    readings += 1;
                    let p = camera.back_project(u as f32, v as f32, d as f32 / camera.depth_scale);
                    let p = [p.x, p.y, p.z];
                    if (0..3).all(|a| p[a] >= workspace.lo[a] && p[a] <= workspace.hi[a]) {
                        out.push((p, image.color[v * w + u]));
                    }
                }
                (readings, out)
            })
            .collect();
        if rows.iter().all(|(r, _)| *r == 0) {
            warnings.push(format!(
                "back-projection: camera {}'s depth image has no reading; it is left out",
                camera.name
            ));
            continue;
        }
        used += 1;
        for (_, row) in rows {
            for (p, c) in row {
                cloud.points.push(p);
                cloud.colors.push(c);
                cloud.cameras.push(ci as u8);
            }
        }
    }
    if used == 0 {
        return Err(PerceptionError::stage(
            "back-projection",
            "no camera has a usable depth image",
        ));
    }
    Ok(cloud)
}

fn select(cloud: &ColoredCloud, idx: &[usize]) -> ColoredCloud {
    ColoredCloud {
        points: idx.iter().map(|&i| cloud.points[i]).collect(),
        colors: idx.iter().map(|&i| cloud.colors[i]).collect(),
        // A cloud built by hand may not say which camera saw each point.
        cameras: if cloud.cameras.len() == cloud.points.len() {
            idx.iter().map(|&i| cloud.cameras[i]).collect()
        } else {
            Vec::new()
        },
    }
}

/// Stage 2: crop to the workspace, then drop the largest plane's inliers (the table).
pub fn remove_table(
    cloud: &ColoredCloud,
    workspace: &Workspace,
    plane: &RansacParams,
) -> Result<ColoredCloud> {
    let kept = select(cloud, &crop_box(&cloud.points, workspace.lo, workspace.hi));
    if kept.points.len() < 3 {
        return Err(PerceptionError::stage(
            "crop",
            format!(
                "only {} points inside the workspace {:?}..{:?} m",
                kept.points.len(),
                workspace.lo,
                workspace.hi
            ),
        ));
    }
    let fit = segment_plane(&kept.points, plane)?;
    let mut is_plane = vec![false; kept.points.len()];
    for &i in &fit.inliers {
        is_plane[i] = true;
    }
    // Whatever lies below the plane is table too (its underside never shows; noise does).
    let n = fit.plane.normal;
    let up = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let idx: Vec<usize> = (0..kept.points.len())
        .filter(|&i| {
            let p = Vector3::from(kept.points[i]);
            !is_plane[i] && up * (n.dot(&p) - fit.plane.offset) > 0.0
        })
        .collect();
    Ok(select(&kept, &idx))
}

/// Stage 3: the object's and the fingers' points by colour, the object's cleaned of outliers.
pub fn segment(
    cloud: &ColoredCloud,
    color: &ColorParams,
    outliers: &robocraft_geom::ops::OutlierParams,
) -> Result<(Points, Points)> {
    let object: Vec<[f32; 3]> = (0..cloud.points.len())
        .filter(|&i| color.object.contains(cloud.colors[i]))
        .map(|i| cloud.points[i])
        .collect();
    let fingers: Vec<[f32; 3]> = (0..cloud.points.len())
        .filter(|&i| color.finger.contains(cloud.colors[i]))
        .map(|i| cloud.points[i])
        .collect();
    if object.is_empty() {
        return Err(PerceptionError::stage(
            "colour mask",
            format!(
                "no object-coloured point (hue {:?}°) above the table in the workspace",
                color.object.hue
            ),
        ));
    }
    let keep = statistical_outlier_removal(&object, outliers)?;
    let object = Points::new(keep.iter().map(|&i| object[i]).collect());
    Ok((object, Points::new(fingers)))
}

/// An occupancy grid over a box: voxel (i, j, k) centred at `lo + voxel · (i, j, k) + voxel/2`.
#[derive(Clone, Debug)]
pub struct Occupancy {
    /// Lower corner of the grid, m.
    pub lo: [f32; 3],
    /// Voxel side, m.
    pub voxel: f32,
    /// Voxels per axis.
    pub dims: [usize; 3],
    /// x-fastest flags, `true` inside.
    pub inside: Vec<bool>,
}

impl Occupancy {
    /// Centre of voxel (i, j, k).
    pub fn center(&self, i: usize, j: usize, k: usize) -> [f32; 3] {
        [
            self.lo[0] + (i as f32 + 0.5) * self.voxel,
            self.lo[1] + (j as f32 + 0.5) * self.voxel,
            self.lo[2] + (k as f32 + 0.5) * self.voxel,
        ]
    }

    /// Voxels inside.
    pub fn count(&self) -> usize {
        self.inside.iter().filter(|&&v| v).count()
    }

    /// Centres of the voxels inside.
    pub fn centers(&self) -> Vec<[f32; 3]> {
        let [nx, ny, _] = self.dims;
        self.inside
            .iter()
            .enumerate()
            .filter(|(_, &v)| v)
            .map(|(n, _)| self.center(n % nx, (n / nx) % ny, n / (nx * ny)))
            .collect()
    }
}

/// Stage 4 (default surface): space carving. Over the box around the object's points, a voxel
/// is free when any camera measures a surface more than `margin` behind it along its ray (or
/// `weak_votes` cameras more than `weak_margin`), or when a camera sees it on a surface of
/// neither the object's nor the fingers' colour (the table beside the object, which depth alone
/// cannot tell from the object's bottom layer); what no camera sees through, and some camera sees
/// object or finger colour at, is kept. Objects and fingers both stop rays, so the kept region is
/// object ∪ fingers ∪ whatever they hide from every camera, as Poisson reconstruction of object
/// and finger points gives in the paper, without its tendency to close over occluded gaps.
/// `world_aligned` (for tracking) puts the grid's corner on a multiple of the voxel size.
pub fn carve(
    cameras: &[Camera],
    images: &[Option<&RgbdImage>],
    object: &Points,
    color: &ColorParams,
    params: &CarvingParams,
    world_aligned: bool,
) -> Result<Occupancy> {
    let (lo, hi) = object
        .bounds()
        .ok_or_else(|| PerceptionError::stage("carving", "no object point"))?;
    let pad = params.padding;
    // Never below the table: it is z = 0 in the world frame. Aligned to the world (for
    // tracking), a still object's voxels, and the samples drawn in them, stay put from frame
    // to frame whatever the noise does to its bounds.
    let snap = |v: f32| {
        if world_aligned {
            (v / params.voxel).floor() * params.voxel
        } else {
            v
        }
    };
    let lo = [snap(lo[0] - pad), snap(lo[1] - pad), 0.0];
    let hi = [hi[0] + pad, hi[1] + pad, hi[2] + pad];
    let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / params.voxel).ceil() as usize).max(1));
    let views: Vec<(robocraft_geom::Pose, &Camera, &RgbdImage)> = cameras
        .iter()
        .zip(images)
        .filter_map(|(c, im)| im.map(|im| (c.camera_from_world(), c, im)))
        .collect();
    let mut occ = Occupancy {
        lo,
        voxel: params.voxel,
        dims,
        inside: vec![false; dims[0] * dims[1] * dims[2]],
    };
    let [nx, ny, _] = dims;
    let center = |i: usize, j: usize, k: usize| {
        Vector3::new(
            lo[0] + (i as f32 + 0.5) * params.voxel,
            lo[1] + (j as f32 + 0.5) * params.voxel,
            lo[2] + (k as f32 + 0.5) * params.voxel,
        )
    };
    occ.inside
        .par_chunks_mut(nx * ny)
        .enumerate()
        .for_each(|(k, layer)| {
            for j in 0..ny {
                for i in 0..nx {
                    let c = center(i, j, k);
                    // Some camera must see object or finger colour where the voxel projects: the
                    // table's skirt around the object is as close to a surface as the object's
                    // own bottom layer, and only colour tells them apart.
                    let mut supported = false;
                    let mut free = false;
                    let mut weak = 0;
                    for (cam_from_world, cam, image) in &views {
                        let Some(p) = cam.project_camera_point(&cam_from_world.transform_point(&c))
                        else {
                            continue;
                        };
                        let (u, v) = (p.u.round(), p.v.round());
                        let (w, h) = (cam.intrinsics.width as f32, cam.intrinsics.height as f32);
                        if u < 0.0 || v < 0.0 || u >= w || v >= h {
                            continue;
                        }
                        let d = image.depth[v as usize * image.width + u as usize];
                        if d == 0 {
                            continue;
                        }
                        let measured = d as f32 / cam.depth_scale;
                        if p.depth < measured - params.margin {
                            free = true;
                            break;
                        }
                        if p.depth < measured - params.weak_margin {
                            weak += 1;
                        }
                        let rgb = image.color[v as usize * image.width + u as usize];
                        let ours = color.object.contains(rgb) || color.finger.contains(rgb);
                        // On a measured surface of another colour (the table right by the
                        // object): that surface is not the object's.
                        if !ours && p.depth > measured - params.margin {
                            free = true;
                            break;
                        }
                        supported |= ours;
                    }
                    layer[j * nx + i] = supported && !free && weak < params.weak_votes;
                }
            }
        });
    if occ.count() == 0 {
        return Err(PerceptionError::stage(
            "carving",
            "the depth images enclose no volume around the object's points",
        ));
    }
    Ok(occ)
}

/// Stage 5 (shape prior): points drawn uniformly inside the occupied voxels, those inside a
/// finger (its SDF below `finger_margin`) removed. `per_voxel_seed` (for tracking) draws each
/// voxel's points from the seed and the voxel's place in the world only, so a voxel inside in
/// two frames holds the same samples in both; otherwise one stream runs through all voxels.
pub fn sample_inside(
    occ: &Occupancy,
    fingers: &[ColliderShape],
    params: &SamplingParams,
    per_voxel_seed: bool,
) -> Result<Points> {
    let centers = occ.centers();
    let per_voxel = params.samples.div_ceil(centers.len()).max(1);
    let h = occ.voxel;
    let mut out = Vec::with_capacity(centers.len() * per_voxel);
    let mut stream = rand_chacha::ChaCha8Rng::seed_from_u64(params.seed);
    for c in &centers {
        let mut own;
        let rng = if per_voxel_seed {
            let cell = c.map(|v| (v / h).floor() as i64);
            own = rand_chacha::ChaCha8Rng::seed_from_u64(
                params.seed
                    ^ (cell[0] as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ (cell[1] as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                    ^ (cell[2] as u64).wrapping_mul(0x1656_67B1_9E37_79F9),
            );
            &mut own
        } else {
            &mut stream
        };
        for _ in 0..per_voxel {
            let p = [0, 1, 2].map(|a| c[a] + (rng.random::<f32>() - 0.5) * h);
            if fingers
                .iter()
                .all(|f| f.distance(&p) > params.finger_margin)
            {
                out.push(p);
            }
        }
    }
    if out.is_empty() {
        return Err(PerceptionError::stage(
            "shape prior",
            "every point of the surface lies inside the fingers",
        ));
    }
    Ok(Points::new(out))
}

/// Whether the fingers touch the object whose previous particles are `previous`.
pub fn fingers_touch(previous: &Points, fingers: &[ColliderShape], params: &PriorParams) -> bool {
    previous.iter().any(|p| {
        fingers
            .iter()
            .any(|f| f.distance(p) < params.contact_distance)
    })
}

/// Stage 6 (physics prior): while the fingers touch nothing the object is as it was, so the
/// previous particles that no current sample is near fill what this frame missed.
pub fn fill_from_previous(
    samples: &Points,
    previous: &Points,
    params: &PriorParams,
) -> Result<Points> {
    let tree = KdTree::build(samples)?;
    let r2 = params.gap_radius * params.gap_radius;
    let mut out = samples.to_vec();
    out.extend(previous.iter().filter(|p| tree.nearest(p).1 > r2).copied());
    Ok(Points::new(out))
}

/// Stage 7: voxel down-sampling, statistical outliers, farthest point sampling.
pub fn post_process(samples: &Points, params: &SamplingParams) -> Result<Points> {
    let clean = clean_samples(samples, params)?;
    let idx = farthest_point_sampling(&clean, params.particles, 0)?;
    Ok(Points::new(idx.iter().map(|&i| clean[i]).collect()))
}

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

/// Voxel down-sampling and statistical outliers: the cloud the particles are chosen from.
fn clean_samples(samples: &Points, params: &SamplingParams) -> Result<Vec<[f32; 3]>> {
    without_outliers(
        &voxel_downsample(samples, params.voxel)?,
        &params.outliers,
        params.particles,
        "post-processing",
    )
}

/// `points` without statistical outliers, refused (naming `stage`) when fewer than the
/// `particles` asked remain.
fn without_outliers(
    points: &Points,
    outliers: &OutlierParams,
    particles: usize,
    stage: &'static str,
) -> Result<Vec<[f32; 3]>> {
    let keep = statistical_outlier_removal(points, outliers)?;
    let clean: Vec<[f32; 3]> = keep.iter().map(|&i| points[i]).collect();
    if clean.len() < particles {
        return Err(PerceptionError::stage(
            stage,
            format!(
                "{} points after down-sampling and outlier removal, fewer than the {} particles \
                 asked",
                clean.len(),
                particles
            ),
        ));
    }
    Ok(clean)
}

#[cfg(test)]
mod tests {
    use super::*;
    use robocraft_geom::Capsule;

    fn table_and_box() -> ColoredCloud {
        let mut c = ColoredCloud::default();
        for i in 0..60 {
            for j in 0..60 {
                let (x, y) = (-0.09 + 0.003 * i as f32, -0.09 + 0.003 * j as f32);
                c.points
                    .push([x, y, 0.0005 * ((i * 7 + j * 3) % 3) as f32 - 0.0005]);
                c.colors.push([150, 150, 150]);
                if x.abs() < 0.03 && y.abs() < 0.03 {
                    c.points.push([x, y, 0.025]);
                    c.colors.push([40, 90, 215]);
                }
            }
        }
        c
    }

    #[test]
    fn the_table_goes_and_the_object_stays() {
        let c = table_and_box();
        let kept = remove_table(&c, &Workspace::default(), &RansacParams::default()).unwrap();
        assert!(!kept.points.is_empty());
        assert!(
            kept.points.iter().all(|p| p[2] > 0.02),
            "only the box's top remains"
        );
        let (object, fingers) =
            segment(&kept, &ColorParams::default(), &Default::default()).unwrap();
        assert!(object.len() > 300 && fingers.is_empty());
    }

    #[test]
    fn a_voxel_inside_two_grids_holds_the_same_samples() {
        let params = SamplingParams::default();
        let small = Occupancy {
            lo: [0.0; 3],
            voxel: 0.002,
            dims: [10, 10, 10],
            inside: vec![true; 1000],
        };
        // The same world voxels and more: the first 10 × 10 × 10 of them are the small grid's.
        let mut big = small.clone();
        big.dims = [12, 10, 10];
        big.inside = vec![true; 1200];
        // 6 draws a voxel in the small grid, 5 in the big one: the first 5 are the same.
        let a = sample_inside(&small, &[], &params, true).unwrap();
        let b = sample_inside(&big, &[], &params, true).unwrap();
        assert_eq!((a.len(), b.len()), (6000, 6000));
        let a: std::collections::HashSet<[u32; 3]> =
            a.iter().map(|p| p.map(f32::to_bits)).collect();
        let shared = b.iter().filter(|p| p[0] < 0.02).count();
        assert_eq!(shared, 5000);
        assert!(b
            .iter()
            .filter(|p| p[0] < 0.02)
            .all(|p| a.contains(&p.map(f32::to_bits))));
    }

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

    #[test]
    fn samples_avoid_the_fingers_and_the_prior_fills_only_gaps() {
        let occ = Occupancy {
            lo: [0.0; 3],
            voxel: 0.002,
            dims: [10, 10, 10],
            inside: vec![true; 1000],
        };
        let finger = ColliderShape::Capsule(Capsule {
            a: Vector3::new(0.01, 0.01, 0.0),
            b: Vector3::new(0.01, 0.01, 0.05),
            radius: 0.004,
        });
        let params = SamplingParams::default();
        let s = sample_inside(&occ, &[finger], &params, false).unwrap();
        assert!(s.len() > 3000);
        assert!(s.iter().all(|p| finger.distance(p) > params.finger_margin));
        let prior = PriorParams::default();
        let prev = Points::new(vec![[0.01, 0.01, 0.01], [0.05, 0.05, 0.05]]);
        assert!(fingers_touch(&prev, &[finger], &prior));
        let filled = fill_from_previous(&s, &prev, &prior).unwrap();
        // The point in the finger's hole (4 mm from any sample) and the far one are added.
        assert_eq!(filled.len(), s.len() + 2);
        let tiny = Points::new(vec![[0.0; 3]; 10]);
        let e = post_process(&tiny, &params).unwrap_err().to_string();
        assert!(e.starts_with("post-processing:"), "{e}");
    }
}
