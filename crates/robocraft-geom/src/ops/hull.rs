//! Convex hulls as the intersection of their facets' half-spaces.

use crate::error::{GeomError, Result};

/// A 3-D convex hull: its facet planes (outward unit normal, offset) and its bounds.
#[derive(Clone, Debug)]
pub struct ConvexHull {
    planes: Vec<([f64; 3], f64)>,
    lo: [f32; 3],
    hi: [f32; 3],
}

impl ConvexHull {
    /// The hull of `points`; an error if they span no volume (fewer than four points, or all on
    /// a plane).
    pub fn new(points: &[[f32; 3]]) -> Result<ConvexHull> {
        let pts: Vec<Vec<f64>> = points
            .iter()
            .map(|p| p.iter().map(|&v| v as f64).collect())
            .collect();
        let hull = chull::ConvexHullWrapper::try_new(&pts, None).map_err(|e| {
            GeomError::param(
                "points",
                format!("they have no convex hull with volume ({e:?})"),
            )
        })?;
        let (verts, idx) = hull.vertices_indices();
        let n = verts.len() as f64;
        let centroid: Vec<f64> = (0..3)
            .map(|a| verts.iter().map(|v| v[a]).sum::<f64>() / n)
            .collect();
        // Facet planes oriented outward from the hull's vertex centroid.
        let planes = idx
            .chunks(3)
            .filter_map(|t| {
                let (a, b, c) = (&verts[t[0]], &verts[t[1]], &verts[t[2]]);
                let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                let mut nrm = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
                if len < 1e-18 {
                    return None;
                }
                nrm = nrm.map(|x| x / len);
                let mut off = nrm[0] * a[0] + nrm[1] * a[1] + nrm[2] * a[2];
                let side = nrm[0] * centroid[0] + nrm[1] * centroid[1] + nrm[2] * centroid[2] - off;
                if side > 0.0 {
                    nrm = nrm.map(|x| -x);
                    off = -off;
                }
                Some((nrm, off))
            })
            .collect();
        let (lo, hi) = crate::points::bounds(points).expect("a hull has points");
        Ok(ConvexHull { planes, lo, hi })
    }

    /// Whether `p` is inside or on the hull.
    pub fn contains(&self, p: &[f32; 3]) -> bool {
        let p = [p[0] as f64, p[1] as f64, p[2] as f64];
        self.planes
            .iter()
            .all(|(n, off)| n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - off <= 1e-9)
    }

    /// Bounds of the input points `(min, max)`, m.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        (self.lo, self.hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cube_contains_its_inside_only() {
        let mut pts = Vec::new();
        for i in 0..8 {
            pts.push([(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32]);
        }
        pts.push([0.5, 0.5, 0.5]);
        let h = ConvexHull::new(&pts).unwrap();
        assert!(h.contains(&[0.5, 0.2, 0.9]));
        assert!(!h.contains(&[1.1, 0.5, 0.5]));
        assert!(
            ConvexHull::new(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
                .is_err()
        );
    }
}
