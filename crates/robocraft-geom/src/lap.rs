//! Exact linear assignment on a dense square cost matrix.
//!
//! [`LapWorkspace::solve`] runs in two stages:
//! 1. **Auction** (Bertsekas 1988) with ε-scaling: unassigned rows bid for their cheapest column
//!    against the second cheapest, raising its price. Each bid is one contiguous scan of a cost
//!    row, 16 columns a step in two AVX2 lane sets where the CPU has AVX2 (detected at run time).
//!    A phase ends with every row within ε of its cheapest column (ε-complementary slackness),
//!    which is near-optimal but not yet provably optimal.
//! 2. **Exact finish** (Jonker & Volgenant 1987). The auction's prices become the column duals;
//!    each assigned column's dual is raised by its row's remaining slack so that row is tight; rows
//!    that the raise left infeasible are freed, and every free row is then inserted by a
//!    Dijkstra-style shortest augmenting path on reduced costs. The duals stay feasible throughout,
//!    so the result is optimal, whatever the auction left.
//!
//! [`LapWorkspace::solve_shortest_paths`] is the classic JV path alone (column reduction,
//! reduction transfer, shortest augmenting paths), kept as the reference the tests compare with.
//! JV's optional augmenting row reduction is left out: on point-cloud distance matrices its bids
//! bounce between near-equal columns, and it measured 2.7× slower (BENCHMARKS.md).
//!
//! Costs are `f32` (the points are); duals and the exact finish are `f64`, so the assignment is
//! optimal for the `f32` matrix given.

use crate::cpu::has_avx2;

/// Settings of the auction stage. The defaults were tuned on the geometry benchmark's 300- and
/// 1000-point clouds (BENCHMARKS.md); any values give the same, optimal, assignment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AuctionParams {
    /// First ε as a fraction of the largest cost.
    pub initial_epsilon: f32,
    /// Last ε as a fraction of the largest cost; below `f32` resolution it buys nothing.
    pub final_epsilon: f32,
    /// Factor ε shrinks by between phases.
    pub epsilon_factor: f32,
    /// Bids allowed per phase, per row; past it the exact finish takes over the rows left.
    pub bids_per_row: usize,
}

impl Default for AuctionParams {
    fn default() -> Self {
        Self {
            initial_epsilon: 0.125,
            final_epsilon: 1e-6,
            epsilon_factor: 5.0,
            bids_per_row: 64,
        }
    }
}

/// What the last [`LapWorkspace::solve`] did, for benchmarks and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LapStats {
    /// Auction phases run.
    pub phases: usize,
    /// Bids made over all phases.
    pub bids: usize,
    /// Rows the exact finish inserted by shortest augmenting paths.
    pub augmented: usize,
}

/// Scratch memory for [`solve`], reused across calls so hot loops (training, planning) allocate once.
#[derive(Default, Debug)]
pub struct LapWorkspace {
    x: Vec<usize>,
    y: Vec<usize>,
    v: Vec<f64>,
    d: Vec<f64>,
    pred: Vec<usize>,
    cols: Vec<usize>,
    free: Vec<usize>,
    unique: Vec<bool>,
    price: Vec<f32>,
    /// Auction settings; see [`AuctionParams`].
    pub params: AuctionParams,
    /// What the last solve did.
    pub stats: LapStats,
}

const NONE: usize = usize::MAX;

impl LapWorkspace {
    /// A new, empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sizes the scratch for `n` rows; returns `true` when `n ≤ 1` and `x` is already the answer.
    fn reset(&mut self, n: usize, cost: &[f32]) -> bool {
        assert_eq!(cost.len(), n * n, "cost matrix must be n × n");
        debug_assert!(cost.iter().all(|c| c.is_finite()), "costs must be finite");
        self.x.clear();
        self.x.resize(n, NONE);
        self.y.clear();
        self.y.resize(n, NONE);
        self.v.clear();
        self.v.resize(n, f64::INFINITY);
        self.d.clear();
        self.d.resize(n, 0.0);
        self.pred.clear();
        self.pred.resize(n, 0);
        self.cols.clear();
        self.cols.resize(n, 0);
        self.free.clear();
        self.unique.clear();
        self.unique.resize(n, true);
        self.stats = LapStats::default();
        if n == 1 {
            self.x[0] = 0;
        }
        n <= 1
    }

