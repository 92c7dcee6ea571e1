//! Perceived particles carried along the true motion: what a dynamics model that knew the
//! material's motion exactly would score against perceived frames. What a frame does not share
//! with its grip's first frame is perception's, not the material's, so no model of the motion
//! predicts it: the floor of a dynamics goal scored against perceived frames.

use robocraft_geom::KdTree;

use crate::error::{PerceptionError, Result};

/// Neighbours among the true particles whose displacement [`carried`] interpolates.
pub const CARRY_NEIGHBORS: usize = 4;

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
    if before.len() != after.len() || before.is_empty() || k == 0 {
        return Err(PerceptionError::InvalidParameter {
            name: "carried",
            reason: format!(
                "{} particles before and {} after, {k} neighbours: the motion needs the same \
                 non-empty particles at both times and at least one neighbour",
                before.len(),
                after.len()
            ),
        });
    }
    let tree = KdTree::build(before)?;
    let moved = tree.map_knn(points, k, |p, near| {
        let step =
            |i: usize| -> [f64; 3] { std::array::from_fn(|a| (after[i][a] - before[i][a]) as f64) };
        // On a particle (within a nanometre) its own step, not a blend.
        let d = match near.first() {
            Some(&(i, d)) if d < 1e-9 => step(i),
            _ => {
                let (mut sum, mut weight) = ([0f64; 3], 0f64);
                for &(i, dist) in near {
                    let w = 1.0 / dist as f64;
                    let s = step(i);
                    (0..3).for_each(|a| sum[a] += w * s[a]);
                    weight += w;
                }
                sum.map(|v| v / weight)
            }
        };
        std::array::from_fn(|a| (p[a] as f64 + d[a]) as f32)
    });
    Ok(moved)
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
