//! Normal estimation by principal component analysis of each point's neighbourhood.

use nalgebra::{Matrix3, Vector3};

use crate::error::{GeomError, Result};
use crate::spatial::KdTree;

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3 × 3 matrix, in closed form:
/// eigenvalues by the trigonometric solution of the characteristic cubic, the eigenvector as the
/// longest cross product of two rows of `A − λI`. `None` for a zero or non-finite matrix.
pub(crate) fn smallest_eigenvector(a: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let scale = a.abs().max();
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let m = a / scale;
    let q = m.trace() / 3.0;
    let p1 = m[(0, 1)].powi(2) + m[(0, 2)].powi(2) + m[(1, 2)].powi(2);
    let p2 = (m[(0, 0)] - q).powi(2) + (m[(1, 1)] - q).powi(2) + (m[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-12 {
        // A multiple of the identity: every direction is an eigenvector.
        return Some(Vector3::z());
    }
    let b = (m - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    // The smallest root of the cubic.
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let s = m - Matrix3::identity() * lambda;
    let (r0, r1, r2) = (
        s.row(0).transpose(),
        s.row(1).transpose(),
        s.row(2).transpose(),
    );
    let candidates = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = candidates
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let n = best.norm();
    if n > 1e-18 {
        return Some(best / n);
    }
    // A repeated smallest eigenvalue (a line-like neighbourhood): any vector orthogonal to the
    // remaining row space works.
    let row = [r0, r1, r2]
        .into_iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let helper = if row.x.abs() < 0.9 * row.norm() {
        Vector3::x()
    } else {
        Vector3::y()
    };
    row.cross(&helper).try_normalize(1e-300)
}

/// Estimates a unit normal per point from the covariance of its `k` nearest neighbours (the
/// point included), as Open3D's `KDTreeSearchParamKNN` does. The sign is arbitrary: orient the
/// result with [`orient_toward`] or [`orient_outward`].
pub fn estimate_normals(points: &[[f32; 3]], k: usize) -> Result<Vec<[f32; 3]>> {
    if k < 3 {
        return Err(GeomError::param("k", "normals need at least 3 neighbours"));
    }
    if points.len() < 3 {
        return Err(GeomError::param(
            "points",
            format!("{} points, need at least 3", points.len()),
        ));
    }
    let tree = KdTree::build(points)?;
    Ok(tree.map_knn(points, k, |p, knn| {
        // Covariance about the neighbourhood mean, accumulated relative to the query
        // point so that small neighbourhoods far from the origin keep their precision.
        let mut sum = Vector3::<f64>::zeros();
        let mut outer = Matrix3::<f64>::zeros();
        for &(j, _) in knn.iter() {
            let q = points[j];
            let d = Vector3::new(
                (q[0] - p[0]) as f64,
                (q[1] - p[1]) as f64,
                (q[2] - p[2]) as f64,
            );
            sum += d;
            outer += d * d.transpose();
        }
        let n = knn.len() as f64;
        let mean = sum / n;
        let cov = outer / n - mean * mean.transpose();
        let normal = smallest_eigenvector(&cov).unwrap_or(Vector3::z());
        [normal.x as f32, normal.y as f32, normal.z as f32]
    }))
}

/// Flips normals to face `viewpoint` (a camera centre): `n · (viewpoint − p) ≥ 0`.
pub fn orient_toward(points: &[[f32; 3]], normals: &mut [[f32; 3]], viewpoint: [f32; 3]) {
    for (p, n) in points.iter().zip(normals.iter_mut()) {
        let dot: f32 = (0..3).map(|k| n[k] * (viewpoint[k] - p[k])).sum();
        if dot < 0.0 {
            *n = n.map(|v| -v);
        }
    }
}

/// Flips normals to point away from `center` (e.g. the centroid of a convex-ish object):
/// `n · (p − center) ≥ 0`.
pub fn orient_outward(points: &[[f32; 3]], normals: &mut [[f32; 3]], center: [f32; 3]) {
    for (p, n) in points.iter().zip(normals.iter_mut()) {
        let dot: f32 = (0..3).map(|k| n[k] * (p[k] - center[k])).sum();
        if dot < 0.0 {
            *n = n.map(|v| -v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn sphere_normals_point_outward_within_5_degrees() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let (c, r) = ([0.01f32, -0.02, 0.03], 0.03f32);
        let pts: Vec<[f32; 3]> = (0..5000)
            .map(|_| {
                let d = Vector3::new(
                    rng.random::<f32>() - 0.5,
                    rng.random::<f32>() - 0.5,
                    rng.random::<f32>() - 0.5,
                )
                .normalize();
                [c[0] + r * d.x, c[1] + r * d.y, c[2] + r * d.z]
            })
            .collect();
        let mut normals = estimate_normals(&pts, 30).unwrap();
        orient_outward(&pts, &mut normals, c);
        for (p, n) in pts.iter().zip(&normals) {
            let radial = Vector3::new(p[0] - c[0], p[1] - c[1], p[2] - c[2]).normalize();
            let angle = Vector3::from(*n).angle(&radial).to_degrees();
            assert!(angle < 5.0, "normal at {p:?} off by {angle}°");
        }
    }

    #[test]
    fn plane_normals_face_the_viewpoint() {
        let pts: Vec<[f32; 3]> = (0..400)
            .map(|i| [(i % 20) as f32 * 1e-3, (i / 20) as f32 * 1e-3, 0.2])
            .collect();
        let mut normals = estimate_normals(&pts, 10).unwrap();
        orient_toward(&pts, &mut normals, [0.0, 0.0, 1.0]);
        assert!(normals.iter().all(|n| n[2] > 0.9999));
        orient_toward(&pts, &mut normals, [0.0, 0.0, -1.0]);
        assert!(normals.iter().all(|n| n[2] < -0.9999));
    }

    #[test]
    fn closed_form_eigenvector_matches_nalgebra() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
        for _ in 0..500 {
            let m = Matrix3::<f64>::from_fn(|_, _| rng.random::<f64>() - 0.5);
            let a = m * m.transpose() + Matrix3::identity() * 1e-3;
            let v = smallest_eigenvector(&a).unwrap();
            let eig = a.symmetric_eigen();
            let k = eig.eigenvalues.imin();
            let want = eig.eigenvectors.column(k);
            assert!(v.dot(&want).abs() > 1.0 - 1e-6, "{v:?} vs {want:?}");
        }
    }
}