    /// Solves the assignment problem for the row-major `n × n` matrix `cost` and returns, for
    /// each row, the column assigned to it: an auction, then the exact finish (module docs).
    /// Costs must be finite.
    ///
    /// # Shapes
    /// `cost`: `n * n`, row `i` at `cost[i * n..(i + 1) * n]`.
    pub fn solve(&mut self, n: usize, cost: &[f32]) -> &[usize] {
        if self.reset(n, cost) {
            return &self.x;
        }
        let largest = cost.iter().fold(0.0f32, |m, &c| m.max(c.abs()));
        if largest == 0.0 {
            // Every assignment costs nothing.
            for (i, x) in self.x.iter_mut().enumerate() {
                *x = i;
            }
            return &self.x;
        }
        self.auction(n, cost, largest);
        self.tighten(n, cost);
        self.finish(n, cost);
        &self.x
    }

    /// Solves the same problem by Jonker–Volgenant alone (column reduction, reduction transfer,
    /// shortest augmenting paths): the reference [`solve`](Self::solve) is checked against.
    pub fn solve_shortest_paths(&mut self, n: usize, cost: &[f32]) -> &[usize] {
        if self.reset(n, cost) {
            return &self.x;
        }
        self.column_reduction(n, cost);
        self.finish(n, cost);
        &self.x
    }

    /// Forward auction with ε-scaling. Leaves `x`/`y` a (possibly partial) assignment and
    /// `price` the columns' prices, every assigned row within the last ε of its cheapest column.
    fn auction(&mut self, n: usize, cost: &[f32], largest: f32) {
        let p = &self.params;
        let final_epsilon = (largest * p.final_epsilon).max(f32::MIN_POSITIVE);
        let mut epsilon = (largest * p.initial_epsilon).max(final_epsilon);
        let factor = p.epsilon_factor.max(1.5);
        let bid_limit = p.bids_per_row.max(1) * n;
        self.price.clear();
        self.price.resize(n, 0.0);
        let avx2 = has_avx2();
        let (x, y, price, queue) = (&mut self.x, &mut self.y, &mut self.price, &mut self.free);
        loop {
            self.stats.phases += 1;
            // Each phase starts over from the prices alone.
            x.fill(NONE);
            y.fill(NONE);
            queue.clear();
            queue.extend((0..n).rev());
            let mut bids = 0;
            while let Some(i) = queue.pop() {
                if bids == bid_limit {
                    // A price war: hand the rest to the exact finish.
                    queue.clear();
                    self.stats.bids += bids;
                    return;
                }
                bids += 1;
                let (j, best, second) = cheapest_two(&cost[i * n..(i + 1) * n], price, avx2);
                price[j] += (second - best) + epsilon;
                let outbid = std::mem::replace(&mut y[j], i);
                x[i] = j;
                if outbid != NONE {
                    x[outbid] = NONE;
                    queue.push(outbid);
                }
            }
            self.stats.bids += bids;
            if epsilon <= final_epsilon {
                return;
            }
            epsilon = (epsilon / factor).max(final_epsilon);
        }
    }

