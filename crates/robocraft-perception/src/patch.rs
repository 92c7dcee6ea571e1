//! The paper's patch-based baseline (Table I): the object's coloured points and the finger points
//! inside their convex hull, filled as that hull, fingers removed, sampled to 300.

use rand::{Rng, SeedableRng};
use robocraft_geom::ops::ConvexHull;
use robocraft_geom::ColliderShape;
use robocraft_geom::Points;

use crate::error::{PerceptionError, Result};
use crate::params::SamplingParams;
use crate::pipeline::post_process;

/// The patch-based particles from the object's and the fingers' points.
pub fn patch_particles(
    object: &Points,
    finger_points: &Points,
    fingers: &[ColliderShape],
    params: &SamplingParams,
) -> Result<Points> {
    let hull = ConvexHull::new(object)
        .map_err(|e| PerceptionError::stage("patch hull", format!("the object's points: {e}")))?;
    // Finger points inside the object's hull are where the object is pressed against a finger.
    let mut patched: Vec<[f32; 3]> = object.to_vec();
    patched.extend(finger_points.iter().filter(|p| hull.contains(p)).copied());
    let hull = ConvexHull::new(&patched)
        .map_err(|e| PerceptionError::stage("patch hull", e.to_string()))?;
    let (lo, hi) = hull.bounds();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(params.seed);
    let mut inside = Vec::with_capacity(params.samples);
    let mut tries = 0usize;
    while inside.len() < params.samples && tries < params.samples * 200 {
        tries += 1;
        let p = [0, 1, 2].map(|a| lo[a] + (hi[a] - lo[a]) * rng.random::<f32>());
        if p[2] < 0.0 || !hull.contains(&p) {
            continue;
        }
        if fingers
            .iter()
            .all(|f| f.distance(&p) > params.finger_margin)
        {
            inside.push(p);
        }
    }
    if inside.len() < params.particles {
        return Err(PerceptionError::stage(
            "patch sampling",
            format!("only {} points inside the hull", inside.len()),
        ));
    }
    post_process(&Points::new(inside), params)
}
