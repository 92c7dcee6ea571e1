//! k-d tree neighbour search over a fixed cloud (a thin, typed face over `kiddo`).

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::error::{GeomError, Result};

/// A k-d tree over a cloud, answering nearest, k-nearest and radius queries. Indices refer to the
/// slice the tree was built from; distances are unsquared, metres.
pub struct KdTree {
    tree: ImmutableKdTree<f32, 3>,
    len: usize,
}

impl std::fmt::Debug for KdTree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdTree").field("len", &self.len).finish()
    }
}

impl KdTree {
    /// Builds a tree over `points`, which must be non-empty and finite.
    pub fn build(points: &[[f32; 3]]) -> Result<Self> {
        if points.is_empty() {
            return Err(GeomError::Empty {
                what: "k-d tree input".into(),
            });
        }
        if u32::try_from(points.len()).is_err() {
            return Err(GeomError::param("points", "more than 2^32 points"));
        }
        let tree = ImmutableKdTree::new_from_slice(points)
            .map_err(|e| GeomError::param("points", e.to_string()))?;
        Ok(KdTree {
            tree,
            len: points.len(),
        })
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a tree is never built empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest point: `(index, distance)`.
    #[inline]
    pub fn nearest(&self, query: &[f32; 3]) -> (usize, f32) {
        let r = self
            .tree
            .query(query)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        (r.item as usize, r.distance.sqrt())
    }

    /// The `k` nearest points, closest first (fewer if the tree is smaller), into `out` as
    /// `(index, distance)`. A point of the tree queried against itself is its own first neighbour.
    pub fn knn_into(&self, query: &[f32; 3], k: usize, out: &mut Vec<(usize, f32)>) {
        out.clear();
        let Some(k) = NonZeroUsize::new(k.min(self.len)) else {
            return;
        };
        let found = self
            .tree
            .query(query)
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .execute();
        out.extend(
            found
                .into_iter()
                .map(|r| (r.item as usize, r.distance.sqrt())),
        );
    }

    /// For every query, in parallel and in order, `f(query, k nearest)` with the neighbours
    /// closest first as `(index, distance)`; one neighbour buffer per worker is reused.
    pub fn map_knn<T, F>(&self, queries: &[[f32; 3]], k: usize, f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(&[f32; 3], &[(usize, f32)]) -> T + Sync,
    {
        use rayon::prelude::*;
        queries
            .par_iter()
            .with_min_len(256)
            .map_init(
                || Vec::with_capacity(k),
                |knn, p| {
                    self.knn_into(p, k, knn);
                    f(p, knn)
                },
            )
            .collect()
    }

    /// The `k` nearest points, closest first, as `(index, distance)`.
    pub fn knn(&self, query: &[f32; 3], k: usize) -> Vec<(usize, f32)> {
        let mut out = Vec::with_capacity(k);
        self.knn_into(query, k, &mut out);
        out
    }

    /// Indices of all points within `radius` (inclusive), in ascending index order, into `out`.
    pub fn within_into(&self, query: &[f32; 3], radius: f32, out: &mut Vec<usize>) {
        out.clear();
        let found = self
            .tree
            .query(query)
            .within::<SquaredEuclidean<f32>>(radius * radius)
            .unsorted()
            .execute();
        out.extend(found.into_iter().map(|r| r.item as usize));
        out.sort_unstable();
    }

    /// Indices of all points within `radius` (inclusive), ascending.
    pub fn within(&self, query: &[f32; 3], radius: f32) -> Vec<usize> {
        let mut out = Vec::new();
        self.within_into(query, radius, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::points::dist2;
    use rand::{Rng, SeedableRng};

    #[test]
    fn queries_match_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let pts: Vec<[f32; 3]> = (0..3000)
            .map(|_| [rng.random(), rng.random(), rng.random()])
            .collect();
        let tree = KdTree::build(&pts).unwrap();
        for _ in 0..50 {
            let q: [f32; 3] = [rng.random(), rng.random(), rng.random()];
            let mut order: Vec<usize> = (0..pts.len()).collect();
            order.sort_by(|&i, &j| dist2(&q, &pts[i]).total_cmp(&dist2(&q, &pts[j])));
            assert_eq!(tree.nearest(&q).0, order[0]);
            let knn: Vec<usize> = tree.knn(&q, 10).into_iter().map(|(i, _)| i).collect();
            assert_eq!(knn, order[..10].to_vec());
            let r = 0.1f32;
            let mut brute: Vec<usize> = (0..pts.len())
                .filter(|&i| dist2(&q, &pts[i]) <= r * r)
                .collect();
            brute.sort();
            assert_eq!(tree.within(&q, r), brute);
        }
    }

    #[test]
    fn handles_duplicates_and_tiny_trees() {
        let pts = vec![[0.5f32, 0.5, 0.5]; 200];
        let tree = KdTree::build(&pts).unwrap();
        assert_eq!(tree.within(&[0.5, 0.5, 0.5], 1e-6).len(), 200);
        assert_eq!(tree.knn(&[0.0, 0.0, 0.0], 300).len(), 200);
        assert!(KdTree::build(&[]).is_err());
    }
}