    /// Turns the auction's prices into JV column duals `v = −price` and makes each assigned row
    /// tight by raising its column's dual by the row's slack. A raise can only hurt other rows
    /// through that column; the rows it leaves with a cheaper column elsewhere are freed.
    fn tighten(&mut self, n: usize, cost: &[f32]) {
        let (x, y, v, slack) = (&mut self.x, &mut self.y, &mut self.v, &mut self.d);
        for (vj, &p) in v.iter_mut().zip(&self.price) {
            *vj = -(p as f64);
        }
        // Slack of each assigned row against its cheapest other column, all on the old duals.
        for i in 0..n {
            let j = x[i];
            slack[i] = if j == NONE {
                0.0
            } else {
                let row = &cost[i * n..(i + 1) * n];
                (row[j] as f64 - v[j] - min_reduced_except(row, v, j)).max(0.0)
            };
        }
        for i in 0..n {
            if x[i] != NONE {
                v[x[i]] += slack[i];
            }
        }
        self.free.clear();
        for i in 0..n {
            let j = x[i];
            if j != NONE {
                let row = &cost[i * n..(i + 1) * n];
                if row[j] as f64 - v[j] <= min_reduced_except(row, v, j) {
                    continue;
                }
                y[j] = NONE;
                x[i] = NONE;
            }
            self.free.push(i);
        }
    }

    /// Inserts every free row by a shortest augmenting path.
    fn finish(&mut self, n: usize, cost: &[f32]) {
        let free = std::mem::take(&mut self.free);
        self.stats.augmented = free.len();
        for &row in &free {
            self.augment(n, cost, row);
        }
        self.free = free;
    }

    /// Column reduction and reduction transfer: every column takes its cheapest row, rows that
    /// got exactly one column move their slack onto it, the rest are free.
    fn column_reduction(&mut self, n: usize, cost: &[f32]) {
        let (x, y, v) = (&mut self.x, &mut self.y, &mut self.v);
        for i in 0..n {
            let row = &cost[i * n..(i + 1) * n];
            for j in 0..n {
                let c = row[j] as f64;
                if c < v[j] {
                    v[j] = c;
                    y[j] = i;
                }
            }
        }
        for j in (0..n).rev() {
            let i = y[j];
            if x[i] == NONE {
                x[i] = j;
            } else {
                self.unique[i] = false;
                y[j] = NONE;
            }
        }
        for i in 0..n {
            if x[i] == NONE {
                self.free.push(i);
            } else if self.unique[i] {
                let j = x[i];
                let row = &cost[i * n..(i + 1) * n];
                v[j] -= min_reduced_except(row, v, j);
            }
        }
    }

    /// Finds a shortest augmenting path from `start` (Dijkstra on reduced costs) and flips it.
    fn augment(&mut self, n: usize, cost: &[f32], start: usize) {
        let (x, y, v, d, pred, cols) = (
            &mut self.x,
            &mut self.y,
            &mut self.v,
            &mut self.d,
            &mut self.pred,
            &mut self.cols,
        );
        let start_row = &cost[start * n..(start + 1) * n];
        for j in 0..n {
            cols[j] = j;
            d[j] = start_row[j] as f64 - v[j];
            pred[j] = start;
        }
        // cols[..ready] are settled, cols[ready..lo] wait to be scanned at distance `mind`,
        // cols[lo..hi] ... are the current todo list, cols[hi..] are unreached.
        let mut lo = 0usize;
        let mut hi = 0usize;
        let mut ready = 0usize;
        let mut sink = NONE;
        let mut mind = 0.0;
        while sink == NONE {
            if lo == hi {
                ready = lo;
                // Collect the columns at the new minimum distance into cols[lo..hi].
                hi = lo + 1;
                mind = d[cols[lo]];
                let first = hi;
                for k in first..n {
                    let j = cols[k];
                    let dj = d[j];
                    if dj <= mind {
                        if dj < mind {
                            hi = lo;
                            mind = dj;
                        }
                        cols[k] = cols[hi];
                        cols[hi] = j;
                        hi += 1;
                    }
                }
                for &j in &cols[lo..hi] {
                    if y[j] == NONE {
                        sink = j;
                        break;
                    }
                }
            }
            if sink != NONE {
                break;
            }
            // Scan the todo columns: relax through the rows assigned to them.
            while lo != hi {
                let j = cols[lo];
                lo += 1;
                let i = y[j];
                let row = &cost[i * n..(i + 1) * n];
                let h = row[j] as f64 - v[j] - mind;
                let mut k = hi;
                while k < n {
                    let j = cols[k];
                    let reduced = row[j] as f64 - v[j] - h;
                    if reduced < d[j] {
                        d[j] = reduced;
                        pred[j] = i;
                        if reduced == mind {
                            if y[j] == NONE {
                                sink = j;
                                break;
                            }
                            cols[k] = cols[hi];
                            cols[hi] = j;
                            hi += 1;
                        }
                    }
                    k += 1;
                }
                if sink != NONE {
                    break;
                }
            }
        }
        // Update the prices of the settled columns.
        for &j in &cols[..ready] {
            v[j] += d[j] - mind;
        }
        // Flip the path back to `start`.
        let mut j = sink;
        loop {
            let i = pred[j];
            y[j] = i;
            let previous = x[i];
            x[i] = j;
            if i == start {
                break;
            }
            j = previous;
        }
    }
}

