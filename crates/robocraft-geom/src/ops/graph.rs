//! Radius neighbour graphs, the edge lists of the dynamics model.

use rayon::prelude::*;

use crate::error::{GeomError, Result};
use crate::spatial::KdTree;

/// Directed edges `senders[e] → receivers[e]`, grouped by receiver (ascending), senders
/// ascending within a receiver.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Edges {
    /// Receiving node of each edge (an index into the receiver set).
    pub receivers: Vec<u32>,
    /// Sending node of each edge (an index into the sender set).
    pub senders: Vec<u32>,
}

impl Edges {
    /// Number of edges.
    pub fn len(&self) -> usize {
        self.receivers.len()
    }

    /// True when there are no edges.
    pub fn is_empty(&self) -> bool {
        self.receivers.is_empty()
    }
}

/// Connects every receiver to each sender within `radius` metres. With `max_neighbors`, keeps
/// only the nearest that many per receiver (ties by index). When receivers and senders are the
/// same cloud pass `same_set = true` to leave out self-loops.
pub fn radius_graph(
    receivers: &[[f32; 3]],
    senders: &[[f32; 3]],
    radius: f32,
    max_neighbors: Option<usize>,
    same_set: bool,
) -> Result<Edges> {
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(GeomError::param(
            "radius",
            format!("must be positive, got {radius}"),
        ));
    }
    if same_set && receivers.len() != senders.len() {
        return Err(GeomError::param(
            "same_set",
            "receivers and senders differ in size",
        ));
    }
    if receivers.is_empty() || senders.is_empty() {
        return Ok(Edges::default());
    }
    let tree = KdTree::build(senders)?;
    let lists: Vec<Vec<u32>> = receivers
        .par_iter()
        .enumerate()
        .with_min_len(64)
        .map_init(Vec::new, |found, (r, p)| {
            tree.within_into(p, radius, found);
            if same_set {
                found.retain(|&s| s != r);
            }
            if let Some(m) = max_neighbors {
                if found.len() > m {
                    found.sort_by(|&a, &b| {
                        crate::points::dist2(p, &senders[a])
                            .total_cmp(&crate::points::dist2(p, &senders[b]))
                            .then(a.cmp(&b))
                    });
                    found.truncate(m);
                    found.sort_unstable();
                }
            }
            found.iter().map(|&s| s as u32).collect()
        })
        .collect();
    let total = lists.iter().map(Vec::len).sum();
    let mut edges = Edges {
        receivers: Vec::with_capacity(total),
        senders: Vec::with_capacity(total),
    };
    for (r, list) in lists.into_iter().enumerate() {
        edges
            .receivers
            .extend(std::iter::repeat_n(r as u32, list.len()));
        edges.senders.extend(list);
    }
    Ok(edges)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::points::dist2;
    use rand::{Rng, SeedableRng};

    #[test]
    fn matches_brute_force_and_respects_the_cap() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let pts: Vec<[f32; 3]> = (0..300)
            .map(|_| {
                [
                    rng.random::<f32>() * 0.06,
                    rng.random::<f32>() * 0.06,
                    rng.random::<f32>() * 0.025,
                ]
            })
            .collect();
        let r = 0.012;
        let e = radius_graph(&pts, &pts, r, None, true).unwrap();
        let mut brute = Vec::new();
        for i in 0..pts.len() {
            for j in 0..pts.len() {
                if i != j && dist2(&pts[i], &pts[j]) <= r * r {
                    brute.push((i as u32, j as u32));
                }
            }
        }
        let got: Vec<(u32, u32)> = e
            .receivers
            .iter()
            .copied()
            .zip(e.senders.iter().copied())
            .collect();
        assert_eq!(got, brute);
        let capped = radius_graph(&pts, &pts, r, Some(5), true).unwrap();
        let mut per = vec![0; pts.len()];
        for &rcv in &capped.receivers {
            per[rcv as usize] += 1;
        }
        assert!(per.iter().all(|&c| c <= 5));
        assert!(capped.len() < e.len());
    }
}
