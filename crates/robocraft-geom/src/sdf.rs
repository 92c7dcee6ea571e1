//! Signed distance functions of the primitives fingers, tables and objects are made of.
//!
//! Negative inside, positive outside, metres. Gradients are unit vectors (where defined) pointing
//! away from the surface, so `p - sdf(p) * gradient(p)` is the closest surface point.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::pose::Pose;

/// A shape with a signed distance and its gradient.
pub trait Sdf {
    /// Signed distance from `p` to the surface, metres (negative inside).
    fn distance(&self, p: &Vector3<f32>) -> f32;

    /// Unit gradient of the distance at `p` (the outward normal of the nearest surface point).
    fn gradient(&self, p: &Vector3<f32>) -> Vector3<f32>;

    /// Both at once; primitives override it to share work.
    fn distance_and_gradient(&self, p: &Vector3<f32>) -> (f32, Vector3<f32>) {
        (self.distance(p), self.gradient(p))
    }
}

/// Any unit vector perpendicular to `axis` (which must be a unit vector).
fn perpendicular(axis: &Vector3<f32>) -> Vector3<f32> {
    let helper = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    axis.cross(&helper).normalize()
}

/// A capsule: all points within `radius` of the segment `a`–`b`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Capsule {
    /// One end of the axis segment, metres.
    pub a: Vector3<f32>,
    /// The other end, metres.
    pub b: Vector3<f32>,
    /// Radius, metres.
    pub radius: f32,
}

impl Capsule {
    fn closest_on_axis(&self, p: &Vector3<f32>) -> Vector3<f32> {
        let ab = self.b - self.a;
        let len2 = ab.norm_squared();
        let t = if len2 > 0.0 {
            ((p - self.a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.a + ab * t
    }
}

impl Sdf for Capsule {
    fn distance(&self, p: &Vector3<f32>) -> f32 {
        (p - self.closest_on_axis(p)).norm() - self.radius
    }
    fn gradient(&self, p: &Vector3<f32>) -> Vector3<f32> {
        self.distance_and_gradient(p).1
    }
    fn distance_and_gradient(&self, p: &Vector3<f32>) -> (f32, Vector3<f32>) {
        let r = p - self.closest_on_axis(p);
        let n = r.norm();
        let g = if n > 1e-12 {
            r / n
        } else {
            perpendicular(
                &(self.b - self.a)
                    .try_normalize(1e-12)
                    .unwrap_or(Vector3::z()),
            )
        };
        (n - self.radius, g)
    }
}

/// A solid cylinder with flat caps around the segment `a`–`b`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cylinder {
    /// Centre of one cap, metres.
    pub a: Vector3<f32>,
    /// Centre of the other cap, metres.
    pub b: Vector3<f32>,
    /// Radius, metres.
    pub radius: f32,
}

impl Sdf for Cylinder {
    fn distance(&self, p: &Vector3<f32>) -> f32 {
        self.distance_and_gradient(p).0
    }
    fn gradient(&self, p: &Vector3<f32>) -> Vector3<f32> {
        self.distance_and_gradient(p).1
    }
    fn distance_and_gradient(&self, p: &Vector3<f32>) -> (f32, Vector3<f32>) {
        let axis_vec = self.b - self.a;
        let half = axis_vec.norm() * 0.5;
        let axis = axis_vec.try_normalize(1e-12).unwrap_or(Vector3::z());
        let rel = p - (self.a + self.b) * 0.5;
        let h = rel.dot(&axis);
        let radial_vec = rel - axis * h;
        let r = radial_vec.norm();
        let radial = if r > 1e-12 {
            radial_vec / r
        } else {
            perpendicular(&axis)
        };
        let axial = if h >= 0.0 { axis } else { -axis };
        let dr = r - self.radius;
        let dh = h.abs() - half;
        if dr > 0.0 && dh > 0.0 {
            let n = (dr * dr + dh * dh).sqrt();
            (n, (radial * dr + axial * dh) / n)
        } else if dr > dh {
            (dr, radial)
        } else {
            (dh, axial)
        }
    }
}

/// An oriented box: `half_extents` along the axes of `world_from_box`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cuboid {
    /// The box's centre and orientation.
    pub world_from_box: Pose,
    /// Half the side lengths, metres.
    pub half_extents: Vector3<f32>,
}

impl Sdf for Cuboid {
    fn distance(&self, p: &Vector3<f32>) -> f32 {
        self.distance_and_gradient(p).0
    }
    fn gradient(&self, p: &Vector3<f32>) -> Vector3<f32> {
        self.distance_and_gradient(p).1
    }
    fn distance_and_gradient(&self, p: &Vector3<f32>) -> (f32, Vector3<f32>) {
        let local = self.world_from_box.inverse().transform_point(p);
        let q = local.abs() - self.half_extents;
        let outside = q.map(|v| v.max(0.0));
        let sign = local.map(|v| if v >= 0.0 { 1.0 } else { -1.0 });
        let (d, g_local) = if outside.norm_squared() > 0.0 {
            let n = outside.norm();
            (n, outside.component_mul(&sign) / n)
        } else {
            let k = q.imax();
            let mut g = Vector3::zeros();
            g[k] = sign[k];
            (q[k], g)
        };
        (d, self.world_from_box.transform_vector(&g_local))
    }
}

/// A half-space boundary: the plane `normal · p = offset`, inside where `normal · p < offset`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    /// Unit normal, pointing out of the solid side.
    pub normal: Vector3<f32>,
    /// `normal · p` on the plane, metres.
    pub offset: f32,
}