/// The smallest reduced cost `row[k] − v[k]` over the columns `k ≠ skip`.
fn min_reduced_except(row: &[f32], v: &[f64], skip: usize) -> f64 {
    let (row_a, row_b) = (
        &row[..skip.min(row.len())],
        row.get(skip + 1..).unwrap_or(&[]),
    );
    let (v_a, v_b) = (&v[..skip.min(v.len())], v.get(skip + 1..).unwrap_or(&[]));
    min_reduced(row_a, v_a).min(min_reduced(row_b, v_b))
}

/// The smallest `row[k] − v[k]`, in independent lanes so the compiler can vectorise it.
#[inline]
fn min_reduced(row: &[f32], v: &[f64]) -> f64 {
    const LANES: usize = 8;
    let mut lanes = [f64::INFINITY; LANES];
    let (row_blocks, v_blocks) = (row.chunks_exact(LANES), v.chunks_exact(LANES));
    let (row_rest, v_rest) = (row_blocks.remainder(), v_blocks.remainder());
    for (r, w) in row_blocks.zip(v_blocks) {
        for l in 0..LANES {
            let reduced = r[l] as f64 - w[l];
            lanes[l] = if reduced < lanes[l] {
                reduced
            } else {
                lanes[l]
            };
        }
    }
    let mut min = lanes
        .iter()
        .fold(f64::INFINITY, |m, &x| if x < m { x } else { m });
    for (&c, &w) in row_rest.iter().zip(v_rest) {
        let reduced = c as f64 - w;
        if reduced < min {
            min = reduced;
        }
    }
    min
}

/// The column minimising `row[j] + price[j]`, that value, and the second smallest value.
#[inline]
fn cheapest_two(row: &[f32], price: &[f32], avx2: bool) -> (usize, f32, f32) {
    debug_assert_eq!(row.len(), price.len());
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the caller checked that the CPU has AVX2.
        return unsafe { cheapest_two_avx2(row, price) };
    }
    let _ = avx2;
    cheapest_two_tail(row, price, 0, (0, f32::INFINITY, f32::INFINITY))
}

/// Continues a cheapest-two scan over `row[from..]`.
#[inline]
fn cheapest_two_tail(
    row: &[f32],
    price: &[f32],
    from: usize,
    (mut best_j, mut best, mut second): (usize, f32, f32),
) -> (usize, f32, f32) {
    for j in from..row.len() {
        let w = row[j] + price[j];
        if w < best {
            second = best;
            best = w;
            best_j = j;
        } else if w < second {
            second = w;
        }
    }
    (best_j, best, second)
}

