//! Material points filling an object's initial shape.

use robocraft_geom::{KdTree, Points};

use crate::error::{Result, SimError};
use crate::scene::{CloudFill, ObjectShape};

/// Material points of an object at rest.
#[derive(Clone, Debug)]
pub struct FilledObject {
    /// Particle positions, m, world frame.
    pub positions: Vec<[f32; 3]>,
    /// Rest volume each particle stands for, m³ (their sum is the object's volume).
    pub particle_volume: f32,
}

impl FilledObject {
    /// The object's volume, m³.
    pub fn volume(&self) -> f32 {
        self.particle_volume * self.positions.len() as f32
    }

    /// The object's height, m: the given height of a box or cylinder; for a cloud, the span of
    /// the particles' heights (jittered through their lattice cells, they reach its bounds).
    pub fn height(&self, shape: &ObjectShape) -> f32 {
        match shape {
            ObjectShape::Cuboid { size, .. } => size[2],
            ObjectShape::Cylinder { height, .. } => *height,
            ObjectShape::Cloud { .. } => {
                let (lo, hi) = self
                    .positions
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                        (lo.min(p[2]), hi.max(p[2]))
                    });
                if lo > hi {
                    0.0
                } else {
                    hi - lo
                }
            }
        }
    }

    /// The object's xy centre: the given centre of a box or cylinder, the particles' centroid
    /// for a cloud (`shape` is the one this object was filled from).
    pub fn center_xy(&self, shape: &ObjectShape) -> [f32; 2] {
        match shape {
            ObjectShape::Cuboid { center, .. } | ObjectShape::Cylinder { center, .. } => {
                [center[0], center[1]]
            }
            ObjectShape::Cloud { .. } => {
                let n = self.positions.len().max(1) as f64;
                let (x, y) = self.positions.iter().fold((0.0f64, 0.0f64), |(x, y), p| {
                    (x + p[0] as f64, y + p[1] as f64)
                });
                [(x / n) as f32, (y / n) as f32]
            }
        }
    }
}

/// Seed of the stratified jitter: fixed, so a scene always fills the same way.
const FILL_SEED: u64 = 0x5eed_0b1e;

/// Moves each lattice point uniformly within its own lattice cell (`step` m per axis), so the
/// points keep the lattice's uniform density but lose its regularity, which otherwise aliases
/// with the grid and with any voxel measure of the shape. Points stay inside `[lo, hi]`.
fn jitter(points: &mut [[f32; 3]], step: [f32; 3]) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(FILL_SEED);
    for p in points.iter_mut() {
        for a in 0..3 {
            p[a] += (rng.random::<f32>() - 0.5) * step[a];
        }
    }
}

/// A lattice of about `target` points with spacing chosen so the points fill `inside` over the
/// box `[lo, hi]`, one point jittered within each lattice cell.
fn lattice_fill(
    lo: [f32; 3],
    hi: [f32; 3],
    target: usize,
    inside: &dyn Fn(&[f32; 3]) -> bool,
) -> FilledObject {
    let fill = |s: f32| -> Vec<[f32; 3]> {
        let n = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / s).ceil() as usize).max(1));
        let mut pts = Vec::new();
        for i in 0..n[0] {
            for j in 0..n[1] {
                for k in 0..n[2] {
                    let p = [
                        lo[0] + (i as f32 + 0.5) * s,
                        lo[1] + (j as f32 + 0.5) * s,
                        lo[2] + (k as f32 + 0.5) * s,
                    ];
                    if inside(&p) {
                        pts.push(p);
                    }
                }
            }
        }
        pts
    };
    let box_volume: f32 = (0..3).map(|a| hi[a] - lo[a]).product();
    // Two passes: measure the solid's volume on a first lattice, then space for `target`.
    let mut s = (box_volume / target as f32).cbrt();
    for _ in 0..2 {
        let count = fill(s).len().max(1);
        let volume = count as f32 * s * s * s;
        s = (volume / target as f32).cbrt();
    }
    let mut positions = fill(s);
    // Jitter only where the shape test says the moved point is still inside.
    let kept = positions.clone();
    jitter(&mut positions, [s; 3]);
    for (p, k) in positions.iter_mut().zip(&kept) {
        if !inside(p) {
            *p = *k;
        }
    }
    FilledObject {
        positions,
        particle_volume: s * s * s,
    }
}

/// The particle spacing `(V / N)^(1/3)`, m, of `particles` particles standing for the object
/// of `spec` (its volume as filled with its own particle count): the unit DESIGN.md's
/// figures are given in (6.7 mm for the default block at 300 particles).
pub fn particle_spacing(spec: &crate::scene::ObjectSpec, particles: usize) -> Result<f64> {
    let filled = fill_object(&spec.shape, spec.particles)?;
    Ok((filled.volume() as f64 / particles.max(1) as f64).cbrt())
}

