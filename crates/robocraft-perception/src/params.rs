//! Parameters of every stage. `Default` follows the paper's pipeline at our scale.

use robocraft_geom::ops::{OutlierParams, RansacParams};

use crate::error::{PerceptionError, Result};

/// The box the object can be in, world frame, m: points outside it are dropped.
#[derive(Clone, Debug, PartialEq)]
pub struct Workspace {
    /// Lower corner.
    pub lo: [f32; 3],
    /// Upper corner.
    pub hi: [f32; 3],
}

impl Default for Workspace {
    /// 20 × 20 cm about the origin, from 1 cm under the table to 12 cm above it: the default
    /// object, its reachable deformations and the fingers' lower half.
    fn default() -> Self {
        Workspace {
            lo: [-0.1, -0.1, -0.01],
            hi: [0.1, 0.1, 0.12],
        }
    }
}

/// An HSV colour class: hue interval (degrees, may wrap through 0) and lower bounds on
/// saturation and value.
#[derive(Clone, Debug, PartialEq)]
pub struct HsvRange {
    /// Hue interval `[from, to]`, degrees; `from > to` wraps through 0 (reds).
    pub hue: (f32, f32),
    /// Least saturation, 0–1.
    pub min_saturation: f32,
    /// Least value (brightness), 0–1.
    pub min_value: f32,
}

impl HsvRange {
    /// Whether an 8-bit RGB colour falls in the class.
    pub fn contains(&self, rgb: [u8; 3]) -> bool {
        let (h, s, v) = hsv(rgb);
        if s < self.min_saturation || v < self.min_value {
            return false;
        }
        let (a, b) = self.hue;
        if a <= b {
            (a..=b).contains(&h)
        } else {
            h >= a || h <= b
        }
    }
}

/// Hue (degrees), saturation and value of an 8-bit RGB colour.
pub fn hsv(rgb: [u8; 3]) -> (f32, f32, f32) {
    let [r, g, b] = rgb.map(|c| c as f32 / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let h = if delta <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / delta + 2.0)
    } else {
        60.0 * ((r - g) / delta + 4.0)
    };
    let s = if max > 0.0 { delta / max } else { 0.0 };
    (h, s, max)
}

/// How the object's and the fingers' points are told apart by colour.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorParams {
    /// The dough (blue by default, as the paper's).
    pub object: HsvRange,
    /// The fingers (red).
    pub finger: HsvRange,
}

impl Default for ColorParams {
    fn default() -> Self {
        ColorParams {
            object: HsvRange {
                hue: (195.0, 250.0),
                min_saturation: 0.4,
                min_value: 0.12,
            },
            finger: HsvRange {
                hue: (340.0, 20.0),
                min_saturation: 0.4,
                min_value: 0.12,
            },
        }
    }
}

/// The occupancy of object and fingers, by carving the four depth images.
#[derive(Clone, Debug, PartialEq)]
pub struct CarvingParams {
    /// Voxel side, m.
    pub voxel: f32,
    /// A voxel is free space when some camera measures a surface this far behind it, m: about
    /// 2.5 σ of the depth noise at 0.4 m, so noise rarely carves into the object.
    pub margin: f32,
    /// A voxel is also free when `weak_votes` cameras each measure a surface this far behind
    /// it, m: agreeing views carve closer to the surface than one view can safely.
    pub weak_margin: f32,
    /// Cameras that must agree for the weak margin.
    pub weak_votes: usize,
    /// Space kept around the object's coloured points, m.
    pub padding: f32,
}

impl Default for CarvingParams {
    fn default() -> Self {
        CarvingParams {
            voxel: 0.002,
            margin: 0.0025,
            weak_margin: 0.001,
            weak_votes: 2,
            padding: 0.01,
        }
    }
}

/// Which implicit surface encloses object and fingers.
#[derive(Clone, Debug, PartialEq)]
pub enum SurfaceMethod {
    /// Space carving of the depth images (default: it is exact where a camera sees free space
    /// and keeps what every camera's view is blocked from, which is what occlusion needs).
    Carving(CarvingParams),
    /// The paper's choice: a Poisson indicator of the object's and fingers' oriented points.
    Poisson(crate::poisson::PoissonParams),
}