/// [`cheapest_two`] on 8-wide AVX2 lanes, in two independent sets of lanes so consecutive
/// blocks do not wait on each other's minimum. Each lane keeps its best two and the best's column.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn cheapest_two_avx2(row: &[f32], price: &[f32]) -> (usize, f32, f32) {
    use std::arch::x86_64::*;
    #[inline(always)]
    unsafe fn step(
        w: __m256,
        j: __m256i,
        best: &mut __m256,
        second: &mut __m256,
        best_j: &mut __m256i,
    ) {
        let lower = _mm256_cmp_ps::<_CMP_LT_OQ>(w, *best);
        *second = _mm256_blendv_ps(_mm256_min_ps(*second, w), *best, lower);
        *best_j = _mm256_castps_si256(_mm256_blendv_ps(
            _mm256_castsi256_ps(*best_j),
            _mm256_castsi256_ps(j),
            lower,
        ));
        *best = _mm256_min_ps(w, *best);
    }
    let n = row.len().min(price.len());
    let blocks = n / 16;
    let infinity = _mm256_set1_ps(f32::INFINITY);
    let (mut best_a, mut second_a, mut best_j_a) = (infinity, infinity, _mm256_setzero_si256());
    let (mut best_b, mut second_b, mut best_j_b) = (infinity, infinity, _mm256_setzero_si256());
    let mut j = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let eight = _mm256_set1_epi32(8);
    let (r, p) = (row.as_ptr(), price.as_ptr());
    for c in 0..blocks {
        // SAFETY: c * 16 + 16 <= n for both slices.
        let k = c * 16;
        let w_a = _mm256_add_ps(_mm256_loadu_ps(r.add(k)), _mm256_loadu_ps(p.add(k)));
        let w_b = _mm256_add_ps(_mm256_loadu_ps(r.add(k + 8)), _mm256_loadu_ps(p.add(k + 8)));
        step(w_a, j, &mut best_a, &mut second_a, &mut best_j_a);
        j = _mm256_add_epi32(j, eight);
        step(w_b, j, &mut best_b, &mut second_b, &mut best_j_b);
        j = _mm256_add_epi32(j, eight);
    }
    let mut lane_best = [0f32; 16];
    let mut lane_second = [0f32; 16];
    let mut lane_j = [0i32; 16];
    _mm256_storeu_ps(lane_best.as_mut_ptr(), best_a);
    _mm256_storeu_ps(lane_best.as_mut_ptr().add(8), best_b);
    _mm256_storeu_ps(lane_second.as_mut_ptr(), second_a);
    _mm256_storeu_ps(lane_second.as_mut_ptr().add(8), second_b);
    _mm256_storeu_si256(lane_j.as_mut_ptr().cast(), best_j_a);
    _mm256_storeu_si256(lane_j.as_mut_ptr().add(8).cast(), best_j_b);
    let mut out = (0usize, f32::INFINITY, f32::INFINITY);
    for l in 0..16 {
        if lane_best[l] < out.1 {
            out = (lane_j[l] as usize, lane_best[l], out.1.min(lane_second[l]));
        } else {
            out.2 = out.2.min(lane_best[l]);
        }
    }
    cheapest_two_tail(row, price, blocks * 16, out)
}

