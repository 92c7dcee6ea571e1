//! Perceived particles carried along the true motion: what a dynamics model that knew the
//! material's motion exactly would score against perceived frames. What a frame does not share
//! with its grip's first frame is perception's, not the material's, so no model of the motion
//! predicts it: the floor of a dynamics goal scored against perceived frames.

use robocraft_geom::KdTree;

use crate::error::{PerceptionError, Result};

/// Neighbours among the true particles whose displacement [`carried`] interpolates.
pub const CARRY_NEIGHBORS: usize = 4;

/// Points bound to the true particles near each, so that they can be carried along any later
/// frame of those particles: the neighbours and weights are found once, in the first frame.
#[derive(Clone, Debug)]
pub struct Carry {
    points: Vec<[f32; 3]>,
    /// Per point: `(particle, weight)`, weights summing to 1.
    bound: Vec<Vec<(usize, f64)>>,
    particles: usize,
}

impl Carry {
    /// `points` bound to the `k` of the particles `before` nearest each, by inverse distance;
    /// a point on a particle (within a nanometre) is bound to it alone.
    pub fn new(points: &[[f32; 3]], before: &[[f32; 3]], k: usize) -> Result<Carry> {
        if before.is_empty() || k == 0 {
            return Err(PerceptionError::InvalidParameter {
                name: "carried",
                reason: format!(
                    "{} particles, {k} neighbours: the motion needs non-empty particles and at \
                     least one neighbour",
                    before.len()
                ),
            });
        }
        let tree = KdTree::build(before)?;
        let bound = tree.map_knn(points, k, |_, near| match near.first() {
            Some(&(i, d)) if d < 1e-9 => vec![(i, 1.0)],
            _ => {
                let total: f64 = near.iter().map(|&(_, d)| 1.0 / d as f64).sum();
                near.iter()
                    .map(|&(i, d)| (i, 1.0 / d as f64 / total))
                    .collect()
            }
        });
        Ok(Carry {
            points: points.to_vec(),
            bound,
            particles: before.len(),
        })
    }

    /// The points moved by the particles' displacement from `before` (the frame they were
    /// bound in) to `after`, the same particles in the same order.
    pub fn along(&self, before: &[[f32; 3]], after: &[[f32; 3]]) -> Result<Vec<[f32; 3]>> {
        if before.len() != self.particles || after.len() != self.particles {
            return Err(PerceptionError::InvalidParameter {
                name: "carried",
                reason: format!(
                    "{} particles before and {} after, bound to {}: the motion needs the same \
                     particles at both times",
                    before.len(),
                    after.len(),
                    self.particles
                ),
            });
        }
        Ok(self
            .points
            .iter()
            .zip(&self.bound)
            .map(|(p, near)| {
                let mut d = [0f64; 3];
                for &(i, w) in near {
                    (0..3).for_each(|a| d[a] += w * (after[i][a] - before[i][a]) as f64);
                }
                std::array::from_fn(|a| (p[a] as f64 + d[a]) as f32)
            })
            .collect())
    }
}

/// Each of `points` moved by the displacement of the true particles from `before` to `after`
/// (the same particles, in the same order, at two times), interpolated by inverse distance over
/// the `k` of `before` nearest the point. A point on a particle of `before` moves exactly with
/// it, so the true particles carried along their own motion land on `after`.
pub fn carried(
    points: &[[f32; 3]],
    before: &[[f32; 3]],
    after: &[[f32; 3]],
    k: usize,
) -> Result<Vec<[f32; 3]>> {
    Carry::new(points, before, k)?.along(before, after)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lattice() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..3 {
                    v.push([i as f32 * 0.007, j as f32 * 0.007, k as f32 * 0.007]);
                }
            }
        }
        v
    }

    #[test]
    fn a_translation_carries_every_point_by_itself() {
        let before = lattice();
        let shift = [0.003f32, -0.002, 0.001];
        let after: Vec<[f32; 3]> = before
            .iter()
            .map(|p| std::array::from_fn(|a| p[a] + shift[a]))
            .collect();
        let points = vec![[0.0101f32, 0.0213, 0.0042], [0.03, 0.001, 0.0]];
        let moved = carried(&points, &before, &after, CARRY_NEIGHBORS).unwrap();
        for (p, q) in points.iter().zip(&moved) {
            for a in 0..3 {
                assert!((q[a] - p[a] - shift[a]).abs() < 1e-6, "{p:?} -> {q:?}");
            }
        }
    }

    #[test]
    fn the_true_particles_carried_along_their_own_motion_land_on_it() {
        let before = lattice();
        // A squeeze: x pressed toward the middle, z raised, not a rigid motion.
        let after: Vec<[f32; 3]> = before
            .iter()
            .map(|p| [0.0175 + 0.7 * (p[0] - 0.0175), p[1], p[2] * 1.4])
            .collect();
        let moved = carried(&before, &before, &after, CARRY_NEIGHBORS).unwrap();
        assert_eq!(moved, after);
        // Between particles the step is a blend of its neighbours' steps, within their range.
        let mid = carried(&[[0.0035, 0.0035, 0.0035]], &before, &after, 4).unwrap()[0];
        assert!(mid[0] > 0.0035 && mid[0] < 0.0035 + 0.3 * 0.0175, "{mid:?}");
    }

    #[test]
    fn mismatched_motions_are_refused() {
        let before = lattice();
        let err = carried(&before, &before, &before[..10], 4).unwrap_err();
        assert!(err.to_string().contains("the same"), "{err}");
        assert!(carried(&before, &before, &before, 0).is_err());
    }
}