impl Default for SurfaceMethod {
    fn default() -> Self {
        SurfaceMethod::Carving(CarvingParams::default())
    }
}

/// Sampling inside the surface and the post-processing after it.
#[derive(Clone, Debug, PartialEq)]
pub struct SamplingParams {
    /// Points drawn inside the surface (the reference's 20 × 300).
    pub samples: usize,
    /// Points within this distance inside a finger's surface are removed too, m (the fingers'
    /// own surface noise).
    pub finger_margin: f32,
    /// Voxel of the final down-sampling, m (about half the particle spacing).
    pub voxel: f32,
    /// Outlier removal of the samples (the reference's 40 neighbours, 1.5 σ).
    pub outliers: OutlierParams,
    /// Particles out (the paper's 300).
    pub particles: usize,
    /// Seed of the inside sampling.
    pub seed: u64,
}

impl Default for SamplingParams {
    fn default() -> Self {
        SamplingParams {
            samples: 6000,
            finger_margin: 0.001,
            voxel: 0.003,
            outliers: OutlierParams {
                neighbors: 40,
                std_ratio: 1.5,
            },
            particles: robocraft_geom::PARTICLES,
            seed: 0,
        }
    }
}

/// The physics prior: while the fingers touch nothing, the object cannot have changed.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorParams {
    /// The fingers touch the object when a previous particle is within this of a finger, m.
    pub contact_distance: f32,
    /// A previous particle fills a gap when no current sample is within this of it, m.
    pub gap_radius: f32,
}

impl Default for PriorParams {
    fn default() -> Self {
        PriorParams {
            contact_distance: 0.004,
            gap_radius: 0.004,
        }
    }
}

/// Temporal coherence of the particles (off in the paper, whose particles are a fresh farthest
/// point sample every frame, about a spacing from the last even for a still object).
#[derive(Clone, Debug, PartialEq)]
pub struct TrackingParams {
    /// Most Lloyd iterations from the previous frame's particles.
    pub iterations: usize,
    /// Most Lloyd iterations from the farthest point sample of a frame with no previous
    /// particles, so that the next frames start near a fixed point of the iteration.
    pub first_iterations: usize,
    /// The iterations stop once no particle moves more than this, m.
    pub tolerance: f32,
    /// Outlier removal of the inside samples the particles are placed over. They are one per
    /// carving voxel, so their mean neighbour distance hardly varies, and the post-processing's
    /// 1.5 σ cuts off the object's own edges and the thin rim a squeeze presses out at the
    /// table. Above 4 σ the samples kept at the fingers come and go from frame to frame, so the
    /// frames stop following the material's motion (`eval-perception`'s motion floor in HD:
    /// 1.85 spacings at 4 σ, 2.06 at 5 σ), for little more reach (HD to the true particles
    /// 2.23 against 2.18; BENCHMARKS.md).
    pub outliers: OutlierParams,
}

impl Default for TrackingParams {
    fn default() -> Self {
        TrackingParams {
            iterations: 100,
            first_iterations: 500,
            tolerance: 1e-5,
            outliers: OutlierParams {
                neighbors: 40,
                std_ratio: 4.0,
            },
        }
    }
}

/// Every stage's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PerceptionParams {
    /// Crop box.
    pub workspace: Workspace,
    /// Table plane fit (inliers within 3 mm are the table).
    pub plane: RansacParams,
    /// Colour classes.
    pub color: ColorParams,
    /// Outlier removal of the object's coloured points.
    pub object_outliers: OutlierParams,
    /// The surface.
    pub surface: SurfaceMethod,
    /// Inside sampling and post-processing.
    pub sampling: SamplingParams,
    /// The physics prior.
    pub prior: PriorParams,
    /// Particles carried from the previous frame (`None`: the paper's fresh sample each frame).
    pub tracking: Option<TrackingParams>,
}

