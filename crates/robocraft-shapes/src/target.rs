//! Targets: outlines extruded from the table to the object's volume, sampled as particles.

use std::path::Path;

use rand::{Rng, SeedableRng};
use robocraft_geom::metrics::Scores;
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_geom::Points;

use crate::error::{Result, ShapeError};
use crate::outline::{Outline, Placement};
use crate::raster::{ParticleView, TopView};
use crate::sources::{glyph_outline, shape_outline, OTHER_SHAPES};

/// How targets are sized, placed and sampled. `Default` is the default scene's object.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetParams {
    /// Extrusion height above the table, m (default: the 6 × 6 × 2.5 cm block's). Each outline
    /// is scaled so that, extruded to this height, it holds `volume`: every target covers
    /// `volume / height` of table. The reference's letters cover about 0.065² m² at 2.2 cm;
    /// with the block's volume that is 2.13 cm. Pinching only raises the material (three grips
    /// leave the block 28–33 mm tall), so a target lower than the block cannot be reached, and
    /// one scaled to a 6.5 cm span, as ours were, stood 25–99 mm tall (BENCHMARKS.md).
    pub height: f64,
    /// Volume the target must have, m³: the object's, since plasticine keeps its volume
    /// (default: the 6 × 6 × 2.5 cm block).
    pub volume: f64,
    /// World xy the outline's area centroid is put on, m (the object's centre).
    pub center: [f64; 2],
    /// Particles in the target cloud (the paper's 300).
    pub particles: usize,
    /// Interior samples drawn before farthest point sampling (the reference's 100 × 300).
    pub dense_samples: usize,
    /// Seed of the interior samples' jitter.
    pub seed: u64,
}

impl Default for TargetParams {
    fn default() -> Self {
        TargetParams {
            height: 0.025,
            volume: 0.06 * 0.06 * 0.025,
            center: [0.0, 0.0],
            particles: robocraft_geom::PARTICLES,
            dense_samples: 30_000,
            seed: 0,
        }
    }
}

impl TargetParams {
    /// Refuses values no target can be built with.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, reason: String| Err(ShapeError::InvalidParameter { name, reason });
        if !(self.height.is_finite() && self.height > 0.0) {
            return bad("height", format!("{} m must be positive", self.height));
        }
        if !(self.volume.is_finite() && self.volume > 0.0) {
            return bad("volume", format!("{} m³ must be positive", self.volume));
        }
        if !self.center.iter().all(|c| c.is_finite()) {
            return bad("center", format!("{:?} must be finite", self.center));
        }
        if self.particles == 0 {
            return bad("particles", "must be at least 1".into());
        }
        if self.dense_samples < 4 * self.particles {
            return bad(
                "dense_samples",
                format!(
                    "{} is too few to sample {} particles from (at least 4 per particle)",
                    self.dense_samples, self.particles
                ),
            );
        }
        Ok(())
    }
}

/// A built-in target: its outline in world, its height and its particles.
#[derive(Clone, Debug)]
pub struct Target {
    /// The name it was built from (`A`–`Z`, or one of [`OTHER_SHAPES`]).
    pub name: String,
    /// The outline, world xy, m.
    pub outline: Outline,
    /// How the source outline (font units, or the drawn shape's units) was carried to world.
    pub placement: Placement,
    /// Extrusion height above the table, m: `TargetParams::height`, so the area is
    /// `volume / height`.
    pub height: f64,
    /// The target particles, world frame, m.
    pub points: Points,
    /// The interior samples the particles were picked from (the solid, densely), world frame, m.
    pub dense: Points,
}

impl Target {
    /// The extruded solid's volume, m³.
    pub fn volume(&self) -> f64 {
        self.outline.area() * self.height
    }

    /// A top view grid over the target with `margin` m of table all round.
    pub fn view_grid(&self, pixel: f64, margin: f64) -> TopView {
        let (lo, hi) = self.outline.bounds();
        TopView::empty(
            [lo[0] - margin, lo[1] - margin],
            [hi[0] + margin, hi[1] + margin],
            pixel,
        )
    }

    /// The top view of the 300 particles as a surface (see [`TopView::of_cloud`]).
    pub fn particle_view(&self, grid: &TopView) -> TopView {
        grid.of_cloud(&self.points, ParticleView::default())
    }

