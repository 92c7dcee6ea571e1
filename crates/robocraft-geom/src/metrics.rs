//! Distances between point clouds in the RoboCraft convention (DESIGN.md "Metrics"): unsquared
//! Euclidean; `chamfer` and `hausdorff` sum both directions; `emd` is the mean matched distance of
//! the optimal one-to-one assignment. Sums run in `f64`.

use rayon::prelude::*;

use crate::error::{GeomError, Result};
use crate::lap::LapWorkspace;
use crate::points::{check_finite, dist2};
use crate::spatial::KdTree;

/// Above this many point pairs the nearest-neighbour search uses k-d trees instead of a scan.
const BRUTE_FORCE_PAIRS: usize = 1 << 22;

fn check_nonempty(a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<()> {
    for (what, c) in [("first cloud", a), ("second cloud", b)] {
        if c.is_empty() {
            return Err(GeomError::Empty { what: what.into() });
        }
    }
    Ok(())
}

/// For every point of `a` its distance to the nearest point of `b`, and for every point of `b`
/// its distance to the nearest of `a`.
///
/// # Shapes
/// Returns `(a.len(), b.len())` distances, metres.
pub fn nearest_distances(a: &[[f32; 3]], b: &[[f32; 3]]) -> (Vec<f32>, Vec<f32>) {
    if a.is_empty() || b.is_empty() {
        return (vec![f32::INFINITY; a.len()], vec![f32::INFINITY; b.len()]);
    }
    if a.len() * b.len() <= BRUTE_FORCE_PAIRS {
        return nearest_brute_force(a, b);
    }
    let one_way = |from: &[[f32; 3]], to: &[[f32; 3]]| -> Vec<f32> {
        let tree = KdTree::build(to).expect("non-empty, checked above");
        from.par_iter().map(|p| tree.nearest(p).1).collect()
    };
    (one_way(a, b), one_way(b, a))
}

/// One scan over all pairs, minimising along rows and columns together. Rows of `a` are split
/// across threads for larger inputs; each thread keeps its own column minima, merged at the end.
fn nearest_brute_force(a: &[[f32; 3]], b: &[[f32; 3]]) -> (Vec<f32>, Vec<f32>) {
    const LANES: usize = 8;
    // Structure of arrays, padded to whole lanes with far-away points.
    let padded = b.len().div_ceil(LANES) * LANES;
    let mut soa = vec![[f32::MAX / 4.0; LANES]; 3 * padded / LANES];
    for (j, q) in b.iter().enumerate() {
        for k in 0..3 {
            soa[(j / LANES) * 3 + k][j % LANES] = q[k];
        }
    }
    let scan = |rows: &[[f32; 3]]| -> (Vec<f32>, Vec<[f32; LANES]>) {
        let mut col_min = vec![[f32::INFINITY; LANES]; padded / LANES];
        let mut row_min = Vec::with_capacity(rows.len());
        for p in rows {
            let mut best = [f32::INFINITY; LANES];
            for (block, cm) in soa.chunks_exact(3).zip(col_min.iter_mut()) {
                for l in 0..LANES {
                    let dx = p[0] - block[0][l];
                    let dy = p[1] - block[1][l];
                    let dz = p[2] - block[2][l];
                    let d = dx * dx + dy * dy + dz * dz;
                    // Plain comparisons (not `f32::min`, whose NaN rule blocks SIMD) vectorise.
                    best[l] = if d < best[l] { d } else { best[l] };
                    cm[l] = if d < cm[l] { d } else { cm[l] };
                }
            }
            row_min.push(best.iter().fold(f32::INFINITY, |m, &v| m.min(v)).sqrt());
        }
        (row_min, col_min)
    };
    let (row_min, col_min) = if a.len() * b.len() >= 1 << 18 {
        let chunk = a.len().div_ceil(rayon::current_num_threads());
        a.par_chunks(chunk.max(1)).map(scan).reduce(
            || (Vec::new(), vec![[f32::INFINITY; LANES]; padded / LANES]),
            |(mut ra, mut ca), (rb, cb)| {
                ra.extend(rb);
                for (x, y) in ca.iter_mut().zip(cb) {
                    for l in 0..LANES {
                        x[l] = x[l].min(y[l]);
                    }
                }
                (ra, ca)
            },
        )
    } else {
        scan(a)
    };
    let col_min = col_min
        .iter()
        .flatten()
        .take(b.len())
        .map(|d| d.sqrt())
        .collect();
    (row_min, col_min)
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
}

fn max(v: &[f32]) -> f64 {
    v.iter().fold(0.0f32, |m, &x| m.max(x)) as f64
}

/// Chamfer distance: mean over `a` of the nearest distance to `b` plus mean over `b` of the
/// nearest distance to `a`, metres. Counts may differ.
pub fn chamfer(a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<f64> {
    check_nonempty(a, b)?;
    let (ab, ba) = nearest_distances(a, b);
    Ok(mean(&ab) + mean(&ba))
}

/// Hausdorff distance in the RoboCraft convention: max over `a` of the nearest distance to `b`
/// plus max over `b` of the nearest distance to `a`, metres.
pub fn hausdorff(a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<f64> {
    check_nonempty(a, b)?;
    let (ab, ba) = nearest_distances(a, b);
    Ok(max(&ab) + max(&ba))
}

/// The two directed Hausdorff distances, metres: max over `a` of the nearest distance to `b`,
/// and max over `b` of the nearest distance to `a`. [`hausdorff`] is their sum; which of the two
/// dominates tells a cloud that strays (`a`'s worst point lies off `b`) from one that misses
/// part of the other (`b`'s worst point is left uncovered).
pub fn hausdorff_parts(a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<[f64; 2]> {
    check_nonempty(a, b)?;
    let (ab, ba) = nearest_distances(a, b);
    Ok([max(&ab), max(&ba)])
}

/// Chamfer and Hausdorff from one nearest-neighbour pass.
pub fn chamfer_and_hausdorff(a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<(f64, f64)> {
    check_nonempty(a, b)?;
    let (ab, ba) = nearest_distances(a, b);
    Ok((mean(&ab) + mean(&ba), max(&ab) + max(&ba)))
}

/// The Earth Mover's distance between equal-size clouds and the matching that attains it.
#[derive(Clone, Debug, PartialEq)]
pub struct Emd {
    /// Mean distance between matched points, metres.
    pub distance: f64,
    /// `assignment[i]` is the point of `b` matched to point `i` of `a` (a permutation).
    pub assignment: Vec<usize>,
}

/// The assignment cost: Euclidean distance, computed in `f64` from the `f32` coordinates.
#[inline]
fn cost(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    let dx = a[0] as f64 - b[0] as f64;
    let dy = a[1] as f64 - b[1] as f64;
    let dz = a[2] as f64 - b[2] as f64;
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Reusable buffers for [`emd`]: the cost matrix and the assignment solver's scratch.
#[derive(Default, Debug)]
pub struct EmdWorkspace {
    cost: Vec<f32>,
    lap: LapWorkspace,
}

impl EmdWorkspace {
    /// A new, empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    /// Exact EMD of `a` and `b` (see [`emd`]), reusing this workspace's memory.
    pub fn emd(&mut self, a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<Emd> {
        check_nonempty(a, b)?;
        // A NaN cost would poison the auction's prices: refuse it with the point that has it.
        check_finite(a, "first cloud")?;
        check_finite(b, "second cloud")?;
        if a.len() != b.len() {
            return Err(GeomError::CountMismatch {
                n_a: a.len(),
                n_b: b.len(),
            });
        }
        let n = a.len();
        self.cost.resize(n * n, 0.0);
        let fill = |(i, row): (usize, &mut [f32])| {
            let p = &a[i];
            for (c, q) in row.iter_mut().zip(b) {
                *c = dist2(p, q).sqrt();
            }
        };
        if n >= 512 {
            self.cost.par_chunks_mut(n).enumerate().for_each(fill);
        } else {
            self.cost.chunks_mut(n).enumerate().for_each(fill);
        }
        let assignment = self.lap.solve(n, &self.cost).to_vec();
        // The assignment is optimal for the f32 matrix; its distance is summed in f64.
        let total: f64 = assignment
            .iter()
            .enumerate()
            .map(|(i, &j)| cost(&a[i], &b[j]))
            .sum();
        Ok(Emd {
            distance: total / n as f64,
            assignment,
        })
    }
}

/// The three set distances the project scores a state by (DESIGN.md "Metrics"), metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Scores {
    /// Chamfer distance ([`chamfer`]), m.
    pub cd: f64,
    /// Earth Mover's distance ([`emd`]), m.
    pub emd: f64,
    /// Hausdorff distance ([`hausdorff`]), m.
    pub hd: f64,
}

impl Scores {
    /// The scores of `points` against `target` (equal counts, for the EMD).
    pub fn of(points: &[[f32; 3]], target: &[[f32; 3]]) -> Result<Scores> {
        EmdWorkspace::new().scores(points, target)
    }

    /// The same divided by `spacing` (in particle spacings when it is the target's).
    pub fn in_spacings(&self, spacing: f64) -> Scores {
        Scores {
            cd: self.cd / spacing,
            emd: self.emd / spacing,
            hd: self.hd / spacing,
        }
    }

    /// `[cd, emd, hd]`.
    pub fn to_array(self) -> [f64; 3] {
        [self.cd, self.emd, self.hd]
    }
}

impl EmdWorkspace {
    /// [`Scores::of`], reusing this workspace's memory for the EMD.
    pub fn scores(&mut self, points: &[[f32; 3]], target: &[[f32; 3]]) -> Result<Scores> {
        let (cd, hd) = chamfer_and_hausdorff(points, target)?;
        let emd = self.emd(points, target)?.distance;
        Ok(Scores { cd, emd, hd })
    }

    /// [`EmdWorkspace::scores`] and HD's two parts ([`hausdorff_parts`]) from one
    /// nearest-neighbour pass.
    pub fn scores_with_hd_parts(
        &mut self,
        points: &[[f32; 3]],
        target: &[[f32; 3]],
    ) -> Result<(Scores, [f64; 2])> {
        check_nonempty(points, target)?;
        let (ab, ba) = nearest_distances(points, target);
        let parts = [max(&ab), max(&ba)];
        let emd = self.emd(points, target)?.distance;
        let scores = Scores {
            cd: mean(&ab) + mean(&ba),
            emd,
            hd: parts[0] + parts[1],
        };
        Ok((scores, parts))
    }
}

/// Exact Earth Mover's distance: the mean distance under the optimal one-to-one assignment of
/// `a` to `b` (an auction with an exact Jonker–Volgenant finish on the dense distance matrix,
/// [`crate::lap`]). Equal counts are required.
pub fn emd(a: &[[f32; 3]], b: &[[f32; 3]]) -> Result<Emd> {
    EmdWorkspace::new().emd(a, b)
}

/// Mean and population standard deviation of the finite values of `v`; NaN for none.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = finite.len() as f64;
    let m = finite.iter().sum::<f64>() / n;
    let var = finite.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Voxel IoU (RoboCook's reading of a shape against its target): the cells of a grid of
/// `cell` m that hold a point of `a`, against those that hold a point of `b`, as
/// `|A ∩ B| / |A ∪ B|`. 1 for clouds in the same cells, 0 for disjoint ones.
pub fn voxel_iou(a: &[[f32; 3]], b: &[[f32; 3]], cell: f32) -> Result<f64> {
    check_finite(a, "first cloud")?;
    check_finite(b, "second cloud")?;
    if !(cell > 0.0 && cell.is_finite()) {
        return Err(GeomError::param(
            "cell",
            format!("{cell} m must be positive"),
        ));
    }
    let cells = |pts: &[[f32; 3]]| -> std::collections::HashSet<[i64; 3]> {
        pts.iter()
            .map(|p| p.map(|v| (v / cell).floor() as i64))
            .collect()
    };
    let (ca, cb) = (cells(a), cells(b));
    let union = ca.union(&cb).count();
    if union == 0 {
        return Err(GeomError::Empty {
            what: "voxel IoU of two clouds".into(),
        });
    }
    Ok(ca.intersection(&cb).count() as f64 / union as f64)
}

/// The share of the gap to a target that shaping closed, DESIGN.md's `closed`:
/// `(untouched − final) / (untouched − floor)` for a distance D (CD or EMD) of the untouched
/// object, the final one and the floor (the target against a fresh sample of itself). 1 at the
/// floor, 0 untouched, below 0 worse than untouched; `None` where there is no gap to close (the
/// untouched object already at or under the floor).
pub fn gap_closed(untouched: f64, final_distance: f64, floor: f64) -> Option<f64> {
    let gap = untouched - floor;
    (gap > 0.0 && gap.is_finite()).then(|| (untouched - final_distance) / gap)
}

#[cfg(test)]
mod tests {

    use super::*;

    #[test]
    fn voxel_iou_counts_shared_cells() {
        let a = [[0.001, 0.001, 0.001], [0.011, 0.001, 0.001]];
        let b = [[0.002, 0.002, 0.002], [0.021, 0.001, 0.001]];
        // Cells {0, 1} against {0, 2} along x: one shared of three.
        assert!((voxel_iou(&a, &b, 0.01).unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(voxel_iou(&a, &a, 0.01).unwrap(), 1.0);
        assert!(voxel_iou(&a, &b, 0.0).is_err());
        assert!(voxel_iou(&[], &[], 0.01).is_err());
    }

    #[test]
    fn gap_closed_is_zero_untouched_and_one_at_the_floor() {
        assert_eq!(gap_closed(2.0, 2.0, 1.0), Some(0.0));
        assert_eq!(gap_closed(2.0, 1.0, 1.0), Some(1.0));
        assert_eq!(gap_closed(2.0, 1.5, 1.0), Some(0.5));
        assert_eq!(gap_closed(2.0, 2.5, 1.0), Some(-0.5));
        assert_eq!(gap_closed(1.0, 0.8, 1.0), None);
    }
    use rand::{Rng, SeedableRng};

    fn cloud(rng: &mut impl Rng, n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| {
                [
                    rng.random::<f32>() * 0.1,
                    rng.random::<f32>() * 0.1,
                    rng.random::<f32>() * 0.1,
                ]
            })
            .collect()
    }

    fn brute_emd(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
        fn permutations(n: usize) -> Vec<Vec<usize>> {
            if n == 0 {
                return vec![vec![]];
            }
            let mut out = Vec::new();
            for p in permutations(n - 1) {
                for k in 0..=p.len() {
                    let mut q = p.clone();
                    q.insert(k, n - 1);
                    out.push(q);
                }
            }
            out
        }
        permutations(a.len())
            .iter()
            .map(|perm| {
                perm.iter()
                    .enumerate()
                    .map(|(i, &j)| cost(&a[i], &b[j]))
                    .sum::<f64>()
            })
            .fold(f64::INFINITY, f64::min)
            / a.len() as f64
    }

    #[test]
    fn emd_is_optimal_on_small_cases() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in 1..=7 {
            for _ in 0..10 {
                let (a, b) = (cloud(&mut rng, n), cloud(&mut rng, n));
                let e = emd(&a, &b).unwrap();
                assert!((e.distance - brute_emd(&a, &b)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn emd_refuses_non_finite_points() {
        let a = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let b = [[0.0, 0.0, 0.0], [0.0, f32::NAN, 0.0]];
        let err = emd(&a, &b).unwrap_err().to_string();
        assert!(err.contains("second cloud") && err.contains('1'), "{err}");
    }

    #[test]
    fn emd_with_duplicates_and_ties() {
        // Every point of `a` sits on the same spot: any matching is optimal.
        let a = vec![[0.0f32, 0.0, 0.0]; 6];
        let b: Vec<[f32; 3]> = (0..6).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        let e = emd(&a, &b).unwrap();
        assert!((e.distance - 0.025).abs() < 1e-9, "{}", e.distance);
        let mut seen = e.assignment.clone();
        seen.sort();
        assert_eq!(seen, (0..6).collect::<Vec<_>>());
        // Identical clouds, each point doubled: distance zero.
        let c: Vec<[f32; 3]> = b.iter().chain(b.iter()).copied().collect();
        assert_eq!(emd(&c, &c).unwrap().distance, 0.0);
        // Two points exchanged between clouds with equal cost either way.
        let sq = vec![[0.0f32, 0.0, 0.0], [1.0, 1.0, 0.0]];
        let sq2 = vec![[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!((emd(&sq, &sq2).unwrap().distance - 1.0).abs() < 1e-9);
    }

    #[test]
    fn emd_of_permuted_copy_is_zero_and_recovers_the_permutation() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let a = cloud(&mut rng, 200);
        let perm: Vec<usize> = (0..200).map(|i| (i * 37 + 11) % 200).collect();
        let b: Vec<[f32; 3]> = perm.iter().map(|&k| a[k]).collect();
        let e = emd(&a, &b).unwrap();
        assert_eq!(e.distance, 0.0);
        for (i, &j) in e.assignment.iter().enumerate() {
            assert_eq!(perm[j], i);
        }
    }

    #[test]
    fn unequal_counts_and_empty_clouds_are_errors() {
        let a = vec![[0.0f32; 3]; 3];
        let b = vec![[0.0f32; 3]; 4];
        let err = emd(&a, &b).unwrap_err().to_string();
        assert!(err.contains('3') && err.contains('4'), "{err}");
        assert!(chamfer(&a, &b).is_ok());
        assert!(chamfer(&a, &[]).is_err());
        assert!(hausdorff(&[], &b).is_err());
    }

    #[test]
    fn kd_tree_path_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let a = cloud(&mut rng, 2500);
        let b = cloud(&mut rng, 2000);
        let (ab, ba) = nearest_brute_force(&a, &b);
        let tree_b = KdTree::build(&b).unwrap();
        let tree_a = KdTree::build(&a).unwrap();
        for (p, d) in a.iter().zip(&ab) {
            assert!((tree_b.nearest(p).1 - d).abs() < 1e-6);
        }
        for (p, d) in b.iter().zip(&ba) {
            assert!((tree_a.nearest(p).1 - d).abs() < 1e-6);
        }
    }

    #[test]
    fn metrics_of_a_shift() {
        // Two single points 3 cm apart: every metric equals the gap (CD and HD count it twice).
        let a = [[0.0f32, 0.0, 0.0]];
        let b = [[0.03f32, 0.0, 0.0]];
        assert!((chamfer(&a, &b).unwrap() - 0.06).abs() < 1e-7);
        assert!((hausdorff(&a, &b).unwrap() - 0.06).abs() < 1e-7);
        assert!((emd(&a, &b).unwrap().distance - 0.03).abs() < 1e-7);
        let s = Scores::of(&a, &b).unwrap();
        assert!((s.cd - 0.06).abs() < 1e-7 && (s.emd - 0.03).abs() < 1e-7);
        assert!((s.hd - 0.06).abs() < 1e-7);
        let in_cm = s.in_spacings(0.01);
        assert!((in_cm.cd - 6.0).abs() < 1e-5 && (in_cm.emd - 3.0).abs() < 1e-5);
        assert!(Scores::of(&a, &[]).is_err());
    }

    #[test]
    fn hausdorff_parts_tell_straying_from_missing() {
        // `a` covers `b` and has one point 2 cm off it: `a`'s worst point is 2 cm from `b`,
        // while every point of `b` lies on `a` (0).
        let b = [[0.0f32, 0.0, 0.0], [0.01, 0.0, 0.0]];
        let a = [b[0], b[1], [0.01, 0.02, 0.0]];
        let [from_a, from_b] = hausdorff_parts(&a, &b).unwrap();
        assert!((from_a - 0.02).abs() < 1e-7 && from_b.abs() < 1e-9);
        assert_eq!(hausdorff_parts(&b, &a).unwrap(), [from_b, from_a]);
        assert!((from_a + from_b - hausdorff(&a, &b).unwrap()).abs() < 1e-12);
        assert!(hausdorff_parts(&a, &[]).is_err());
        // With the EMD (equal counts), from one nearest-neighbour pass: the same figures.
        let c = [b[0], b[1], [0.0, 0.01, 0.0]];
        let (scores, parts) = EmdWorkspace::new().scores_with_hd_parts(&a, &c).unwrap();
        assert_eq!(parts, hausdorff_parts(&a, &c).unwrap());
        assert_eq!(scores, Scores::of(&a, &c).unwrap());
    }
}
