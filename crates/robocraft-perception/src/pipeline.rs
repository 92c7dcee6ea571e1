//! The stages, each a function of its inputs and its parameters.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use robocraft_geom::ops::{
    crop_box, farthest_point_sampling, segment_plane, statistical_outlier_removal,
    voxel_downsample, OutlierParams, RansacParams,
};
use robocraft_geom::ColliderShape;
use robocraft_geom::{Camera, KdTree, Points};
use robocraft_rgbd::RgbdImage;

use crate::error::{PerceptionError, Result};
use crate::params::{CarvingParams, ColorParams, PriorParams, SamplingParams, Workspace};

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

/// Voxel down-sampling and statistical outliers: the cloud the particles are chosen from.
pub(crate) fn clean_samples(samples: &Points, params: &SamplingParams) -> Result<Vec<[f32; 3]>> {
    without_outliers(
        &voxel_downsample(samples, params.voxel)?,
        &params.outliers,
        params.particles,
        "post-processing",
    )
}

/// `points` without statistical outliers, refused (naming `stage`) when fewer than the
/// `particles` asked remain.
pub(crate) fn without_outliers(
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