    /// The top view of the solid, from its dense samples.
    pub fn solid_view(&self, grid: &TopView) -> TopView {
        let step = (self.volume() / self.dense.len() as f64).cbrt();
        grid.of_cloud(
            &self.dense,
            ParticleView {
                closing: 1.5 * step,
                growth: 0.0,
            },
        )
    }
}

/// The benchmark's 31 target names: `A`–`Z`, then the other shapes.
pub fn target_names() -> Vec<String> {
    ('A'..='Z')
        .map(String::from)
        .chain(OTHER_SHAPES.iter().map(|s| s.to_string()))
        .collect()
}

/// The digits `0`–`9`: glyphs of the same font built by the letters' rule, which no default of
/// the planner or the model was tuned on (the targets the project never saw).
pub fn digit_names() -> Vec<String> {
    ('0'..='9').map(String::from).collect()
}

/// The canonical name of a built-in target (letters in either case, digits), if it is one.
pub fn canonical_name(name: &str) -> Option<String> {
    let mut chars = name.chars();
    if let (Some(c), None) = (chars.next(), chars.next()) {
        if c.is_ascii_alphanumeric() {
            return Some(c.to_ascii_uppercase().to_string());
        }
    }
    let lower = name.to_ascii_lowercase();
    OTHER_SHAPES.contains(&lower.as_str()).then_some(lower)
}

fn unknown(name: &str) -> ShapeError {
    ShapeError::UnknownTarget {
        name: name.to_string(),
        valid: target_names().into_iter().chain(digit_names()).collect(),
    }
}

/// A built-in target's outline in its source units.
pub fn source_outline(name: &str) -> Result<Outline> {
    let canonical = canonical_name(name).ok_or_else(|| unknown(name))?;
    match canonical.chars().next() {
        Some(c) if canonical.len() == 1 => glyph_outline(c),
        _ => shape_outline(&canonical).ok_or_else(|| unknown(name)),
    }
}

/// Seed of one target's samples: the run's seed mixed with the name, so a target is the same
/// whether it is built alone or among all 31.
fn target_seed(seed: u64, name: &str) -> u64 {
    name.bytes().fold(seed ^ 0x9e37_79b9_7f4a_7c15, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Builds a target by name: the outline scaled so its area is `volume / height`, its area
/// centroid on `center`, extruded from z = 0 to `height`, filled with a stratified jittered
/// lattice of about `dense_samples` points and reduced to `particles` by farthest point sampling.
pub fn build_target(name: &str, params: &TargetParams) -> Result<Target> {
    params.validate()?;
    let canonical = canonical_name(name).ok_or_else(|| unknown(name))?;
    let source = source_outline(&canonical)?;
    let scale = (params.volume / params.height / source.area()).sqrt();
    let c = source.centroid();
    let placement = Placement {
        scale,
        offset: [
            params.center[0] - scale * c[0],
            params.center[1] - scale * c[1],
        ],
    };
    let outline = source.placed(&placement);
    let height = params.height;

    let dense = interior_samples(
        &outline,
        height,
        params.dense_samples,
        target_seed(params.seed, &canonical),
    );
    if dense.len() < params.particles {
        return Err(ShapeError::InvalidParameter {
            name: "dense_samples",
            reason: format!(
                "target {canonical}: only {} interior samples for {} particles",
                dense.len(),
                params.particles
            ),
        });
    }
    let picked = farthest_point_sampling(&dense, params.particles, 0)?;
    let points = Points::new(picked.iter().map(|&i| dense[i]).collect());
    Ok(Target {
        name: canonical,
        outline,
        placement,
        height,
        points,
        dense: Points::new(dense),
    })
}

/// The sampling floor of a built-in target: the target against a fresh sample of the same
/// solid (built with the next seed), as CD, EMD and HD. Two samplings of one solid are about a
/// spacing apart in CD, so shaping's share of the gap closed is measured against this.
pub fn sampling_floor(target: &Target, params: &TargetParams) -> Result<Scores> {
    let other = TargetParams {
        seed: params.seed.wrapping_add(1),
        ..params.clone()
    };
    let fresh = build_target(&target.name, &other)?;
    Ok(Scores::of(&target.points, &fresh.points)?)
}

/// Builds several targets in parallel, in the order given. Each is the same as built alone.
pub fn build_targets(names: &[String], params: &TargetParams) -> Result<Vec<Target>> {
    use rayon::prelude::*;
    names.par_iter().map(|n| build_target(n, params)).collect()
}

/// A stratified jittered lattice inside the prism `outline × [0, height]`: one point uniformly in
/// each lattice cell, kept when it falls inside the outline.
fn interior_samples(outline: &Outline, height: f64, count: usize, seed: u64) -> Vec<[f32; 3]> {
    let volume = outline.area() * height;
    let step = (volume / count as f64).cbrt();
    let (lo, hi) = outline.bounds();
    let nx = ((hi[0] - lo[0]) / step).ceil() as usize;
    let ny = ((hi[1] - lo[1]) / step).ceil() as usize;
    let nz = ((height / step).round() as usize).max(1);
    let dz = height / nz as f64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count + count / 8);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let x = lo[0] + (i as f64 + rng.random::<f64>()) * step;
                let y = lo[1] + (j as f64 + rng.random::<f64>()) * step;
                let z = (k as f64 + rng.random::<f64>()) * dz;
                if outline.contains([x, y]) {
                    out.push([x as f32, y as f32, z as f32]);
                }
            }
        }
    }
    out
}