impl Default for PerceptionParams {
    fn default() -> Self {
        PerceptionParams {
            workspace: Workspace::default(),
            plane: RansacParams {
                distance_threshold: 0.003,
                ..RansacParams::default()
            },
            color: ColorParams::default(),
            object_outliers: OutlierParams::default(),
            surface: SurfaceMethod::default(),
            sampling: SamplingParams::default(),
            prior: PriorParams::default(),
            tracking: None,
        }
    }
}

impl PerceptionParams {
    /// Refuses values no stage can run with.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, reason: String| Err(PerceptionError::InvalidParameter { name, reason });
        let w = &self.workspace;
        if (0..3).any(|a| !(w.lo[a] < w.hi[a] && w.lo[a].is_finite() && w.hi[a].is_finite())) {
            return bad("workspace", format!("{:?} is not below {:?}", w.lo, w.hi));
        }
        match &self.surface {
            SurfaceMethod::Carving(c) => {
                if !(c.voxel > 0.0 && c.margin >= 0.0 && c.padding >= 0.0) {
                    return bad(
                        "carving",
                        "needs a positive voxel and non-negative margin and padding".into(),
                    );
                }
            }
            SurfaceMethod::Poisson(c) => {
                if !(c.voxel > 0.0 && c.padding >= 0.0 && c.normal_neighbors >= 3) {
                    return bad(
                        "poisson",
                        "needs a positive voxel, non-negative padding and 3 or more neighbours"
                            .into(),
                    );
                }
            }
        }
        let s = &self.sampling;
        if s.particles == 0 || s.samples < s.particles {
            return bad(
                "sampling",
                format!(
                    "{} samples cannot give {} particles",
                    s.samples, s.particles
                ),
            );
        }
        if !(s.voxel > 0.0 && s.voxel.is_finite()) {
            return bad("sampling.voxel", format!("{} m must be positive", s.voxel));
        }
        if let Some(t) = &self.tracking {
            if t.iterations == 0
                || t.first_iterations == 0
                || t.tolerance.is_nan()
                || t.tolerance < 0.0
            {
                return bad(
                    "tracking",
                    format!(
                        "{} and {} Lloyd iterations, tolerance {} m: the iterations must be at \
                         least 1, the tolerance not negative",
                        t.iterations, t.first_iterations, t.tolerance
                    ),
                );
            }
            let o = &t.outliers;
            if o.neighbors == 0 || !(o.std_ratio.is_finite() && o.std_ratio >= 0.0) {
                return bad(
                    "tracking.outliers",
                    format!(
                        "{} neighbours, {} σ: needs a neighbour and a finite, non-negative ratio",
                        o.neighbors, o.std_ratio
                    ),
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_of_primaries_and_classes() {
        assert_eq!(hsv([255, 0, 0]), (0.0, 1.0, 1.0));
        let (h, s, v) = hsv([0, 0, 255]);
        assert!((h - 240.0).abs() < 1e-4 && s == 1.0 && v == 1.0);
        let c = ColorParams::default();
        assert!(c.object.contains([40, 90, 215]));
        assert!(c.object.contains([14, 32, 75]), "the object in shadow");
        assert!(!c.object.contains([150, 150, 150]), "grey table");
        assert!(c.finger.contains([210, 40, 40]) && c.finger.contains([200, 30, 50]));
        assert!(!c.finger.contains([40, 90, 215]));
    }

    #[test]
    fn tracking_without_iterations_or_with_a_nan_tolerance_is_refused() {
        let mut p = PerceptionParams {
            tracking: Some(TrackingParams::default()),
            ..PerceptionParams::default()
        };
        assert!(p.validate().is_ok());
        p.tracking.as_mut().unwrap().iterations = 0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("tracking"), "{e}");
        p.tracking = Some(TrackingParams {
            tolerance: f32::NAN,
            ..TrackingParams::default()
        });
        assert!(p.validate().is_err());
        let mut t = TrackingParams::default();
        t.outliers.std_ratio = f32::INFINITY;
        p.tracking = Some(t);
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("tracking.outliers"), "{e}");
    }
}