impl Plane {
    /// The plane through `point` with normal `normal` (normalised here).
    pub fn from_point_normal(point: &Vector3<f32>, normal: &Vector3<f32>) -> Self {
        let n = normal.normalize();
        Plane {
            normal: n,
            offset: n.dot(point),
        }
    }
}

impl Sdf for Plane {
    fn distance(&self, p: &Vector3<f32>) -> f32 {
        self.normal.dot(p) - self.offset
    }
    fn gradient(&self, _p: &Vector3<f32>) -> Vector3<f32> {
        self.normal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use rand::{Rng, SeedableRng};

    fn shapes() -> Vec<(&'static str, Box<dyn Sdf>)> {
        vec![
            (
                "capsule",
                Box::new(Capsule {
                    a: Vector3::new(0.0, 0.0, 0.0),
                    b: Vector3::new(0.01, 0.0, 0.05),
                    radius: 0.01,
                }),
            ),
            (
                "cylinder",
                Box::new(Cylinder {
                    a: Vector3::new(0.0, 0.0, 0.0),
                    b: Vector3::new(0.0, 0.02, 0.06),
                    radius: 0.012,
                }),
            ),
            (
                "cuboid",
                Box::new(Cuboid {
                    world_from_box: Pose::new(
                        UnitQuaternion::from_euler_angles(0.2, 0.4, -0.7),
                        Vector3::new(0.01, 0.0, 0.02),
                    ),
                    half_extents: Vector3::new(0.03, 0.02, 0.0125),
                }),
            ),
            (
                "plane",
                Box::new(Plane::from_point_normal(
                    &Vector3::new(0.0, 0.0, 0.01),
                    &Vector3::new(0.1, 0.2, 1.0),
                )),
            ),
        ]
    }

    #[test]
    fn gradients_match_finite_differences_and_are_unit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let h = 1e-4f32;
        for (name, s) in shapes() {
            let mut checked = 0;
            for _ in 0..2000 {
                let p = Vector3::new(
                    rng.random_range(-0.06..0.06),
                    rng.random_range(-0.06..0.06),
                    rng.random_range(-0.03..0.09),
                );
                let (d, g) = s.distance_and_gradient(&p);
                assert!(
                    (g.norm() - 1.0).abs() < 1e-4,
                    "{name}: |grad| = {}",
                    g.norm()
                );
                assert!((d - s.distance(&p)).abs() < 1e-7);
                let fd = Vector3::from_fn(|k, _| {
                    let mut e = Vector3::zeros();
                    e[k] = h;
                    (s.distance(&(p + e)) - s.distance(&(p - e))) / (2.0 * h)
                });
                // Skip points near a medial-axis kink, where the gradient jumps.
                if (fd.norm() - 1.0).abs() < 1e-2 {
                    assert!(
                        (fd - g).norm() < 2e-2,
                        "{name} at {p:?}: fd {fd:?} vs {g:?}"
                    );
                    checked += 1;
                }
            }
            assert!(checked > 1500, "{name}: only {checked} points checked");
        }
    }

    #[test]
    fn closest_point_lies_on_the_surface() {
        for (name, s) in shapes() {
            for p in [[0.05, 0.01, 0.02], [0.0, 0.001, 0.01], [-0.04, -0.03, 0.07]] {
                let p = Vector3::from(p);
                let (d, g) = s.distance_and_gradient(&p);
                let on = p - g * d;
                assert!(s.distance(&on).abs() < 1e-5, "{name}: {}", s.distance(&on));
            }
        }
    }

    #[test]
    fn known_distances() {
        let cap = Capsule {
            a: Vector3::zeros(),
            b: Vector3::new(0.0, 0.0, 0.1),
            radius: 0.01,
        };
        assert!((cap.distance(&Vector3::new(0.03, 0.0, 0.05)) - 0.02).abs() < 1e-7);
        assert!((cap.distance(&Vector3::new(0.0, 0.0, 0.12)) - 0.01).abs() < 1e-7);
        assert!((cap.distance(&Vector3::new(0.0, 0.0, 0.05)) + 0.01).abs() < 1e-7);
        let cyl = Cylinder {
            a: Vector3::zeros(),
            b: Vector3::new(0.0, 0.0, 0.1),
            radius: 0.01,
        };
        assert!((cyl.distance(&Vector3::new(0.0, 0.0, 0.12)) - 0.02).abs() < 1e-7);
        assert!((cyl.distance(&Vector3::new(0.04, 0.0, 0.14)) - 0.05).abs() < 1e-6);
        let cube = Cuboid {
            world_from_box: Pose::identity(),
            half_extents: Vector3::new(0.03, 0.03, 0.0125),
        };
        assert!((cube.distance(&Vector3::zeros()) + 0.0125).abs() < 1e-7);
        assert!((cube.distance(&Vector3::new(0.0, 0.0, 0.0225)) - 0.01).abs() < 1e-7);
        let table = Plane {
            normal: Vector3::z(),
            offset: 0.0,
        };
        assert_eq!(table.distance(&Vector3::new(1.0, 2.0, -0.5)), -0.5);
    }
}