/// Fills `shape` with about `target` particles.
pub fn fill_object(shape: &ObjectShape, target: usize) -> Result<FilledObject> {
    match shape {
        ObjectShape::Cuboid { size, center } => {
            // Per-axis counts so the lattice fills the box exactly.
            let s = (size[0] * size[1] * size[2] / target as f32).cbrt();
            let n = size.map(|l| ((l / s).round() as usize).max(1));
            let step = [0, 1, 2].map(|a| size[a] / n[a] as f32);
            let mut positions = Vec::with_capacity(n[0] * n[1] * n[2]);
            for i in 0..n[0] {
                for j in 0..n[1] {
                    for k in 0..n[2] {
                        positions.push([
                            center[0] - 0.5 * size[0] + (i as f32 + 0.5) * step[0],
                            center[1] - 0.5 * size[1] + (j as f32 + 0.5) * step[1],
                            center[2] - 0.5 * size[2] + (k as f32 + 0.5) * step[2],
                        ]);
                    }
                }
            }
            jitter(&mut positions, step);
            Ok(FilledObject {
                positions,
                particle_volume: step[0] * step[1] * step[2],
            })
        }
        ObjectShape::Cylinder {
            radius,
            height,
            center,
        } => {
            let (r, h, c) = (*radius, *height, *center);
            let lo = [c[0] - r, c[1] - r, c[2] - 0.5 * h];
            let hi = [c[0] + r, c[1] + r, c[2] + 0.5 * h];
            let filled = lattice_fill(lo, hi, target, &|p| {
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                dx * dx + dy * dy <= r * r
            });
            Ok(filled)
        }
        ObjectShape::Cloud { path, fill } => {
            let cloud = Points::read(path)?;
            if cloud.len() < 4 {
                return Err(SimError::File {
                    path: path.clone(),
                    reason: format!(
                        "{} points cannot enclose a solid (need at least 4)",
                        cloud.len()
                    ),
                });
            }
            let filled = match fill {
                CloudFill::ConvexHull => {
                    fill_hull(&cloud, target).map_err(|reason| SimError::File {
                        path: path.clone(),
                        reason,
                    })?
                }
                CloudFill::Balls => fill_balls(&cloud, target)?,
            };
            if filled.positions.is_empty() {
                return Err(SimError::File {
                    path: path.clone(),
                    reason: "the cloud encloses no volume".into(),
                });
            }
            Ok(filled)
        }
    }
}

fn fill_hull(cloud: &Points, target: usize) -> std::result::Result<FilledObject, String> {
    let hull = robocraft_geom::ops::ConvexHull::new(cloud).map_err(|e| e.to_string())?;
    let (lo, hi) = hull.bounds();
    Ok(lattice_fill(lo, hi, target, &|p| hull.contains(p)))
}

fn fill_balls(cloud: &Points, target: usize) -> Result<FilledObject> {
    let tree = KdTree::build(cloud)?;
    let mut nn: Vec<f32> = cloud
        .iter()
        .map(|p| tree.knn(p, 2).get(1).map_or(0.0, |&(_, d)| d))
        .collect();
    nn.sort_by(|a, b| a.total_cmp(b));
    let radius = 1.5 * nn[nn.len() / 2];
    let (mut lo, mut hi) = cloud.bounds().expect("non-empty");
    for a in 0..3 {
        lo[a] -= radius;
        hi[a] += radius;
    }
    // The table bounds every object from below.
    lo[2] = lo[2].max(0.0);
    Ok(lattice_fill(lo, hi, target, &|p| {
        tree.nearest(p).1 <= radius
    }))
}

