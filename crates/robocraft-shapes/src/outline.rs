//! Planar outlines: closed polygons, their area, centroid and inside test.

/// A region of the plane bounded by closed polygons that do not overlap one another (a glyph's
/// separate outer contours, or one shape's boundary). A point is inside when it is inside any
/// contour. Units are whatever the source gives (font units, a unit shape, or metres in world).
#[derive(Clone, Debug, PartialEq)]
pub struct Outline {
    contours: Vec<Vec<[f64; 2]>>,
}

/// A similarity of the plane without rotation: `world = scale * source + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Metres per source unit.
    pub scale: f64,
    /// World position of the source origin, m.
    pub offset: [f64; 2],
}

impl Placement {
    /// The world point of a source point.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.scale * p[0] + self.offset[0],
            self.scale * p[1] + self.offset[1],
        ]
    }

    /// The source point of a world point.
    pub fn invert(&self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] - self.offset[0]) / self.scale,
            (p[1] - self.offset[1]) / self.scale,
        ]
    }
}

/// Signed area of a closed polygon (positive when counter-clockwise).
pub fn signed_area(polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        * 0.5
}

/// Even-odd inside test of one closed polygon.
fn polygon_contains(polygon: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let n = polygon.len();
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

impl Outline {
    /// An outline from closed polygons (the last vertex joins the first; a repeated closing
    /// vertex is dropped). Polygons with fewer than three vertices are ignored. Every contour is
    /// stored counter-clockwise.
    pub fn new(contours: Vec<Vec<[f64; 2]>>) -> Outline {
        let contours = contours
            .into_iter()
            .filter_map(|mut c| {
                if c.len() > 1 && c.first() == c.last() {
                    c.pop();
                }
                if c.len() < 3 {
                    return None;
                }
                if signed_area(&c) < 0.0 {
                    c.reverse();
                }
                Some(c)
            })
            .collect();
        Outline { contours }
    }

    /// The closed polygons, counter-clockwise.
    pub fn contours(&self) -> &[Vec<[f64; 2]>] {
        &self.contours
    }

    /// Enclosed area, source units squared.
    pub fn area(&self) -> f64 {
        self.contours.iter().map(|c| signed_area(c)).sum()
    }

    /// Centroid of the enclosed area.
    pub fn centroid(&self) -> [f64; 2] {
        let (mut cx, mut cy, mut a) = (0.0, 0.0, 0.0);
        for c in &self.contours {
            let n = c.len();
            for i in 0..n {
                let (p, q) = (c[i], c[(i + 1) % n]);
                let cross = p[0] * q[1] - q[0] * p[1];
                cx += (p[0] + q[0]) * cross;
                cy += (p[1] + q[1]) * cross;
                a += cross;
            }
        }
        let a = a * 0.5;
        [cx / (6.0 * a), cy / (6.0 * a)]
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in self.contours.iter().flatten() {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        (lo, hi)
    }

    /// Whether `p` lies inside the region.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        self.contours.iter().any(|c| polygon_contains(c, p))
    }

    /// Distance from `p` to the nearest boundary edge.
    pub fn boundary_distance(&self, p: [f64; 2]) -> f64 {
        let mut best = f64::INFINITY;
        for c in &self.contours {
            let n = c.len();
            for i in 0..n {
                let (a, b) = (c[i], c[(i + 1) % n]);
                let e = [b[0] - a[0], b[1] - a[1]];
                let w = [p[0] - a[0], p[1] - a[1]];
                let len2 = e[0] * e[0] + e[1] * e[1];
                let t = if len2 > 0.0 {
                    ((w[0] * e[0] + w[1] * e[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = [w[0] - t * e[0], w[1] - t * e[1]];
                best = best.min((d[0] * d[0] + d[1] * d[1]).sqrt());
            }
        }
        best
    }

    /// The outline carried by a placement.
    pub fn placed(&self, placement: &Placement) -> Outline {
        Outline {
            contours: self
                .contours
                .iter()
                .map(|c| c.iter().map(|&p| placement.apply(p)).collect())
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Outline {
        // Clockwise on purpose: the outline must reorient it.
        Outline::new(vec![vec![[0.0, 0.0], [0.0, 2.0], [2.0, 2.0], [2.0, 0.0]]])
    }

    #[test]
    fn square_area_centroid_inside() {
        let s = square();
        assert!((s.area() - 4.0).abs() < 1e-12);
        assert_eq!(s.centroid(), [1.0, 1.0]);
        assert!(s.contains([1.0, 1.5]));
        assert!(!s.contains([2.5, 1.0]));
        assert!((s.boundary_distance([1.0, 1.5]) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn placement_round_trip_and_scaling() {
        let p = Placement {
            scale: 0.5,
            offset: [1.0, -2.0],
        };
        let q = p.apply([3.0, 4.0]);
        assert_eq!(q, [2.5, 0.0]);
        assert_eq!(p.invert(q), [3.0, 4.0]);
        assert!((square().placed(&p).area() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn separate_contours_add() {
        let a = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let b: Vec<_> = a.iter().map(|p| [p[0] + 3.0, p[1]]).collect();
        let o = Outline::new(vec![a, b]);
        assert!((o.area() - 2.0).abs() < 1e-12);
        assert_eq!(o.centroid(), [2.0, 0.5]);
        assert!(o.contains([3.5, 0.5]) && !o.contains([2.0, 0.5]));
    }
}