/// What `--target NAME|FILE` names: a built-in target, or a cloud read from a file.
#[derive(Clone, Debug)]
pub enum TargetSpec {
    /// A built-in target.
    Builtin(Target),
    /// A cloud read from a `.npy` or `.ply` file.
    Cloud {
        /// The file's path as given.
        path: String,
        /// Its points, validated finite and non-empty.
        points: Points,
    },
    /// A shape something reached (a grip sequence in the simulator), with its own sampling
    /// floor.
    Reached {
        /// Its name.
        name: String,
        /// Its points.
        points: Points,
        /// The points against another sampling of the same shape: what a perfect result scores.
        floor: Scores,
    },
}

impl TargetSpec {
    /// The target particles.
    pub fn points(&self) -> &Points {
        match self {
            TargetSpec::Builtin(t) => &t.points,
            TargetSpec::Cloud { points, .. } | TargetSpec::Reached { points, .. } => points,
        }
    }

    /// A short name for reports: the target's name or the file's stem.
    pub fn name(&self) -> String {
        match self {
            TargetSpec::Builtin(t) => t.name.clone(),
            TargetSpec::Reached { name, .. } => name.clone(),
            TargetSpec::Cloud { path, .. } => Path::new(path)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| path.clone()),
        }
    }
}

/// Resolves `--target`: a built-in name (letters in either case) is built with `params`; a path
/// ending in `.npy` or `.ply`, or naming an existing file, is read and checked to be an (N, 3)
/// cloud of finite points. Anything else is an error listing the valid names.
pub fn resolve_target(spec: &str, params: &TargetParams) -> Result<TargetSpec> {
    if canonical_name(spec).is_some() {
        return Ok(TargetSpec::Builtin(build_target(spec, params)?));
    }
    let path = Path::new(spec);
    let is_cloud = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy") || e.eq_ignore_ascii_case("ply"));
    if is_cloud || path.is_file() {
        let points = Points::read(path)?;
        points.validate(spec)?;
        return Ok(TargetSpec::Cloud {
            path: spec.to_string(),
            points,
        });
    }
    Err(unknown(spec))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_31_and_canonical() {
        let names = target_names();
        assert_eq!(names.len(), 31);
        assert_eq!(canonical_name("a").as_deref(), Some("A"));
        assert_eq!(canonical_name("Heart").as_deref(), Some("heart"));
        assert_eq!(canonical_name("AB"), None);
        assert_eq!(canonical_name("7").as_deref(), Some("7"));
        assert_eq!(canonical_name("-"), None);
        assert_eq!(digit_names().len(), 10);
    }

    #[test]
    fn bad_params_are_refused_by_field() {
        let p = TargetParams {
            volume: -1.0,
            ..TargetParams::default()
        };
        let e = build_target("A", &p).unwrap_err().to_string();
        assert!(e.contains("`volume`"), "{e}");
        let p = TargetParams {
            dense_samples: 10,
            ..TargetParams::default()
        };
        assert!(build_target("A", &p)
            .unwrap_err()
            .to_string()
            .contains("dense_samples"));
    }
}