/// Solves one assignment problem with a fresh workspace; see [`LapWorkspace::solve`].
pub fn solve(n: usize, cost: &[f32]) -> Vec<usize> {
    LapWorkspace::new().solve(n, cost).to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn total(n: usize, cost: &[f32], a: &[usize]) -> f64 {
        (0..n).map(|i| cost[i * n + a[i]] as f64).sum()
    }

    fn brute_force(n: usize, cost: &[f32]) -> f64 {
        fn rec(n: usize, cost: &[f32], row: usize, used: &mut [bool], acc: f64, best: &mut f64) {
            if row == n {
                *best = best.min(acc);
                return;
            }
            for j in 0..n {
                if !used[j] {
                    used[j] = true;
                    rec(n, cost, row + 1, used, acc + cost[row * n + j] as f64, best);
                    used[j] = false;
                }
            }
        }
        let mut best = f64::INFINITY;
        rec(n, cost, 0, &mut vec![false; n], 0.0, &mut best);
        best
    }

    fn is_permutation(a: &[usize]) -> bool {
        let mut seen = vec![false; a.len()];
        a.iter()
            .all(|&j| j < a.len() && !std::mem::replace(&mut seen[j], true))
    }

    /// Distances between two random clouds in a 10 cm box, the second shifted by 1 cm.
    fn cloud_costs(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut cloud = |dx: f32| -> Vec<[f32; 3]> {
            (0..n)
                .map(|_| {
                    [
                        dx + rng.random::<f32>() * 0.1,
                        rng.random::<f32>() * 0.1,
                        rng.random::<f32>() * 0.1,
                    ]
                })
                .collect()
        };
        let (a, b) = (cloud(0.0), cloud(0.01));
        a.iter()
            .flat_map(|p| {
                b.iter().map(move |q| {
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
                })
            })
            .collect()
    }

    #[test]
    fn optimal_against_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut ws = LapWorkspace::new();
        for trial in 0..400 {
            let n = 1 + trial % 8;
            // Integers in a small range give many ties; floats give none.
            let cost: Vec<f32> = if trial % 2 == 0 {
                (0..n * n).map(|_| rng.random_range(0..4) as f32).collect()
            } else {
                (0..n * n).map(|_| rng.random::<f32>()).collect()
            };
            let best = brute_force(n, &cost);
            for method in 0..2 {
                let a = if method == 0 {
                    ws.solve(n, &cost).to_vec()
                } else {
                    ws.solve_shortest_paths(n, &cost).to_vec()
                };
                assert!(is_permutation(&a), "{a:?}");
                assert!(
                    (total(n, &cost, &a) - best).abs() < 1e-6,
                    "trial {trial}, method {method}: {} vs {best}",
                    total(n, &cost, &a)
                );
            }
        }
    }

    #[test]
    fn auction_and_exact_finish_match_shortest_paths_on_clouds() {
        let mut ws = LapWorkspace::new();
        for (n, seed) in [(2, 0), (9, 1), (31, 2), (300, 3), (300, 4), (517, 5)] {
            let cost = cloud_costs(n, seed);
            let reference = total(n, &cost, ws.solve_shortest_paths(n, &cost));
            let a = ws.solve(n, &cost).to_vec();
            assert!(is_permutation(&a));
            // Both are optimal for the same matrix; only f64 summation order may differ.
            assert!(
                (total(n, &cost, &a) - reference).abs() <= 1e-9 * reference,
                "n {n}: {} vs {reference}",
                total(n, &cost, &a)
            );
        }
    }

    #[test]
    fn exact_finish_repairs_a_cut_short_auction() {
        // One bid per row and a coarse ε leave the auction far from optimal: the exact finish
        // must still reach the optimum.
        let n = 200;
        let cost = cloud_costs(n, 7);
        let mut ws = LapWorkspace::new();
        let reference = total(n, &cost, ws.solve_shortest_paths(n, &cost));
        ws.params = AuctionParams {
            initial_epsilon: 0.5,
            final_epsilon: 0.1,
            epsilon_factor: 2.0,
            bids_per_row: 1,
        };
        let a = ws.solve(n, &cost).to_vec();
        assert!(is_permutation(&a));
        assert!(ws.stats.augmented > 0, "{:?}", ws.stats);
        assert!((total(n, &cost, &a) - reference).abs() <= 1e-9 * reference);
    }

    #[test]
    fn constant_and_identity_like_matrices() {
        let n = 50;
        for c in [0.0, 1.0] {
            let a = solve(n, &vec![c; n * n]);
            assert!(is_permutation(&a));
        }
        let cost: Vec<f32> = (0..n * n)
            .map(|k| if k / n == k % n { 0.0 } else { 1.0 })
            .collect();
        assert_eq!(solve(n, &cost), (0..n).collect::<Vec<_>>());
        assert!(solve(0, &[]).is_empty());
        assert_eq!(solve(1, &[3.0]), vec![0]);
    }

    #[test]
    fn cheapest_two_lanes_agree_with_the_scalar_scan() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for n in [2, 7, 8, 9, 16, 33, 300] {
            let row: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
            let price: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 0.1).collect();
            let scalar = cheapest_two_tail(&row, &price, 0, (0, f32::INFINITY, f32::INFINITY));
            assert_eq!(cheapest_two(&row, &price, has_avx2()), scalar, "n {n}");
        }
    }
}
