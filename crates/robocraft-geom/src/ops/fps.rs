//! Farthest point sampling.

use rayon::prelude::*;

use crate::error::{GeomError, Result};

/// Above this many points each iteration's update runs in parallel.
const PARALLEL_FROM: usize = 65_536;

/// Picks `k` indices greedily, each the point farthest from those already picked, starting at
/// `start` (Open3D starts at 0; pass a seeded random index for a random start). Ties go to the
/// lowest index, so the result is deterministic.
pub fn farthest_point_sampling(points: &[[f32; 3]], k: usize, start: usize) -> Result<Vec<usize>> {
    let n = points.len();
    if k > n {
        return Err(GeomError::param(
            "k",
            format!("cannot pick {k} of {n} points"),
        ));
    }
    if k == 0 {
        return Ok(Vec::new());
    }
    if start >= n {
        return Err(GeomError::param(
            "start",
            format!("index {start} is out of {n} points"),
        ));
    }
    let xs: Vec<f32> = points.iter().map(|p| p[0]).collect();
    let ys: Vec<f32> = points.iter().map(|p| p[1]).collect();
    let zs: Vec<f32> = points.iter().map(|p| p[2]).collect();
    let mut min_d2 = vec![f32::INFINITY; n];
    let mut picked = Vec::with_capacity(k);
    let mut current = start;
    // Updates one slice of the distance field and returns its farthest point (value, index).
    // Eight independent lanes keep the loop free of cross-iteration dependencies, so it vectorises.
    let update = |offset: usize, md: &mut [f32], c: [f32; 3]| -> (f32, usize) {
        const L: usize = 8;
        let mut best = [-1.0f32; L];
        let mut best_i = [0u32; L];
        let end = offset + md.len();
        let (x, y, z) = (&xs[offset..end], &ys[offset..end], &zs[offset..end]);
        let whole = md.len() / L * L;
        for (blk, m) in md[..whole].chunks_exact_mut(L).enumerate() {
            let base = blk * L;
            for l in 0..L {
                let dx = x[base + l] - c[0];
                let dy = y[base + l] - c[1];
                let dz = z[base + l] - c[2];
                let d = dx * dx + dy * dy + dz * dz;
                let v = if d < m[l] { d } else { m[l] };
                m[l] = v;
                let better = v > best[l];
                best[l] = if better { v } else { best[l] };
                best_i[l] = if better { (base + l) as u32 } else { best_i[l] };
            }
        }
        let (mut value, mut index) = (-1.0f32, 0usize);
        for l in 0..L {
            // Lower index wins a tie, as in a plain left-to-right scan.
            if best[l] > value || (best[l] == value && (best_i[l] as usize) < index) {
                value = best[l];
                index = best_i[l] as usize;
            }
        }
        for i in whole..md.len() {
            let d = (x[i] - c[0]).powi(2) + (y[i] - c[1]).powi(2) + (z[i] - c[2]).powi(2);
            if d < md[i] {
                md[i] = d;
            }
            if md[i] > value {
                value = md[i];
                index = i;
            }
        }
        (value, offset + index)
    };
    for _ in 0..k {
        picked.push(current);
        let c = points[current];
        current = if n >= PARALLEL_FROM {
            let chunk = n.div_ceil(4 * rayon::current_num_threads());
            min_d2
                .par_chunks_mut(chunk)
                .enumerate()
                .map(|(ci, md)| update(ci * chunk, md, c))
                .reduce(
                    || (-1.0, usize::MAX),
                    |a, b| {
                        if b.0 > a.0 || (b.0 == a.0 && b.1 < a.1) {
                            b
                        } else {
                            a
                        }
                    },
                )
                .1
        } else {
            update(0, &mut min_d2, c).1
        };
    }
    Ok(picked)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::points::dist2;
    use rand::{Rng, SeedableRng};

    fn min_pairwise(points: &[[f32; 3]], idx: &[usize]) -> f32 {
        let mut m = f32::INFINITY;
        for (a, &i) in idx.iter().enumerate() {
            for &j in &idx[a + 1..] {
                m = m.min(dist2(&points[i], &points[j]).sqrt());
            }
        }
        m
    }

    #[test]
    fn spreads_points_better_than_random_sampling() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let pts: Vec<[f32; 3]> = (0..5000)
            .map(|_| {
                [
                    rng.random::<f32>() * 0.06,
                    rng.random::<f32>() * 0.06,
                    rng.random::<f32>() * 0.025,
                ]
            })
            .collect();
        let fps = farthest_point_sampling(&pts, 300, 0).unwrap();
        let mut unique = fps.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), 300);
        let fps_min = min_pairwise(&pts, &fps);
        for trial in 0..5 {
            let mut all: Vec<usize> = (0..pts.len()).collect();
            for i in 0..300 {
                let j = rng.random_range(i..all.len());
                all.swap(i, j);
            }
            let random_min = min_pairwise(&pts, &all[..300]);
            assert!(
                fps_min > 2.0 * random_min,
                "trial {trial}: fps {fps_min} vs random {random_min}"
            );
        }
    }

    #[test]
    fn parallel_path_equals_the_serial_definition() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let pts: Vec<[f32; 3]> = (0..PARALLEL_FROM + 123)
            .map(|_| [rng.random(), rng.random(), rng.random()])
            .collect();
        let got = farthest_point_sampling(&pts, 20, 5).unwrap();
        // Reference: the definition, written naively.
        let mut want = vec![5usize];
        let mut md: Vec<f32> = pts.iter().map(|p| dist2(p, &pts[5])).collect();
        while want.len() < 20 {
            let (i, _) =
                md.iter().enumerate().fold(
                    (0, -1.0f32),
                    |(bi, bv), (i, &v)| if v > bv { (i, v) } else { (bi, bv) },
                );
            want.push(i);
            for (m, p) in md.iter_mut().zip(&pts) {
                *m = m.min(dist2(p, &pts[i]));
            }
        }
        assert_eq!(got, want);
    }

    #[test]
    fn bad_requests_are_errors() {
        let pts = [[0.0f32; 3]; 3];
        assert!(farthest_point_sampling(&pts, 4, 0).is_err());
        assert!(farthest_point_sampling(&pts, 2, 3).is_err());
        assert_eq!(
            farthest_point_sampling(&pts, 0, 0).unwrap(),
            Vec::<usize>::new()
        );
    }
}