/// A solid of `volume` m³ rebuilt around `points` (an object seen as a sparse sample of its
/// material, e.g. the 300 particles perception gives): the lattice points, spaced for
/// `target` particles, where the points' density (a Gaussian kernel as wide as their median
/// spacing) is highest, as many as fill `volume`. Where the true solid's volume is known
/// (plasticine keeps it), the density's level set then sits where the material ends: a
/// union of balls around the points would instead bulge out by its radius at the surface and
/// leave voids between them inside. The table bounds the solid from below, and the points'
/// mirror images under it stand for the material the table cuts off the kernel.
pub fn fill_around(points: &[[f32; 3]], volume: f32, target: usize) -> Result<FilledObject> {
    let bad =
        |reason: String| SimError::Scene(format!("rebuilding a solid around points: {reason}"));
    if points.len() < 4 {
        return Err(bad(format!(
            "{} points cannot enclose a solid (need at least 4)",
            points.len()
        )));
    }
    if points.iter().flatten().any(|v| !v.is_finite()) {
        return Err(bad("a point is not finite".into()));
    }
    if !(volume.is_finite() && volume > 0.0) || target == 0 {
        return Err(bad(format!(
            "volume {volume} m³ and {target} particles: both must be positive"
        )));
    }
    let tree = KdTree::build(points)?;
    let mut nn: Vec<f32> = points
        .iter()
        .map(|p| tree.knn(p, 2).get(1).map_or(0.0, |&(_, d)| d))
        .collect();
    nn.sort_by(|a, b| a.total_cmp(b));
    let h = nn[nn.len() / 2].max(1e-6);
    let mut mirrored = points.to_vec();
    mirrored.extend(points.iter().map(|p| [p[0], p[1], -p[2]]));
    let s = (volume / target as f32).cbrt();
    // The level set lies within about a kernel width of the points.
    let margin = 2.0 * h + 2.0 * s;
    let (mut lo, mut hi) = robocraft_geom::points::bounds(points).expect("non-empty");
    for a in 0..3 {
        lo[a] -= margin;
        hi[a] += margin;
    }
    lo[2] = lo[2].max(0.0);
    let n = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / s).ceil() as usize).max(1));
    let inv = 1.0 / (2.0 * h * h);
    let reach = 3.0 * h;
    let at = |i: usize, j: usize, k: usize| -> [f32; 3] {
        [
            lo[0] + (i as f32 + 0.5) * s,
            lo[1] + (j as f32 + 0.5) * s,
            lo[2] + (k as f32 + 0.5) * s,
        ]
    };
    // Each point's kernel splatted onto the lattice points within three widths of it.
    let mut field = vec![0.0f32; n[0] * n[1] * n[2]];
    for q in &mirrored {
        let span = |a: usize| -> (usize, usize) {
            let first = ((q[a] - reach - lo[a]) / s - 0.5).ceil().max(0.0) as usize;
            let last = ((q[a] + reach - lo[a]) / s - 0.5).floor();
            (first, (last.max(-1.0) + 1.0).min(n[a] as f32) as usize)
        };
        let (xs, ys, zs) = (span(0), span(1), span(2));
        for i in xs.0..xs.1 {
            for j in ys.0..ys.1 {
                for k in zs.0..zs.1 {
                    let p = at(i, j, k);
                    let d2: f32 = (0..3).map(|a| (p[a] - q[a]) * (p[a] - q[a])).sum();
                    if d2 < reach * reach {
                        field[(i * n[1] + j) * n[2] + k] += (-d2 * inv).exp();
                    }
                }
            }
        }
    }
    let density = |p: &[f32; 3]| -> f32 {
        mirrored
            .iter()
            .map(|q| (0..3).map(|a| (p[a] - q[a]) * (p[a] - q[a])).sum::<f32>())
            .filter(|&d2| d2 < reach * reach)
            .map(|d2| (-d2 * inv).exp())
            .sum()
    };
    let mut lattice = Vec::with_capacity(field.len());
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                lattice.push((field[(i * n[1] + j) * n[2] + k], at(i, j, k)));
            }
        }
    }
    if lattice.len() <= target {
        return Err(bad(format!(
            "{volume} m³ needs more room than {} lattice points around the points give",
            lattice.len()
        )));
    }
    // Densest first; ties keep the lattice order (a stable sort), so the fill is deterministic.
    lattice.sort_by(|a, b| b.0.total_cmp(&a.0));
    let level = lattice[target - 1].0;
    if level <= 1e-3 {
        return Err(bad(format!(
            "{} points are too few or too far apart to enclose {volume} m³",
            points.len()
        )));
    }
    let kept: Vec<[f32; 3]> = lattice[..target].iter().map(|&(_, p)| p).collect();
    let mut positions = kept.clone();
    jitter(&mut positions, [s; 3]);
    for (p, k) in positions.iter_mut().zip(&kept) {
        if p[2] < 0.0 || density(p) < level {
            *p = *k;
        }
    }
    Ok(FilledObject {
        positions,
        particle_volume: volume / target as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_fill_is_exact() {
        let f = fill_object(
            &ObjectShape::Cuboid {
                size: [0.06, 0.06, 0.025],
                center: [0.0, 0.0, 0.0125],
            },
            12_000,
        )
        .unwrap();
        assert!((f.volume() - 0.06 * 0.06 * 0.025).abs() < 1e-9);
        assert!((f.positions.len() as f32 / 12_000.0 - 1.0).abs() < 0.1);
        let (lo, hi) = robocraft_geom::points::bounds(&f.positions).unwrap();
        assert!(lo[2] >= 0.0 && hi[2] <= 0.025 && lo[0] >= -0.03 && hi[0] <= 0.03);
    }

    #[test]
    fn cylinder_volume_close_to_analytic() {
        let f = fill_object(
            &ObjectShape::Cylinder {
                radius: 0.03,
                height: 0.03,
                center: [0.0, 0.0, 0.015],
            },
            8_000,
        )
        .unwrap();
        let v = std::f32::consts::PI * 0.03 * 0.03 * 0.03;
        assert!((f.volume() / v - 1.0).abs() < 0.05, "{} vs {v}", f.volume());
    }

    fn write_cloud(name: &str, points: &[[f32; 3]]) -> std::path::PathBuf {
        let path =
            std::env::temp_dir().join(format!("robocraft-fill-{}-{name}.npy", std::process::id()));
        Points::new(points.to_vec()).write(&path).unwrap();
        path
    }

    #[test]
    fn convex_hull_of_a_cloud_is_filled() {
        // The eight corners and some interior points of a 4 × 4 × 2 cm box.
        let mut pts = Vec::new();
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    pts.push([
                        -0.02 + 0.04 * i as f32,
                        -0.02 + 0.04 * j as f32,
                        0.02 * k as f32,
                    ]);
                }
            }
        }
        pts.push([0.0, 0.0, 0.01]);
        let path = write_cloud("hull", &pts);
        let shape = ObjectShape::Cloud {
            path: path.clone(),
            fill: CloudFill::ConvexHull,
        };
        let f = fill_object(&shape, 4000).unwrap();
        let _ = std::fs::remove_file(&path);
        let v = 0.04 * 0.04 * 0.02;
        assert!((f.volume() / v - 1.0).abs() < 0.05, "{} vs {v}", f.volume());
        assert!(f
            .positions
            .iter()
            .all(|p| p[0].abs() <= 0.02 && p[2] >= 0.0 && p[2] <= 0.02));
        // Its height, as the targets read it, is the hull's 2 cm to within a per cent.
        let h = f.height(&shape);
        assert!((h / 0.02 - 1.0).abs() < 0.01, "height {h}");
    }

    #[test]
    fn balls_fill_keeps_a_non_convex_shape() {
        // An L of dense samples: the notch must stay empty, which a convex hull would fill.
        let mut pts = Vec::new();
        let s = 0.002;
        for i in 0..20 {
            for j in 0..20 {
                for k in 0..5 {
                    let (x, y) = (i as f32 * s, j as f32 * s);
                    if x < 0.012 || y < 0.012 {
                        pts.push([x, y, 0.001 + k as f32 * s]);
                    }
                }
            }
        }
        let path = write_cloud("balls", &pts);
        let shape = ObjectShape::Cloud {
            path: path.clone(),
            fill: CloudFill::Balls,
        };
        let f = fill_object(&shape, 3000).unwrap();
        let _ = std::fs::remove_file(&path);
        let in_notch = f
            .positions
            .iter()
            .filter(|p| p[0] > 0.02 && p[1] > 0.02)
            .count();
        assert_eq!(in_notch, 0);
        // The balls' radius is 1.5 × the samples' 2 mm spacing: nothing lies farther out.
        let (lo, hi) = robocraft_geom::points::bounds(&f.positions).unwrap();
        assert!(
            lo[0] >= -0.0030001 && hi[0] <= 0.038 + 0.0030001,
            "{lo:?} {hi:?}"
        );
        assert!(
            (f.positions.len() as f32 / 3000.0 - 1.0).abs() < 0.15,
            "{}",
            f.positions.len()
        );
    }

    #[test]
    fn a_missing_or_bad_cloud_names_the_file() {
        let shape = ObjectShape::Cloud {
            path: "/nonexistent/object.npy".into(),
            fill: CloudFill::ConvexHull,
        };
        let msg = fill_object(&shape, 100).unwrap_err().to_string();
        assert!(msg.contains("/nonexistent/object.npy"), "{msg}");
        let path = write_cloud(
            "flat",
            &[
                [0.0, 0.0, 0.0],
                [0.01, 0.0, 0.0],
                [0.0, 0.01, 0.0],
                [0.01, 0.01, 0.0],
            ],
        );
        let shape = ObjectShape::Cloud {
            path: path.clone(),
            fill: CloudFill::ConvexHull,
        };
        let msg = fill_object(&shape, 100).unwrap_err().to_string();
        let _ = std::fs::remove_file(&path);
        assert!(
            msg.contains("robocraft-fill") && msg.contains("hull"),
            "{msg}"
        );
    }
}
